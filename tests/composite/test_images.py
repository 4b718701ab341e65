"""Per-frame result files: EXR premultiplied scene-linear, PNG straight sRGB, written atomically."""
from __future__ import annotations

import cv2
import numpy as np
import OpenImageIO as oiio
import pytest
import torch

from mft_propagate.composite.composite import over, unpremultiply
from mft_propagate.composite.images import image_path, write_rgb, write_rgba
from mft_propagate.errors import UsageError
from synthetic_shot import linear_to_srgb


def _rgba() -> torch.Tensor:
    alpha = torch.linspace(0, 1, 8).view(1, 1, 8).expand(1, 6, 8)
    colour = torch.tensor([0.9, 0.4, 0.1]).view(3, 1, 1).expand(3, 6, 8)
    return torch.cat([colour * alpha, alpha])


def test_exr_stores_premultiplied_half(tmp_path):
    path = image_path(tmp_path, "edit", 7, "exr")
    assert path.name == "edit.0007.exr"
    write_rgba(path, _rgba())
    image = oiio.ImageInput.open(str(path))
    spec = image.spec()
    pixels = image.read_image(oiio.FLOAT)
    image.close()
    assert spec.channelnames == ("R", "G", "B", "A") and spec.format == oiio.TypeDesc("half")
    assert spec.get_string_attribute("compression") == "zip"
    # tagged as what it holds: the colour as given, scene-linear Rec.709
    assert oiio.ColorConfig().equivalent(spec.get_string_attribute("oiio:ColorSpace"), "lin_rec709")
    np.testing.assert_allclose(pixels, _rgba().permute(1, 2, 0).numpy(), atol=1e-3)


def test_png_stores_straight_16_bit(tmp_path):
    path = tmp_path / "edit.0001.png"
    write_rgba(path, _rgba())
    stored = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert stored.dtype == np.uint16
    rgba = stored[..., [2, 1, 0, 3]].astype(np.float32) / 65535
    np.testing.assert_allclose(rgba[..., 3], _rgba()[3].numpy(), atol=1e-4)
    visible = rgba[..., 3] > 0
    # straight colour, encoded from scene-linear into sRGB
    np.testing.assert_allclose(rgba[visible][:, :3], np.broadcast_to(linear_to_srgb([0.9, 0.4, 0.1]), (visible.sum(), 3)), atol=2e-4)
    assert rgba[~visible][:, :3].max() == 0


def test_rgb_png_is_8_bit(tmp_path):
    path = tmp_path / "comp.0001.png"
    write_rgb(path, torch.full((3, 4, 5), 0.5))
    stored = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert stored.dtype == np.uint8 and stored.shape == (4, 5, 3)
    assert (stored == round(float(linear_to_srgb(0.5)) * 255)).all()  # linear 0.5 is sRGB code value 188


def test_failed_write_is_one_sentence_and_leaves_nothing(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(UsageError, match=r"cannot write .*edit\.0001\.exr"):
        write_rgba(tmp_path / "file" / "edit.0001.exr", _rgba())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_over_and_unpremultiply():
    edit = _rgba()
    plate = torch.full((3, 6, 8), 0.25)
    composite = over(edit, plate)
    assert torch.allclose(composite[:, :, 0], plate[:, :, 0])  # alpha 0: the plate untouched
    assert torch.allclose(composite[:, :, -1], torch.tensor([0.9, 0.4, 0.1]).view(3, 1))  # alpha 1: the paint
    straight = unpremultiply(edit)
    assert torch.allclose(straight[:3, :, 1:], torch.tensor([0.9, 0.4, 0.1]).view(3, 1, 1).expand(3, 6, 7), atol=1e-6)
    assert straight[:3, :, 0].abs().max() == 0
