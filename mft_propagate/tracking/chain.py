"""MFT's arithmetic on one pixel grid: chaining stored results with pairs, selecting per pixel.

Results and pair estimates are handled as (4, H, W) float32 blocks, channels (flow x, flow y,
occlusion, sigma), so that one grid_sample samples every field of a pair. `as_pair_flow` views a
block as a PairFlow without copying.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from ..coordinates import normalising_scale, outside, pixel_grid
from ..types import PairFlow

FLOW, OCCLUSION, SIGMA = slice(0, 2), slice(2, 3), slice(3, 4)

# What wins a pixel where every candidate is occluded (see CandidateSelector).
FALLBACKS = ("first", "lowest-sigma")
# What a pair reads beyond its outermost pixel centres when a chain samples it (see CandidateSelector).
PADDINGS = ("zeros", "border")


def as_block(result: PairFlow, out: torch.Tensor | None = None) -> torch.Tensor:
    """(4, H, W) float32 (flow x, flow y, occlusion, sigma) of a PairFlow, on its device.

    When the three fields already lie back to back in one float32 buffer (as `as_pair_flow`
    makes them, and as estimators may return them), the block is a view and nothing is copied;
    otherwise the fields are copied into `out` (a (4, H, W) float32 buffer) or a new block.
    """
    flow, occlusion, sigma = result.flow, result.occlusion, result.sigma
    plane = flow.shape[-1] * flow.shape[-2]
    adjacent = (
        all(t.dtype == torch.float32 and t.is_contiguous() for t in (flow, occlusion, sigma))
        and occlusion.untyped_storage().data_ptr() == flow.untyped_storage().data_ptr()
        and sigma.untyped_storage().data_ptr() == flow.untyped_storage().data_ptr()
        and occlusion.data_ptr() == flow.data_ptr() + 2 * plane * 4
        and sigma.data_ptr() == flow.data_ptr() + 3 * plane * 4
    )
    if adjacent:
        return flow.as_strided((4, *flow.shape[1:]), (plane, flow.shape[-1], 1))
    if out is None:
        return torch.cat((flow, occlusion, sigma)).to(torch.float32)
    return torch.cat((flow, occlusion, sigma), out=out)


def as_pair_flow(block: torch.Tensor) -> PairFlow:
    """The PairFlow whose fields are views of a (4, H, W) block (no copy)."""
    return PairFlow(flow=block[FLOW], occlusion=block[OCCLUSION], sigma=block[SIGMA])


class CandidateSelector:
    """Chains the candidates of a target frame and selects, per pixel, the winner.

    `select(results, pairs)` takes the stored results reference->left and the estimates
    left->target of one target frame, in candidate order, and returns the target's result.
    The pixel grid and the working buffers are made once per shot and reused, and candidates are
    folded into a running best one at a time (no stack of all candidates, no argmax over it), so
    a frame allocates little more than its result and one grid_sample output per candidate.

    Convention:
        - blocks: (4, H, W) float32 (flow x, flow y, occlusion, sigma) on `device`
        - flows in pixels, x first, pixel centres at integers; p_target = p_left + pair.flow(p_left)
        - chaining samples the pair bilinearly at p + result.flow (grid_sample, align_corners=True);
          beyond the outermost pixel centres the pair reads zero (padding='zeros', the official
          MFT) or its edge values (padding='border'); occlusion = max of both;
          sigma = sqrt(sigma_1**2 + sigma_2**2)
        - selection: score = -sigma, -inf where occlusion > occlusion_threshold; the highest score
          wins, ties (all occluded included) go to the earliest candidate. With
          fallback='lowest-sigma', where every candidate is occluded the one of lowest sigma
          wins instead of the earliest (visible candidates still always beat occluded ones):
          the position of a hidden pixel then comes from its most certain chain, which is
          where the tracker picks it up again when it reappears
        - with zero padding, a position in the last half pixel band before the border (x in
          (W - 1, W), still inside) reads the pair's flow, occlusion and sigma faded towards 0:
          such a chain looks more certain and more visible the closer it gets to the border and
          moves ever less, so content leaving the frame stays "visible" at its edge. 'border'
          reads the edge pixel's own values there, and the content leaves
        - pixels whose p + flow leaves [0, W) x [0, H) get occlusion 1 (coordinates.outside)
    grid_sample runs threads over batch entries only, so the pixels are sampled as `bands`
    batch entries of consecutive pixels (see `_bands`); this changes no value, only who computes it.
    The arithmetic follows the official implementation operation by operation (normalised
    positions p * float32(2 / (size - 1)) - 1, flow (p + f) + sampled - p), so that its
    rounding, and with it the winner at near-ties, is the same.
    """

    def __init__(
        self,
        height: int,
        width: int,
        device: torch.device | str,
        occlusion_threshold: float,
        bands: int | None = None,
        fallback: str = "first",
        padding: str = "zeros",
    ) -> None:
        if fallback not in FALLBACKS:
            raise ValueError(f"unknown fallback {fallback!r}; expected one of {FALLBACKS}")
        if padding not in PADDINGS:
            raise ValueError(f"unknown padding {padding!r}; expected one of {PADDINGS}")
        self.height, self.width, self.device = height, width, torch.device(device)
        self.occlusion_threshold = occlusion_threshold
        self.bands = bands
        self.fallback = fallback
        self.padding = padding
        self.coords = pixel_grid(height, width, device)  # (2, H, W) pixel centres, x first
        self.scale = normalising_scale(height, width, device)  # pixels -> align_corners=True
        self._inf = torch.tensor(torch.inf, device=device)

        def empty(channels: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
            return torch.empty((channels, height, width), dtype=dtype, device=device)

        self._positions, self._grid = empty(2), empty(2)
        self._pair = empty(4)  # a pair that arrives as three tensors, made one block
        self._candidate = empty(4)  # (p + f + sampled flow, occlusion, sigma) of a rival candidate
        self._best_cost, self._square = empty(1), empty(1)  # best cost: sigma, inf where occluded
        self._better, self._occluded = empty(1, torch.bool), empty(1, torch.bool)
        self._best_occluded, self._tie = empty(1, torch.bool), empty(1, torch.bool)

    def select(self, results: list[torch.Tensor], pairs: list[PairFlow]) -> torch.Tensor:
        """The target's new (4, H, W) result from its candidates, given in candidate order.

        results: (4, H, W) blocks reference->left; pairs: the matching estimates left->target.
        """
        best = torch.empty((4, self.height, self.width), dtype=torch.float32, device=self.device)
        for k, (result, pair) in enumerate(zip(results, pairs, strict=True)):
            out = best if k == 0 else self._candidate
            self._chain(result, as_block(pair, out=self._pair), out)
            if k > 0:
                self._fold(out, best, first=k == 1)
        self._finish(best)
        return best

    def _fold(self, out: torch.Tensor, best: torch.Tensor, first: bool) -> None:
        """Folds rival `out` into `best` by the selection rule (see the class docstring); `first`:
        the best's cost is taken from `best` itself (the first rival of a frame)."""
        if self.fallback == "lowest-sigma":
            self._fold_lowest_sigma(out, best, first)
            return
        if first:  # the best cost so far is only needed once there is a rival
            torch.gt(best[OCCLUSION], self.occlusion_threshold, out=self._occluded)
            torch.where(self._occluded, self._inf, best[SIGMA], out=self._best_cost)
        # a rival wins where it is visible and strictly lower in sigma: ties stay with the earlier
        torch.lt(out[SIGMA], self._best_cost, out=self._better)
        torch.gt(out[OCCLUSION], self.occlusion_threshold, out=self._occluded)
        self._better &= self._occluded.logical_not_()
        torch.where(self._better, out[SIGMA], self._best_cost, out=self._best_cost)
        torch.where(self._better, out, best, out=best)

    def _fold_lowest_sigma(self, out: torch.Tensor, best: torch.Tensor, first: bool) -> None:
        """Folds rival `out` into `best`: it wins where it is visible and best is not, or where
        both are equally visible (or both occluded) and it is strictly lower in sigma."""
        if first:
            torch.gt(best[OCCLUSION], self.occlusion_threshold, out=self._best_occluded)
        torch.gt(out[OCCLUSION], self.occlusion_threshold, out=self._occluded)
        torch.eq(self._occluded, self._best_occluded, out=self._tie)
        torch.lt(out[SIGMA], best[SIGMA], out=self._better)
        self._better &= self._tie
        self._better |= self._best_occluded & self._occluded.logical_not()
        self._best_occluded &= self._better.logical_not()
        self._best_occluded |= self._better & self._occluded
        torch.where(self._better, out, best, out=best)

    def refine(self, best: torch.Tensor, direct: PairFlow) -> torch.Tensor:
        """A selected (4, H, W) result with one more candidate folded in, in place: `direct`, an
        estimate reference -> target on the reference grid (an estimator's refinement of `best`
        against the reference); it wins pixels by the selection rule, as the last candidate."""
        # The rule only reads the candidate, so a view of adjacent fields serves as well as a copy.
        self._fold(as_block(direct, out=self._candidate), best, first=True)
        self._occlude_outside(best)
        return best

    def _chain(self, result: torch.Tensor, pair: torch.Tensor, out: torch.Tensor) -> None:
        """One candidate reference->target into `out`: (p + f + sampled flow, occlusion, sigma)."""
        torch.add(self.coords, result[FLOW], out=self._positions)  # reference pixels in the left frame
        torch.mul(self._positions, self.scale, out=self._grid)
        self._grid -= 1
        # grid_sample parallelises over the batch only: the pixels go in as `bands` batch entries
        # (all sampling the same pair), so that every thread samples its share. Per pixel the
        # arithmetic is that of one grid_sample over the whole grid.
        bands = self._bands()
        n = self.height * self.width
        grid = self._grid.view(2, n).t().view(bands, 1, n // bands, 2)
        sampled = F.grid_sample(
            pair[None].expand(bands, *pair.shape), grid, mode="bilinear", padding_mode=self.padding, align_corners=True
        ).view(bands, 4, n // bands).transpose(0, 1)  # (4, bands, pixels per band), pixel order kept
        out = out.view(4, bands, n // bands)
        result = result.reshape(4, bands, n // bands)
        positions = self._positions.view(2, bands, n // bands)
        square = self._square.view(1, bands, n // bands)
        torch.add(positions, sampled[FLOW], out=out[FLOW])  # p is taken off once, in _finish
        torch.maximum(result[OCCLUSION], sampled[OCCLUSION], out=out[OCCLUSION])
        torch.mul(result[SIGMA], result[SIGMA], out=square)
        torch.mul(sampled[SIGMA], sampled[SIGMA], out=out[SIGMA])
        out[SIGMA] += square
        out[SIGMA].sqrt_()

    def _bands(self) -> int:
        """How many batch entries grid_sample gets: `bands` (default: on the CPU torch's intra-op
        threads, elsewhere 1), or the largest number below it that divides H * W."""
        wanted = self.bands
        if wanted is None:
            wanted = torch.get_num_threads() if self.device.type == "cpu" else 1
        n = self.height * self.width
        return next(b for b in range(max(1, wanted), 0, -1) if n % b == 0)

    def _finish(self, best: torch.Tensor) -> None:
        """The winners' flow relative to p again, and occlusion 1 where p + flow leaves the image."""
        best[FLOW] -= self.coords
        self._occlude_outside(best)

    def _occlude_outside(self, best: torch.Tensor) -> None:
        """Occlusion 1 where p + flow leaves the image (coordinates.outside)."""
        x, y = torch.add(self.coords, best[FLOW], out=self._positions)
        best[OCCLUSION].masked_fill_(outside(x, y, self.width, self.height)[None], 1.0)
