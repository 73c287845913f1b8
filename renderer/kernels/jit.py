"""The one numba decorator of the renderer: every kernel is compiled with these options.

``cache=True`` keeps compiled machine code on disk (``NUMBA_CACHE_DIR``), so only the first
run after a change pays the compile time; ``fastmath`` stays off so that NaN / Inf guards
and the bit-exact thread-count independence hold. ``parallel_jit`` is the same for the few
kernels that loop over pixels with ``prange``.

``jit_noalloc`` compiles without numba's reference counting (NRT). Every time a function
takes an array out of a tuple or hands a tuple of arrays to another function, numba
increments and decrements the arrays' reference counts with atomic instructions; for a
kernel reading the scene tuple at every path vertex this cost several times the actual
work (a light sample: 345 ns with, 27 ns without) and, the counters being shared, it
serialised the threads. Kernels that allocate no array and return none only borrow the
arrays their caller holds, so they need no counting: the hot kernels (traversal, BSDFs,
lights, camera, film, path, BDPT, ray bundles) use ``jit_noalloc``. A function that
allocates must use ``jit`` (numba refuses ``np.empty`` without NRT at compile time).

``jit_inline`` is ``jit_noalloc`` inlined by numba into each caller. A call between
kernels passes every array of a tuple argument as its full descriptor (pointer, shape,
strides, ...): a call taking the whole scene copies about 180 machine words, about
50 ns, which is more than the work of a light sample. Kernels that take the scene and
run at every path vertex, the small steps of the BVH traversal and the BSDFs' leaf lobes
(into the BSDF functions that dispatch to them) are inlined; the price is compile time at
each caller, so the decorator stays on a few hot kernels. LLVM inlines a small kernel by
itself when its arguments are few arrays: that is why the kernels read materials from one
table (:mod:`renderer.kernels.materials`) instead of six arrays.

All four compile one version per argument type, not one per constant argument
(:class:`misseries.kernels.jit.TypeDispatcher`).
"""

from __future__ import annotations

from misseries.kernels.jit import compile_kernel

_OPTIONS = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}


def jit(function):
    """Compile ``function`` as a cached, GIL-free nopython kernel."""
    return compile_kernel(function, **_OPTIONS)


def jit_noalloc(function):
    """Compile ``function`` like :func:`jit` without reference counting (it must not allocate)."""
    return compile_kernel(function, _nrt=False, **_OPTIONS)


def jit_inline(function):
    """Compile ``function`` like :func:`jit_noalloc`, inlined into every caller by numba."""
    return compile_kernel(function, _nrt=False, inline="always", **_OPTIONS)


def parallel_jit(function):
    """Compile ``function`` like :func:`jit`, with ``prange`` loops run in parallel."""
    return compile_kernel(function, parallel=True, **_OPTIONS)
