"""The pack follows ComfyUI's classic node contract and loads as a custom node folder."""
from __future__ import annotations

import importlib.util
import sys

import pytest
from comfy_harness import REPOSITORY

NODES = ["MFTLoadFrames", "MFTFramesToImages", "MFTTrack", "MFTWriteFlows", "MFTReadFlows", "MFTOcclusionMask", "MFTWarp", "MFTWarpToVideo", "MFTTrackKeyframes", "MFTWarpKeyframes"]


def test_loads_like_a_custom_node_without_comfyui(pack):
    assert "comfy" not in sys.modules
    assert set(pack.NODE_CLASS_MAPPINGS) == set(pack.NODE_DISPLAY_NAME_MAPPINGS)
    assert set(pack.NODE_CLASS_MAPPINGS) == set(NODES)
    assert not hasattr(pack, "WEB_DIRECTORY")


def _check_input(name, entry):
    assert isinstance(entry, tuple) and 1 <= len(entry) <= 2, name
    kind = entry[0]
    options = entry[1] if len(entry) == 2 else {}
    assert isinstance(options, dict)
    assert isinstance(options.get("tooltip"), str) and options["tooltip"], f"{name} has no tooltip"
    if isinstance(kind, list):  # a combo: the default must be one of the choices
        assert kind and all(isinstance(c, str) for c in kind)
        assert options.get("default", kind[0]) in kind
        return
    assert isinstance(kind, str) and kind
    if kind in ("INT", "FLOAT"):
        assert options["min"] <= options["default"] <= options["max"], name
    if kind in ("STRING", "BOOLEAN"):
        assert "default" in options


@pytest.mark.parametrize("class_name", NODES)
def test_node_class_contract(pack, class_name):
    cls = pack.NODE_CLASS_MAPPINGS[class_name]
    assert isinstance(cls.__dict__["INPUT_TYPES"], classmethod)
    spec = cls.INPUT_TYPES()
    assert set(spec) <= {"required", "optional", "hidden"} and "required" in spec
    for section in ("required", "optional"):
        for name, entry in spec.get(section, {}).items():
            _check_input(f"{class_name}.{name}", entry)
    assert isinstance(cls.RETURN_TYPES, tuple) and all(isinstance(t, str) for t in cls.RETURN_TYPES)
    assert len(getattr(cls, "RETURN_NAMES", cls.RETURN_TYPES)) == len(cls.RETURN_TYPES)
    assert callable(getattr(cls(), cls.FUNCTION))
    assert cls.CATEGORY == "MFT propagate"  # as the README names it
    if hasattr(cls, "OUTPUT_TOOLTIPS"):
        assert len(cls.OUTPUT_TOOLTIPS) == len(cls.RETURN_TYPES)


def test_custom_types_connect_producers_and_consumers(pack):
    """MFT_SOURCE from the loader and MFT_FLOWS from the track and read nodes are what the
    nodes after them take; no node outputs a whole-shot tensor it was not asked for."""
    mappings = pack.NODE_CLASS_MAPPINGS

    def takes(name, section, argument):
        return mappings[name].INPUT_TYPES()[section][argument][0]

    assert mappings["MFTLoadFrames"].RETURN_TYPES[0] == "MFT_SOURCE"
    assert takes("MFTTrack", "optional", "source") == takes("MFTWarpToVideo", "optional", "plate") == "MFT_SOURCE"
    assert takes("MFTFramesToImages", "required", "source") == "MFT_SOURCE"
    for producer in ("MFTTrack", "MFTReadFlows"):
        assert mappings[producer].RETURN_TYPES == ("MFT_FLOWS",)
    for consumer in ("MFTWriteFlows", "MFTWarp", "MFTWarpToVideo", "MFTOcclusionMask"):
        assert takes(consumer, "required", "flows") == "MFT_FLOWS"
    assert mappings["MFTWriteFlows"].OUTPUT_NODE is True and mappings["MFTWarpToVideo"].OUTPUT_NODE is True


def test_the_mask_input_follows_loadimage_by_default(pack):
    spec = pack.NODE_CLASS_MAPPINGS["MFTWarp"].INPUT_TYPES()["optional"]["mask_is"]
    assert spec[1]["default"] == "1 - alpha (LoadImage)" and "LoadImage" in spec[1]["tooltip"]


def test_root_package_is_lazy_for_other_importers():
    """pytest imports a root __init__.py while collecting; that must import no node code."""
    spec = importlib.util.spec_from_file_location("mft_root_probe", REPOSITORY / "__init__.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert getattr(module, "setup_module", None) is None and getattr(module, "setUpModule", None) is None
    assert not [name for name in sys.modules if name.startswith("mft_root_probe.")]
    with pytest.raises(AttributeError):
        module.WEB_DIRECTORY
