"""The pairs stage on a Dask cluster.

One task per chunk of target frames. Tasks carry only the settings and frame numbers: each
worker opens the source itself and builds its estimators once (kept per worker process for
the settings), writes its pairs to the cache folder (which must be visible to every worker)
and returns counts. A task whose worker dies is run again elsewhere by the scheduler; one
that raises is retried; since every pair is written atomically and a rerun reuses what is
already stored, neither changes the result.
"""
from __future__ import annotations

import json
import logging
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterator, Sequence

import cv2
import torch

from ..errors import UsageError
from ..extras import require
from ..pipeline import TrackConfig
from ..pipeline.pairs import PairCounts, open_cache
from .stages import PairStage, target_frames

if TYPE_CHECKING:
    from distributed import Client

# settings -> PairStage, in each worker process: estimators and the frame reader are built once
_STAGES: dict[str, PairStage] = {}


def pair_task(config: TrackConfig, cache_dir: str, targets: Sequence[int], references: Sequence[int] | None = None) -> PairCounts:
    """Runs in a worker: the pairs of `targets` (source frame numbers) into cache_dir, for
    config.reference or each of `references`."""
    key = json.dumps([asdict(config), cache_dir, references], default=str, sort_keys=True)
    if key not in _STAGES:
        # A worker thread is one task's worth of CPU: without this OpenCV and torch would each
        # spread over every core, and the workers of one machine would fight over them.
        cv2.setNumThreads(1)
        torch.set_num_threads(1)
        _STAGES[key] = PairStage(config, Path(cache_dir), references)
    return _STAGES[key].run(targets)


@contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None) -> Iterator[Client]:
    """A client of a new local cluster of `workers` processes (1 thread each, on 127.0.0.1
    only, no dashboard), or of the running scheduler at `scheduler` (e.g. tcp://host:8786).
    Closes what it started on exit. UsageError for a bad count or an unreachable scheduler."""
    distributed = require("distributed", "farm")
    Client, LocalCluster = distributed.Client, distributed.LocalCluster

    if workers is not None and scheduler is not None:
        raise UsageError("--workers starts a local cluster and --scheduler uses a running one; pass only one of them.")
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="5s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise UsageError(
                f"cannot reach the Dask scheduler at {scheduler} ({exc}); start one with `dask scheduler` or check --scheduler."
            ) from None
        with client:
            yield client
        return
    if workers is None or workers < 1:
        raise UsageError(f"--workers {workers} is not a worker count; use 1 or more, or leave it out to compute in this process.")
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=logging.ERROR,
    )
    with cluster, Client(cluster) as client:
        yield client


def compute_pairs_distributed(
    config: TrackConfig,
    cache_dir: Path,
    client: Client,
    frames: tuple[int, int] | None = None,
    chunk: int = 4,
    retries: int = 3,
    progress: Callable[[int, int], None] | None = None,
    references: Sequence[int] | None = None,
) -> PairCounts:
    """The pairs stage of target frames frames=(A, B) (source frame numbers, inclusive; None:
    all) on the cluster behind `client`, `chunk` consecutive targets per task.

    progress(done, total) in target frames as each task finishes. references: several
    reference frames whose pairs to compute together (default config.reference). The cache's manifest is
    checked here first, so a cache from other settings fails before any task starts.
    """
    as_completed = require("distributed", "farm").as_completed

    if chunk < 1:
        raise UsageError(f"--chunk {chunk} is not a frame count; use 1 or more.")
    targets = target_frames(config, frames, references)
    open_cache(config, cache_dir, create=True)
    chunks = [targets[i : i + chunk] for i in range(0, len(targets), chunk)]
    futures = {
        client.submit(pair_task, config, str(Path(cache_dir).resolve()), part, references, retries=retries, pure=False): len(part)
        for part in chunks
    }
    counts, done = PairCounts(), 0
    for future in as_completed(futures):
        counts.add(future.result())
        done += futures[future]
        if progress:
            progress(done, len(targets))
    return counts
