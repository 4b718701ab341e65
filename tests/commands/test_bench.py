"""`mft-propagate bench`: real child runs of the pipeline on a generated H.264 shot."""
from __future__ import annotations

import json
from pathlib import Path

import av
import numpy as np
import pytest

from mft_propagate.benchmark import own_peak_rss_mib, run_benchmark, write_generated_shot
from mft_propagate.cli import main


def test_generated_shot_is_a_real_video(tmp_path: Path) -> None:
    path = write_generated_shot(tmp_path / "shot.mp4", 48, 64, 7)
    with av.open(str(path)) as container:
        frames = list(container.decode(video=0))
    assert len(frames) == 7 and (frames[0].width, frames[0].height) == (64, 48)


def test_benchmark_reports_speed_stages_and_memory_per_length() -> None:
    lines: list[str] = []
    figures = run_benchmark(["classical"], (48, 64), 6, [8, 16], (48, 64), report=lines.append)
    speed = figures["speed"]
    assert [(r["backend"], r["overlap"]) for r in speed] == [("classical", True), ("classical", False)]
    for run in speed:
        assert run["frames"] == 6 and run["frames_per_second"] > 0 and run["peak_rss_mib"] > 50
        assert set(run["stages"]) == {"decode", "estimation", "chaining", "writing"}
        assert run["stages"]["estimation"] > 0
    assert [r["frames"] for r in figures["memory"]] == [8, 16]
    text = "\n".join(lines)
    assert "overlap on / off" in text and "peak memory against shot length" in text


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="Linux's VmHWM")
def test_a_run_reports_its_own_peak_memory_not_that_of_the_process_that_started_it() -> None:
    # getrusage's ru_maxrss survives fork and exec: a 64x48 run started by a process 800 MB
    # larger would report that process's peak as its own.
    ballast = np.ones(100_000_000)  # 800 MB, every page touched
    parent = own_peak_rss_mib()
    figures = run_benchmark(["classical"], (48, 64), 4, [], (48, 64), compare_overlap=False, report=lambda _: None)
    del ballast
    (run,) = figures["speed"]
    assert 50 < run["peak_rss_mib"] < parent - 400


def test_bench_command_writes_json(tmp_path: Path, capsys) -> None:
    out = tmp_path / "bench.json"
    code = main(["bench", "--size", "64x48", "--frames", "4", "--lengths", "", "--no-overlap-compare", "--json", str(out)])
    assert code == 0
    figures = json.loads(out.read_text())
    assert len(figures["speed"]) == 1 and figures["memory"] == []
    assert "frames/s" in capsys.readouterr().out


def test_bench_rejects_a_missing_source(tmp_path: Path, capsys) -> None:
    assert main(["bench", "--source", str(tmp_path / "none.mp4")]) == 2
    assert "none.mp4" in capsys.readouterr().err
