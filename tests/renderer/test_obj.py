"""OBJ meshes: the face forms, vertex sharing, generated normals and errors with file:line."""

from __future__ import annotations

import numpy as np
import pytest

from renderer.scene import SceneError
from renderer.scene.obj import load_obj
from renderer.scene.shapes import face_normals


def obj(tmp_path, text: str, name: str = "mesh.obj"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_positions_normals_and_shared_vertices(tmp_path):
    text = """# a square from two triangles sharing an edge
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
vn 0 0 2
f 1//1 2//1 3//1
f 1//1 3//1 4//1
"""
    mesh = load_obj(obj(tmp_path, text))
    assert mesh.positions.shape == (4, 3)  # (position, normal) pairs are shared
    np.testing.assert_array_equal(mesh.triangles, [[0, 1, 2], [0, 2, 3]])
    np.testing.assert_allclose(mesh.normals, np.tile([0, 0, 1], (4, 1)))  # normalised
    assert mesh.triangles.dtype == np.int32


def test_same_position_with_two_normals_gives_two_vertices(tmp_path):
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvn 0 0 1\nvn 1 0 0\nf 1//1 2//1 3//1\nf 1//2 3//2 4//2\n"
    mesh = load_obj(obj(tmp_path, text))
    assert len(mesh.positions) == 6


def test_face_forms_negative_indices_and_fans(tmp_path):
    text = """o thing
g group
s 1
mtllib x.mtl
usemtl red
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
vt 0 0
vn 0 0 1
f 1/1/1 2/1/1 3/1/1 4/1/1
f -4 -3 -2
f 1/1 2/1 4/1
"""
    with pytest.raises(SceneError, match="some face corners have normals and others do not"):
        load_obj(obj(tmp_path, text))
    text = text.replace("f 1/1/1 2/1/1 3/1/1 4/1/1\n", "f 1/1 2/1 3/1 4/1\n")
    mesh = load_obj(obj(tmp_path, text))
    assert len(mesh.triangles) == 4  # a quad fan and two triangles
    np.testing.assert_array_equal(mesh.positions[mesh.triangles[2]], [[0, 0, 0], [1, 0, 0], [1, 1, 0]])
    assert np.all(face_normals(mesh.positions, mesh.triangles)[:, 2] > 0)


def test_generated_normals_are_angle_weighted(tmp_path):
    # Vertex 1 (the origin) has a 90-degree corner in a small triangle of the z = 0 plane
    # and a 45-degree corner in a large triangle of the x = 0 plane.
    text = """v 0 0 0
v 1 0 0
v 0 1 0
v 0 10 0
v 0 10 10
f 1 2 3
f 1 4 5
"""
    mesh = load_obj(obj(tmp_path, text))
    expected = np.array([np.pi / 4, 0.0, np.pi / 2])  # +x weighted by 45 deg, +z by 90 deg
    np.testing.assert_allclose(mesh.normals[0], expected / np.linalg.norm(expected), atol=1e-12)
    np.testing.assert_allclose(mesh.normals[1], [0, 0, 1])
    np.testing.assert_allclose(mesh.normals[3], [1, 0, 0])


def test_errors_name_file_and_line(tmp_path):
    cases = [
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 5\n", 4, "vertex index 5 out of range"),
        ("v 0 0 0\nv 1 0 x\n", 2, "malformed number"),
        ("v 0 0\n", 1, "'v' needs 3 numbers"),
        ("v 0 0 0\nvn 0 0 0\n", 2, "zero-length normal"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", 4, "at least 3 corners"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3//9\n", 4, "normal index 9 out of range"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n", 4, "vertex index 0 out of range"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 a\n", 4, "malformed index"),
        ("v 0 0 0\ncurv 0 1\n", 2, "unknown OBJ record 'curv'"),
        ("v 0 0 inf\n", 1, "non-finite"),
    ]
    for text, line, words in cases:
        path = obj(tmp_path, text)
        with pytest.raises(SceneError) as info:
            load_obj(path)
        assert str(info.value).startswith(f"{path}:{line}: "), str(info.value)
        assert words in str(info.value), str(info.value)
    with pytest.raises(SceneError, match="has no faces"):
        load_obj(obj(tmp_path, "v 0 0 0\n"))
    with pytest.raises(SceneError, match="cannot read OBJ file"):
        load_obj(tmp_path / "absent.obj")
