"""Every write and read of the per-frame OpenEXR output (exr.py; a checked folder of them,
flows.py; describing any EXR, info.py), and the STMap layer it carries. Our own files are
written and read with OpenEXR only: the format's reference library, the writer's, and 3x
faster than OpenImageIO at reading a 1280x720 flow file (32 ms against 100 ms); OpenImageIO
stays for the images users bring (frames, paint, plates)."""
from .exr import frame_path, read_frame, write_frame
from .frame import FlowFrame, FrameInfo
from .stmap import compute_stmap, pixels_to_stmap, reference_coordinates, stmap_to_pixels

__all__ = [
    "FlowFrame",
    "FrameInfo",
    "compute_stmap",
    "frame_path",
    "pixels_to_stmap",
    "read_frame",
    "reference_coordinates",
    "stmap_to_pixels",
    "write_frame",
]
