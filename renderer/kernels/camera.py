"""The perspective pinhole camera: primary rays, importance, and projection to the film.

Mitsuba's convention (``docs/conventions.md``): for pixel (row r, column c) and jitter
(u, v), ``x = (c + u) / W``, ``y = (r + v) / H`` and

    d = normalize((1 - 2x) t left + (1 - 2y) (t / aspect) up + dir),  t = tan(fov_x / 2),

so column 0 lies on the ``left`` side and row 0 at the top. The ray starts on the near
plane. On the plane at unit distance along ``dir`` the film is a ``2t x 2t/aspect``
rectangle of area ``A``; a direction at angle theta to ``dir`` crosses it with the
density ``pdf_w = 1 / (A cos^3 theta)`` when pixels and jitter are uniform, and the
importance normalised over the whole film is ``We = 1 / (A cos^4 theta)`` (Veach 1997,
section 10.2). A light path reaching the camera contributes to the single pixel the
direction projects to (box filter); see :mod:`renderer.kernels.film` for the scale.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from . import vec
from .jit import jit_noalloc


class CameraData(NamedTuple):
    """Camera as the kernels read it (flat: numba's parallel loops take no nested tuples)."""

    frame: np.ndarray  # [4, 3] rows: origin, left, up', direction (world space)
    tan_half_fov: float  # t = tan(fov_x / 2)
    aspect: float  # W / H
    width: int
    height: int
    near_clip: float
    film_area: float  # A = 4 t^2 / aspect, on the plane at unit distance


def camera_data(camera) -> CameraData:
    """Kernel form of a :class:`renderer.scene.model.Camera`."""
    if camera.width <= 0 or camera.height <= 0:
        raise ValueError(f"camera: width and height must be positive, got {camera.width} x {camera.height}")
    if not 0.0 < camera.fov_x < math.pi:
        raise ValueError(f"camera: fov_x must lie in (0, pi) radians, got {camera.fov_x}")
    t = math.tan(0.5 * camera.fov_x)
    aspect = camera.width / camera.height

    frame = np.array([camera.origin, camera.left, camera.up, camera.direction], dtype=np.float64)
    if frame.shape != (4, 3) or not np.isfinite(frame).all():
        raise ValueError("camera: origin, left, up and direction must be finite 3-vectors")
    return CameraData(frame, float(t), float(aspect), int(camera.width),
                      int(camera.height), float(camera.near_clip), float(4.0 * t * t / aspect))


@jit_noalloc
def _axes(cam):
    f = cam.frame
    return vec.row(f, 0), vec.row(f, 1), vec.row(f, 2), vec.row(f, 3)


@jit_noalloc
def generate_ray(cam, row, col, u, v):
    """Primary ray ``(origin, direction)`` through pixel (row, col) at jitter (u, v)."""
    x = (col + u) / cam.width
    y = (row + v) / cam.height
    a = (1.0 - 2.0 * x) * cam.tan_half_fov
    b = (1.0 - 2.0 * y) * cam.tan_half_fov / cam.aspect
    origin, left, up, direction = _axes(cam)
    d = vec.normalize(vec.add(vec.add(vec.scale(left, a), vec.scale(up, b)), direction))
    cos_theta = vec.dot(d, direction)
    return vec.madd(origin, d, cam.near_clip / cos_theta), d


@jit_noalloc
def _film_coordinates(cam, d):
    """(x, y) in [0, 1)^2 where direction ``d`` crosses the film, and cos theta; x = -1 if outside."""
    _, left, up, direction = _axes(cam)
    cos_theta = vec.dot(d, direction)
    if cos_theta <= 0.0:
        return -1.0, -1.0, cos_theta
    a = vec.dot(d, left) / cos_theta
    b = vec.dot(d, up) / cos_theta
    x = 0.5 * (1.0 - a / cam.tan_half_fov)
    y = 0.5 * (1.0 - b * cam.aspect / cam.tan_half_fov)
    if x < 0.0 or x >= 1.0 or y < 0.0 or y >= 1.0:
        return -1.0, -1.0, cos_theta
    return x, y, cos_theta


@jit_noalloc
def camera_pdf_w(cam, d):
    """Solid-angle density of primary direction ``d`` (uniform pixels and jitter)."""
    x, _, cos_theta = _film_coordinates(cam, d)
    if x < 0.0:
        return 0.0
    return 1.0 / (cam.film_area * cos_theta * cos_theta * cos_theta)


@jit_noalloc
def camera_importance(cam, d):
    """Importance ``We`` of direction ``d``, normalised over the whole film (0 outside)."""
    x, _, cos_theta = _film_coordinates(cam, d)
    if x < 0.0:
        return 0.0
    c2 = cos_theta * cos_theta
    return 1.0 / (cam.film_area * c2 * c2)


@jit_noalloc
def camera_project(cam, p):
    """Project world point ``p`` to the film: ``(ok, row, col, d, distance)``.

    ``d`` is the unit direction from the camera to ``p``; ok is False when ``p`` lies
    outside the field of view or before the near plane.
    """
    to_p = vec.sub(p, vec.row(cam.frame, 0))
    distance = vec.length(to_p)
    if distance == 0.0:
        return False, -1, -1, (0.0, 0.0, 0.0), 0.0
    d = vec.scale(to_p, 1.0 / distance)
    x, y, cos_theta = _film_coordinates(cam, d)
    if x < 0.0 or distance * cos_theta < cam.near_clip:
        return False, -1, -1, d, distance
    col = min(int(x * cam.width), cam.width - 1)
    row = min(int(y * cam.height), cam.height - 1)
    return True, row, col, d, distance


def pixels_seeing(cam: CameraData, corners: np.ndarray) -> np.ndarray:
    """Flat (row-major) indices of the pixels whose primary rays may meet a triangle of ``corners`` [T, 3, 3].

    A triangle wholly in front of the eye projects to the triangle of its projected corners,
    so the pixels of their bounding box, widened by a pixel against rounding, hold all its
    rays; a triangle with a corner on or behind the eye's plane may project anywhere and
    takes the whole film. Used to trace only the pixels that can see an emitter. The corners
    are mapped as in :func:`_film_coordinates`, but in numpy and not clipped to the film (a
    corner outside it still bounds the box).
    """
    width, height = cam.width, cam.height
    corners = np.asarray(corners, dtype=np.float64).reshape(-1, 3, 3)
    origin, left, up, direction = cam.frame
    to_corners = corners - origin
    depth = to_corners @ direction
    if np.any(depth <= 0.0):
        return np.arange(width * height, dtype=np.int64)
    a = (to_corners @ left) / depth
    b = (to_corners @ up) / depth
    cols = 0.5 * (1.0 - a / cam.tan_half_fov) * width
    rows = 0.5 * (1.0 - b * cam.aspect / cam.tan_half_fov) * height
    covered = np.zeros((height, width), dtype=bool)
    for c0, c1, r0, r1 in zip(cols.min(axis=1), cols.max(axis=1), rows.min(axis=1), rows.max(axis=1)):
        first_col, last_col = max(0, math.floor(c0) - 1), min(width, math.ceil(c1) + 1)
        first_row, last_row = max(0, math.floor(r0) - 1), min(height, math.ceil(r1) + 1)
        covered[first_row:last_row, first_col:last_col] = True
    return np.flatnonzero(covered).astype(np.int64)
