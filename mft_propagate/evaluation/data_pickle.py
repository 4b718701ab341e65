"""Reading a data pickle without running code from it.

`pickle.load` calls whatever the file names, so a crafted file runs a command the moment it is
read. This unpickler admits only what a TAP-Vid file is made of: dicts, lists, tuples,
strings, bytes and numbers (which pickle builds itself) and numpy arrays, dtypes and scalars;
any other callable the file names stops the load.
"""
from __future__ import annotations

import importlib
import pickle
from typing import IO, Any

# (module, name) -> where it lives now: numpy 2 moved numpy.core to numpy._core, and files
# written by either name it.
_ALLOWED = {
    ("numpy", "ndarray"): ("numpy", "ndarray"),
    ("numpy", "dtype"): ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"): ("numpy._core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"): ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"): ("numpy._core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"): ("numpy._core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"): ("numpy._core.numeric", "_frombuffer"),
    ("numpy._core.numeric", "_frombuffer"): ("numpy._core.numeric", "_frombuffer"),
    # How protocol 2 spells bytes: encoding a str to bytes, nothing more.
    ("_codecs", "encode"): ("_codecs", "encode"),
}


class ForbiddenObject(pickle.UnpicklingError):
    """The pickle names something other than plain data (its `name`, e.g. 'os.system')."""

    def __init__(self, name: str):
        super().__init__(f"{name} is not plain data")
        self.name = name


class _DataUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        where = _ALLOWED.get((module, name))
        if where is None:
            raise ForbiddenObject(f"{module}.{name}")
        return getattr(importlib.import_module(where[0]), where[1])


def load_data(handle: IO[bytes]) -> Any:
    """Unpickle plain data (dicts, lists, strings, numbers, numpy arrays) from an open binary
    file; ForbiddenObject when the file names any other callable."""
    return _DataUnpickler(handle).load()
