"""Writing the per-frame results: RGBA edits and composites as EXR or PNG, atomically.

EXR stores premultiplied (associated) alpha by its specification and PNG straight alpha by
its; each file is written in its own format's convention so compositors read it right. The
colour given is scene-linear Rec.709 (composite.colour): EXR keeps it so (what compositors
expect of EXR), PNG is encoded into a display colour space (sRGB by default); each file's
header names its colour space (`oiio:ColorSpace`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import torch

from ..errors import one_line
from ..output.atomic import atomic_write
from .colour import DISPLAY_DEFAULT, SCENE_LINEAR, from_linear
from .composite import unpremultiply

FORMATS = ("exr", "png")


def image_path(out_dir: Path, name: str, frame_number: int, extension: str) -> Path:
    """OUT/<name>.<frame zero-padded to at least 4 digits>.<extension>."""
    return Path(out_dir) / f"{name}.{frame_number:04d}.{extension}"


def write_rgba(path: Path, rgba: torch.Tensor, colorspace: str = DISPLAY_DEFAULT, layers: dict[str, torch.Tensor] | None = None) -> None:
    """Write a premultiplied (4, H, W) float RGBA with scene-linear colour: EXR as HALF
    premultiplied scene-linear, PNG as 16-bit straight alpha encoded in `colorspace`. The
    format follows the extension. layers: more EXR channels, name -> (1, H, W) float (data,
    never colour-converted), stored as FLOAT after RGBA (EXR only)."""
    if path.suffix.lower() == ".exr":
        layers = layers or {}
        planes = torch.cat([rgba.float(), *(layer.float().to(rgba.device) for layer in layers.values())])
        pixels = planes.permute(1, 2, 0).contiguous().cpu().numpy().astype(np.float32)
        _write(path, pixels, ("R", "G", "B", "A", *layers), oiio.HALF, associated=True, colorspace=SCENE_LINEAR, float_from=4)
    else:
        if layers:
            raise ValueError("extra layers need an EXR file")
        straight = unpremultiply(rgba).permute(1, 2, 0).cpu().numpy()
        straight[..., :3] = from_linear(straight[..., :3], colorspace)
        pixels = np.rint(np.clip(straight, 0.0, 1.0) * 65535.0).astype(np.uint16)
        _write(path, pixels, ("R", "G", "B", "A"), oiio.UINT16, associated=False, colorspace=colorspace)


def write_layers(path: Path, layers: dict[str, torch.Tensor]) -> None:
    """Write named (1, H, W) float layers as FLOAT channels of an EXR (beside a PNG edit); data, no colour space."""
    planes = torch.cat([layer.float() for layer in layers.values()])
    _write(path, planes.permute(1, 2, 0).contiguous().cpu().numpy(), tuple(layers), oiio.FLOAT, associated=True, colorspace=None)


def write_rgb(path: Path, rgb: torch.Tensor, colorspace: str = DISPLAY_DEFAULT) -> None:
    """Write a (3, H, W) float scene-linear RGB: EXR as HALF scene-linear, PNG as 8-bit in `colorspace`."""
    pixels = rgb.permute(1, 2, 0).contiguous().cpu().numpy().astype(np.float32)
    if path.suffix.lower() == ".exr":
        _write(path, pixels, ("R", "G", "B"), oiio.HALF, True, colorspace=SCENE_LINEAR)
    else:
        _write(path, display_uint8(pixels, colorspace), ("R", "G", "B"), oiio.UINT8, True, colorspace=colorspace)


def display_uint8(rgb: np.ndarray, colorspace: str = DISPLAY_DEFAULT) -> np.ndarray:
    """(H, W, 3) float scene-linear -> (H, W, 3) uint8 code values in `colorspace`, rounded, clipped."""
    return np.rint(np.clip(from_linear(rgb, colorspace), 0.0, 1.0) * 255.0).astype(np.uint8)


def _write(
    path: Path, pixels: np.ndarray, channels: tuple[str, ...], pixel_type, associated: bool, colorspace: str | None, float_from: int | None = None
) -> None:
    """Write atomically (output.atomic): a file that exists is complete; a failure is a
    UsageError naming the file. `colorspace` is recorded as the file's oiio:ColorSpace (None:
    the channels are data). Channels from index `float_from` on are stored as FLOAT."""
    height, width = pixels.shape[:2]
    spec = oiio.ImageSpec(width, height, len(channels), pixel_type)
    spec.channelnames = channels
    if float_from is not None and float_from < len(channels):
        kinds = [pixel_type] * float_from + [oiio.FLOAT] * (len(channels) - float_from)
        spec.channelformats = tuple(oiio.TypeDesc(kind) for kind in kinds)
    if "A" in channels:
        spec.alpha_channel = channels.index("A")
    if colorspace is not None:
        spec.attribute("oiio:ColorSpace", colorspace)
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
