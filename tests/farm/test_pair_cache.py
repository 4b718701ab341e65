"""The pair cache: lossless, atomic, and never mixed with a cache of other settings."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from mft_propagate.errors import UsageError
from mft_propagate.pipeline.pair_cache import MANIFEST, PairCache
from mft_propagate.types import PairFlow

SETTINGS = {"source": "/shots/a.mp4", "scale": 0.5, "backends": ["raft"], "backend_options": {}}


def _pair(seed: int) -> PairFlow:
    g = torch.Generator().manual_seed(seed)
    return PairFlow(
        flow=torch.randn(2, 6, 9, generator=g) * 40,
        occlusion=torch.rand(1, 6, 9, generator=g),
        sigma=torch.rand(1, 6, 9, generator=g) * 1e3,
    )


def test_a_stored_pair_reads_back_bit_identical(tmp_path: Path) -> None:
    cache = PairCache.open(tmp_path / "cache", SETTINGS, create=True)
    pair = _pair(0)
    cache.store("raft", 12, 16, pair)
    assert cache.has("raft", 12, 16) and not cache.has("raft", 16, 12) and not cache.has("roma", 12, 16)
    loaded = cache.load("raft", 12, 16)
    for name in ("flow", "occlusion", "sigma"):
        stored, original = getattr(loaded, name), getattr(pair, name)
        assert stored.dtype == torch.float32 and stored.shape == original.shape
        assert torch.equal(stored, original)
    assert [p.name for p in (tmp_path / "cache" / "raft").iterdir()] == ["12-16.npy"]  # no temporary file left


def test_the_manifest_of_other_settings_is_refused_in_one_sentence(tmp_path: Path) -> None:
    PairCache.open(tmp_path / "cache", SETTINGS, create=True)
    assert PairCache.open(tmp_path / "cache", dict(SETTINGS), create=False).folder == tmp_path / "cache"
    with pytest.raises(UsageError, match=r"made with other settings \(scale 0.5, this run 1.0\)"):
        PairCache.open(tmp_path / "cache", {**SETTINGS, "scale": 1.0}, create=True)


def test_a_missing_or_foreign_cache_is_a_usage_error(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="does not exist; run `mft-propagate pairs"):
        PairCache.open(tmp_path / "nothing", SETTINGS, create=False)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / MANIFEST).write_text(json.dumps({"format": 99}))
    with pytest.raises(UsageError, match="is not a pair-cache manifest"):
        PairCache.open(tmp_path / "other", SETTINGS, create=True)


def test_an_unreadable_pair_counts_as_missing(tmp_path: Path) -> None:
    cache = PairCache.open(tmp_path / "cache", SETTINGS, create=True)
    cache.store("raft", 1, 2, _pair(1))
    path = cache.path("raft", 1, 2)
    path.write_bytes(path.read_bytes()[:100])  # what a crash without the atomic rename would leave
    assert cache.load("raft", 1, 2) is None
