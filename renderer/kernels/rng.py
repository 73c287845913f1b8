"""Counter-based random numbers: every number a pure function of its coordinates.

A sample's numbers are ``uniform(key, dim)`` with ``key = sample_key(seed, pixel, sample)``
and ``dim`` the dimension index (camera jitter, light choice, BSDF lobe, ...). There is no
state to carry or split, so threads can take pixels in any order and the image does not
depend on the thread count. The mixing function is the 64-bit finaliser of SplitMix
(Steele, Lea and Flood 2014): an invertible avalanche map, applied to the counters after a
Weyl increment, so consecutive counters give independent-looking outputs.

All arithmetic is on ``uint64``: mixing a ``uint64`` with a signed integer would make
numba promote to ``float64``, so every input is converted first.
"""

from __future__ import annotations

import numpy as np

from .jit import jit, jit_noalloc

_WEYL = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_TO_UNIT = 1.0 / 9007199254740992.0  # 2^-53


@jit_noalloc
def mix64(z):
    """Bijective avalanche of a ``uint64`` (SplitMix64 finaliser)."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@jit_noalloc
def sample_key(seed, pixel, sample):
    """The key of one pixel sample: a hash of (seed, pixel index, sample index)."""
    h = mix64(np.uint64(seed) + _WEYL)
    h = mix64(h ^ (np.uint64(pixel) + _WEYL))
    return mix64(h ^ (np.uint64(sample) * _WEYL + _WEYL))


@jit_noalloc
def uniform(key, dim):
    """Dimension ``dim`` of the sample ``key``: a float64 uniform on [0, 1)."""
    bits = mix64(key ^ (np.uint64(dim) * _M2 + _WEYL))
    return float(bits >> _S11) * _TO_UNIT


@jit
def uniform_array(seed, pixel, sample, n_dims):
    """The first ``n_dims`` numbers of one sample as an array (for tests and tools)."""
    key = sample_key(seed, pixel, sample)
    out = np.empty(n_dims)
    for d in range(n_dims):
        out[d] = uniform(key, d)
    return out
