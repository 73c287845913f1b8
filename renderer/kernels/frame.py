"""Orthonormal shading frames: world <-> local coordinates around a normal.

A frame is the tuple ``(s, t, n)`` of three unit vectors with ``n`` the normal; in local
coordinates the normal is +z, so ``cos_theta(w) = w[2]``. The basis is the branch-free
construction of Duff et al., "Building an Orthonormal Basis, Revisited" (JCGT 2017),
continuous except where ``n`` flips past the -z pole.
"""

from __future__ import annotations

import math

from .jit import jit_noalloc


@jit_noalloc
def frame_from_normal(n):
    """A right-handed orthonormal frame ``(s, t, n)`` around the unit normal ``n``."""
    sign = math.copysign(1.0, n[2])
    a = -1.0 / (sign + n[2])
    b = n[0] * n[1] * a
    s = (1.0 + sign * n[0] * n[0] * a, sign * b, -sign * n[0])
    t = (b, sign + n[1] * n[1] * a, -n[1])
    return (s, t, n)


@jit_noalloc
def to_local(frame, v):
    """World vector ``v`` in the frame's coordinates (normal = +z)."""
    s, t, n = frame
    return (
        v[0] * s[0] + v[1] * s[1] + v[2] * s[2],
        v[0] * t[0] + v[1] * t[1] + v[2] * t[2],
        v[0] * n[0] + v[1] * n[1] + v[2] * n[2],
    )


@jit_noalloc
def to_world(frame, v):
    """Local vector ``v`` (normal = +z) back in world coordinates."""
    s, t, n = frame
    return (
        s[0] * v[0] + t[0] * v[1] + n[0] * v[2],
        s[1] * v[0] + t[1] * v[1] + n[1] * v[2],
        s[2] * v[0] + t[2] * v[1] + n[2] * v[2],
    )
