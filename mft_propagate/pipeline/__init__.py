"""The main job wired together: frames -> estimator -> MFT -> per-frame EXRs.

One module per job: `config` (what a run is and what it reports), `frames` (the shot on the
grid the tracker works on, and the content digests of its frames), `prefetch` (pairs
estimated ahead of the tracker), `writer` (results brought to the source grid and written,
or kept on --resume) and `run` (the wiring). The tracker works on the grid its backend
estimates on (the classical backends cap it at a few hundred pixels), so chaining costs the
same at 4K as at 720p; each result is brought to the source resolution once, by the writer.
"""
from .config import TrackConfig, TrackSummary
from .frames import ScaledFrames, shot_frames
from .run import run_track

__all__ = ["ScaledFrames", "TrackConfig", "TrackSummary", "run_track", "shot_frames"]
