"""The split run: pairs in chunks, in any order, then the chain, equals the single-process run
bit for bit; the counts show what was computed and what was reused."""
from __future__ import annotations

import random
from pathlib import Path

import pytest

from mft_propagate.errors import UsageError
from mft_propagate.farm.stages import chain, compute_pairs
from mft_propagate.pipeline.pairs import run_cached
from mft_propagate.pipeline import TrackConfig
from farm_clip import N_FRAMES, REFERENCE, TOTAL_PAIRS


def _config(clip: Path, out: Path, **changes) -> TrackConfig:
    return TrackConfig(source=clip, reference=REFERENCE, out_dir=out, **changes)


def test_pairs_in_shuffled_chunks_then_chain_equal_the_single_run(clip, single_run, tmp_path, assert_same_exrs) -> None:
    cache, out = tmp_path / "cache", tmp_path / "flows"
    chunks = [(0, 3), (4, 7), (8, 11)]
    random.Random(4).shuffle(chunks)
    counts = [compute_pairs(_config(clip, out), cache, frames) for frames in chunks]
    assert sum(c.computed for c in counts) == TOTAL_PAIRS and sum(c.reused for c in counts) == 0
    summary = chain(_config(clip, out), cache)
    assert summary.frames_written == N_FRAMES
    assert_same_exrs(single_run, out)
    again = compute_pairs(_config(clip, out), cache, (0, 11))
    assert (again.computed, again.reused) == (0, TOTAL_PAIRS)


def test_a_missing_pair_is_named_with_the_frames_to_compute(clip, tmp_path) -> None:
    cache = tmp_path / "cache"
    compute_pairs(_config(clip, tmp_path / "flows"), cache, (0, 9))
    with pytest.raises(UsageError, match=r"pair \d+->10 is not in the cache .*; run the pairs stage for frames 10-11 first\."):
        chain(_config(clip, tmp_path / "flows"), cache)
    assert not (tmp_path / "flows").exists()  # refused before any file was written


def test_the_chain_refuses_a_cache_of_other_settings(clip, tmp_path) -> None:
    compute_pairs(_config(clip, tmp_path / "flows", scale=0.5), tmp_path / "cache")
    with pytest.raises(UsageError, match=r"made with other settings \(scale 0.5, this run 1.0\)"):
        chain(_config(clip, tmp_path / "flows"), tmp_path / "cache")


def test_a_resumed_run_keeps_complete_frames_and_reuses_pairs(clip, single_run, tmp_path, assert_same_exrs) -> None:
    cache, out = tmp_path / "cache", tmp_path / "flows"
    first, counts = run_cached(_config(clip, out), cache)
    assert (counts.computed, counts.reused, first.frames_skipped) == (TOTAL_PAIRS, 0, 0)
    (out / "shot.0005.exr").unlink()
    (out / "shot.0009.exr").write_bytes((single_run / "shot.0009.exr").read_bytes()[:500])  # a damaged file
    with pytest.raises(UsageError, match="pass --overwrite"):
        run_cached(_config(clip, out), cache)
    second, counts = run_cached(_config(clip, out, resume=True), cache)
    assert (counts.computed, counts.reused) == (0, TOTAL_PAIRS)
    assert (second.frames_written, second.frames_skipped) == (N_FRAMES, N_FRAMES - 2)
    assert_same_exrs(single_run, out)
