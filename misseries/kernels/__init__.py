"""numba kernels of the core, apart from the Python-facing API.

Importing this package imports numba; the API modules import their kernels lazily, on first
use, so that ``import misseries`` stays fast. Renderer kernels may call the scalar weight
functions of :mod:`misseries.kernels.weights` inside their own ``njit`` code.
"""
