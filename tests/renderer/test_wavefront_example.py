"""examples/bench_wavefront_shading.py: its batch kernels give the per-hit kernels' bits.

The benchmark's speed-up is only meaningful if both sides compute the same thing; it checks
that itself before timing, and this test keeps the check running on an odd batch (the
vectorised loops' remainder) and on several seeds.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from renderer.kernels.data import prepare_scene
from renderer.scene.builtin import load_builtin

_EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "bench_wavefront_shading.py"


@pytest.fixture(scope="module")
def example():
    spec = importlib.util.spec_from_file_location("bench_wavefront_shading", _EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_batches_give_the_per_hit_bits(example, seed):
    mesh = prepare_scene(load_builtin("cornell-caustic"))[0].mesh
    n = 37
    tri, b, d, keys = example.random_hits(mesh, n, seed)
    per_hit = np.full((7, n), np.nan)
    example.shade_per_hit(mesh.positions, mesh.normals, mesh.triangles, tri, b, d, keys, per_hit)
    assert np.isfinite(per_hit).all()
    corners = np.empty((18, n))
    example.gather_vertices(mesh.positions, mesh.normals, mesh.triangles, tri, corners)
    for shade in (example.shade_batch_one_loop, example.shade_batch_two_loops):
        out = np.full((7, n), np.nan)
        shade(corners, b, d, keys, out)
        assert np.array_equal(out, per_hit), shade.__name__
