"""The main job wired together: frames -> estimator -> MFT -> per-frame EXRs.

Stages run concurrently so that the end-to-end time approaches the slowest stage instead of
the sum: a background thread decodes frames and evaluates the pairs MFT will ask for next
(in MFT's own schedule order), the calling thread chains and selects, and a small pool
brings each result to the source resolution, computes its STMap and writes the EXR. Every
hand-over is a bounded queue, so memory stays flat whatever the shot length.
"""
from __future__ import annotations

import hashlib
import json
import math
import queue
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterator, Sequence

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from .errors import UsageError
from .estimators.registry import EstimatorOptions
from .frames import FrameSource, open_source
from .frames.base import FrameCache as RecentFrames
from .frames.base import frame_digest
from .output.atomic import NAME_MAX
from .output.exr import frame_path, read_frame, write_frame
from .output.folder import claim_output, refuse_input_folder
from .output.frame import FlowFrame, FrameInfo
from .tracking.build import TrackerSpec, build_tracker, members_of
from .tracking.ensemble import Ensemble, EnsembleFlow
from .tracking.mft import MFT, schedule
from .types import Estimator, PairFlow


@dataclass
class TrackConfig:
    """One run of the main job.

    reference: the reference frame as a source frame number (video: decode order from
        start_number, default 0; sequences: the numbers in the file names).
    frames: (A, B) source frame numbers, inclusive; None = the whole shot.
    quality: 'draft' | 'standard' | 'best', the backends' presets (tracking.build).
    scale: estimate at this fraction of the source resolution (and of a backend's working
        resolution cap); the EXRs still describe the source resolution (flows scaled accordingly).
    occlusion_threshold: None = the backend's published threshold.
    strategy: 'mft' (MFT's logarithmic deltas), 'direct' (reference -> each frame) or
        'chain' (consecutive flows), all through the same tracker.
    overlap: run decoding+estimation, chaining and writing concurrently.
    backend 'ensemble': two MFT trackers, `ensemble` = 'A+B' (A: occlusion, B: position),
        combined by `ensemble_strategy` (see tracking/ensemble.py); occlusion_threshold then
        applies to A.
    resume: an existing output folder is fine without `overwrite`, and frames whose EXR
        already reads back complete and from this run's settings are not written again.
    """

    source: Path
    reference: int
    out_dir: Path
    backend: str = "classical"
    quality: str = "standard"
    frames: tuple[int, int] | None = None
    start_number: int | None = None
    scale: float = 1.0
    device: str = "auto"
    precision: str = "fp32"
    weights_dir: Path | None = None
    occlusion_threshold: float | None = None
    strategy: str = "mft"
    overwrite: bool = False
    overlap: bool = True
    compression: str = "zip"
    ensemble: str = "raft+roma"
    ensemble_strategy: str = "selective"
    backend_options: dict = field(default_factory=dict)
    resume: bool = False


    def tracker_spec(self) -> TrackerSpec:
        """The tracker this run uses."""
        options = EstimatorOptions(
            device=self.device, precision=self.precision, weights_dir=self.weights_dir, scale=self.scale, extra=dict(self.backend_options)
        )
        return TrackerSpec(
            backend=self.backend,
            quality=self.quality,
            strategy=self.strategy,
            occlusion_threshold=self.occlusion_threshold,
            ensemble=self.ensemble,
            ensemble_strategy=self.ensemble_strategy,
            options=options,
        )


# Builds one backend's estimator for a shot: (backend name, options, the shot's frames as
# estimated). The farm stages pass one that serves pairs from a pair cache keyed by the shot's
# frame numbers and the frames' content digests.
EstimatorFactory = Callable[[str, EstimatorOptions, "ScaledFrames"], Estimator]

# Frames smaller than this on either side (after --scale) give optical flow nothing to work on,
# and OpenCV's DIS fails or crashes on them.
MIN_ESTIMATION_SIDE = 16


@dataclass
class TrackSummary:
    """What a run did, for the CLI's closing lines and for benchmarks (seconds per stage are
    summed over the stage's own thread, so with overlap they add up to more than `elapsed`)."""

    frames_written: int
    elapsed: float
    mean_occluded: float
    out_dir: Path
    stage_seconds: dict[str, float]
    frames_skipped: int = 0


def estimation_size(source: FrameSource, scale: float) -> tuple[int, int]:
    """(height, width) the frames of `source` are estimated at with --scale `scale`;
    UsageError for a scale outside (0, 1] or a size too small to estimate flow on."""
    if not scale > 0 or scale > 1:
        raise UsageError(f"--scale {scale} must be in (0, 1]; 1 estimates at the source resolution.")
    height, width = max(1, round(source.height * scale)), max(1, round(source.width * scale))
    if min(height, width) < MIN_ESTIMATION_SIDE:
        shrunk = f", at --scale {scale} {width}x{height}," if scale != 1 else ""
        raise UsageError(
            f"the frames of {source.path} are {source.width}x{source.height}{shrunk} too small to track: optical flow needs "
            f"at least {MIN_ESTIMATION_SIDE} pixels a side, so use a larger --scale or larger frames."
        )
    return height, width


class ScaledFrames(Sequence[np.ndarray]):
    """A frame source resized for estimation, safe to read from several threads.

    Keeps the most recently read `capacity` frames, which covers MFT's window of lefts, so the
    chaining thread finds the frames the estimation thread has just decoded. The size is
    checked (estimation_size) on construction. digest(i) is the content digest of source frame
    i, taken when it is first decoded.
    """

    def __init__(self, source: FrameSource, scale: float, capacity: int = 40):
        self.source = source
        self.scale = scale
        self.height, self.width = estimation_size(source, scale)
        self.decode_seconds = 0.0
        self._frames = RecentFrames(capacity)
        self._digests: dict[int, bytes] = {}
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self.source)

    def __getitem__(self, index: int) -> np.ndarray:  # type: ignore[override]
        with self._lock:
            cached = self._frames.get(index)
            if cached is not None:
                return cached
            start = time.perf_counter()
            image = self.source[index]
            if index not in self._digests:
                self._digests[index] = frame_digest(image)
            if (self.height, self.width) != image.shape[:2]:
                image = cv2.resize(image, (self.width, self.height), interpolation=cv2.INTER_AREA)
            self.decode_seconds += time.perf_counter() - start
            self._frames.put(index, image)
            return image

    def digest(self, index: int) -> bytes:
        """The content digest (frames.base.frame_digest) of source frame `index`."""
        with self._lock:
            known = self._digests.get(index)
        if known is None:
            self[index]
            known = self._digests[index]
        return known


class ContentDigests:
    """For each tracked frame, a digest of the decoded frames its result depends on: the
    frames from the reference through it (MFT's lefts always lie between the two)."""

    def __init__(self, frames: ScaledFrames, reference: int):
        self.frames = frames
        self.reference = reference
        self._chained: dict[int, bytes] = {}

    def __call__(self, index: int) -> str:
        if self.reference not in self._chained:
            self._chained[self.reference] = self._link(b"", self.reference)
        step = 1 if index > self.reference else -1
        known = index
        while known not in self._chained:
            known -= step
        while known != index:
            known += step
            self._chained[known] = self._link(self._chained[known - step], known)
        return self._chained[index].hex()

    def _link(self, previous: bytes, index: int) -> bytes:
        return hashlib.blake2b(previous + self.frames.digest(index), digest_size=16).digest()


class _Stop(Exception):
    """Raised in the estimation thread when the run is abandoned."""


class PairPrefetcher:
    """Evaluates MFT's pairs in `plan` order, ahead of the tracker in a background thread
    (`threaded`) or on demand in the tracker's thread.

    `plan` is MFT's schedule: each tracked frame with its lefts in candidate order. At most
    `depth` frames' pairs wait ready. It serves the tracker through the PairEstimator protocol;
    the images the tracker passes are the same frames, so only their keys are used.
    estimate_seconds is the estimator's own time, wait_seconds the time the tracker waited.
    """

    def __init__(
        self,
        estimator: Estimator,
        frames: Sequence[np.ndarray],
        plan: list[tuple[int, list[int]]],
        threaded: bool = True,
        depth: int = 2,
    ):
        self.estimator = estimator
        self.frames = frames
        self.plan = plan
        self.threaded = threaded
        self.estimate_seconds = 0.0
        self.wait_seconds = 0.0
        self._depth = depth
        self._ready: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._steps: Iterator[tuple[int, list[int], list[PairFlow]]] = iter(())
        if hasattr(estimator, "refine"):  # runs in the tracker's thread, on the estimator itself
            self.refine = estimator.refine

    def reset(self) -> None:
        self.close()
        self._stop.clear()
        self._steps = self._evaluate()
        if self.threaded:
            self._ready = queue.Queue(maxsize=self._depth)
            self._thread = threading.Thread(target=self._work, name="mft-estimation", daemon=True)
            self._thread.start()

    def _evaluate(self) -> Iterator[tuple[int, list[int], list[PairFlow]]]:
        if hasattr(self.estimator, "reset"):
            self.estimator.reset()
        for target, lefts in self.plan:
            if not lefts:  # the reference itself: its identity needs no estimate
                continue
            sources = [(left, self.frames[left]) for left in lefts]
            image = self.frames[target]
            start = time.perf_counter()
            if hasattr(self.estimator, "pairs"):
                flows = self.estimator.pairs(sources, (target, image))
            else:
                flows = [self.estimator(source, image) for _, source in sources]
            self.estimate_seconds += time.perf_counter() - start
            yield target, lefts, flows

    def _put(self, item) -> None:
        while not self._stop.is_set():
            try:
                self._ready.put(item, timeout=0.1)
                return
            except queue.Full:
                continue
        raise _Stop

    def _work(self) -> None:
        try:
            for step in self._steps:
                self._put(step)
        except _Stop:
            return
        except BaseException as exc:  # handed to the tracker's thread, which re-raises it
            try:
                self._put(exc)
            except _Stop:
                return

    def pairs(self, sources: Sequence[tuple[int, np.ndarray]], target: tuple[int, np.ndarray]) -> list[PairFlow]:
        start = time.perf_counter()
        item = self._ready.get() if self.threaded else next(self._steps)
        self.wait_seconds += time.perf_counter() - start
        if isinstance(item, BaseException):
            raise item
        planned_target, planned_lefts, flows = item
        asked = [key for key, _ in sources]
        if planned_target != target[0] or planned_lefts != asked:
            raise RuntimeError(f"tracker asked for pairs {asked} -> {target[0]}, plan had {planned_lefts} -> {planned_target}")
        return flows

    def __call__(self, source: np.ndarray, target: np.ndarray) -> PairFlow:
        return self.estimator(source, target)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None


def to_source_resolution(result: PairFlow, height: int, width: int) -> PairFlow:
    """A result computed on a scaled grid, brought to the (height, width) source grid.

    Pixel centres map as x_src = (x_est + 0.5) / sx - 0.5 with sx = W_est / W (bilinear
    resampling with align_corners=False does exactly this), so a displacement of f estimation
    pixels is f / sx source pixels; sigma scales the same way. Positions that leave the
    source frame get occlusion 1, as MFT does on its own grid.
    """
    h, w = result.height, result.width
    if (h, w) == (height, width):
        return result
    sx, sy = w / width, h / height
    stacked = torch.cat([result.flow, result.occlusion, result.sigma])[None]
    up = F.interpolate(stacked, size=(height, width), mode="bilinear", align_corners=False)[0]
    flow = up[:2] / torch.tensor([sx, sy], dtype=up.dtype, device=up.device)[:, None, None]
    occlusion = up[2:3].clamp_(0.0, 1.0)
    sigma = up[3:4] / math.sqrt(sx * sy)
    ys, xs = torch.meshgrid(
        torch.arange(height, dtype=flow.dtype, device=flow.device),
        torch.arange(width, dtype=flow.dtype, device=flow.device),
        indexing="ij",
    )
    x, y = xs + flow[0], ys + flow[1]
    outside = (x < 0) | (x > width - 1) | (y < 0) | (y > height - 1)
    occlusion[0][outside] = 1.0
    return PairFlow(flow.contiguous(), occlusion, sigma.contiguous())


def _with_position_source(scaled: PairFlow, original: PairFlow) -> PairFlow:
    """An ensemble's per-pixel tracker choice carried onto the scaled result (nearest: it is a label)."""
    source = getattr(original, "position_source", None)
    if source is None:
        return scaled
    if source.shape[-2:] != scaled.flow.shape[-2:]:
        source = F.interpolate(source[None], size=scaled.flow.shape[-2:], mode="nearest")[0]
    return EnsembleFlow(scaled.flow, scaled.occlusion, scaled.sigma, source)


def _frame_index(source: FrameSource, frame_number: int, what: str) -> int:
    numbers = list(source.frame_numbers)
    if frame_number not in numbers:
        raise UsageError(
            f"{what} {frame_number} is outside the shot, whose frames are {numbers[0]}-{numbers[-1]}; choose a frame in that range."
        )
    return numbers.index(frame_number)


def run_info(config: TrackConfig, spec: TrackerSpec, source: FrameSource, reference: int, occlusion_threshold: float) -> FrameInfo:
    """The header of this run's output files (the reference frame's; others differ in frame
    and content_digest): every setting that changes the output."""
    numbers = source.frame_numbers
    number = int(numbers[reference])
    settings = {name: spec.member_options(name).extra for name in dict.fromkeys(spec.members)}
    return FrameInfo(
        frame=number,
        reference_frame=number,
        backend=spec.label,
        source=str(config.source),
        occlusion_threshold=occlusion_threshold,
        quality=config.quality,
        strategy=config.strategy,
        scale=config.scale,
        precision=config.precision,
        frame_range=f"{numbers[0]}-{numbers[-1]}",
        backend_settings=json.dumps(settings, sort_keys=True, default=str),
    )


def run_track(
    config: TrackConfig,
    progress: Callable[[int, int], None] | None = None,
    estimators: EstimatorFactory | None = None,
    source: FrameSource | None = None,
) -> TrackSummary:
    """Track every pixel of the reference frame through the shot and write one EXR per frame.

    Everything is checked before the output folder is touched: the source, the reference, the
    frame size, the settings and the weights; the output folder may not hold the source, and
    is held by one run at a time (output.folder). progress(done, total) is called after each
    written (or, with config.resume, kept) frame. estimators: builds each backend's estimator
    for the shot's frames; default build_estimator. source: frames already open (e.g. held by
    a node graph) to track instead of opening config.source, which then only names them in
    the headers; config.frames and start_number do not apply to it.
    """
    if source is None:
        source = open_source(config.source, frames=config.frames, start_number=config.start_number)
    reference = _frame_index(source, config.reference, "--ref")
    frames = ScaledFrames(source, config.scale)
    refuse_input_folder(config.out_dir, source.files)
    longest = frame_path(config.out_dir, source.name, max(source.frame_numbers)).name
    if len(longest.encode()) > NAME_MAX:
        raise UsageError(f"the output file names ({longest}) are longer than file systems allow; rename the source to a shorter name.")
    spec = config.tracker_spec()
    if estimators is None:
        tracker = build_tracker(spec)
    else:
        tracker = build_tracker(spec, lambda name, options: estimators(name, options, frames))
    members = members_of(tracker)
    info = run_info(config, spec, source, reference, tracker.occlusion_threshold)
    with claim_output(config.out_dir, source.name, info, overwrite=config.overwrite, resume=config.resume):
        return _track(config, source, frames, reference, tracker, members, info, progress)


def _track(
    config: TrackConfig,
    source: FrameSource,
    frames: ScaledFrames,
    reference: int,
    tracker: MFT | Ensemble,
    members: list[MFT],
    info: FrameInfo,
    progress: Callable[[int, int], None] | None,
) -> TrackSummary:
    """The run itself, once everything is checked and the output folder is held."""
    start = time.perf_counter()
    drivers = []
    for member in members:
        plan = schedule(len(frames), reference, member.deltas)
        member.estimator = PairPrefetcher(member.estimator, frames, plan, threaded=config.overlap)
        drivers.append(member.estimator)
    writer = _Writer(config, source, info, ContentDigests(frames, reference), workers=2 if config.overlap else 0)
    chain_seconds = 0.0
    try:
        results: Iterator[tuple[int, PairFlow]] = tracker.track(frames, reference=reference)
        while True:
            t0 = time.perf_counter()
            item = next(results, None)
            chain_seconds += time.perf_counter() - t0
            if item is None:
                break
            writer.submit(*item)
            for _ in writer.collect():
                if progress:
                    progress(writer.done, len(frames))
        for _ in writer.collect(wait=True):
            if progress:
                progress(writer.done, len(frames))
    finally:
        for driver in drivers:
            driver.close()
        writer.shutdown()
    stages = {
        "decode": frames.decode_seconds,
        "estimation": sum(d.estimate_seconds for d in drivers),
        "chaining": chain_seconds - sum(d.wait_seconds for d in drivers),
        "writing": writer.seconds,
    }
    return TrackSummary(
        frames_written=writer.done,
        elapsed=time.perf_counter() - start,
        mean_occluded=writer.occluded_sum / max(1, writer.done - 1),
        out_dir=config.out_dir,
        stage_seconds=stages,
        frames_skipped=writer.skipped,
    )


class _Writer:
    """Brings results to source resolution, computes the STMap and writes the EXR, on a pool
    of `workers` threads (0: in the calling thread), at most 2 * workers + 2 frames in flight."""

    def __init__(self, config: TrackConfig, source: FrameSource, info: FrameInfo, digests: ContentDigests, workers: int):
        self.config = config
        self.source = source
        self.info = info
        self.digests = digests
        self.pool = ThreadPoolExecutor(workers, thread_name_prefix="mft-writer") if workers else None
        self.limit = 2 * workers + 1
        self.pending: list[Future] = []
        self.done = 0
        self.skipped = 0
        self.occluded_sum = 0.0
        self.seconds = 0.0
        self._lock = threading.Lock()

    def _write(self, index: int, result: PairFlow, info: FrameInfo) -> None:
        start = time.perf_counter()
        number = info.frame
        path = frame_path(self.config.out_dir, self.source.name, number)
        kept = self._finished(path, info) if self.config.resume else None
        frame = kept
        if frame is None:
            result = _with_position_source(to_source_resolution(result, self.source.height, self.source.width), result)
            frame = FlowFrame.from_result(result, info)
            write_frame(path, frame, compression=self.config.compression)
        occluded = float((frame.result.occlusion > self.info.occlusion_threshold).float().mean())
        with self._lock:
            self.seconds += time.perf_counter() - start
            self.skipped += kept is not None
            if number != self.info.reference_frame:
                self.occluded_sum += occluded

    def _finished(self, path: Path, info: FrameInfo) -> FlowFrame | None:
        """The frame already at `path` when it reads back complete and was written with `info`'s
        settings from the same frames (by an earlier, interrupted run of this job); None when it
        must be written."""
        if not path.is_file():
            return None
        try:
            frame = read_frame(path)
        except UsageError:
            return None
        size_matches = (frame.height, frame.width) == (self.source.height, self.source.width)
        return frame if size_matches and replace(frame.info, version=info.version) == info else None

    def submit(self, index: int, result: PairFlow) -> None:
        """Queues one frame (in tracking order), first waiting while `limit` frames are in flight."""
        info = replace(self.info, frame=int(self.source.frame_numbers[index]), content_digest=self.digests(index))
        if self.pool is None:
            self._write(index, result, info)
            self.pending.append(_finished())
            return
        if len(self.pending) >= self.limit:
            self.pending[0].exception()  # waits for the oldest; collect() pops it and re-raises
        self.pending.append(self.pool.submit(self._write, index, result, info))

    def collect(self, wait: bool = False) -> Iterator[None]:
        """Yields once per frame finished since the last call; re-raises a writer's error."""
        while self.pending and (wait or self.pending[0].done()):
            self.pending.pop(0).result()
            self.done += 1
            yield None

    def shutdown(self) -> None:
        if self.pool is not None:
            for future in self.pending:
                future.cancel()
            self.pool.shutdown(wait=True)


def _finished() -> Future:
    future: Future = Future()
    future.set_result(None)
    return future
