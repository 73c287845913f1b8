"""Wavefront OBJ triangle meshes: ``v``, ``vn`` and ``f`` records.

Faces may be written ``a``, ``a/t``, ``a//n`` or ``a/t/n`` with 1-based or negative
(relative) indices; polygons with more than three corners are split into a fan. Each
distinct (position, normal) pair becomes one vertex. A file without ``vn`` gets smooth,
angle-weighted vertex normals; a file that gives normals for some face corners but not
for others is refused. Texture coordinates, groups, smoothing groups and materials
(``vt``, ``o``, ``g``, ``s``, ``usemtl``, ``mtllib``) are read past: the scene XML assigns
the BSDF.
"""

from __future__ import annotations

import os

import numpy as np

from .errors import SceneError
from .shapes import TriangleMesh, smooth_vertex_normals

_IGNORED = frozenset(("vt", "vp", "o", "g", "s", "usemtl", "mtllib", "l", "p"))


def load_obj(path: str | os.PathLike) -> TriangleMesh:
    """Read an OBJ file into an object-space :class:`TriangleMesh`."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8", errors="replace") as file:
            lines = file.readlines()
    except OSError as exc:
        raise SceneError(f"cannot read OBJ file: {exc.strerror}", path) from None

    positions: list[tuple[float, float, float]] = []
    normals: list[tuple[float, float, float]] = []
    vertex_of: dict[tuple[int, int], int] = {}
    corners: list[tuple[int, int]] = []  # (position index, normal index or -1) per vertex
    triangles: list[tuple[int, int, int]] = []
    with_normals = without_normals = 0

    for number, raw in enumerate(lines, start=1):
        words = raw.split("#", 1)[0].split()
        if not words:
            continue
        keyword = words[0]
        if keyword == "v":
            positions.append(_vector(words, path, number, "v"))
        elif keyword == "vn":
            normal = _vector(words, path, number, "vn")
            if not any(normal):
                raise SceneError("zero-length normal", path, number, "vn")
            normals.append(normal)
        elif keyword == "f":
            if len(words) < 4:
                raise SceneError("a face needs at least 3 corners", path, number, "f")
            face = []
            for word in words[1:]:
                key = _corner(word, len(positions), len(normals), path, number)
                if key[1] < 0:
                    without_normals += 1
                else:
                    with_normals += 1
                if key not in vertex_of:
                    vertex_of[key] = len(corners)
                    corners.append(key)
                face.append(vertex_of[key])
            triangles += [(face[0], face[k], face[k + 1]) for k in range(1, len(face) - 1)]
            if with_normals and without_normals:
                raise SceneError("some face corners have normals and others do not", path, number, "f")
        elif keyword not in _IGNORED:
            raise SceneError(f"unknown OBJ record '{keyword}'", path, number, keyword, "v, vn, f (and ignored: vt, o, g, s, usemtl, mtllib)")

    if not triangles:
        raise SceneError("the OBJ file has no faces", path)
    index = np.array(corners, dtype=np.int64)
    mesh_positions = np.array(positions, dtype=np.float64)[index[:, 0]]
    mesh_triangles = np.array(triangles, dtype=np.int32)
    if with_normals:
        mesh_normals = np.array(normals, dtype=np.float64)[index[:, 1]]
        mesh_normals /= np.linalg.norm(mesh_normals, axis=1, keepdims=True)
        return TriangleMesh(mesh_positions, mesh_normals, mesh_triangles)
    return TriangleMesh(mesh_positions, smooth_vertex_normals(mesh_positions, mesh_triangles), mesh_triangles,
                        computed_normals=True)


def _vector(words: list[str], path: str, number: int, keyword: str) -> tuple[float, float, float]:
    if len(words) < 4:
        raise SceneError(f"'{keyword}' needs 3 numbers", path, number, keyword)
    try:
        values = (float(words[1]), float(words[2]), float(words[3]))
    except ValueError:
        raise SceneError(f"malformed number in '{' '.join(words)}'", path, number, keyword) from None
    if not all(np.isfinite(values)):
        raise SceneError(f"non-finite number in '{' '.join(words)}'", path, number, keyword)
    return values


def _corner(word: str, n_positions: int, n_normals: int, path: str, number: int) -> tuple[int, int]:
    """(position, normal) 0-based indices of one face corner; normal -1 when absent."""
    parts = word.split("/")
    if len(parts) > 3 or not parts[0]:
        raise SceneError(f"malformed face corner '{word}'", path, number, "f", "a, a/t, a//n, a/t/n")
    position = _index(parts[0], n_positions, word, path, number, "vertex")
    normal = -1
    if len(parts) == 3 and parts[2]:
        normal = _index(parts[2], n_normals, word, path, number, "normal")
    return position, normal


def _index(text: str, count: int, word: str, path: str, number: int, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise SceneError(f"malformed index in face corner '{word}'", path, number, "f") from None
    index = value - 1 if value > 0 else count + value
    if value == 0 or not 0 <= index < count:
        raise SceneError(f"{what} index {value} out of range (have {count})", path, number, "f")
    return index
