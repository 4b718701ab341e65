"""mft-propagate: carry edits through video with dense long-term tracking (MFT).

Public API: `PairFlow` (the result of every estimator and of the tracker per frame) and
`MFT` (the tracker).
"""
__version__ = "0.2.0"

from .types import PairFlow  # noqa: E402

__all__ = ["MFT", "PairFlow", "__version__"]


def __getattr__(name: str):
    # The tracker is imported on first use, so that importing the shared types stays light.
    if name == "MFT":
        from .tracking.mft import MFT

        return MFT
    raise AttributeError(f"module 'mft_propagate' has no attribute {name!r}")
