"""The GPU check: RAFT, RoMa and DKM on a CUDA device, with the test vectors' synthetic weights.

For each backend, size and precision it runs MFT's pair schedule (the paper's gaps) over a
panning clip and prints frames/s; then, per backend, it evaluates one pair on the CPU and on
the GPU (fp32 and fp16) with the same settings and prints the largest and the 99th-percentile
difference of the flows and the largest difference of occlusion and sigma. The weights are
written as checkpoint files of the published layouts into a temporary folder and loaded
through the backends' own loading code, so what runs is what a user runs.

    python3 benchmarks/gpu_check.py [--sizes 512x512,1280x720] [--frames 8] [--backends raft,roma,dkm]
                                    [--device cuda] [--precisions fp32,fp16]

Meant to finish in under 5 minutes on one data-centre GPU with the defaults. The CPU side of
the difference check runs at 256x256 (RoMa and DKM at reduced coarse resolutions there, the
same on both devices), because the paper's resolutions take minutes a pair on a CPU. On a
machine without CUDA, `--device cpu --light --sizes 64x64 --frames 3` runs the same code as a smoke
test (--light: the comparison's reduced settings for the timings too).
"""
from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from synthetic_weights import synthetic_state_dict  # noqa: E402

from mft_propagate.estimators.registry import EstimatorOptions, build_estimator  # noqa: E402

DELTAS = (1, 2, 4, 8, 16, 32)
# Settings of the CPU-vs-GPU comparison (cheap enough for a CPU, identical on both devices).
COMPARE_SIZE = (256, 256)
COMPARE_EXTRA = {"raft": {}, "roma": {"coarse_resolution": 224, "upsample_resolution": "none"}, "dkm": {"coarse_resolution": "224x224", "upsample_resolution": "none"}}


def write_synthetic_weights(folder: Path) -> Path:
    """The three backends' checkpoint files, synthetic values in the published layouts."""
    from mft_propagate.estimators.dkm.checkpoint import CHECKPOINT as DKM_FILE
    from mft_propagate.estimators.dkm.checkpoint import published_layout as dkm_layout
    from mft_propagate.estimators.raft.checkpoint import CHECKPOINT as RAFT_FILE
    from mft_propagate.estimators.roma import DINOV2_FILE, MATCHER_FILE
    from mft_propagate.estimators.roma import published_layout as roma_layout
    from mft_propagate.weights import schema_of

    layouts = {
        RAFT_FILE: schema_of(RAFT_FILE)["tensors"],
        MATCHER_FILE: roma_layout(MATCHER_FILE),
        DINOV2_FILE: roma_layout(DINOV2_FILE),
        DKM_FILE: dkm_layout(),
    }
    for name, layout in layouts.items():
        torch.save(synthetic_state_dict({"tensors": layout}), folder / name)
    return folder


def panning_clip(n_frames: int, height: int, width: int) -> list[np.ndarray]:
    """A smooth random texture moving 2 px right and 1 px down per frame, (H, W, 3) uint8."""
    rng = np.random.default_rng(0)
    blocks = rng.uniform(0, 255, (height // 8 + n_frames + 2, width // 8 + 2 * n_frames + 2, 3)).astype(np.float32)
    texture = np.kron(blocks, np.ones((8, 8, 1), np.float32)).astype(np.uint8)
    return [np.ascontiguousarray(texture[t : t + height, 2 * t : 2 * t + width]) for t in range(n_frames)]


def schedule(n_frames: int) -> list[tuple[int, list[int]]]:
    """(t, lefts) for t = 1 .. n-1 tracked forward from frame 0, lefts in MFT's order."""
    return [(t, list(dict.fromkeys([0] + [t - d for d in DELTAS if t - d >= 0]))) for t in range(1, n_frames)]


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def speed(backend: str, weights: Path, device: str, precision: str, size: tuple[int, int], n_frames: int, extra: dict) -> str:
    """One line: frames/s of the backend on MFT's schedule over a panning clip."""
    estimator = build_estimator(backend, EstimatorOptions(device=device, precision=precision, weights_dir=weights, extra=dict(extra)))
    frames = panning_clip(n_frames, *size)
    estimator(frames[0], frames[1])  # warm-up: kernel selection and first allocations are not timed
    if hasattr(estimator, "reset"):
        estimator.reset()
    if device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats()
    _sync(device)
    start = time.perf_counter()
    pairs = 0
    for t, lefts in schedule(n_frames):
        estimator.pairs([(left, frames[left]) for left in lefts], (t, frames[t]))
        pairs += len(lefts)
    _sync(device)
    wall = time.perf_counter() - start
    memory = f", peak {torch.cuda.max_memory_allocated() / 2**30:.2f} GiB" if device.startswith("cuda") else ""
    return f"{backend:<6}{size[1]}x{size[0]:<6}{precision:<6}{(n_frames - 1) / wall:8.2f} frames/s  {pairs / wall:7.2f} pairs/s  ({wall:.1f} s{memory})"


def difference(backend: str, weights: Path, device: str, precision: str) -> str:
    """One line: the largest CPU-vs-device differences of one pair, the same settings on both."""
    frames = panning_clip(2, *COMPARE_SIZE)
    extra = COMPARE_EXTRA[backend]
    results = []
    for where, prec in (("cpu", "fp32"), (device, precision)):
        estimator = build_estimator(backend, EstimatorOptions(device=where, precision=prec, weights_dir=weights, extra=dict(extra)))
        results.append(estimator(frames[0], frames[1]).to("cpu"))
    cpu, gpu = results
    flow = (cpu.flow - gpu.flow).norm(dim=0).flatten()
    finite = torch.isfinite(cpu.sigma) & torch.isfinite(gpu.sigma)
    sigma = float((cpu.sigma - gpu.sigma)[finite].abs().max()) if finite.any() else math.nan
    return (
        f"{backend:<6}{precision:<6}flow max {float(flow.max()):.2e} px, p99 {float(flow.quantile(0.99)):.2e} px; "
        f"occlusion max {float((cpu.occlusion - gpu.occlusion).abs().max()):.2e}; sigma max {sigma:.2e} px"
    )


def _sizes(text: str) -> list[tuple[int, int]]:
    """'512x512,1280x720' (WIDTHxHEIGHT) -> [(height, width)]."""
    sizes = []
    for item in text.split(","):
        width, height = (int(v) for v in item.lower().split("x"))
        sizes.append((height, width))
    return sizes


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backends", default="raft,roma,dkm")
    parser.add_argument("--sizes", default="512x512,1280x720", help="WIDTHxHEIGHT, comma-separated")
    parser.add_argument("--precisions", default="fp32,fp16")
    parser.add_argument("--frames", type=int, default=8, help="frames of the clip (at least 2)")
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--light", action="store_true", help="time with the comparison's reduced settings instead of the published ones")
    args = parser.parse_args()
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        print("gpu_check: no CUDA device here; run it on a GPU machine, or with --device cpu as a smoke test.", file=sys.stderr)
        return 2
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    precisions = [p.strip() for p in args.precisions.split(",") if p.strip()]
    if args.device == "cpu":
        precisions = ["fp32"]  # half precision is a GPU setting
    name = torch.cuda.get_device_name() if args.device.startswith("cuda") else "CPU"
    print(f"device {name}, torch {torch.__version__}, {args.frames} frames per clip, MFT's gaps {DELTAS}")
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="mft-gpu-check-") as tmp, torch.inference_mode():
        weights = write_synthetic_weights(Path(tmp))
        print("speed (frames/s on MFT's pair schedule):")
        for backend in backends:
            for size in _sizes(args.sizes):
                for precision in precisions:
                    extra = COMPARE_EXTRA[backend] if args.light else {}
                    print("  " + speed(backend, weights, args.device, precision, size, max(2, args.frames), extra), flush=True)
        print(f"CPU vs {args.device} on one {COMPARE_SIZE[1]}x{COMPARE_SIZE[0]} pair:")
        for backend in backends:
            for precision in precisions:
                print("  " + difference(backend, weights, args.device, precision), flush=True)
    print(f"done in {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
