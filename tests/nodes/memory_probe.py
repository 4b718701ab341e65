"""Resident memory of a node graph run, sampled at every frame (run as a script, in a fresh
process, so that nothing else the tests did counts):

    python3 memory_probe.py lazy  N WxH OUT.json   # MFTLoadFrames -> MFTTrack -> MFTWarpToVideo
    python3 memory_probe.py batch N WxH OUT.json   # an IMAGE batch -> MFTTrack

options: --quality (default draft), --clip VIDEO (lazy: track the first N frames of VIDEO,
WxH its size, instead of a generated clip).

Writes {"stages": {node: [rss MiB after each frame]}, "before": {node: rss MiB},
"peak": {node: highest rss MiB during the node}, "seconds": {node: wall seconds}} to OUT.json.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import av
import pytest
import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import comfyui_stub  # noqa: E402
from comfy_harness import REPOSITORY, load_custom_node, run_node, textured_clip  # noqa: E402


def rss_mib(field: str = "VmRSS") -> float:
    """Resident memory now (VmRSS) or at its highest since reset_peak (VmHWM), in MiB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(f"{field}:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f"no {field} in /proc/self/status")


def reset_peak() -> None:
    """Start VmHWM again from the current resident memory (Linux: 5 > clear_refs), so that each
    stage's peak counts what happens between the samples too."""
    Path("/proc/self/clear_refs").write_text("5")


def write_clip(path: Path, n_frames: int, width: int, height: int) -> None:
    """A textured clip panning by (2, 1) pixels a frame, looping every 16 frames so that it stays
    inside the texture; H.264 in mp4."""
    loop = textured_clip(n_frames=16, height=height, width=width)
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=24)
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        for t in range(n_frames):
            frame = loop[t % 16] if (t // 16) % 2 == 0 else loop[15 - t % 16]
            container.mux(stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")))
        container.mux(stream.encode(None))


def main(mode: str, n_frames: int, size: str, out: str, quality: str = "draft", clip: Path | None = None) -> None:
    width, height = (int(v) for v in size.split("x"))
    root = Path(tempfile.mkdtemp(prefix="mft-memory-", dir=Path(out).resolve().parent))
    monkeypatch = pytest.MonkeyPatch()
    state = comfyui_stub.install(monkeypatch, root / "ComfyUI")
    samples: dict[str, list[float]] = {}
    before: dict[str, float] = {}
    peak: dict[str, float] = {}
    seconds: dict[str, float] = {}
    current = {"stage": None}

    original = sys.modules["comfy.utils"].ProgressBar

    class SamplingBar(original):
        def update(self, value):
            super().update(value)
            samples[current["stage"]].append(rss_mib())

    sys.modules["comfy.utils"].ProgressBar = SamplingBar
    (root / "ComfyUI" / "custom_nodes").mkdir(parents=True, exist_ok=True)
    (root / "ComfyUI" / "custom_nodes" / "mft-propagate").symlink_to(REPOSITORY, target_is_directory=True)
    pack = load_custom_node(root / "ComfyUI" / "custom_nodes" / "mft-propagate")

    def stage(name: str, **inputs):
        current["stage"] = name
        samples[name] = []
        before[name] = rss_mib()
        reset_peak()
        start = time.perf_counter()
        outputs = run_node(pack, name, **inputs)
        seconds[name] = time.perf_counter() - start
        peak[name] = rss_mib("VmHWM")
        return outputs

    if mode == "lazy":
        if clip is None:
            clip = root / "clip.mp4"
            write_clip(clip, n_frames, width, height)
        source, *_ = stage("MFTLoadFrames", path=str(clip), first_frame=0, last_frame=n_frames - 1)
        (flows,) = stage("MFTTrack", source=source, reference=0, device="cpu", quality=quality)
        mask = torch.ones(1, height, width)
        mask[0, height // 3 : 2 * height // 3, width // 3 : 2 * width // 3] = 0.0
        stage("MFTWarpToVideo", flows=flows, mode="stmap", mask=mask, plate=source, folder=str(root / "warp"))
    else:
        loop = textured_clip(n_frames=16, height=height, width=width)
        images = torch.stack([torch.from_numpy(loop[t % 16]) for t in range(n_frames)]).float() / 255
        stage("MFTTrack", images=images, reference=0, device="cpu", quality=quality)
    record = {"stages": samples, "before": before, "peak": peak, "seconds": seconds, "frames": n_frames, "size": [width, height], "quality": quality}
    Path(out).write_text(json.dumps(record))
    monkeypatch.undo()
    del state


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", choices=("lazy", "batch"))
    parser.add_argument("frames", type=int)
    parser.add_argument("size", help="WIDTHxHEIGHT")
    parser.add_argument("out", help="the JSON to write")
    parser.add_argument("--quality", default="draft")
    parser.add_argument("--clip", type=Path, help="lazy: a video to track instead of a generated clip")
    arguments = parser.parse_args()
    main(arguments.mode, arguments.frames, arguments.size, arguments.out, arguments.quality, arguments.clip)
