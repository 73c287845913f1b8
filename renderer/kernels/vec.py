"""Three-vectors as tuples of floats: allocation-free arithmetic for the kernels.

A point, a direction or an RGB value is a ``(x, y, z)`` tuple of ``float64``; numba keeps
such tuples in registers, so these helpers cost nothing after inlining.
"""

from __future__ import annotations

import math

from .jit import jit_noalloc


@jit_noalloc
def add(a, b):
    """a + b."""
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@jit_noalloc
def sub(a, b):
    """a - b."""
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@jit_noalloc
def mul(a, b):
    """Component-wise a * b (RGB products)."""
    return (a[0] * b[0], a[1] * b[1], a[2] * b[2])


@jit_noalloc
def scale(a, s):
    """a * s for a scalar s."""
    return (a[0] * s, a[1] * s, a[2] * s)


@jit_noalloc
def madd(a, b, s):
    """a + b * s (a point moved along a direction)."""
    return (a[0] + b[0] * s, a[1] + b[1] * s, a[2] + b[2] * s)


@jit_noalloc
def dot(a, b):
    """Scalar product."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@jit_noalloc
def cross(a, b):
    """Right-handed cross product."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@jit_noalloc
def length(a):
    """Euclidean norm."""
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@jit_noalloc
def normalize(a):
    """a / |a| (the zero vector stays zero)."""
    n = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    if n == 0.0:
        return (0.0, 0.0, 0.0)
    inv = 1.0 / n
    return (a[0] * inv, a[1] * inv, a[2] * inv)


@jit_noalloc
def neg(a):
    """-a."""
    return (-a[0], -a[1], -a[2])


@jit_noalloc
def max_component(a):
    """Largest of the three components."""
    return max(a[0], max(a[1], a[2]))


@jit_noalloc
def is_black(a):
    """True when every component is zero."""
    return a[0] == 0.0 and a[1] == 0.0 and a[2] == 0.0


@jit_noalloc
def is_finite(a):
    """True when no component is NaN or infinite."""
    return math.isfinite(a[0]) and math.isfinite(a[1]) and math.isfinite(a[2])


@jit_noalloc
def row(array, i):
    """Row ``i`` of an ``[N, 3]`` array as a tuple."""
    return (array[i, 0], array[i, 1], array[i, 2])
