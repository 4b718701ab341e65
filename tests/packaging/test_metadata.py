"""The package metadata that PyPI, ComfyUI-Manager and the Comfy registry read."""
from __future__ import annotations

import os
import shutil
import sys
import tarfile
from pathlib import Path

import pytest

from mft_propagate.errors import UsageError

tomllib = pytest.importorskip("tomllib")
REPOSITORY = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def project() -> dict:
    return tomllib.loads((REPOSITORY / "pyproject.toml").read_text())


def _names(requirements: list[str]) -> dict[str, str]:
    return {line.split(">")[0].split("=")[0].split("[")[0].strip().lower(): line.strip() for line in requirements}


def test_requirements_txt_is_the_dependencies_without_torch(project):
    lines = [line for line in (REPOSITORY / "requirements.txt").read_text().splitlines() if line.strip() and not line.startswith("#")]
    dependencies = _names(project["project"]["dependencies"])
    assert "torch" in dependencies and "torch" not in _names(lines)  # ComfyUI's own torch stays
    del dependencies["torch"]
    assert _names(lines) == dependencies


def test_farm_and_plot_are_extras_and_the_tests_get_both(project):
    hard = _names(project["project"]["dependencies"])
    assert "dask" not in hard and "matplotlib" not in hard
    extras = {name: _names(values) for name, values in project["project"]["optional-dependencies"].items()}
    assert set(extras["farm"]) == {"dask"} and set(extras["plot"]) == {"matplotlib"}
    assert set(extras["all"]) == {"dask", "matplotlib"}
    assert {"dask", "matplotlib", "pytest"} <= set(extras["test"])


def test_license_classifiers_urls_and_the_comfy_registry_section(project):
    meta = project["project"]
    assert meta["license"] == "BSD-3-Clause" and meta["license-files"] == ["LICENSE"]
    assert "BSD 3-Clause License" in (REPOSITORY / "LICENSE").read_text()
    # PEP 639: a license expression and license classifiers do not go together
    assert meta["classifiers"] and not [c for c in meta["classifiers"] if c.startswith("License ::")]
    # addresses only once the publisher has real ones (pyproject.toml's comments); none invented
    assert all(url.startswith("https://") for url in meta.get("urls", {}).values())
    comfy = project["tool"]["comfy"]
    assert isinstance(comfy["DisplayName"], str) and comfy["DisplayName"]
    assert all(isinstance(comfy[key], str) for key in ("PublisherId", "Icon"))
    assert (REPOSITORY / "docs" / "icon.png").is_file()  # what Icon will point at
    # the registry's node id rules: alphanumerics, '-', '_', '.', not starting with a digit
    assert meta["name"][0].isalpha() and all(c.isalnum() or c in "-_." for c in meta["name"])


def test_the_sdist_holds_the_library_but_no_tests(tmp_path):
    from setuptools import build_meta

    cwd = os.getcwd()
    os.chdir(REPOSITORY)
    try:
        name = build_meta.build_sdist(str(tmp_path))
    finally:
        os.chdir(cwd)
        for leftover in REPOSITORY.glob("*.egg-info"):
            shutil.rmtree(leftover, ignore_errors=True)
    with tarfile.open(tmp_path / name) as archive:
        members = [m.split("/", 1)[1] for m in archive.getnames() if "/" in m]
    assert "LICENSE" in members and "mft_propagate/cli.py" in members
    assert "mft_propagate/estimators/raft/schema.json" in members
    assert not [m for m in members if m.startswith(("tests/", "benchmarks/"))]


def test_a_missing_extra_is_named_in_one_sentence(monkeypatch, tmp_path):
    from mft_propagate.evaluation import table
    from mft_propagate.farm.distributed import dask_client

    monkeypatch.setitem(sys.modules, "distributed", None)  # what an uninstalled package looks like to import
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(UsageError, match=r"pip install 'mft-propagate\[farm\]'"):
        with dask_client(workers=1):
            pass
    with pytest.raises(UsageError, match=r"needs matplotlib, which is not installed; install it with `pip install 'mft-propagate\[plot\]'`"):
        table.plot([], tmp_path / "chart.png")
