"""--layers: a run writes only the layers it is asked for, says so in the header, and what
reads the files knows what it lacks."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import OpenImageIO as oiio
import pytest
import torch

from mft_propagate.composite.flows import FlowsFolder
from mft_propagate.errors import UsageError
from mft_propagate.output.exr import LAYERS, frame_path, layer_names, read_frame, write_frame
from mft_propagate.output.frame import FlowFrame


def _channels(path: Path) -> list[str]:
    image = oiio.ImageInput.open(str(path))
    try:
        return list(image.spec().channelnames)
    finally:
        image.close()


def test_layer_lists_are_checked_and_ordered() -> None:
    assert layer_names(None) == tuple(LAYERS)
    assert layer_names("stmap, flow") == ("flow", "stmap")
    for bad in ("", "flow,motion"):
        with pytest.raises(UsageError, match="--layers"):
            layer_names(bad)


@pytest.mark.parametrize(
    "layers, channels",
    [
        ("stmap", ["stmap.R", "stmap.G", "stmap.A"]),
        ("flow,occlusion", ["flow.u", "flow.v", "occlusion.Y"]),
    ],
)
def test_only_the_chosen_layers_are_written_and_read_back(tmp_path: Path, flow_frame: FlowFrame, layers: str, channels: list[str]) -> None:
    info = replace(flow_frame.info, layers=layers)
    frame = FlowFrame.from_result(flow_frame.result, info)
    path = write_frame(tmp_path / "shot.0007.exr", frame)
    assert sorted(_channels(path)) == sorted(channels)
    back = read_frame(path)
    assert back.info.layers == layers and (back.height, back.width) == (flow_frame.height, flow_frame.width)
    if layers == "stmap":
        assert back.result is None
        assert torch.equal(back.stmap, flow_frame.stmap)
    else:
        assert back.stmap is None and back.stmap_alpha is None
        assert torch.equal(back.result.flow, flow_frame.result.flow)
        # No variance layer: the precision is unknown, not zero.
        assert torch.isinf(back.result.sigma).all()


def test_a_file_missing_a_layer_its_header_lists_is_refused(tmp_path: Path, flow_frame: FlowFrame) -> None:
    # Written with the STMap only, but its header claims every layer: a damaged or foreign file.
    frame = FlowFrame.from_result(flow_frame.result, replace(flow_frame.info, layers="stmap"))
    path = write_frame(tmp_path / "shot.0007.exr", frame)
    image = oiio.ImageBuf(str(path))
    image.specmod().attribute("mftPropagate/layers", "flow,occlusion,variance,stmap")
    lying = tmp_path / "lying.exr"
    assert image.write(str(lying))
    with pytest.raises(UsageError, match="lacks the channel"):
        read_frame(lying)


def test_zstd_round_trips_bit_for_bit(tmp_path: Path, flow_frame: FlowFrame) -> None:
    back = read_frame(write_frame(tmp_path / "f.exr", flow_frame, compression="zstd"))
    assert torch.equal(back.result.flow, flow_frame.result.flow)
    assert torch.equal(back.stmap, flow_frame.stmap)


def test_a_warp_names_the_layers_the_folder_lacks(tmp_path: Path, flow_frame: FlowFrame) -> None:
    for number in (3, 4):
        info = replace(flow_frame.info, frame=number, reference_frame=3, layers="stmap")
        write_frame(frame_path(tmp_path, "shot", number), FlowFrame.from_result(flow_frame.result, info))
    folder = FlowsFolder.open(tmp_path)
    assert folder.layers == ("stmap",)
    folder.require(("stmap",), "warp --mode stmap")
    with pytest.raises(UsageError, match=r"--layers stmap; warp --mode flow needs flow, occlusion too, so track again with --layers flow,occlusion,stmap"):
        folder.require(("flow", "occlusion"), "warp --mode flow")
