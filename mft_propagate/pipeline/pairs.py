"""Pairs kept between runs: the pair cache as a stage of the pipeline.

A run of the main job can read its estimated pairs from a pair cache (pipeline.pair_cache) and
store the ones it computes there, so that a run killed at any moment and started again (or a
farm's chain task) recomputes nothing it had finished. The farm (mft_propagate.farm) only
distributes the stages built here: pair tasks fill a cache, the chain task reads it.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from .. import __version__
from ..errors import UsageError
from ..estimators.registry import EstimatorOptions, build_estimator, effective_settings
from ..frames import FrameSource, open_source
from ..output.atomic import remove_stale_temporaries
from ..types import Estimator, PairFlow
from .config import TrackConfig, TrackSummary
from .frames import ScaledFrames
from .pair_cache import PairCache
from .run import run_track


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
        # another version may estimate differently: its pairs are not this one's
        "version": __version__,
        "source": str(Path(source.path).resolve()),
        "frame_count": len(source),
        "first_frame": int(source.frame_numbers[0]),
        "size": [source.width, source.height],
        "backends": member_backends(config),
        # each backend's settings as built: its defaults, its quality preset, the user's options
        "settings": {name: effective_settings(name, spec.member_options(name)) for name in spec.members},
        "precision": config.precision,
        "scale": config.scale,
    }


def open_cache(config: TrackConfig, folder: Path, create: bool, replace: bool = False) -> PairCache:
    """The pair cache in `folder` for this run's settings (see PairCache.open)."""
    whole = open_source(config.source, start_number=config.start_number)
    return PairCache.open(folder, fingerprint(config, whole), create=create, replace=replace)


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


def run_cached(
    config: TrackConfig,
    cache_dir: Path,
    progress: Callable[[int, int], None] | None = None,
    frames: ScaledFrames | None = None,
    owned: bool = False,
) -> tuple[TrackSummary, PairCounts]:
    """The single-process run over a pair cache (the main command's --resume / --cache): pairs
    found in cache_dir are reused, the others estimated and stored as they are computed, so a
    run killed at any moment and started again recomputes nothing it had finished; temporary
    files of killed writers are removed. With config.resume, complete EXRs already in the
    output folder are kept as they are when made with the same settings from the same frames.
    The cache is created only once the run's settings and weights have been checked. frames:
    as run_track's (the cache's fingerprint still reads config.source, which must name the
    shot on disk). owned: cache_dir is the output folder's own (default_cache), so with
    config.overwrite a cache of other settings there is replaced instead of refused."""
    counts = PairCounts()
    cache: PairCache | None = None

    def cached(name: str, options: EstimatorOptions, frames: ScaledFrames) -> Estimator:
        nonlocal cache
        inner = build_estimator(name, options)
        if cache is None:
            cache = open_cache(config, cache_dir, create=True, replace=owned and config.overwrite)
            for backend in member_backends(config):
                remove_stale_temporaries(cache.folder / backend)
        return CachedEstimator(cache, name, frames, inner, counts)

    return run_track(config, progress, estimators=cached, frames=frames), counts


def default_cache(out_dir: Path) -> Path:
    """Where --resume keeps its pairs when no --cache is given: OUT/.mft-pairs."""
    return Path(out_dir) / ".mft-pairs"
