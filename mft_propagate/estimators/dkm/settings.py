"""How the DKM estimator runs: its settings (estimators.settings reads them)."""
from __future__ import annotations

from dataclasses import dataclass

from ...errors import UsageError
from ..settings import Size, at_least_one, certainty, format_size

# The coarsest stride is 32: below this a working resolution has no coarse grid left to match.
MIN_RESOLUTION = 32


@dataclass
class DKMSettings:
    """How the estimator runs DKM (names as in EstimatorOptions.extra; sizes (height, width),
    written WIDTHxHEIGHT as options).

    coarse_resolution: (h, w) of the full matching pass; DKMv3 outdoor's 540 x 720 (720x540).
    upsample_resolution: (h, w) of the refinement-only pass (strides 8..1) that starts from the
        upsampled coarse warp, as DKM's `upsample_preds`; 864 x 1152 (1152x864), or None to skip it.
    theta_rho: certainty above which a match counts as exact (sigma 0), else sigma**2 = 1000.
        The paper leaves its value open; 0.5 is the certainty sigmoid's own decision boundary
        (DKM trains it with binary cross-entropy on whether the match agrees with the scene's
        depth), so a link counts as exact when DKM deems it more likely right than wrong. Far lower values (towards DKM's
        0.05 sampling threshold, which MFT's occlusion threshold 0.95 already mirrors) make
        every visible link exact and reduce MFT to always taking the direct match.
    cache_size: frames whose pyramids are kept (LRU); MFT's 32-frame window plus the
        reference and the current frame is 34.
    max_batch: most pairs of one target matched together.
    weights_file: the checkpoint to load instead of the published file's lookup ('' = look up).
    Frames are stretched to these resolutions whatever their aspect ratio, as DKM does.
    """

    coarse_resolution: Size = (540, 720)
    upsample_resolution: Size | None = (864, 1152)
    theta_rho: float = 0.5
    cache_size: int = 34
    max_batch: int = 4
    weights_file: str = ""

    def __post_init__(self) -> None:
        for name in ("coarse_resolution", "upsample_resolution"):
            size = getattr(self, name)
            if size is not None and min(size) < MIN_RESOLUTION:
                raise UsageError(
                    f"the DKM setting {name}={format_size(size)} is too small; each side needs at least {MIN_RESOLUTION} pixels, e.g. 720x540."
                )
        certainty(self.theta_rho, "dkm")
        at_least_one(self, "dkm", "cache_size", "max_batch")
        up, coarse = self.upsample_resolution, self.coarse_resolution
        if up is not None and (up[0] < coarse[0] or up[1] < coarse[1]):
            raise UsageError(
                f"the DKM upsample_resolution {format_size(up)} is below the coarse_resolution "
                f"{format_size(coarse)}; raise it or set it to none."
            )
