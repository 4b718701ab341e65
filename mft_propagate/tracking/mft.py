"""The MFT tracker: every pixel of a reference frame through a whole shot.

Per target frame, MFT chains stored results (reference -> left) with two-frame estimates
(left -> target) for several frame gaps ("deltas") and keeps, per pixel, the candidate with the
smallest estimated error among those not occluded (Neoral, Šerých, Matas, WACV 2024).
"""
from __future__ import annotations

import math
from collections.abc import Iterator, Sequence

import numpy as np
import torch

from ..errors import UsageError
from ..types import Estimator, PairFlow
from .chain import FALLBACKS, PADDINGS, CandidateSelector, as_block, as_pair_flow
from .schedule import STRATEGIES, max_finite_delta, normalise_deltas, schedule

__all__ = ["MFT", "STRATEGIES", "schedule"]


class MFT:
    """Multi-Flow Tracker over any two-frame estimator.

    estimator: `estimator(source, target) -> PairFlow` ((H, W, 3) uint8 RGB in, results on the
        source grid). When it also has `pairs(sources, target)` and `reset()` (PairEstimator),
        the tracker calls `reset()` at the start of each `track` and `pairs` once per target
        frame with all of that frame's lefts, keyed by frame index.
    deltas: frame gaps to chain over; inf means "directly from the reference". The paper's
        strategies are `STRATEGIES["mft" | "direct" | "chain"]`.
    occlusion_threshold: candidates whose occlusion exceeds it never win a pixel (RAFT 0.02,
        RoMa / DKM 0.95).
    fallback: where every candidate of a pixel is occluded, 'first' (the official MFT) keeps the
        earliest candidate, 'lowest-sigma' the most certain one (see chain.CandidateSelector).
    padding: what a chain reads of a pair beyond its outermost pixel centres: 'zeros' (the
        official MFT) or 'border' (the edge pixel's values, so that content leaving the frame
        does leave it; see chain.CandidateSelector).
    refine: when the estimator also has `refine(reference, target, result) -> PairFlow`
        (RefiningEstimator), each frame's selected result is handed to it and its estimate
        reference -> frame, started from that result, competes as one more candidate: links
        straight back to the reference stop chains from drifting. False: never refined (the
        official MFT).
    """

    def __init__(
        self,
        estimator: Estimator,
        deltas: Sequence[float] = STRATEGIES["mft"],
        occlusion_threshold: float = 0.02,
        fallback: str = "first",
        refine: bool = False,
        padding: str = "zeros",
    ) -> None:
        if fallback not in FALLBACKS:
            raise UsageError(f"MFT fallback '{fallback}' is unknown; use one of: {', '.join(FALLBACKS)}.")
        if padding not in PADDINGS:
            raise UsageError(f"MFT padding '{padding}' is unknown; use one of: {', '.join(PADDINGS)}.")
        self.estimator = estimator
        self.fallback = fallback
        self.padding = padding
        self.refine = refine
        self.deltas = normalise_deltas(deltas)
        self.occlusion_threshold = float(occlusion_threshold)
        self._horizon = max_finite_delta(self.deltas)
        self._keeps_reference = math.inf in self.deltas
        # frame index -> (image, (4, H, W) result block) still needed by later frames of this pass
        self._memory: dict[int, tuple[np.ndarray, torch.Tensor]] = {}

    @property
    def _batched(self) -> bool:
        return hasattr(self.estimator, "pairs") and hasattr(self.estimator, "reset")

    @property
    def stored_frames(self) -> list[int]:
        """Frames whose results are held right now (at most max finite delta + 1 of them)."""
        return sorted(self._memory)

    def track(self, frames: Sequence[np.ndarray], reference: int) -> Iterator[tuple[int, PairFlow]]:
        """Track every pixel of frames[reference] through the shot.

        frames: sized, indexable sequence of (H, W, 3) uint8 RGB arrays; each is read once per
            direction. Yields (frame_index, PairFlow) in the order of `schedule`: the reference
            (identity), reference+1 .. N-1, then reference-1 .. 0. Each result lies on the
            reference grid (flow in pixels, x first, p_frame = p_reference + flow) on the
            estimator's device; pixels that leave the image get occlusion 1. Results are shared
            with the tracker's memory: treat them as read-only (clone before editing in place).
            The reference's identity is made on `estimator.device` when it has one, else the CPU.
        One shot at a time per tracker: the results still needed live on the tracker
        (`stored_frames`) until the shot ends or the generator is closed.
        """
        plan = schedule(len(frames), reference, self.deltas)
        if self._batched:  # read per shot: a driver (the pipeline's prefetcher) may be set after construction
            self.estimator.reset()
        reference_image = _checked(frames[reference], reference, None)
        height, width = reference_image.shape[:2]
        identity = PairFlow.identity(height, width, getattr(self.estimator, "device", "cpu"))
        yield reference, identity

        selector: CandidateSelector | None = None
        refiner = getattr(self.estimator, "refine", None) if self.refine else None
        direction = 0
        try:
            for t, lefts in plan[1:]:
                if np.sign(t - reference) != direction:  # a new pass starts from the reference alone
                    direction = int(np.sign(t - reference))
                    self._memory = {reference: (reference_image, as_block(identity))}
                image = _checked(frames[t], t, reference_image.shape)
                pairs = self._pairs(lefts, t, image)
                device = pairs[0].flow.device
                if selector is None or selector.device != device:
                    selector = CandidateSelector(
                        height, width, device, self.occlusion_threshold, fallback=self.fallback, padding=self.padding
                    )
                block = selector.select([self._memory[left][1].to(device) for left in lefts], pairs)
                if refiner is not None:
                    selector.refine(block, refiner((reference, reference_image), (t, image), as_pair_flow(block)))
                self._forget_before(t, direction, reference)
                if self._horizon > 0:
                    self._memory[t] = (image, block)
                yield t, as_pair_flow(block)
        finally:
            self._memory = {}

    def _pairs(self, lefts: list[int], target: int, image: np.ndarray) -> list[PairFlow]:
        """left -> target estimates for each left, in order; batched when the estimator can."""
        if self._batched:
            return list(self.estimator.pairs([(left, self._memory[left][0]) for left in lefts], (target, image)))
        return [self.estimator(self._memory[left][0], image) for left in lefts]

    def _forget_before(self, t: int, direction: int, reference: int) -> None:
        """Drop results no later frame of this pass can chain from: those max delta or more behind t."""
        for frame in list(self._memory):
            if direction * (t - frame) >= self._horizon and not (frame == reference and self._keeps_reference):
                del self._memory[frame]


def _checked(image: np.ndarray, index: int, shape: tuple[int, ...] | None) -> np.ndarray:
    """The frame as an (H, W, 3) uint8 array; UsageError when its size differs from the reference."""
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise UsageError(
            f"frame {index} is not an RGB image (got shape {image.shape}, {image.dtype}); frames must be (H, W, 3) uint8."
        )
    if shape is None and min(image.shape[:2]) < 2:
        raise UsageError(
            f"frame {index} is {image.shape[1]}x{image.shape[0]} pixels; MFT needs frames of at least 2x2."
        )
    if shape is not None and image.shape != shape:
        raise UsageError(
            f"frame {index} is {image.shape[1]}x{image.shape[0]} but the reference frame is {shape[1]}x{shape[0]}; "
            "all frames of a shot must have the same size."
        )
    return image
