"""Point tracks out of the dense flows: where a few reference-frame points go in every frame
and whether they are visible there (corner pins, a compositor's Tracker)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..errors import UsageError
from ..output.flows import FlowsFolder


@dataclass
class PointTrack:
    """One point through the shot.

    Convention: pixels, x right, y down, pixel centres at integer coordinates (DESIGN.md);
    `reference` is (x, y) on the reference frame, x[i], y[i] its position in frame
    frame_numbers[i]. occlusion[i]: MFT's probability that it is hidden there (bilinear
    between pixels); sigma[i]: std of the position error, pixels (inf when the run wrote no
    variance layer); visible[i]: occlusion at most the threshold and the position inside the frame.
    """

    name: str
    reference: tuple[float, float]
    x: np.ndarray
    y: np.ndarray
    occlusion: np.ndarray
    sigma: np.ndarray
    visible: np.ndarray


@dataclass
class PointTracks:
    """The tracks of one shot: frame_numbers (ascending), reference_frame, the frame size, the
    occlusion threshold visibility was judged by, and one PointTrack per queried point."""

    frame_numbers: list[int]
    reference_frame: int
    width: int
    height: int
    occlusion_threshold: float
    tracks: list[PointTrack]


def sample_bilinear(plane: np.ndarray, x: float, y: float) -> float:
    """Bilinear value of an (H, W) plane at (x, y), pixel centres at integers; (x, y) must lie
    in [0, W-1] x [0, H-1]."""
    height, width = plane.shape
    x0, y0 = min(int(math.floor(x)), width - 1), min(int(math.floor(y)), height - 1)
    x1, y1 = min(x0 + 1, width - 1), min(y0 + 1, height - 1)
    wx, wy = x - x0, y - y0
    top = (1 - wx) * plane[y0, x0] + wx * plane[y0, x1]
    bottom = (1 - wx) * plane[y1, x0] + wx * plane[y1, x1]
    return float((1 - wy) * top + wy * bottom)


def track_points(
    flows: FlowsFolder | Path | str,
    points: Sequence[tuple[str, float, float]],
    occlusion_threshold: float | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> PointTracks:
    """Follow `points` ((name, x, y) on the reference frame, pixels, centres at integers)
    through a flows folder, reading each frame's EXR once.

    Position: p + flow(p) with the flow sampled bilinearly at p; occlusion and variance
    likewise. Visible where the occlusion is at most `occlusion_threshold` (None: the
    tracker's, from the files' header) and the position lies on the frame. UsageError for a
    point outside the reference frame, no points, or a bad folder.
    """
    folder = flows if isinstance(flows, FlowsFolder) else FlowsFolder.open(flows)
    folder.require(("flow", "occlusion"), "points")
    if not points:
        raise UsageError("no points to track; give at least one with --at X,Y.")
    for name, x, y in points:
        if not (0.0 <= x <= folder.width - 1 and 0.0 <= y <= folder.height - 1):
            raise UsageError(
                f"point {name} at ({x:g}, {y:g}) is outside the reference frame, whose pixel centres span "
                f"0..{folder.width - 1} x 0..{folder.height - 1}; give a point on the frame."
            )
    threshold = folder.occlusion_threshold if occlusion_threshold is None else float(occlusion_threshold)
    if not 0.0 <= threshold <= 1.0:
        raise UsageError(f"--occlusion-threshold {threshold:g} is not a probability; give a value in [0, 1].")
    n = len(folder)
    values = np.zeros((len(points), 4, n))  # x, y, occlusion, sigma per point and frame
    for index, number in enumerate(folder.frame_numbers):
        result = folder.read(number).result
        flow, occlusion, variance = result.flow.numpy(), result.occlusion[0].numpy(), result.sigma[0].numpy() ** 2
        known = bool(np.isfinite(variance).all())  # a run without the variance layer reads as sigma inf
        for k, (_, x, y) in enumerate(points):
            values[k, :, index] = (
                x + sample_bilinear(flow[0], x, y),
                y + sample_bilinear(flow[1], x, y),
                sample_bilinear(occlusion, x, y),
                math.sqrt(max(sample_bilinear(variance, x, y), 0.0)) if known else math.inf,
            )
        if progress is not None:
            progress(index + 1, n)
    tracks = []
    for k, (name, x, y) in enumerate(points):
        px, py, occ, sigma = values[k]
        # on the frame: within the image's area, pixel centres at integers
        inside = (px >= -0.5) & (px < folder.width - 0.5) & (py >= -0.5) & (py < folder.height - 0.5)
        tracks.append(PointTrack(name, (x, y), px, py, occ, sigma, (occ <= threshold) & inside))
    return PointTracks(list(folder.frame_numbers), folder.reference_frame, folder.width, folder.height, threshold, tracks)
