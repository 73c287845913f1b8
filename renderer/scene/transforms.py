"""Affine transforms with Mitsuba's conventions, as 4x4 ``float64`` matrices.

* The operations inside ``<transform>`` apply in document order: the first listed acts
  first on the object, so ``<scale/><rotate/><translate/>`` gives M = T R S.
* ``rotate`` is right-handed: +z turned by 90 degrees about +x becomes -y.
* ``matrix`` lists its numbers row by row.
* ``lookat`` has the columns (left, up', dir, origin) with dir = normalize(target - origin),
  left = normalize(cross(up, dir)), up' = cross(dir, left): local +z looks at the target.
* Points map by M, normals by the inverse transpose of M, then are normalised. Like
  Mitsuba 3, the loader builds that inverse transpose operation by operation
  (:class:`Transform`), which differs from the exact one only after a rotation about an
  axis that is not of unit length.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .xmltree import Element, parse_float, parse_floats


class Transform(NamedTuple):
    """A ``to_world`` as Mitsuba 3 keeps it: the matrix of points and the matrix of normals.

    Mitsuba composes the normals' matrix alongside the points', from each operation's own
    inverse transpose; for ``rotate`` it takes the rotation matrix itself (the inverse
    transpose of a rotation). About an axis that is not of unit length its matrix is no
    rotation (:func:`rotation`) and the normals' matrix is then not its inverse transpose
    either: the normals Mitsuba renders are those, and so are the loader's.
    """

    matrix: np.ndarray  # [4, 4] points: p' = M p
    normal_matrix: np.ndarray  # [3, 3] normals: n' = normalize(N n)


def inverse_transpose(matrix: np.ndarray) -> np.ndarray:
    """The [3, 3] matrix that maps the normals of an affine ``matrix`` (up to length)."""
    return np.linalg.inv(matrix[:3, :3]).T


def translation(offset) -> np.ndarray:
    """The matrix that moves points by ``offset``."""
    matrix = np.eye(4)
    matrix[:3, 3] = offset
    return matrix


def scaling(factors) -> np.ndarray:
    """The matrix that scales the axes by ``factors`` (3 numbers)."""
    return np.diag([*np.broadcast_to(np.asarray(factors, dtype=np.float64), (3,)), 1.0])


def rotation(axis, angle_deg: float) -> np.ndarray:
    """Mitsuba 3's rotation by ``angle_deg`` degrees about ``axis``: cos I + (1 - cos) a a^T + sin [a]x.

    Right-handed. The axis is used as given, as Mitsuba 3 uses it (it does not normalise
    it): a unit axis gives a rotation, any other a rotation mixed with a scale and shear, the matrix
    Mitsuba renders from the same file.
    """
    a = np.asarray(axis, dtype=np.float64)
    angle = np.radians(angle_deg)
    cross = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    matrix = np.eye(4)
    matrix[:3, :3] = np.cos(angle) * np.eye(3) + (1.0 - np.cos(angle)) * np.outer(a, a) + np.sin(angle) * cross
    return matrix


def lookat_frame(origin, target, up) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The unit vectors (left, up', dir) of a look-at frame; raises ``ValueError`` if degenerate."""
    origin, target, up = (np.asarray(v, dtype=np.float64) for v in (origin, target, up))
    direction = target - origin
    if np.linalg.norm(direction) == 0.0:
        raise ValueError("origin and target coincide")
    direction = direction / np.linalg.norm(direction)
    left = np.cross(up, direction)
    if np.linalg.norm(left) < 1e-12 * max(np.linalg.norm(up), 1e-300):
        raise ValueError("up is parallel to the view direction (or zero)")
    left = left / np.linalg.norm(left)
    return left, np.cross(direction, left), direction


def lookat(origin, target, up) -> np.ndarray:
    """The matrix with columns (left, up', dir, origin)."""
    left, up_ortho, direction = lookat_frame(origin, target, up)
    matrix = np.eye(4)
    matrix[:3, 0], matrix[:3, 1], matrix[:3, 2], matrix[:3, 3] = left, up_ortho, direction, origin
    return matrix


def transform_points(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points [N, 3] mapped by the affine ``matrix``."""
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def transform_normals(normal_matrix: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Normals [N, 3] mapped by ``normal_matrix`` ([3, 3], :attr:`Transform.normal_matrix`) and normalised."""
    mapped = normals @ normal_matrix.T
    return mapped / np.linalg.norm(mapped, axis=1, keepdims=True)


_OPERATIONS = "translate, scale, rotate, lookat, matrix"


def parse_transform(element: Element) -> Transform:
    """The :class:`Transform` of a ``<transform>`` element, composing its operations in document order."""
    element.check_attrs(("name",))
    matrix, normal_matrix = np.eye(4), np.eye(3)
    for op in element.children:
        op_matrix, op_normals = _operation(op)
        matrix, normal_matrix = op_matrix @ matrix, op_normals @ normal_matrix
    if abs(np.linalg.det(matrix[:3, :3])) < 1e-300:
        raise element.error("the transform is singular (a scale of 0?)")
    return Transform(matrix, normal_matrix)


def _xyz(op: Element, default: float) -> np.ndarray:
    return np.array([parse_float(op, key) if key in op.attrs else default for key in "xyz"])


def _operation(op: Element) -> tuple[np.ndarray, np.ndarray]:
    """One operation's matrix and its normals' matrix (its inverse transpose, as Mitsuba has it)."""
    if op.children:
        raise op.error("transform operations have no children")
    if op.tag == "translate":
        op.check_attrs(("x", "y", "z", "value"))
        offset = parse_floats(op, "value", (3,)) if "value" in op.attrs else _xyz(op, 0.0)
        return translation(offset), np.eye(3)
    if op.tag == "scale":
        op.check_attrs(("x", "y", "z", "value"))
        factors = parse_floats(op, "value", (1, 3)) if "value" in op.attrs else _xyz(op, 1.0)
        matrix = scaling(factors)
        if not np.all(np.diag(matrix)[:3]):
            raise op.error("a scale of 0 makes the transform singular")
        return matrix, inverse_transpose(matrix)
    if op.tag == "rotate":
        op.check_attrs(("x", "y", "z", "value", "angle"))
        axis = parse_floats(op, "value", (3,)) if "value" in op.attrs else _xyz(op, 0.0)
        if not np.any(axis):
            raise op.error("rotation axis is zero: give x, y, z or value='x, y, z'")
        matrix = rotation(axis, parse_float(op, "angle"))
        return matrix, matrix[:3, :3].copy()
    if op.tag == "lookat":
        op.check_attrs(("origin", "target", "up"))
        origin, target, up = (parse_floats(op, key, (3,)) for key in ("origin", "target", "up"))
        try:
            matrix = lookat(origin, target, up)
        except ValueError as exc:
            raise op.error(str(exc)) from None
        return matrix, inverse_transpose(matrix)
    if op.tag == "matrix":
        op.check_attrs(("value",))
        values = parse_floats(op, "value", (9, 16))
        if values.size == 9:
            matrix = np.eye(4)
            matrix[:3, :3] = values.reshape(3, 3)
        else:
            matrix = values.reshape(4, 4)
            if not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0], rtol=0.0, atol=1e-12):
                raise op.error("the last row of a 4x4 matrix must be 0 0 0 1 (projective transforms are not supported)")
        if abs(np.linalg.det(matrix[:3, :3])) < 1e-300:
            raise op.error("the matrix is singular")
        return matrix, inverse_transpose(matrix)
    raise op.error(f"unknown transform operation <{op.tag}>", _OPERATIONS)
