"""The farm stages with several reference frames: pair tasks compute each pair the references
need once, one chain task per reference writes OUT/refNNNN/ exactly as the single-process
several-reference run does."""
from __future__ import annotations

import json
import re

from farm_clip import N_FRAMES

from mft_propagate.cli import main
from mft_propagate.keyframes import run_references, shared_uses
from mft_propagate.pipeline import TrackConfig

REFERENCES = [3, 8]


def test_pairs_of_several_references_are_computed_once_and_chained_into_their_folders(clip, tmp_path, capsys, assert_same_exrs):
    cache, out = tmp_path / "cache", tmp_path / "flows"
    refs = ",".join(map(str, REFERENCES))
    assert main(["pairs", str(clip), "--ref", refs, "--frames", "0-5", "--cache", str(cache)]) == 0
    assert main(["pairs", str(clip), "--ref", refs, "--frames", "6-11", "--cache", str(cache)]) == 0
    logs = capsys.readouterr().out
    computed = sum(int(n) for n in re.findall(r"(\d+) computed", logs))
    uses = shared_uses(TrackConfig(source=clip, reference=3, out_dir=out), REFERENCES, list(range(N_FRAMES)))
    assert computed == len(uses) < sum(uses.values())  # the distinct pairs: shared ones once
    assert main(["chain", str(clip), "--ref", refs, "--cache", str(cache), "--out", str(out)]) == 0
    single = tmp_path / "single"
    run_references(TrackConfig(source=clip, reference=3, out_dir=single), REFERENCES)
    for r in REFERENCES:
        assert_same_exrs(single / f"ref{r:04d}", out / f"ref{r:04d}")


def test_chain_of_several_references_checks_every_pair_before_writing(clip, tmp_path, capsys):
    cache, out = tmp_path / "cache", tmp_path / "flows"
    assert main(["pairs", str(clip), "--ref", "3", "--cache", str(cache)]) == 0
    capsys.readouterr()
    assert main(["chain", str(clip), "--ref", "3,8", "--cache", str(cache), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "(reference 8) is not in the cache" in err and "--ref 3,8" in err
    assert not out.exists()


def test_farm_plan_of_several_references_has_a_chain_task_per_reference(clip, tmp_path, capsys):
    plan_file = tmp_path / "plan.json"
    out = tmp_path / "flows"
    assert main(["farm-plan", str(clip), "--ref", "3,8", "--chunk", "6", "--out", str(out), "--json", str(plan_file)]) == 0
    assert "2 pair tasks and 2 chain tasks" in capsys.readouterr().out
    plan = json.loads(plan_file.read_text())
    assert plan["references"] == [3, 8]
    pairs = [t for t in plan["tasks"] if t["kind"] == "pairs"]
    chains = [t for t in plan["tasks"] if t["kind"] == "chain"]
    assert [t["frames"] for t in pairs] == [[0, 5], [6, 11]]  # every frame: each reference is a target of the other
    assert all("--ref 3,8" in t["command"] for t in pairs)
    assert [t["argv"][t["argv"].index("--out") + 1] for t in chains] == [str((out / f"ref{r:04d}").resolve()) for r in (3, 8)]
    assert all(t["depends"] == [p["name"] for p in pairs] for t in chains)
    assert main(["farm-plan", str(clip), "--ref", "3,8", "--frames", "0-5", "--chunk", "6"]) == 2
    assert "--ref 8 is outside --frames 0-5" in capsys.readouterr().err
