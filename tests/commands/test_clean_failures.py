"""Every mistake is one sentence (issue 13, items 10-13): farm plans that round-trip every
option, a pickle that cannot run code, no traceback for odd sizes, long names, broken pipes or
bad attributes, no library noise or misleading wording, and logs without carriage returns."""
from __future__ import annotations

import io
import json
import pickle
import shlex
import subprocess
from pathlib import Path

import numpy as np
import OpenEXR
import pytest
from test_data_safety import _scene, _write_images, _write_rgba_png
from test_track import _assert_one_sentence, _run, _write_video

from mft_propagate.cli import build_parser, main
from mft_propagate.commands.progress import FrameProgress
from mft_propagate.commands.track import config_from_args
from mft_propagate.errors import UsageError
from mft_propagate.evaluation.davis import load_tapvid_davis
from mft_propagate.output.exr import COMPRESSIONS, PREFIX

N_FRAMES, HEIGHT, WIDTH = 6, 48, 64


@pytest.fixture(scope="module")
def frames() -> np.ndarray:
    return _scene(21, N_FRAMES)


@pytest.fixture
def clip(tmp_path: Path, frames: np.ndarray) -> Path:
    return _write_video(tmp_path / "shot.mp4", frames)


@pytest.fixture
def flows(clip: Path, tmp_path: Path, capsys) -> Path:
    out = tmp_path / "flows"
    assert _run([clip, "--ref", 0, "--out", out], capsys)[0] == 0
    return out


# 10. Every option of the main command survives a farm plan.

OPTION_FAMILIES = [
    ["--backend-option", "max_side=320", "--backend-option", "classical.fb_tolerance=1.5"],
    ["--quality", "draft"],
    ["--scale", "0.75"],
    ["--strategy", "direct"],
    ["--occlusion-threshold", "0.4"],
    ["--backend", "ensemble", "--ensemble", "classical+classical-wide", "--ensemble-strategy", "position-b"],
    ["--device", "cpu", "--precision", "bf16"],
    ["--weights", "weights"],
    ["--start-number", "10"],
]


@pytest.mark.parametrize("options", OPTION_FAMILIES, ids=lambda o: o[0])
def test_every_option_survives_a_farm_plan(clip: Path, tmp_path: Path, capsys, options: list, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "weights").mkdir()
    ref = "12" if "--start-number" in options else "2"
    given = [str(clip), "--ref", ref, *options]
    plan_file = tmp_path / "plan.json"
    assert main(["farm-plan", *given, "--chunk", "3", "--out", "flows", "--json", str(plan_file)]) == 0
    tasks = json.loads(plan_file.read_text())["tasks"]
    wanted = config_from_args(build_parser().parse_args(["track", *given, "--out", "flows"]))
    for task in tasks:
        argv = shlex.split(task["command"])[1:]
        got = config_from_args(build_parser().parse_args(argv))
        for field in ("backend", "quality", "scale", "device", "precision", "strategy", "occlusion_threshold", "ensemble",
                      "ensemble_strategy", "backend_options", "start_number", "reference"):
            assert getattr(got, field) == getattr(wanted, field), (field, task["command"])
        assert got.weights_dir == (None if wanted.weights_dir is None else wanted.weights_dir.resolve())
        assert main(argv) == 0, capsys.readouterr().err  # the task runs
    assert len(list((tmp_path / "flows").glob("*.exr"))) == N_FRAMES


# 11. A pickle cannot run code.


class _Exploit:
    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (subprocess.call, (["touch", str(self.marker)],))


def test_a_crafted_davis_pickle_runs_nothing(tmp_path: Path, capsys) -> None:
    marker, evil = tmp_path / "pwned", tmp_path / "tapvid_davis.pkl"
    evil.write_bytes(pickle.dumps({"bear": {"video": _Exploit(marker), "points": None, "occluded": None}}))
    with pytest.raises(UsageError, match="holds subprocess.call, which a TAP-Vid file never does"):
        load_tapvid_davis(evil)
    code, err = _run(["eval", "--davis", evil], capsys)
    assert code == 2 and not marker.exists()
    _assert_one_sentence(err, "was not loaded")
    video = np.zeros((2, 8, 8, 3), np.uint8)
    plain = tmp_path / "plain.pkl"
    plain.write_bytes(pickle.dumps({"bear": {"video": video, "points": np.zeros((1, 2, 2), np.float32), "occluded": np.zeros((1, 2), bool)}}))
    assert np.array_equal(load_tapvid_davis(plain)["bear"]["video"], video)


# 12. No traceback.


@pytest.mark.parametrize("scale", ["0.02", "0.2"])
def test_a_scale_too_small_to_track_is_one_sentence(clip: Path, tmp_path: Path, capsys, scale: str) -> None:
    code, err = _run([clip, "--scale", scale, "--out", tmp_path / "flows"], capsys)
    assert code == 2
    _assert_one_sentence(err, "too small to track", "--scale")
    assert not (tmp_path / "flows").exists()


@pytest.mark.parametrize("height, width, message", [(2, 2, "too small to track"), (100, 9000, "too thin for optical flow")])
def test_frames_too_small_or_thin_are_one_sentence(tmp_path: Path, capsys, height: int, width: int, message: str) -> None:
    rng = np.random.default_rng(0)
    _write_images(tmp_path / "plates", rng.integers(0, 255, (3, height, width, 3), dtype=np.uint8), "png")
    code, err = _run([tmp_path / "plates", "--ref", 0, "--out", tmp_path / "flows"], capsys)
    assert code == 2
    _assert_one_sentence(err, message)


def test_a_240_character_source_name_is_tracked(tmp_path: Path, frames: np.ndarray, capsys) -> None:
    clip = _write_video(tmp_path / ("a" * 240 + ".mp4"), frames[:3])
    out = tmp_path / "flows"
    assert _run([clip, "--ref", 0, "--out", out], capsys)[0] == 0
    assert sorted(p.name for p in out.iterdir()) == [f"{'a' * 240}.{n:04d}.exr" for n in range(3)]
    too_long = _write_video(tmp_path / ("b" * 250 + ".mp4"), frames[:2])
    code, err = _run([too_long, "--ref", 0, "--out", tmp_path / "other"], capsys)
    assert code == 2
    _assert_one_sentence(err, "longer than file systems allow")


def test_weights_download_into_a_file_is_one_sentence(tmp_path: Path, capsys) -> None:
    readme = tmp_path / "README.md"
    readme.write_text("not a folder")
    code, err = _run(["weights", "download", "raft", "--weights", readme], capsys)
    assert code == 2
    _assert_one_sentence(err, "is a file, not a folder")
    assert readme.read_text() == "not a folder"


def test_info_into_a_closed_pipe_prints_no_traceback(flows: Path) -> None:
    files = " ".join(shlex.quote(str(flows / "shot.0001.exr")) for _ in range(400))
    result = subprocess.run(f"mft-propagate info {files} | head -1", shell=True, capture_output=True, text=True)
    assert result.stdout.strip() == str(flows / "shot.0001.exr")
    assert result.stderr == ""


def _rewrite_attribute(path: Path, key: str, value) -> None:
    with OpenEXR.File(str(path)) as file:
        header = dict(file.header())  # copies: closing the file empties its own
        channels = {name: np.array(channel.pixels) for name, channel in file.channels().items()}
    header[PREFIX + key] = value
    OpenEXR.File(header, channels).write(str(path))


@pytest.mark.parametrize("key, value, message", [("occlusionThreshold", "abc", "invalid mftPropagate/occlusionThreshold attribute 'abc'"),
                                                 ("frame", "three", "invalid mftPropagate/frame attribute 'three'"),
                                                 ("frame", "5", "says it holds frame 5, not 3")])
def test_warp_on_a_bad_attribute_is_one_sentence(flows: Path, tmp_path: Path, capsys, key: str, value, message: str) -> None:
    _rewrite_attribute(flows / "shot.0003.exr", key, value)
    _write_rgba_png(tmp_path / "paint.png", np.full((HEIGHT, WIDTH, 4), 255, np.uint8))
    code, err = _run(["warp", flows, "--paint", tmp_path / "paint.png", "--out", tmp_path / "warped"], capsys)
    assert code == 2
    _assert_one_sentence(err, message)


def test_a_frame_number_stored_as_text_still_reads(flows: Path, tmp_path: Path, capsys) -> None:
    _rewrite_attribute(flows / "shot.0003.exr", "frame", "3")
    _write_rgba_png(tmp_path / "paint.png", np.full((HEIGHT, WIDTH, 4), 255, np.uint8))
    assert _run(["warp", flows, "--paint", tmp_path / "paint.png", "--out", tmp_path / "warped"], capsys)[0] == 0


# 13. The right words, and nothing but them.


def test_a_truncated_png_gives_one_line_and_no_libpng_noise(tmp_path: Path, frames: np.ndarray, capfd) -> None:
    paths = _write_images(tmp_path / "plates", frames, "png")
    paths[-1].write_bytes(paths[-1].read_bytes()[: paths[-1].stat().st_size // 2])
    code = main([str(tmp_path / "plates"), "--ref", 0, "--out", str(tmp_path / "flows")])
    err = capfd.readouterr().err
    said = [line for line in err.strip().splitlines() if not line.startswith("tracking: ")]  # progress lines aside
    assert code == 2 and "libpng" not in err and len(said) == 1, err
    _assert_one_sentence(err, "plate.0005.png: the file is truncated")


def test_a_checkpoint_that_is_not_one_gives_no_torch_warning(clip: Path, tmp_path: Path, capsys) -> None:
    weights = tmp_path / "weights"
    weights.mkdir()
    (weights / "DKMv3_outdoor.pth").write_bytes(pickle.dumps({"not": "tensors"}, protocol=4))
    code, err = _run([clip, "--backend", "dkm", "--weights", weights, "--out", tmp_path / "flows"], capsys)
    assert code == 2 and "Warning" not in err
    _assert_one_sentence(err, "cannot be read as a PyTorch checkpoint")
    assert not (tmp_path / "flows").exists()  # an early error leaves no output folder


def test_info_on_a_folder_says_it_is_a_folder(flows: Path, capsys) -> None:
    code, err = _run(["info", flows], capsys)
    assert code == 2
    _assert_one_sentence(err, "is a folder; pass the .exr files in it")


def test_a_subfolder_named_like_a_frame_is_not_a_sequence(tmp_path: Path, frames: np.ndarray, capsys) -> None:
    _write_images(tmp_path / "plates", frames[:3], "png")
    (tmp_path / "plates" / "sub.0005.png").mkdir()
    assert _run([tmp_path / "plates", "--ref", 0, "--out", tmp_path / "flows"], capsys)[0] == 0
    assert len(list((tmp_path / "flows").glob("plate.*.exr"))) == 3


def test_help_lists_exactly_the_compressions_the_writer_accepts(clip: Path, tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit):
        main(["track", "--help"])
    listed = capsys.readouterr().out
    assert "{" + ",".join(COMPRESSIONS) + "}" in listed and "dwaa" not in listed
    code, err = _run([clip, "--compression", "dwaa", "--out", tmp_path / "flows"], capsys)
    assert code == 2
    _assert_one_sentence(err, "invalid choice: 'dwaa'")


def test_an_empty_out_is_refused(clip: Path, tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    code, err = _run([clip, "--out", ""], capsys)
    assert code == 2
    _assert_one_sentence(err, "--out is empty")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["shot.mp4"]


def test_a_broken_link_as_the_last_frame_is_named(tmp_path: Path, frames: np.ndarray, capsys) -> None:
    _write_images(tmp_path / "plates", frames[:3], "png")
    (tmp_path / "plates" / "plate.0003.png").symlink_to(tmp_path / "gone.png")
    code, err = _run([tmp_path / "plates", "--ref", 0, "--out", tmp_path / "flows"], capsys)
    assert code == 2
    _assert_one_sentence(err, "plate.0003.png is a link to a file that does not exist")


@pytest.mark.parametrize("mistake", [["--backend", "flownet9"], ["--ref", "99"], ["--ensemble", "raft"]])
def test_an_early_error_leaves_no_output_folder(clip: Path, tmp_path: Path, capsys, mistake: list) -> None:
    args = [clip, *mistake, "--out", tmp_path / "flows", "--resume"]
    if mistake[0] == "--ensemble":
        args[1:1] = ["--backend", "ensemble"]
    assert _run(args, capsys)[0] == 2
    assert not (tmp_path / "flows").exists()


def test_progress_in_a_log_is_plain_lines() -> None:
    log = io.StringIO()
    with FrameProgress("tracking", stream=log) as progress:
        for done in range(1, 1001):
            progress(done, 1000)
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue() and 20 <= len(lines) <= 21
    assert lines[-1].startswith("tracking: 1000/1000 frames (100%)")


def test_a_farm_task_log_has_no_carriage_returns(clip: Path, tmp_path: Path) -> None:
    result = subprocess.run(["mft-propagate", str(clip), "--ref", "0", "--out", str(tmp_path / "flows")], capture_output=True, text=True)
    assert result.returncode == 0 and "\r" not in result.stderr
    assert f"tracking: {N_FRAMES}/{N_FRAMES} frames (100%)" in result.stderr
