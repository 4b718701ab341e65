"""Paint on two keyframes against paint on one, on generated scenes with exact ground truth
(run on demand, not a test).

    python3 benchmarks/bench_keyframes.py [--size 128] [--frames 40] [--seeds 3,5,8] [--quality standard]

Each scene is rendered, tracked with `mft-propagate SOURCE --ref 0,LAST` (the classical
backend), and painted with the exact paint of evaluation.scenes.paint_truth: discs fixed on
the layers themselves. One keyframe: the paint of frame 0 warped by `warp`; two keyframes:
the paints of frames 0 and LAST warped together (the default rule, and a hard choice of the
lowest sigma without seam or smoothing). Scored against the exact paint of every frame: IoU
of alpha > 0.5 over the whole shot. Two families: "pan" (the camera pans one frame width, so
frame 0's content leaves the frame and new content comes in) and "reveal" (the standard
motions: sprites sweep over the background and away, one runs out of the frame, so hidden
parts come into view).
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import OpenImageIO as oiio

from mft_propagate.composite.keyframes import BlendRule, KeyframeFlows, warp_keyframes
from mft_propagate.composite.shot import warp_shot
from mft_propagate.evaluation.scenes import SceneConfig, paint_truth, render_frames
from mft_propagate.keyframes import run_references
from mft_propagate.output.references import reference_folder
from mft_propagate.pipeline import TrackConfig


def write_sequence(config: SceneConfig, folder: Path) -> Path:
    folder.mkdir(parents=True)
    for t, image in enumerate(render_frames(config)):
        cv2.imwrite(str(folder / f"scene.{t:04d}.png"), image[..., ::-1])
    return folder / "scene.%04d.png"


def write_paint(path: Path, alpha: np.ndarray) -> Path:
    """A white paint layer with this alpha, 16-bit PNG (straight alpha)."""
    level = np.round(alpha * 65535).astype(np.uint16)
    white = np.full_like(level, 65535)
    cv2.imwrite(str(path), np.dstack([white, white, white, level]))
    return path


def alphas(paths: list[Path]) -> np.ndarray:
    """(T, H, W) alpha of the warped EXRs."""
    out = []
    for path in paths:
        image = oiio.ImageInput.open(str(path))
        out.append(image.read_image(oiio.FLOAT)[..., 3])
        image.close()
    return np.stack(out)


def iou(predicted: np.ndarray, truth: np.ndarray) -> float:
    p, t = predicted > 0.5, truth > 0.5
    return float((p & t).sum() / max(1, (p | t).sum()))


def score(config: SceneConfig, root: Path, quality: str) -> dict[str, float]:
    last = config.n_frames - 1
    source = write_sequence(config, root / "frames")
    truth = paint_truth(config)
    paints = {k: write_paint(root / f"paint{k}.png", truth[k]) for k in (0, last)}
    flows = root / "flows"
    run_references(TrackConfig(source=source, reference=0, out_dir=flows, quality=quality), [0, last])
    one = warp_shot(reference_folder(flows, 0), paints[0], root / "one")
    keyframes = KeyframeFlows.open(flows)
    two = warp_keyframes(keyframes, paints, root / "two")
    hard = warp_keyframes(keyframes, paints, root / "hard", rule=BlendRule(seam_ratio=1.0 + 1e-6, smoothing=0))
    return {
        "one": iou(alphas(one.edits), truth),
        "two": iou(alphas(two.edits), truth),
        "hard": iou(alphas(hard.edits), truth),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--seeds", default="3,5,8")
    parser.add_argument("--quality", default="standard")
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    families = {
        "pan": lambda seed: SceneConfig(height=args.size, width=args.size, n_frames=args.frames, seed=seed, pan=1.0, n_layers=2),
        "reveal": lambda seed: SceneConfig(height=args.size, width=args.size, n_frames=args.frames, seed=seed),
    }
    print(f"{args.size}x{args.size}, {args.frames} frames, classical {args.quality}; IoU of alpha > 0.5 over the whole shot")
    print("| scene | keyframe 0 | keyframes 0 + last | same, hard lowest-sigma choice |")
    print("| --- | ---: | ---: | ---: |")
    totals: dict[str, list[dict[str, float]]] = {}
    start = time.perf_counter()
    for family, make in families.items():
        for seed in seeds:
            with tempfile.TemporaryDirectory() as folder:
                row = score(make(seed), Path(folder), args.quality)
            totals.setdefault(family, []).append(row)
            print(f"| {family} {seed} | {row['one']:.3f} | {row['two']:.3f} | {row['hard']:.3f} |", flush=True)
    for family, rows in totals.items():
        mean = {key: float(np.mean([r[key] for r in rows])) for key in rows[0]}
        print(f"| **{family}, mean** | {mean['one']:.3f} | {mean['two']:.3f} | {mean['hard']:.3f} |")
    print(f"({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
