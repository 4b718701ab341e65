"""The pair cache: two-frame estimates on disk, shared by farm tasks and resumed runs.

Layout of a cache folder:

    manifest.json                 the settings that change pair results (the "fingerprint")
    <backend>/<left>-<target>.npy one pair: a numpy record of
                                  'pair'   (4, H, W) float32 = flow.u, flow.v, occlusion, sigma
                                  'frames' the content digests of the two decoded frames it was
                                           computed from (left's, then target's)

`left` and `target` are source frame numbers; H, W the estimation grid (the source size times
--scale). A pair is used only when its digests are those of the frames it is asked for now,
so a source re-rendered in place never gets its old pairs back; a pair that fails any check
(unreadable, another shape, non-finite values, other frames) is computed again. Every file is
written atomically (output.atomic), so a task killed at any moment leaves either the whole
pair or nothing, and two tasks writing the same pair write the same bytes. Values are stored
losslessly: a pair read back is bit-identical to the estimate.
"""
from __future__ import annotations

import json
import os
import shutil
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..errors import UsageError
from ..frames.base import DIGEST_BYTES
from ..output.atomic import atomic_write
from ..types import PairFlow

MANIFEST = "manifest.json"
FORMAT = 2
# numpy parses a .npy header with ast.literal_eval, which CPython 3.11 cannot run in two threads
# at once (python/cpython#106905: a spurious SystemError); an ensemble's members read together.
_LOAD_LOCK = threading.Lock()


@dataclass
class Lookup:
    """What the cache holds for one pair: `pair` when it is there and usable; `problem`, a
    phrase such as 'holds NaN or infinite values', when a stored pair is unusable."""

    pair: PairFlow | None = None
    problem: str | None = None


def _stored_settings(manifest: Path) -> dict | None:
    """The settings a manifest records, None when it is unreadable or of another format."""
    try:
        stored = json.loads(manifest.read_text())
        settings = stored["settings"] if stored.get("format") == FORMAT else None
    except (OSError, ValueError, KeyError, AttributeError, TypeError):
        return None
    return settings if isinstance(settings, dict) else None


def _record_type(height: int, width: int) -> np.dtype:
    return np.dtype([("pair", "<f4", (4, height, width)), ("frames", "u1", (2 * DIGEST_BYTES,))])


class PairCache:
    """A cache folder whose manifest matches `fingerprint` (a JSON-able dict of settings).

    Use `PairCache.open`; methods take the backend name and source frame numbers.
    """

    def __init__(self, folder: Path, fingerprint: dict):
        self.folder = Path(folder)
        self.fingerprint = fingerprint

    @classmethod
    def open(cls, folder: str | os.PathLike, fingerprint: dict, create: bool, replace: bool = False) -> "PairCache":
        """The cache in `folder` for these settings.

        create: make the folder and its manifest when absent (the pairs stage and resumed
        runs); otherwise a missing cache is a UsageError (the chain stage). A manifest written
        for other settings (or not by this version) is a UsageError naming the first setting
        that differs, unless `replace`: then the folder is emptied and made again for these
        settings (the cache an --overwrite run keeps inside its own output folder).
        """
        folder = Path(folder)
        manifest = folder / MANIFEST
        expected = json.loads(json.dumps(fingerprint))  # the JSON view of the settings, as stored
        if replace and manifest.is_file() and _stored_settings(manifest) != expected:
            try:
                shutil.rmtree(folder)
            except OSError as exc:
                raise UsageError(f"cannot remove the pair cache {folder} of other settings ({exc.strerror or exc}); delete it by hand.") from None
        if not manifest.is_file():
            if not create:
                raise UsageError(f"the pair cache {folder} does not exist; run `mft-propagate pairs ... --cache {folder}` first.")
            try:
                folder.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise UsageError(f"cannot create the pair cache {folder} ({exc.strerror or exc}); choose another --cache.") from None
            text = json.dumps({"format": FORMAT, "settings": fingerprint}, indent=2, sort_keys=True)
            atomic_write(manifest, lambda temporary: temporary.write_text(text))
        settings = _stored_settings(manifest)
        if settings is None:
            raise UsageError(f"{manifest} is not a pair-cache manifest of this version; delete the folder {folder} or choose another --cache.")
        if settings != expected:
            key = next(k for k in sorted(set(settings) | set(expected)) if settings.get(k) != expected.get(k))
            raise UsageError(
                f"the pair cache {folder} was made with other settings ({key} {settings.get(key)!r}, this run {expected.get(key)!r}); "
                "choose another --cache folder or delete that one."
            )
        return cls(folder, fingerprint)

    def path(self, backend: str, left: int, target: int) -> Path:
        """Where the pair left -> target (source frame numbers) of `backend` is stored."""
        return self.folder / backend / f"{left}-{target}.npy"

    def has(self, backend: str, left: int, target: int) -> bool:
        return self.path(backend, left, target).is_file()

    def lookup(
        self,
        backend: str,
        left: int,
        target: int,
        shape: tuple[int, int] | None = None,
        frames: tuple[bytes, bytes] | None = None,
    ) -> Lookup:
        """The stored pair as CPU float32 tensors, checked: readable, (4, H, W) float32 with
        (H, W) = shape when given, finite, and computed from the frames whose digests are
        `frames` (left's, target's) when given."""
        path = self.path(backend, left, target)
        if not path.is_file():
            return Lookup()
        try:
            with _LOAD_LOCK:
                record = np.load(path, allow_pickle=False)
        except (OSError, ValueError, EOFError) as exc:
            return Lookup(problem=f"cannot be read ({type(exc).__name__})")
        if record.shape != () or record.dtype.names != ("pair", "frames") or record["frames"].shape != (2 * DIGEST_BYTES,):
            return Lookup(problem="is not a pair record of this version")
        block = record["pair"]
        if block.dtype != np.float32 or block.ndim != 3 or block.shape[0] != 4:
            return Lookup(problem=f"holds a {block.dtype} array of shape {block.shape}, not (4, H, W) float32")
        if shape is not None and block.shape[1:] != tuple(shape):
            return Lookup(problem=f"is {block.shape[2]}x{block.shape[1]}, not {shape[1]}x{shape[0]} as this run estimates")
        if not np.isfinite(block).all():
            return Lookup(problem="holds NaN or infinite values")
        if frames is not None and record["frames"].tobytes() != frames[0] + frames[1]:
            return Lookup(problem="was computed from other frames (the source changed since)")
        data = torch.from_numpy(np.ascontiguousarray(block))
        return Lookup(PairFlow(data[0:2], data[2:3], data[3:4]))

    def load(self, backend: str, left: int, target: int) -> PairFlow | None:
        """The stored pair when it is there and readable (no check against a run), else None."""
        return self.lookup(backend, left, target).pair

    def store(self, backend: str, left: int, target: int, pair: PairFlow, frames: tuple[bytes, bytes] | None = None) -> None:
        """Write one pair atomically, with the digests of the two frames it was computed from
        (None: unknown, and then it matches no frames)."""
        path = self.path(backend, left, target)
        block = torch.cat([pair.flow, pair.occlusion, pair.sigma]).detach().to("cpu", torch.float32).numpy()
        record = np.zeros((), _record_type(*block.shape[1:]))
        record["pair"] = block
        if frames is not None:
            record["frames"] = np.frombuffer(frames[0] + frames[1], np.uint8)

        def write(temporary: Path) -> None:
            with open(temporary, "wb") as handle:
                np.save(handle, record, allow_pickle=False)

        atomic_write(path, write)
