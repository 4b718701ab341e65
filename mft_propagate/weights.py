"""Published checkpoint files: where they are expected, where they are published, how to fetch.

The networks never read paths or environment variables; builders call `locate()` and hand
the loaded state dict to the model.
"""
from __future__ import annotations

import hashlib
import http.client
import json
import os
import ssl
import urllib.error
import urllib.request
import warnings
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import UsageError
from .output.atomic import atomic_write

if TYPE_CHECKING:
    import torch


@dataclass(frozen=True)
class WeightFile:
    """One published checkpoint file.

    sha256: the published digest when the authors publish one, else None (then a download is
    verified by loading it and checking its tensor layout against the backend's schema).
    schema: 'package:file' of the shipped layout list ({"tensors": {name: {"shape", "dtype"}}}),
    or None where no schema ships with the package.
    """

    name: str
    backend: str
    url: str
    sha256: str | None = None
    schema: str | None = None


WEIGHT_FILES: dict[str, WeightFile] = {
    f.name: f
    for f in (
        # Committed to the official MFT repository (serycjon/MFT, checkpoints/); no digest is published.
        WeightFile(
            "raft-things-sintel-kubric-splitted-occlusion-uncertainty-non-occluded-base-sintel.pth",
            "raft",
            "https://github.com/serycjon/MFT/raw/master/checkpoints/"
            "raft-things-sintel-kubric-splitted-occlusion-uncertainty-non-occluded-base-sintel.pth",
            schema="mft_propagate.estimators.raft:schema.json",
        ),
        WeightFile(
            "roma_outdoor.pth",
            "roma",
            "https://github.com/Parskatt/storage/releases/download/roma/roma_outdoor.pth",
            schema="mft_propagate.estimators.roma:roma_outdoor_schema.json",
        ),
        WeightFile(
            "dinov2_vitl14_pretrain.pth",
            "roma",
            "https://dl.fbaipublicfiles.com/dinov2/dinov2_vitl14/dinov2_vitl14_pretrain.pth",
            schema="mft_propagate.estimators.roma:dinov2_vitl14_schema.json",
        ),
        WeightFile(
            "DKMv3_outdoor.pth",
            "dkm",
            "https://github.com/Parskatt/storage/releases/download/dkmv3/DKMv3_outdoor.pth",
            schema="mft_propagate.estimators.dkm:schema.json",
        ),
    )
}


def search_dirs(weights_dir: Path | str | None = None) -> list[Path]:
    """The lookup order: --weights DIR, then $MFT_PROPAGATE_WEIGHTS, then ~/.cache/mft_propagate."""
    dirs = []
    if weights_dir is not None:
        dirs.append(Path(weights_dir).expanduser())
    env = os.environ.get("MFT_PROPAGATE_WEIGHTS")
    if env:
        dirs.append(Path(env).expanduser())
    dirs.append(Path.home() / ".cache" / "mft_propagate")
    return dirs


def locate(name: str, weights_dir: Path | str | None = None) -> Path:
    """The path of a published weights file, or UsageError naming it and where it is published."""
    spec = WEIGHT_FILES[name]
    dirs = search_dirs(weights_dir)
    for d in dirs:
        if (d / name).is_file():
            return d / name
    looked = ", ".join(str(d) for d in dirs)
    raise UsageError(
        f"the {spec.backend} backend needs the weights file {name} (published at {spec.url}); "
        f"it is not in {looked}: run `mft-propagate weights download {name}` or put it in one of those folders."
    )


def schema_of(name: str) -> dict[str, Any] | None:
    """The shipped layout of a published file ({"tensors": {name: {"shape", "dtype"}}}), or None."""
    spec = WEIGHT_FILES[name]
    if spec.schema is None:
        return None
    package, file = spec.schema.split(":")
    return json.loads(resources.files(package).joinpath(file).read_text())


def read_state_dict(path: Path) -> dict[str, "torch.Tensor"]:
    """name -> tensor of a checkpoint file, on the CPU, without running pickled code.

    Raises UsageError naming the file when it is missing or is not a state dict."""
    import torch

    if not path.is_file():
        raise UsageError(f"the weights file {path} does not exist; check the path.")
    try:
        with warnings.catch_warnings():
            # torch warns about pickle protocols before failing on a file that is no checkpoint;
            # the failure is reported in one sentence below.
            warnings.simplefilter("ignore")
            loaded = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # any failure to unpickle means the same thing here: not a checkpoint
        raise UsageError(f"{path} cannot be read as a PyTorch checkpoint ({type(exc).__name__}); download it again.") from None
    if not isinstance(loaded, dict) or not all(isinstance(v, torch.Tensor) for v in loaded.values()):
        raise UsageError(f"{path} is not a state dict of tensors; download the published file again.")
    return loaded


def layout_problems(state_dict: dict[str, "torch.Tensor"], tensors: dict[str, dict[str, Any]]) -> list[str]:
    """How a state dict differs from a schema's tensor list (names, shapes, dtypes); empty when
    it matches. Each entry is a short phrase, e.g. 'fnet.conv1.weight has shape [64, 3, 3, 3], not [64, 3, 7, 7]'."""
    problems = [f"{name} is missing" for name in tensors if name not in state_dict]
    problems += [f"{name} is not in the published layout" for name in state_dict if name not in tensors]
    for name, spec in tensors.items():
        tensor = state_dict.get(name)
        if tensor is None:
            continue
        if list(tensor.shape) != list(spec["shape"]):
            problems.append(f"{name} has shape {list(tensor.shape)}, not {list(spec['shape'])}")
        elif str(tensor.dtype).removeprefix("torch.") != spec["dtype"]:
            problems.append(f"{name} is {str(tensor.dtype).removeprefix('torch.')}, not {spec['dtype']}")
    return problems


def _verify(name: str, partial: Path, digest: str) -> None:
    """UsageError unless the fetched file is the published one: its sha256 where one is
    published, else its tensor layout against the shipped schema."""
    spec = WEIGHT_FILES[name]
    if spec.sha256 is not None:
        if digest != spec.sha256:
            raise UsageError(f"the download of {name} is corrupt (sha256 {digest} is not {spec.sha256}); nothing was kept.")
        return
    schema = schema_of(name)
    if schema is None:
        return
    try:
        state_dict = read_state_dict(partial)
    except UsageError:
        raise UsageError(f"the download of {name} from {spec.url} is not a PyTorch checkpoint; nothing was kept.") from None
    problems = layout_problems(state_dict, schema["tensors"])
    if problems:
        raise UsageError(f"the download of {name} does not have the published layout ({problems[0]}); nothing was kept.")


def weights_path(name: str, weights_dir: Path | str | None = None, explicit: Path | str | None = None) -> Path:
    """`explicit` when given (a backend option naming a file), else the lookup's `locate(name)`."""
    return Path(explicit).expanduser() if explicit else locate(name, weights_dir)


def download(name: str, weights_dir: Path | str | None = None, timeout: float = 30.0) -> Path:
    """Fetch a published file into the first lookup folder, verify it, then move it into place.

    The bytes go to a temporary file beside the target (output.atomic), removed on any failure
    (also on Ctrl-C), so a file of the published name is always complete. Raises UsageError
    (one sentence) when the name is unknown, the folder is not one, the network is
    unreachable, the file is not the published one or the folder cannot be written.
    """
    if name not in WEIGHT_FILES:
        raise UsageError(f"unknown weights file '{name}'; `mft-propagate weights list` shows the known ones.")
    spec = WEIGHT_FILES[name]
    target_dir = search_dirs(weights_dir)[0]
    if target_dir.exists() and not target_dir.is_dir():
        raise UsageError(f"{target_dir} is a file, not a folder; give --weights a folder to download {name} into.")

    def fetch(partial: Path) -> None:
        try:
            digest = hashlib.sha256()
            with urllib.request.urlopen(spec.url, timeout=timeout) as response, open(partial, "wb") as out:
                size = 0
                while chunk := response.read(1 << 20):
                    digest.update(chunk)
                    out.write(chunk)
                    size += len(chunk)
                promised = response.headers.get("Content-Length")
        except (urllib.error.URLError, http.client.HTTPException, ssl.SSLError, TimeoutError, ConnectionError) as exc:
            reason = getattr(exc, "reason", None) or exc
            raise UsageError(f"could not download {name} from {spec.url} ({reason}); nothing was written.") from None
        if promised is not None and size != int(promised):
            raise UsageError(f"could not download {name} from {spec.url} (the connection ended after {size} of {promised} bytes); nothing was written.")
        _verify(name, partial, digest.hexdigest())

    return atomic_write(target_dir / name, fetch)
