"""ComfyUI custom nodes over mft-propagate: open a shot, track (MFT), save / read the EXR
flows, the occlusion as MASK, and warp paint or masks drawn on the reference frame through
the shot, in memory or streamed to files and a movie.

Follows ComfyUI's classic node contract: each class has INPUT_TYPES (classmethod, a tooltip
on every input), RETURN_TYPES, FUNCTION and CATEGORY; IMAGE is float32 (B, H, W, C) in
[0, 1], MASK (B, H, W). Shots travel as MFT_SOURCE (a lazy handle, source.SourceHandle) and
flows as MFT_FLOWS (a handle on the EXRs, flows.FlowSequence), so that no node holds a whole
shot unless it outputs IMAGE or MASK.
"""
from .comfy import register_weights_folder
from .exr_io import MFTOcclusionMask, MFTReadFlows, MFTWriteFlows
from .frames import MFTFramesToImages, MFTLoadFrames
from .keyframes import MFTTrackKeyframes, MFTWarpKeyframes
from .track import MFTTrack
from .warp import MFTWarp, MFTWarpToVideo

register_weights_folder()

NODE_CLASS_MAPPINGS = {
    "MFTLoadFrames": MFTLoadFrames,
    "MFTFramesToImages": MFTFramesToImages,
    "MFTTrack": MFTTrack,
    "MFTWriteFlows": MFTWriteFlows,
    "MFTReadFlows": MFTReadFlows,
    "MFTOcclusionMask": MFTOcclusionMask,
    "MFTWarp": MFTWarp,
    "MFTWarpToVideo": MFTWarpToVideo,
    "MFTTrackKeyframes": MFTTrackKeyframes,
    "MFTWarpKeyframes": MFTWarpKeyframes,
}

NODE_DISPLAY_NAME_MAPPINGS = {
    "MFTLoadFrames": "MFT Load Video / Image Sequence",
    "MFTFramesToImages": "MFT Frames To IMAGE",
    "MFTTrack": "MFT Track From Reference Frame",
    "MFTWriteFlows": "MFT Write Flows (EXR sequence)",
    "MFTReadFlows": "MFT Read Flows (EXR sequence)",
    "MFTOcclusionMask": "MFT Occlusion Mask",
    "MFTWarp": "MFT Warp Paint / Mask",
    "MFTWarpToVideo": "MFT Warp To Video (streaming)",
    "MFTTrackKeyframes": "MFT Track From Several Keyframes",
    "MFTWarpKeyframes": "MFT Warp Keyframes' Paint",
}

__all__ = ["NODE_CLASS_MAPPINGS", "NODE_DISPLAY_NAME_MAPPINGS"]
