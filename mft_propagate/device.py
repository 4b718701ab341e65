"""Device and precision choice from user options."""
from __future__ import annotations

import torch

from .errors import UsageError

PRECISIONS = {"fp32": torch.float32, "fp16": torch.float16, "bf16": torch.bfloat16}


def resolve_device(name: str) -> torch.device:
    """'auto' takes a CUDA GPU when there is one, else the CPU; 'cuda' ('cuda:N') or 'mps' without
    that GPU is an error."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cpu":
        return torch.device("cpu")
    if name == "mps":  # Apple GPUs
        if not torch.backends.mps.is_available():
            raise UsageError("--device mps was requested but no Apple GPU (MPS) is available here; use --device cpu or auto.")
        return torch.device("mps")
    if name.startswith("cuda"):
        if not torch.cuda.is_available():
            raise UsageError(f"--device {name} was requested but no CUDA GPU is available here; use --device cpu or auto.")
        return torch.device(name)
    raise UsageError(f"unknown device '{name}'; use auto, cpu, cuda or mps.")


def resolve_precision(name: str, device: torch.device) -> torch.dtype:
    """fp16 / bf16 only on a GPU; the CPU always computes in float32."""
    if name not in PRECISIONS:
        raise UsageError(f"unknown precision '{name}'; use fp32, fp16 or bf16.")
    if name != "fp32" and device.type != "cuda":
        raise UsageError(f"--precision {name} needs a CUDA GPU; on the CPU use --precision fp32.")
    return PRECISIONS[name]
