"""Patches of the ray-bundle technique: the triangle lattice, subdivision, Gouraud vertices."""

from __future__ import annotations

import numpy as np
import pytest

from renderer.kernels.lattice import lattice_patch, lattice_vertex, locate, patch_corners
from renderer.patches import subdivide, vertex_values
from renderer.scene.model import Mesh
from tests.renderer.handmade import box_quads


def _mesh(positions, triangles, normals=None, shape=None, material=None):
    positions = np.asarray(positions, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int32)
    if normals is None:
        p = positions[triangles]
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        normals = np.zeros_like(positions)
        normals[triangles.reshape(-1)] = np.repeat(n / np.linalg.norm(n, axis=1, keepdims=True), 3, axis=0)
    t = len(triangles)
    shape = np.zeros(t, np.int32) if shape is None else np.asarray(shape, np.int32)
    material = np.zeros(t, np.int32) if material is None else np.asarray(material, np.int32)
    return Mesh(positions, np.asarray(normals, np.float64), triangles, material, -np.ones(t, np.int32), shape)


def _quad():
    return _mesh([[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]])


def _cube_faces():
    """A unit cube as six separate quads (own vertices per face), outward normals."""
    positions, triangles = [], []
    for corners in box_quads():
        base = len(positions)
        positions += list(corners)
        triangles += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    return _mesh(positions, triangles)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8])
def test_lattice_numbering_is_a_bijection(n):
    patches = set()
    for i in range(n):
        for j in range(n - i):
            for down in range(2 if i + j <= n - 2 else 1):
                patches.add(lattice_patch(n, i, j, down))
                corners = patch_corners(n, i, j, down)
                assert all(0 <= c < (n + 1) * (n + 2) // 2 for c in corners)
    assert patches == set(range(n * n))
    vertices = {lattice_vertex(n, i, j) for i in range(n + 1) for j in range(n + 1 - i)}
    assert vertices == set(range((n + 1) * (n + 2) // 2))


@pytest.mark.parametrize("n", [1, 3, 6])
def test_locate_finds_the_patch_containing_the_point(n):
    rng = np.random.default_rng(1)
    coords = {}
    for i in range(n + 1):
        for j in range(n + 1 - i):
            coords[lattice_vertex(n, i, j)] = np.array([i / n, j / n])
    for _ in range(500):
        b1, b2 = rng.random(2)
        if b1 + b2 > 1.0:
            b1, b2 = 1.0 - b1, 1.0 - b2
        patch, c0, c1, c2, w0, w1, w2 = locate(n, b1, b2)
        assert 0 <= patch < n * n
        weights = np.array([w0, w1, w2])
        assert np.all(weights >= -1e-12) and abs(weights.sum() - 1.0) < 1e-12
        point = w0 * coords[c0] + w1 * coords[c1] + w2 * coords[c2]
        np.testing.assert_allclose(point, [b1, b2], atol=1e-12)


def test_subdivide_reaches_the_target_count_and_keeps_the_area():
    mesh = _cube_faces()
    area = 24.0
    for target in (12, 100, 2000, 25_000):
        patches = subdivide(mesh, target_patches=target)
        # every triangle gets n^2 patches with one n here, so counts come in steps of 12 (2n + 1)
        n = patches.tri_n[0]
        assert np.all(patches.tri_n == n)
        assert abs(patches.n_patches - target) <= 6 * (2 * n + 1)
        assert patches.patch_area.sum() == pytest.approx(area, rel=1e-12)
        assert np.all(patches.patch_triangle[patches.tri_patch_offset] == np.arange(12))


def test_subdivide_by_edge_length_bounds_every_patch_edge():
    mesh = _quad()  # longest edge of each triangle: the diagonal sqrt(5)
    patches = subdivide(mesh, max_edge=0.25)
    n = int(np.ceil(np.sqrt(5.0) / 0.25))
    assert list(patches.tri_n) == [n, n]
    assert np.sqrt(5.0) / n <= 0.25
    assert patches.n_patches == 2 * n * n


def test_welding_joins_coplanar_triangles_and_keeps_creases():
    quad = subdivide(_quad(), max_edge=0.2)
    n = quad.tri_n[0]
    assert quad.n_vertices == (n + 1) * (n + 1)  # the diagonal's n + 1 vertices are shared
    cube = subdivide(_cube_faces(), target_patches=12 * 16)
    n = cube.tri_n[0]
    assert cube.n_vertices == 6 * (n + 1) * (n + 1)  # each face welded, no edge shared across faces


def test_welding_needs_the_same_shape():
    mesh = _mesh([[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]], shape=[0, 1])
    patches = subdivide(mesh, max_edge=0.5)
    n = patches.tri_n[0]
    assert patches.n_vertices == (n + 1) * (n + 2)


def test_vertex_values_are_area_weighted_means():
    patches = subdivide(_quad(), max_edge=0.3)
    ones = np.ones((patches.n_patches, 2, 3))
    np.testing.assert_allclose(vertex_values(patches, ones), 1.0, rtol=1e-12)
    row_sums = np.add.reduceat(patches.vertex_patch_weight, patches.vertex_patch_ptr[:-1])
    np.testing.assert_allclose(row_sums, 1.0, rtol=1e-12)
    # a linear field sampled at patch centroids is reproduced at interior vertices (6 patches
    # placed symmetrically around them)
    mesh = _quad()
    corners = mesh.positions[mesh.triangles[patches.patch_triangle]]
    b = patches.patch_center
    centroid = (1 - b[:, :1] - b[:, 1:]) * corners[:, 0] + b[:, :1] * corners[:, 1] + b[:, 1:] * corners[:, 2]
    field = 3.0 * centroid[:, 0] - 2.0 * centroid[:, 1] + 1.0
    values = vertex_values(patches, field)
    degree = np.diff(patches.vertex_patch_ptr)
    interior = degree == 6
    assert interior.sum() > 10
    expected = 3.0 * patches.vertex_position[:, 0] - 2.0 * patches.vertex_position[:, 1] + 1.0
    np.testing.assert_allclose(values[interior], expected[interior], atol=1e-12)


def test_bad_arguments_name_the_parameter():
    mesh = _quad()
    with pytest.raises(ValueError, match="exactly one"):
        subdivide(mesh)
    with pytest.raises(ValueError, match="exactly one"):
        subdivide(mesh, target_patches=10, max_edge=0.1)
    with pytest.raises(ValueError, match="target_patches"):
        subdivide(mesh, target_patches=1)
    with pytest.raises(ValueError, match="max_edge"):
        subdivide(mesh, max_edge=-1.0)
    with pytest.raises(ValueError, match="patch_values"):
        vertex_values(subdivide(mesh, max_edge=0.5), np.ones(3))
