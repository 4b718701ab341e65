"""`mft-propagate info` (mft_propagate/commands/info.py, output/info.py)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenEXR
import OpenImageIO as oiio

from mft_propagate.cli import main
from mft_propagate.output.exr import write_frame
from mft_propagate.output.frame import FlowFrame


def test_describes_an_output_file(tmp_path: Path, flow_frame: FlowFrame, capsys) -> None:
    path = write_frame(tmp_path / "shot.0007.exr", flow_frame)
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "40 x 24 (data window = display window)" in out
    assert "scanline, zip compression" in out
    for line in ("flow.u         float", "occlusion.Y    half", "variance.Y     half", "stmap.A        half"):
        assert line in out
    u = flow_frame.result.flow[0]
    assert f"{u.min().item():.6g} .. {u.max().item():.6g}" in out
    assert "referenceFrame      3" in out and "occlusionThreshold  0.02" in out and "backend             raft" in out


def test_foreign_exr_has_no_mft_attributes(tmp_path: Path, capsys) -> None:
    path = tmp_path / "beauty.exr"
    OpenEXR.File({}, {"RGB": np.ones((2, 3, 3), np.float32)}).write(str(path))
    assert main(["info", str(path)]) == 0
    assert "(none: not written by mft-propagate)" in capsys.readouterr().out


def test_bad_files_are_one_sentence_and_exit_2(tmp_path: Path, flow_frame: FlowFrame, capsys) -> None:
    png = tmp_path / "paint.png"
    oiio.ImageBuf(oiio.ImageSpec(4, 4, 3, "uint8")).write(str(png))
    good = write_frame(tmp_path / "good.exr", flow_frame)
    cut = tmp_path / "cut.exr"
    cut.write_bytes(good.read_bytes()[:1500])
    garbage = tmp_path / "garbage.exr"
    garbage.write_bytes(b"\x00" * 100)
    for path, message in [
        (tmp_path / "missing.exr", "does not exist"),
        (png, "is not an OpenEXR file"),
        (cut, "is damaged: it ends"),
        (garbage, "is not an OpenEXR file"),
    ]:
        assert main(["info", str(path)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("mft-propagate: error: ") and message in err, err
        assert "Traceback" not in err and err.count("\n") == 1
