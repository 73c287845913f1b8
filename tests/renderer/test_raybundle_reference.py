"""Ray bundles against Mitsuba's cornell-box reference: the patch discretization error.

The iteration converges to the solution of the patch-discretized transport, not to the
exact image: what is left after convergence is the discretization's floor, and it must fall
as patches are added. The converged error is measured without waiting for convergence by
the cross term of two independent runs A, B, ``mean((A - ref)(B - ref) / (ref^2 + 0.01))``,
whose expectation is the squared bias alone (renderer.bench.raybundle.cross_relmse). The
image is rendered 8 times smaller per axis against the box-averaged reference, which a box
filter makes exact.
"""

from __future__ import annotations

import numpy as np
import pytest

from renderer.bench.raybundle import cross_block_relmse, cross_relmse, downsampled
from renderer.kernels.data import prepare_scene
from renderer.raybundle import RayBundleIteration
from renderer.scene.builtin import load_builtin, reference
from tests.conftest import long_scale

COUNTS = (36, 400, 4000)  # one patch per triangle, then about 10 and 100 times more


def _converged_errors(kernel_scene, ref, count, iterations):
    runs = []
    for seed in (0, 1):
        engine = RayBundleIteration(kernel_scene, patches=count, lines=96, eye_spp=4, seed=seed)
        engine.iterate(iterations)
        runs.append(engine.image)
    return cross_relmse(runs[0], runs[1], ref), cross_block_relmse(runs[0], runs[1], ref, 4)


@pytest.mark.long
def test_discretization_error_falls_as_patches_are_added():
    scene, ref = downsampled(load_builtin("cornell-box"), reference("cornell-box"), 8)
    kernel_scene, _ = prepare_scene(scene)
    iterations = max(150, int(2400 * long_scale()))
    errors = np.array([_converged_errors(kernel_scene, ref, count, iterations) for count in COUNTS])
    relmse, block = errors[:, 0], errors[:, 1]
    # Measured (seed 0 / 1): relMSE 0.062, 0.018, 0.0127 and block relMSE 0.040, 0.0060,
    # 0.0030 at CI scale (600 iterations per run); the same order at full scale. The step
    # from 36 to 400 patches is many times the cross term's noise; the step from 400 to
    # 4000 (about 1.4x in relMSE, 2x in block relMSE) rests on these runs only: its
    # false-failure probability under other seeds is not established (docs/raybundle.md).
    assert relmse[0] > relmse[1] > relmse[2]
    assert block[0] > block[1] > block[2]
