"""The per-frame OpenEXR files: the contract with compositors (see docs/DESIGN.md).

Single-part scanline EXR, data window = display window = the shot's size, channels

    flow.u, flow.v        FLOAT  reference grid, pixels, x right / y down
    occlusion.Y           HALF   reference grid, probability hidden in this frame
    variance.Y            HALF   reference grid, sigma**2 in pixels**2, at most 65504 (sigma 256 px)
    stmap.R, stmap.G      FLOAT  this frame's grid, Nuke STMap (s, t) into the reference
    stmap.A               HALF   this frame's grid, 1 where a visible reference pixel shows

and header attributes (all strings except the two frame numbers, which are ints; floats
are written as strings, e.g. '0.02', so every reader shows them unrounded): see ATTRIBUTES.
A run may write only some layers (`--layers`, LAYERS); `mftPropagate/layers` lists them.
"""
from __future__ import annotations

import ctypes
import math
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import OpenEXR
import torch

from ..errors import UsageError, one_line
from ..integrity import incompleteness
from ..types import PairFlow
from .atomic import atomic_write
from .frame import LAYERS, FlowFrame, FrameInfo, layer_names
from .resample import row_bands

PREFIX = "mftPropagate/"
CHANNELS: dict[str, type] = {
    "flow.u": np.float32,
    "flow.v": np.float32,
    "occlusion.Y": np.float16,
    "variance.Y": np.float16,
    "stmap.R": np.float32,
    "stmap.G": np.float32,
    "stmap.A": np.float16,
}
_TORCH_TYPES = {np.float32: torch.float32, np.float16: torch.float16}
# The largest finite HALF (65504): variance.Y is clamped to it.
HALF_MAX = float(np.finfo(np.float16).max)
# Only in an ensemble's output: 0 where tracker A supplied the position, 1 where tracker B did.
ENSEMBLE_CHANNEL = "ensemble.source"
# Lossless methods only: a lossy codec would change the flows themselves.
COMPRESSIONS = {
    "none": OpenEXR.NO_COMPRESSION,
    "rle": OpenEXR.RLE_COMPRESSION,
    "zips": OpenEXR.ZIPS_COMPRESSION,
    "zip": OpenEXR.ZIP_COMPRESSION,
    "piz": OpenEXR.PIZ_COMPRESSION,
    # Faster and smaller than ZIP, but only OpenEXR 3.5 (2025) and newer read it.
    "zstd": OpenEXR.ZSTD_COMPRESSION,
}
# A flow or STMap resampled from the tracking grid has noise-like low mantissa bits that no
# level compresses much better, so both codecs run at their fastest level. ZIP: deflate level 1
# costs ~22 % less CPU than OpenEXR's default 4 for ~1 % more bytes. zstd: level 1 costs a third
# of the CPU of OpenEXR's default 5 for ~19 % more bytes (a 4K frame: 0.66 against 1.83 CPU-s).
# The files are plain ZIP / zstd to every reader; the level is not stored.
LEVELS = {"zip": 1, "zstd": 1}


def _set_level(codec: str, level: int) -> None:
    """Sets the level OpenEXR's writers use for `codec` ('zip' or 'zstd') from now on, through
    the C API function exr_set_default_<codec>_compression_level (openexr.h) of the library the
    OpenEXR module carries; its Python API has no setting. A build without it keeps its default."""
    try:
        setter = getattr(ctypes.CDLL(OpenEXR.__file__), f"exr_set_default_{codec}_compression_level")
    except (AttributeError, OSError):
        return
    setter.argtypes, setter.restype = [ctypes.c_int], None
    setter(level)


for _codec, _level in LEVELS.items():
    _set_level(_codec, _level)

# FrameInfo field -> (header attribute after PREFIX, its type). The first six are in every
# file; the others are left out where FrameInfo has None (files of older versions lack them).
ATTRIBUTES: dict[str, tuple[str, type]] = {
    "version": ("version", str),
    "reference_frame": ("referenceFrame", int),
    "frame": ("frame", int),
    "backend": ("backend", str),
    "source": ("source", str),
    "occlusion_threshold": ("occlusionThreshold", float),
    "quality": ("quality", str),
    "strategy": ("strategy", str),
    "scale": ("scale", float),
    "precision": ("precision", str),
    "frame_range": ("frameRange", str),
    "backend_settings": ("backendSettings", str),
    "layers": ("layers", str),
    "content_digest": ("contentDigest", str),
}
REQUIRED = ("version", "reference_frame", "frame", "backend", "source", "occlusion_threshold")
_KINDS = {int: "an integer", float: "a finite number", str: "a string"}


def frame_path(out_dir: str | os.PathLike, name: str, frame_number: int) -> Path:
    """OUT/<name>.<frame>.exr with the frame number zero-padded to at least 4 digits."""
    return Path(out_dir) / f"{name}.{frame_number:04d}.exr"


def _header(frame: FlowFrame, compression: str) -> dict:
    if compression not in COMPRESSIONS:
        raise UsageError(
            f"unknown EXR compression '{compression}'; choose one of: {', '.join(COMPRESSIONS)}."
        )
    header: dict[str, Any] = {"compression": COMPRESSIONS[compression], "type": OpenEXR.scanlineimage}
    for field, (key, kind) in ATTRIBUTES.items():
        value = getattr(frame.info, field)
        if value is not None:
            header[PREFIX + key] = repr(float(value)) if kind is float else kind(value)
    return header


def _channels(frame: FlowFrame) -> dict[str, np.ndarray]:
    def plane(t: torch.Tensor, dtype: type) -> np.ndarray:
        # torch rounds to HALF about 3x faster than numpy, to the same bits (nearest even).
        return np.ascontiguousarray(t.detach().cpu().to(_TORCH_TYPES[dtype]).numpy())

    result = frame.result
    planes = {}
    for layer in layer_names(frame.info.layers):
        if layer == "stmap":
            planes.update({"stmap.R": frame.stmap[0], "stmap.G": frame.stmap[1], "stmap.A": frame.stmap_alpha[0]})
        elif layer == "flow":
            planes.update({"flow.u": result.flow[0], "flow.v": result.flow[1]})
        elif layer == "occlusion":
            planes["occlusion.Y"] = result.occlusion[0]
        else:
            # HALF: 11 significant bits are plenty for a confidence; a sigma of 256 px or more
            # (no position at all) is written as HALF's largest value rather than inf.
            planes["variance.Y"] = _variance(result.sigma[0])
    channels = {name: plane(planes[name], dtype) for name, dtype in CHANNELS.items() if name in planes}
    if frame.position_source is not None and "flow.u" in planes:
        channels[ENSEMBLE_CHANNEL] = plane(frame.position_source[0], np.float16)
    return channels


def _variance(sigma: torch.Tensor) -> torch.Tensor:
    """sigma (H, W) float32 pixels -> its square as HALF, clamped at HALF_MAX, made band by band
    (resample.row_bands): no full-size float temporary."""
    variance = torch.empty(sigma.shape, dtype=torch.float16, device=sigma.device)
    for band in row_bands(*sigma.shape):
        variance[band] = sigma[band].square().clamp_max_(HALF_MAX)
    return variance


def write_frame(path: str | os.PathLike, frame: FlowFrame, compression: str = "zip") -> Path:
    """Write one output file atomically (output.atomic: a crash or a full disk never leaves a
    file that looks finished; the folder is created if missing; a filesystem error is a
    UsageError). compression: one of COMPRESSIONS ('zip' by default). Returns the final path."""
    exr = OpenEXR.File(_header(frame, compression), _channels(frame))

    def write(temporary: Path) -> None:
        try:
            exr.write(str(temporary))
        except RuntimeError as exc:  # how OpenEXR reports I/O failures (no space, no permission)
            raise OSError(one_line(str(exc))) from exc

    return atomic_write(path, write)


def frame_info(attributes: Mapping[str, Any], path: Path) -> FrameInfo:
    """The FrameInfo of a file's header attributes (name -> value, names with PREFIX);
    UsageError naming the file when a required one is missing or any has the wrong type."""
    values: dict[str, Any] = {}
    for field, (key, kind) in ATTRIBUTES.items():
        value = attributes.get(PREFIX + key)
        if value is None and field in REQUIRED:
            raise UsageError(f"{path} has no {PREFIX}{key} attribute; it was not written by mft-propagate.")
        values[field] = None if value is None else _typed(value, kind, path, key)
    return FrameInfo(**values)


def _typed(value: Any, kind: type, path: Path, key: str) -> Any:
    try:
        if kind is int and not isinstance(value, (int, str)):
            raise TypeError  # int() would quietly truncate a float
        typed = kind(value)
    except (TypeError, ValueError):
        typed = None
    if typed is None or (kind is float and not math.isfinite(typed)):
        raise UsageError(
            f"{path} has an invalid {PREFIX}{key} attribute {value!r} (not {_KINDS[kind]}); write the file again with mft-propagate."
        )
    return typed


def first_difference(a: FrameInfo, b: FrameInfo) -> tuple[str, Any, Any] | None:
    """(header attribute after PREFIX, a's value, b's value) of the first run setting in which
    two files differ (FrameInfo.run_settings), or None when they come from the same run."""
    ours, theirs = a.run_settings(), b.run_settings()
    for field, value in ours.items():
        if value != theirs[field]:
            return ATTRIBUTES[field][0], value, theirs[field]
    return None


def _complete_header(path: Path) -> dict[str, Any]:
    """The header of an OpenEXR file, after checking that the file is complete (so that the
    library never meets a truncated one). UsageError for a missing, truncated or foreign file."""
    if not path.is_file():
        raise UsageError(f"{path} does not exist; pass an .exr file written by mft-propagate.")
    try:
        reason = incompleteness(path)
        header = OpenEXR.File(str(path), header_only=True).header()
    except (OSError, RuntimeError):
        raise UsageError(f"{path} is not a readable OpenEXR file; write it again with mft-propagate.") from None
    if reason is not None:
        raise UsageError(f"{path} is truncated ({reason}); write it again, e.g. with --resume.")
    return header


def read_header(path: str | os.PathLike) -> tuple[FrameInfo, tuple[int, int]]:
    """(info, (height, width)) of an output file, from its header only, after checking that
    the file is complete. UsageError for a missing, truncated or foreign file."""
    path = Path(path)
    header = _complete_header(path)
    low, high = header["dataWindow"]
    return frame_info(header, path), (int(high[1] - low[1] + 1), int(high[0] - low[0] + 1))


def read_frame(path: str | os.PathLike) -> FlowFrame:
    """Read a file written by write_frame() back into a FlowFrame (float32 CPU tensors;
    sigma = sqrt(variance)). Raises UsageError for a missing, truncated or corrupt file or one
    that is not an mft-propagate output (missing channels or attributes)."""
    path = Path(path)
    header = _complete_header(path)
    names = {channel.name for channel in header["channels"]}
    # A file with none of our channels is someone else's; one lacking a layer its header lists is damaged.
    info = frame_info(header, path) if names & set(CHANNELS) else None
    missing = [name for layer in layer_names(info.layers if info else None) for name in LAYERS[layer] if name not in names]
    if missing:
        raise UsageError(f"{path} lacks the channel(s) {', '.join(missing)}; it is not an mft-propagate flow file.")
    try:
        channels = OpenEXR.File(str(path), separate_channels=True).channels()
    except (RuntimeError, ValueError) as exc:  # how OpenEXR reports a file it cannot decode
        raise UsageError(f"{path} is damaged ({one_line(str(exc))}); write it again.") from None

    def tensor(*names: str) -> torch.Tensor:
        return torch.from_numpy(np.stack([channels[name].pixels for name in names]).astype(np.float32))

    low, high = header["dataWindow"]
    size = (int(high[1] - low[1] + 1), int(high[0] - low[0] + 1))
    layers = layer_names(info.layers)
    result = None
    if "flow" in layers and "occlusion" in layers:
        # Without the variance layer the precision is unknown: sigma is infinite.
        sigma = tensor("variance.Y").clamp_min(0.0).sqrt() if "variance" in layers else torch.full((1, *size), math.inf)
        result = PairFlow(flow=tensor("flow.u", "flow.v"), occlusion=tensor("occlusion.Y"), sigma=sigma)
    stmap, alpha = (tensor("stmap.R", "stmap.G"), tensor("stmap.A")) if "stmap" in layers else (None, None)
    position_source = tensor(ENSEMBLE_CHANNEL) if ENSEMBLE_CHANNEL in channels else None
    return FlowFrame(result, stmap, alpha, info, position_source, size)
