"""End-to-end speed and memory of the main job (`mft-propagate bench`).

Every measured run is a fresh child process running the real pipeline on a real video file,
so peak resident memory is that run's own (own_peak_rss_mib) and nothing is warm from an
earlier run. Shots are generated (moving textured layers, see evaluation/scenes.py) and
encoded as H.264 through PyAV, or any clip the user names.
"""
from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

import av

from .errors import UsageError
from .evaluation.scenes import SceneConfig, render_frames
from .output.frame import LAYERS

# --layers of a run that writes every layer, as the figures record it.
ALL_LAYERS = ",".join(LAYERS)


@dataclass
class RunFigures:
    """One measured run: frames/s end to end, seconds per stage (summed over each stage's own
    thread, so with overlap they add up to more than the wall time), peak RSS in MiB, the
    process's CPU seconds and the writing stage's share of them, MB of EXR per frame."""

    backend: str
    overlap: bool
    frames: int
    seconds: float
    frames_per_second: float
    stages: dict[str, float]
    peak_rss_mib: float
    quality: str = "standard"
    scale: float = 1.0
    compression: str = "zip"
    layers: str = ALL_LAYERS
    cpu_seconds: float = 0.0
    writing_cpu_seconds: float = 0.0
    mb_per_frame: float = 0.0

    @property
    def writing_share(self) -> float:
        """The writing stage's share of the run's CPU time."""
        return self.writing_cpu_seconds / max(self.cpu_seconds, 1e-9)


def write_generated_shot(path: Path, height: int, width: int, n_frames: int, seed: int = 7) -> Path:
    """A generated shot as H.264 (yuv420p, crf 18), rendered and encoded one frame at a time
    so that even long shots take little memory to make."""
    config = SceneConfig(height=height, width=width, n_frames=n_frames, seed=seed)
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=25, options={"crf": "18", "preset": "veryfast"})
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        for image in render_frames(config):
            container.mux(stream.encode(av.VideoFrame.from_ndarray(image, format="rgb24")))
        container.mux(stream.encode())
    return path


def own_peak_rss_mib() -> float:
    """This process's highest resident memory so far, in MiB: on Linux its address space's
    high-water mark (VmHWM), which starts afresh at exec. Not getrusage's ru_maxrss there: Linux
    carries it across fork and exec, so a run started by a larger process (`bench` after
    rendering a 1080p shot, a script that measured something in-process first) would report
    that process's peak. Elsewhere ru_maxrss (bytes on macOS, KiB on the others)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if sys.platform == "darwin" else peak / 1024


def measure(
    source: Path,
    out_dir: Path,
    backend: str,
    overlap: bool,
    scale: float = 1.0,
    frames: str | None = None,
    quality: str = "standard",
    compression: str = "zip",
    layers: str = ALL_LAYERS,
) -> RunFigures:
    """Run the main job in a child process and collect its figures."""
    command = [sys.executable, "-m", "mft_propagate.benchmark", str(source), str(out_dir), backend, str(int(overlap)), str(scale), quality, compression, layers]
    command += [frames] if frames else []
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0:
        last = (result.stderr.strip().splitlines() or ["no message"])[-1]
        raise UsageError(f"the benchmark run of {backend} on {source} failed: {last}")
    return RunFigures(**json.loads(result.stdout.strip().splitlines()[-1]))


def _child(argv: list[str]) -> None:
    from .errors import UsageError as _UsageError
    from .memory import return_large_buffers
    from .pipeline import TrackConfig, run_track

    return_large_buffers()  # as the command line does

    from .output.exr import layer_names

    source, out_dir, backend, overlap, scale, quality, compression, layers = argv[:8]
    frame_range = tuple(int(v) for v in argv[8].split("-")) if len(argv) > 8 else None
    config = TrackConfig(
        source=Path(source),
        reference=frame_range[0] if frame_range else 0,
        out_dir=Path(out_dir),
        backend=backend,
        quality=quality,
        frames=frame_range,
        scale=float(scale),
        overlap=overlap == "1",
        overwrite=True,
        compression=compression,
        layers=layer_names(layers),
    )
    try:
        summary = run_track(config)
    except _UsageError as exc:
        print(exc, file=sys.stderr)
        sys.exit(2)
    usage = resource.getrusage(resource.RUSAGE_SELF)
    written = sum(p.stat().st_size for p in Path(out_dir).glob("*.exr"))
    figures = RunFigures(
        backend=backend,
        quality=quality,
        scale=float(scale),
        overlap=config.overlap,
        frames=summary.frames_written,
        seconds=summary.elapsed,
        frames_per_second=summary.frames_written / summary.elapsed,
        stages=summary.stage_seconds,
        peak_rss_mib=own_peak_rss_mib(),
        compression=compression,
        layers=layers,
        cpu_seconds=usage.ru_utime + usage.ru_stime,
        writing_cpu_seconds=summary.writing_cpu_seconds,
        mb_per_frame=written / 1e6 / max(1, summary.frames_written),
    )
    print(json.dumps(asdict(figures)))


def format_runs(runs: list[RunFigures]) -> str:
    """A table of runs: backend, overlap, frames/s, per-stage seconds, peak memory."""
    lines = [
        f"{'backend':<16}{'quality':<10}{'scale':>6} {'overlap':<9}{'output':<12}{'frames':>7}{'frames/s':>10}{'decode':>9}{'estimate':>10}"
        f"{'chain':>8}{'write':>8}{'CPU s/fr':>10}{'write %':>9}{'MB/fr':>8}{'peak MiB':>10}"
    ]
    for r in runs:
        s = r.stages
        output = r.compression if r.layers == ALL_LAYERS else f"{r.compression} {r.layers}"
        lines.append(
            f"{r.backend:<16}{r.quality:<10}{r.scale:>6g} {'on' if r.overlap else 'off':<9}{output:<12}{r.frames:>7}{r.frames_per_second:>10.2f}"
            f"{s['decode']:>9.1f}{s['estimation']:>10.1f}{s['chaining']:>8.1f}{s['writing']:>8.1f}"
            f"{r.cpu_seconds / max(1, r.frames):>10.2f}{r.writing_share:>9.0%}{r.mb_per_frame:>8.1f}{r.peak_rss_mib:>10.0f}"
        )
    return "\n".join(lines)


def run_benchmark(
    backends: list[str],
    size: tuple[int, int],
    n_frames: int,
    lengths: list[int],
    memory_size: tuple[int, int],
    source: Path | None = None,
    scales: Sequence[float] = (1.0,),
    compare_overlap: bool = True,
    report=print,
    qualities: Sequence[str] = ("standard",),
    outputs: Sequence[tuple[str, str]] = (("zip", ALL_LAYERS),),
) -> dict:
    """Speed per backend, quality and scale (overlap on, and off for comparison), measured side
    by side in one run, and peak memory against shot length for the first backend (on the
    first frames of `source` when one is given, else on generated shots of memory_size).
    size / memory_size: (height, width); outputs: (compression, layers) pairs, each measured
    with the first backend and quality at the first scale. Returns the figures."""
    results: dict = {"speed": [], "memory": []}
    with tempfile.TemporaryDirectory(prefix="mft-bench-") as tmp:
        work = Path(tmp)
        given = source is not None
        if source is None:
            source = write_generated_shot(work / "shot.mp4", size[0], size[1], n_frames)
            where = f"a generated {size[1]}x{size[0]} shot of {n_frames} frames"
        else:
            where = f"the first {n_frames} frames of {source}"
        first = f"0-{n_frames - 1}" if given else None
        report(f"end-to-end speed on {where}, one fresh process per run:")
        runs = []
        for backend in backends:
            for quality in qualities:
                for scale in scales:
                    for overlap in (True, False) if compare_overlap else (True,):
                        runs.append(measure(source, work / "out", backend, overlap, scale, first, quality, *outputs[0]))
        for compression, layers in outputs[1:]:
            runs.append(measure(source, work / "out", backends[0], True, scales[0], first, qualities[0], compression, layers))
        report(format_runs(runs))
        if compare_overlap:
            for backend in backends:
                on, off = (next(r for r in runs if r.backend == backend and r.overlap == o) for o in (True, False))
                report(f"{backend}: overlap on / off = {on.frames_per_second / off.frames_per_second:.2f}x")
        for backend in backends:
            for quality in qualities:
                full = next(r for r in runs if (r.backend, r.quality, r.scale, r.overlap) == (backend, quality, scales[0], True))
                for scale in scales[1:]:
                    other = next(r for r in runs if (r.backend, r.quality, r.scale, r.overlap) == (backend, quality, scale, True))
                    report(f"{backend} {quality}: scale {scale:g} / {scales[0]:g} = {other.frames_per_second / full.frames_per_second:.2f}x frames/s")
        results["speed"] = [asdict(r) for r in runs]
        if lengths:
            h, w = memory_size
            what = f"the first frames of {source}" if given else f"generated {w}x{h} shots"
            report(f"peak memory against shot length ({backends[0]}, {what}):")
            report(f"{'frames':>8}{'peak MiB':>10}{'frames/s':>10}")
            for length in lengths:
                if given:
                    run = measure(source, work / f"out{length}", backends[0], True, scales[0], f"0-{length - 1}", qualities[0], *outputs[0])
                else:
                    shot = write_generated_shot(work / f"long{length}.mp4", h, w, length)
                    run = measure(shot, work / f"out{length}", backends[0], True, scales[0], None, qualities[0], *outputs[0])
                    shot.unlink()
                report(f"{length:>8}{run.peak_rss_mib:>10.0f}{run.frames_per_second:>10.2f}")
                results["memory"].append(asdict(run))
    return results


if __name__ == "__main__":
    _child(sys.argv[1:])
