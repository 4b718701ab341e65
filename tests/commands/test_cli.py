"""The `mft-propagate` command itself (mft_propagate/cli.py): its commands and the default one."""
from __future__ import annotations

import pytest

from mft_propagate.cli import main


@pytest.mark.parametrize("name", ["track", "info", "weights", "warp", "eval", "bench", "pairs", "chain", "farm-plan"])
def test_every_command_of_the_design_and_the_farm_guide_is_registered(name, capsys) -> None:
    with pytest.raises(SystemExit) as exit:
        main([name, "--help"])
    assert exit.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: mft-propagate {name} ")


def test_a_misspelt_command_is_one_sentence_naming_the_closest(capsys) -> None:
    assert main(["wrap", "flows/"]) == 2
    err = capsys.readouterr().err
    assert err == (
        "mft-propagate: error: unknown command 'wrap' (did you mean warp?); the commands are: "
        "track, info, weights, warp, points, eval, bench, pairs, chain, farm-plan.\n"
    )


def test_a_source_that_is_no_command_is_tracked(tmp_path, capsys) -> None:
    missing = tmp_path / "shot.mp4"
    assert main([str(missing), "--ref", "0", "--out", str(tmp_path / "out")]) == 2
    assert f"{missing} does not exist" in capsys.readouterr().err
