"""Memory stays flat whatever the shot's length: the nodes never hold a whole shot unless they
output IMAGE or MASK. Each run is a fresh process (memory_probe.py) sampling its resident
memory at every frame; a graph that kept each frame's flows (16 bytes a pixel) or an IMAGE
copy would grow linearly, which the slope over the second half of the shot would show."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from comfy_harness import REPOSITORY

PROBE = Path(__file__).with_name("memory_probe.py")


def _probe(tmp_path: Path, mode: str, n_frames: int, width: int, height: int) -> dict:
    out = tmp_path / "memory.json"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(REPOSITORY), os.environ.get("PYTHONPATH")])))
    subprocess.run([sys.executable, str(PROBE), mode, str(n_frames), f"{width}x{height}", str(out)], check=True, env=env, cwd=tmp_path, timeout=900)
    return json.loads(out.read_text())


def _growth_mib(samples: list[float]) -> float:
    """Growth over the second half of a run (after the pipeline's windows have filled), from a
    least-squares line through the per-frame samples."""
    half = np.asarray(samples[len(samples) // 2 :])
    slope = np.polyfit(np.arange(half.size), half, 1)[0]
    return float(slope * half.size)


def test_tracking_an_image_batch_adds_a_constant_not_a_copy(tmp_path):
    n, width, height = 150, 160, 96
    run = _probe(tmp_path, "batch", n, width, height)
    track = run["stages"]["MFTTrack"]
    assert len(track) == n
    kept_flows = n / 2 * width * height * 16 / 2**20  # what keeping each frame's flow, occlusion, sigma would add over the half
    growth = _growth_mib(track)
    print(f"IMAGE batch of {n} frames {width}x{height}: before {run['before']['MFTTrack']:.0f} MiB, peak {max(track):.0f} MiB, "
          f"growth over the second half {growth:+.1f} MiB (keeping the flows: +{kept_flows:.1f} MiB)")
    assert growth < 0.25 * kept_flows


@pytest.mark.slow
def test_a_300_frame_shot_through_the_lazy_nodes_stays_flat(tmp_path):
    n, width, height = 300, 320, 180
    run = _probe(tmp_path, "lazy", n, width, height)
    track, warp = run["stages"]["MFTTrack"], run["stages"]["MFTWarpToVideo"]
    assert len(track) == len(warp) == n
    per_frame = width * height / 2**20
    for name, samples, kept in (("MFTTrack", track, 16 * per_frame), ("MFTWarpToVideo", warp, 16 * per_frame)):
        growth = _growth_mib(samples)
        print(f"{name}, {n} frames {width}x{height}: before {run['before'][name]:.0f} MiB, peak {max(samples):.0f} MiB, "
              f"growth over the second half {growth:+.1f} MiB (keeping the frames: +{kept * n / 2:.1f} MiB)")
        assert growth < 0.1 * kept * n / 2
