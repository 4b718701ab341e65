"""The run: everything checked, then frames -> prefetched pairs -> tracker -> writer.

Stages run concurrently so that the end-to-end time approaches the slowest stage instead of
the sum: a background thread decodes frames and evaluates the pairs MFT will ask for next
(in MFT's own schedule order), the calling thread chains and selects, and a small pool
brings each result to the source resolution, computes its STMap and writes the EXR. Every
hand-over is a bounded queue, so memory stays flat whatever the shot length.
"""
from __future__ import annotations

import time
from typing import Callable, Iterator

from ..errors import UsageError
from ..frames import FrameSource, open_source
from ..output.atomic import NAME_MAX
from ..output.exr import frame_path, layer_names
from ..output.folder import claim_output, refuse_input_folder
from ..output.frame import FrameInfo
from ..estimators.registry import EstimatorOptions, build_estimator
from ..tracking.build import build_tracker
from ..tracking.ensemble import Ensemble
from ..tracking.mft import MFT, schedule
from ..types import PairFlow
from .config import EstimatorFactory, TrackConfig, TrackSummary, run_info
from .frames import ContentDigests, ScaledFrames, frame_index, shot_frames
from .prefetch import PairPrefetcher
from .writer import FrameWriter


def run_track(
    config: TrackConfig,
    progress: Callable[[int, int], None] | None = None,
    estimators: EstimatorFactory | None = None,
    frames: ScaledFrames | None = None,
) -> TrackSummary:
    """Track every pixel of the reference frame through the shot and write one EXR per frame.

    Everything is checked before the output folder is touched: the source, the reference, the
    frame size, the settings and the weights; the output folder may not hold the source, and
    is held by one run at a time (output.folder). progress(done, total) is called after each
    written (or, with config.resume, kept) frame. estimators: builds each backend's estimator
    for the shot's frames; default build_estimator. frames: the shot as the tracker works on
    it (shot_frames of a source: config's, opened with its frame range and start number, or
    one already open, e.g. held by a node graph, which config.source then only names in the
    headers), to share decoded frames and digests between runs; None opens config.source.
    """
    layer_names(",".join(config.layers))
    source = frames.source if frames is not None else open_source(config.source, frames=config.frames, start_number=config.start_number)
    reference = frame_index(source, config.reference, "--ref")
    spec = config.tracker_spec()
    spec.validate()
    frames = frames if frames is not None else shot_frames(source, config)
    refuse_input_folder(config.out_dir, source.files)
    longest = frame_path(config.out_dir, source.name, max(source.frame_numbers)).name
    if len(longest.encode()) > NAME_MAX:
        raise UsageError(f"the output file names ({longest}) are longer than file systems allow; rename the source to a shorter name.")
    drivers: list[PairPrefetcher] = []

    def prefetched(name: str, options: EstimatorOptions) -> PairPrefetcher:
        inner = build_estimator(name, options) if estimators is None else estimators(name, options, frames)
        plan = schedule(len(frames), reference, spec.deltas(name))
        drivers.append(PairPrefetcher(inner, frames, plan, threaded=config.overlap))
        return drivers[-1]

    tracker = build_tracker(spec, prefetched)
    info = run_info(config, spec, source, reference, tracker.occlusion_threshold)
    with claim_output(config.out_dir, source.name, info, overwrite=config.overwrite, resume=config.resume):
        return _track(config, source, frames, reference, tracker, drivers, info, progress)


def _track(
    config: TrackConfig,
    source: FrameSource,
    frames: ScaledFrames,
    reference: int,
    tracker: MFT | Ensemble,
    drivers: list[PairPrefetcher],
    info: FrameInfo,
    progress: Callable[[int, int], None] | None,
) -> TrackSummary:
    """The run itself, once everything is checked and the output folder is held; `drivers`
    are the tracker's estimators (prefetchers in its members' schedule order)."""
    start = time.perf_counter()
    writer = FrameWriter(
        config.out_dir,
        source,
        info,
        ContentDigests(frames, reference),
        workers=2 if config.overlap else 0,
        compression=config.compression,
        resume=config.resume,
    )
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
        writing_cpu_seconds=writer.cpu_seconds,
    )
