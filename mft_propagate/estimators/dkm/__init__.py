"""`--backend dkm`: DKMv3 (outdoor) dense matching as an MFT estimator, on the published checkpoint."""
from __future__ import annotations

from typing import TYPE_CHECKING

from .settings import DKMSettings

SETTINGS = DKMSettings

if TYPE_CHECKING:
    from ..registry import EstimatorOptions
    from .estimator import DKMEstimator

OCCLUSION_THRESHOLD = 0.95  # the paper's threshold for MFT with DKM
# --quality presets: draft skips the upsampled refinement pass.
QUALITY = {"draft": {"upsample_resolution": "none"}, "standard": {}, "best": {}}


def build(options: "EstimatorOptions") -> "DKMEstimator":
    """The DKM estimator for these options.

    The weights come from options.extra['weights_file'] when given, else from DKMv3_outdoor.pth
    looked up in --weights DIR, $MFT_PROPAGATE_WEIGHTS, ~/.cache/mft_propagate. Raises
    UsageError before any frame is read when the file is missing or not the published layout,
    or the device / precision / settings are not usable. Settings (DKMSettings) by name in
    options.extra: coarse_resolution, upsample_resolution, theta_rho, cache_size, max_batch,
    weights_file.
    """
    from ...device import resolve_device, resolve_precision
    from ...weights import weights_path
    from .checkpoint import CHECKPOINT, load_dkm
    from ..settings import parse_settings
    from .estimator import DKMEstimator

    device = resolve_device(options.device)
    dtype = resolve_precision(options.precision, device)
    settings = parse_settings(DKMSettings, options.extra, "dkm")
    path = weights_path(CHECKPOINT, options.weights_dir, settings.weights_file or None)
    return DKMEstimator(load_dkm(path), device, dtype, settings)
