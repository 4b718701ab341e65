"""TAP-Vid DAVIS: reading the official `tapvid_davis.pkl` and preparing its videos for a dense
tracker, at the resolution of the MFT papers.

The pickle is a dict video_name -> {'video': (T, H, W, 3) uint8, 'points': (N, T, 2) float
in [0, 1] (x, y, normalised by the frame size, TAP-Vid raster convention: pixel i spans
[i, i + 1)), 'occluded': (N, T) bool}.

Scales, as MFT evaluates: the video is resized to 512 x 512 and tracked there; positions are
scored at 256 x 256, the scale the TAP-Vid thresholds (1..16 px) are defined at. Our trackers
put pixel centres at integer coordinates, so a TAP-Vid raster point p is p - 0.5 for them.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..errors import UsageError
from .data_pickle import ForbiddenObject, load_data
from .tapvid import QUERY_MODES

TRACKING_SIZE = (512, 512)  # (height, width) the video is tracked at, as in MFT and the paper
METRIC_SIZE = (256, 256)  # (height, width) the TAP-Vid pixel thresholds refer to


@dataclass
class PointTrackVideo:
    """One video prepared for evaluation with sparse query points.

    frames: (T, h, w, 3) uint8 RGB at the tracking size.
    query_frames: (N,) int64, the frame each query is made on.
    query_points: (N, 2) float32, pixels at the tracking size, x first, pixel centres at
        integers (the tracker's convention).
    gt_tracks: (N, T, 2) float32, TAP-Vid raster pixels at the metric size, x first.
    gt_occluded: (N, T) bool.
    metric_scale: (2,) float32, x and y factors from tracking-size to metric-size pixels.
    """

    name: str
    frames: np.ndarray
    query_frames: np.ndarray
    query_points: np.ndarray
    gt_tracks: np.ndarray
    gt_occluded: np.ndarray
    metric_scale: np.ndarray

    def to_metric(self, tracker_points: np.ndarray) -> np.ndarray:
        """Tracker positions (..., 2) at the tracking size -> TAP-Vid raster at the metric size."""
        return ((tracker_points + 0.5) * self.metric_scale).astype(np.float32)

    def to_tracking(self, metric_points: np.ndarray) -> np.ndarray:
        """The inverse of `to_metric`: TAP-Vid raster at the metric size (..., 2) -> tracker
        positions at the tracking size (pixel centres at integers)."""
        return (metric_points / self.metric_scale - 0.5).astype(np.float32)


def load_tapvid_davis(path: Path) -> dict[str, dict[str, np.ndarray]]:
    """Read and check `tapvid_davis.pkl`; raises UsageError naming what is wrong."""
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"TAP-Vid file '{path}' does not exist; pass the path of tapvid_davis.pkl.")
    try:
        with open(path, "rb") as handle:
            data = load_data(handle)
    except ForbiddenObject as exc:
        raise UsageError(
            f"'{path}' holds {exc.name}, which a TAP-Vid file never does, so it was not loaded; pass the official tapvid_davis.pkl."
        ) from None
    except Exception as exc:  # any unpickling failure means the file is not what the user thinks
        raise UsageError(f"'{path}' is not a readable pickle ({exc}); pass the official tapvid_davis.pkl.") from exc
    if not isinstance(data, dict) or not data:
        raise UsageError(f"'{path}' does not hold a dict of videos; pass the official tapvid_davis.pkl.")
    for name, entry in data.items():
        _check_entry(path, name, entry)
    return data


def _check_entry(path: Path, name: str, entry) -> None:
    if not isinstance(entry, dict) or not {"video", "points", "occluded"} <= set(entry):
        raise UsageError(f"video '{name}' in '{path}' lacks the keys 'video', 'points' and 'occluded'.")
    video, points, occluded = (np.asarray(entry[k]) for k in ("video", "points", "occluded"))
    if video.ndim != 4 or video.shape[-1] != 3 or video.dtype != np.uint8:
        raise UsageError(f"video '{name}' in '{path}' is not a (T, H, W, 3) uint8 array.")
    n_frames = video.shape[0]
    if points.ndim != 3 or points.shape[1:] != (n_frames, 2) or occluded.shape != points.shape[:2]:
        raise UsageError(
            f"tracks of video '{name}' in '{path}' do not match its {n_frames} frames "
            "(expected points (N, T, 2) and occluded (N, T))."
        )


def query_points(occluded: np.ndarray, query_mode: str, stride: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """TAP-Vid's queries for ground-truth tracks: (track index (M,), query frame (M,)).

    'first': one query per track that is ever visible, on its first visible frame.
    'strided': a query on every `stride`-th frame where the track is visible (a track can
    give several queries).
    """
    occluded = np.asarray(occluded, dtype=bool)
    if query_mode == "first":
        tracks = np.flatnonzero((~occluded).any(axis=1))
        return tracks, np.argmax(~occluded[tracks], axis=1)
    if query_mode == "strided":
        frames = np.arange(0, occluded.shape[1], stride)
        visible = ~occluded[:, frames]  # (N, F)
        frame_index, track = np.nonzero(visible.T)  # frame-major, as TAP-Vid orders them
        return track, frames[frame_index]
    raise ValueError(f"unknown query mode {query_mode!r}; expected one of {QUERY_MODES}")


def resize_video(video: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(T, H, W, 3) uint8 -> (T, size[0], size[1], 3) uint8, area-weighted resampling."""
    if video.shape[1:3] == tuple(size):
        return video
    return np.stack([cv2.resize(frame, (size[1], size[0]), interpolation=cv2.INTER_AREA) for frame in video])


def prepare_video(
    name: str,
    entry: dict[str, np.ndarray],
    query_mode: str = "first",
    tracking_size: tuple[int, int] = TRACKING_SIZE,
    metric_size: tuple[int, int] = METRIC_SIZE,
) -> PointTrackVideo:
    """Resize a pickle entry to `tracking_size` and derive its queries and scaled ground truth."""
    points = np.asarray(entry["points"], dtype=np.float64)
    occluded = np.asarray(entry["occluded"], dtype=bool)
    tracks, frames = query_points(occluded, query_mode)
    track_size = np.array([tracking_size[1], tracking_size[0]], np.float64)
    metric = np.array([metric_size[1], metric_size[0]], np.float64)
    raster = points[tracks, frames] * track_size
    return PointTrackVideo(
        name=name,
        frames=resize_video(np.asarray(entry["video"]), tracking_size),
        query_frames=frames.astype(np.int64),
        query_points=(raster - 0.5).astype(np.float32),
        gt_tracks=(points[tracks] * metric).astype(np.float32),
        gt_occluded=occluded[tracks],
        metric_scale=(metric / track_size).astype(np.float32),
    )


def davis_videos(
    path: Path,
    query_mode: str = "first",
    tracking_size: tuple[int, int] = TRACKING_SIZE,
    max_videos: int | None = None,
) -> Iterator[PointTrackVideo]:
    """The videos of `tapvid_davis.pkl` in file order, prepared one at a time."""
    data = load_tapvid_davis(path)
    for index, (name, entry) in enumerate(data.items()):
        if max_videos is not None and index >= max_videos:
            return
        yield prepare_video(str(name), entry, query_mode, tracking_size)
