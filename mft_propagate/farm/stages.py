"""The main job split in two stages that meet in a pair cache.

The pairs stage evaluates the two-frame estimates MFT needs for a range of target frames and
stores them; it is independent per frame, so any number of tasks may run it for any ranges,
in any order, at the same time. The chain stage runs the ordinary pipeline (`run_track`) with
estimators that read those pairs back, so its EXRs carry exactly the values of a
single-process run. A resumed run (`--resume`) is the single-process run with the same cache
underneath: pairs found there are reused, missing ones computed and stored.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..errors import UsageError
from ..estimators.registry import EstimatorOptions, backend_refines, build_estimator
from ..frames import FrameSource, open_source
from ..output.atomic import remove_stale_temporaries
from ..pipeline import ScaledFrames, TrackConfig, TrackSummary, run_track, shot_frames
from ..tracking.build import build_tracker, members_of
from ..tracking.schedule import lefts_for, schedule
from ..types import Estimator, PairFlow
from .pair_cache import PairCache


@dataclass
class PairCounts:
    """What a pairs stage did: pairs estimated now, and pairs found already in the cache.

    replaced: how many of the computed pairs replace a cached one that was unusable (damaged,
    of another shape, non-finite, or made from frames that have changed since); problem: what
    was wrong with the first of them.
    """

    computed: int = 0
    reused: int = 0
    replaced: int = 0
    problem: str | None = None

    def add(self, other: "PairCounts") -> None:
        self.computed += other.computed
        self.reused += other.reused
        self.replaced += other.replaced
        self.problem = self.problem or other.problem

    def warning(self) -> str | None:
        """The sentence that reports replaced pairs, or None when there were none."""
        if not self.replaced:
            return None
        return f"{self.replaced} cached pair(s) were unusable and were computed again (the first {self.problem})."


def member_backends(config: TrackConfig) -> list[str]:
    """The backends whose pairs a run needs: one, or the distinct members of an ensemble."""
    return list(dict.fromkeys(config.tracker_spec().members))


def fingerprint(config: TrackConfig, source: FrameSource) -> dict:
    """The settings that change pair results, for the cache manifest.

    source: the whole shot (opened without a frame range). The reference, the strategy, the
    frame range and the occlusion threshold are not in it: they change which pairs a run
    needs, never a pair's values, so one cache serves them all. The device is not in it
    either, so that a farm may mix machines (GPU and CPU results agree to rounding). Nor is the
    source's content: each pair carries the digests of the two decoded frames it was computed
    from (pair_cache), which tells exactly which pairs a re-rendered source invalidates without
    reading the whole shot whenever a task opens the cache.
    """
    spec = config.tracker_spec()
    return {
        "source": str(Path(source.path).resolve()),
        "frame_count": len(source),
        "first_frame": int(source.frame_numbers[0]),
        "size": [source.width, source.height],
        "backends": member_backends(config),
        # each backend's settings as built: its quality preset with the user's options on top
        "settings": {name: spec.member_options(name).extra for name in spec.members},
        "precision": config.precision,
        "scale": config.scale,
    }


def open_cache(config: TrackConfig, folder: Path, create: bool) -> PairCache:
    """The pair cache in `folder` for this run's settings (see PairCache.open)."""
    whole = open_source(config.source, start_number=config.start_number)
    return PairCache.open(folder, fingerprint(config, whole), create=create)


class CachedEstimator:
    """A PairEstimator that serves pairs of one backend from a PairCache.

    Keys are indices into `frames`, the shot being tracked as estimated; the cache is keyed by
    their source frame numbers, and a stored pair is used only when it is usable and was
    computed from frames with the same content digests as these. With `inner`, missing and
    unusable pairs are estimated by it and stored; without, either is a UsageError. Pairs are
    returned on `inner.device` (CPU when there is none). counts tallies what was computed,
    reused and replaced. `refine` (RefiningEstimator) is that of `refiner`, else of `inner`,
    when it has one: it depends on the chained result, so it is never cached.
    """

    def __init__(
        self,
        cache: PairCache,
        backend: str,
        frames: ScaledFrames,
        inner: Estimator | None = None,
        counts: PairCounts | None = None,
        refiner: Estimator | None = None,
    ):
        self.cache = cache
        self.backend = backend
        self.frames = frames
        self.inner = inner
        self.counts = counts if counts is not None else PairCounts()
        self.device = getattr(inner, "device", getattr(refiner, "device", "cpu"))
        refining = refiner if refiner is not None else inner
        if hasattr(refining, "refine"):
            self.refine = refining.refine

    def reset(self) -> None:
        if hasattr(self.inner, "reset"):
            self.inner.reset()

    def __call__(self, source: np.ndarray, target: np.ndarray) -> PairFlow:
        if self.inner is None:
            raise TypeError("a pair-cache reader serves keyed pairs only; call pairs(sources, target)")
        return self.inner(source, target)

    def pairs(self, sources: Sequence[tuple[int, np.ndarray]], target: tuple[int, np.ndarray]) -> list[PairFlow]:
        """left -> target for each (key, image) in sources, from the cache where stored."""
        numbers = self.frames.source.frame_numbers
        number = numbers[target[0]]
        shape = (self.frames.height, self.frames.width)
        digests = [(self.frames.digest(key), self.frames.digest(target[0])) for key, _ in sources]
        looked = [self.cache.lookup(self.backend, numbers[key], number, shape, d) for (key, _), d in zip(sources, digests)]
        missing = [i for i, found in enumerate(looked) if found.pair is None]
        unusable = [i for i in missing if looked[i].problem is not None]
        self.counts.reused += len(sources) - len(missing)
        if missing and self.inner is None:
            first = (unusable or missing)[0]
            left, problem = numbers[sources[first][0]], looked[first].problem
            if problem is None:
                raise UsageError(
                    f"pair {left}->{number} is not in the cache {self.cache.folder}; run the pairs stage for frames {number}-{number} first."
                )
            raise UsageError(
                f"pair {left}->{number} in the cache {self.cache.folder} {problem}; run the pairs stage for frames {number}-{number} again."
            )
        found = [lookup.pair for lookup in looked]
        if missing:
            wanted = [sources[i] for i in missing]
            if hasattr(self.inner, "pairs"):
                computed = self.inner.pairs(wanted, target)
            else:
                computed = [self.inner(image, target[1]) for _, image in wanted]
            for i, pair in zip(missing, computed):
                self.cache.store(self.backend, numbers[sources[i][0]], number, pair, digests[i])
                found[i] = pair
            self.counts.computed += len(missing)
            self.counts.replaced += len(unusable)
            if unusable and self.counts.problem is None:
                first = unusable[0]
                self.counts.problem = f"pair {numbers[sources[first][0]]}->{number} {looked[first].problem}"
        return [pair.to(self.device) for pair in found]


class PairStage:
    """Computes and stores every pair MFT needs for given target frames of one shot.

    The shot is the whole source (lefts may lie outside any target range); the estimators are
    built once, so one PairStage serves many calls (a Dask worker keeps one per settings).
    """

    def __init__(self, config: TrackConfig, cache_dir: Path):
        self.config = config
        self.source = open_source(config.source, start_number=config.start_number)
        self.reference = self._index(config.reference, "--ref")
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

    def run(self, targets: Sequence[int], progress: Callable[[int], None] | None = None) -> PairCounts:
        """Make sure every pair of the given target frames (source frame numbers) is stored;
        progress(1) after each target. Returns what was computed now and what was reused."""
        counts = PairCounts()
        for estimator in self.estimators:  # keys stay full-source indices, so no reset between calls
            estimator.counts = counts
        for number in targets:
            t = self._index(number, "target frame")
            for estimator in self.estimators:
                lefts = lefts_for(t, self.reference, self.deltas[estimator.backend])
                # Decoded also when every pair is cached: only the frames' digests tell whether they still hold.
                estimator.pairs([(left, self.frames[left]) for left in lefts], (t, self.frames[t]))
            if progress:
                progress(1)
        return counts


def target_frames(config: TrackConfig, frames: tuple[int, int] | None) -> list[int]:
    """The source frame numbers of the target frames in frames=(A, B) (inclusive; None: the
    whole source) that need pairs: all but the reference. UsageError outside the source."""
    numbers = open_source(config.source, start_number=config.start_number).frame_numbers
    first, last = frames if frames is not None else (numbers[0], numbers[-1])
    if first < numbers[0] or last > numbers[-1]:
        raise UsageError(
            f"--frames {first}-{last} is outside {config.source}, whose frames are {numbers[0]}-{numbers[-1]}; choose frames in that range."
        )
    return [n for n in numbers if first <= n <= last and n != config.reference]


def compute_pairs(
    config: TrackConfig, cache_dir: Path, frames: tuple[int, int] | None = None, progress: Callable[[int], None] | None = None
) -> PairCounts:
    """The pairs stage in this process: every pair of the target frames frames=(A, B) (source
    frame numbers, inclusive; None: all) stored in cache_dir."""
    targets = target_frames(config, frames)
    return PairStage(config, cache_dir).run(targets, progress)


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


def run_cached(
    config: TrackConfig, cache_dir: Path, progress: Callable[[int, int], None] | None = None
) -> tuple[TrackSummary, PairCounts]:
    """The single-process run over a pair cache (the main command's --resume / --cache): pairs
    found in cache_dir are reused, the others estimated and stored as they are computed, so a
    run killed at any moment and started again recomputes nothing it had finished; temporary
    files of killed writers are removed. With config.resume, complete EXRs already in the
    output folder are kept as they are when made with the same settings from the same frames.
    The cache is created only once the run's settings and weights have been checked."""
    counts = PairCounts()
    cache: PairCache | None = None

    def cached(name: str, options: EstimatorOptions, frames: ScaledFrames) -> Estimator:
        nonlocal cache
        inner = build_estimator(name, options)
        if cache is None:
            cache = open_cache(config, cache_dir, create=True)
            for backend in member_backends(config):
                remove_stale_temporaries(cache.folder / backend)
        return CachedEstimator(cache, name, frames, inner, counts)

    return run_track(config, progress, estimators=cached), counts


def default_cache(out_dir: Path) -> Path:
    """Where --resume keeps its pairs when no --cache is given: OUT/.mft-pairs."""
    return Path(out_dir) / ".mft-pairs"
