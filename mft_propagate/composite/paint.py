"""Loading what the artist made on the reference frame: an RGBA paint layer, a mask, or an RGB
texture with a separate matte, as one premultiplied RGBA array.

Files are read through OpenImageIO with their stored values untouched (OpenImageIO would
otherwise premultiply PNG and unassociated-alpha TIFF on read), so that the alpha convention
is decided here, once, and can be checked.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from ..errors import UsageError, one_line
from ..integrity import incompleteness

ALPHA_MODES = ("auto", "straight", "premultiplied")

# Below this many semi-transparent pixels there is too little evidence to judge a paint's
# alpha convention.
_MIN_SOFT_PIXELS = 16
_INTEGER_TYPES = {oiio.UINT8: 255.0, oiio.UINT16: 65535.0, oiio.UINT32: 4294967295.0}
_LUMA = np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)  # Rec. 709


class AlphaWarning(UserWarning):
    """A paint's alpha convention looks different from the one it was declared with."""


@dataclass
class Paint:
    """An edit made on the reference frame.

    rgba: (4, H, W) float32, premultiplied (colour already multiplied by alpha); values as
        stored in the file (no colour transform), 8/16-bit files scaled to [0, 1].
    kind: 'rgba' (a paint layer with alpha), 'mask' (a single channel: white with that alpha)
        or 'texture' (RGB with a separate matte as its alpha).
    linear: the colour is scene-linear (float files: EXR, float TIFF); otherwise it holds
        display-referred code values (8/16-bit files), which the warp decodes (composite.colour).
    """

    rgba: np.ndarray
    kind: str
    path: Path
    linear: bool = False

    @property
    def height(self) -> int:
        return int(self.rgba.shape[1])

    @property
    def width(self) -> int:
        return int(self.rgba.shape[2])


def load_paint(path: Path | str, alpha: str = "auto", matte: Path | str | None = None) -> Paint:
    """Read a paint layer, a mask, or (with `matte`) an RGB texture, as premultiplied RGBA.

    alpha: how the file's colour relates to its alpha. 'auto' takes the file format's own
        convention (PNG and unassociated TIFF: straight; EXR and associated TIFF: premultiplied).
        A premultiplied integer file whose colour exceeds its alpha is a UsageError; straight
        data that looks premultiplied raises an AlphaWarning (it cannot be told for certain).
    matte: a separate single-channel (or alpha-carrying) image used as the alpha of an RGB
        texture; the texture's colour is taken as straight.
    Raises UsageError (one sentence) for unreadable files, RGB without alpha and no matte,
    a matte given for a paint that has alpha, and a matte of another size.
    """
    if alpha not in ALPHA_MODES:
        raise UsageError(f"unknown alpha mode '{alpha}'; use one of: {', '.join(ALPHA_MODES)}.")
    path = Path(path)
    pixels, names, alpha_index, stored_straight, scale = _read(path)

    if matte is not None:
        if alpha_index is not None:
            raise UsageError(f"{path} already has an alpha channel; drop --matte, or give an RGB texture without alpha.")
        colour = pixels[..., _colour_channels(names, None)]
        matte_alpha = _load_matte(Path(matte), colour.shape[:2], path)
        rgba = np.concatenate([colour * matte_alpha[..., None], matte_alpha[..., None]], axis=-1)
        return Paint(np.ascontiguousarray(rgba.transpose(2, 0, 1)), "texture", path, linear=scale is None)

    if len(names) == 1:  # a mask, whether its one channel is named Y, R or A
        rgba = np.repeat(pixels[..., 0][None], 4, axis=0)
        return Paint(np.ascontiguousarray(rgba), "mask", path, linear=scale is None)
    if alpha_index is None:
        raise UsageError(
            f"{path} has colour but no alpha channel, so it is unclear what of it to carry; "
            "give its matte with --matte MATTE, or save the paint with alpha (RGBA)."
        )

    colour = pixels[..., _colour_channels(names, alpha_index)]
    a = pixels[..., alpha_index]
    straight = stored_straight if alpha == "auto" else alpha == "straight"
    if straight:
        _warn_if_premultiplied(colour, a, path)
        colour = colour * a[..., None]
    elif scale is not None:
        _check_premultiplied(colour, a, 1.0 / scale, path)
    rgba = np.concatenate([colour, a[..., None]], axis=-1)
    return Paint(np.ascontiguousarray(rgba.transpose(2, 0, 1), dtype=np.float32), "rgba", path, linear=scale is None)


def _read(path: Path) -> tuple[np.ndarray, list[str], int | None, bool, float | None]:
    """(pixels (H, W, C) float32, channel names, alpha index or None, alpha stored straight,
    integer full-scale value or None for float files)."""
    if not path.is_file():
        raise UsageError(f"the paint file {path} does not exist; check the path.")
    try:
        reason = incompleteness(path)
    except OSError as exc:
        raise UsageError(f"cannot read {path} ({exc.strerror or exc}); check its permissions.") from None
    if reason is not None:  # refused before libpng prints its own complaints
        raise UsageError(f"cannot decode the pixels of {path}: the file is truncated ({reason}); re-export it.")
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)
    image = oiio.ImageInput.open(str(path), config)
    if image is None:
        raise UsageError(f"cannot read {path} as an image ({one_line(oiio.geterror(), 'unknown format')}); use PNG, TIFF or EXR.")
    try:
        spec = image.spec()
        pixels = image.read_image(0, 0, 0, spec.nchannels, oiio.FLOAT)
    finally:
        image.close()
    if pixels is None or pixels.ndim != 3:
        raise UsageError(f"cannot decode the pixels of {path} ({one_line(oiio.geterror())}); re-export it.")
    names = list(spec.channelnames)
    alpha_index = spec.alpha_channel if 0 <= spec.alpha_channel < spec.nchannels else None
    if alpha_index is None and "A" in names:
        alpha_index = names.index("A")
    stored_straight = spec.get_int_attribute("oiio:UnassociatedAlpha", 0) == 1
    scale = _INTEGER_TYPES.get(spec.format.basetype)
    return np.asarray(pixels, dtype=np.float32), names, alpha_index, stored_straight, scale


def _colour_channels(names: list[str], alpha_index: int | None) -> list[int]:
    """Indices of R, G, B (by name, else the first three non-alpha channels); a grey image
    gives its one channel three times."""
    if all(c in names for c in "RGB"):
        return [names.index(c) for c in "RGB"]
    others = [i for i in range(len(names)) if i != alpha_index]
    if len(others) >= 3:
        return others[:3]
    return [others[0]] * 3


def _load_matte(path: Path, size: tuple[int, int], texture: Path) -> np.ndarray:
    """(H, W) float32 alpha of a matte file: its alpha channel, else its only (or luma) channel."""
    pixels, names, alpha_index, _, _ = _read(path)
    if pixels.shape[:2] != size:
        raise UsageError(
            f"the matte {path} is {pixels.shape[1]}x{pixels.shape[0]} but the texture {texture} is "
            f"{size[1]}x{size[0]}; give a matte of the texture's size."
        )
    if alpha_index is not None:
        return pixels[..., alpha_index]
    colour = _colour_channels(names, None)
    if len(set(colour)) == 1:
        return pixels[..., colour[0]]
    return pixels[..., colour] @ _LUMA


def _check_premultiplied(colour: np.ndarray, alpha: np.ndarray, tolerance: float, path: Path) -> None:
    """Premultiplied integer data never has colour above alpha (one code value of rounding)."""
    excess = colour.max(axis=-1) > alpha + tolerance
    count = int(excess.sum())
    if count:
        y, x = np.argwhere(excess)[0]
        raise UsageError(
            f"{path} is taken as premultiplied but its colour exceeds its alpha at {count} pixels "
            f"(first at x={x}, y={y}); pass --alpha straight if its alpha is straight."
        )


def _warn_if_premultiplied(colour: np.ndarray, alpha: np.ndarray, path: Path) -> None:
    """Straight paint keeps its colour where the alpha fades; premultiplied data darkens with
    the alpha and never exceeds it. Both at once across the soft edges is the tell."""
    soft = (alpha > 0.02) & (alpha < 0.98)
    if int(soft.sum()) < _MIN_SOFT_PIXELS:
        return
    peak = colour.max(axis=-1)[soft]
    a = alpha[soft]
    if np.any(peak > a + 1.0 / 255.0) or peak.std() < 1e-3:
        return
    if float(np.corrcoef(peak, a)[0, 1]) > 0.9:
        warnings.warn(
            f"{path} is taken as straight alpha but looks premultiplied (its colour fades with its alpha); "
            "pass --alpha premultiplied if it is.",
            AlphaWarning,
            stacklevel=3,
        )
