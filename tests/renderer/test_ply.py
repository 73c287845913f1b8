"""PLY meshes: ASCII and binary (both byte orders), normals, polygons, extra data, errors."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from renderer.scene import SceneError
from renderer.scene.ply import load_ply

POSITIONS = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)
NORMALS = np.array([[0, 0, 2], [0, 0, 1], [0, 1, 1], [1, 0, 0], [0, -3, 0]], dtype=np.float64)
FACES = [[0, 1, 2, 3], [0, 1, 4], [1, 2, 4]]  # a quad and two triangles


def header(fmt: str, normals: bool, faces: list, extra: bool) -> str:
    lines = ["ply", f"format {fmt} 1.0", "comment made by the test", f"element vertex {len(POSITIONS)}"]
    lines += [f"property float {a}" for a in "xyz"]
    if normals:
        lines += [f"property double {a}" for a in ("nx", "ny", "nz")]
    if extra:
        lines += ["property uchar red"]
    lines += [f"element face {len(faces)}", "property list uchar uint vertex_indices"]
    if extra:
        lines += ["property int flags", "element edge 1", "property int vertex1", "property int vertex2"]
    return "\n".join(lines + ["end_header"]) + "\n"


def write_ply(path, fmt="ascii", normals=False, faces=FACES, extra=False):
    text = header(fmt, normals, faces, extra).encode()
    if fmt == "ascii":
        rows = []
        for i, p in enumerate(POSITIONS):
            row = [*p, *(NORMALS[i] if normals else [])] + ([7] if extra else [])
            rows.append(" ".join(str(v) for v in row))
        rows += [" ".join(str(v) for v in [len(f), *f] + ([0] if extra else [])) for f in faces]
        if extra:
            rows.append("0 1")
        body = ("\n".join(rows) + "\n").encode()
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        body = b""
        for i, p in enumerate(POSITIONS):
            body += struct.pack(order + "3f", *p)
            if normals:
                body += struct.pack(order + "3d", *NORMALS[i])
            if extra:
                body += struct.pack(order + "B", 7)
        for f in faces:
            body += struct.pack(order + "B" + "I" * len(f), len(f), *f)
            if extra:
                body += struct.pack(order + "i", 0)
        if extra:
            body += struct.pack(order + "2i", 0, 1)
    path.write_bytes(text + body)
    return path


FORMATS = ["ascii", "binary_little_endian", "binary_big_endian"]


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("extra", [False, True])
def test_read_positions_normals_and_fans(tmp_path, fmt, extra):
    mesh = load_ply(write_ply(tmp_path / "m.ply", fmt, normals=True, extra=extra))
    np.testing.assert_allclose(mesh.positions, POSITIONS)
    np.testing.assert_allclose(mesh.normals, NORMALS / np.linalg.norm(NORMALS, axis=1, keepdims=True))
    np.testing.assert_array_equal(mesh.triangles, [[0, 1, 2], [0, 2, 3], [0, 1, 4], [1, 2, 4]])
    assert mesh.triangles.dtype == np.int32


@pytest.mark.parametrize("fmt", FORMATS)
def test_uniform_triangles_and_generated_normals(tmp_path, fmt):
    faces = [[0, 1, 2], [0, 2, 3]]
    mesh = load_ply(write_ply(tmp_path / "m.ply", fmt, faces=faces))
    np.testing.assert_array_equal(mesh.triangles, faces)
    np.testing.assert_allclose(mesh.normals[:4], np.tile([0, 0, 1], (4, 1)))


def test_binary_fast_path_large_mesh(tmp_path):
    rng = np.random.default_rng(1)
    positions = rng.random((1000, 3)).astype("<f4")
    faces = rng.integers(0, 1000, (5000, 3)).astype("<i4")
    head = (
        "ply\nformat binary_little_endian 1.0\nelement vertex 1000\nproperty float x\nproperty float y\n"
        "property float z\nelement face 5000\nproperty list uchar int vertex_index\nend_header\n"
    ).encode()
    records = np.zeros(5000, dtype=[("n", "u1"), ("i", "<i4", (3,))])
    records["n"], records["i"] = 3, faces
    path = tmp_path / "big.ply"
    path.write_bytes(head + positions.tobytes() + records.tobytes())
    mesh = load_ply(path)
    np.testing.assert_allclose(mesh.positions, positions)
    np.testing.assert_array_equal(mesh.triangles, faces)


@pytest.mark.parametrize("fmt", ["binary_little_endian", "binary_big_endian"])
def test_truncated_binary_file(tmp_path, fmt):
    path = write_ply(tmp_path / "m.ply", fmt)
    path.write_bytes(path.read_bytes()[:-3])
    with pytest.raises(SceneError, match=r"m.ply: face: file ends inside element 'face'"):
        load_ply(path)


def test_header_errors_name_the_line(tmp_path):
    path = write_ply(tmp_path / "m.ply")
    good = path.read_text()
    cases = [
        (good.replace("format ascii", "format binary_middle_endian"), 2, "unsupported format"),
        (good.replace("property float y", "property quad y"), 6, "malformed property line"),
        (good.replace("property list uchar uint", "property list uchar ulong"), 9, "unknown type"),
        (good.replace("comment made by the test", "colour blue"), 3, "unknown header line"),
        (good.replace("property float x", "property float w"), 4, "needs properties x, y, z"),
        (good.replace("vertex_indices", "corners"), 8, "needs a list property vertex_indices"),
    ]
    for text, line, words in cases:
        path.write_text(text)
        with pytest.raises(SceneError) as info:
            load_ply(path)
        assert str(info.value).startswith(f"{path}:{line}: "), str(info.value)
        assert words in str(info.value)
    path.write_text("plx\n")
    with pytest.raises(SceneError, match="not a PLY file"):
        load_ply(path)


def test_body_errors(tmp_path):
    path = write_ply(tmp_path / "m.ply")
    good = path.read_text()
    path.write_text(good.replace("\n1.0 0.0 0.0\n", "\n1.0 zero 0.0\n"))
    with pytest.raises(SceneError, match=r"m.ply:12: vertex: malformed vertex record"):
        load_ply(path)
    path.write_text(good.replace("3 0 1 4", "3 0 1 9"))
    with pytest.raises(SceneError, match="face index is out of range"):
        load_ply(path)
    path.write_text(good.rsplit("\n", 2)[0] + "\n")
    with pytest.raises(SceneError, match="file ends inside element 'face'"):
        load_ply(path)
    normals = write_ply(tmp_path / "n.ply", normals=True)
    normals.write_text(normals.read_text().replace("0.0 -3.0 0.0", "0.0 0.0 0.0"))
    with pytest.raises(SceneError, match="vertex 4 has a zero or non-finite normal"):
        load_ply(normals)
