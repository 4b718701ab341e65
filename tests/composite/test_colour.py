"""Colour: EXR images scene-linear and tagged, PNG in sRGB, linear EXR plates read as they are,
checked on a known sRGB ramp against the exact sRGB EOTF (IEC 61966-2-1)."""
from __future__ import annotations

import cv2
import numpy as np
import OpenEXR
import OpenImageIO as oiio
import pytest
from synthetic_shot import Shot, linear_to_srgb, srgb_to_linear, write_flows

from mft_propagate.cli import main
from mft_propagate.composite.colour import from_linear, to_linear
from mft_propagate.composite.shot import WarpOptions, warp_shot
from mft_propagate.errors import UsageError

# every 8-bit code value once, in 4 rows of 64
RAMP = np.arange(256, dtype=np.uint8).reshape(4, 64)
STILL = Shot(height=4, width=64, n_frames=2, velocity=(0.0, 0.0), occluder_velocity=(0.0, 0.0), occluder=(0, 0, 0, 0))


def _exr_rgb(path) -> np.ndarray:
    channels = OpenEXR.File(str(path), separate_channels=True).channels()
    return np.stack([channels[c].pixels.astype(np.float64) for c in "RGB"], axis=-1)


def _colour_space(path) -> str:
    image = oiio.ImageInput.open(str(path))
    try:
        return image.spec().get_string_attribute("oiio:ColorSpace")
    finally:
        image.close()


@pytest.fixture
def still_flows(tmp_path):
    folder = tmp_path / "flows"
    write_flows(folder, [STILL.result(t) for t in range(STILL.n_frames)])
    return folder


def _ramp_paint(path, alpha: int = 255):
    rgb = np.repeat(RAMP[..., None], 3, axis=-1)
    cv2.imwrite(str(path), np.dstack([rgb[..., ::-1], np.full(RAMP.shape, alpha, np.uint8)]))


def test_conversions_follow_the_exact_srgb_eotf():
    code = RAMP.astype(np.float32)[..., None].repeat(3, -1) / 255
    linear = to_linear(code)
    np.testing.assert_allclose(linear, srgb_to_linear(code), atol=5e-5)
    assert np.array_equal(np.rint(from_linear(linear) * 255), RAMP[..., None].repeat(3, -1))  # round trip exact on 8 bit


def test_exr_edit_is_the_decoded_ramp_png_edit_the_ramp(tmp_path, still_flows):
    _ramp_paint(tmp_path / "paint.png")
    exr = warp_shot(still_flows, tmp_path / "paint.png", tmp_path / "exr", options=WarpOptions(mode="stmap"))
    edit = _exr_rgb(exr.edits[1])
    expected = srgb_to_linear(RAMP / 255.0)[..., None].repeat(3, -1)
    # HALF holds 11 significant bits: relative error 2^-11, plus the conversion's own
    np.testing.assert_allclose(edit, expected, rtol=2**-11, atol=5e-5)
    assert oiio.ColorConfig().equivalent(_colour_space(exr.edits[1]), "lin_rec709")
    png = warp_shot(still_flows, tmp_path / "paint.png", tmp_path / "png", options=WarpOptions(mode="stmap", format="png"))
    stored = cv2.imread(str(png.edits[1]), cv2.IMREAD_UNCHANGED)
    assert stored.dtype == np.uint16 and oiio.ColorConfig().equivalent(_colour_space(png.edits[1]), "sRGB")
    assert np.array_equal(np.rint(stored[..., 0] / 257.0), RAMP)  # the same code values, 16-bit


def test_plates_linear_or_display_composite_in_linear(tmp_path, still_flows):
    _ramp_paint(tmp_path / "paint.png", alpha=0)  # fully transparent: the composite is the plate
    png_plate = tmp_path / "plate_png"
    png_plate.mkdir()
    for n in range(2):
        cv2.imwrite(str(png_plate / f"plate.{n:04d}.png"), np.repeat(RAMP[..., None], 3, -1))
    result = warp_shot(still_flows, tmp_path / "paint.png", tmp_path / "a", plate=png_plate / "plate.%04d.png")
    np.testing.assert_allclose(_exr_rgb(result.composites[0]), srgb_to_linear(RAMP / 255.0)[..., None].repeat(3, -1), rtol=2**-11, atol=5e-5)

    # a scene-linear EXR plate, with values above 1 (highlights): kept as they are, not clipped or re-encoded
    exr_plate = tmp_path / "plate_exr"
    exr_plate.mkdir()
    linear = np.linspace(0.0, 4.0, RAMP.size, dtype=np.float32).reshape(RAMP.shape)[..., None].repeat(3, -1)
    for n in range(2):
        out = oiio.ImageOutput.create(str(exr_plate / f"plate.{n:04d}.exr"))
        out.open(str(exr_plate / f"plate.{n:04d}.exr"), oiio.ImageSpec(64, 4, 3, oiio.FLOAT))
        out.write_image(linear)
        out.close()
    result = warp_shot(still_flows, tmp_path / "paint.png", tmp_path / "b", plate=exr_plate / "plate.%04d.exr")
    np.testing.assert_allclose(_exr_rgb(result.composites[1]), linear, rtol=2**-11)
    # the PNG composite of that plate is its sRGB encoding, clipped to what 8 bits hold
    result = warp_shot(still_flows, tmp_path / "paint.png", tmp_path / "c", plate=exr_plate / "plate.%04d.exr", options=WarpOptions(format="png"))
    stored = cv2.imread(str(result.composites[1]))[..., 0]
    assert np.abs(stored.astype(int) - np.rint(np.clip(linear_to_srgb(linear[..., 0]), 0, 1) * 255)).max() <= 1


def test_other_colour_spaces_through_opencolorio(tmp_path, still_flows):
    _ramp_paint(tmp_path / "paint.png")
    result = warp_shot(still_flows, tmp_path / "paint.png", tmp_path / "g22", options=WarpOptions(mode="stmap", colorspace="g22_rec709"))
    np.testing.assert_allclose(_exr_rgb(result.edits[0])[..., 0], (RAMP / 255.0) ** 2.2, rtol=2**-10, atol=1e-4)
    with pytest.raises(UsageError, match="unknown colour space 'sRGB-ish' for --colorspace"):
        warp_shot(still_flows, tmp_path / "paint.png", tmp_path / "bad", options=WarpOptions(colorspace="sRGB-ish"))
    assert not (tmp_path / "bad").exists()


def test_warp_command_takes_a_colorspace(tmp_path, still_flows, capsys):
    _ramp_paint(tmp_path / "paint.png")
    code = main(["warp", str(still_flows), "--paint", str(tmp_path / "paint.png"), "--out", str(tmp_path / "out"), "--colorspace", "nope"])
    assert code == 2 and "unknown colour space 'nope'" in capsys.readouterr().err
