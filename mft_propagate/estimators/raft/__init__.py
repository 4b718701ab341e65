"""`--backend raft`: MFT's RAFT with occlusion and uncertainty heads, on the published checkpoint."""
from __future__ import annotations

from typing import TYPE_CHECKING

from .settings import RaftSettings

SETTINGS = RaftSettings

if TYPE_CHECKING:
    from ..registry import EstimatorOptions
    from .adapter import RaftEstimator

OCCLUSION_THRESHOLD = 0.02  # the paper's threshold for MFT with RAFT
# --quality presets: RAFT's refinement iterations (MFT publishes 12).
QUALITY = {"draft": {"iterations": 6}, "standard": {}, "best": {"iterations": 24}}


def build(options: "EstimatorOptions") -> "RaftEstimator":
    """The RAFT estimator for these options.

    The weights come from options.extra['weights_file'] when given, else from the published
    file looked up in --weights DIR, $MFT_PROPAGATE_WEIGHTS, ~/.cache/mft_propagate. Raises
    UsageError before any frame is read when the file is missing or not the published layout,
    or the device / precision / settings are not usable. Settings (RaftSettings) by name in
    options.extra: iterations, cache_size, max_batch, batch_memory_mb, weights_file.
    """
    from ...device import resolve_device, resolve_precision
    from ...weights import weights_path
    from ..settings import parse_settings
    from .adapter import RaftEstimator
    from .checkpoint import CHECKPOINT, load_raft

    device = resolve_device(options.device)
    dtype = resolve_precision(options.precision, device)
    settings = parse_settings(RaftSettings, options.extra, "raft")
    path = weights_path(CHECKPOINT, options.weights_dir, settings.weights_file or None)
    return RaftEstimator(load_raft(path), device, dtype, settings)
