"""Writing the per-frame results: RGBA edits and composites as EXR or PNG, atomically.

EXR stores premultiplied (associated) alpha by its specification and PNG straight alpha by
its; each file is written in its own format's convention so compositors read it right.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import torch

from ..errors import one_line
from ..output.atomic import atomic_write
from .composite import to_uint8, unpremultiply

FORMATS = ("exr", "png")


def image_path(out_dir: Path, name: str, frame_number: int, extension: str) -> Path:
    """OUT/<name>.<frame zero-padded to at least 4 digits>.<extension>."""
    return Path(out_dir) / f"{name}.{frame_number:04d}.{extension}"


def write_rgba(path: Path, rgba: torch.Tensor, layers: dict[str, torch.Tensor] | None = None) -> None:
    """Write a premultiplied (4, H, W) float RGBA: EXR as HALF premultiplied, PNG as 16-bit
    straight alpha. The format follows the extension. layers: more EXR channels, name ->
    (1, H, W) float, stored as FLOAT after RGBA (EXR only)."""
    if path.suffix.lower() == ".exr":
        layers = layers or {}
        planes = torch.cat([rgba.float(), *(layer.float().to(rgba.device) for layer in layers.values())])
        pixels = planes.permute(1, 2, 0).contiguous().cpu().numpy().astype(np.float32)
        _write(path, pixels, ("R", "G", "B", "A", *layers), oiio.HALF, associated=True, float_from=4)
    else:
        if layers:
            raise ValueError("extra layers need an EXR file")
        straight = unpremultiply(rgba).clamp(0.0, 1.0)
        pixels = (straight * 65535.0).round().to(torch.int32).permute(1, 2, 0).cpu().numpy().astype(np.uint16)
        _write(path, pixels, ("R", "G", "B", "A"), oiio.UINT16, associated=False)


def write_layers(path: Path, layers: dict[str, torch.Tensor]) -> None:
    """Write named (1, H, W) float layers as FLOAT channels of an EXR (beside a PNG edit)."""
    planes = torch.cat([layer.float() for layer in layers.values()])
    _write(path, planes.permute(1, 2, 0).contiguous().cpu().numpy(), tuple(layers), oiio.FLOAT, associated=True)


def write_rgb(path: Path, rgb: torch.Tensor) -> None:
    """Write a (3, H, W) float RGB in [0, 1]: EXR as HALF, PNG as 8-bit."""
    if path.suffix.lower() == ".exr":
        _write(path, rgb.permute(1, 2, 0).contiguous().cpu().numpy().astype(np.float32), ("R", "G", "B"), oiio.HALF, True)
    else:
        _write(path, to_uint8(rgb).cpu().numpy(), ("R", "G", "B"), oiio.UINT8, True)


def _write(path: Path, pixels: np.ndarray, channels: tuple[str, ...], pixel_type, associated: bool, float_from: int | None = None) -> None:
    """Write atomically (output.atomic): a file that exists is complete; a failure is a
    UsageError naming the file. Channels from index `float_from` on are stored as FLOAT."""
    height, width = pixels.shape[:2]
    spec = oiio.ImageSpec(width, height, len(channels), pixel_type)
    spec.channelnames = channels
    if float_from is not None and float_from < len(channels):
        kinds = [pixel_type] * float_from + [oiio.FLOAT] * (len(channels) - float_from)
        spec.channelformats = tuple(oiio.TypeDesc(kind) for kind in kinds)
    if "A" in channels:
        spec.alpha_channel = channels.index("A")
    if path.suffix.lower() == ".exr":
        spec.attribute("compression", "zip")
    if not associated:
        # The pixels are already straight: without this OpenImageIO would unpremultiply again.
        spec.attribute("oiio:UnassociatedAlpha", 1)

    def write(temporary: Path) -> None:
        out = oiio.ImageOutput.create(path.suffix.lstrip(".").lower())  # by format: the temporary name has no extension
        if out is None or not out.open(str(temporary), spec):
            raise OSError(one_line(oiio.geterror()) if out is None else one_line(out.geterror()))
        ok = out.write_image(np.ascontiguousarray(pixels))
        message = out.geterror()
        out.close()
        if not ok:
            raise OSError(one_line(message))

    atomic_write(path, write)
