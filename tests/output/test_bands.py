"""Full-size passes made band by band (output.resample.row_bands) give the same bits as one
pass over the whole plane: the bands only bound the size of the temporaries."""
from __future__ import annotations

import pytest
import torch

from mft_propagate.output import exr, resample
from mft_propagate.output.frame import FlowFrame, FrameInfo
from mft_propagate.output.resample import row_bands
from mft_propagate.types import PairFlow


def test_bands_cover_every_row_once_within_the_byte_budget() -> None:
    for height, width in ((1, 1), (7, 3), (2160, 3840), (1080, 1920), (5, 100_000)):
        bands = list(row_bands(height, width))
        rows = [y for band in bands for y in range(height)[band]]
        assert rows == list(range(height))
        # One row may exceed the budget on its own; several rows never do.
        assert all(band.stop - band.start == 1 or 4 * width * (band.stop - band.start) <= resample.BAND_BYTES for band in bands)


def _result(height: int, width: int) -> PairFlow:
    """A tracked result whose flow throws some pixels off every edge of the frame."""
    generator = torch.Generator().manual_seed(3)
    flow = torch.randn(2, height, width, generator=generator) * 6.0
    occlusion = torch.rand(1, height, width, generator=generator)
    sigma = torch.rand(1, height, width, generator=generator) * 300.0  # some past HALF's range squared
    return PairFlow(flow, occlusion, sigma)


def _channels(result: PairFlow, size: tuple[int, int]) -> dict:
    info = FrameInfo(frame=1, reference_frame=0, backend="classical", source="shot", occlusion_threshold=0.5)
    return {name: channel.copy() for name, channel in exr._channels(FlowFrame.from_result(result, info, size)).items()}


@pytest.mark.parametrize("size", [(37, 53), (96, 128)])
def test_results_brought_to_the_output_size_are_the_same_in_one_band_or_many(monkeypatch, size) -> None:
    result = _result(24, 32)
    whole = _channels(result, size)  # small planes: one band
    monkeypatch.setattr(resample, "BAND_BYTES", 4 * size[1] * 3)  # three rows a band
    banded = _channels(result, size)
    assert whole.keys() == banded.keys()
    for name in whole:
        assert whole[name].dtype == banded[name].dtype
        assert whole[name].tobytes() == banded[name].tobytes(), name
    # The test means something: pixels leave the frame (occlusion 1) and the STMap's alpha is held at 0 somewhere.
    assert (whole["occlusion.Y"] == 1).any() and (whole["stmap.A"] == 0).any()
