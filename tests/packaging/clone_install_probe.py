"""Run inside a fresh virtual environment that has only torch and requirements.txt installed:
loads the cloned node pack the way ComfyUI loads a custom_nodes/ folder and runs
load -> track -> write on a small clip. Prints one JSON line of what it found.

    python clone_install_probe.py CUSTOM_NODE_FOLDER WORK_FOLDER
"""
from __future__ import annotations

import importlib.util
import json
import sys
import tempfile
from pathlib import Path


def main(node_folder: Path, work: Path) -> None:
    found_before = importlib.util.find_spec("mft_propagate") is not None
    tempfile.tempdir = str(work)  # MFT Track's scratch EXRs (outside ComfyUI: the system's temp folder) stay in the test's folder
    sys.path.insert(0, str(node_folder / "tests" / "nodes"))  # the harness that loads a custom node as ComfyUI does
    import cv2
    from comfy_harness import load_custom_node, run_node, textured_clip

    pack = load_custom_node(node_folder)
    import mft_propagate

    clip = work / "clip"
    clip.mkdir()
    for i, frame in enumerate(textured_clip()):
        cv2.imwrite(str(clip / f"clip.{i:04d}.png"), frame[..., ::-1])
    source, *_ = run_node(pack, "MFTLoadFrames", path=str(clip / "clip.%04d.png"))
    (flows,) = run_node(pack, "MFTTrack", source=source, reference=0, device="cpu")
    (folder,) = run_node(pack, "MFTWriteFlows", flows=flows, folder=str(work / "flows"), name="clip")
    print(json.dumps({
        "installed_before": found_before,
        "library": mft_propagate.__file__,
        "nodes": sorted(pack.NODE_CLASS_MAPPINGS),
        "written": sorted(p.name for p in Path(folder).glob("*.exr")),
    }))


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
