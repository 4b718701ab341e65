"""`mft-propagate points`: a few reference-frame points followed through exact flows, with
their visibility, written as CSV, a Nuke script and JSON."""
from __future__ import annotations

import csv
import json
import re

import numpy as np
import pytest
import torch
from synthetic_shot import Shot, write_flows

from mft_propagate.cli import main
from mft_propagate.composite.points import track_points
from mft_propagate.errors import UsageError
from mft_propagate.types import PairFlow


def test_a_background_point_moves_with_it_and_hides_behind_the_occluder(shot: Shot, shot_flows):
    tracks = track_points(shot_flows, [("bg", 20.25, 19.5), ("box", 45.0, 12.0)])
    bg, box = tracks.tracks
    t = np.arange(shot.n_frames)
    np.testing.assert_allclose(bg.x, 20.25 + 2.5 * t, atol=1e-5)
    np.testing.assert_allclose(bg.y, 19.5 + 1.25 * t, atol=1e-5)
    # the occluder (x 40-54, y 8-22 on frame 0, moving by (-6, 3.5)) covers it in frame 3
    assert bg.visible.tolist() == [True, True, True, False] and bg.occlusion[3] == pytest.approx(1.0)
    np.testing.assert_allclose(np.c_[box.x, box.y], np.c_[45 - 6.0 * t, 12 + 3.5 * t], atol=1e-5)
    assert box.visible.all() and np.allclose(box.sigma, 0.5)
    assert tracks.frame_numbers == [0, 1, 2, 3] and tracks.reference_frame == 0 and tracks.occlusion_threshold == 0.5


def test_positions_between_pixels_are_bilinear(tmp_path):
    """A flow linear in x and y is reproduced exactly by bilinear sampling, at any sub-pixel point."""
    height, width = 20, 30
    y, x = torch.meshgrid(torch.arange(height, dtype=torch.float32), torch.arange(width, dtype=torch.float32), indexing="ij")
    results = [
        PairFlow(torch.stack([t * (0.1 * x + 0.05 * y), t * (-0.02 * x + 0.3)]), torch.zeros(1, height, width), torch.zeros(1, height, width))
        for t in range(3)
    ]
    write_flows(tmp_path / "flows", results)
    (track,) = track_points(tmp_path / "flows", [("p", 10.3, 7.6)]).tracks
    t = np.arange(3)
    np.testing.assert_allclose(track.x, 10.3 + t * (0.1 * 10.3 + 0.05 * 7.6), atol=1e-4)
    np.testing.assert_allclose(track.y, 7.6 + t * (-0.02 * 10.3 + 0.3), atol=1e-4)
    # the corner pixel centre itself is on the frame
    (corner,) = track_points(tmp_path / "flows", [("c", 29.0, 19.0)]).tracks
    assert corner.x[0] == 29.0 and corner.visible[0]


def test_points_off_the_reference_frame_and_no_points(shot_flows):
    with pytest.raises(UsageError, match=r"point q at \(64, 3\) is outside the reference frame, whose pixel centres span 0..63 x 0..47"):
        track_points(shot_flows, [("q", 64.0, 3.0)])
    with pytest.raises(UsageError, match="no points"):
        track_points(shot_flows, [])


def test_the_command_writes_csv_nuke_and_json(tmp_path, shot: Shot, shot_flows, capsys):
    files = [tmp_path / "tracks.csv", tmp_path / "tracks.nk", tmp_path / "tracks.json"]
    corners = ["tl=20.25,19.5", "45,12", "10,10", "br=30,40"]
    code = main(["points", str(shot_flows), *[a for c in corners for a in ("--at", c)], *[a for f in files for a in ("--out", str(f))]])
    printed = capsys.readouterr().out
    assert code == 0 and "tl: (20.25, 19.5) visible in 3 of 4 frames" in printed

    rows = list(csv.DictReader(files[0].open()))
    assert len(rows) == 16 and list(rows[0]) == ["frame", "point", "x", "y", "visible", "occlusion", "sigma"]
    last_tl = next(r for r in rows if r["frame"] == "3" and r["point"] == "tl")
    assert float(last_tl["x"]) == pytest.approx(27.75) and last_tl["visible"] == "0"
    assert {r["point"] for r in rows} == {"tl", "p2", "p3", "br"}

    script = files[1].read_text()
    assert script.startswith("#! nuke") and "Tracker4 {" in script and "CornerPin2D {" in script
    assert script.count("{") == script.count("}")
    # tl in Nuke pixels (origin bottom-left, y up, centres at .5), keyed on its visible frames 0-2 only
    row = next(line for line in script.splitlines() if '"tl"' in line)
    x_curve, y_curve = re.findall(r"\{curve (x0 [^}]*)\}", row)[:2]
    assert x_curve.split() == ["x0", "20.7500", "23.2500", "25.7500"]
    assert y_curve.split() == ["x0", "28.0000", "26.7500", "25.5000"]
    assert " from1 {20.7500 28.0000}" in script and re.search(r" to1 \{\{curve x0 20\.7500 23\.2500 25\.7500 28\.2500\}", script)
    assert "reference_frame 0" in script and "first_frame 0" in script and "last_frame 3" in script

    document = json.loads(files[2].read_text())
    assert (document["width"], document["height"], document["reference_frame"]) == (64, 48, 0)
    tl = document["points"][0]
    assert tl["name"] == "tl" and [f["visible"] for f in tl["frames"]] == [True, True, True, False]
    assert tl["frames"][0]["fusion"] == pytest.approx([20.75 / 64, 1 - 20.0 / 48])


def test_fewer_than_four_points_give_no_corner_pin(tmp_path, shot_flows):
    assert main(["points", str(shot_flows), "--at", "20,20", "--out", str(tmp_path / "t.nk")]) == 0
    script = (tmp_path / "t.nk").read_text()
    assert "Tracker4 {" in script and "CornerPin2D" not in script


@pytest.mark.parametrize(
    "arguments, message",
    [
        (["--at", "20;20", "--out", "t.csv"], "--at '20;20' is not a point; write it as X,Y"),
        (["--at", "20,20", "--out", "t.txt"], "has no known extension; name a .csv, .nk"),
        (["--at", "a=1,1", "--at", "a=2,2", "--out", "t.csv"], "two points share the name a"),
        (["--at", "20,20", "--out", "missing/t.csv"], "the folder missing does not exist"),
    ],
)
def test_mistakes_are_one_sentence(tmp_path, shot_flows, capsys, monkeypatch, arguments, message):
    monkeypatch.chdir(tmp_path)
    assert main(["points", str(shot_flows), *arguments]) == 2
    error = capsys.readouterr().err
    assert message in error and error.count("\n") == 1
    assert not list(tmp_path.glob("t.*"))
