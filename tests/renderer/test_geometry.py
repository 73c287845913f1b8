"""Shading frames and triangle surfaces."""

import numpy as np
import pytest

from renderer.kernels import geometry
from renderer.kernels.frame import frame_from_normal, to_local, to_world


def test_frames_are_orthonormal_and_right_handed():
    rng = np.random.default_rng(1)
    normals = rng.normal(size=(500, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.concatenate([normals, [[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0]]])
    for n in normals:
        s, t, m = (np.array(v) for v in frame_from_normal(tuple(n)))
        basis = np.stack([s, t, m])
        np.testing.assert_allclose(basis @ basis.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(np.cross(s, t), m, atol=1e-12)
        v = tuple(rng.normal(size=3))
        frame = frame_from_normal(tuple(n))
        np.testing.assert_allclose(to_world(frame, to_local(frame, v)), v, atol=1e-12)
        assert to_local(frame, tuple(n))[2] == pytest.approx(1.0)


def test_surface_points_interpolate_positions_and_normals():
    positions = np.array([[0.0, 0, 0], [2, 0, 0], [0, 1, 0]])
    normals = np.array([[0.0, 0, 1], [1.0, 0, 1] / np.sqrt(2), [0, 1.0, 1] / np.sqrt(2)])
    triangles = np.array([[0, 1, 2]], dtype=np.int32)
    p, n_g, n_s = geometry.surface_point(positions, normals, triangles, 0, 0.25, 0.5)
    np.testing.assert_allclose(p, [0.5, 0.5, 0.0])
    np.testing.assert_allclose(n_g, [0, 0, 1.0])
    blend = 0.25 * normals[0] + 0.25 * normals[1] + 0.5 * normals[2]
    np.testing.assert_allclose(n_s, blend / np.linalg.norm(blend))
    assert geometry.triangle_area(positions, triangles, 0) == pytest.approx(1.0)
    # opposite vertex normals that cancel fall back to the geometric normal
    flat = np.array([[0.0, 0, 1], [0, 0, -1.0], [0, 0, 1.0]])
    _, n_g, n_s = geometry.surface_point(positions, flat, triangles, 0, 0.5, 0.0)
    assert n_s == n_g


def test_spawned_origins_leave_the_surface_on_the_right_side():
    p, n = (1e3, -2.0, 0.5), (0.0, 0.0, 1.0)
    above = geometry.offset_origin(p, n, (0.3, 0.0, 0.9))
    below = geometry.offset_origin(p, n, (0.3, 0.0, -0.9))
    assert above[2] > p[2] > below[2]
    assert abs(above[2] - p[2]) < 1e-3
