"""Shared fixtures: where the stored test data and the optional shared clip live, and a real
output frame (used by tests/output and tests/commands)."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

from mft_propagate.output.frame import FlowFrame, FrameInfo
from mft_propagate.types import PairFlow

DATA = Path(__file__).parent / "data"
SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.fixture
def data_dir() -> Path:
    """tests/data: small files copied from the official implementations' test vectors."""
    return DATA


@pytest.fixture
def lioness() -> tuple[Path, Path]:
    """(lioness.mp4, lioness_paint.png) from ../shared/data; skipped where that clip is absent
    (it is non-commercial and never copied into the project)."""
    clip, paint = SHARED_DATA / "lioness.mp4", SHARED_DATA / "lioness_paint.png"
    if not (clip.is_file() and paint.is_file()):
        pytest.skip("../shared/data/lioness.mp4 is not present")
    return clip, paint


@pytest.fixture(scope="module")
def one_torch_thread():
    """One intra-op thread for a module's network tests: the results do not depend on it, and
    on a busy 2-core machine a thread pool waiting for descheduled threads is many times
    slower than one thread."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def flow_frame() -> FlowFrame:
    """24 x 40 frame 7 of 'shot.mov' tracked from frame 3: a rotation-like flow, occlusion
    in [0, 1], sigma up to 400 px (variance 160000: beyond HALF's range, which the files clamp)."""
    torch.manual_seed(0)
    height, width = 24, 40
    ys, xs = torch.meshgrid(torch.arange(height).float(), torch.arange(width).float(), indexing="ij")
    flow = torch.stack([0.1 * (ys - 12) + 1.25, -0.1 * (xs - 20) - 0.5]) + 1e-3 * torch.randn(2, height, width)
    occlusion = torch.rand(1, height, width)
    sigma = torch.rand(1, height, width) * 400.0
    info = FrameInfo(frame=7, reference_frame=3, backend="raft", source="/shots/shot.mov", occlusion_threshold=0.02)
    return FlowFrame.from_result(PairFlow(flow, occlusion, sigma), info)
