"""The `roma` backend: RoMa (outdoor) dense matching as an MFT estimator.

options.extra (all optional; settings.RoMaSettings, read by estimators.settings):
    coarse_resolution: WIDTHxHEIGHT or N, multiples of 14; default 560 (560x560)
    upsample_resolution: the same, or 'none' for the coarse pass only; default 864 (864x864)
    theta_rho: certainty above which sigma = 0 (else sqrt(1000)); default 0.5 (see settings.py)
    cache_size: frames whose features are kept; default 34. max_batch: pairs decoded at once; default 8
    weights_files: {"roma_outdoor.pth": path, "dinov2_vitl14_pretrain.pth": path} instead of the lookup
"""
from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ...errors import UsageError
from ...weights import layout_problems, locate, read_state_dict
from .settings import RoMaSettings

SETTINGS = RoMaSettings

if TYPE_CHECKING:
    from ..registry import EstimatorOptions
    from .estimator import RoMaEstimator
    from .model import RoMa

# "Dense Matchers for Dense Tracking": MFT's occlusion threshold with RoMa.
OCCLUSION_THRESHOLD = 0.95
# --quality presets: draft skips the upsampled refinement pass (the paper's coarse 560 only).
QUALITY = {"draft": {"upsample_resolution": "none"}, "standard": {}, "best": {}}

MATCHER_FILE = "roma_outdoor.pth"
DINOV2_FILE = "dinov2_vitl14_pretrain.pth"


def build(options: "EstimatorOptions") -> "RoMaEstimator":
    """The RoMa estimator (estimator.RoMaEstimator) for these options.

    Raises UsageError for bad settings and for missing, unreadable or differently laid out
    weights, before any frame is read.
    """
    from ...device import resolve_device, resolve_precision
    from ..settings import parse_settings
    from .estimator import RoMaEstimator

    settings = parse_settings(RoMaSettings, options.extra, "roma")
    device = resolve_device(options.device)
    dtype = resolve_precision(options.precision, device)
    model = _load(_weight_paths(settings.weights_files, options.weights_dir))
    return RoMaEstimator(model, settings, device, dtype)


def _weight_paths(explicit: dict[str, Any], weights_dir: Path | None) -> dict[str, Path]:
    """{file name: path} for both checkpoints: explicit paths where given, else the lookup."""
    unknown = sorted(set(explicit) - {MATCHER_FILE, DINOV2_FILE})
    if unknown:
        raise UsageError(f"weights_files names {', '.join(unknown)}; RoMa uses {MATCHER_FILE} and {DINOV2_FILE}.")
    return {
        name: Path(explicit[name]).expanduser() if name in explicit else locate(name, weights_dir)
        for name in (MATCHER_FILE, DINOV2_FILE)
    }


def published_layout(name: str) -> dict[str, dict[str, Any]]:
    """name -> {"shape", "dtype"} of every tensor of a RoMa checkpoint file (the shipped schemas)."""
    schema = {MATCHER_FILE: "roma_outdoor_schema.json", DINOV2_FILE: "dinov2_vitl14_schema.json"}[name]
    return json.loads(resources.files(__package__).joinpath(schema).read_text())["tensors"]


def _load(files: dict[str, Path]) -> "RoMa":
    """RoMa from the two checkpoint files; UsageError when one is unreadable or not the published layout."""
    from .model import load_roma

    states = {}
    for name, path in files.items():
        states[name] = read_state_dict(path)
        problems = layout_problems(states[name], published_layout(name))
        if problems:
            raise UsageError(f"{path} does not have the tensor layout of {name} ({problems[0]}); use the published file.")
    return load_roma(states[MATCHER_FILE], states[DINOV2_FILE])
