"""One place that turns a tracking configuration into a tracker: backend names, quality preset,
option routing, thresholds, strategy and ensemble.

Option routing (one policy for every backend): 'BACKEND.KEY' sets KEY for that backend only,
and a plain 'KEY' for every backend of the run that has a setting KEY (an ensemble's
`iterations=6` reaches RAFT, not RoMa); a key that no backend of the run has is an error, as is
'BACKEND.KEY' for a KEY that backend lacks (settings are parsed by estimators.settings). A
quality preset's settings come first and the user's override them.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable

from ..errors import UsageError
from ..estimators.registry import (
    BACKENDS,
    EstimatorOptions,
    build_estimator,
    occlusion_threshold,
    mft_deltas,
    quality_settings,
    setting_names,
    tracker_fallback,
    tracker_padding,
    working_side,
)
from ..types import Estimator
from .ensemble import STRATEGIES as ENSEMBLE_STRATEGIES
from .ensemble import Ensemble
from .mft import MFT, STRATEGIES

QUALITIES = ("draft", "standard", "best")

EstimatorMaker = Callable[[str, EstimatorOptions], Estimator]


@dataclass(frozen=True)
class TrackerSpec:
    """What a tracker is made of.

    backend: a backend name, or 'ensemble' with `ensemble` = 'A+B' (A: occlusion, B: position)
        combined by `ensemble_strategy` (see tracking/ensemble.py).
    quality: 'draft' | 'standard' | 'best': each backend's documented preset of settings.
    strategy: 'mft' | 'direct' | 'chain' (tracking.mft.STRATEGIES).
    occlusion_threshold: None = the backend's published one (for an ensemble: A's).
    options: device, precision, weights folder and scale for every member; `options.extra`
        holds the user's settings, 'KEY' or 'BACKEND.KEY'.
    """

    backend: str = "classical"
    quality: str = "standard"
    strategy: str = "mft"
    occlusion_threshold: float | None = None
    ensemble: str = "raft+roma"
    ensemble_strategy: str = "selective"
    options: EstimatorOptions = field(default_factory=EstimatorOptions)

    @property
    def members(self) -> list[str]:
        """The backends the tracker runs, in order: one, or an ensemble's A and B."""
        if self.backend != "ensemble":
            return [self.backend]
        names = [name.strip() for name in self.ensemble.split("+")]
        if len(names) != 2 or not all(names) or "ensemble" in names:
            raise UsageError(
                f"--ensemble '{self.ensemble}' must name two backends as A+B, e.g. raft+roma or classical+classical-wide."
            )
        return names

    @property
    def label(self) -> str:
        """The backend as the EXR header names it: 'raft', or 'ensemble(raft+roma,selective)'."""
        if self.backend != "ensemble":
            return self.backend
        return f"ensemble({'+'.join(self.members)},{self.ensemble_strategy})"

    def member_options(self, backend: str) -> EstimatorOptions:
        """The options `backend` is built with: its quality preset, then the user's settings
        routed as the module docstring says. UsageError for a key no member of the run takes."""
        extra = dict(quality_settings(backend, self.quality))
        for key, value in self.options.extra.items():
            name, dot, setting = key.rpartition(".")
            if dot and name not in BACKENDS:
                raise UsageError(f"--backend-option {key}: '{name}' is not a backend; use BACKEND.KEY with one of: {', '.join(sorted(BACKENDS))}.")
            if dot and name == backend:
                extra[setting] = value  # the backend's parser rejects a setting it lacks
            elif not dot and (key in setting_names(backend) or not any(key in setting_names(m) for m in self.members)):
                extra[key] = value  # a key nobody takes goes on, so that the parser says why
        return replace(self.options, extra=extra)

    def deltas(self, backend: str) -> tuple[float, ...]:
        """MFT's frame gaps for `backend` under this spec: the strategy's, or for 'mft' the
        backend's own for this quality where it has one (registry.mft_deltas)."""
        if self.strategy not in STRATEGIES:
            raise UsageError(f"unknown strategy '{self.strategy}'; choose one of: {', '.join(STRATEGIES)}.")
        own = mft_deltas(backend, self.quality) if self.strategy == "mft" else None
        return own or STRATEGIES[self.strategy]

    def working_side(self) -> int | None:
        """The longest side of the grid the tracker needs its frames at: the largest of its
        members' working grids (registry.working_side), None when a member works at the
        frames' own size."""
        sides = [working_side(name, self.member_options(name)) for name in self.members]
        return None if None in sides else max(sides)

    def validate(self) -> None:
        """UsageError for a bad name or value, before anything is built."""
        if self.quality not in QUALITIES:
            raise UsageError(f"unknown quality '{self.quality}'; choose one of: {', '.join(QUALITIES)}.")
        if self.strategy not in STRATEGIES:
            raise UsageError(f"unknown strategy '{self.strategy}'; choose one of: {', '.join(STRATEGIES)}.")
        if self.backend not in BACKENDS and self.backend != "ensemble":
            raise UsageError(f"unknown backend '{self.backend}'; choose one of: {', '.join(sorted(BACKENDS))}, ensemble.")
        if self.backend == "ensemble" and self.ensemble_strategy not in ENSEMBLE_STRATEGIES:
            raise UsageError(
                f"unknown ensemble strategy '{self.ensemble_strategy}'; choose one of: {', '.join(ENSEMBLE_STRATEGIES)}."
            )
        if self.occlusion_threshold is not None and not 0.0 <= self.occlusion_threshold <= 1.0:
            raise UsageError(f"--occlusion-threshold {self.occlusion_threshold} is not a probability; use a value in [0, 1].")
        for name in self.members:
            if name not in BACKENDS:
                raise UsageError(f"unknown backend '{name}'; choose one of: {', '.join(sorted(BACKENDS))}.")


def build_tracker(spec: TrackerSpec, make_estimator: EstimatorMaker = build_estimator) -> MFT | Ensemble:
    """The tracker of `spec`, each member's estimator made by make_estimator(backend, options).
    UsageError for bad options or missing weights, raised before any frame is decoded."""
    spec.validate()
    trackers = []
    for k, name in enumerate(spec.members):
        estimator = make_estimator(name, spec.member_options(name))
        threshold = spec.occlusion_threshold if k == 0 and spec.occlusion_threshold is not None else occlusion_threshold(name)
        trackers.append(
            MFT(
                estimator,
                deltas=spec.deltas(name),
                occlusion_threshold=threshold,
                fallback=tracker_fallback(name),
                padding=tracker_padding(name),
                refine=spec.strategy == "mft",  # 'chain' and 'direct' stay what their names say
            )
        )
    if spec.backend != "ensemble":
        return trackers[0]
    return Ensemble(trackers[0], trackers[1], spec.ensemble_strategy)


def members_of(tracker: MFT | Ensemble) -> list[MFT]:
    """The MFT trackers whose estimators a tracker runs: itself, or an ensemble's A and B."""
    return [tracker.a, tracker.b] if isinstance(tracker, Ensemble) else [tracker]
