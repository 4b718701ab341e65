"""Several reference frames ("keyframes") of one shot: each tracked through the whole shot
into its own folder, with the two-frame estimates that several references need computed once.

`mft-propagate SOURCE --ref 0,80 --out DIR` runs the ordinary main job (`pipeline.run_track`)
once per reference, into `DIR/ref0000/`, `DIR/ref0080/` (the layout `warp` recognises). A pair
left -> target that the schedules of two references both contain (for instance every pair of
frames after 80 with both ends at or after 80, when 0 and 80 are references) is estimated by
the first run that needs it and kept in memory until its last user has taken it (`SharedPairs`).
All runs read frames through one source (`run_track`'s `frames`): the frames still in its
decoded-frame cache when the next reference starts are not decoded again, and each frame's
content digest is taken once; memory stays flat, so beyond that cache a frame is decoded once
per reference pass. With a pair cache folder (`--cache`, `--resume`) every pair goes through
that cache instead, which all references share on disk.
"""
from __future__ import annotations

import threading
import time
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

from .estimators.registry import EstimatorOptions, build_estimator
from .pipeline.pair_cache import Lookup
from .pipeline.pairs import CachedEstimator, PairCounts, run_cached
from .frames import FrameSource, open_source
from .output.references import check_references, parse_references, reference_folder
from .pipeline import ScaledFrames, TrackConfig, TrackSummary, run_track, shot_frames
from .tracking.schedule import schedule
from .types import Estimator, PairFlow

# Budget of the estimates kept for later references: a 1280x720 pair is 14.7 MB, so this keeps
# about 70 of them; pairs beyond it are estimated again when their next reference needs them.
DEFAULT_SHARED_BYTES = 1 << 30


def shared_uses(config: TrackConfig, references: list[int], frame_numbers: list[int]) -> Counter:
    """(backend, left, target) source frame numbers -> how many of the references' runs
    estimate that pair (each backend of the run with its own MFT gaps)."""
    spec = config.tracker_spec()
    uses: Counter = Counter()
    for backend in dict.fromkeys(spec.members):
        deltas = spec.deltas(backend)
        for reference in references:
            for t, lefts in schedule(len(frame_numbers), frame_numbers.index(reference), deltas):
                uses.update((backend, frame_numbers[left], frame_numbers[t]) for left in lefts)
    return uses


class SharedPairs:
    """Estimates kept in memory between the runs of several references.

    A stand-in for a PairCache under farm.stages.CachedEstimator (same lookup / store): every
    lookup counts one use of the pair; a pair is kept after it is computed only while another
    use is still to come and the store holds less than `budget` bytes, and dropped at its last
    use. A kept pair is served only to frames with the digests it was computed from.
    """

    def __init__(self, uses: Counter, budget: int = DEFAULT_SHARED_BYTES):
        self.remaining = Counter(uses)
        self.budget = budget
        self.held = 0
        self.peak = 0
        self._pairs: dict[tuple[str, int, int], tuple[PairFlow, tuple[bytes, bytes] | None]] = {}
        self._lock = threading.Lock()  # an ensemble's members ask from their own threads

    def lookup(self, backend: str, left: int, target: int, shape=None, frames: tuple[bytes, bytes] | None = None) -> Lookup:
        key = (backend, left, target)
        with self._lock:
            self.remaining[key] -= 1
            kept = self._pairs.get(key)
            if kept is None or (frames is not None and kept[1] != frames):
                return Lookup()
            if self.remaining[key] <= 0:
                self._forget(key)
            return Lookup(kept[0])

    def store(self, backend: str, left: int, target: int, pair: PairFlow, frames: tuple[bytes, bytes] | None = None) -> None:
        key = (backend, left, target)
        size = 4 * pair.flow.numel() * 2  # flow (2 channels) + occlusion + sigma, float32
        with self._lock:
            if self.remaining[key] <= 0 or key in self._pairs or self.held + size > self.budget:
                return
            self._pairs[key] = (PairFlow(pair.flow, pair.occlusion, pair.sigma).to("cpu"), frames)
            self.held += size
            self.peak = max(self.peak, self.held)

    def _forget(self, key: tuple[str, int, int]) -> None:
        pair, _ = self._pairs.pop(key)
        self.held -= 4 * pair.flow.numel() * 2


@dataclass
class KeyframeSummary:
    """What a several-reference run did: one TrackSummary per reference (in order), and the
    pairs estimated (`counts.computed`) and served to a later reference instead (`counts.reused`)."""

    references: list[int]
    runs: list[TrackSummary]
    counts: PairCounts
    elapsed: float


def run_references(
    config: TrackConfig,
    references: list[int],
    progress: Callable[[int, int], None] | None = None,
    cache_dir: Path | None = None,
    budget: int = DEFAULT_SHARED_BYTES,
    source: FrameSource | None = None,
    owned_cache: bool = False,
) -> KeyframeSummary:
    """Track the shot from each of `references` (source frame numbers, increasing, each once)
    into reference_folder(config.out_dir, r); config.reference is ignored.

    Every reference is checked against the shot before anything is written. cache_dir: share
    the pairs through that pair cache (farm.stages.run_cached: kept on disk, reused by a
    resumed run); None shares them in memory (SharedPairs, up to `budget` bytes).
    progress(done, total) counts the frames of all runs together. source: frames already
    open (e.g. an IMAGE batch in a node graph) to track instead of opening config.source,
    which then only names them in the headers (as run_track's `frames`). owned_cache:
    cache_dir is the output folder's own (run_cached's `owned`).
    """
    start = time.perf_counter()
    parse_references(",".join(map(str, references)))  # the same sentences as on the command line
    if source is None:
        source = open_source(config.source, frames=config.frames, start_number=config.start_number)
    numbers = list(source.frame_numbers)
    check_references(references, numbers)
    frames = shot_frames(source, config)
    total = len(numbers) * len(references)
    counts = PairCounts()
    shared = SharedPairs(shared_uses(config, references, numbers), budget)
    built: dict[str, Estimator] = {}

    def estimators(name: str, options: EstimatorOptions, run_frames: ScaledFrames) -> Estimator:
        if name not in built:  # one estimator (and its weights) for all references
            built[name] = build_estimator(name, options)
        return CachedEstimator(shared, name, run_frames, built[name], counts)  # type: ignore[arg-type]

    runs = []
    for k, reference in enumerate(references):
        run_config = replace(config, reference=reference, out_dir=reference_folder(config.out_dir, reference))
        done_before = k * len(numbers)
        step = None if progress is None else (lambda done, _total, base=done_before: progress(base + done, total))
        if cache_dir is not None:
            summary, run_counts = run_cached(run_config, Path(cache_dir), progress=step, frames=frames, owned=owned_cache)
            counts.add(run_counts)
        else:
            summary = run_track(run_config, step, estimators=estimators, frames=frames)
        runs.append(summary)
    return KeyframeSummary(list(references), runs, counts, time.perf_counter() - start)
