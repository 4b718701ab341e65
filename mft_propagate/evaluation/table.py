"""Reporting evaluation results: the paper-like text table (Tables 1 and 3 of "Dense Matchers
for Dense Tracking"), CSV, JSON and a PNG chart. Files are written under a temporary name in
the same folder and renamed, so a file that exists is complete."""
from __future__ import annotations

import csv
import io
import json
from collections.abc import Mapping, Sequence
from pathlib import Path

from ..errors import UsageError
from ..extras import require
from ..output.atomic import atomic_write
from .runner import RowResult
from .tapvid import NATIVE_THRESHOLDS, THRESHOLDS, metric_names, native_metric_names

COLUMNS: tuple[tuple[str, str], ...] = (
    ("AJ", "average_jaccard"),
    ("<d_avg", "average_pts_within_thresh"),
    ("OA", "occlusion_accuracy"),
) + tuple((f"<{x}", f"pts_within_{x}") for x in THRESHOLDS)


# Native-pixel precision: named in px so that they do not read as the 256-normalised <1, <2.
NATIVE_COLUMNS: tuple[tuple[str, str], ...] = tuple(
    (f"<{x:g}px", name) for x, name in zip(NATIVE_THRESHOLDS, native_metric_names())
)

VISIBILITY_COLUMNS: tuple[tuple[str, str], ...] = (("prec", "visibility_precision"), ("recall", "visibility_recall"))


def _value(mean: Mapping[str, float], key: str) -> float:
    """A row's metric, NaN when the row lacks it (results made before a metric existed)."""
    return mean.get(key, float("nan"))


def format_table(results: Sequence[RowResult], title: str = "", visibility: bool = False) -> str:
    """Per row: base, strategy, AJ, <delta^x_avg, OA, <1 .. <16 (the paper's Table 1), the
    native-pixel precision <0.5px, <1px, <2px, and with `visibility` the precision and recall
    of predicted visibility (its Table 3); percent with one decimal; the base is named once
    for consecutive rows that share it, as in the paper."""
    groups = [COLUMNS[:3], COLUMNS[3:], NATIVE_COLUMNS] + ([VISIBILITY_COLUMNS] if visibility else [])
    widths = [8, 7, 7, 8]
    name_width = max([16] + [len(r.base) + 2 for r in results])
    header = f"{'base':<{name_width}}{'strategy':<12}" + "  ".join(
        "".join(f"{name:>{width}}" for name, _ in group) for group, width in zip(groups, widths)
    )
    lines = [title] if title else []
    lines += [header, "-" * len(header)]
    previous = None
    for result in results:
        mean = result.mean
        base = result.base if result.base != previous else ""
        previous = result.base
        values = "  ".join(
            "".join(f"{100 * _value(mean, key):>{width}.1f}" for _, key in group) for group, width in zip(groups, widths)
        )
        lines.append(f"{base:<{name_width}}{result.strategy:<12}{values}")
    return "\n".join(lines)


def _write_atomically(path: Path, data: bytes) -> None:
    path = Path(path)
    if not path.parent.is_dir():
        raise UsageError(f"folder '{path.parent}' for '{path.name}' does not exist; create it or choose another path.")
    atomic_write(path, lambda temporary: temporary.write_bytes(data))


def write_csv(results: Sequence[RowResult], path: Path) -> None:
    """One line per row: base, strategy, then every metric (mean over videos) in percent: the
    TAP-Vid metrics, then the native-pixel precision `native_within_0.5`, `_1`, `_2`."""
    names = metric_names() + native_metric_names()
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(["base", "strategy", "videos"] + names)
    for result in results:
        mean = result.mean
        writer.writerow([result.base, result.strategy, len(result.per_video)] + [f"{100 * _value(mean, k):.3f}" for k in names])
    _write_atomically(path, text.getvalue().encode())


def write_json(results: Sequence[RowResult], path: Path, settings: Mapping[str, object] | None = None) -> None:
    """{'settings': ..., 'rows': [{'base', 'strategy', 'mean', 'per_video'}]}; fractions in [0, 1],
    the TAP-Vid metrics and the native-pixel precision (`native_within_0.5`, `_1`, `_2`)."""
    document = {
        "settings": dict(settings or {}),
        "rows": [
            {"base": r.base, "strategy": r.strategy, "mean": r.mean, "per_video": r.per_video} for r in results
        ],
    }
    _write_atomically(path, (json.dumps(document, indent=2, allow_nan=True) + "\n").encode())


def plot(results: Sequence[RowResult], path: Path, title: str = "") -> None:
    """PNG: grouped bars of AJ, <delta^x_avg and OA per row (left) and the fraction of points
    within each threshold (right)."""
    matplotlib = require("matplotlib", "plot")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (bars, curves) = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [3, 2]})
    width = 0.8 / max(len(results), 1)
    for i, result in enumerate(results):
        mean = result.mean
        label = f"{result.base} {result.strategy}"
        values = [100 * mean[key] for _, key in COLUMNS[:3]]
        bars.bar([j + (i - (len(results) - 1) / 2) * width for j in range(3)], values, width, label=label)
        curves.plot(THRESHOLDS, [100 * mean[f"pts_within_{x}"] for x in THRESHOLDS], marker="o", label=label)
    bars.set_xticks(range(3), ["AJ", "<δ avg", "OA"])
    bars.set_ylabel("percent")
    bars.set_ylim(0, 100)
    bars.legend(fontsize=8)
    curves.set_xscale("log", base=2)
    curves.set_xticks(THRESHOLDS, [str(x) for x in THRESHOLDS])
    curves.set_xlabel("threshold (px)")
    curves.set_ylabel("visible points within threshold (%)")
    curves.set_ylim(0, 100)
    curves.grid(alpha=0.3)
    if title:
        figure.suptitle(title)
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110)
    plt.close(figure)
    _write_atomically(path, buffer.getvalue())
