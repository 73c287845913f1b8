"""Multiple importance sampling weights for two strategies, in numba form.

The path tracer combines next-event estimation with BSDF sampling by the power heuristic
(Veach 1997, eq. 9.13 with beta = 2), one sample from each strategy.
"""

from __future__ import annotations

import math

from .jit import jit_noalloc


@jit_noalloc
def power_heuristic(pdf_this, pdf_other):
    """``pdf_this^2 / (pdf_this^2 + pdf_other^2)``; 0 when ``pdf_this`` is 0, 1 when ``pdf_other`` is."""
    if pdf_this <= 0.0:
        return 0.0
    if pdf_other <= 0.0 or not math.isfinite(pdf_other):
        return 1.0 if math.isfinite(pdf_other) else 0.0
    if not math.isfinite(pdf_this):
        return 1.0
    r = pdf_other / pdf_this
    return 1.0 / (1.0 + r * r)
