from __future__ import annotations

import errno
import os
from pathlib import Path

import numpy as np
import OpenEXR
import OpenImageIO as oiio
import pytest
import torch

from mft_propagate import __version__
from mft_propagate.errors import UsageError
from mft_propagate.output import exr
from mft_propagate.output.exr import frame_path, read_frame, write_frame
from mft_propagate.output.frame import FlowFrame

CHANNEL_TYPES = {
    "flow.u": "float",
    "flow.v": "float",
    "occlusion.Y": "half",
    "variance.Y": "half",
    "stmap.R": "float",
    "stmap.G": "float",
    "stmap.A": "half",
}
ATTRIBUTES = {
    "mftPropagate/version": __version__,
    "mftPropagate/referenceFrame": 3,
    "mftPropagate/frame": 7,
    "mftPropagate/backend": "raft",
    "mftPropagate/source": "/shots/shot.mov",
    "mftPropagate/occlusionThreshold": "0.02",
}


def test_frame_path_pads_to_four_digits(tmp_path: Path) -> None:
    assert frame_path(tmp_path, "shot", 7) == tmp_path / "shot.0007.exr"
    assert frame_path(tmp_path, "shot", 12345) == tmp_path / "shot.12345.exr"


def test_openimageio_sees_the_documented_layout(tmp_path: Path, flow_frame: FlowFrame) -> None:
    path = write_frame(tmp_path / "shot.0007.exr", flow_frame)
    image = oiio.ImageInput.open(str(path))
    spec = image.spec()
    assert image.format_name() == "openexr"
    assert dict(zip(spec.channelnames, map(str, spec.channelformats))) == CHANNEL_TYPES
    assert (spec.x, spec.y, spec.width, spec.height) == (0, 0, 40, 24)
    assert (spec.full_x, spec.full_y, spec.full_width, spec.full_height) == (0, 0, 40, 24)
    assert spec.tile_width == 0  # scanline
    assert spec.get_string_attribute("compression") == "zip"
    for name, value in ATTRIBUTES.items():
        assert spec.getattribute(name) == value, name
    assert not image.seek_subimage(1, 0)  # single part
    pixels = image.read_image(0, 0, 0, spec.nchannels, "float")
    image.close()
    u = pixels[..., list(spec.channelnames).index("flow.u")]
    assert np.array_equal(u, flow_frame.result.flow[0].numpy())


def test_openexr_values_and_types(tmp_path: Path, flow_frame: FlowFrame) -> None:
    path = write_frame(tmp_path / "f.exr", flow_frame, compression="piz")
    exr = OpenEXR.File(str(path), separate_channels=True)
    header = exr.header()
    assert header["compression"] == OpenEXR.PIZ_COMPRESSION
    channels = {name: c.pixels for name, c in exr.channels().items()}
    assert {n: str(p.dtype) for n, p in channels.items()} == {
        n: "float32" if t == "float" else "float16" for n, t in CHANNEL_TYPES.items()
    }
    result = flow_frame.result
    assert np.array_equal(channels["flow.u"], result.flow[0].numpy())
    assert np.array_equal(channels["flow.v"], result.flow[1].numpy())
    assert np.array_equal(channels["stmap.R"], flow_frame.stmap[0].numpy())
    variance = result.sigma[0].numpy() ** 2
    huge = variance > 65504  # inf as a plain HALF
    assert huge.any() and (~huge).any()
    assert np.all(channels["variance.Y"][huge] == 65504)
    assert np.allclose(channels["variance.Y"][~huge], variance[~huge], rtol=2.0**-11, atol=0)
    assert np.allclose(channels["occlusion.Y"], result.occlusion[0].numpy(), atol=5e-4)
    assert np.allclose(channels["stmap.A"], flow_frame.stmap_alpha[0].numpy(), atol=5e-4)


def test_round_trip(tmp_path: Path, flow_frame: FlowFrame) -> None:
    back = read_frame(write_frame(tmp_path / "f.exr", flow_frame))
    assert back.info == flow_frame.info
    assert torch.equal(back.result.flow, flow_frame.result.flow)
    certain = flow_frame.result.sigma.square() <= 65504  # sigma up to 256 px
    assert torch.allclose(back.result.sigma[certain], flow_frame.result.sigma[certain], rtol=2.0**-12, atol=0)
    assert torch.all(back.result.sigma[~certain] == torch.tensor(65504.0).sqrt())
    assert torch.allclose(back.result.occlusion, flow_frame.result.occlusion, atol=5e-4)
    assert torch.equal(back.stmap, flow_frame.stmap)
    assert torch.allclose(back.stmap_alpha, flow_frame.stmap_alpha, atol=5e-4)
    assert back.result.flow.dtype == torch.float32 and back.stmap_alpha.shape == (1, 24, 40)


def test_overwrites_atomically_and_leaves_no_temporary(tmp_path: Path, flow_frame: FlowFrame) -> None:
    path = tmp_path / "out" / "f.exr"  # the folder is created
    write_frame(path, flow_frame)
    write_frame(path, flow_frame)
    assert os.listdir(path.parent) == ["f.exr"]


def test_full_disk_leaves_neither_file_nor_temporary(tmp_path: Path, flow_frame: FlowFrame, monkeypatch) -> None:
    def full(src, dst):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "replace", full)
    with pytest.raises(UsageError, match="cannot write .*f.exr: No space left on device"):
        write_frame(tmp_path / "f.exr", flow_frame)
    assert os.listdir(tmp_path) == []


def test_unwritable_folder(tmp_path: Path, flow_frame: FlowFrame) -> None:
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("a file where the output folder should be")
    with pytest.raises(UsageError, match="cannot write"):
        write_frame(blocker / "f.exr", flow_frame)
    assert sorted(os.listdir(tmp_path)) == ["not_a_folder"]


def test_unknown_compression(tmp_path: Path, flow_frame: FlowFrame) -> None:
    with pytest.raises(UsageError, match="unknown EXR compression 'dwaa'"):
        write_frame(tmp_path / "f.exr", flow_frame, compression="dwaa")
    assert os.listdir(tmp_path) == []


def test_reading_something_else_fails_with_a_sentence(tmp_path: Path, flow_frame: FlowFrame) -> None:
    with pytest.raises(UsageError, match="does not exist"):
        read_frame(tmp_path / "missing.exr")
    (tmp_path / "text.exr").write_text("not an exr")
    with pytest.raises(UsageError, match="not a readable OpenEXR file"):
        read_frame(tmp_path / "text.exr")
    plain = tmp_path / "beauty.exr"
    OpenEXR.File({}, {"RGB": np.zeros((4, 4, 3), np.float32)}).write(str(plain))
    with pytest.raises(UsageError, match="lacks the channel.*flow.u.*not an mft-propagate flow file"):
        read_frame(plain)
    good = write_frame(tmp_path / "good.exr", flow_frame)
    data = good.read_bytes()
    (tmp_path / "cut.exr").write_bytes(data[: len(data) // 2])
    with pytest.raises(UsageError, match="cut.exr"):
        read_frame(tmp_path / "cut.exr")


@pytest.mark.parametrize("codec, compression", [("zip", OpenEXR.ZIP_COMPRESSION), ("zstd", OpenEXR.ZSTD_COMPRESSION)])
def test_the_codec_level_reaches_openexr_and_stays_lossless(tmp_path: Path, codec: str, compression: int) -> None:
    # Values with noise in their low bits, like a resampled flow: the level changes the bytes,
    # never the pixels.
    ys, xs = np.mgrid[0:128, 0:192]
    noise = np.random.default_rng(0).random((128, 192)) * 1e-3
    values = (10 * np.sin(xs / 17.0) + ys / 9.0 + noise).astype(np.float32)
    header = {"compression": compression, "type": OpenEXR.scanlineimage}
    ours = exr.LEVELS[codec]
    sizes = {}
    try:
        for level in (9, ours):
            exr._set_level(codec, level)
            path = tmp_path / f"level{level}.exr"
            OpenEXR.File(header, {"x": values}).write(str(path))
            sizes[level] = path.stat().st_size
            assert np.array_equal(OpenEXR.File(str(path), separate_channels=True).channels()["x"].pixels, values)
    finally:
        exr._set_level(codec, ours)
    assert sizes[ours] > sizes[9]
