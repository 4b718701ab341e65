"""Installing as ComfyUI-Manager and the Comfy registry do: the repository cloned into
ComfyUI/custom_nodes/, then `pip install -r requirements.txt`, in a fresh virtual environment
that has nothing else but torch (ComfyUI's own). The pack must load and run from the clone."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPOSITORY = Path(__file__).resolve().parents[2]
TORCH = "torch==2.13.0"  # the build on this machine's disk; any other would be downloaded


def _clone(target: Path) -> None:
    """The files a clone of this work tree has: tracked and untracked-but-not-ignored ones."""
    listed = subprocess.run(
        ["git", "-C", str(REPOSITORY), "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
        check=True, capture_output=True, text=True,
    ).stdout.split("\0")
    for name in filter(None, listed):
        source = REPOSITORY / name
        if source.is_file():
            (target / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target / name)


@pytest.mark.slow
def test_clone_then_requirements_txt_in_a_fresh_venv(tmp_path):
    if shutil.which("git") is None or not (REPOSITORY / ".git").exists():
        pytest.skip("needs the git work tree to clone from")
    node = tmp_path / "ComfyUI" / "custom_nodes" / "mft-propagate"
    _clone(node)
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"

    def pip(*arguments: str) -> None:
        subprocess.run([str(python), "-m", "pip", "install", "-q", *arguments], check=True, env=env, timeout=1200)

    pip(TORCH)  # what ComfyUI's environment already has
    pip("-r", str(node / "requirements.txt"))
    frozen = subprocess.run([str(python), "-m", "pip", "freeze"], check=True, capture_output=True, text=True, env=env).stdout.lower()
    assert "torch==2.13.0" in frozen and "mft-propagate" not in frozen and "mft_propagate" not in frozen

    work = tmp_path / "work"
    work.mkdir()
    run = subprocess.run(
        [str(python), str(node / "tests" / "packaging" / "clone_install_probe.py"), str(node), str(work)],
        capture_output=True, text=True, env=env, cwd=work, timeout=600,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    report = json.loads(run.stdout.strip().splitlines()[-1])
    print(f"clone-only install: {report}")
    assert report["installed_before"] is False  # only the clone provides the library
    assert Path(report["library"]).is_relative_to(node)
    assert "MFTTrack" in report["nodes"] and report["written"] == [f"clip.{n:04d}.exr" for n in range(5)]
