"""Running out of memory in a dense matcher, told to the user as a UsageError.

RoMa and DKM hold large feature pyramids and correlation volumes whose size follows their
working resolutions, so exhausting GPU or CPU memory is a setting the user can change, not a bug.
"""
from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator

import torch

from ...errors import UsageError

# How the CPU allocator and CUDA word their failures (torch.OutOfMemoryError covers CUDA's).
_MESSAGES = ("out of memory", "not enough memory", "DefaultCPUAllocator", "can't allocate memory")


def is_out_of_memory(exc: BaseException) -> bool:
    """True for the allocation failures of CUDA and of the CPU allocator."""
    if isinstance(exc, (torch.OutOfMemoryError, MemoryError)):
        return True
    return isinstance(exc, RuntimeError) and any(s in str(exc) for s in _MESSAGES)


@contextmanager
def out_of_memory_as_usage_error(advice: str) -> Iterator[None]:
    """Inside, running out of memory becomes UsageError(advice) (a sentence saying how to need
    less); every other error passes unchanged."""
    try:
        yield
    except (RuntimeError, MemoryError) as exc:
        if not is_out_of_memory(exc):
            raise
        raise UsageError(advice) from None
