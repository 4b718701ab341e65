"""Two keyframes on real footage (run on demand, not a test): the lioness clip tracked from
frames 0 and 149, its paint layer warped from frame 0 alone and from frames 0 and 149.

    python3 benchmarks/bench_keyframes_lioness.py [--size 640x360] [--previews DIR]

There is no ground truth, so it reports consistency: the cycle 0 -> 149 -> 0 through the two
references' tracks (bench_cycle's measure: median loop error, share under 1 px, share visible
both ways); per frame, how much paint shows with one and two keyframes, the IoU of the two
results, and the share of the shown paint that keyframe 149 gave (the hand-over). The paint of
keyframe 149 is what the one-keyframe warp shows on frame 149 (an artist's starting point,
here left untouched). --previews writes the composites of a few frames, one and two
keyframes side by side, and the keyframe map, to look at. Reads ../shared/data (non-commercial,
never copied into the project; the resized frames live in a temporary folder).
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import OpenImageIO as oiio

from bench_cycle import CLIP, cycle, read_frames
from mft_propagate.commands.arguments import parse_size
from mft_propagate.composite.keyframes import KeyframeFlows, warp_keyframes
from mft_propagate.composite.shot import warp_shot
from mft_propagate.keyframes import run_references
from mft_propagate.output.exr import frame_path, read_frame
from mft_propagate.output.references import reference_folder
from mft_propagate.pipeline import TrackConfig

PAINT = CLIP.with_name("lioness_paint.png")
SHOWN = (0, 30, 60, 90, 110, 130, 149)


def read_exr(path: Path) -> np.ndarray:
    image = oiio.ImageInput.open(str(path))
    pixels = image.read_image(oiio.FLOAT)
    image.close()
    return pixels


def resized_paint(size: tuple[int, int], path: Path) -> Path:
    """The paint layer at size = (w, h): premultiplied, area-averaged, back to straight, 16-bit PNG."""
    bgra = cv2.imread(str(PAINT), cv2.IMREAD_UNCHANGED).astype(np.float32) / 255.0
    bgra[..., :3] *= bgra[..., 3:]
    small = cv2.resize(bgra, size, interpolation=cv2.INTER_AREA)
    alpha = small[..., 3:]
    small[..., :3] = np.where(alpha > 1e-6, small[..., :3] / np.maximum(alpha, 1e-6), 0.0)
    cv2.imwrite(str(path), np.round(np.clip(small, 0, 1) * 65535).astype(np.uint16))
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", default="640x360")
    parser.add_argument("--quality", default="standard")
    parser.add_argument("--previews", type=Path, help="write preview frames here")
    args = parser.parse_args()
    if not CLIP.is_file() or not PAINT.is_file():
        raise SystemExit(f"{CLIP} or {PAINT} is missing; this benchmark needs the shared data.")
    height, width = parse_size(args.size, "--size")
    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder)
        frames = read_frames(CLIP, 0, 149, (width, height))
        (root / "frames").mkdir()
        for t, image in enumerate(frames):
            cv2.imwrite(str(root / "frames" / f"lioness.{t:04d}.png"), image[..., ::-1])
        last = len(frames) - 1
        start = time.perf_counter()
        flows = root / "flows"
        summary = run_references(TrackConfig(source=root / "frames" / "lioness.%04d.png", reference=0, out_dir=flows, quality=args.quality), [0, last])
        tracked = time.perf_counter() - start
        paint0 = resized_paint((width, height), root / "paint0.png")
        one = warp_shot(reference_folder(flows, 0), paint0, root / "one", plate=root / "frames" / "lioness.%04d.png")
        paint_last = root / f"paint{last}.exr"
        paint_last.write_bytes(one.edits[last].read_bytes())  # premultiplied EXR: the one-keyframe result on frame `last`
        two = warp_keyframes(KeyframeFlows.open(flows), {0: paint0, last: paint_last}, root / "two", plate=root / "frames" / "lioness.%04d.png")

        forward = read_frame(frame_path(reference_folder(flows, 0), "lioness", last))
        backward = read_frame(frame_path(reference_folder(flows, last), "lioness", 0))
        errors, share = cycle(forward.result, backward.result, forward.info.occlusion_threshold)
        print(f"lioness at {args.size}, classical {args.quality}, references 0 and {last}: tracked in {tracked:.0f} s, "
              f"{summary.counts.computed} pairs estimated, {summary.counts.reused} shared")
        print(f"cycle 0 -> {last} -> 0: median {np.median(errors):.2f} px, < 1 px {100 * np.mean(errors < 1):.1f} %, "
              f"visible both ways {100 * share:.1f} %")
        print("| frame | paint shown, keyframe 0 | paint shown, keyframes 0 + 149 | IoU of the two | share from keyframe 149 |")
        print("| ---: | ---: | ---: | ---: | ---: |")
        reference_area = max(float(read_exr(one.edits[0])[..., 3].sum()), 1e-6)
        changes = []
        previous = None
        for t in range(len(frames)):
            a = read_exr(one.edits[t])[..., 3]
            b = read_exr(two.edits[t])
            shown = b[..., 3] > 0.5
            late = float((b[..., 4][shown] == last).mean()) if shown.any() else 0.0
            if previous is not None:
                changes.append(abs(late - previous))
            previous = late
            if t in SHOWN:
                overlap = ((a > 0.5) & shown).sum() / max(1, ((a > 0.5) | shown).sum())
                print(f"| {t} | {a.sum() / reference_area:.2f} | {b[..., 3].sum() / reference_area:.2f} | {overlap:.3f} | {late:.2f} |")
        print(f"share from keyframe {last}: largest change between consecutive frames {max(changes):.3f}, mean {np.mean(changes):.4f}")
        if args.previews is not None:
            args.previews.mkdir(parents=True, exist_ok=True)
            for t in (60, 110, 130, last):
                left = read_exr(one.composites[t])[..., :3]
                right = read_exr(two.composites[t])[..., :3]
                label = read_exr(two.edits[t])[..., 4]
                colours = np.zeros_like(right)
                colours[label == 0] = (0.9, 0.3, 0.2)
                colours[label == last] = (0.2, 0.5, 0.9)
                strip = np.concatenate([left, right, colours], axis=1)
                cv2.imwrite(str(args.previews / f"lioness_keyframes.{t:04d}.png"), np.round(np.clip(strip[..., ::-1], 0, 1) * 255).astype(np.uint8))
            print(f"previews (keyframe 0 | keyframes 0 + {last} | keyframe map, red 0, blue {last}) in {args.previews}")


if __name__ == "__main__":
    main()
