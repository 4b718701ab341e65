"""TAP-Vid metrics: hand-worked cases and a randomised comparison with a per-point loop."""
from __future__ import annotations

import numpy as np
import pytest

from mft_propagate.evaluation.tapvid import (
    THRESHOLDS,
    average_metrics,
    compute_tapvid_metrics,
    evaluation_mask,
    metric_names,
    native_metric_names,
    native_precision,
)


def _track(errors: list[float]) -> tuple[np.ndarray, np.ndarray]:
    """One ground-truth track at (10, 10) and a prediction off by `errors` px along x."""
    gt = np.full((1, len(errors), 2), 10.0)
    pred = gt.copy()
    pred[0, :, 0] += errors
    return gt, pred


def test_position_accuracy_and_jaccard_by_hand():
    # Frames 1..3 are scored (frame 0 is the query); all visible; errors 0.5, 3 and 20 px.
    gt, pred = _track([0.0, 0.5, 3.0, 20.0])
    visible = np.zeros((1, 4), bool)
    m = compute_tapvid_metrics(np.array([0]), visible, gt, visible, pred, "first")
    assert m["occlusion_accuracy"] == 1.0
    assert [m[f"pts_within_{x}"] for x in THRESHOLDS] == pytest.approx([1 / 3, 1 / 3, 2 / 3, 2 / 3, 2 / 3])
    assert m["average_pts_within_thresh"] == pytest.approx(8 / 15)
    # Jaccard = within / (3 visible + (3 - within) false positives)
    assert [m[f"jaccard_{x}"] for x in THRESHOLDS] == pytest.approx([1 / 5, 1 / 5, 1 / 2, 1 / 2, 1 / 2])
    assert m["average_jaccard"] == pytest.approx(0.38)


def test_thresholds_are_strict():
    gt, pred = _track([0.0, 1.0, 2.0])
    visible = np.zeros((1, 3), bool)
    m = compute_tapvid_metrics(np.array([0]), visible, gt, visible, pred, "first")
    assert m["pts_within_1"] == 0.0 and m["pts_within_2"] == 0.5 and m["pts_within_4"] == 1.0


def test_occlusion_in_first_and_strided_mode_by_hand():
    # Query on frame 1, occluded before it; predictions wrong on frames 0, 2 and 3.
    gt, pred = _track([0.0] * 5)
    gt_occluded = np.array([[True, False, True, False, False]])
    pred_occluded = np.array([[False, False, False, True, False]])
    first = compute_tapvid_metrics(np.array([1]), gt_occluded, gt, pred_occluded, pred, "first")
    # scored: frames 2, 3, 4; only frame 4 right; TP = {4}, FP = {2}, visible = {3, 4}
    assert first["occlusion_accuracy"] == pytest.approx(1 / 3)
    assert first["pts_within_1"] == 1.0
    assert first["average_jaccard"] == pytest.approx(1 / 3)
    assert first["visibility_precision"] == pytest.approx(1 / 2)
    assert first["visibility_recall"] == pytest.approx(1 / 2)
    strided = compute_tapvid_metrics(np.array([1]), gt_occluded, gt, pred_occluded, pred, "strided")
    # frame 0 joins the scored frames: one more wrong occlusion, one more false positive
    assert strided["occlusion_accuracy"] == pytest.approx(1 / 4)
    assert strided["average_jaccard"] == pytest.approx(1 / 4)


def test_evaluation_mask_excludes_the_query_frame():
    first = evaluation_mask(np.array([0, 2]), 4, "first")
    strided = evaluation_mask(np.array([0, 2]), 4, "strided")
    assert first.tolist() == [[False, True, True, True], [False, False, False, True]]
    assert strided.tolist() == [[False, True, True, True], [True, True, False, True]]
    with pytest.raises(ValueError):
        evaluation_mask(np.array([0]), 4, "random")


def _loop_reference(query_frames, gt_occluded, gt_tracks, pred_occluded, pred_tracks, mode):
    """The TAP-Vid definitions, one (point, frame) at a time."""
    n, t = gt_occluded.shape
    counts = {"scored": 0, "agree": 0, "visible": 0, "pred_visible": 0, "both": 0}
    within = {x: 0 for x in THRESHOLDS}
    true_pos = {x: 0 for x in THRESHOLDS}
    false_pos = {x: 0 for x in THRESHOLDS}
    for i in range(n):
        for f in range(t):
            if f == query_frames[i] or (mode == "first" and f < query_frames[i]):
                continue
            counts["scored"] += 1
            counts["agree"] += int(gt_occluded[i, f] == pred_occluded[i, f])
            gt_vis, pred_vis = not gt_occluded[i, f], not pred_occluded[i, f]
            counts["visible"] += gt_vis
            counts["pred_visible"] += pred_vis
            counts["both"] += gt_vis and pred_vis
            distance = np.hypot(*(pred_tracks[i, f] - gt_tracks[i, f]))
            for x in THRESHOLDS:
                close = distance < x
                within[x] += gt_vis and close
                true_pos[x] += gt_vis and close and pred_vis
                false_pos[x] += pred_vis and not (gt_vis and close)
    out = {"occlusion_accuracy": counts["agree"] / counts["scored"]}
    for x in THRESHOLDS:
        out[f"pts_within_{x}"] = within[x] / counts["visible"]
        out[f"jaccard_{x}"] = true_pos[x] / (counts["visible"] + false_pos[x])
    out["average_pts_within_thresh"] = np.mean([out[f"pts_within_{x}"] for x in THRESHOLDS])
    out["average_jaccard"] = np.mean([out[f"jaccard_{x}"] for x in THRESHOLDS])
    out["visibility_precision"] = counts["both"] / counts["pred_visible"]
    out["visibility_recall"] = counts["both"] / counts["visible"]
    return out


@pytest.mark.parametrize("mode", ["first", "strided"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_a_loop_reference_on_random_tracks(mode, seed):
    rng = np.random.default_rng(seed)
    n, t = 9, 13
    query_frames = rng.integers(0, t - 3, n)
    gt_occluded = rng.random((n, t)) < 0.3
    gt_occluded[np.arange(n), query_frames] = False
    pred_occluded = np.where(rng.random((n, t)) < 0.25, ~gt_occluded, gt_occluded)
    gt_tracks = rng.uniform(0, 256, (n, t, 2))
    pred_tracks = gt_tracks + rng.normal(0, 1, (n, t, 2)) * rng.choice([0.5, 3, 12], (n, t, 1))
    got = compute_tapvid_metrics(query_frames, gt_occluded, gt_tracks, pred_occluded, pred_tracks, mode)
    expected = _loop_reference(query_frames, gt_occluded, gt_tracks, pred_occluded, pred_tracks, mode)
    assert set(got) == set(metric_names())
    for name in metric_names():
        assert got[name] == pytest.approx(expected[name], abs=1e-12), name


def test_benchmark_number_is_the_mean_over_videos_not_over_points():
    gt, good = _track([0.0, 0.0, 0.0])
    _, bad = _track([0.0, 50.0, 50.0])
    visible = np.zeros((1, 3), bool)
    one = compute_tapvid_metrics(np.array([0]), visible, gt, visible, good, "first")
    # a second video with three times as many points, all wrong
    many = lambda a: np.repeat(a, 3, axis=0)
    other = compute_tapvid_metrics(np.zeros(3, int), many(visible), many(gt), many(visible), many(bad), "first")
    assert average_metrics([one, other])["pts_within_16"] == pytest.approx(0.5)
    with pytest.raises(ValueError):
        average_metrics([])


def test_native_metric_names():
    assert native_metric_names() == ["native_within_0.5", "native_within_1", "native_within_2"]


def test_native_precision_by_hand():
    # Frame 0 is the query (its 9 px error is not scored); errors on frames 1..6, all visible:
    # 0.25, 0.5, 1, 1.75, 3 px along x and (1.5, 2) = 2.5 px on the diagonal.
    gt, pred = _track([9.0, 0.25, 0.5, 1.0, 1.75, 3.0, 0.0])
    pred[0, 6] += (1.5, 2.0)
    visible = np.zeros((1, 7), bool)
    m = native_precision(np.array([0]), visible, gt, pred)
    # strict: 0.5 is not within 0.5, 1 not within 1
    assert m == pytest.approx({"native_within_0.5": 1 / 6, "native_within_1": 2 / 6, "native_within_2": 4 / 6})


def test_native_precision_counts_visible_points_after_the_query_whatever_the_prediction():
    # Query on frame 2 of point 0 and frame 0 of point 1; all predictions exact but for
    # point 0, frame 4 (5 px off).
    gt = np.zeros((2, 5, 2))
    pred = gt.copy()
    pred[0, 4, 0] = 5.0
    gt_occluded = np.array([[False, False, False, True, False], [False, True, False, False, False]])
    # Frames 0 and 1 of point 0 are visible but before its query: not counted; frame 3 is
    # occluded: not counted. Counted: point 0 frame 4 (wrong), point 1 frames 2, 3, 4 (right).
    m = native_precision(np.array([2, 0]), gt_occluded, gt, pred)
    assert m["native_within_0.5"] == m["native_within_2"] == pytest.approx(3 / 4)
    # Predicted occlusion plays no part: the function does not even take it.
    nothing = native_precision(np.array([0]), np.array([[False, True]]), gt[:1, :2], pred[:1, :2])
    assert all(np.isnan(v) for v in nothing.values())


def test_native_precision_differs_from_the_256_normalised_delta_off_256():
    # A 512 x 288 video (HD-like aspect), predictions 1.5 native px off along x.
    size = np.array([512.0, 288.0])
    rng = np.random.default_rng(4)
    gt = rng.uniform(0, 1, (20, 6, 2)) * size
    pred = gt + np.array([1.5, 0.0])
    visible = np.zeros((20, 6), bool)
    queries = np.zeros(20, int)
    native = native_precision(queries, visible, gt, pred)
    normalised = compute_tapvid_metrics(queries, visible, gt * 256 / size, visible, pred * 256 / size, "first")
    # at 256 x 256 the error is 1.5 * 256 / 512 = 0.75 px: within 1 there, not natively
    assert normalised["pts_within_1"] == 1.0
    assert native["native_within_1"] == 0.0 and native["native_within_2"] == 1.0
    # unscaled (as for a 256 x 256 video), the two agree at their common thresholds
    same = compute_tapvid_metrics(queries, visible, gt, visible, pred, "first")
    assert (same["pts_within_1"], same["pts_within_2"]) == (native["native_within_1"], native["native_within_2"])
