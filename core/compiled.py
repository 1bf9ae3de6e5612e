"""Lazy access to the numba-compiled kernels (``core.<sub-package>._*_kernel``), with a numpy
fallback.

Importing numba costs ~0.5 s and each kernel compiles at its first call, so modules import
their kernel on first use, not at import time, and CLI start-up pays for neither.
``BRDFLAB_NUMBA=0`` (or numba missing) selects the plain-numpy paths, which give the same
results (each kernel module says how close).
"""

from __future__ import annotations

import importlib
import os
from types import ModuleType

_LOADED: dict[str, ModuleType | None] = {}


def kernel(name: str) -> ModuleType | None:
    """The compiled module ``core.<name>`` (name: e.g. ``acquisition._binning_kernel``), or None:
    numba missing, or ``BRDFLAB_NUMBA=0``."""
    if os.environ.get("BRDFLAB_NUMBA", "1").strip() == "0":
        return None
    if name not in _LOADED:
        try:
            _LOADED[name] = importlib.import_module(f"{__package__}.{name}")
        except ImportError:  # numba not installed (or not for this numpy): the numpy path
            _LOADED[name] = None
    return _LOADED[name]
