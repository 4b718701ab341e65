"""Never lose or corrupt a user's data (issue 13, items 1-9): the inputs are never written over,
nothing stale or made with other settings passes for finished work, bad cache values are
recomputed, one writer per output folder, a cancelled task leaves nothing behind, and odd
sources (a changing resolution, a rotation flag, negative frame numbers) get one sentence."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import av
import numpy as np
import OpenImageIO as oiio
import pytest
import torch
from test_track import _assert_one_sentence, _run, _write_video

from mft_propagate import __version__
from mft_propagate.estimators.classical import ClassicalConfig
from mft_propagate.estimators.registry import setting_names
from mft_propagate.evaluation.scenes import SceneConfig, generate_scene
from mft_propagate.pipeline.pair_cache import PairCache
from mft_propagate.frames import open_source
from mft_propagate.output.exr import read_frame, read_header, write_frame
from mft_propagate.output.lock import LOCK_NAME, FolderLock

N_FRAMES, HEIGHT, WIDTH = 8, 48, 64


def _scene(seed: int, n_frames: int = N_FRAMES, height: int = HEIGHT, width: int = WIDTH) -> np.ndarray:
    return np.asarray(generate_scene(SceneConfig(height=height, width=width, n_frames=n_frames, seed=seed)).frames)


@pytest.fixture(scope="module")
def frames() -> np.ndarray:
    return _scene(11)


@pytest.fixture
def clip(tmp_path: Path, frames: np.ndarray) -> Path:
    return _write_video(tmp_path / "shot.mp4", frames)


def _write_images(folder: Path, images: np.ndarray, extension: str, type_name: str = "uint8") -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, image in enumerate(images):
        path = folder / f"plate.{i:04d}.{extension}"
        pixels = (image / 255.0).astype(np.float32) if type_name == "float" else image
        out = oiio.ImageOutput.create(str(path))
        assert out.open(str(path), oiio.ImageSpec(image.shape[1], image.shape[0], 3, type_name))
        assert out.write_image(np.ascontiguousarray(pixels))
        out.close()
        paths.append(path)
    return paths


def _dead_pid() -> int:
    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait()
    return process.pid


def _pairs_line(out: str) -> tuple[int, int, int, int]:
    """(computed, reused, written, kept) from the closing lines of a --resume run."""
    import re

    match = re.search(r"pairs: (\d+) computed, (\d+) reused .*; frames: (\d+) written, (\d+) already complete", out)
    assert match, out
    return tuple(int(g) for g in match.groups())


def _run_out(args: list, capsys) -> tuple[int, str, str]:
    from mft_propagate.cli import main

    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


# 1. The source is never overwritten.


@pytest.mark.parametrize("mode", ["--resume", "--overwrite"])
def test_an_output_folder_holding_the_source_is_refused(tmp_path: Path, frames: np.ndarray, capsys, mode: str) -> None:
    folder = tmp_path / "P"
    sources = _write_images(folder, frames[:4], "exr", "float")
    before = {path: path.read_bytes() for path in sources}
    code, err = _run([folder, "--ref", 0, "--out", folder, mode], capsys)
    assert code == 2
    _assert_one_sentence(err, "holds the input", "never overwritten")
    assert {path: path.read_bytes() for path in sources} == before
    assert sorted(p.name for p in folder.iterdir()) == sorted(p.name for p in sources)


def test_warp_into_the_plate_folder_is_refused(tmp_path: Path, frames: np.ndarray, capsys) -> None:
    plates, flows = tmp_path / "plates", tmp_path / "flows"
    sources = _write_images(plates, frames[:3], "png")
    before = {path: path.read_bytes() for path in sources}
    assert _run([plates, "--ref", 0, "--out", flows], capsys)[0] == 0
    _write_rgba_png(tmp_path / "plate.png", np.full((HEIGHT, WIDTH, 4), 255, np.uint8))  # its edits would be plates/plate.####.png
    warp = ["warp", flows, "--paint", tmp_path / "plate.png", "--plate", plates, "--out", plates, "--format", "png", "--overwrite"]
    code, err = _run(warp, capsys)
    assert code == 2
    _assert_one_sentence(err, "--out", "holds the input plate.0000.png")
    assert {path: path.read_bytes() for path in sources} == before


def test_an_output_folder_holding_the_video_is_refused(clip: Path, capsys) -> None:
    code, err = _run([clip, "--out", clip.parent], capsys)
    assert code == 2
    _assert_one_sentence(err, "holds the input shot.mp4")
    assert sorted(p.name for p in clip.parent.iterdir()) == ["shot.mp4"]


# 2. A source re-rendered in place never gets its old pairs or flows back.


def test_a_source_rerendered_in_place_is_tracked_again(tmp_path: Path, frames: np.ndarray, capsys) -> None:
    plates, out = tmp_path / "plates", tmp_path / "flows"
    first = _write_images(plates, frames, "bmp")  # uncompressed: the new render has the same byte size
    sizes = [p.stat().st_size for p in first]
    code, printed, _ = _run_out([plates, "--ref", 0, "--out", out, "--resume"], capsys)
    assert code == 0
    computed, reused, _, _ = _pairs_line(printed)
    assert computed > 0 and reused == 0

    _write_images(plates, _scene(12), "bmp")
    assert [p.stat().st_size for p in first] == sizes
    code, printed, err = _run_out([plates, "--ref", 0, "--out", out, "--resume"], capsys)
    assert code == 0, err
    assert _pairs_line(printed) == (computed, 0, N_FRAMES, 0)
    assert f"{computed} cached pair(s) were unusable" in err and "computed from other frames" in err
    fresh = tmp_path / "fresh"
    assert _run([plates, "--ref", 0, "--out", fresh], capsys)[0] == 0
    for n in range(N_FRAMES):
        assert torch.equal(read_frame(out / f"plate.{n:04d}.exr").result.flow, read_frame(fresh / f"plate.{n:04d}.exr").result.flow)


# 3. Every setting that changes the output is in the header and compared on --resume.


def test_the_header_records_every_setting_that_changes_the_output(clip: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "flows"
    args = [clip, "--ref", 2, "--frames", "1-6", "--out", out, "--quality", "draft", "--scale", "0.75", "--strategy", "chain"]
    assert _run(args + ["--occlusion-threshold", "0.4", "--backend-option", "fb_tolerance=2"], capsys)[0] == 0
    info, _ = read_header(out / "shot.0005.exr")
    assert (info.quality, info.strategy, info.scale, info.occlusion_threshold, info.frame_range) == ("draft", "chain", 0.75, 0.4, "1-6")
    # The preset's and the user's settings, and the defaults too: a changed default is a change.
    recorded = json.loads(info.backend_settings)["classical"]
    assert (recorded["finest_scale"], recorded["fb_tolerance"]) == (1, 2.0)
    assert recorded["sharpness"] == ClassicalConfig().sharpness and set(recorded) == set(setting_names("classical"))
    assert info.precision == "fp32" and len(info.content_digest) == 32
    assert info.content_digest != read_header(out / "shot.0004.exr")[0].content_digest


@pytest.mark.parametrize(
    "change, named",
    [
        (["--strategy", "direct"], "strategy 'mft', this run 'direct'"),
        (["--occlusion-threshold", "0.3"], "occlusionThreshold 0.5, this run 0.3"),
        (["--scale", "0.5"], "scale 1.0, this run 0.5"),
        (["--quality", "draft"], "settings"),
        (["--backend-option", "fb_tolerance=2"], "settings"),
    ],
)
def test_resume_with_other_settings_is_refused(clip: Path, tmp_path: Path, capsys, change: list, named: str) -> None:
    out = tmp_path / "flows"
    assert _run([clip, "--out", out, "--resume"], capsys)[0] == 0
    written = {p: p.stat().st_mtime_ns for p in out.glob("*.exr")}
    code, err = _run([clip, "--out", out, "--resume", *change], capsys)
    assert code == 2
    _assert_one_sentence(err, named)
    assert {p: p.stat().st_mtime_ns for p in out.glob("*.exr")} == written


def test_an_option_equal_to_its_default_is_the_same_run(clip: Path, tmp_path: Path, capsys) -> None:
    # The header records the settings the backend was built with, not how they were spelled.
    out = tmp_path / "flows"
    assert _run([clip, "--out", out, "--resume"], capsys)[0] == 0
    same = f"sharpness={ClassicalConfig().sharpness}"
    code, printed, _ = _run_out([clip, "--out", out, "--resume", "--backend-option", same], capsys)
    computed, _, written, kept = _pairs_line(printed)
    assert code == 0 and (computed, written, kept) == (0, 0, N_FRAMES)


def test_resume_with_overwrite_recomputes_frames_of_other_settings(clip: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "flows"
    assert _run([clip, "--out", out, "--resume"], capsys)[0] == 0
    code, printed, _ = _run_out([clip, "--out", out, "--resume", "--overwrite", "--strategy", "direct"], capsys)
    assert code == 0 and _pairs_line(printed)[2:] == (N_FRAMES, 0)
    assert {read_header(p)[0].strategy for p in out.glob("*.exr")} == {"direct"}


def test_resume_refuses_frames_and_pairs_of_another_version(clip: Path, tmp_path: Path, capsys) -> None:
    # Another version may estimate or lay out its files differently: its work is not this one's.
    out = tmp_path / "flows"
    assert _run([clip, "--out", out, "--resume"], capsys)[0] == 0
    old = read_frame(out / "shot.0003.exr")
    write_frame(out / "shot.0003.exr", replace(old, info=replace(old.info, version="0.0.1")))
    written = {p: p.stat().st_mtime_ns for p in out.glob("*.exr")}
    code, err = _run([clip, "--out", out, "--resume"], capsys)
    assert code == 2
    _assert_one_sentence(err, f"version '0.0.1', this run '{__version__}'", "--overwrite")
    assert {p: p.stat().st_mtime_ns for p in out.glob("*.exr")} == written

    (out / "shot.0003.exr").unlink()
    manifest = out / ".mft-pairs" / "manifest.json"
    stored = json.loads(manifest.read_text())
    assert stored["settings"]["version"] == __version__
    stored["settings"]["version"] = "0.0.1"
    manifest.write_text(json.dumps(stored))
    code, err = _run([clip, "--out", out, "--resume"], capsys)
    assert code == 2
    _assert_one_sentence(err, f"version '0.0.1', this run '{__version__}'")


def test_overwrite_replaces_the_output_folders_own_pair_cache_but_never_a_given_one(clip: Path, tmp_path: Path, capsys) -> None:
    out, given = tmp_path / "flows", tmp_path / "shared-pairs"
    assert _run([clip, "--out", out, "--resume"], capsys)[0] == 0
    code, printed, _ = _run_out([clip, "--out", out, "--resume", "--overwrite", "--scale", "0.5"], capsys)
    computed, reused, written, kept = _pairs_line(printed)
    assert code == 0 and (reused, written, kept) == (0, N_FRAMES, 0) and computed > 0
    assert json.loads((out / ".mft-pairs" / "manifest.json").read_text())["settings"]["scale"] == 0.5
    assert {read_header(p)[0].scale for p in out.glob("*.exr")} == {0.5}

    assert _run([clip, "--out", tmp_path / "a", "--cache", given], capsys)[0] == 0
    pairs = sorted(given.rglob("*.npy"))
    code, err = _run([clip, "--out", tmp_path / "a", "--cache", given, "--overwrite", "--scale", "0.5"], capsys)
    assert code == 2
    _assert_one_sentence(err, "was made with other settings (scale 1.0, this run 0.5)")
    assert pairs and sorted(given.rglob("*.npy")) == pairs


# 4. Bad values in the pair cache are recomputed, and said so.


def test_bad_cached_pairs_are_recomputed_and_reported(clip: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "flows"
    assert _run([clip, "--ref", 0, "--out", out, "--resume"], capsys)[0] == 0
    reference = {p.name: read_frame(p).result.flow for p in out.glob("*.exr")}
    pairs = sorted((out / ".mft-pairs" / "classical").glob("*.npy"))
    record = np.load(pairs[0])
    shrunk = np.zeros((), np.dtype([("pair", "<f4", (4, 10, 10)), ("frames", "u1", (32,))]))
    shrunk["frames"] = record["frames"]
    np.save(pairs[0], shrunk)  # the wrong shape
    record = np.load(pairs[1])
    record["pair"][:] = np.nan
    np.save(pairs[1], record)  # full of NaN
    for path in out.glob("*.exr"):
        path.unlink()
    code, printed, err = _run_out([clip, "--ref", 0, "--out", out, "--resume"], capsys)
    assert code == 0
    assert _pairs_line(printed)[:2] == (2, len(pairs) - 2)
    assert "2 cached pair(s) were unusable and were computed again" in err
    for name, flow in reference.items():
        assert torch.equal(read_frame(out / name).result.flow, flow)


def test_the_chain_stage_names_a_bad_pair(clip: Path, tmp_path: Path, capsys) -> None:
    cache = tmp_path / "cache"
    assert _run(["pairs", clip, "--ref", 0, "--cache", cache], capsys)[0] == 0
    path = cache / "classical" / "0-1.npy"
    record = np.load(path)
    record["pair"][1, 3, 4] = np.inf
    np.save(path, record)
    code, err = _run(["chain", clip, "--ref", 0, "--cache", cache, "--out", tmp_path / "flows"], capsys)
    assert code == 2
    _assert_one_sentence(err, "pair 0->1", "holds NaN or infinite values", "run the pairs stage for frames 1-1 again")
    code, printed, err = _run_out(["pairs", clip, "--ref", 0, "--cache", cache], capsys)
    assert code == 0 and "1 computed" in printed and "1 cached pair(s) were unusable" in err
    assert PairCache(cache, {}).load("classical", 0, 1).flow.isfinite().all()


# 5. One writer per output folder.


def test_a_second_writer_of_an_output_folder_is_refused(clip: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "flows"
    out.mkdir()
    with FolderLock(out):
        code, err = _run([clip, "--out", out, "--resume"], capsys)
    assert code == 2
    _assert_one_sentence(err, f"another mft-propagate run (pid {os.getpid()}) is writing to {out}")
    assert _run([clip, "--out", out, "--resume"], capsys)[0] == 0  # released
    assert not (out / LOCK_NAME).exists()


def test_a_stale_lock_of_a_dead_run_is_taken_over(clip: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "flows"
    out.mkdir()
    (out / LOCK_NAME).write_text(f"{_dead_pid()}\n")
    assert _run([clip, "--out", out], capsys)[0] == 0
    assert len(list(out.glob("*.exr"))) == N_FRAMES and not (out / LOCK_NAME).exists()


def test_two_runs_started_together_never_mix_references(tmp_path: Path) -> None:
    clip = _write_video(tmp_path / "shot.mp4", _scene(5, n_frames=12))
    out = tmp_path / "flows"
    runs = [
        subprocess.Popen(["mft-propagate", str(clip), "--ref", str(ref), "--out", str(out), "--resume"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for ref in (0, 9)
    ]
    logs = [run.communicate(timeout=120) for run in runs]
    codes = [run.returncode for run in runs]
    assert sorted(codes) == [0, 2], logs
    _assert_one_sentence(logs[codes.index(2)][1])
    assert len({read_header(p)[0].reference_frame for p in out.glob("*.exr")}) == 1


# 6. `warp` checks every input before it writes anything.


def test_warp_refuses_a_truncated_flow_file_before_writing(clip: Path, tmp_path: Path, capsys) -> None:
    flows, warped = tmp_path / "flows", tmp_path / "warped"
    assert _run([clip, "--ref", 0, "--out", flows], capsys)[0] == 0
    fourth = flows / "shot.0003.exr"
    fourth.write_bytes(fourth.read_bytes()[: fourth.stat().st_size * 2 // 3])
    paint = np.zeros((HEIGHT, WIDTH, 4), np.uint8)
    paint[10:30, 10:40] = (255, 0, 0, 255)
    _write_rgba_png(tmp_path / "paint.png", paint)
    code, err = _run(["warp", flows, "--paint", tmp_path / "paint.png", "--out", warped], capsys)
    assert code == 2
    _assert_one_sentence(err, "shot.0003.exr is truncated")
    assert not warped.exists()


def _write_rgba_png(path: Path, rgba: np.ndarray) -> None:
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), oiio.ImageSpec(rgba.shape[1], rgba.shape[0], 4, oiio.UINT8))
    assert out.write_image(rgba)
    out.close()


# 7. A video whose resolution changes mid-stream, or that carries a rotation.


def _write_ts(path: Path, images: np.ndarray) -> bytes:
    with av.open(str(path), "w", format="mpegts") as container:
        stream = container.add_stream("libx264", rate=24)
        stream.width, stream.height, stream.pix_fmt = images.shape[2], images.shape[1], "yuv420p"
        for image in images:
            container.mux(stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")))
        container.mux(stream.encode())
    return path.read_bytes()


def test_a_resolution_change_mid_stream_is_one_sentence(tmp_path: Path, capsys) -> None:
    joined = tmp_path / "joined.ts"
    joined.write_bytes(_write_ts(tmp_path / "a.ts", _scene(1, 4)) + _write_ts(tmp_path / "b.ts", _scene(2, 4, 64, 96)))
    code, err = _run([joined, "--ref", 0, "--out", tmp_path / "flows"], capsys)
    assert code == 2
    _assert_one_sentence(err, "frame 4", "is 96x64 but the video starts at 64x48", "resolution changes mid-stream")


def _write_rotated(path: Path, images: np.ndarray, degrees: int, hflip: bool = False) -> Path:
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=24)
        stream.width, stream.height, stream.pix_fmt = images.shape[2], images.shape[1], "yuv420p"
        stream.set_display_rotation(degrees, hflip=hflip)
        for image in images:
            container.mux(stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")))
        container.mux(stream.encode())
    return path


def test_a_rotation_flag_is_applied(tmp_path: Path, frames: np.ndarray, capsys) -> None:
    plain = open_source(_write_video(tmp_path / "plain.mp4", frames[:4]))
    rotated = open_source(_write_rotated(tmp_path / "rotated.mp4", frames[:4], 90))
    assert (rotated.height, rotated.width) == (WIDTH, HEIGHT)
    assert np.array_equal(rotated[2], np.rot90(plain[2]))  # as players show it: turned counter-clockwise
    assert _run([tmp_path / "rotated.mp4", "--ref", 0, "--out", tmp_path / "flows"], capsys)[0] == 0
    assert read_header(tmp_path / "flows" / "rotated.0003.exr")[1] == (WIDTH, HEIGHT)


def test_a_mirror_flag_is_one_sentence(tmp_path: Path, frames: np.ndarray, capsys) -> None:
    _write_rotated(tmp_path / "mirrored.mp4", frames[:4], 0, hflip=True)
    code, err = _run([tmp_path / "mirrored.mp4", "--out", tmp_path / "flows"], capsys)
    assert code == 2
    _assert_one_sentence(err, "mirror")


# 8. SIGTERM is handled like Ctrl-C, and --resume clears what hard-killed writers left.


def test_sigterm_leaves_no_temporary_file(tmp_path: Path) -> None:
    clip = _write_video(tmp_path / "shot.mp4", _scene(3, 24, 144, 192))
    out = tmp_path / "flows"
    run = subprocess.Popen(["mft-propagate", str(clip), "--ref", "3", "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while len(list(out.glob("*.exr"))) < 3 and run.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    run.send_signal(signal.SIGTERM)
    err = run.communicate(timeout=60)[1]
    assert run.returncode == 128 + signal.SIGTERM, err
    _assert_interrupted(err)
    left = sorted(p.name for p in out.iterdir())
    assert left and all(not name.startswith(".") for name in left), left
    for name in left:
        read_frame(out / name)


def _assert_interrupted(err: str) -> None:
    lines = err.strip().splitlines()
    assert "Traceback" not in err and lines[-1].startswith("mft-propagate: interrupted"), err


def test_resume_removes_the_temporaries_of_dead_writers(clip: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "flows"
    dead, alive = _dead_pid(), os.getppid()
    stale = [out / f".shot.0005.exr.{dead}-0123abcd.tmp", out / ".mft-pairs" / "classical" / f".3-5.npy.{dead}-0123abcd.tmp"]
    running = out / f".shot.0006.exr.{alive}-0123abcd.tmp"  # a live writer's: left alone
    for path in stale + [running]:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"\0" * 1000)
    assert _run([clip, "--out", out, "--resume"], capsys)[0] == 0
    assert not any(path.exists() for path in stale) and running.exists()


# 9. Negative frame numbers are refused.


def test_a_negative_start_number_is_one_sentence(clip: Path, tmp_path: Path, capsys) -> None:
    code, err = _run([clip, "--start-number", -5, "--ref", -5, "--out", tmp_path / "flows"], capsys)
    assert code == 2
    _assert_one_sentence(err, "--start-number -5 is negative")
    assert not (tmp_path / "flows").exists()
