"""`mft-propagate eval` end to end on tiny inputs, and its one-sentence user errors."""
from __future__ import annotations

import csv
import json
import pickle

import pytest

from mft_propagate.cli import main
from mft_propagate.evaluation.scenes import SceneConfig, generate_scene

TINY = ["--scenes", "1", "--size", "40x32", "--length", "5"]


def test_eval_on_generated_scenes_prints_the_table_and_writes_files(tmp_path, capsys):
    out_csv, out_json = tmp_path / "t.csv", tmp_path / "t.json"
    assert main(["eval", *TINY, "--strategies", "mft,direct", "--csv", str(out_csv), "--json", str(out_json)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("generated scenes: 1 x 40x32, 5 frames")
    assert lines[3].split()[:2] == ["classical", "mft"] and lines[4].split()[0] == "direct"
    assert lines[1].split()[-3:] == ["<0.5px", "<1px", "<2px"] and len(lines[3].split()) == 13
    with open(out_csv) as handle:
        rows = list(csv.DictReader(handle))
    assert [row["strategy"] for row in rows] == ["mft", "direct"]
    assert 0 <= float(rows[0]["native_within_0.5"]) <= float(rows[0]["native_within_1"]) <= float(rows[0]["native_within_2"]) <= 100
    document = json.loads(out_json.read_text())
    assert list(document["rows"][0]["per_video"]) == ["scene-11-40x32x5"]
    assert document["settings"]["dataset"] == "scenes"
    # at 40x32 the scene's pixels are the native ones, so in 'first' mode the two agree
    mean = document["rows"][0]["mean"]
    assert (mean["native_within_1"], mean["native_within_2"]) == (mean["pts_within_1"], mean["pts_within_2"])


@pytest.mark.parametrize("choice", [["--scene-set", "real", "--scenes", "1"], ["--scenes", "real", "--seed", "3"]])
def test_eval_on_real_texture_scenes(tmp_path, capsys, choice):
    out_json = tmp_path / "t.json"
    arguments = ["eval", *choice, "--size", "40x32", "--length", "3", "--strategies", "direct", "--json", str(out_json)]
    assert main(arguments) == 0
    lines = capsys.readouterr().out.splitlines()
    count = 1 if "1" in choice else 5
    assert lines[0].startswith(f"real-texture scenes (shot.mp4): {count} x 40x32, 3 frames")
    assert lines[3].split()[:2] == ["classical", "direct"] and len(lines[3].split()) == 13
    document = json.loads(out_json.read_text())
    assert document["settings"]["dataset"] == "real-scenes"
    names = list(document["rows"][0]["per_video"])
    assert names == (["real-101-40x32x3"] if count == 1 else [f"real-{3 + i}-40x32x3" for i in range(5)])


def test_size_and_scene_set_options_make_the_configs():
    from mft_propagate.cli import build_parser
    from mft_propagate.commands.evaluate import _scene_configs
    from mft_propagate.evaluation.scenes import EXAMPLE_CLIP

    parse = lambda *a: _scene_configs(build_parser().parse_args(["eval", *a]))
    described = lambda configs: [(c.seed, c.width, c.height, c.n_frames, c.texture_clip) for c in configs]  # noqa: E731
    # the sets the README's tables are made on: five 256x256 scenes of 48 frames, fixed seeds
    assert described(parse()) == [(seed, 256, 256, 48, None) for seed in (11, 23, 37, 41, 59)]
    real = [(seed, 256, 256, 48, str(EXAMPLE_CLIP)) for seed in (101, 131, 151, 181, 191)]
    assert described(parse("--scene-set", "real")) == described(parse("--scenes", "real")) == real
    hd = parse("--scenes", "real", "--size", "1280x720", "--length", "4")
    assert [(c.width, c.height, c.n_frames, c.texture_clip) for c in hd] == [(1280, 720, 4, str(EXAMPLE_CLIP))] * 5
    assert [(c.width, c.height) for c in parse("--size", "1280x720")] == [(1280, 720)] * 5


def test_eval_on_a_tapvid_pickle(tmp_path, capsys):
    scene = generate_scene(SceneConfig(height=32, width=32, n_frames=4, seed=2))
    points = (scene.positions[:, :, ::8, ::8].reshape(4, 2, -1).transpose(2, 0, 1) + 0.5) / 32
    occluded = ~scene.visible[:, 0, ::8, ::8].reshape(4, -1).T
    path = tmp_path / "tapvid_davis.pkl"
    path.write_bytes(pickle.dumps({"blob": {"video": scene.frames, "points": points, "occluded": occluded}}))
    assert main(["eval", "--davis", str(path), "--davis-size", "32x32", "--strategies", "direct"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("TAP-Vid DAVIS, 1 videos at 32x32, 'first' mode")
    assert out.splitlines()[3].split()[:2] == ["classical", "direct"]


@pytest.mark.parametrize(
    "arguments, message",
    [
        (["--size", "8x8"], "--size '8x8' is too small"),
        (["--size", "big"], "--size 'big' is not a size; write WIDTHxHEIGHT"),
        (["--scenes", "0"], "--scenes 0 must be at least 1"),
        (["--scenes", "many"], "--scenes 'many' is neither a number of scenes nor a scene set (standard, real)"),
        (["--scene-set", "davis"], "unknown scene set 'davis' for --scene-set; choose from: standard, real"),
        (["--scene-set", "standard", "--scenes", "real"], "--scenes real contradicts --scene-set standard"),
        (["--size", "1280x"], "--size '1280x' is not a size; write WIDTHxHEIGHT"),
        (["--davis", "missing.pkl"], "'missing.pkl' does not exist"),
        (["--strategies", "zigzag"], "unknown strategy 'zigzag'"),
        (["--backends", "nope"], "unknown backend 'nope'"),
        (["--csv", "/nonexistent-folder/t.csv"], "folder '/nonexistent-folder' does not exist"),
    ],
)
def test_user_mistakes_exit_2_with_one_sentence(arguments, message, capsys):
    assert main(["eval", *TINY, *arguments]) == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert error.startswith("mft-propagate: error:") and message in error
    assert "Traceback" not in error
