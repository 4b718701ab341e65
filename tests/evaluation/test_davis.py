"""The TAP-Vid DAVIS loader on small pickles written in the official format."""
from __future__ import annotations

import pickle

import numpy as np
import pytest

from mft_propagate.errors import UsageError
from mft_propagate.evaluation.davis import davis_videos, load_tapvid_davis, prepare_video, query_points


def _entry(rng, n_frames=6, height=20, width=30, n_points=5):
    occluded = rng.random((n_points, n_frames)) < 0.3
    occluded[0] = True  # never visible: no query in 'first' mode
    occluded[1, :3] = True  # first visible on frame 3
    occluded[1, 3] = False
    return {
        "video": rng.integers(0, 256, (n_frames, height, width, 3), dtype=np.uint8),
        "points": rng.uniform(0.05, 0.95, (n_points, n_frames, 2)).astype(np.float32),
        "occluded": occluded,
    }


@pytest.fixture
def pickle_path(tmp_path):
    rng = np.random.default_rng(0)
    data = {"bear": _entry(rng), "camel": _entry(rng, n_frames=4)}
    path = tmp_path / "tapvid_davis.pkl"
    path.write_bytes(pickle.dumps(data))
    return path


def test_loads_every_video(pickle_path):
    data = load_tapvid_davis(pickle_path)
    assert list(data) == ["bear", "camel"]
    assert data["bear"]["video"].shape == (6, 20, 30, 3)


def test_first_mode_queries_the_first_visible_frame(pickle_path):
    entry = load_tapvid_davis(pickle_path)["bear"]
    video = prepare_video("bear", entry, "first", tracking_size=(64, 48), metric_size=(256, 256))
    occluded = entry["occluded"]
    kept = np.flatnonzero((~occluded).any(axis=1))
    assert 0 not in kept and len(video.query_frames) == len(kept)
    assert video.query_frames[0] == 3  # track 1
    for i, track in enumerate(kept):
        f = video.query_frames[i]
        assert not occluded[track, f] and occluded[track, :f].all()
    assert video.frames.shape == (6, 64, 48, 3)
    # TAP-Vid raster (pixel i spans [i, i+1)) -> tracker pixels (centres at integers)
    np.testing.assert_allclose(video.query_points[0], entry["points"][1, 3] * [48, 64] - 0.5, atol=1e-4)
    # ground truth at the metric size, x scaled by 256/48 and y by 256/64
    np.testing.assert_allclose(video.gt_tracks, entry["points"][kept] * 256, atol=1e-4)
    np.testing.assert_array_equal(video.gt_occluded, occluded[kept])
    # a tracker that returns the query point scores it exactly where the ground truth is
    at_query = video.to_metric(video.query_points)
    np.testing.assert_allclose(at_query, video.gt_tracks[np.arange(len(kept)), video.query_frames], atol=1e-4)
    # and back: the ground truth in tracker pixels at the tracking size (native precision's scale)
    np.testing.assert_allclose(video.to_tracking(at_query), video.query_points, atol=1e-4)
    np.testing.assert_allclose(video.to_tracking(video.gt_tracks), entry["points"][kept] * [48, 64] - 0.5, atol=1e-4)


def test_strided_mode_queries_every_fifth_frame():
    occluded = np.array([[False] * 11, [True] * 5 + [False] * 6, [True] * 11])
    tracks, frames = query_points(occluded, "strided")
    assert list(zip(tracks.tolist(), frames.tolist())) == [(0, 0), (0, 5), (1, 5), (0, 10), (1, 10)]


def test_videos_are_prepared_lazily_and_can_be_limited(pickle_path):
    videos = list(davis_videos(pickle_path, "first", tracking_size=(32, 32), max_videos=1))
    assert [v.name for v in videos] == ["bear"]
    assert videos[0].frames.shape == (6, 32, 32, 3)


@pytest.mark.parametrize(
    "content, message",
    [
        (None, "does not exist"),
        (b"not a pickle", "not a readable pickle"),
        (pickle.dumps([1, 2]), "does not hold a dict"),
        (pickle.dumps({"bear": {"video": np.zeros((2, 4, 4, 3), np.uint8)}}), "lacks the keys"),
        (pickle.dumps({"bear": {"video": np.zeros((2, 4, 4), np.uint8), "points": 0, "occluded": 0}}), "uint8 array"),
        (
            pickle.dumps(
                {"bear": {"video": np.zeros((2, 4, 4, 3), np.uint8), "points": np.zeros((3, 5, 2)), "occluded": np.zeros((3, 5), bool)}}
            ),
            "do not match its 2 frames",
        ),
    ],
)
def test_bad_files_are_usage_errors(tmp_path, content, message):
    path = tmp_path / "bad.pkl"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(UsageError, match=message) as error:
        load_tapvid_davis(path)
    assert "bad.pkl" in str(error.value) or "bear" in str(error.value)
