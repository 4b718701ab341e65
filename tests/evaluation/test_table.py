"""Reports: the paper-like table, CSV, JSON and the PNG chart."""
from __future__ import annotations

import csv
import json

import cv2
import pytest

from mft_propagate.errors import UsageError
from mft_propagate.evaluation.runner import RowResult
from mft_propagate.evaluation.table import format_table, plot, write_csv, write_json
from mft_propagate.evaluation.tapvid import metric_names, native_metric_names


def _metrics(level: float) -> dict[str, float]:
    return {name: level for name in metric_names() + native_metric_names()}


@pytest.fixture
def results():
    return [
        RowResult("raft", "direct", {"a": _metrics(0.30), "b": _metrics(0.40)}),
        RowResult("raft", "mft", {"a": _metrics(0.6), "b": {**_metrics(0.7), "occlusion_accuracy": 0.9}}),
        RowResult("roma", "mft", {"a": _metrics(0.777)}),
    ]


def test_table_has_the_paper_columns_and_names_each_base_once(results):
    text = format_table(results, "demo")
    lines = text.splitlines()
    assert lines[0] == "demo"
    assert lines[1].split() == ["base", "strategy", "AJ", "<d_avg", "OA", "<1", "<2", "<4", "<8", "<16", "<0.5px", "<1px", "<2px"]
    assert lines[3].split() == ["raft", "direct"] + ["35.0"] * 11
    assert lines[4].split() == ["mft", "65.0", "65.0", "75.0"] + ["65.0"] * 8
    assert lines[5].split()[:3] == ["roma", "mft", "77.7"]


def test_native_columns_show_their_own_metric_and_nan_when_missing(results):
    results[0].per_video["a"]["native_within_0.5"] = 0.1  # mean with b's 0.4: 25.0
    results.append(RowResult("old", "mft", {"a": {name: 0.5 for name in metric_names()}}))
    lines = format_table(results).splitlines()
    assert lines[2].split()[-3:] == ["25.0", "35.0", "35.0"]
    assert lines[5].split()[-3:] == ["nan"] * 3


def test_table_with_visibility_columns(results):
    lines = format_table(results, visibility=True).splitlines()
    assert lines[0].split()[-2:] == ["prec", "recall"]
    assert lines[2].split()[-2:] == ["35.0", "35.0"]


def test_csv_and_json_round_trip(results, tmp_path):
    write_csv(results, tmp_path / "r.csv")
    with open(tmp_path / "r.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["base"], r["strategy"], r["videos"]) for r in rows] == [("raft", "direct", "2"), ("raft", "mft", "2"), ("roma", "mft", "1")]
    assert float(rows[1]["occlusion_accuracy"]) == pytest.approx(75.0)
    assert list(rows[0])[-3:] == ["native_within_0.5", "native_within_1", "native_within_2"]
    assert float(rows[2]["native_within_2"]) == pytest.approx(77.7)
    write_json(results, tmp_path / "r.json", {"dataset": "scenes"})
    document = json.loads((tmp_path / "r.json").read_text())
    assert document["settings"] == {"dataset": "scenes"}
    assert document["rows"][1]["per_video"]["b"]["occlusion_accuracy"] == 0.9
    assert document["rows"][0]["mean"]["average_jaccard"] == pytest.approx(0.35)
    assert document["rows"][0]["mean"]["native_within_0.5"] == pytest.approx(0.35)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.csv", "r.json"]  # no temporary left


def test_plot_writes_a_png(results, tmp_path):
    plot(results, tmp_path / "chart.png", "demo")
    image = cv2.imread(str(tmp_path / "chart.png"))
    assert image is not None and image.shape[0] > 200 and image.shape[1] > 400


def test_missing_folder_is_a_usage_error(results, tmp_path):
    with pytest.raises(UsageError, match="does not exist"):
        write_csv(results, tmp_path / "nowhere" / "r.csv")
