"""Triangle meshes of one shape: the built-in ``rectangle`` and ``cube``, normals, transforms.

A :class:`TriangleMesh` is what every shape reader (``rectangle``, ``cube``, OBJ, PLY)
produces in object space; the loader transforms it to world space and merges all of them
into the scene's one :class:`renderer.scene.model.Mesh`.

* ``rectangle``: [-1, 1]^2 in the z = 0 plane, normal +z (two triangles).
* ``cube``: [-1, 1]^3, 12 triangles, 4 vertices per face so that each face keeps its own
  outward normal (flat shading).
* Triangles wind counter-clockwise seen from the side their normals point to.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .transforms import Transform, transform_normals, transform_points


class TriangleMesh(NamedTuple):
    """Vertices, unit vertex normals and CCW triangles of one shape.

    ``computed_normals`` marks normals that the mesh file did not give
    (:func:`smooth_vertex_normals`): :func:`transformed` computes them again from the
    transformed triangles, as Mitsuba 3 does.
    """

    positions: np.ndarray  # [V, 3] float64
    normals: np.ndarray  # [V, 3] float64, unit
    triangles: np.ndarray  # [T, 3] int32
    computed_normals: bool = False


def rectangle() -> TriangleMesh:
    """The square [-1, 1]^2 at z = 0 facing +z."""
    positions = np.array([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [-1.0, 1.0, 0.0]])
    normals = np.tile([0.0, 0.0, 1.0], (4, 1))
    triangles = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32)
    return TriangleMesh(positions, normals, triangles)


def cube() -> TriangleMesh:
    """The cube [-1, 1]^3 with outward face normals."""
    positions, normals, triangles = [], [], []
    for axis in range(3):
        u_axis, v_axis = (axis + 1) % 3, (axis + 2) % 3  # e_u x e_v = e_axis
        for sign in (1.0, -1.0):
            normal = np.zeros(3)
            normal[axis] = sign
            base = len(positions)
            # Corners in (u, v) order that turns counter-clockwise about ``normal``.
            for u, v in ((-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)):
                corner = normal.copy()
                corner[u_axis], corner[v_axis] = u, v * sign
                positions.append(corner)
                normals.append(normal)
            triangles += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    return TriangleMesh(np.array(positions), np.array(normals), np.array(triangles, dtype=np.int32))


def face_normals(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unnormalised geometric normals [T, 3] (cross product of the edges, length = 2 area)."""
    p0, p1, p2 = (positions[triangles[:, k]] for k in range(3))
    return np.cross(p1 - p0, p2 - p0)


def smooth_vertex_normals(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Vertex normals for meshes that have none: face normals weighted by the corner angle.

    A vertex touched only by degenerate triangles (which are never hit) gets +z.
    """
    n_face = face_normals(positions, triangles)
    length = np.linalg.norm(n_face, axis=1, keepdims=True)
    n_face = np.divide(n_face, length, out=np.zeros_like(n_face), where=length > 0)
    summed = np.zeros_like(positions)
    for corner in range(3):
        here = positions[triangles[:, corner]]
        to_next = positions[triangles[:, (corner + 1) % 3]] - here
        to_prev = positions[triangles[:, (corner + 2) % 3]] - here
        norms = np.linalg.norm(to_next, axis=1) * np.linalg.norm(to_prev, axis=1)
        cosine = np.divide(np.einsum("ij,ij->i", to_next, to_prev), norms, out=np.ones(len(norms)), where=norms > 0)
        angle = np.arccos(np.clip(cosine, -1.0, 1.0))
        np.add.at(summed, triangles[:, corner], n_face * angle[:, None])
    length = np.linalg.norm(summed, axis=1, keepdims=True)
    unit = np.divide(summed, length, out=np.zeros_like(summed), where=length > 0)
    unit[length[:, 0] == 0] = (0.0, 0.0, 1.0)
    return unit


def transformed(mesh: TriangleMesh, transform: Transform) -> TriangleMesh:
    """The mesh mapped by ``transform``: points by its matrix M, normals by its normals' matrix.

    A mirroring transform (negative determinant) would turn counter-clockwise triangles
    clockwise; their winding is reversed so that the geometric normal keeps pointing to
    the side of the (transformed) shading normals, as Mitsuba's rectangle normal does.
    Normals the file did not give are instead computed again from the transformed
    triangles, in their winding, which is what Mitsuba 3 renders: a mirrored mesh without
    normals faces inwards (its one-sided BSDFs are black from outside).
    """
    positions = transform_points(transform.matrix, mesh.positions)
    if mesh.computed_normals:
        return TriangleMesh(positions, smooth_vertex_normals(positions, mesh.triangles), mesh.triangles,
                            computed_normals=True)
    normals = transform_normals(transform.normal_matrix, mesh.normals)
    triangles = mesh.triangles
    if np.linalg.det(transform.matrix[:3, :3]) < 0.0:
        triangles = triangles[:, ::-1]
    return TriangleMesh(positions, normals, np.ascontiguousarray(triangles, dtype=np.int32))
