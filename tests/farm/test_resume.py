"""`mft-propagate ... --resume` after a real SIGKILL: the second run finishes the job without
recomputing a stored pair or rewriting a complete frame, and the result equals an
uninterrupted run."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from pathlib import Path

from farm_clip import write_clip

from mft_propagate.pipeline.pair_cache import PairCache
from mft_propagate.output.exr import read_frame
from mft_propagate.pipeline import TrackConfig, run_track

N_FRAMES, REFERENCE = 24, 3


def _start(clip: Path, out: Path) -> subprocess.Popen:
    command = ["mft-propagate", str(clip), "--ref", str(REFERENCE), "--out", str(out), "--resume"]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)


def test_a_killed_run_resumes_without_recomputing(tmp_path, assert_same_exrs) -> None:
    clip = write_clip(tmp_path / "shot.mp4", N_FRAMES, height=144, width=192, seed=3)
    out = tmp_path / "flows"
    cache = out / ".mft-pairs"
    run = _start(clip, out)
    deadline = time.monotonic() + 120
    while len(list(out.glob("*.exr"))) < 3 and run.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    os.kill(run.pid, signal.SIGKILL)
    run.wait()
    frames_done = sorted(out.glob("*.exr"))
    pairs_done = sorted(cache.glob("classical/*.npy"))
    # The default backend's gaps (the reference, 1, 4, 16) on 24 frames from reference 3, by
    # hand: forward 1 (frame 4) + 3 * 2 (5-7) + 11 * 3 (8-18) + 3 (19) + 4 * 4 (20-23), backward 1 + 2 + 2.
    total_pairs = 1 + 3 * 2 + 11 * 3 + 3 + 4 * 4 + 1 + 2 + 2
    assert run.returncode == -signal.SIGKILL and 3 <= len(frames_done) < N_FRAMES and len(pairs_done) < total_pairs
    for path in frames_done:  # whatever the kill left in view is complete
        read_frame(path)
    cache_reader = PairCache(cache, {})
    for path in pairs_done:
        left, target = map(int, path.stem.split("-"))
        assert cache_reader.load("classical", left, target) is not None

    resumed = _start(clip, out)
    log = resumed.communicate(timeout=120)[0]
    assert resumed.returncode == 0, log
    counts = re.search(r"pairs: (\d+) computed, (\d+) reused .*; frames: (\d+) written, (\d+) already complete", log)
    assert counts, log
    computed, reused, written, kept = map(int, counts.groups())
    assert (computed, reused) == (total_pairs - len(pairs_done), len(pairs_done))
    assert (written, kept) == (N_FRAMES - len(frames_done), len(frames_done))

    uninterrupted = tmp_path / "uninterrupted"
    run_track(TrackConfig(source=clip, reference=REFERENCE, out_dir=uninterrupted))
    assert_same_exrs(uninterrupted, out)
