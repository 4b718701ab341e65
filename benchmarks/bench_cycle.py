"""Cycle consistency on real footage (run on demand, not a test): track frames A..B from A and
from B, follow every pixel of A to B and back, and report how far it lands from where it
started, over the pixels visible both ways.

    python3 benchmarks/bench_cycle.py [--clip PATH] [--first 0] [--last 59] [--size 320x180] [--backend classical] [--quality standard]

Prints the median loop error (pixels at --size), the share of loops under 1 px and the share of
frame A's pixels visible both ways. Reads ../shared/data/lioness.mp4 by default (non-commercial,
never copied into the project).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import av
import cv2
import numpy as np
import torch
import torch.nn.functional as F

from mft_propagate.commands.arguments import frame_size
from mft_propagate.commands.track import parse_backend_options
from mft_propagate.estimators.registry import EstimatorOptions
from mft_propagate.tracking.build import TrackerSpec, build_tracker

CLIP = Path(__file__).resolve().parents[2] / "shared" / "data" / "lioness.mp4"


def read_frames(path: Path, first: int, last: int, size: tuple[int, int]) -> list[np.ndarray]:
    """Frames first..last as (h, w, 3) uint8 RGB, area-averaged to size = (w, h)."""
    frames = []
    with av.open(str(path)) as container:
        for index, frame in enumerate(container.decode(video=0)):
            if index > last:
                break
            if index >= first:
                frames.append(cv2.resize(frame.to_ndarray(format="rgb24"), size, interpolation=cv2.INTER_AREA))
    return frames


def end_result(spec: TrackerSpec, frames: list[np.ndarray]):
    """The result of tracking frames[0] to frames[-1] (the last one MFT yields going forward)."""
    tracker = build_tracker(spec)
    result = None
    for index, item in tracker.track(frames, reference=0):
        if index == len(frames) - 1:
            result = item
    return result, tracker.occlusion_threshold


def cycle(forward, backward, threshold: float) -> tuple[np.ndarray, float]:
    """Loop errors (pixels) over the pixels visible both ways, and the share of such pixels."""
    h, w = forward.flow.shape[-2:]
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    there = torch.stack((xs, ys)) + forward.flow
    grid = torch.stack((there[0] * (2 / (w - 1)) - 1, there[1] * (2 / (h - 1)) - 1), -1)[None]
    sampled = F.grid_sample(torch.cat((backward.flow, backward.occlusion))[None], grid, align_corners=True)[0]
    back = there + sampled[:2]
    visible = (forward.occlusion[0] <= threshold) & (sampled[2] <= threshold)
    error = (back - torch.stack((xs, ys))).norm(dim=0)
    return error[visible].numpy(), float(visible.float().mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clip", type=Path, default=CLIP)
    parser.add_argument("--first", type=int, default=0)
    parser.add_argument("--last", type=int, default=59)
    parser.add_argument("--size", default="320x180")
    parser.add_argument("--backend", default="classical")
    parser.add_argument("--quality", default="standard")
    parser.add_argument("--backend-option", action="append", default=[], metavar="KEY=VALUE", help="as for the main job")
    args = parser.parse_args()
    height, width = frame_size(args.size, "--size")
    frames = read_frames(args.clip, args.first, args.last, (width, height))
    spec = TrackerSpec(backend=args.backend, quality=args.quality, options=EstimatorOptions(device="cpu", extra=parse_backend_options(args.backend_option)))
    start = time.perf_counter()
    forward, threshold = end_result(spec, frames)
    backward, _ = end_result(spec, frames[::-1])
    errors, share = cycle(forward, backward, threshold)
    print(f"{args.backend} {args.quality} at {args.size}, frames {args.first} -> {args.last} -> {args.first} "
          f"({time.perf_counter() - start:.0f} s)")
    print(f"cycle median {np.median(errors):.2f} px, < 1 px {100 * np.mean(errors < 1):.1f} %, "
          f"visible both ways {100 * share:.1f} %")


if __name__ == "__main__":
    main()
