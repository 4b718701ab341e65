"""How the RoMa estimator runs: its settings (estimators.settings reads them)."""
from __future__ import annotations

from dataclasses import dataclass, field

from ...errors import UsageError
from ..settings import Size, at_least_one, certainty, format_size

# theta_rho: the paper gives no value, and no MFT-RoMa code is published to read it from.
# RoMa trains its certainty with binary cross-entropy on "this pixel is covisible and its match
# lies within the scale's tolerance", so rho is a probability of a correct match and 0.5 is
# its decision boundary: a link is exact (sigma 0) when RoMa deems it more likely right than
# wrong. RoMa's own sampling threshold 0.05 (`sample_thresh`) is where MFT's occlusion
# threshold 0.95 already cuts (occlusion = 1 - rho); as theta_rho it would give every usable
# link sigma 0, so MFT would always keep the direct match from the reference and never prefer
# a chain of certain links over an uncertain direct one. (DKM's adapter uses 0.5 as well.)
DEFAULT_THETA_RHO = 0.5


@dataclass(frozen=True)
class RoMaSettings:
    """How the RoMa estimator runs (names as in EstimatorOptions.extra; sizes (height, width),
    written WIDTHxHEIGHT or N as options). Defaults: the working resolutions of "Dense Matchers
    for Dense Tracking" (RoMa's outdoor defaults).

    coarse_resolution: (h, w) of the first pass, multiples of 14 (DINOv2 patches); 560 x 560.
    upsample_resolution: (H, W) of the refinement pass, or None for the coarse pass only; 864 x 864.
    theta_rho: certainty above which a match gets sigma 0 (else sqrt(1000) pixels).
    cache_size: frames whose feature pyramids are kept (LRU): the reference, the target and the
        32 frames behind it (MFT's default deltas). max_batch: pairs decoded at once.
    weights_files: {"roma_outdoor.pth": path, "dinov2_vitl14_pretrain.pth": path} to load
        instead of the published files' lookup (Python callers).
    """

    coarse_resolution: Size = (560, 560)
    upsample_resolution: Size | None = (864, 864)
    theta_rho: float = DEFAULT_THETA_RHO
    cache_size: int = 34
    max_batch: int = 8
    weights_files: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        h, w = self.coarse_resolution
        if h <= 0 or w <= 0 or h % 14 or w % 14:
            raise UsageError(f"RoMa's coarse_resolution {format_size((h, w))} must be positive multiples of 14 (e.g. 560).")
        if self.upsample_resolution is not None and min(self.upsample_resolution) < 8:
            raise UsageError(
                f"RoMa's upsample_resolution {format_size(self.upsample_resolution)} is too small; use at least 8 (e.g. 864)."
            )
        certainty(self.theta_rho, "roma")
        at_least_one(self, "roma", "cache_size", "max_batch")
