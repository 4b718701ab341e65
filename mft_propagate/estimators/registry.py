"""Backend names -> estimator builders, imported lazily so that a weights-free run never
imports the neural networks."""
from __future__ import annotations

import dataclasses
import importlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import UsageError
from ..types import Estimator
from . import settings


@dataclass
class EstimatorOptions:
    """What every backend builder receives.

    device: 'auto' | 'cpu' | 'cuda'; precision: 'fp32' | 'fp16' | 'bf16' (GPU only);
    weights_dir: the --weights folder (None: $MFT_PROPAGATE_WEIGHTS, then ~/.cache/mft_propagate);
    scale: --scale, the fraction of its own working resolution a backend estimates at (backends
        with a resolution cap, the classical ones, lower the cap by it; the frames they get are
        already scaled by the pipeline);
    extra: backend-specific settings by name (e.g. {'theta_rho': 0.5, 'coarse_resolution': 560}).
    """

    device: str = "auto"
    precision: str = "fp32"
    weights_dir: Path | None = None
    scale: float = 1.0
    extra: dict[str, Any] = field(default_factory=dict)


# name -> module; each module defines `build(options: EstimatorOptions) -> Estimator`,
# `OCCLUSION_THRESHOLD: float` (the published threshold for MFT with that backend),
# `SETTINGS` (the dataclass of its settings, read from options.extra by
# estimators.settings.parse_settings) and
# `QUALITY: dict` (quality name -> that preset's settings; 'standard' is the backend's defaults),
# and may define `FALLBACK` (MFT's choice where every candidate is occluded; default 'first'),
# `PADDING` (what MFT's chaining reads of a pair beyond its border; default 'zeros', the official)
# and `REFINES = True` when its estimator has `refine` (types.RefiningEstimator), and
# `MFT_DELTAS` (quality name -> MFT's frame gaps for the 'mft' strategy; default the paper's),
# and `working_side(options) -> int` where the backend estimates on a grid whose longer side is
# capped (the classical ones), so the pipeline can track on that grid.
BACKENDS: dict[str, str] = {
    "classical": "mft_propagate.estimators.classical",
    "classical-wide": "mft_propagate.estimators.classical_wide",
    "raft": "mft_propagate.estimators.raft",
    "roma": "mft_propagate.estimators.roma",
    "dkm": "mft_propagate.estimators.dkm",
}


def _module(name: str):
    if name not in BACKENDS:
        raise UsageError(f"unknown backend '{name}'; choose one of: {', '.join(sorted(BACKENDS))}.")
    return importlib.import_module(BACKENDS[name])


def build_estimator(name: str, options: EstimatorOptions | None = None) -> Estimator:
    """The estimator for a backend name; raises UsageError for unknown names or missing weights."""
    return _module(name).build(options or EstimatorOptions())


def occlusion_threshold(name: str) -> float:
    """The published MFT occlusion threshold for a backend (RAFT 0.02, RoMa / DKM 0.95)."""
    return float(_module(name).OCCLUSION_THRESHOLD)


def setting_names(name: str) -> list[str]:
    """The settings a backend takes in EstimatorOptions.extra, sorted (its SETTINGS' fields)."""
    return settings.setting_names(_module(name).SETTINGS)


def effective_settings(name: str, options: EstimatorOptions) -> dict[str, Any]:
    """Every setting the backend is built with from `options` (its defaults with options.extra
    on top), by name, as JSON values: what the output headers and the pair cache record, so
    that a changed default is never taken for the same settings. UsageError as parse_settings."""
    parsed = settings.parse_settings(_module(name).SETTINGS, options.extra, name)
    return json.loads(json.dumps(dataclasses.asdict(parsed), default=str))


def quality_settings(name: str, quality: str) -> dict[str, Any]:
    """The settings of a backend's quality preset ('draft' | 'standard' | 'best'), by name."""
    presets = _module(name).QUALITY
    if quality not in presets:
        raise UsageError(f"unknown quality '{quality}'; choose one of: {', '.join(presets)}.")
    return dict(presets[quality])


def tracker_fallback(name: str) -> str:
    """MFT's rule for pixels whose candidates are all occluded with this backend (MFT.fallback):
    'first' as published, unless the backend's sigma is calibrated to rank chains there."""
    return str(getattr(_module(name), "FALLBACK", "first"))


def tracker_padding(name: str) -> str:
    """What MFT's chaining reads of this backend's pairs beyond their outermost pixel centres
    (MFT.padding): 'zeros' as published, unless the backend declares 'border'."""
    return str(getattr(_module(name), "PADDING", "zeros"))


def backend_refines(name: str) -> bool:
    """Whether the backend's estimator refines tracked results against the reference
    (RefiningEstimator), known without building it (and so without its weights)."""
    return bool(getattr(_module(name), "REFINES", False))


def mft_deltas(name: str, quality: str) -> tuple[float, ...] | None:
    """The frame gaps of the 'mft' strategy for this backend and quality, None for the paper's
    (1, 2, 4, 8, 16, 32 and the reference)."""
    deltas = getattr(_module(name), "MFT_DELTAS", {}).get(quality)
    return None if deltas is None else tuple(deltas)


def working_side(name: str, options: EstimatorOptions) -> int | None:
    """The longest side, in pixels, of the grid this backend estimates on with these options
    (its cap, lowered by options.scale), or None when it estimates at the frames' own size."""
    side = getattr(_module(name), "working_side", None)
    return None if side is None else int(side(options))
