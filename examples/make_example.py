"""Write the shipped example: examples/shot.mp4 (a generated 480x270 shot, 72 frames at 24 fps,
H.264 yuv420p) and examples/paint.png (RGBA letters "MFT" painted on frame 0's sprite that is
later partly hidden by another layer), from a fixed seed of the scene generator.

    python3 examples/make_example.py [--out DIR]

Then, for instance:
    mft-propagate examples/shot.mp4 --ref 0 --out flows/
    mft-propagate warp flows/ --paint examples/paint.png --plate examples/shot.mp4 --out painted/
"""
from __future__ import annotations

import argparse
from pathlib import Path

import av
import cv2
import numpy as np

from mft_propagate.coordinates import outside
from mft_propagate.evaluation.scenes import Scene, SceneConfig, generate_scene
from mft_propagate.output.atomic import atomic_write

CONFIG = SceneConfig(height=270, width=480, n_frames=72, seed=13, speed=2.5, noise=1.0, blur=0.5)
FPS = 24
CRF = 18


def write_h264(frames: np.ndarray, path: Path, fps: int = FPS, crf: int = CRF) -> None:
    """(T, H, W, 3) uint8 RGB -> H.264 yuv420p mp4, written atomically (output.atomic)."""

    def write(temporary: Path) -> None:
        with av.open(str(temporary), "w", format="mp4") as container:  # the temporary name has no .mp4
            stream = container.add_stream("libx264", rate=fps, options={"crf": str(crf), "preset": "slow"})
            stream.width, stream.height, stream.pix_fmt = frames.shape[2], frames.shape[1], "yuv420p"
            for frame in frames:
                container.mux(stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")))
            container.mux(stream.encode())

    atomic_write(path, write)


def occluded_sprite(scene: Scene) -> int:
    """The sprite whose reference pixels are most often hidden by a layer in front (not by
    leaving the frame): the layer where held-back paint shows best."""
    x, y = scene.positions[:, 0], scene.positions[:, 1]
    h, w = scene.layer.shape
    covered = ~outside(x, y, w, h) & ~scene.visible[:, 0]
    sprites = [k for k in np.unique(scene.layer) if k > 0]
    return max(sprites, key=lambda k: covered[:, scene.layer == k].mean())


def paint_letters(scene: Scene, layer: int, text: str = "MFT") -> np.ndarray:
    """(H, W, 4) uint8 RGBA: bold yellow letters with a dark outline, centred on `layer` in the
    reference frame and clipped to it, so that the paint belongs to that layer alone."""
    mine = scene.layer == layer
    # Centred on the layer's most interior visible point, sized to the room around it.
    room = cv2.distanceTransform(mine.astype(np.uint8), cv2.DIST_L2, 5)
    cy, cx = np.unravel_index(np.argmax(room), room.shape)
    font, thickness = cv2.FONT_HERSHEY_DUPLEX, 3
    (text_w, text_h), _ = cv2.getTextSize(text, font, 1.0, thickness)
    scale = 2.0 * room[cy, cx] / text_w
    thickness = max(2, int(round(thickness * scale)))
    (text_w, text_h), _ = cv2.getTextSize(text, font, scale, thickness)
    origin = (int(cx - text_w / 2), int(cy + text_h / 2))
    # Drawn at 4x and reduced, for smooth edges.
    big = 4
    h, w = mine.shape
    colour = np.zeros((h * big, w * big, 3), np.uint8)
    alpha = np.zeros((h * big, w * big), np.uint8)
    at = (origin[0] * big, origin[1] * big)
    cv2.putText(alpha, text, at, font, scale * big, 255, (thickness + 2) * big, cv2.LINE_AA)
    cv2.putText(colour, text, at, font, scale * big, (30, 20, 10), (thickness + 2) * big, cv2.LINE_AA)
    cv2.putText(colour, text, at, font, scale * big, (255, 214, 0), thickness * big, cv2.LINE_AA)
    colour = cv2.resize(colour, (w, h), interpolation=cv2.INTER_AREA)
    alpha = cv2.resize(alpha, (w, h), interpolation=cv2.INTER_AREA) * mine
    return np.dstack([colour, alpha.astype(np.uint8)])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent, help="folder for shot.mp4 and paint.png")
    args = parser.parse_args()
    scene = generate_scene(CONFIG)
    write_h264(scene.frames, args.out / "shot.mp4")
    paint = paint_letters(scene, occluded_sprite(scene))
    _, png = cv2.imencode(".png", cv2.cvtColor(paint, cv2.COLOR_RGBA2BGRA))
    atomic_write(args.out / "paint.png", lambda temporary: temporary.write_bytes(png.tobytes()))
    print(f"wrote {args.out / 'shot.mp4'} ({(args.out / 'shot.mp4').stat().st_size / 1e6:.2f} MB) and {args.out / 'paint.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
