"""The evaluation runner: an exact tracker scores 100 %, a shifted one loses exactly what its
shift costs, sparse TAP-Vid queries are sampled from the dense result, and real MFT rows run."""
from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest
import torch

from mft_propagate.evaluation.davis import davis_videos
from mft_propagate.evaluation.runner import (
    TrackerRow,
    davis_pairs,
    mft_rows,
    run_rows,
    sample_points,
    scene_videos,
)
from mft_propagate.evaluation.scenes import SceneConfig, generate_scene
from mft_propagate.types import PairFlow

CONFIG = SceneConfig(height=40, width=48, n_frames=8, seed=7)


class GroundTruthTracker:
    """Replays a scene's ground truth from any reference frame as tracker results, shifted by
    `shift` px along x."""

    def __init__(self, scene, shift: float = 0.0):
        self.scene, self.shift = scene, shift

    def track(self, frames, reference=0):
        assert len(frames) == self.scene.frames.shape[0]
        truth = self.scene
        if reference != truth.reference:
            truth = generate_scene(dataclasses.replace(truth.config, reference=reference))
        order = [reference] + list(range(reference + 1, len(frames))) + list(range(reference - 1, -1, -1))
        for t in order:
            flow = torch.from_numpy(truth.flow[t].copy())
            if t != reference:
                flow[0] += self.shift
            occlusion = torch.from_numpy((~truth.visible[t]).astype(np.float32))
            yield t, PairFlow(flow, occlusion, torch.zeros_like(occlusion))


@pytest.fixture(scope="module")
def scene():
    return generate_scene(CONFIG)


def _rows(scene):
    return [
        TrackerRow("truth", "exact", lambda: GroundTruthTracker(scene), 0.5),
        TrackerRow("truth", "shifted", lambda: GroundTruthTracker(scene, shift=1.5), 0.5),
    ]


def test_progress_counts_runs_of_every_row_on_every_video(scene):
    reports = []
    run_rows(_rows(scene), [("a", scene), ("b", scene)], progress=lambda d, t: reports.append((d, t)), n_videos=2)
    assert reports == [(1, 4), (2, 4), (3, 4), (4, 4)]


def test_exact_tracker_scores_everything_and_a_shift_costs_the_small_thresholds(scene):
    exact, shifted = run_rows(_rows(scene), [("tiny", scene)])
    assert set(exact.per_video) == {"tiny"}
    assert all(value == pytest.approx(1.0) for value in exact.mean.values())
    mean = shifted.mean
    assert mean["occlusion_accuracy"] == 1.0
    assert mean["pts_within_1"] == 0.0
    assert mean["pts_within_2"] == mean["pts_within_16"] == 1.0
    assert mean["average_pts_within_thresh"] == pytest.approx(0.8)
    # native pixels are the scene's: a 1.5 px shift is within 2 px only
    assert (mean["native_within_0.5"], mean["native_within_1"], mean["native_within_2"]) == (0.0, 0.0, 1.0)


def _pickle_from_scene(scene, path, n_points=40):
    """A TAP-Vid style pickle of one scene: tracks of reference pixels, normalised raster."""
    rng = np.random.default_rng(0)
    h, w = scene.layer.shape
    ys, xs = rng.integers(0, h, n_points), rng.integers(0, w, n_points)
    positions = scene.positions[:, :, ys, xs].transpose(2, 0, 1)  # (N, T, 2)
    occluded = ~scene.visible[:, 0, ys, xs].T
    points = (positions + 0.5) / np.array([w, h])
    path.write_bytes(pickle.dumps({"tiny": {"video": scene.frames, "points": points, "occluded": occluded}}))


def test_sparse_queries_are_sampled_from_the_dense_result(scene, tmp_path):
    path = tmp_path / "tapvid_davis.pkl"
    _pickle_from_scene(scene, path)
    videos = davis_pairs(davis_videos(path, "first", tracking_size=scene.layer.shape))
    exact, shifted = run_rows(_rows(scene), videos)
    assert exact.mean["average_jaccard"] == pytest.approx(1.0)
    assert exact.mean["occlusion_accuracy"] == pytest.approx(1.0)
    # scored at the 256-pixel metric size, a 1.5 px shift at 48 px wide is 8 px
    assert shifted.mean["pts_within_4"] == 0.0 and shifted.mean["pts_within_16"] == 1.0
    # ... while natively, at the tracking size, it stays 1.5 px: within 2 px, not within 1
    assert exact.mean["native_within_0.5"] == pytest.approx(1.0)
    assert shifted.mean["native_within_1"] == 0.0 and shifted.mean["native_within_2"] == 1.0


def test_strided_queries_track_both_ways_from_each_query_frame(scene, tmp_path):
    path = tmp_path / "tapvid_davis.pkl"
    _pickle_from_scene(scene, path)
    video = next(davis_videos(path, "strided", tracking_size=scene.layer.shape))
    assert set(video.query_frames.tolist()) == {0, 5}
    (exact,) = run_rows(_rows(scene)[:1], davis_pairs([video]), query_mode="strided")
    # Queries off the pixel grid (frame 5) read the dense truth bilinearly, which is inexact
    # only across layer edges; frames before 5 must have been tracked too (backward), or
    # their default "occluded at the query point" would cost occlusion accuracy.
    assert exact.mean["average_pts_within_thresh"] > 0.9 and exact.mean["occlusion_accuracy"] > 0.95


def test_sample_points_is_bilinear_at_pixel_centres():
    values = torch.arange(12, dtype=torch.float32).view(1, 3, 4)  # value = 4 y + x
    points = torch.tensor([[0.0, 0.0], [3.0, 2.0], [1.5, 0.5], [9.0, 1.0]])
    np.testing.assert_allclose(sample_points(values, points)[:, 0].numpy(), [0.0, 11.0, 3.5, 7.0])


def test_mft_rows_run_the_real_tracker():
    rows = mft_rows(["classical"], ["mft", "chain", "direct"])
    assert [row.label for row in rows] == ["classical/mft", "classical/chain", "classical/direct"]
    results = run_rows(rows, scene_videos([SceneConfig(height=32, width=32, n_frames=5, seed=1)]))
    for result in results:
        mean = result.mean
        assert 0.0 <= mean["average_jaccard"] <= mean["average_pts_within_thresh"] <= 1.0
        assert mean["pts_within_16"] > 0.5  # the scene's motion is well within reach of any strategy


def test_unknown_strategy_is_a_usage_error():
    from mft_propagate.errors import UsageError

    with pytest.raises(UsageError, match="unknown strategy 'zigzag'"):
        mft_rows(["classical"], ["zigzag"])


def test_ensemble_rows_a_and_b_reproduce_their_members():
    from mft_propagate.evaluation.runner import ensemble_rows

    videos = list(scene_videos([SceneConfig(height=40, width=40, n_frames=6, seed=2)]))
    alone = {r.base: r.mean for r in run_rows(mft_rows(["classical"], ["mft"]), videos)}
    rows = ensemble_rows(["classical+classical-wide"], ["a", "b", "selective"])
    assert [row.label for row in rows] == ["classical+classical-wide/a", "classical+classical-wide/b", "classical+classical-wide/selective"]
    # In one call with the plain members, whose runs the ensemble rows then replay.
    results = run_rows(mft_rows(["classical", "classical-wide"], ["mft"]) + rows, videos)
    single = {r.base: r.mean for r in results[:2]}
    combined = {r.strategy: r.mean for r in results[2:]}
    # assert_equal: NaN (no predicted-visible point at all) equals NaN here.
    np.testing.assert_equal(single["classical"], alone["classical"])
    np.testing.assert_equal(combined["a"], single["classical"])
    np.testing.assert_equal(combined["b"], single["classical-wide"])
    # 'selective' keeps A's occlusion, so its occlusion accuracy is A's.
    assert combined["selective"]["occlusion_accuracy"] == single["classical"]["occlusion_accuracy"]


@pytest.mark.parametrize("kind", ["scene", "davis"])
def test_rows_running_the_same_mft_share_one_run_per_video_and_reference(kind, scene, tmp_path, monkeypatch):
    from mft_propagate.evaluation.runner import ensemble_rows
    from mft_propagate.tracking.mft import MFT

    runs = []
    original = MFT.track

    def counted(self, frames, reference):
        runs.append((self.estimator.__class__.__name__, reference))
        return original(self, frames, reference)

    monkeypatch.setattr(MFT, "track", counted)
    rows = mft_rows(["classical"], ["mft", "chain"]) + ensemble_rows(["classical+classical-wide"], ["a", "b", "selective", "position-b"])
    if kind == "scene":
        videos, references = [("tiny", scene)], [scene.reference]
    else:  # 'strided': one run per query frame, from it as the reference
        path = tmp_path / "tapvid_davis.pkl"
        _pickle_from_scene(scene, path)
        video = next(davis_videos(path, "strided", tracking_size=scene.layer.shape))
        videos, references = list(davis_pairs([video])), sorted(set(video.query_frames.tolist()))
    shared = run_rows(rows, videos, query_mode="strided")
    # Per reference: classical/mft once (also the ensembles' A), classical/chain once, the
    # ensembles' B once; not 2 + 4 x 2 runs.
    assert sorted(runs) == sorted(
        (name, r) for r in references for name in ("ClassicalEstimator", "ClassicalEstimator", "WideEstimator")
    )
    # The shared runs score what separate runs do.
    runs.clear()
    for row, result in zip(rows, shared):
        (alone,) = run_rows([row], videos, query_mode="strided")
        np.testing.assert_equal(alone.mean, result.mean)
    assert len(runs) == len(references) * (2 + 4 * 2)


def test_unknown_ensemble_strategy_is_a_usage_error():
    from mft_propagate.errors import UsageError
    from mft_propagate.evaluation.runner import ensemble_rows

    with pytest.raises(UsageError, match="unknown ensemble strategy 'vote'"):
        ensemble_rows(["classical+classical-wide"], ["vote"])
