"""Running trackers on evaluation videos and aggregating TAP-Vid metrics per table row.

A row is a named tracker factory: anything whose product has
`track(frames, reference=r) -> iterator of (frame index, PairFlow on the reference grid)`
(MFT, or an ensemble of two MFTs) can be scored. Two kinds of video are supported:
generated `Scene`s (every reference pixel is a query, exact ground truth) and
`PointTrackVideo`s from TAP-Vid (sparse queries, sampled from the dense result).
Every video is scored with the TAP-Vid metrics and with the native-pixel precision
(`tapvid.native_precision`), in one dict per video.
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np
import torch

from ..coordinates import pixel_grid, sample
from ..types import PairFlow
from .davis import PointTrackVideo
from .scenes import Scene, SceneConfig, generate_scene
from .tapvid import average_metrics, compute_tapvid_metrics, native_precision

if TYPE_CHECKING:
    from ..estimators.registry import EstimatorOptions
    from ..tracking.build import TrackerSpec


class DenseTracker(Protocol):
    """What a row's factory builds: tracks every pixel of the reference frame."""

    def track(self, frames: Sequence[np.ndarray], reference: int = 0) -> Iterator[tuple[int, PairFlow]]: ...


@dataclass
class TrackerRow:
    """One row of the results table.

    base: the flow backend (or ensemble) name; strategy: how flows are combined ('mft',
    'chain', 'direct', or an ensemble's name); make: builds a fresh tracker for one run;
    occlusion_threshold: a point is predicted occluded where occlusion > this. members: for
    a tracker built by tracking.build, one key per MFT it runs (an ensemble's A and B) naming
    everything its results depend on, so that rows running the same MFT share one run of it
    per video (SharedRuns); () for any other tracker.
    """

    base: str
    strategy: str
    make: Callable[[], DenseTracker]
    occlusion_threshold: float
    members: tuple[str, ...] = ()

    @property
    def label(self) -> str:
        return f"{self.base}/{self.strategy}"


@dataclass
class RowResult:
    """Metrics of one row: per video (name -> metric -> fraction) and their mean."""

    base: str
    strategy: str
    per_video: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def mean(self) -> dict[str, float]:
        return average_metrics(self.per_video.values())


def _rows(labelled: Sequence[tuple[str, str, TrackerSpec]], occlusion_threshold: float | None) -> list[TrackerRow]:
    """One row per (base, strategy label, spec). Each spec is built once here, so bad settings
    or missing weights stop the run before it starts; each backend's estimator is built once
    and shared by every row that uses it (the specs share their options)."""
    from ..estimators.registry import build_estimator
    from ..tracking.build import build_tracker, members_of

    built: dict[str, object] = {}

    def make_estimator(name: str, member_options: EstimatorOptions):
        if name not in built:
            built[name] = build_estimator(name, member_options)
        return built[name]

    rows = []
    for base, strategy, spec in labelled:
        tracker = build_tracker(spec, make_estimator)
        # An MFT's results depend on its backend's built options and its own settings only.
        members = tuple(
            repr((name, spec.member_options(name), m.deltas, m.occlusion_threshold, m.fallback, m.padding, m.refine))
            for name, m in zip(spec.members, members_of(tracker))
        )
        make = lambda spec=spec: build_tracker(spec, make_estimator)
        threshold = tracker.occlusion_threshold if occlusion_threshold is None else occlusion_threshold
        rows.append(TrackerRow(base, strategy, make, threshold, members))
    return rows


class SharedRuns:
    """MFT runs that several rows make on the same frames from the same reference, made once.

    An ensemble's strategies run the same two MFTs, and a plain row's MFT may be one of them.
    Between two `start()`s (one video, one reference), the first row to run a member keeps its
    results and the others replay them; they are dropped after the last row that needs them.
    MFT is deterministic, so a replayed run is the run it would have made.
    """

    def __init__(self, rows: Sequence[TrackerRow]):
        self._uses = Counter(key for row in rows for key in row.members)
        self._left: Counter[str] = Counter()
        self._kept: dict[str, list[tuple[int, PairFlow]]] = {}

    def start(self) -> None:
        """A new video or reference: nothing kept applies to it."""
        self._kept.clear()
        self._left = Counter(self._uses)

    def tracker(self, row: TrackerRow) -> DenseTracker:
        """A fresh tracker of `row` whose MFT members are shared with the other rows."""
        from ..tracking.ensemble import Ensemble

        tracker = row.make()
        if not row.members:
            return tracker
        if isinstance(tracker, Ensemble):
            tracker.a, tracker.b = (_Shared(self, key, m) for key, m in zip(row.members, (tracker.a, tracker.b)))
            return tracker
        return _Shared(self, row.members[0], tracker)

    def take(self, key: str) -> list[tuple[int, PairFlow]] | None:
        """The kept results of member `key` for one more row, None when it must run."""
        self._left[key] -= 1
        return self._kept.pop(key, None) if self._left[key] <= 0 else self._kept.get(key)

    def keep(self, key: str, results: list[tuple[int, PairFlow]]) -> None:
        """A finished run of member `key`, kept while rows still to come need it."""
        if self._left[key] > 0:
            self._kept[key] = results


class _Shared:
    """One MFT member of a row, run through SharedRuns."""

    def __init__(self, runs: SharedRuns, key: str, tracker: DenseTracker):
        self.runs, self.key, self.tracker = runs, key, tracker

    @property
    def occlusion_threshold(self) -> float:
        return self.tracker.occlusion_threshold

    def track(self, frames: Sequence[np.ndarray], reference: int = 0) -> Iterator[tuple[int, PairFlow]]:
        kept = self.runs.take(self.key)
        if kept is not None:
            yield from kept
            return
        results = []
        for item in self.tracker.track(frames, reference):
            results.append(item)  # MFT's results are read-only: kept as they are
            yield item
        self.runs.keep(self.key, results)


def mft_rows(
    backends: Sequence[str],
    strategies: Sequence[str],
    options: EstimatorOptions | None = None,
    occlusion_threshold: float | None = None,
    quality: str = "standard",
) -> list[TrackerRow]:
    """Rows of MFT trackers: every backend with every strategy of `tracking.mft.STRATEGIES`,
    each built by tracking.build from its quality preset.

    occlusion_threshold: the cut-off for a predicted occlusion; None = the backend's published
    MFT threshold (also the tracker's selection threshold).
    Raises UsageError for unknown backends or strategies, or missing weights.
    """
    from ..estimators.registry import EstimatorOptions
    from ..tracking.build import TrackerSpec

    options = options or EstimatorOptions()
    specs = [
        (backend, strategy, TrackerSpec(backend=backend, quality=quality, strategy=strategy, options=options))
        for backend in backends
        for strategy in strategies
    ]
    return _rows(specs, occlusion_threshold)


def ensemble_rows(
    pairs: Sequence[str],
    strategies: Sequence[str],
    options: EstimatorOptions | None = None,
    occlusion_threshold: float | None = None,
    quality: str = "standard",
) -> list[TrackerRow]:
    """Rows of ensembles (the paper's Table 3): each 'A+B' with each ensemble strategy.

    A and B are MFT trackers with their backends' published thresholds; A supplies the
    occlusion (B for strategy 'b'), so a point is predicted occluded by that tracker's
    threshold unless `occlusion_threshold` is given. Raises UsageError for a malformed pair,
    an unknown strategy or backend, or missing weights.
    """
    from ..estimators.registry import EstimatorOptions
    from ..tracking.build import TrackerSpec

    options = options or EstimatorOptions()
    specs = [
        TrackerSpec(backend="ensemble", quality=quality, ensemble=pair, ensemble_strategy=strategy, options=options)
        for pair in pairs
        for strategy in strategies
    ]
    return _rows([("+".join(spec.members), spec.ensemble_strategy, spec) for spec in specs], occlusion_threshold)


def scene_name(config: SceneConfig) -> str:
    """'scene-SEED-WxHxT' for procedural textures, 'real-SEED-WxHxT' for textures from a clip."""
    kind = "scene" if config.texture_clip is None else "real"
    return f"{kind}-{config.seed}-{config.width}x{config.height}x{config.n_frames}"


def scene_videos(configs: Iterable[SceneConfig]) -> Iterator[tuple[str, Scene]]:
    """(name, scene) for each config, generated one at a time; names say the texture kind,
    the seed and the size (see `scene_name`)."""
    for config in configs:
        yield scene_name(config), generate_scene(config)


def davis_pairs(videos: Iterable[PointTrackVideo]) -> Iterator[tuple[str, PointTrackVideo]]:
    """(name, video) pairs of prepared TAP-Vid videos, for `run_rows`."""
    for video in videos:
        yield video.name, video


def track_scene(row: TrackerRow, scene: Scene, shared: SharedRuns | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Run the row's tracker over the scene from its reference frame (its members through
    `shared`, started for this scene, when given).

    Returns positions (T, 2, H, W) float32 (pixels, x first, on the reference grid) and
    predicted occlusion (T, H, W) bool (occlusion > the row's threshold).
    """
    t, _, h, w = scene.positions.shape
    grid = pixel_grid(h, w)
    positions = np.empty((t, 2, h, w), np.float32)
    occluded = np.empty((t, h, w), bool)
    done = np.zeros(t, bool)
    tracker = row.make() if shared is None else shared.tracker(row)
    for index, result in tracker.track(list(scene.frames), reference=scene.reference):
        positions[index] = (grid + result.flow.detach().float().cpu()).numpy()
        occluded[index] = (result.occlusion[0].detach().float().cpu() > row.occlusion_threshold).numpy()
        done[index] = True
    if not done.all():
        raise RuntimeError(f"{row.label} did not return frames {np.flatnonzero(~done).tolist()}")
    return positions, occluded


def evaluate_scene(row: TrackerRow, scene: Scene, query_mode: str = "first", shared: SharedRuns | None = None) -> dict[str, float]:
    """TAP-Vid metrics and native-pixel precision of a row on a scene, every reference pixel
    a query. Both are scored in the scene's own pixels (no rescaling to 256 x 256), so at
    256 x 256 `native_within_1` / `_2` equal `pts_within_1` / `_2` in 'first' mode.
    shared: as track_scene's."""
    positions, occluded = track_scene(row, scene, shared)
    t = positions.shape[0]
    n = positions.shape[2] * positions.shape[3]
    as_tracks = lambda p: p.reshape(t, 2, n).transpose(2, 0, 1)  # (T, 2, H, W) -> (N, T, 2)
    queries, gt_occluded = np.full(n, scene.reference), ~scene.visible.reshape(t, n).T
    gt_tracks, pred_tracks = as_tracks(scene.positions), as_tracks(positions)
    metrics = compute_tapvid_metrics(queries, gt_occluded, gt_tracks, occluded.reshape(t, n).T, pred_tracks, query_mode)
    return {**metrics, **native_precision(queries, gt_occluded, gt_tracks, pred_tracks)}


def sample_points(values: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Bilinear samples of a (C, H, W) field at (N, 2) points (pixels, x first, pixel centres
    at integers, edge values beyond the border): (N, C)."""
    return sample(values, points.T, padding="border").T


def track_queries(
    rows: Sequence[TrackerRow], video: PointTrackVideo, query_mode: str = "first"
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Predicted tracks of the video's queries for each row, one dense run per distinct query
    frame, the rows' shared MFT members run once per query frame (SharedRuns).

    In 'first' mode only the frames from the query frame on are tracked (earlier ones are not
    scored); 'strided' tracks both directions from each query frame.
    Returns per row tracks (N, T, 2) float32 in tracker pixels and occluded (N, T) bool; frames
    that were not tracked hold the query point, predicted occluded.
    """
    n, t = video.gt_occluded.shape
    predicted = [(np.repeat(video.query_points[:, None, :], t, axis=1), np.ones((n, t), bool)) for _ in rows]
    frames = list(video.frames)
    shared = SharedRuns(rows)
    for query_frame in np.unique(video.query_frames):
        mine = np.flatnonzero(video.query_frames == query_frame)
        queries = torch.from_numpy(video.query_points[mine])
        start = int(query_frame) if query_mode == "first" else 0
        shared.start()
        for row, (tracks, occluded) in zip(rows, predicted):
            for index, result in shared.tracker(row).track(frames[start:], reference=int(query_frame) - start):
                flow = sample_points(result.flow.detach(), queries).cpu()
                occlusion = sample_points(result.occlusion.detach(), queries)[:, 0].cpu()
                tracks[mine, start + index] = (queries + flow).numpy()
                occluded[mine, start + index] = (occlusion > row.occlusion_threshold).numpy()
    return predicted


def evaluate_video(rows: Sequence[TrackerRow], video: PointTrackVideo, query_mode: str = "first") -> list[dict[str, float]]:
    """TAP-Vid metrics of each row on a prepared TAP-Vid video, positions scored at the metric
    size (256 x 256), and native-pixel precision scored at the tracking size: TAP-Vid DAVIS
    ships its videos already resized, so the resolution the video is tracked at
    (`--davis-size`, 512 x 512 by default) is the only one its pixels have here."""
    scores = []
    for tracks, occluded in track_queries(rows, video, query_mode):
        metrics = compute_tapvid_metrics(
            video.query_frames, video.gt_occluded, video.gt_tracks, occluded, video.to_metric(tracks), query_mode
        )
        native = native_precision(video.query_frames, video.gt_occluded, video.to_tracking(video.gt_tracks), tracks)
        scores.append({**metrics, **native})
    return scores


def run_rows(
    rows: Sequence[TrackerRow],
    videos: Iterable[tuple[str, Scene | PointTrackVideo]],
    query_mode: str = "first",
    progress: Callable[[int, int], None] | None = None,
    n_videos: int | None = None,
) -> list[RowResult]:
    """Score every row on every video; each video is made or loaded once, for all rows.

    videos: (name, video) pairs, e.g. `scene_videos(...)` or `davis_pairs(...)` (made lazily,
    so their number is given as n_videos where progress is wanted);
    progress: progress(done, total) in runs (one row on one video) after each run (a TAP-Vid
    video's rows finish together). Rows that run the same MFT share its run (SharedRuns).
    """
    results = [RowResult(row.base, row.strategy) for row in rows]
    total = len(rows) * (n_videos or 0)
    done = 0
    shared = SharedRuns(rows)

    def report(runs: int) -> None:
        nonlocal done
        done += runs
        if progress is not None:
            progress(done, max(total, done))

    for name, data in videos:
        if isinstance(data, Scene):
            shared.start()
            for row, result in zip(rows, results):
                result.per_video[name] = evaluate_scene(row, data, query_mode, shared)
                report(1)
        else:
            for result, scores in zip(results, evaluate_video(rows, data, query_mode)):
                result.per_video[name] = scores
            report(len(rows))
    return results
