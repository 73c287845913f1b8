"""The kernels' material table: every BSDF parameter of a material in one row of floats.

:class:`renderer.scene.model.Materials` keeps a material's parameters in six arrays. A call
between kernels passes each array argument as its full descriptor (pointer, shape, strides,
...), and LLVM does not inline a callee that takes dozens of such words: a diffuse BSDF
evaluation cost about 30 ns of argument passing for 2 ns of work. With the parameters in one
``[M, 9]`` float64 table a BSDF call takes one array, LLVM inlines it, and the call costs
nothing (numba's own inlining did the same at three times the compile time).

Columns: ``KIND`` (the tag of :mod:`renderer.scene.model`), ``REFLECTANCE`` .. + 2 (RGB),
``ALPHA`` (GGX), ``WEIGHT`` (a blend's weight of its second child), ``CHILDREN`` .. + 1 (a
blend's two leaf rows, -1 otherwise), ``TWOSIDED`` (1.0 when wrapped in ``twosided``). Small
integers are exact in float64, so the tags and rows read back unchanged. Kernels read the
table through the accessors below, never by column number.
"""

from __future__ import annotations

import numpy as np

from .jit import jit_noalloc

KIND, REFLECTANCE, ALPHA, WEIGHT, CHILDREN, TWOSIDED = 0, 1, 4, 5, 6, 8
WIDTH = 9


def material_table(materials) -> np.ndarray:
    """The ``[M, WIDTH]`` table of a :class:`renderer.scene.model.Materials`."""
    table = np.empty((len(materials.kind), WIDTH))
    table[:, KIND] = materials.kind
    table[:, REFLECTANCE:REFLECTANCE + 3] = np.asarray(materials.reflectance, dtype=np.float64).reshape(-1, 3)
    table[:, ALPHA] = materials.alpha
    table[:, WEIGHT] = materials.weight
    table[:, CHILDREN:CHILDREN + 2] = np.asarray(materials.children).reshape(-1, 2)
    table[:, TWOSIDED] = materials.twosided
    return table


@jit_noalloc
def kind_of(table, m):
    """Material ``m``'s tag (``DIFFUSE``, ``CONDUCTOR``, ...)."""
    return int(table[m, KIND])


@jit_noalloc
def reflectance_of(table, m):
    """Material ``m``'s reflectance (RGB)."""
    return table[m, REFLECTANCE], table[m, REFLECTANCE + 1], table[m, REFLECTANCE + 2]


@jit_noalloc
def alpha_of(table, m):
    """Material ``m``'s GGX roughness."""
    return table[m, ALPHA]


@jit_noalloc
def weight_of(table, m):
    """Blend ``m``'s weight of its second child."""
    return table[m, WEIGHT]


@jit_noalloc
def child_of(table, m, i):
    """Row of blend ``m``'s child ``i`` (0 or 1)."""
    return np.int32(table[m, CHILDREN + i])


@jit_noalloc
def twosided_of(table, m):
    """Whether material ``m`` is wrapped in ``twosided``."""
    return table[m, TWOSIDED] == 1.0
