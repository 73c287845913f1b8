"""Ray bundles against Mitsuba's references: the patch discretization error at three patch counts.

The iteration converges to the solution of the patch-discretized transport, not to the
exact image: what is left after convergence is the discretization's floor, and it must fall
as patches are added. The converged error is measured without waiting for convergence by
the cross term of two independent runs A, B, ``mean((A - ref)(B - ref) / (ref^2 + 0.01))``,
whose expectation is the squared bias alone (renderer.bench.raybundle.cross_relmse). The
image is rendered 8 times smaller per axis against the box-averaged reference, which a box
filter makes exact. With the first shot (the default) the direct light at the eye does not
depend on the patches; what falls is the error of the indirect light. The patch gather
shows the discretization itself; the default ray gather (a final gather at the eye) moves it
one bounce further, where its floor is below what these runs resolve even at 36 patches.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from renderer.bench.raybundle import downsampled
from renderer.kernels.data import prepare_scene
from renderer.raybundle import RayBundleIteration
from renderer.scene.builtin import load_builtin, reference
from tests.conftest import long_scale

EYE_SPP = 32  # many: the error of the lamp's edges, fixed per run, would swamp the cross term
BLOCK = 4  # pixels per side of the blocks whose means give the cross term's standard error


def _cross_term(kernel_scene, ref, count, iterations, gather):
    """Cross term of two independent runs and its standard error from block means of the products."""
    runs = []
    for seed in (0, 1):
        engine = RayBundleIteration(kernel_scene, patches=count, lines=96, eye_spp=EYE_SPP, gather=gather,
                                    seed=seed)
        engine.iterate(iterations)
        runs.append(engine.image)
    products = (runs[0] - ref) * (runs[1] - ref) / (ref * ref + 0.01)
    # pixels black in both runs see only ideal mirrors, which ray bundles leave to BDPT: their
    # error is the same at every patch count and carries no noise, so it is left out
    products[np.all((runs[0] == 0.0) & (runs[1] == 0.0), axis=2)] = 0.0
    h, w = products.shape[0] // BLOCK, products.shape[1] // BLOCK
    blocks = products[:h * BLOCK, :w * BLOCK].mean(axis=2).reshape(h, BLOCK, w, BLOCK).mean(axis=(1, 3))
    return products.mean(), blocks.std(ddof=1) / math.sqrt(blocks.size)


@pytest.mark.long
@pytest.mark.parametrize("name, counts, gather, must_fall", [("cornell-box", (36, 400, 4000), "patch", True),
                                                             ("room", (730, 1600, 4000), "patch", False),
                                                             ("cornell-box", (36, 400, 4000), "ray", False)])
def test_discretization_error_falls_as_patches_are_added(name, counts, gather, must_fall):
    scene, ref = downsampled(load_builtin(name), reference(name), 8)
    kernel_scene, _ = prepare_scene(scene)
    iterations = max(40, int(240 * long_scale()))
    found = np.array([_cross_term(kernel_scene, ref, count, iterations, gather) for count in counts])
    error, stderr = found[:, 0], found[:, 1]
    # Measured at CI scale (60 iterations per run), error (standard error), patch gather:
    # cornell-box 0.0098 (0.0018) / -0.0027 (0.0011) / -0.0041 (0.0012), below the noise from
    # 400 patches on; room, mirror pixels left out, 0.0185 (0.0032) / 0.0086 (0.0025) /
    # 0.0057 (0.0024). Ray gather (Gouraud where its ray lands), cornell-box: 0.0051 (0.0017)
    # / 0.0008 (0.0005) / 0.0015 (0.0006), near the floor with 36 patches already, so only
    # "no rise" is asserted (the flat ray gather gave 0.0050 / 0.0010 / 0.0015).
    # Each inequality holds with a margin of 5.5 combined standard errors of the means of the
    # 64 blocks of 4 x 4 pixels (taken as independent; their spread also holds the spatial
    # variation of the bias, which only widens the margin): a correct renderer fails one of
    # the ten (three cases) with probability below 10 * 1.9e-8 < 1e-6 in the normal
    # approximation. Every step must not rise; on cornell-box the error must fall from the
    # coarsest to the finest count. On room that fall (about 3 standard errors at CI scale)
    # is reported by the bench's patch study, not asserted.
    z = 5.5
    if must_fall:
        assert error[0] - error[2] > z * np.hypot(stderr[0], stderr[2]), (error, stderr)
    assert error[0] > error[2] - z * np.hypot(stderr[0], stderr[2]), (error, stderr)
    assert error[1] > error[2] - z * np.hypot(stderr[1], stderr[2]), (error, stderr)
    assert error[0] > error[1] - z * np.hypot(stderr[0], stderr[1]), (error, stderr)
