"""Optional dependencies, installed as extras: `farm` (Dask) and `plot` (matplotlib)."""
from __future__ import annotations

import importlib
from types import ModuleType

from .errors import UsageError

# extra -> (the package to install, what needs it)
EXTRAS = {
    "farm": ("dask[distributed]", "running the pair stage on Dask (--workers, --scheduler)"),
    "plot": ("matplotlib", "drawing charts (--plot)"),
}


def require(module: str, extra: str) -> ModuleType:
    """Import `module`, which the extra `extra` installs; UsageError naming the extra when it is missing."""
    try:
        return importlib.import_module(module)
    except ImportError:
        package, purpose = EXTRAS[extra]
        raise UsageError(
            f"{purpose} needs {package}, which is not installed; install it with `pip install 'mft-propagate[{extra}]'`."
        ) from None
