"""The shipped Nuke script lines every Read up with the flows' frame numbers and declares the
custom layers as Nuke writes them."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "examples" / "nuke_stmap.nk"


def _nodes(text: str, kind: str) -> list[dict[str, str]]:
    """The knobs (name -> raw value) of each top-level `kind { ... }` node."""
    nodes = []
    for body in re.findall(r"^" + kind + r" \{\n(.*?)^\}", text, flags=re.M | re.S):
        knobs = {}
        for line in body.splitlines():
            name, _, value = line.strip().partition(" ")
            knobs[name] = value
        nodes.append(knobs)
    return nodes


@pytest.fixture(scope="module")
def script() -> str:
    return SCRIPT.read_text()


def test_every_read_shows_flows_frame_n_at_script_frame_n(script):
    (root,) = _nodes(script, "Root")
    first, last = int(root["first_frame"]), int(root["last_frame"])
    reads = {knobs["name"]: knobs for knobs in _nodes(script, "Read")}
    assert set(reads) == {"Flows", "Paint", "Plate"}
    # the flows are files numbered like the source: video frames from 0
    flows = reads["Flows"]
    assert "####" in flows["file"] and (int(flows["first"]), int(flows["last"])) == (first, last) == (0, 149)
    assert "frame_mode" not in flows
    # a movie Read numbers its frames from 1 in Nuke: started at frame 0 to meet the flows
    plate = reads["Plate"]
    assert plate["file"].endswith((".mp4", ".mov"))
    assert int(plate["first"]) == 1 and int(plate["last"]) - int(plate["first"]) == last - first
    assert plate["frame_mode"] == '"start at"' and int(plate["frame"]) == first
    # the paint is one still image: no frame range to align
    assert "#" not in reads["Paint"]["file"] and "first" not in reads["Paint"]


def test_custom_layers_are_declared(script):
    assert "add_layer {stmap stmap.red stmap.green stmap.alpha}" in script
    assert "add_layer {flow flow.u flow.v}" in script
    assert script.index("add_layer {stmap") < script.index("Read {")
    (stmap,) = _nodes(script, "STMap")
    assert stmap["uv"] == "stmap"
    assert script.count("{") == script.count("}")
