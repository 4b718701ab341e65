"""The main job split in two stages that meet in a pair cache.

The pairs stage evaluates the two-frame estimates MFT needs for a range of target frames and
stores them; it is independent per frame, so any number of tasks may run it for any ranges,
in any order, at the same time. The chain stage runs the ordinary pipeline (`run_track`) with
estimators that read those pairs back, so its EXRs carry exactly the values of a
single-process run. The cache and its estimators are the pipeline's (pipeline.pairs): this
module only cuts the job into tasks a farm can distribute.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

from ..errors import UsageError
from ..estimators.registry import EstimatorOptions, backend_refines, build_estimator
from ..frames import open_source
from ..pipeline import ScaledFrames, TrackConfig, TrackSummary, run_track, shot_frames
from ..tracking.build import build_tracker, members_of
from ..tracking.schedule import lefts_for, schedule
from ..pipeline.pair_cache import PairCache
from ..pipeline.pairs import CachedEstimator, PairCounts, fingerprint, member_backends, open_cache
from ..types import Estimator


class PairStage:
    """Computes and stores every pair MFT needs for given target frames of one shot.

    The shot is the whole source (lefts may lie outside any target range); the estimators are
    built once, so one PairStage serves many calls (a Dask worker keeps one per settings).
    """

    def __init__(self, config: TrackConfig, cache_dir: Path, references: Sequence[int] | None = None):
        self.config = config
        self.source = open_source(config.source, start_number=config.start_number)
        # several references (keyframes): a target's pairs are those of every reference, each once
        self.references = [self._index(r, "--ref") for r in (references or [config.reference])]
        self.frames = shot_frames(self.source, config)
        self.cache = PairCache.open(cache_dir, fingerprint(config, self.source), create=True)
        spec = config.tracker_spec()
        members = members_of(build_tracker(spec))
        estimators = {name: member.estimator for name, member in zip(spec.members, members)}  # one per distinct backend
        self.deltas = {name: spec.deltas(name) for name in estimators}  # each backend's own MFT gaps
        self.estimators = [CachedEstimator(self.cache, name, self.frames, inner) for name, inner in estimators.items()]

    def _index(self, number: int, what: str) -> int:
        numbers = self.source.frame_numbers
        if number not in numbers:
            raise UsageError(
                f"{what} {number} is outside the shot, whose frames are {numbers[0]}-{numbers[-1]}; choose a frame in that range."
            )
        return numbers.index(number)

    def run(self, targets: Sequence[int], progress: Callable[[int, int], None] | None = None) -> PairCounts:
        """Make sure every pair of the given target frames (source frame numbers) is stored;
        progress(done, total) after each target. Returns what was computed now and what was reused."""
        counts = PairCounts()
        for estimator in self.estimators:  # keys stay full-source indices, so no reset between calls
            estimator.counts = counts
        for done, number in enumerate(targets, start=1):
            t = self._index(number, "target frame")
            for estimator in self.estimators:
                deltas = self.deltas[estimator.backend]
                lefts = list(dict.fromkeys(left for r in self.references if r != t for left in lefts_for(t, r, deltas)))
                # Decoded also when every pair is cached: only the frames' digests tell whether they still hold.
                estimator.pairs([(left, self.frames[left]) for left in lefts], (t, self.frames[t]))
            if progress:
                progress(done, len(targets))
        return counts


def target_frames(config: TrackConfig, frames: tuple[int, int] | None, references: Sequence[int] | None = None) -> list[int]:
    """The source frame numbers of the target frames in frames=(A, B) (inclusive; None: the
    whole source) that need pairs: all but the reference (with several `references`, each is a
    target of the others, so all). UsageError outside the source."""
    numbers = open_source(config.source, start_number=config.start_number).frame_numbers
    first, last = frames if frames is not None else (numbers[0], numbers[-1])
    if first < numbers[0] or last > numbers[-1]:
        raise UsageError(
            f"--frames {first}-{last} is outside {config.source}, whose frames are {numbers[0]}-{numbers[-1]}; choose frames in that range."
        )
    references = list(references or [config.reference])
    return [n for n in numbers if first <= n <= last and references != [n]]


def compute_pairs(
    config: TrackConfig,
    cache_dir: Path,
    frames: tuple[int, int] | None = None,
    progress: Callable[[int, int], None] | None = None,
    references: Sequence[int] | None = None,
) -> PairCounts:
    """The pairs stage in this process: every pair of the target frames frames=(A, B) (source
    frame numbers, inclusive; None: all) stored in cache_dir, for config.reference or for each
    of `references` (a pair two references need is estimated once); progress(done, total) in targets."""
    targets = target_frames(config, frames, references)
    return PairStage(config, cache_dir, references).run(targets, progress)


def missing_pairs(config: TrackConfig, cache: PairCache) -> list[tuple[str, int, int]]:
    """(backend, left, target) source frame numbers of the pairs the run of `config` needs that
    `cache` lacks, backend by backend, each in MFT's order."""
    shot = open_source(config.source, frames=config.frames, start_number=config.start_number)
    numbers = shot.frame_numbers
    if config.reference not in numbers:
        raise UsageError(
            f"--ref {config.reference} is outside the shot, whose frames are {numbers[0]}-{numbers[-1]}; choose a frame in that range."
        )
    spec = config.tracker_spec()
    reference = numbers.index(config.reference)
    return [
        (backend, numbers[left], numbers[t])
        for backend in member_backends(config)
        for t, lefts in schedule(len(shot), reference, spec.deltas(backend))
        for left in lefts
        if not cache.has(backend, numbers[left], numbers[t])
    ]


def chain(config: TrackConfig, cache_dir: Path, progress: Callable[[int, int], None] | None = None) -> TrackSummary:
    """The chain stage: MFT over the pairs in cache_dir, EXRs written as `run_track` writes them.

    Checks first that every pair is there; a missing one is a UsageError that names the pair
    and the frames to run the pairs stage for. No estimator (nor its weights) is loaded.
    """
    cache = open_cache(config, cache_dir, create=False)
    missing = missing_pairs(config, cache)
    if missing:
        _, left, target = missing[0]
        targets = sorted({t for _, _, t in missing})
        raise UsageError(
            f"pair {left}->{target} is not in the cache {cache_dir}; run the pairs stage for frames {targets[0]}-{targets[-1]} first."
        )

    def reader(name: str, options: EstimatorOptions, frames: ScaledFrames) -> Estimator:
        # Refinement against the reference follows the chain, so it runs here; only backends
        # that refine are built, and they need no weights.
        refiner = build_estimator(name, options) if backend_refines(name) else None
        return CachedEstimator(cache, name, frames, refiner=refiner)

    return run_track(config, progress, estimators=reader)
