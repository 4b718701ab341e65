"""The pipeline's own pieces: scaling results back to the source grid, the pair prefetcher."""
import numpy as np
import pytest
import torch

from mft_propagate.output.resample import to_source_resolution
from mft_propagate.pipeline.prefetch import PairPrefetcher
from mft_propagate.tracking.mft import MFT, schedule
from mft_propagate.types import PairFlow


def test_translation_survives_rescaling():
    # A translation by (3, -2) estimated at half resolution is (6, -4) at full resolution.
    h, w = 20, 30
    flow = torch.zeros(2, h, w)
    flow[0], flow[1] = 3.0, -2.0
    small = PairFlow(flow, torch.zeros(1, h, w), torch.full((1, h, w), 0.5))
    full = to_source_resolution(small, 40, 60)
    assert full.flow.shape == (2, 40, 60)
    interior = (slice(None), slice(5, 35), slice(5, 50))
    assert torch.allclose(full.flow[interior][0], torch.tensor(6.0)) and torch.allclose(full.flow[interior][1], torch.tensor(-4.0))
    assert torch.allclose(full.sigma[0, 5:35, 5:50], torch.tensor(1.0))
    # Pixels carried out of the frame (the top rows moved up by 4) are occluded.
    assert (full.occlusion[0, :4] == 1).all() and (full.occlusion[0, 5:35, :50] == 0).all()


def test_pixel_centres_map_exactly_under_a_zoom():
    # A field that is the identity position map's displacement under 2x zoom about the origin
    # at low resolution: x_target = 2 * x. Rescaling must keep x_src + flow consistent with the
    # pixel-centre convention x_src = (x_est + 0.5) / s - 0.5.
    h, w = 16, 16
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    small = PairFlow(torch.stack([xs * 0.1, ys * 0.1]), torch.zeros(1, h, w), torch.zeros(1, h, w))
    full = to_source_resolution(small, 32, 32)
    ys2, xs2 = torch.meshgrid(torch.arange(32, dtype=torch.float32), torch.arange(32, dtype=torch.float32), indexing="ij")
    x_est = (xs2 + 0.5) / 2 - 0.5
    expected = 0.1 * x_est * 2  # f_est(x_est) / s
    assert torch.allclose(full.flow[0, :, 1:-1], expected[:, 1:-1], atol=1e-5)


class _Counting:
    """A deterministic estimator: flow = target index - source index, everywhere."""

    def __init__(self):
        self.calls = []

    def __call__(self, source, target):
        self.calls.append((int(source[0, 0, 0]), int(target[0, 0, 0])))
        h, w = source.shape[:2]
        d = float(target[0, 0, 0]) - float(source[0, 0, 0])
        return PairFlow(torch.full((2, h, w), d * 0.01), torch.zeros(1, h, w), torch.full((1, h, w), abs(d)))


@pytest.mark.parametrize("threaded", [True, False])
def test_prefetcher_feeds_mft_the_same_results(threaded):
    frames = [np.full((8, 10, 3), i, np.uint8) for i in range(12)]
    direct = list(MFT(_Counting(), occlusion_threshold=0.5).track(frames, reference=4))
    inner = _Counting()
    tracker = MFT(inner, occlusion_threshold=0.5)
    tracker.estimator = PairPrefetcher(inner, frames, schedule(len(frames), 4, tracker.deltas), threaded=threaded)
    fed = list(tracker.track(frames, reference=4))
    tracker.estimator.close()
    assert [i for i, _ in fed] == [i for i, _ in direct]
    for (_, a), (_, b) in zip(direct, fed):
        assert torch.equal(a.flow, b.flow) and torch.equal(a.sigma, b.sigma)
    # Each planned pair was estimated exactly once.
    planned = [(left, t) for t, lefts in schedule(len(frames), 4, tracker.deltas)[1:] for left in lefts]
    assert sorted(inner.calls) == sorted(planned)


@pytest.mark.parametrize("threaded", [True, False])
def test_the_prefetcher_serves_a_plain_callable_estimator(threaded):
    # _Counting has no pairs(): the tracker must still take its pairs from the prefetcher, so a
    # prefetcher that cannot serve them stops the run.
    class Refusing(PairPrefetcher):
        def pairs(self, sources, target):
            raise RuntimeError("served by the prefetcher")

    frames = [np.full((8, 10, 3), i, np.uint8) for i in range(6)]
    tracker = MFT(_Counting(), occlusion_threshold=0.5)
    tracker.estimator = Refusing(_Counting(), frames, schedule(len(frames), 0, tracker.deltas), threaded=threaded)
    with pytest.raises(RuntimeError, match="served by the prefetcher"):
        list(tracker.track(frames, reference=0))
    tracker.estimator.close()


def test_prefetcher_hands_refine_through_only_when_the_estimator_has_it():
    class Refining(_Counting):
        def refine(self, reference, target, result):
            return result

    frames = [np.zeros((4, 4, 3), np.uint8)] * 3
    plan = schedule(3, 0, (1,))
    inner = Refining()
    assert PairPrefetcher(inner, frames, plan, threaded=False).refine == inner.refine
    assert not hasattr(PairPrefetcher(_Counting(), frames, plan, threaded=False), "refine")


def test_prefetcher_passes_estimator_errors_to_the_tracker():
    class Broken:
        def __call__(self, source, target):
            raise ValueError("boom")

    frames = [np.zeros((4, 4, 3), np.uint8)] * 3
    tracker = MFT(Broken())
    tracker.estimator = PairPrefetcher(Broken(), frames, schedule(3, 0, tracker.deltas))
    with pytest.raises(ValueError, match="boom"):
        list(tracker.track(frames, reference=0))
    tracker.estimator.close()


def test_quality_presets_come_first_and_user_settings_override_them():
    from pathlib import Path

    from mft_propagate.pipeline import TrackConfig

    draft = TrackConfig(source=Path("x.mp4"), reference=0, out_dir=Path("o"), quality="draft").tracker_spec()
    assert draft.member_options("classical").extra == {"finest_scale": 1}
    assert draft.member_options("raft").extra == {"iterations": 6}
    mine = TrackConfig(
        source=Path("x.mp4"), reference=0, out_dir=Path("o"), quality="draft", backend_options={"classical.finest_scale": 2}
    ).tracker_spec()
    assert mine.member_options("classical").extra == {"finest_scale": 2}


def test_a_setting_for_a_backend_that_does_not_exist_is_refused():
    from pathlib import Path

    from mft_propagate.errors import UsageError
    from mft_propagate.pipeline import TrackConfig

    config = TrackConfig(source=Path("x.mp4"), reference=0, out_dir=Path("o"), backend_options={"clasical.finest_scale": 0})
    with pytest.raises(UsageError, match="clasical"):
        config.tracker_spec().member_options("classical")


def test_the_builder_gives_each_quality_its_deltas_and_keeps_other_strategies_as_named():
    import math

    from mft_propagate.estimators.registry import EstimatorOptions
    from mft_propagate.tracking.build import TrackerSpec, build_tracker
    from mft_propagate.tracking.mft import STRATEGIES

    cpu = EstimatorOptions(device="cpu")
    standard = build_tracker(TrackerSpec(options=cpu))
    assert standard.deltas == (math.inf, 1, 4, 16) and standard.refine and standard.fallback == "lowest-sigma"
    assert standard.padding == "border"
    assert build_tracker(TrackerSpec(backend="raft", options=cpu), make_estimator=lambda name, options: None).padding == "zeros"
    assert build_tracker(TrackerSpec(quality="best", options=cpu)).deltas == STRATEGIES["mft"]
    chain = build_tracker(TrackerSpec(strategy="chain", options=cpu))
    assert chain.deltas == STRATEGIES["chain"] and not chain.refine
    wide = build_tracker(TrackerSpec(backend="classical-wide", options=cpu))
    assert wide.deltas == STRATEGIES["mft"] and wide.fallback == "first" and wide.padding == "border"


def test_the_tracker_works_on_the_backends_working_grid():
    from pathlib import Path

    from mft_propagate.pipeline import TrackConfig

    def side(**kwargs) -> int | None:
        return TrackConfig(source=Path("x.mp4"), reference=0, out_dir=Path("o"), **kwargs).tracker_spec().working_side()

    assert side() == 640 and side(quality="best") == 1280 and side(scale=0.5) == 320
    # An ensemble tracks on its larger member's grid; a backend without a cap on the frames' own.
    assert side(backend="ensemble", ensemble="classical+classical-wide") == 960
    assert side(backend="raft") is None


def test_a_shot_tracked_on_a_smaller_grid_is_written_at_the_source_size(tmp_path):
    # A texture panned by (3, 2) source pixels a frame, tracked on a grid of half the size
    # (max_side 64 for 128x96 frames): the EXRs describe the source grid, flows in source
    # pixels, and the STMap points each frame pixel back by the same amount.
    import cv2

    from mft_propagate.output.exr import read_frame
    from mft_propagate.output.stmap import stmap_to_pixels
    from mft_propagate.pipeline import TrackConfig, run_track

    rng = np.random.default_rng(5)
    texture = cv2.GaussianBlur(rng.integers(0, 255, (200, 240, 3), dtype=np.uint8), (0, 0), 1.5)
    plates = tmp_path / "plates"
    plates.mkdir()
    for k in range(4):
        cv2.imwrite(str(plates / f"pan.{k:04d}.png"), texture[40 - 2 * k : 136 - 2 * k, 50 - 3 * k : 178 - 3 * k][..., ::-1])
    config = TrackConfig(
        source=plates / "pan.%04d.png", reference=0, out_dir=tmp_path / "flows", backend_options={"max_side": 64}, device="cpu"
    )
    run_track(config)
    frame = read_frame(tmp_path / "flows" / "pan.0003.exr")
    assert (frame.height, frame.width) == (96, 128)
    inner = (slice(16, 80), slice(16, 100))
    assert torch.allclose(frame.result.flow[0][inner].median(), torch.tensor(9.0), atol=0.2)
    assert torch.allclose(frame.result.flow[1][inner].median(), torch.tensor(6.0), atol=0.2)
    back = stmap_to_pixels(frame.stmap)
    ys, xs = torch.meshgrid(torch.arange(96.0), torch.arange(128.0), indexing="ij")
    shown = (slice(30, 90), slice(30, 120))
    assert (back[0] - (xs - 9.0))[shown].abs().median() < 0.2 and (back[1] - (ys - 6.0))[shown].abs().median() < 0.2
