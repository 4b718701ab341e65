"""TAP-Vid point-tracking metrics (Doersch et al. 2022), computed per video.

Definitions, as the TAP-Vid benchmark states them:
    - evaluation points: 'first' mode evaluates the frames after each point's query frame
      (the query is the first visible frame, earlier frames are known to be occluded);
      'strided' mode evaluates every frame except the query frame.
    - occlusion accuracy (OA): fraction of evaluation points whose predicted occlusion
      equals the ground truth.
    - <delta^x (`pts_within_x`): among evaluation points visible in the ground truth, the
      fraction predicted closer than x pixels (strictly), whatever the predicted occlusion.
    - Jaccard at x: TP / (TP + FP + FN), TP = visible in both and within x; FP = predicted
      visible but occluded in the ground truth or not within x; FN = visible in the ground
      truth but predicted occluded or not within x (TP + FN = all ground-truth visible points).
    - averages over the thresholds 1, 2, 4, 8, 16: <delta^x_avg and Average Jaccard (AJ).
Counts are summed over all points and frames of one video; a benchmark number is the plain
mean of the per-video numbers. TAP-Vid applies the pixel thresholds at 256 x 256: scale
positions to that size before calling (see `davis.py`).

Native-pixel precision (`native_within_x`, not a TAP-Vid metric): the same count as
<delta^x in 'first' mode, at the sub-pixel thresholds a compositor cares about (0.5, 1 and
2 px), measured in the pixels of the video as it is tracked instead of at 256 x 256 (see
`native_precision`).
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

THRESHOLDS: tuple[int, ...] = (1, 2, 4, 8, 16)
QUERY_MODES: tuple[str, ...] = ("first", "strided")
NATIVE_THRESHOLDS: tuple[float, ...] = (0.5, 1, 2)


def metric_names() -> list[str]:
    """All keys of `compute_tapvid_metrics`, main metrics first."""
    return (
        ["average_jaccard", "average_pts_within_thresh", "occlusion_accuracy"]
        + [f"pts_within_{x}" for x in THRESHOLDS]
        + [f"jaccard_{x}" for x in THRESHOLDS]
        + ["visibility_precision", "visibility_recall"]
    )


def native_metric_names() -> list[str]:
    """All keys of `native_precision`: `native_within_0.5`, `native_within_1`, `native_within_2`."""
    return [f"native_within_{x:g}" for x in NATIVE_THRESHOLDS]


def evaluation_mask(query_frames: np.ndarray, n_frames: int, query_mode: str) -> np.ndarray:
    """Which (point, frame) pairs are scored: (N, T) bool.

    query_frames: (N,) int, the frame of each query point.
    """
    if query_mode not in QUERY_MODES:
        raise ValueError(f"unknown query mode {query_mode!r}; expected one of {QUERY_MODES}")
    frames = np.arange(n_frames)[None, :]
    queries = np.asarray(query_frames, dtype=np.int64)[:, None]
    return frames > queries if query_mode == "first" else frames != queries


def compute_tapvid_metrics(
    query_frames: np.ndarray,
    gt_occluded: np.ndarray,
    gt_tracks: np.ndarray,
    pred_occluded: np.ndarray,
    pred_tracks: np.ndarray,
    query_mode: str = "first",
) -> dict[str, float]:
    """TAP-Vid metrics of one video, each a fraction in [0, 1] (NaN where a count is 0).

    Args:
        query_frames: (N,) int, query frame per point.
        gt_occluded, pred_occluded: (N, T) bool, True = occluded (or outside the frame).
        gt_tracks, pred_tracks: (N, T, 2) float, positions in pixels, x first, at the scale
            the thresholds apply to (TAP-Vid: 256 x 256).
        query_mode: 'first' or 'strided'.
    Returns:
        {name: value} for every name of `metric_names()`; `visibility_precision` / `_recall`
        score the predicted visibility against the ground truth (the paper's Table 3).
    """
    gt_occluded = np.asarray(gt_occluded, dtype=bool)
    pred_occluded = np.asarray(pred_occluded, dtype=bool)
    evaluated = evaluation_mask(query_frames, gt_occluded.shape[1], query_mode)
    visible = ~gt_occluded & evaluated
    pred_visible = ~pred_occluded & evaluated
    n_visible = visible.sum()
    squared = np.sum((np.asarray(pred_tracks, np.float64) - np.asarray(gt_tracks, np.float64)) ** 2, axis=-1)

    with np.errstate(invalid="ignore", divide="ignore"):
        both_visible = (visible & pred_visible).sum()
        metrics = {
            "occlusion_accuracy": ((pred_occluded == gt_occluded) & evaluated).sum() / evaluated.sum(),
            "visibility_precision": both_visible / pred_visible.sum(),
            "visibility_recall": both_visible / n_visible,
        }
        for x in THRESHOLDS:
            within = squared < x * x
            correct = within & visible
            true_positives = (correct & pred_visible).sum()
            false_positives = (pred_visible & ~(visible & within)).sum()
            metrics[f"pts_within_{x}"] = correct.sum() / n_visible
            metrics[f"jaccard_{x}"] = true_positives / (n_visible + false_positives)
    metrics["average_pts_within_thresh"] = np.mean([metrics[f"pts_within_{x}"] for x in THRESHOLDS])
    metrics["average_jaccard"] = np.mean([metrics[f"jaccard_{x}"] for x in THRESHOLDS])
    return {name: float(metrics[name]) for name in metric_names()}


def native_precision(
    query_frames: np.ndarray,
    gt_occluded: np.ndarray,
    gt_tracks: np.ndarray,
    pred_tracks: np.ndarray,
) -> dict[str, float]:
    """Share of visible ground-truth points predicted closer than 0.5, 1 and 2 native pixels.

    The points counted are those of TAP-Vid's 'first' mode: frames after each point's query
    frame where the ground truth is visible, whatever the predicted occlusion (a compositor
    sees the position wherever the plate shows the point). Whatever query mode the TAP-Vid
    metrics use, this one always counts the frames after the query, so that it means the
    same in every table. Distances are strict (< x), as for <delta^x.

    Args:
        query_frames: (N,) int, query frame per point.
        gt_occluded: (N, T) bool, True = occluded (or outside the frame).
        gt_tracks, pred_tracks: (N, T, 2) float, positions in pixels, x first, at the
            resolution the video is tracked at: no rescaling to 256 x 256 (either pixel
            convention, centres or raster, as long as both use the same: only differences count).
    Returns:
        {name: fraction in [0, 1]} for every name of `native_metric_names()`; NaN where no
        point is visible after its query frame.
    """
    gt_occluded = np.asarray(gt_occluded, dtype=bool)
    visible = ~gt_occluded & evaluation_mask(query_frames, gt_occluded.shape[1], "first")
    squared = np.sum((np.asarray(pred_tracks, np.float64) - np.asarray(gt_tracks, np.float64)) ** 2, axis=-1)
    n_visible = visible.sum()
    with np.errstate(invalid="ignore", divide="ignore"):
        return {
            name: float((visible & (squared < x * x)).sum() / n_visible)
            for name, x in zip(native_metric_names(), NATIVE_THRESHOLDS)
        }


def average_metrics(per_video: Iterable[Mapping[str, float]]) -> dict[str, float]:
    """The benchmark number: the plain mean over videos of each metric."""
    per_video = list(per_video)
    if not per_video:
        raise ValueError("no videos to average")
    return {name: float(np.mean([video[name] for video in per_video])) for name in per_video[0]}
