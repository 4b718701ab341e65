"""Synthetic shots with exactly known motion and occlusion, written as real flow EXRs
and the fixtures made of them (imported by the conftest of tests/composite and tests/commands)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch

from mft_propagate.output.exr import frame_path, write_frame
from mft_propagate.output.frame import FlowFrame, FrameInfo
from mft_propagate.types import PairFlow


def srgb_to_linear(code: np.ndarray | torch.Tensor) -> np.ndarray:
    """The exact sRGB EOTF (IEC 61966-2-1), the reference the colour handling is tested against."""
    c = np.asarray(code, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(linear: np.ndarray | torch.Tensor) -> np.ndarray:
    """The exact inverse: scene-linear -> sRGB code values."""
    v = np.asarray(linear, dtype=np.float64)
    return np.where(v <= 0.0031308, 12.92 * v, 1.055 * np.maximum(v, 0) ** (1 / 2.4) - 0.055)


def paint_field(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """A smooth premultiplied RGBA paint defined everywhere: (4, *x.shape)."""
    alpha = 0.55 + 0.4 * torch.sin(x / 7.0) * torch.cos(y / 5.0)
    colour = torch.stack([0.5 + 0.5 * torch.sin(x / 9.0), 0.5 + 0.5 * torch.cos(y / 6.0), 0.5 + 0.3 * torch.sin((x + y) / 11.0)])
    return torch.cat([colour * alpha, alpha.unsqueeze(0)])


@dataclass
class Shot:
    """Background moving by t * velocity, a square occluder moving by t * occluder_velocity
    over it (both present in the reference frame 0). Everything is exact."""

    height: int = 48
    width: int = 64
    n_frames: int = 4
    velocity: tuple[float, float] = (2.5, 1.25)
    occluder: tuple[int, int, int, int] = (40, 8, 14, 14)  # x0, y0, w, h in the reference frame
    occluder_velocity: tuple[float, float] = (-6.0, 3.5)

    def grid(self) -> tuple[torch.Tensor, torch.Tensor]:
        y, x = torch.meshgrid(torch.arange(self.height, dtype=torch.float32), torch.arange(self.width, dtype=torch.float32), indexing="ij")
        return x, y

    def _in_occluder(self, x: torch.Tensor, y: torch.Tensor, t: int) -> torch.Tensor:
        x0, y0, w, h = self.occluder
        ox, oy = t * self.occluder_velocity[0], t * self.occluder_velocity[1]
        return (x >= x0 + ox) & (x < x0 + ox + w) & (y >= y0 + oy) & (y < y0 + oy + h)

    def result(self, t: int) -> PairFlow:
        """The exact MFT result reference -> frame t on the reference grid."""
        x, y = self.grid()
        on_occluder = self._in_occluder(x, y, 0)
        u = torch.where(on_occluder, t * self.occluder_velocity[0], t * self.velocity[0])
        v = torch.where(on_occluder, t * self.occluder_velocity[1], t * self.velocity[1])
        tx, ty = x + u, y + v
        outside = (tx < 0) | (tx > self.width - 1) | (ty < 0) | (ty > self.height - 1)
        hidden = ~on_occluder & self._in_occluder(tx, ty, t)
        occlusion = (outside | hidden).float().unsqueeze(0)
        return PairFlow(torch.stack([u, v]), occlusion, torch.full((1, self.height, self.width), 0.5))

    def exact(self, t: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(the paint as it appears in frame t (4, H, W), label (H, W): 0 new, 1 background, 2 occluder)."""
        x, y = self.grid()
        on_occluder = self._in_occluder(x, y, t)
        bx, by = x - t * self.velocity[0], y - t * self.velocity[1]
        ox, oy = x - t * self.occluder_velocity[0], y - t * self.occluder_velocity[1]
        background = ~on_occluder & (bx >= 0) & (bx <= self.width - 1) & (by >= 0) & (by <= self.height - 1) & ~self._in_occluder(bx, by, 0)
        paint = torch.where(on_occluder, paint_field(ox, oy), torch.where(background, paint_field(bx, by), torch.zeros(4, *x.shape)))
        label = torch.where(on_occluder, 2, torch.where(background, 1, 0))
        return paint, label


def away_from_edges(label: torch.Tensor) -> torch.Tensor:
    """(H, W) bool: pixels whose 3x3 neighbourhood has one label (not on a motion or new-content
    edge) and that are not on the image border."""
    padded = torch.nn.functional.pad(label[None, None].float(), (1, 1, 1, 1), mode="replicate")
    high = torch.nn.functional.max_pool2d(padded, 3, stride=1)[0, 0]
    low = -torch.nn.functional.max_pool2d(-padded, 3, stride=1)[0, 0]
    keep = high == low
    # MFT counts a landing point beyond the last pixel centre as outside the frame, so the
    # outermost row / column is an edge too.
    keep[[0, -1], :] = False
    keep[:, [0, -1]] = False
    return keep


def write_flows(folder: Path, results: list[PairFlow], name: str = "shot", reference: int = 0, threshold: float = 0.5, first: int = 0, source: str = "synthetic.mp4") -> list[Path]:
    """Write results[i] as frame first + i of a flows folder (the real EXR format)."""
    paths = []
    for i, result in enumerate(results):
        info = FrameInfo(frame=first + i, reference_frame=first + reference, backend="exact", source=source, occlusion_threshold=threshold)
        paths.append(write_frame(frame_path(folder, name, first + i), FlowFrame.from_result(result, info)))
    return paths


def write_paint_exr(path: Path, rgba: torch.Tensor) -> Path:
    """A premultiplied float RGBA EXR through OpenImageIO."""
    import OpenImageIO as oiio

    pixels = np.ascontiguousarray(rgba.permute(1, 2, 0).numpy().astype(np.float32))
    spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], 4, oiio.FLOAT)
    spec.channelnames = ("R", "G", "B", "A")
    spec.alpha_channel = 3
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(pixels)
    out.close()
    return path


@pytest.fixture
def shot() -> Shot:
    return Shot()


@pytest.fixture
def shot_flows(tmp_path, shot) -> Path:
    """The synthetic shot's exact flows as an EXR folder."""
    folder = tmp_path / "flows"
    write_flows(folder, [shot.result(t) for t in range(shot.n_frames)])
    return folder


@dataclass
class Pan:
    """A plane sliding left by `speed` pixels a frame under a still camera: content leaves the
    frame on the left and new content comes in on the right. Exact results from any
    reference, with sigma growing by `sigma_rate` pixels per frame away from it."""

    height: int = 24
    width: int = 48
    n_frames: int = 9
    speed: float = 3.0
    sigma_rate: float = 0.25

    def grid(self) -> tuple[torch.Tensor, torch.Tensor]:
        y, x = torch.meshgrid(torch.arange(self.height, dtype=torch.float32), torch.arange(self.width, dtype=torch.float32), indexing="ij")
        return x, y

    def result(self, t: int, reference: int) -> PairFlow:
        """The exact result reference -> t on the reference grid."""
        x, _ = self.grid()
        u = torch.full_like(x, -self.speed * (t - reference))
        outside = (x + u < 0) | (x + u > self.width - 1)
        sigma = torch.full((1, self.height, self.width), self.sigma_rate * abs(t - reference))
        return PairFlow(torch.stack([u, torch.zeros_like(u)]), outside.float().unsqueeze(0), sigma)

    def paint(self, t: int) -> torch.Tensor:
        """(4, H, W) premultiplied: paint_field fixed on the plane, as it shows in frame t."""
        x, y = self.grid()
        return paint_field(x + self.speed * t, y)

    def write(self, folder: Path, references: list[int]) -> Path:
        """Flows from each reference in folder/refNNNN/ (the several-reference layout)."""
        for r in references:
            write_flows(folder / f"ref{r:04d}", [self.result(t, r) for t in range(self.n_frames)], reference=r, threshold=0.5)
        return folder
