"""Colour: the warp works in scene-linear light and writes EXR in scene-linear Rec.709, as
compositors (Nuke, Fusion, Natron) read EXR; display-referred inputs (8/16-bit paint, video
and PNG / JPEG plates, ComfyUI images) are decoded from their colour space first, and PNG and
movie outputs are encoded back into it.

Conversions go through OpenImageIO's colour management (OpenColorIO; its built-in config when
$OCIO names none), so any colour space the config knows can be named: 'sRGB' (the default,
IEC 61966-2-1), 'g22_rec709', 'Rec.1886 Rec.709 - Display', 'ACEScg', ... Flow, STMap,
occlusion and variance channels are data and never pass through here.
"""
from __future__ import annotations

import numpy as np
import OpenImageIO as oiio

from ..errors import UsageError, one_line

DISPLAY_DEFAULT = "sRGB"
# The working space of the warp and the space every EXR image it writes is in (and tagged as).
SCENE_LINEAR = "lin_rec709"


def check_colorspace(name: str) -> str:
    """`name` when the colour configuration knows it (by name or alias); UsageError otherwise."""
    config = oiio.ColorConfig()
    if config.getColorSpaceIndex(config.resolve(name)) < 0:
        raise UsageError(
            f"unknown colour space '{name}' for --colorspace; use a name of the OpenColorIO config, e.g. sRGB, g22_rec709 or ACEScg."
        )
    return name


def _convert(rgb: np.ndarray, source: str, target: str) -> np.ndarray:
    if source == target:
        return np.ascontiguousarray(rgb, dtype=np.float32)
    buffer = oiio.ImageBuf(np.ascontiguousarray(rgb, dtype=np.float32))
    converted = oiio.ImageBufAlgo.colorconvert(buffer, source, target)
    if converted.has_error:
        raise UsageError(f"cannot convert colours from {source} to {target} ({one_line(converted.geterror())}); check --colorspace.")
    return converted.get_pixels(oiio.FLOAT).reshape(rgb.shape)


def to_linear(rgb: np.ndarray, colorspace: str = DISPLAY_DEFAULT) -> np.ndarray:
    """(H, W, 3) float32 code values in `colorspace` (e.g. sRGB in [0, 1]) -> scene-linear Rec.709."""
    return _convert(rgb, colorspace, SCENE_LINEAR)


def from_linear(rgb: np.ndarray, colorspace: str = DISPLAY_DEFAULT) -> np.ndarray:
    """(H, W, 3) float32 scene-linear Rec.709 -> code values in `colorspace` (not clipped)."""
    return _convert(rgb, SCENE_LINEAR, colorspace)


def linear_paint(rgba: np.ndarray, colorspace: str = DISPLAY_DEFAULT) -> np.ndarray:
    """(4, H, W) premultiplied RGBA whose colour is display-referred -> the same with
    scene-linear colour: the straight colour is decoded, then multiplied by alpha again
    (the transfer function does not commute with premultiplication)."""
    alpha = rgba[3:4]
    straight = np.where(alpha > 1e-6, rgba[:3] / np.maximum(alpha, 1e-6), 0.0)
    linear = to_linear(straight.transpose(1, 2, 0), colorspace).transpose(2, 0, 1)
    return np.ascontiguousarray(np.concatenate([linear * alpha, alpha]), dtype=np.float32)
