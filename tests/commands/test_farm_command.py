"""The farm subcommands from the command line: a farm plan executed task by task from a
shell, overlapping tasks running at the same time, and one sentence for each user mistake."""
from __future__ import annotations

import json
import random
import re
import subprocess

import pytest
from farm_clip import N_FRAMES, REFERENCE, TOTAL_PAIRS

from mft_propagate.cli import main


def _run(args: list, capsys) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _counts(log: str) -> tuple[int, int]:
    """(computed, reused) from the closing line of `mft-propagate pairs`."""
    match = re.search(r"(\d+) computed, (\d+) reused", log)
    assert match, log
    return int(match.group(1)), int(match.group(2))


def _one_sentence(err: str, fragment: str) -> None:
    lines = [line for line in err.strip().splitlines() if line.startswith("mft-propagate: error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert fragment in lines[0], lines[0]


@pytest.mark.slow  # four processes, each importing torch: about 15 s here
def test_the_plan_run_task_by_task_from_a_shell_equals_the_single_run(clip, single_run, tmp_path, capsys, assert_same_exrs) -> None:
    out, plan_file = tmp_path / "flows", tmp_path / "plan.json"
    code, printed, _ = _run(["farm-plan", clip, "--ref", REFERENCE, "--chunk", 4, "--out", out, "--json", plan_file], capsys)
    assert code == 0 and "3 pair tasks" in printed
    plan = json.loads(plan_file.read_text())
    pairs = [t for t in plan["tasks"] if t["kind"] == "pairs"]
    chain = next(t for t in plan["tasks"] if t["kind"] == "chain")
    assert [t["frames"] for t in pairs] == [[0, 4], [5, 8], [9, 11]]  # the 11 targets around reference 3
    assert chain["depends"] == [t["name"] for t in pairs]
    random.Random(1).shuffle(pairs)
    logs = [subprocess.run(t["command"], shell=True, check=True, capture_output=True, text=True, cwd="/").stdout for t in pairs]
    assert sum(_counts(log)[0] for log in logs) == TOTAL_PAIRS
    subprocess.run(chain["command"], shell=True, check=True, capture_output=True, cwd="/")
    assert_same_exrs(single_run, out)
    code, printed, _ = _run(["farm-plan", clip, "--ref", REFERENCE, "--chunk", 20, "--out", out, "--backend", "classical-wide"], capsys)
    assert code == 0 and printed.count("\nmft-propagate pairs ") == 1 and "--backend classical-wide" in printed


def test_the_same_range_run_twice_at_once_does_not_corrupt_the_cache(clip, single_run, tmp_path, capsys, assert_same_exrs) -> None:
    cache = tmp_path / "cache"
    command = ["mft-propagate", "pairs", str(clip), "--ref", str(REFERENCE), "--frames", f"0-{N_FRAMES - 1}", "--cache", str(cache)]
    runs = [subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True) for _ in range(2)]
    logs = [run.communicate(timeout=120)[0] for run in runs]
    assert [run.returncode for run in runs] == [0, 0], logs
    counts = [_counts(log) for log in logs]
    assert all(computed + reused == TOTAL_PAIRS for computed, reused in counts)
    assert sum(computed for computed, _ in counts) >= TOTAL_PAIRS  # each pair computed at least once, maybe by both
    stored = sorted(cache.glob("classical/*"))
    assert len(stored) == TOTAL_PAIRS and all(p.suffix == ".npy" for p in stored)
    code, _, err = _run(["chain", clip, "--ref", REFERENCE, "--cache", cache, "--out", tmp_path / "flows"], capsys)
    assert code == 0, err
    assert_same_exrs(single_run, tmp_path / "flows")


def test_user_mistakes_are_one_sentence(clip, tmp_path, capsys) -> None:
    cache, out = tmp_path / "cache", tmp_path / "flows"
    code, _, err = _run(["chain", clip, "--ref", REFERENCE, "--cache", cache, "--out", out], capsys)
    assert code == 2
    _one_sentence(err, f"the pair cache {cache} does not exist")
    assert _run(["pairs", clip, "--ref", REFERENCE, "--frames", "0-6", "--cache", cache], capsys)[0] == 0
    code, _, err = _run(["chain", clip, "--ref", REFERENCE, "--cache", cache, "--out", out], capsys)
    _one_sentence(err, "is not in the cache")
    assert code == 2 and "run the pairs stage for frames 7-11 first." in err and not out.exists()
    code, _, err = _run(["pairs", clip, "--ref", REFERENCE, "--cache", cache, "--scale", "0.5"], capsys)
    _one_sentence(err, "was made with other settings (scale 1.0, this run 0.5)")
    code, _, err = _run(["pairs", clip, "--ref", REFERENCE, "--cache", cache, "--workers", 0], capsys)
    _one_sentence(err, "--workers 0 is not a worker count")
    code, _, err = _run(["pairs", clip, "--ref", REFERENCE, "--cache", cache, "--frames", "5-40"], capsys)
    _one_sentence(err, "--frames 5-40 is outside")
    code, _, err = _run(["farm-plan", clip, "--ref", REFERENCE, "--chunk", 0], capsys)
    _one_sentence(err, "--chunk 0 is not a frame count")
    code, _, err = _run(["farm-plan", clip, "--ref", 9, "--chunk", 2, "--frames", "0-5"], capsys)
    _one_sentence(err, "--ref 9 is outside --frames 0-5")


def test_an_unreachable_scheduler_is_one_sentence(clip, tmp_path, capsys) -> None:
    code, _, err = _run(["pairs", clip, "--ref", REFERENCE, "--cache", tmp_path / "cache", "--scheduler", "tcp://127.0.0.1:9"], capsys)
    assert code == 2
    _one_sentence(err, "cannot reach the Dask scheduler at tcp://127.0.0.1:9")
