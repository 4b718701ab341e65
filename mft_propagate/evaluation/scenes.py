"""Synthetic shots with exact dense ground truth for every pixel of the reference frame.

A scene is a stack of layers, back to front: a background seen by a moving camera (one
homography per frame) and textured sprites, each with an affine motion and a smooth
non-rigid displacement, which occlude each other, leave the frame and change brightness.
Frames are rendered by backward mapping: every image pixel looks up its canonical position
in each layer's texture, and the layers are composited front over back; blur and noise come
last. The ground truth follows from the same maps: a reference pixel belongs to the
frontmost layer there, and its position in frame t is where that layer carries its canonical
point; it is visible when it lies inside the frame and no layer in front of it covers it.

Convention: positions in pixels, x first, pixel centres at integer coordinates; "inside the
frame" is [0, W) x [0, H), as for the tracker. Textures are procedural (no images are read),
or, with `SceneConfig.texture_clip`, cut from the frames of a video (`real_texture_scenes`:
the shipped example clip); the ground truth never depends on the texture, only on the
motions. The seed decides everything else, so a config always gives the same scene (for a
clip: the same decoded frames).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

_COVER = 0.5  # a layer covers a point where its alpha exceeds this

# The project's shipped example clip (480 x 270, 72 frames), the texture source of
# `real_texture_scenes`; it lives in the source checkout, next to the package.
EXAMPLE_CLIP = Path(__file__).resolve().parents[2] / "examples" / "shot.mp4"


@dataclass(frozen=True)
class SceneConfig:
    """What a scene looks like; equal configs give identical scenes.

    height, width: frame size in pixels; n_frames: length; reference: the frame whose
    pixels get ground truth; n_layers: sprites over the background (their motions cycle
    through a slow drift, a sweep that passes over the others and comes back, and a run
    out of the frame); speed: pixels per frame of the fastest sprite; camera: scale of the
    camera motion (0 = static); deformation: amplitude in pixels of the non-rigid motion;
    brightness: relative amplitude of each layer's gain over time; noise: std of additive
    Gaussian noise in 8-bit levels; blur: sigma in pixels of the lens blur (0 = none);
    sprite_spin: the fastest sprite rotation, degrees per frame; sprite_zoom: relative
    amplitude of each sprite's scale change (spin, zoom, camera and deformation all 0 = pure
    translations); texture_clip: path of a video whose frames texture the layers instead of
    procedural textures (None = procedural); pan: a steady camera pan to the right on top of
    the camera motion, in frame widths over the whole shot (1 = the reference frame's
    background has left the frame by the end, and new background has come in).
    """

    height: int = 256
    width: int = 256
    n_frames: int = 48
    seed: int = 0
    reference: int = 0
    n_layers: int = 3
    speed: float = 3.0
    camera: float = 1.0
    deformation: float = 3.0
    brightness: float = 0.15
    noise: float = 2.0
    blur: float = 0.6
    sprite_spin: float = 1.0
    sprite_zoom: float = 0.08
    texture_clip: str | None = None
    pan: float = 0.0


@dataclass
class Scene:
    """A rendered scene and its ground truth.

    frames: (T, H, W, 3) uint8 RGB.
    positions: (T, 2, H, W) float32, pixels, x first: where each pixel of the reference frame
        is in frame t (positions[reference] is the pixel grid itself).
    visible: (T, 1, H, W) bool: the reference pixel is inside frame t and not covered.
    layer: (H, W) int8: the layer each reference pixel belongs to, 0 = background, then the
        sprites back to front.
    """

    config: SceneConfig
    frames: np.ndarray
    positions: np.ndarray
    visible: np.ndarray
    layer: np.ndarray

    @property
    def reference(self) -> int:
        return self.config.reference

    @property
    def flow(self) -> np.ndarray:
        """(T, 2, H, W) float32: the true displacement from the reference grid, pixels."""
        h, w = self.layer.shape
        grid = np.stack(np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32)))
        return self.positions - grid[None]


def standard_scenes() -> list[SceneConfig]:
    """The fixed benchmark set of the README table: five 256 x 256 scenes of 48 frames."""
    return [SceneConfig(seed=seed) for seed in (11, 23, 37, 41, 59)]


def real_texture_scenes(clip: Path | str = EXAMPLE_CLIP) -> list[SceneConfig]:
    """The real-texture set: five 256 x 256 scenes of 48 frames, with the motions, occlusions,
    brightness changes and noise of the standard set, textured with frames of `clip` (the
    shipped example clip by default): one frame behind a moving camera, crops of other frames
    on the sprites. Raises UsageError when the clip is missing."""
    from ..errors import UsageError

    clip = Path(clip)
    if not clip.is_file():
        raise UsageError(
            f"texture clip '{clip}' does not exist; the real-texture scenes need examples/shot.mp4 of a source checkout."
        )
    return [SceneConfig(seed=seed, texture_clip=str(clip)) for seed in (101, 131, 151, 181, 191)]


def generate_scene(config: SceneConfig) -> Scene:
    """Render `config` and compute its ground truth (see the module docstring)."""
    layers = _layers(config)
    h, w = config.height, config.width
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)

    frames = np.stack(list(render_frames(config)))
    owner = _owner(layers, config.reference, xs, ys)
    positions = np.empty((config.n_frames, 2, h, w), np.float32)
    visible = np.empty((config.n_frames, 1, h, w), bool)
    for k, layer in enumerate(layers):
        mine = owner == k
        if not mine.any():
            continue
        canonical = layer.to_canonical(config.reference, xs[mine], ys[mine])
        for t in range(config.n_frames):
            x, y = layer.from_canonical(t, *canonical)
            shown = (x >= 0) & (x < w) & (y >= 0) & (y < h)
            for front in layers[k + 1 :]:
                shown &= front.alpha(t, x, y) <= _COVER
            positions[t, 0][mine], positions[t, 1][mine] = x, y
            visible[t, 0][mine] = shown
    # The reference frame is the identity by definition: no rounding from the round trip.
    positions[config.reference] = np.stack([xs, ys]).astype(np.float32)
    visible[config.reference] = True
    return Scene(config, frames, positions, visible, owner.astype(np.int8))


def paint_truth(config: SceneConfig, cell: float = 16.0, radius: float = 5.0) -> np.ndarray:
    """(T, H, W) float32 alpha in [0, 1] of a paint made on the layers themselves: discs of
    `radius` pixels on a grid of `cell` pixels in each layer's own (texture) coordinates,
    shifted per layer, antialiased over 1 px. Each frame shows the discs of the frontmost
    layer at each pixel, so painting keyframe k means painting paint_truth(config)[k], and
    any frame's exact answer is its own slice, also where no keyframe saw that content."""
    layers = _layers(config)
    h, w = config.height, config.width
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    truth = np.zeros((config.n_frames, h, w), np.float32)
    for t in range(config.n_frames):
        owner = _owner(layers, t, xs, ys)
        for k, layer in enumerate(layers):
            mine = owner == k
            if not mine.any():
                continue
            u, v = layer.to_canonical(t, xs[mine], ys[mine])
            offset = 0.37 * cell * k  # each layer's discs on its own grid
            du = np.mod(u + offset, cell) - cell / 2
            dv = np.mod(v + offset, cell) - cell / 2
            truth[t][mine] = np.clip(radius + 0.5 - np.hypot(du, dv), 0.0, 1.0)
    return truth


def _layers(config: SceneConfig) -> list:
    if not 0 <= config.reference < config.n_frames:
        raise ValueError(f"reference {config.reference} outside the {config.n_frames} frames")
    rng = np.random.default_rng(config.seed)
    if config.texture_clip is None:
        textures = _ProceduralTextures()
    else:
        textures = _ClipTextures(_clip_frames(config.texture_clip), config.height, config.width)
    return [_Background(rng, config, textures)] + [_Sprite(rng, config, k, textures) for k in range(config.n_layers)]


def render_frames(config: SceneConfig) -> Iterator[np.ndarray]:
    """The scene's frames one at a time, (H, W, 3) uint8 RGB, without the ground truth: what a
    long generated shot needs (the frames of generate_scene(config), in order, in constant memory)."""
    layers = _layers(config)
    noise_rng = np.random.default_rng([config.seed, 1])
    ys, xs = np.mgrid[0 : config.height, 0 : config.width].astype(np.float64)
    for t in range(config.n_frames):
        yield _render(layers, t, xs, ys, config, noise_rng)


def _render(layers, t, xs, ys, config: SceneConfig, noise_rng: np.random.Generator) -> np.ndarray:
    image = np.zeros(xs.shape + (3,), np.float32)
    for layer in layers:
        colour, alpha = layer.sample(t, xs, ys)
        image = image * (1.0 - alpha[..., None]) + colour * alpha[..., None]
    if config.blur > 0:
        image = cv2.GaussianBlur(image, (0, 0), config.blur)
    if config.noise > 0:
        image = image + noise_rng.normal(0.0, config.noise, image.shape).astype(np.float32)
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def _owner(layers, t: int, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    owner = np.zeros(xs.shape, np.int64)
    for k, layer in enumerate(layers[1:], start=1):
        owner[layer.alpha(t, xs, ys) > _COVER] = k
    return owner


def _texture(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """(height, width, 3) float32 in 0..255: coloured multi-octave noise with a pattern on top
    (stripes, checker or blobs), textured at every scale so that flow is well defined."""
    base = np.zeros((height, width, 3), np.float32)
    for cell, amplitude in ((40, 1.0), (20, 0.8), (10, 0.65), (5, 0.5), (3, 0.4)):
        grid = rng.standard_normal((height // cell + 3, width // cell + 3, 3)).astype(np.float32)
        big = cv2.resize(grid, ((width // cell + 3) * cell, (height // cell + 3) * cell), interpolation=cv2.INTER_CUBIC)
        base += amplitude * big[cell : cell + height, cell : cell + width]
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)
    angle = rng.uniform(0, np.pi)
    along = xs * np.cos(angle) + ys * np.sin(angle)
    kind = rng.integers(3)
    period = rng.uniform(10, 24)
    if kind == 0:
        pattern = np.sin(2 * np.pi * along / period)
    elif kind == 1:
        across = -xs * np.sin(angle) + ys * np.cos(angle)
        pattern = np.tanh(3 * np.sin(np.pi * along / period) * np.sin(np.pi * across / period))
    else:
        pattern = np.zeros_like(xs)
        for _ in range(max(4, height * width // 900)):
            cx, cy, r = rng.uniform(0, width), rng.uniform(0, height), rng.uniform(3, 10)
            pattern += rng.choice((-1.5, 1.5)) * np.exp(-((xs - cx) ** 2 + (ys - cy) ** 2) / (2 * r * r))
    base += 1.2 * pattern[..., None] * rng.uniform(-1, 1, 3).astype(np.float32)
    mixing = rng.uniform(-1, 1, (3, 3)).astype(np.float32) + 1.5 * np.eye(3, dtype=np.float32)
    colour = base.reshape(-1, 3) @ mixing.T
    colour = (colour - colour.mean(0)) / (colour.std(0) + 1e-6)
    centre = rng.uniform(70, 185, 3).astype(np.float32)
    return np.clip(centre + 45 * colour, 0, 255).reshape(height, width, 3).astype(np.float32)


class _ProceduralTextures:
    """Texture source of the standard scenes: `_texture`, drawing from the scene's generator
    (in the order the layers are built, so the standard scenes never change)."""

    def background(self, rng: np.random.Generator, height: int, width: int) -> np.ndarray:
        return _texture(rng, height, width)

    def sprite(self, rng: np.random.Generator, size: int) -> np.ndarray:
        return _texture(rng, size, size)


@lru_cache(maxsize=2)
def _clip_frames(path: str) -> np.ndarray:
    """(F, h, w, 3) uint8 RGB: every frame of the video at `path`, decoded once per process
    (read-only, shared by all the scenes textured with it). Raises UsageError when the file is
    missing or not a decodable video."""
    import av

    from ..errors import UsageError

    if not Path(path).is_file():
        raise UsageError(f"texture clip '{path}' does not exist; pass a video file.")
    try:
        with av.open(path) as container:
            frames = [frame.to_ndarray(format="rgb24") for frame in container.decode(video=0)]
    except Exception as exc:  # any demux or decode failure means the file is not a usable video
        raise UsageError(f"texture clip '{path}' is not a readable video ({exc}); pass a video file.") from exc
    if not frames:
        raise UsageError(f"texture clip '{path}' has no video frames; pass a video file.")
    stack = np.stack(frames)
    stack.flags.writeable = False
    return stack


def _resize(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """(h, w, 3) -> (height, width, 3) float32 in 0..255: area averaging to shrink (no
    aliasing), bicubic to enlarge."""
    shrink = height < image.shape[0] or width < image.shape[1]
    resized = cv2.resize(image.astype(np.float32), (width, height), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_CUBIC)
    return np.clip(resized, 0, 255)


class _ClipTextures:
    """Texture source of the real-texture scenes: frames of a clip, all magnified by the one
    factor that makes a clip frame just cover the scene's frame, so the background and the
    sprites keep the footage's grain relative to each other (above the clip's size the
    textures are enlarged and hold less fine detail than true footage of that size).

    The background is a frame (cropped at random where it is wider than the texture needs),
    mirrored beyond its edges where the camera looks past it; each sprite is a square crop of another frame, flipped or turned by a multiple of
    90 degrees so that it does not repeat the background behind it. Frames, crops and flips
    come from the scene's generator.
    """

    def __init__(self, frames: np.ndarray, height: int, width: int):
        self.frames = frames
        self.scale = max(height / frames.shape[1], width / frames.shape[2])
        self.unused = list(range(len(frames)))

    def _frame(self, rng: np.random.Generator) -> np.ndarray:
        # Every layer gets its own frame while the clip has frames left.
        if not self.unused:
            self.unused = list(range(len(self.frames)))
        return self.frames[self.unused.pop(int(rng.integers(len(self.unused))))]

    def background(self, rng: np.random.Generator, height: int, width: int) -> np.ndarray:
        frame = self._frame(rng)
        h, w = (max(1, int(round(n * self.scale))) for n in frame.shape[:2])
        image = _resize(frame, h, w)
        top, left = max(0, (height - h + 1) // 2), max(0, (width - w + 1) // 2)
        image = cv2.copyMakeBorder(image, top, max(0, height - h - top), left, max(0, width - w - left), cv2.BORDER_REFLECT_101)
        y = int(rng.integers(image.shape[0] - height + 1))
        x = int(rng.integers(image.shape[1] - width + 1))
        return np.ascontiguousarray(image[y : y + height, x : x + width])

    def sprite(self, rng: np.random.Generator, size: int) -> np.ndarray:
        frame = self._frame(rng)
        side = min(frame.shape[0], frame.shape[1], max(1, int(round(size / self.scale))))
        y = int(rng.integers(frame.shape[0] - side + 1))
        x = int(rng.integers(frame.shape[1] - side + 1))
        crop = _resize(frame[y : y + side, x : x + side], size, size)
        crop = np.rot90(crop, int(rng.integers(4)))
        return np.ascontiguousarray(crop[:, ::-1] if rng.random() < 0.5 else crop)


def _wave(rng: np.random.Generator, n_frames: int, amplitude: float):
    """A smooth periodic signal of t with the given amplitude: t -> float."""
    period = rng.uniform(0.7, 1.6) * n_frames
    phase = rng.uniform(0, 2 * np.pi)
    return lambda t: amplitude * np.sin(2 * np.pi * t / period + phase)


def _sample(texture: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear colour lookup on a grid of texture coordinates (pixel centres at integers),
    zero outside; OpenCV's fixed-point remap (1/32 px) is ample for colour."""
    return cv2.remap(
        texture, u.astype(np.float32), v.astype(np.float32), cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
    )


def _coverage(mask: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Exact bilinear lookup of an alpha mask at any array of coordinates, zero outside.
    Rendering and visibility both use it, so they agree on which layer covers a point."""
    height, width = mask.shape
    padded = np.pad(mask, 1)
    x, y = np.clip(u + 1, 0, width + 1), np.clip(v + 1, 0, height + 1)
    x0, y0 = np.minimum(np.floor(x).astype(np.int64), width), np.minimum(np.floor(y).astype(np.int64), height)
    fx, fy = x - x0, y - y0
    top = padded[y0, x0] * (1 - fx) + padded[y0, x0 + 1] * fx
    bottom = padded[y0 + 1, x0] * (1 - fx) + padded[y0 + 1, x0 + 1] * fx
    return (top * (1 - fy) + bottom * fy).astype(np.float32)


class _Background:
    """The far plane: a texture larger than the frame, seen through homography H_t."""

    def __init__(self, rng: np.random.Generator, config: SceneConfig, textures):
        h, w = config.height, config.width
        margin = int(np.ceil(0.4 * max(h, w)))
        self.pan = config.pan * w / max(1, config.n_frames - 1)  # pixels per frame
        margin_x = margin + int(np.ceil(config.pan * w))
        self.texture = textures.background(rng, h + 2 * margin, w + 2 * margin_x)
        self.gain = _wave(rng, config.n_frames, config.brightness)
        c = config.camera
        self.tx, self.ty = (_wave(rng, config.n_frames, c * 0.08 * s) for s in (w, h))
        self.angle = _wave(rng, config.n_frames, c * np.deg2rad(4))
        self.zoom = _wave(rng, config.n_frames, c * 0.06)
        self.px, self.py = (_wave(rng, config.n_frames, c * 0.1 / max(h, w)) for _ in range(2))
        self.image_centre = np.array([(w - 1) / 2, (h - 1) / 2])
        self.texture_centre = self.image_centre + np.array([margin_x, margin])

    def homography(self, t: int) -> np.ndarray:
        """(3, 3): texture coordinates -> image coordinates in frame t."""
        s, a = 1.0 + self.zoom(t), self.angle(t)
        motion = np.array(
            [[s * np.cos(a), -s * np.sin(a), self.tx(t) - self.pan * t], [s * np.sin(a), s * np.cos(a), self.ty(t)], [self.px(t), self.py(t), 1.0]]
        )
        to_image = np.array([[1, 0, self.image_centre[0]], [0, 1, self.image_centre[1]], [0, 0, 1.0]])
        from_texture = np.array([[1, 0, -self.texture_centre[0]], [0, 1, -self.texture_centre[1]], [0, 0, 1.0]])
        return to_image @ motion @ from_texture

    @staticmethod
    def _apply(matrix: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = matrix[2, 0] * x + matrix[2, 1] * y + matrix[2, 2]
        return (matrix[0, 0] * x + matrix[0, 1] * y + matrix[0, 2]) / d, (matrix[1, 0] * x + matrix[1, 1] * y + matrix[1, 2]) / d

    def to_canonical(self, t: int, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._apply(np.linalg.inv(self.homography(t)), x, y)

    def from_canonical(self, t: int, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._apply(self.homography(t), u, v)

    def alpha(self, t: int, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.ones_like(x, dtype=np.float32)

    def sample(self, t: int, xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u, v = self.to_canonical(t, xs, ys)
        colour = cv2.remap(self.texture, u.astype(np.float32), v.astype(np.float32), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        return colour * (1.0 + self.gain(t)), np.ones(xs.shape, np.float32)


class _Sprite:
    """A textured shape: canonical offset q (pixels from the texture centre) is carried to
    y with y + d_t(y) = q (smooth displacement d_t), then to the image by x = c(t) + s(t) R(a(t)) y."""

    ROLES = ("drift", "sweep", "run")

    def __init__(self, rng: np.random.Generator, config: SceneConfig, index: int, textures):
        h, w, n = config.height, config.width, config.n_frames
        role = self.ROLES[index % len(self.ROLES)]
        radius = min(h, w) * {"drift": 0.3, "sweep": 0.2, "run": 0.14}[role] * rng.uniform(0.85, 1.15)
        size = int(np.ceil(2.6 * radius)) | 1
        self.texture = textures.sprite(rng, size)
        self.centre = np.array([(size - 1) / 2, (size - 1) / 2])
        self.mask = self._shape(rng, size, radius)
        self.gain = _wave(rng, n, config.brightness)
        frame_centre = np.array([w / 2, h / 2])
        heading = rng.uniform(0, 2 * np.pi)
        direction = np.array([np.cos(heading), np.sin(heading)])
        if role == "drift":
            start = frame_centre + rng.uniform(-0.1, 0.1, 2) * (w, h)
            velocity, swing = 0.15 * config.speed * direction, np.zeros(2)
        elif role == "sweep":
            # Passes over the middle of the frame and comes back: occlusion and disocclusion.
            start, velocity = frame_centre + rng.uniform(-0.05, 0.05, 2) * (w, h), np.zeros(2)
            swing = direction * min(0.35 * min(w, h), config.speed * n / (2 * np.pi))
        else:
            # Fast enough to leave the frame before the end of the shot.
            start = frame_centre - direction * 0.1 * min(w, h)
            velocity, swing = max(config.speed, 0.75 * min(w, h) / n) * direction, np.zeros(2)
        sweep_period, sweep_phase = rng.uniform(0.8, 1.0) * n, rng.uniform(0.15, 0.35) * 2 * np.pi
        self.position = lambda t: start + velocity * t + swing * np.sin(2 * np.pi * t / sweep_period + sweep_phase)
        self.base_angle, self.spin = rng.uniform(0, 2 * np.pi), rng.uniform(-1, 1) * np.deg2rad(config.sprite_spin)
        self.scale = _wave(rng, n, config.sprite_zoom)
        # d_t(y) = sum_j a_j e_j sin(w_j . y + f_j t + p_j); sum_j a_j |w_j| < 1 keeps y -> y + d_t(y)
        # invertible (a contraction for the fixed point in `from_canonical`).
        self.n_waves = 3
        lengths = rng.uniform(1.2, 2.4, self.n_waves) * radius
        angles = rng.uniform(0, 2 * np.pi, self.n_waves)
        self.wavevectors = (2 * np.pi / lengths)[:, None] * np.stack([np.cos(angles), np.sin(angles)], 1)
        amplitudes = config.deformation / self.n_waves * rng.uniform(0.6, 1.0, self.n_waves)
        stretch = np.sum(amplitudes * np.linalg.norm(self.wavevectors, axis=1))
        self.amplitudes = amplitudes * min(1.0, 0.45 / max(stretch, 1e-12))
        polar = rng.uniform(0, 2 * np.pi, self.n_waves)
        self.polarisations = np.stack([np.cos(polar), np.sin(polar)], 1)
        self.frequencies = rng.uniform(-1, 1, self.n_waves) * 2 * np.pi / n
        self.phases = rng.uniform(0, 2 * np.pi, self.n_waves)

    @staticmethod
    def _shape(rng: np.random.Generator, size: int, radius: float) -> np.ndarray:
        """(size, size) float32 alpha of a blob or rounded rectangle, antialiased over ~1 px."""
        ys, xs = np.mgrid[0:size, 0:size].astype(np.float32) - (size - 1) / 2
        if rng.random() < 0.5:
            phi, rho = np.arctan2(ys, xs), np.hypot(xs, ys)
            edge = radius * (1 + sum(rng.uniform(0, 0.12) * np.cos(j * phi + rng.uniform(0, 2 * np.pi)) for j in (2, 3, 5)))
            distance = rho - edge
        else:
            half = radius * rng.uniform(0.65, 0.9, 2)
            corner = 0.3 * half.min()
            qx, qy = np.abs(xs) - half[0] + corner, np.abs(ys) - half[1] + corner
            distance = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0)) + np.minimum(np.maximum(qx, qy), 0) - corner
        return np.clip(0.5 - distance, 0, 1).astype(np.float32)

    def _affine(self, t: int) -> tuple[np.ndarray, np.ndarray]:
        a, s = self.base_angle + self.spin * t, 1.0 + self.scale(t)
        return s * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]), self.position(t)

    def _displacement(self, t: int, y0: np.ndarray, y1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dx, dy = np.zeros_like(y0), np.zeros_like(y1)
        for j in range(self.n_waves):
            s = self.amplitudes[j] * np.sin(
                self.wavevectors[j, 0] * y0 + self.wavevectors[j, 1] * y1 + self.frequencies[j] * t + self.phases[j]
            )
            dx += s * self.polarisations[j, 0]
            dy += s * self.polarisations[j, 1]
        return dx, dy

    def to_canonical(self, t: int, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        matrix, offset = self._affine(t)
        inverse = np.linalg.inv(matrix)
        y0 = inverse[0, 0] * (x - offset[0]) + inverse[0, 1] * (y - offset[1])
        y1 = inverse[1, 0] * (x - offset[0]) + inverse[1, 1] * (y - offset[1])
        dx, dy = self._displacement(t, y0, y1)
        return y0 + dx + self.centre[0], y1 + dy + self.centre[1]

    def from_canonical(self, t: int, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q0, q1 = u - self.centre[0], v - self.centre[1]
        y0, y1 = q0.copy(), q1.copy()
        for _ in range(100):
            dx, dy = self._displacement(t, y0, y1)
            n0, n1 = q0 - dx, q1 - dy
            change = max(np.abs(n0 - y0).max(initial=0), np.abs(n1 - y1).max(initial=0))
            y0, y1 = n0, n1
            if change < 1e-9:
                break
        matrix, offset = self._affine(t)
        return matrix[0, 0] * y0 + matrix[0, 1] * y1 + offset[0], matrix[1, 0] * y0 + matrix[1, 1] * y1 + offset[1]

    def alpha(self, t: int, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return _coverage(self.mask, *self.to_canonical(t, x, y))

    def sample(self, t: int, xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u, v = self.to_canonical(t, xs, ys)
        return _sample(self.texture, u, v) * (1.0 + self.gain(t)), _coverage(self.mask, u, v)
