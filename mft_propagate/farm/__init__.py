"""Render-farm and cluster runs: the pairs stage and the chain stage meeting in a pair cache,
resumable single-process runs over the same cache, the Dask engine and farm plans
(see docs/farm.md)."""
from .distributed import compute_pairs_distributed, dask_client
from ..pipeline.pair_cache import PairCache
from .plan import FarmPlan, Task, make_plan
from ..pipeline.pairs import PairCounts, run_cached
from .stages import chain, compute_pairs

__all__ = [
    "FarmPlan",
    "PairCache",
    "PairCounts",
    "Task",
    "chain",
    "compute_pairs",
    "compute_pairs_distributed",
    "dask_client",
    "make_plan",
    "run_cached",
]
