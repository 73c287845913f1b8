"""The one numba decorator of the renderer: every kernel is compiled with these options.

``cache=True`` keeps compiled machine code on disk (``NUMBA_CACHE_DIR``), so only the first
run after a change pays the compile time; ``fastmath`` stays off so that NaN / Inf guards
and the bit-exact thread-count independence hold. ``parallel_jit`` is the same for the few
kernels that loop over pixels with ``prange``.
"""

from __future__ import annotations

from numba import njit

_OPTIONS = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}


def jit(function):
    """Compile ``function`` as a cached, GIL-free nopython kernel."""
    return njit(**_OPTIONS)(function)


def parallel_jit(function):
    """Compile ``function`` like :func:`jit`, with ``prange`` loops run in parallel."""
    return njit(parallel=True, **_OPTIONS)(function)
