"""The one numba decorator of the core: every kernel is compiled with these options.

``cache=True`` keeps machine code on disk (``NUMBA_CACHE_DIR``), so only the first run after a
change pays the compile time; ``fastmath`` stays off so that the non-finite guards hold.
"""

from __future__ import annotations

from numba import njit

_OPTIONS = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}


def jit(function):
    """Compile ``function`` as a cached, GIL-free nopython kernel."""
    return njit(**_OPTIONS)(function)


def inline_jit(function):
    """Like :func:`jit`, and inlined into numba callers (no call or reference-count overhead)."""
    return njit(inline="always", **_OPTIONS)(function)
