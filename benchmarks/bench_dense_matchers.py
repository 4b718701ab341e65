"""Frames/s of the dense-matcher backends on MFT's pair schedule, with synthetic weights.

MFT tracking forward from frame 0 evaluates, for each frame t, the pairs (left, t) with left
in {0} + {t - d for d in 1, 2, 4, 8, 16, 32 if t - d >= 0}; this runs that schedule through
each backend's PairEstimator (per-frame features cached, the pairs of one target batched) on
a synthetic panning clip, with the recipe's synthetic weights (no checkpoint needed), and
prints one line per backend: frames/s, pairs/s, wall and CPU seconds.

    python3 benchmarks/bench_dense_matchers.py [--backend roma dkm] [--coarse 224] [--upsample 448|none]
                                               [--frames 4] [--size 240 320] [--device cpu] [--threads N]

--coarse / --upsample default to each backend's own defaults (the paper's: RoMa 560 / 864),
which take minutes per frame on a CPU.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from synthetic_weights import synthetic_state_dict  # noqa: E402

from mft_propagate.device import resolve_device  # noqa: E402

DELTAS = (1, 2, 4, 8, 16, 32)


def roma(extra: dict[str, Any], device: torch.device):
    """RoMa outdoor with synthetic weights, settings from `extra` (as EstimatorOptions.extra)."""
    from mft_propagate.estimators.roma import DINOV2_FILE, MATCHER_FILE, published_layout
    from mft_propagate.estimators.roma.estimator import RoMaEstimator
    from mft_propagate.estimators.roma.settings import RoMaSettings
    from mft_propagate.estimators.settings import parse_settings
    from mft_propagate.estimators.roma.model import load_roma

    states = [synthetic_state_dict({"tensors": published_layout(name)}) for name in (MATCHER_FILE, DINOV2_FILE)]
    return RoMaEstimator(load_roma(*states), parse_settings(RoMaSettings, extra, "roma"), device)


def dkm(extra: dict[str, Any], device: torch.device):
    """DKMv3 outdoor with synthetic weights, settings from `extra`."""
    from mft_propagate.estimators.dkm.checkpoint import dkm_from_state_dict, published_layout
    from mft_propagate.estimators.dkm.estimator import DKMEstimator
    from mft_propagate.estimators.dkm.settings import DKMSettings
    from mft_propagate.estimators.settings import parse_settings

    model = dkm_from_state_dict(synthetic_state_dict({"tensors": published_layout()}))
    return DKMEstimator(model, device, settings=parse_settings(DKMSettings, extra, "dkm"))


BACKENDS: dict[str, Callable[[dict[str, Any], torch.device], Any]] = {"roma": roma, "dkm": dkm}


def mft_schedule(n_frames: int) -> list[tuple[int, list[int]]]:
    """(t, lefts) for t = 1 .. n-1 tracked forward from reference 0, lefts in MFT's order."""
    return [(t, list(dict.fromkeys([0] + [t - d for d in DELTAS if t - d >= 0]))) for t in range(1, n_frames)]


def panning_clip(n_frames: int, height: int, width: int) -> list[np.ndarray]:
    """A blocky random texture moving 2 px right and 1 px down per frame, (H, W, 3) uint8."""
    rng = np.random.default_rng(0)
    blocks = rng.uniform(0, 255, (height // 6 + n_frames, width // 6 + n_frames, 3)).astype(np.float32)
    texture = np.kron(blocks, np.ones((6, 6, 1), np.float32)).astype(np.uint8)
    return [np.ascontiguousarray(texture[t : t + height, 2 * t : 2 * t + width]) for t in range(n_frames)]


def bench(name: str, extra: dict[str, Any], frames: list[np.ndarray], device: torch.device) -> str:
    """One line: the backend's throughput on MFT's schedule over `frames`."""
    estimator = BACKENDS[name](extra, device)
    estimator(frames[0], frames[1])  # warm-up: first-call allocations are not timed
    schedule = mft_schedule(len(frames))
    if device.type == "cuda":
        torch.cuda.synchronize(device)
        torch.cuda.reset_peak_memory_stats(device)
    start, start_cpu = time.perf_counter(), time.process_time()
    for t, lefts in schedule:
        estimator.pairs([(left, frames[left]) for left in lefts], (t, frames[t]))
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    wall, cpu = time.perf_counter() - start, time.process_time() - start_cpu
    n_pairs = sum(len(lefts) for _, lefts in schedule)
    memory = f", peak {torch.cuda.max_memory_allocated(device) / 2**30:.2f} GiB" if device.type == "cuda" else ""
    settings = getattr(estimator, "settings", "")
    # CPU seconds as well as wall: on a shared machine the wall clock also counts other work.
    return (
        f"{name}: {len(schedule) / wall:.3f} frames/s, {n_pairs / wall:.3f} pairs/s "
        f"({len(schedule)} frames, {n_pairs} pairs, {wall:.1f} s wall, {cpu:.1f} s CPU{memory}) {settings}"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", nargs="+", choices=sorted(BACKENDS), default=["roma"])
    parser.add_argument("--coarse", help="coarse working resolution, e.g. 224 or 224x308 (default: the backend's)")
    parser.add_argument("--upsample", help="upsample resolution, e.g. 448, or none (default: the backend's)")
    parser.add_argument("--frames", type=int, default=4, help="frames of the clip (at least 2)")
    parser.add_argument("--size", type=int, nargs=2, default=(240, 320), metavar=("H", "W"))
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads(), help="intra-op CPU threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    device = resolve_device(args.device)
    extra = {}
    if args.coarse:
        extra["coarse_resolution"] = args.coarse
    if args.upsample:
        extra["upsample_resolution"] = args.upsample
    frames = panning_clip(max(args.frames, 2), *args.size)
    print(f"clip {args.size[1]}x{args.size[0]}, {len(frames)} frames, device {device}, {args.threads} CPU thread(s)")
    with torch.inference_mode():
        for name in args.backend:
            print(bench(name, extra, frames, device), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
