"""ComfyUI custom nodes over mft-propagate: load frames, track (MFT), write / read the EXR
flows, and warp paint or masks drawn on the reference frame through the shot.

Follows ComfyUI's classic node contract: each class has INPUT_TYPES (classmethod),
RETURN_TYPES, FUNCTION and CATEGORY; IMAGE is float32 (B, H, W, C) in [0, 1], MASK (B, H, W).
The flows travel between nodes as the custom type "MFT_FLOWS" (a FlowSequence).
"""
from .exr_io import MFTReadFlows, MFTWriteFlows
from .frames import MFTLoadFrames
from .keyframes import MFTTrackKeyframes, MFTWarpKeyframes
from .track import MFTTrack
from .warp import MFTWarp

NODE_CLASS_MAPPINGS = {
    "MFTLoadFrames": MFTLoadFrames,
    "MFTTrack": MFTTrack,
    "MFTWriteFlows": MFTWriteFlows,
    "MFTReadFlows": MFTReadFlows,
    "MFTWarp": MFTWarp,
    "MFTTrackKeyframes": MFTTrackKeyframes,
    "MFTWarpKeyframes": MFTWarpKeyframes,
}

NODE_DISPLAY_NAME_MAPPINGS = {
    "MFTLoadFrames": "MFT Load Video / Image Sequence",
    "MFTTrack": "MFT Track From Reference Frame",
    "MFTWriteFlows": "MFT Write Flows (EXR sequence)",
    "MFTReadFlows": "MFT Read Flows (EXR sequence)",
    "MFTWarp": "MFT Warp Paint / Mask",
    "MFTTrackKeyframes": "MFT Track From Several Keyframes",
    "MFTWarpKeyframes": "MFT Warp Keyframes' Paint",
}

__all__ = ["NODE_CLASS_MAPPINGS", "NODE_DISPLAY_NAME_MAPPINGS"]
