"""The small generated clips of the farm tests and their fixtures (imported by the conftest of
tests/farm and tests/commands): a clip, its single-process output, and an exact comparison of
two EXR sequences."""
from __future__ import annotations

from pathlib import Path

from typing import Callable

import av
import numpy as np
import OpenEXR
import pytest

from mft_propagate.evaluation.scenes import SceneConfig, generate_scene
from mft_propagate.pipeline import TrackConfig, run_track

N_FRAMES, HEIGHT, WIDTH, REFERENCE = 12, 48, 64, 3


def write_clip(path: Path, n_frames: int, height: int, width: int, seed: int) -> Path:
    """A generated scene as H.264 yuv420p mp4."""
    scene = generate_scene(SceneConfig(height=height, width=width, n_frames=n_frames, seed=seed))
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=24)
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        for image in scene.frames:
            container.mux(stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")))
        container.mux(stream.encode())
    return path


# Every two-frame estimate MFT makes on the fixture clip (12 frames, reference 3) with the
# default backend's gaps (the reference, 1, 4, 16), counted by hand: forward, frame 4 has the
# reference only (its gap-1 left is the reference), 5-7 the reference and t-1 (t-4 is before
# the reference or is it), 8-11 the reference, t-1 and t-4; backward, frame 2 the reference,
# 1 and 0 the reference and t+1.
TOTAL_PAIRS = 1 + 2 * 3 + 3 * 4 + 1 + 2 * 2


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> Path:
    """12 frames of 64x48, reference frame REFERENCE = 3 (so both directions are tracked)."""
    return write_clip(tmp_path_factory.mktemp("farm_clip") / "shot.mp4", N_FRAMES, HEIGHT, WIDTH, seed=5)


@pytest.fixture(scope="module")
def single_run(clip: Path, tmp_path_factory) -> Path:
    """The single-process run_track output of `clip` (classical backend, reference 3)."""
    out = tmp_path_factory.mktemp("farm_single") / "flows"
    run_track(TrackConfig(source=clip, reference=REFERENCE, out_dir=out))
    return out


def _exr(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    with OpenEXR.File(str(path)) as file:
        header = {key: repr(value) for key, value in file.header().items()}  # repr: some values are arrays
        channels = {name: np.array(channel.pixels) for name, channel in file.channels().items()}
    return header, channels


@pytest.fixture
def assert_same_exrs() -> Callable[[Path, Path], None]:
    """assert_same_exrs(a, b): both folders hold the same EXR names, and each pair of files has
    the same header attributes and bit-identical channels."""

    def check(a: Path, b: Path) -> None:
        names = sorted(p.name for p in a.glob("*.exr"))
        assert names and names == sorted(p.name for p in b.glob("*.exr"))
        for name in names:
            header_a, channels_a = _exr(a / name)
            header_b, channels_b = _exr(b / name)
            assert header_a == header_b, name
            assert channels_a.keys() == channels_b.keys(), name
            for channel, pixels in channels_a.items():
                assert pixels.dtype == channels_b[channel].dtype
                assert np.array_equal(pixels, channels_b[channel]), f"{name} {channel}"

    return check
