"""Patches for ray-bundle iteration: the scene's triangles subdivided, and Gouraud vertices.

Every triangle ``t`` of the mesh is cut into ``n_t^2`` congruent patches by the regular
lattice of :mod:`renderer.kernels.lattice`, with ``n_t = ceil(longest edge / max_edge)``.
Asked for a patch *count* instead, :func:`subdivide` finds the ``max_edge`` whose count
is nearest to it. The lattice keeps the patch of a ray hit an O(1) function of the
triangle and the hit's barycentrics, so the lines of a bundle are traced against the
scene's triangles only.

A patch stores one value (radiance, per side); the image shows them Gouraud-interpolated:
a *vertex* value is the area-weighted mean of the patches around the vertex. Lattice
vertices at the same place on triangles of one shape with the same material and the same
shading normal are welded into one vertex, so a rectangle's two triangles, or the faces
of a smooth OBJ sphere, shade without seams, while creases (a cube's edges, a wall
meeting the floor) stay sharp.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from renderer.kernels.lattice import lattice_patch, patch_corners, lattice_vertex
from renderer.kernels.jit import jit
from renderer.scene.model import Mesh


class Patches(NamedTuple):
    """The subdivision of a mesh into patches, and the welded Gouraud vertices."""

    tri_n: np.ndarray  # [T] int32 lattice resolution n_t of each triangle
    tri_patch_offset: np.ndarray  # [T] int64 first patch of each triangle (n_t^2 follow)
    tri_vertex_offset: np.ndarray  # [T] int64 first lattice vertex of each triangle
    patch_triangle: np.ndarray  # [P] int32 parent triangle of each patch
    patch_area: np.ndarray  # [P] float64 area of each patch
    patch_center: np.ndarray  # [P, 2] float64 barycentrics (b1, b2) of the patch centroid
    lattice_to_vertex: np.ndarray  # [L] int32 welded vertex of each lattice vertex
    vertex_position: np.ndarray  # [V, 3] float64
    vertex_patch_ptr: np.ndarray  # [V + 1] int64 CSR rows: the patches around a vertex
    vertex_patch: np.ndarray  # [nnz] int32
    vertex_patch_weight: np.ndarray  # [nnz] float64 area share, each row sums to one

    @property
    def n_patches(self) -> int:
        """Number of patches."""
        return len(self.patch_area)

    @property
    def n_vertices(self) -> int:
        """Number of welded Gouraud vertices."""
        return len(self.vertex_position)


def _longest_edges(mesh: Mesh) -> np.ndarray:
    p = mesh.positions[mesh.triangles]  # [T, 3 corners, 3]
    edges = np.stack([p[:, 1] - p[:, 0], p[:, 2] - p[:, 1], p[:, 0] - p[:, 2]], axis=1)
    return np.linalg.norm(edges, axis=2).max(axis=1)


def _resolution(longest: np.ndarray, max_edge: float) -> np.ndarray:
    return np.maximum(1, np.ceil(longest / max_edge - 1e-9)).astype(np.int64)


def _max_edge_for_count(longest: np.ndarray, target: int) -> float:
    """The ``max_edge`` whose patch count ``sum ceil(e_t / h)^2`` is nearest to ``target``."""
    lo, hi = longest.max() * 1e-6, longest.max()  # count(lo) >= target >= count(hi) = T
    if int((_resolution(longest, lo) ** 2).sum()) <= target:
        return lo
    for _ in range(100):  # count is non-increasing in h: bisect to its jump across target
        mid = 0.5 * (lo + hi)
        if int((_resolution(longest, mid) ** 2).sum()) > target:
            lo = mid
        else:
            hi = mid
    count_lo = int((_resolution(longest, lo) ** 2).sum())
    count_hi = int((_resolution(longest, hi) ** 2).sum())
    return lo if count_lo - target < target - count_hi else hi


def subdivide(mesh: Mesh, target_patches: int | None = None, max_edge: float | None = None) -> Patches:
    """Split every triangle of ``mesh`` into congruent patches.

    Give exactly one of ``target_patches`` (the count to come nearest to; at least the
    number of triangles) or ``max_edge`` (no patch edge longer than this, in scene units).
    """
    if (target_patches is None) == (max_edge is None):
        raise ValueError("subdivide: give exactly one of target_patches or max_edge")
    n_tri = len(mesh.triangles)
    if n_tri == 0:
        raise ValueError("subdivide: the mesh has no triangles")
    longest = _longest_edges(mesh)
    if target_patches is not None:
        if int(target_patches) < n_tri:
            raise ValueError(
                f"target_patches: expected at least the number of triangles ({n_tri}), got {target_patches}"
            )
        max_edge = _max_edge_for_count(longest, int(target_patches))
    elif not (math.isfinite(max_edge) and max_edge > 0.0):
        raise ValueError(f"max_edge: expected a positive length, got {max_edge}")
    tri_n = _resolution(longest, max_edge)
    tri_patch_offset = np.concatenate([[0], np.cumsum(tri_n**2)[:-1]]).astype(np.int64)
    tri_vertex_offset = np.concatenate([[0], np.cumsum((tri_n + 1) * (tri_n + 2) // 2)[:-1]]).astype(np.int64)
    n_patches = int((tri_n**2).sum())
    n_lattice = int(((tri_n + 1) * (tri_n + 2) // 2).sum())
    tri_n = tri_n.astype(np.int32)
    patch_triangle, patch_area, patch_center, corners, lattice_pos, lattice_normal = _lattice_tables(
        mesh.positions, mesh.normals, mesh.triangles, tri_n, tri_patch_offset, tri_vertex_offset, n_patches, n_lattice
    )
    lattice_to_vertex, vertex_position = _weld(mesh, tri_n, lattice_pos, lattice_normal)
    ptr, vertex_patch, weight = _vertex_rows(lattice_to_vertex[corners], patch_area, len(vertex_position))
    return Patches(
        tri_n,
        tri_patch_offset,
        tri_vertex_offset,
        patch_triangle,
        patch_area,
        patch_center,
        lattice_to_vertex,
        vertex_position,
        ptr,
        vertex_patch,
        weight,
    )


@jit
def _lattice_tables(positions, normals, triangles, tri_n, tri_patch_offset, tri_vertex_offset, n_patches, n_lattice):
    """Per patch: parent, area, centroid, corner lattice vertices; per lattice vertex: position, normal."""
    patch_triangle = np.empty(n_patches, dtype=np.int32)
    patch_area = np.empty(n_patches)
    patch_center = np.empty((n_patches, 2))
    corners = np.empty((n_patches, 3), dtype=np.int64)
    lattice_pos = np.empty((n_lattice, 3))
    lattice_normal = np.empty((n_lattice, 3))
    for t in range(triangles.shape[0]):
        n = tri_n[t]
        i0, i1, i2 = triangles[t, 0], triangles[t, 1], triangles[t, 2]
        e1 = positions[i1] - positions[i0]
        e2 = positions[i2] - positions[i0]
        area = 0.5 * np.linalg.norm(np.cross(e1, e2)) / (n * n)
        for i in range(n + 1):
            for j in range(n + 1 - i):
                b1, b2 = i / n, j / n
                v = tri_vertex_offset[t] + lattice_vertex(n, i, j)
                lattice_pos[v] = positions[i0] + b1 * e1 + b2 * e2
                m = (1.0 - b1 - b2) * normals[i0] + b1 * normals[i1] + b2 * normals[i2]
                lattice_normal[v] = m / max(np.linalg.norm(m), 1e-300)
        for i in range(n):
            for j in range(n - i):
                for down in range(2 if i + j <= n - 2 else 1):
                    p = tri_patch_offset[t] + lattice_patch(n, i, j, down)
                    c0, c1, c2 = patch_corners(n, i, j, down)
                    corners[p, 0] = tri_vertex_offset[t] + c0
                    corners[p, 1] = tri_vertex_offset[t] + c1
                    corners[p, 2] = tri_vertex_offset[t] + c2
                    patch_triangle[p] = t
                    patch_area[p] = area
                    shift = 2.0 / 3.0 if down == 1 else 1.0 / 3.0
                    patch_center[p, 0] = (i + shift) / n
                    patch_center[p, 1] = (j + shift) / n
    return patch_triangle, patch_area, patch_center, corners, lattice_pos, lattice_normal


def _weld(mesh: Mesh, tri_n: np.ndarray, lattice_pos: np.ndarray, lattice_normal: np.ndarray):
    """Merge lattice vertices that share place, shape, material and shading normal."""
    counts = (tri_n.astype(np.int64) + 1) * (tri_n + 2) // 2
    owner = np.repeat(np.arange(len(tri_n)), counts)
    extent = float(np.ptp(mesh.positions, axis=0).max()) or 1.0
    keys = np.column_stack(
        [
            mesh.shape[owner].astype(np.int64),
            mesh.material[owner].astype(np.int64),
            np.round(lattice_pos / (1e-7 * extent)).astype(np.int64),
            np.round(lattice_normal * 1e4).astype(np.int64),
        ]
    )
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    return inverse.reshape(-1).astype(np.int32), lattice_pos[first]


def _vertex_rows(patch_vertices: np.ndarray, patch_area: np.ndarray, n_vertices: int):
    """CSR rows vertex -> (patch, area share) from each patch's three corner vertices."""
    vertex = patch_vertices.reshape(-1)
    patch = np.repeat(np.arange(len(patch_area), dtype=np.int32), 3)
    order = np.lexsort((patch, vertex))
    vertex, patch = vertex[order], patch[order]
    area = patch_area[patch]
    ptr = np.zeros(n_vertices + 1, dtype=np.int64)
    np.add.at(ptr, vertex + 1, 1)
    ptr = np.cumsum(ptr)
    total = np.add.reduceat(area, ptr[:-1])
    weight = area / np.repeat(total, np.diff(ptr))
    return ptr, patch, weight


def vertex_values(patches: Patches, patch_values: np.ndarray) -> np.ndarray:
    """Gouraud vertex values ``[V, ...]`` from per-patch values ``[P, ...]`` (area-weighted means)."""
    patch_values = np.asarray(patch_values, dtype=np.float64)
    if patch_values.shape[0] != patches.n_patches:
        raise ValueError(f"patch_values: expected {patches.n_patches} rows (one per patch), got {patch_values.shape[0]}")
    flat = patch_values.reshape(patches.n_patches, -1)
    weighted = flat[patches.vertex_patch] * patches.vertex_patch_weight[:, None]
    out = np.add.reduceat(weighted, patches.vertex_patch_ptr[:-1], axis=0)
    return out.reshape((patches.n_vertices,) + patch_values.shape[1:])
