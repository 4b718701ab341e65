"""The small generated clips of the farm tests (imported by conftest and the tests)."""
from __future__ import annotations

from pathlib import Path

import av
import numpy as np

from mft_propagate.evaluation.scenes import SceneConfig, generate_scene

N_FRAMES, HEIGHT, WIDTH, REFERENCE = 12, 48, 64, 3


def write_clip(path: Path, n_frames: int, height: int, width: int, seed: int) -> Path:
    """A generated scene as H.264 yuv420p mp4."""
    scene = generate_scene(SceneConfig(height=height, width=width, n_frames=n_frames, seed=seed))
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=24)
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        for image in scene.frames:
            container.mux(stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")))
        container.mux(stream.encode())
    return path


# Every two-frame estimate MFT makes on the fixture clip (12 frames, reference 3) with the
# default backend's gaps (the reference, 1, 4, 16), counted by hand: forward, frame 4 has the
# reference only (its gap-1 left is the reference), 5-7 the reference and t-1 (t-4 is before
# the reference or is it), 8-11 the reference, t-1 and t-4; backward, frame 2 the reference,
# 1 and 0 the reference and t+1.
TOTAL_PAIRS = 1 + 2 * 3 + 3 * 4 + 1 + 2 * 2
