"""The pairs stage on a real local Dask cluster (two worker processes on 127.0.0.1): the
result equals the single-process run, also when a worker is killed mid-run."""
from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pytest
from farm_clip import REFERENCE, TOTAL_PAIRS, write_clip

from mft_propagate.errors import UsageError
from mft_propagate.farm.distributed import compute_pairs_distributed, dask_client
from mft_propagate.farm.stages import chain
from mft_propagate.pipeline import TrackConfig, run_track


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2) as client:
        yield client


def _config(clip: Path, out: Path) -> TrackConfig:
    return TrackConfig(source=clip, reference=REFERENCE, out_dir=out)


def test_two_workers_compute_the_pairs_of_the_single_run(client, clip, single_run, tmp_path, assert_same_exrs) -> None:
    assert len(client.scheduler_info()["workers"]) == 2
    done = []
    progress = lambda d, total: done.append((d, total))  # noqa: E731
    counts = compute_pairs_distributed(_config(clip, tmp_path / "flows"), tmp_path / "cache", client, chunk=2, progress=progress)
    assert (counts.computed, counts.reused) == (TOTAL_PAIRS, 0)
    # 11 target frames in tasks of 2: six reports, the last one all done, whichever task ends last
    assert len(done) == 6 and done[-1] == (11, 11) and all(total == 11 for _, total in done)
    assert sorted(d for d, _ in done) == [d for d, _ in done]
    chain(_config(clip, tmp_path / "flows"), tmp_path / "cache")
    assert_same_exrs(single_run, tmp_path / "flows")


def _kill_a_busy_worker(client, cache: Path, after: int, report: dict) -> None:
    """SIGKILL the process of a worker that is running a task, once `after` pairs are stored."""
    pids = client.run(os.getpid)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        stored = len(list(cache.glob("classical/*.npy")))
        busy = [worker for worker, keys in client.processing().items() if keys]
        if stored >= after and busy:
            report["stored_at_kill"] = stored
            report["pid"] = pids[busy[0]]
            os.kill(pids[busy[0]], signal.SIGKILL)
            return
        time.sleep(0.002)


def test_a_worker_killed_mid_run_changes_nothing(client, tmp_path, assert_same_exrs) -> None:
    clip = write_clip(tmp_path / "shot.mp4", n_frames=16, height=144, width=192, seed=8)
    single = tmp_path / "single"
    run_track(_config(clip, single))
    cache, report = tmp_path / "cache", {}
    killer = threading.Thread(target=_kill_a_busy_worker, args=(client, cache, 8, report))
    killer.start()
    counts = compute_pairs_distributed(_config(clip, tmp_path / "flows"), cache, client, chunk=1)
    killer.join()
    total = len(list(cache.glob("classical/*.npy")))
    assert 8 <= report["stored_at_kill"] < total, report  # the worker died while pairs were still missing
    assert report["pid"] not in client.run(os.getpid).values()
    assert counts.computed + counts.reused >= total
    chain(_config(clip, tmp_path / "flows"), cache)
    assert_same_exrs(single, tmp_path / "flows")


def test_bad_cluster_options_are_one_sentence() -> None:
    with pytest.raises(UsageError, match="--workers 0 is not a worker count"):
        with dask_client(workers=0):
            pass
    with pytest.raises(UsageError, match="pass only one of them"):
        with dask_client(workers=2, scheduler="tcp://127.0.0.1:8786"):
            pass
