"""What one run of the main job is, what its output files record, and what it reports."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ..estimators.registry import EstimatorOptions, effective_settings
from ..frames import FrameSource
from ..output.exr import LAYERS
from ..output.frame import FrameInfo
from ..tracking.build import TrackerSpec
from ..types import Estimator
from .frames import ScaledFrames


@dataclass
class TrackConfig:
    """One run of the main job.

    reference: the reference frame as a source frame number (video: decode order from
        start_number, default 0; sequences: the numbers in the file names).
    frames: (A, B) source frame numbers, inclusive; None = the whole shot.
    quality: 'draft' | 'standard' | 'best', the backends' presets (tracking.build).
    scale: estimate at this fraction of the resolution the backend would use (the source's,
        or a backend's working-grid cap); the EXRs still describe the source resolution
        (flows scaled accordingly).
    occlusion_threshold: None = the backend's published threshold.
    strategy: 'mft' (MFT's logarithmic deltas), 'direct' (reference -> each frame) or
        'chain' (consecutive flows), all through the same tracker.
    overlap: run decoding+estimation, chaining and writing concurrently.
    backend 'ensemble': two MFT trackers, `ensemble` = 'A+B' (A: occlusion, B: position),
        combined by `ensemble_strategy` (see tracking/ensemble.py); occlusion_threshold then
        applies to A.
    compression: the EXR compression (output.exr.COMPRESSIONS); layers: the EXR layers to
        write (output.exr.LAYERS), all by default.
    resume: an existing output folder is fine without `overwrite`, and frames whose EXR
        already reads back complete and from this run's settings are not written again.
    """

    source: Path
    reference: int
    out_dir: Path
    backend: str = "classical"
    quality: str = "standard"
    frames: tuple[int, int] | None = None
    start_number: int | None = None
    scale: float = 1.0
    device: str = "auto"
    precision: str = "fp32"
    weights_dir: Path | None = None
    occlusion_threshold: float | None = None
    strategy: str = "mft"
    overwrite: bool = False
    overlap: bool = True
    compression: str = "zip"
    layers: tuple[str, ...] = tuple(LAYERS)
    ensemble: str = "raft+roma"
    ensemble_strategy: str = "selective"
    backend_options: dict = field(default_factory=dict)
    resume: bool = False

    def tracker_spec(self) -> TrackerSpec:
        """The tracker this run uses."""
        options = EstimatorOptions(
            device=self.device, precision=self.precision, weights_dir=self.weights_dir, scale=self.scale, extra=dict(self.backend_options)
        )
        return TrackerSpec(
            backend=self.backend,
            quality=self.quality,
            strategy=self.strategy,
            occlusion_threshold=self.occlusion_threshold,
            ensemble=self.ensemble,
            ensemble_strategy=self.ensemble_strategy,
            options=options,
        )


@dataclass
class TrackSummary:
    """What a run did, for the CLI's closing lines and for benchmarks (seconds per stage are
    summed over the stage's own thread, so with overlap they add up to more than `elapsed`;
    writing_cpu_seconds is the CPU time of the writing stage: resampling, STMap, EXR)."""

    frames_written: int
    elapsed: float
    mean_occluded: float
    out_dir: Path
    stage_seconds: dict[str, float]
    frames_skipped: int = 0
    writing_cpu_seconds: float = 0.0


# Builds one backend's estimator for a shot: (backend name, options, the shot's frames as
# estimated). The farm stages pass one that serves pairs from a pair cache keyed by the shot's
# frame numbers and the frames' content digests.
EstimatorFactory = Callable[[str, EstimatorOptions, ScaledFrames], Estimator]


def run_info(config: TrackConfig, spec: TrackerSpec, source: FrameSource, reference: int, occlusion_threshold: float) -> FrameInfo:
    """The header of this run's output files (the reference frame's; others differ in frame
    and content_digest): every setting that changes the output."""
    numbers = source.frame_numbers
    number = int(numbers[reference])
    settings = {name: effective_settings(name, spec.member_options(name)) for name in dict.fromkeys(spec.members)}
    return FrameInfo(
        frame=number,
        reference_frame=number,
        backend=spec.label,
        source=str(config.source),
        occlusion_threshold=occlusion_threshold,
        quality=config.quality,
        strategy=config.strategy,
        scale=config.scale,
        precision=config.precision,
        frame_range=f"{numbers[0]}-{numbers[-1]}",
        backend_settings=json.dumps(settings, sort_keys=True, default=str),
        layers=",".join(config.layers),
    )
