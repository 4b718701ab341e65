"""Quality presets side by side (run on demand, not a test): accuracy on the project's own
evaluation scenes and end-to-end speed at 1280x720 for each `--quality`, printed as one table
and drawn as AJ and <δ_avg against frames/s.

    python3 benchmarks/bench_quality.py [--backend classical] [--scene-set standard|real] [--frames 20] [--plot docs/quality.png]

Accuracy: TAP-Vid AJ / <δ_avg / OA and the share of points within 1 native pixel, MFT
strategy, on the scene set (256x256); speed: `mft-propagate bench`'s measurement (a fresh
process per run) on a generated 1280x720 shot. All presets are measured in the same run.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from mft_propagate.benchmark import run_benchmark
from mft_propagate.estimators.registry import EstimatorOptions
from mft_propagate.evaluation import runner
from mft_propagate.evaluation.scenes import real_texture_scenes, standard_scenes
from mft_propagate.output.atomic import atomic_write
from mft_propagate.tracking.build import QUALITIES


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--backend", default="classical")
    parser.add_argument("--scene-set", default="standard", choices=("standard", "real"))
    parser.add_argument("--frames", type=int, default=20, help="length of the generated 1280x720 speed shot")
    parser.add_argument("--plot", type=Path, help="also draw AJ and <δ_avg against frames/s as a PNG")
    args = parser.parse_args()

    configs = standard_scenes() if args.scene_set == "standard" else real_texture_scenes()
    options = EstimatorOptions(device="cpu")
    accuracy = {}
    for quality in QUALITIES:
        rows = runner.mft_rows([args.backend], ["mft"], options, quality=quality)
        accuracy[quality] = runner.run_rows(rows, runner.scene_videos(configs))[0].mean
    figures = run_benchmark(
        [args.backend], (720, 1280), args.frames, [], (180, 320), qualities=QUALITIES, compare_overlap=False, report=lambda line: None
    )
    speed = {run["quality"]: run["frames_per_second"] for run in figures["speed"]}

    print(f"{args.backend}: {args.scene_set} scenes (256x256) and a generated 1280x720 shot")
    print(f"{'quality':<10}{'AJ':>7}{'<δ_avg':>8}{'OA':>7}{'<1px':>7}{'frames/s 720p':>15}")
    for quality in QUALITIES:
        m = accuracy[quality]
        print(
            f"{quality:<10}{100 * m['average_jaccard']:>7.1f}{100 * m['average_pts_within_thresh']:>8.1f}"
            f"{100 * m['occlusion_accuracy']:>7.1f}{100 * m['native_within_1']:>7.1f}{speed[quality]:>15.2f}"
        )
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        for key, label in (("average_jaccard", "AJ"), ("average_pts_within_thresh", "<δ_avg")):
            xs = [speed[q] for q in QUALITIES]
            ys = [100 * accuracy[q][key] for q in QUALITIES]
            ax.plot(xs, ys, "o-", label=label)
            for q, x, y in zip(QUALITIES, xs, ys):
                ax.annotate(q, (x, y), textcoords="offset points", xytext=(4, 4), fontsize=8)
        ax.set_xlabel("frames/s end to end at 1280x720 (2-core CPU)")
        ax.set_ylabel("TAP-Vid metric (%)")
        ax.set_title(f"{args.backend}: quality presets ({args.scene_set} scenes)")
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        atomic_write(args.plot, lambda temporary: fig.savefig(temporary, dpi=120, format=Path(args.plot).suffix.lstrip(".") or "png"))
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
