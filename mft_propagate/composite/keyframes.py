"""Paint on several keyframes, carried through the shot: per output pixel the paint of the
keyframe (reference) whose content is visible there with the lowest sigma.

Each painted keyframe k is warped into the frame as usual (`carry_forward` along its flows or
`warp_stmap` through its STMap), and with its paint travel two things onto the frame's grid:
c_k, how much of k's content is visible at the pixel (0 where hidden or new), and s_k, the
sigma of k's tracks that land there (log sigma on k's grid, averaged over the frames t - h ..
t + h before it is carried, h = `smoothing`). The rule (docs/compositing.md):

- Choice: w_k = c_k (s_k + s_0)^-b / sum_j c_j (s_j + s_0)^-b, with b = ln 9 / ln R for the
  seam ratio R (default 2): where one keyframe's sigma is R times another's, the surer one
  has 90 % of the weight; at equal sigma they blend half and half (the soft seam); s_0 = 0.1 px
  keeps sigma differences below a tenth of a pixel from deciding.
- Paint: the keyframes blend their (premultiplied) paint with weights u_k = w_k n_k, normalised,
  where n_k is k's carried paint alpha dilated by `reach` pixels (the largest alpha k has within
  that distance): "k painted something here". A stroke only one keyframe has shows wherever
  that keyframe's content is visible, however sure another keyframe is (the others have no say
  there); where several painted near the pixel, the surest decides, softly, including where
  its paint ends: an edge the keyframes place a pixel or two apart is the surer one's edge,
  not the union of both.
- Hand-over: the weights are continuous in sigma and visibility, and sigma is smoothed over
  time on each keyframe's own grid (where the content stays put), so a choice that changes
  over the shot fades over frames instead of flickering.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import torch
import torch.nn.functional as F

from ..device import resolve_device
from ..errors import UsageError
from ..output.frame import FlowFrame
from ..output.references import reference_folders
from ..output.stmap import stmap_to_pixels
from ..output.flows import _NAME, FlowsFolder
from .paint import Paint
from .shot import ShotOutputs, WarpOptions, WarpSummary, checked_options, linear_rgba, paint_for, warp_threshold, write_shot
from .warp import carry_forward, occlusion_alpha, warp_stmap

SIGMA_FLOOR = 0.1  # pixels: s_0 of the rule
_SHOWS = 1e-6  # alpha / visibility below which a keyframe counts as absent at a pixel


@dataclass
class BlendRule:
    """How keyframes share the frame (see the module docstring).

    seam_ratio: R > 1, the sigma ratio at which the surer keyframe has 90 % of the weight
        (smaller: harder seams; larger: wider blends).
    smoothing: h >= 0, the frames on each side over which log sigma is averaged (0: none).
    reach: pixels within which a keyframe's paint gives it a say in the paint (above a
        misregistration of the same stroke between keyframes, below the gap between strokes).
    """

    seam_ratio: float = 2.0
    smoothing: int = 2
    reach: int = 4

    @property
    def exponent(self) -> float:
        """b = ln 9 / ln R: (R)^b = 9, i.e. weights 0.9 / 0.1 at a sigma ratio of R."""
        return math.log(9.0) / math.log(self.seam_ratio)


def keyframe_weights(coverage: torch.Tensor, log_sigma: torch.Tensor, exponent: float) -> torch.Tensor:
    """Log of the unnormalised choice weights, log(c_k) - b log(s_k + s_0).

    coverage: (K, 1, H, W) in [0, 1], each keyframe's visible content at each frame pixel;
    log_sigma: (K, 1, H, W), log(s_k + s_0) with s_k in pixels. Returns (K, 1, H, W) float32,
    -inf where a keyframe's content is not visible.
    """
    present = coverage > _SHOWS
    return torch.where(present, coverage.clamp_min(_SHOWS).log() - exponent * log_sigma, torch.full_like(coverage, -math.inf))


def _normalised(log_weights: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(weights (K, 1, H, W) summing to 1 where any is finite, else 0; (1, H, W) bool where any is finite),
    computed from their logs without underflow."""
    top = log_weights.max(dim=0).values
    finite = torch.isfinite(top)
    weights = torch.exp(log_weights - torch.where(finite, top, torch.zeros_like(top)))
    weights = torch.where(finite, weights, torch.zeros_like(weights))
    return weights / weights.sum(dim=0).clamp_min(1e-30), finite


def blend_keyframes(
    edits: torch.Tensor, log_weights: torch.Tensor, numbers: list[int], reach: int = 4
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The keyframes' carried paints combined by the rule.

    edits: (K, 4, H, W) premultiplied RGBA, each keyframe's paint in this frame; log_weights:
    (K, 1, H, W) from keyframe_weights; numbers: the keyframes' frame numbers; reach: pixels
    (see BlendRule).
    Returns (edit (4, H, W) premultiplied RGBA, keyframe (1, H, W) float32: the frame number of
    the keyframe with the largest paint weight where paint shows, else of the chosen keyframe
    where some keyframe's content is visible, else -1; share (1, H, W): that keyframe's weight).
    """
    near = F.max_pool2d(edits[:, 3:4], 2 * reach + 1, stride=1, padding=reach) if reach > 0 else edits[:, 3:4]
    log_paint = log_weights + torch.where(near > _SHOWS, near.clamp_min(_SHOWS).log(), torch.full_like(near, -math.inf))
    paint_weights, near_paint = _normalised(log_paint)
    choice, visible = _normalised(log_weights)
    edit = (paint_weights * edits).sum(dim=0)
    painted = near_paint & (edit[3:4] > _SHOWS)
    weights = torch.where(painted, paint_weights, choice)
    share, index = weights.max(dim=0)
    labels = torch.tensor(numbers, dtype=torch.float32, device=edits.device)[index]
    keyframe = torch.where(painted | visible, labels, torch.full_like(labels, -1.0))
    return edit, keyframe, torch.where(painted | visible, share, torch.zeros_like(share))


@dataclass
class KeyframeFlows:
    """The flows of one shot tracked from several references: OUT/ref0000/, OUT/ref0080/ ...

    folders: reference frame number -> its FlowsFolder, ascending; all cover the same frames of
    the same shot at the same size, tracked by the same backend.
    """

    folder: Path
    folders: dict[int, FlowsFolder]

    @classmethod
    def open(cls, folder: Path | str) -> "KeyframeFlows | None":
        """The several-reference flows in `folder`, or None when it has the single-reference
        layout. UsageError when the reference folders disagree, or hold a reference other than
        their name, or `folder` also holds a sequence of its own."""
        folder = Path(folder)
        found = reference_folders(folder)
        if not found:
            return None
        if any(_NAME.match(path.name) for path in folder.iterdir()):
            raise UsageError(f"{folder} holds both flow files and reference folders ({', '.join(p.name for p in found.values())}); keep one run per folder.")
        folders = {number: FlowsFolder.open(path) for number, path in found.items()}
        first_number, first = next(iter(folders.items()))
        for number, flows in folders.items():
            if flows.reference_frame != number:
                raise UsageError(f"{flows.folder} holds flows tracked from frame {flows.reference_frame}, not {number}; the folder was renamed.")
            ours = (flows.name, flows.frame_numbers, flows.height, flows.width, flows.source, flows.backend)
            theirs = (first.name, first.frame_numbers, first.height, first.width, first.source, first.backend)
            if ours != theirs:
                raise UsageError(
                    f"{flows.folder} and {first.folder} hold different tracking runs (shot, frames, size, source or backend); "
                    "keep the references of one run together."
                )
        return cls(folder, folders)

    @property
    def first(self) -> FlowsFolder:
        return next(iter(self.folders.values()))

    def outputs(self) -> ShotOutputs:
        files = [flows.path(n) for flows in self.folders.values() for n in flows.frame_numbers]
        return ShotOutputs(self.folder, self.first.frame_numbers, (self.first.height, self.first.width), files)


def smoothing_window(number: int, first: int, last: int, smoothing: int) -> list[int]:
    """The frames number - h .. number + h that lie in first..last (h = smoothing)."""
    return [n for n in range(number - smoothing, number + smoothing + 1) if first <= n <= last]


def log_sigma(sigma: torch.Tensor) -> torch.Tensor:
    """log(sigma + s_0), the quantity the rule averages over time and carries; sigma in pixels."""
    return (sigma + SIGMA_FLOOR).log()


@dataclass
class KeyframeView:
    """One painted keyframe as seen from one frame.

    Convention:
        - paint: (4, H, W) premultiplied RGBA on the keyframe's grid
        - flow: (2, H, W) pixels, x first, keyframe -> frame on the keyframe's grid;
          occlusion: (1, H, W) in [0, 1]; threshold: the occlusion threshold to warp with
        - log_sigma: (1, H, W) time-smoothed log(sigma + s_0) on the keyframe's grid
        - source_xy, stmap_alpha: (2, H, W) keyframe pixel shown at each frame pixel (x first)
          and its alpha, on the frame's grid, for mode 'stmap' (None otherwise)
    """

    paint: torch.Tensor
    flow: torch.Tensor
    occlusion: torch.Tensor
    log_sigma: torch.Tensor
    threshold: float
    source_xy: torch.Tensor | None = None
    stmap_alpha: torch.Tensor | None = None


def blend_views(
    views: list[KeyframeView], numbers: list[int], rule: BlendRule, softness: float | None = None, mode: str = "flow"
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Each keyframe's paint, coverage and sigma carried into the frame ('flow': splatted along
    the flow; 'stmap': looked up through the STMap), combined by blend_keyframes. Returns its
    (edit (4, H, W), keyframe (1, H, W), share (1, H, W))."""
    edits, coverage, log_sigmas = [], [], []
    for view in views:
        if mode == "stmap":
            shown = view.stmap_alpha
            edits.append(warp_stmap(view.paint, view.source_xy, shown))
            log_sigmas.append(warp_stmap(view.log_sigma, view.source_xy, torch.ones_like(shown)))
        else:
            seen = occlusion_alpha(view.occlusion, view.threshold, softness)
            # The last channel is 1 on the reference grid and 0 on the transparent ring
            # carry_forward puts around it: the share of what lands that is real content.
            values = torch.cat([view.paint, view.log_sigma, torch.ones_like(view.log_sigma)])
            mean, shown = carry_forward(values, view.flow, seen)
            edits.append(mean[:4] * shown)
            real = mean[5:6]
            log_sigmas.append(mean[4:5] / real.clamp_min(_SHOWS))
            shown = shown * real
        coverage.append(shown)
    log_weights = keyframe_weights(torch.stack(coverage), torch.stack(log_sigmas), rule.exponent)
    return blend_keyframes(torch.stack(edits), log_weights, numbers, rule.reach)


class _SmoothedFrames:
    """One keyframe's flow frames read in ascending order, each once, with log(sigma + s_0)
    averaged over the frames t - h .. t + h of the shot (at most 2h + 1 frames held)."""

    def __init__(self, flows: FlowsFolder, smoothing: int, device: torch.device):
        self.flows = flows
        self.smoothing = smoothing
        self.device = device
        self._frames: dict[int, tuple[FlowFrame, torch.Tensor]] = {}

    def __call__(self, number: int) -> tuple[FlowFrame, torch.Tensor]:
        """(the frame, (1, H, W) smoothed log(sigma + s_0) on the keyframe's grid)."""
        numbers = self.flows.frame_numbers
        window = smoothing_window(number, numbers[0], numbers[-1], self.smoothing)
        for n in list(self._frames):
            if n < window[0]:
                del self._frames[n]
        for n in window:
            if n not in self._frames:
                frame = self.flows.read(n)
                self._frames[n] = (frame, log_sigma(frame.result.sigma.to(self.device)))
        mean = torch.stack([self._frames[n][1] for n in window]).mean(dim=0)
        return self._frames[number][0], mean


def parse_paint_items(items: list[str]) -> dict[int, Path] | Path:
    """--paint values: one plain PATH, or K=PATH for each keyframe K (each once)."""
    keyed: dict[int, Path] = {}
    for item in items:
        key, sep, path = item.partition("=")
        if not sep or not key.strip().isdigit():
            if len(items) == 1:
                return Path(item)
            raise UsageError(f"--paint '{item}' does not say its keyframe; with several paints write each as K=PATH, e.g. --paint 0=front.png.")
        if int(key) in keyed:
            raise UsageError(f"--paint names keyframe {int(key)} twice; give one paint per keyframe.")
        keyed[int(key)] = Path(path)
    return keyed


def warp_keyframes(
    flows: KeyframeFlows,
    paints: dict[int, Path | str | Paint],
    out_dir: Path | str,
    plate: Path | str | None = None,
    preview: Path | str | None = None,
    options: WarpOptions | None = None,
    rule: BlendRule | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> WarpSummary:
    """Warp the paints drawn on several keyframes (keyframe frame number -> paint) to every
    frame and write OUT/keyframes.<frame>.<ext> (premultiplied RGBA plus `keyframe.Y`, the
    frame number of the keyframe that gave each pixel or -1, and `keyframe.weight`, its share;
    with --format png those two in OUT/keyframes_layers.<frame>.exr), with `plate` also the
    composites, with `preview` the movie, as warp_shot does. Keyframes without a paint take no
    part. UsageError for a keyframe that was not tracked, before anything is written.
    """
    options = checked_options(options)
    rule = rule or BlendRule()
    if not rule.seam_ratio > 1.0 or rule.smoothing < 0 or rule.reach < 0:
        raise UsageError(f"--seam {rule.seam_ratio} must be above 1, --smoothing {rule.smoothing} and --reach {rule.reach} 0 or more.")
    untracked = [k for k in paints if k not in flows.folders]
    if untracked:
        raise UsageError(
            f"--paint {untracked[0]}=... names a keyframe that was not tracked in {flows.folder} (its references are "
            f"{', '.join(map(str, flows.folders))}); paint on one of those frames or track from frame {untracked[0]} too."
        )
    if not paints:
        raise UsageError(f"no --paint given; paint on one of the keyframes of {flows.folder}: {', '.join(map(str, flows.folders))}.")
    device = resolve_device(options.device)
    numbers = sorted(paints)
    for k in numbers:
        needed = ("flow", "occlusion", "variance") if options.mode == "flow" else ("variance", "stmap")
        flows.folders[k].require(needed, f"a warp over several keyframes in {options.mode} mode")
    layers = {k: paint_for(paints[k], options, flows.folders[k]) for k in numbers}
    rgba = {k: torch.from_numpy(linear_rgba(layers[k], options.colorspace)).to(device) for k in numbers}
    thresholds = {k: warp_threshold(flows.folders[k].occlusion_threshold, options) for k in numbers}
    readers = {k: _SmoothedFrames(flows.folders[k], rule.smoothing, device) for k in numbers}

    def carry(number: int) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        views = []
        for k in numbers:
            frame, smoothed = readers[k](number)
            stmap = options.mode == "stmap"
            views.append(
                KeyframeView(
                    rgba[k],
                    frame.result.flow.to(device),
                    frame.result.occlusion.to(device),
                    smoothed,
                    thresholds[k],
                    stmap_to_pixels(frame.stmap.to(device)) if stmap else None,
                    frame.stmap_alpha.to(device) if stmap else None,
                )
            )
        edit, keyframe, share = blend_views(views, numbers, rule, options.softness, options.mode)
        return edit, {"keyframe.Y": keyframe, "keyframe.weight": share}

    return write_shot(flows.outputs(), carry, [layers[k] for k in numbers], "keyframes", out_dir, plate, preview, options, progress, layers=True)
