"""How the RAFT estimator runs: its settings (estimators.settings reads them)."""
from __future__ import annotations

from dataclasses import dataclass

from ..settings import at_least_one

ITERATIONS = 12  # MFT's setting for this checkpoint


@dataclass
class RaftSettings:
    """How the estimator runs the network.

    iterations: refinement steps (MFT uses 12).
    cache_size: frames whose encodings are kept (LRU). MFT's 32-frame window plus the
        reference and the current frame is 34.
    max_batch: most pairs of one target refined together.
    batch_memory_mb: bound on the correlation pyramids of one batch, MiB (each pair's is
        4/3 (H*W/64)**2 float32), so large frames fall back to smaller batches, down to one pair.
    weights_file: the checkpoint to load instead of the published file's lookup ('' = look up).
    """

    iterations: int = ITERATIONS
    cache_size: int = 34
    max_batch: int = 8
    batch_memory_mb: int = 4096
    weights_file: str = ""

    def __post_init__(self) -> None:
        at_least_one(self, "raft", "iterations", "cache_size", "max_batch", "batch_memory_mb")
