"""`mft-propagate SOURCE --ref 0,4 --out DIR`: one folder per reference, each exactly the
single-reference run, the pairs two references need estimated once, and the --ref mistakes."""
from __future__ import annotations

from pathlib import Path

import av
import numpy as np
import pytest
import torch

from mft_propagate.cli import main
from mft_propagate.evaluation.scenes import SceneConfig, generate_scene
from mft_propagate.keyframes import SharedPairs, run_references, shared_uses
from mft_propagate.output.exr import read_frame
from mft_propagate.pipeline import TrackConfig

N_FRAMES, HEIGHT, WIDTH = 8, 48, 64


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> Path:
    frames = generate_scene(SceneConfig(height=HEIGHT, width=WIDTH, n_frames=N_FRAMES, seed=11)).frames
    path = tmp_path_factory.mktemp("clip") / "shot.mp4"
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=24)
        stream.width, stream.height, stream.pix_fmt = WIDTH, HEIGHT, "yuv420p"
        for image in frames:
            container.mux(stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")))
        container.mux(stream.encode())
    return path


def _same(a: Path, b: Path) -> None:
    x, y = read_frame(a), read_frame(b)
    for name in ("flow", "occlusion", "sigma"):
        assert torch.equal(getattr(x.result, name), getattr(y.result, name)), (a, name)
    assert x.info == y.info


def test_each_reference_is_the_single_reference_run_and_shared_pairs_are_estimated_once(clip, tmp_path, capsys):
    assert main([str(clip), "--ref", "0,4", "--out", str(tmp_path / "both")]) == 0
    printed = capsys.readouterr().out
    assert sorted(p.name for p in (tmp_path / "both").iterdir()) == ["ref0000", "ref0004"]
    for r in (0, 4):
        assert main([str(clip), "--ref", str(r), "--out", str(tmp_path / f"alone{r}")]) == 0
        for n in range(N_FRAMES):
            _same(tmp_path / "both" / f"ref{r:04d}" / f"shot.{n:04d}.exr", tmp_path / f"alone{r}" / f"shot.{n:04d}.exr")
    config = TrackConfig(source=clip, reference=0, out_dir=tmp_path)
    uses = shared_uses(config, [0, 4], list(range(N_FRAMES)))
    # e.g. 4 -> 5 and 4 -> 6: needed going forward from 0 and from 4
    assert uses[("classical", 4, 5)] == 2 and uses[("classical", 0, 5)] == 1 and uses[("classical", 4, 3)] == 1
    shared = sum(n - 1 for n in uses.values())
    assert shared > 0 and f"{sum(uses.values()) - shared} estimated, {shared} shared" in printed


def test_without_memory_for_them_every_pair_is_estimated_again(clip, tmp_path):
    config = TrackConfig(source=clip, reference=0, out_dir=tmp_path / "out")
    summary = run_references(config, [0, 4], budget=0)
    uses = shared_uses(config, [0, 4], list(range(N_FRAMES)))
    assert summary.counts.computed == sum(uses.values()) and summary.counts.reused == 0


def test_a_kept_pair_is_dropped_at_its_last_use():
    from mft_propagate.types import PairFlow

    shared = SharedPairs({("b", 1, 2): 2, ("b", 2, 3): 1})
    pair = PairFlow.identity(4, 4)
    assert shared.lookup("b", 1, 2).pair is None
    shared.store("b", 1, 2, pair, (b"a", b"b"))
    assert shared.lookup("b", 2, 3).pair is None
    shared.store("b", 2, 3, pair)  # its only use is over: not kept
    assert shared.held == 4 * 4 * 4 * 4
    assert shared.lookup("b", 1, 2, frames=(b"a", b"b")).pair is not None and shared.held == 0


def test_with_a_cache_the_references_share_it_on_disk(clip, tmp_path, capsys):
    out = tmp_path / "out"
    assert main([str(clip), "--ref", "0,4", "--out", str(out), "--resume"]) == 0
    first = capsys.readouterr().out
    assert (out / ".mft-pairs" / "manifest.json").is_file() and "shared between references or reused" in first
    assert main([str(clip), "--ref", "0,4", "--out", str(out), "--resume"]) == 0
    assert "pairs: 0 estimated" in capsys.readouterr().out


@pytest.mark.parametrize(
    "refs, fragment",
    [
        ("0,4,0", "names frame 0 more than once"),
        ("4,0", "not in increasing order"),
        ("0,9", "--ref 9 is outside the shot, whose frames are 0-7"),
        ("0,,4", "not a list of frame numbers"),
        ("x", "not a list of frame numbers"),
    ],
)
def test_bad_reference_lists_get_one_sentence_and_write_nothing(clip, tmp_path, capsys, refs, fragment):
    out = tmp_path / "out"
    assert main([str(clip), "--ref", refs, "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mft-propagate: error: ") and fragment in lines[0], lines
    assert not out.exists()


def test_a_keyframe_warp_needs_the_variance_layer(clip, tmp_path, capsys):
    import cv2

    out = tmp_path / "flows"
    assert main([str(clip), "--ref", "0,4", "--out", str(out), "--layers", "flow,occlusion"]) == 0
    cv2.imwrite(str(tmp_path / "paint.png"), np.full((HEIGHT, WIDTH, 4), 255, np.uint8))
    capsys.readouterr()
    assert main(["warp", str(out), "--paint", f"0={tmp_path / 'paint.png'}", "--out", str(tmp_path / "w")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "needs variance too" in err and "--layers flow,occlusion,variance." in err
    assert not (tmp_path / "w").exists()
