"""Stanford PLY triangle meshes: ASCII and binary (little or big endian).

Read: the ``vertex`` element's ``x y z`` and, when all three are present, ``nx ny nz``;
the ``face`` element's list property ``vertex_indices`` (or ``vertex_index``), polygons
split into fans. Other properties and elements are read past. A mesh without normals
gets smooth, angle-weighted vertex normals. Binary bodies are decoded with numpy in one
pass when every face has the same corner count, and record by record otherwise.
"""

from __future__ import annotations

import os
import struct
from typing import NamedTuple

import numpy as np

from .errors import SceneError
from .shapes import TriangleMesh, smooth_vertex_normals

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}


class _Property(NamedTuple):
    name: str
    dtype: str  # numpy type code without byte order; for a list, the item type
    count_dtype: str | None  # the list length's type, None for a scalar property


class _Element(NamedTuple):
    name: str
    count: int
    properties: list[_Property]
    line: int


def load_ply(path: str | os.PathLike) -> TriangleMesh:
    """Read a PLY file into an object-space :class:`TriangleMesh`."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as file:
            data = file.read()
    except OSError as exc:
        raise SceneError(f"cannot read PLY file: {exc.strerror}", path) from None
    byte_order, elements, body_start, body_line = _header(data, path)
    if byte_order is None:
        columns = _ascii_body(data[body_start:], elements, path, body_line)
    else:
        columns = _binary_body(data, body_start, elements, byte_order, path)
    return _mesh(columns, elements, path)


def _header(data: bytes, path: str) -> tuple[str | None, list[_Element], int, int]:
    """Byte order (``None`` for ASCII), elements, body offset and first body line."""
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise SceneError("not a PLY file (no 'ply' magic or no 'end_header')", path, 1)
    newline = data.find(b"\n", end)
    body_start = len(data) if newline < 0 else newline + 1
    lines = data[:end].decode("ascii", errors="replace").splitlines()
    byte_order, elements = "", []
    for number, line in enumerate(lines[1:], start=2):
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            if len(words) != 3 or words[1] not in _FORMATS:
                raise SceneError(f"unsupported format line '{line}'", path, number, "format", ", ".join(_FORMATS))
            byte_order = _FORMATS[words[1]]
        elif words[0] == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise SceneError(f"malformed element line '{line}'", path, number, "element")
            elements.append(_Element(words[1], int(words[2]), [], number))
        elif words[0] == "property":
            if not elements:
                raise SceneError("property before any element", path, number, "property")
            elements[-1].properties.append(_property(words, line, path, number))
        else:
            raise SceneError(f"unknown header line '{line}'", path, number, words[0], "format, element, property, comment, obj_info")
    if byte_order == "":
        raise SceneError("the header has no format line", path, 1)
    return byte_order, elements, body_start, len(lines) + 2  # the line after end_header


def _property(words: list[str], line: str, path: str, number: int) -> _Property:
    types = ", ".join(_TYPES)
    if len(words) == 5 and words[1] == "list":
        if words[2] not in _TYPES or words[3] not in _TYPES:
            raise SceneError(f"unknown type in '{line}'", path, number, "property", types)
        return _Property(words[4], _TYPES[words[3]], _TYPES[words[2]])
    if len(words) != 3 or words[1] not in _TYPES:
        raise SceneError(f"malformed property line '{line}'", path, number, "property", types)
    return _Property(words[2], _TYPES[words[1]], None)


def _ascii_body(body: bytes, elements: list[_Element], path: str, first_line: int) -> dict:
    """Columns {(element, property): array or list of arrays} of an ASCII body."""
    lines = body.decode("ascii", errors="replace").splitlines()
    columns, cursor = {}, 0
    for element in elements:
        values = {p.name: [] for p in element.properties}
        for record in range(element.count):
            while cursor < len(lines) and not lines[cursor].strip():
                cursor += 1
            number = first_line + cursor
            if cursor >= len(lines):
                raise SceneError(f"file ends inside element '{element.name}' (record {record} of {element.count})", path, number)
            words, cursor = lines[cursor].split(), cursor + 1
            at = 0
            for prop in element.properties:
                try:
                    if prop.count_dtype is None:
                        values[prop.name].append(float(words[at]))
                        at += 1
                    else:
                        length = int(words[at])
                        parse = float if prop.dtype.startswith("f") else int
                        values[prop.name].append([parse(w) for w in words[at + 1 : at + 1 + length]])
                        if len(values[prop.name][-1]) != length:
                            raise IndexError
                        at += 1 + length
                except (ValueError, IndexError):
                    raise SceneError(f"malformed {element.name} record '{' '.join(words)}'", path, number, element.name) from None
        for prop in element.properties:
            column = values[prop.name]
            columns[element.name, prop.name] = column if prop.count_dtype else np.array(column, dtype=np.float64)
    return columns


def _binary_body(data: bytes, offset: int, elements: list[_Element], order: str, path: str) -> dict:
    """Columns {(element, property): array, or [N, k] array / list of arrays for lists}."""
    columns = {}
    for element in elements:
        try:
            offset = _binary_element(data, offset, element, order, columns)
        except (ValueError, struct.error):
            raise SceneError(f"file ends inside element '{element.name}' (byte {offset})", path, None, element.name) from None
    return columns


def _binary_element(data: bytes, offset: int, element: _Element, order: str, columns: dict) -> int:
    lists = [p for p in element.properties if p.count_dtype]
    fields = []
    if lists and element.count == 0:
        columns.update({(element.name, p.name): np.zeros((0, 3) if p.count_dtype else 0) for p in element.properties})
        return offset
    if lists:
        # Fast path: guess each list's length from the first record, then check every record.
        probe, lengths = offset, {}
        for prop in element.properties:
            if prop.count_dtype is None:
                probe += np.dtype(prop.dtype).itemsize
            else:
                lengths[prop.name] = int(np.frombuffer(data, order + prop.count_dtype, 1, probe)[0])
                probe += np.dtype(prop.count_dtype).itemsize + lengths[prop.name] * np.dtype(prop.dtype).itemsize
    for prop in element.properties:
        if prop.count_dtype is None:
            fields.append((prop.name, order + prop.dtype))
        else:
            fields.append((prop.name + "#count", order + prop.count_dtype))
            fields.append((prop.name, order + prop.dtype, (lengths[prop.name],)))
    record_type = np.dtype(fields)
    if element.count * record_type.itemsize > len(data) - offset:
        if not lists:
            raise ValueError("truncated")
    else:
        table = np.frombuffer(data, record_type, element.count, offset)
        if all(np.all(table[p.name + "#count"] == lengths[p.name]) for p in lists):
            for prop in element.properties:
                columns[element.name, prop.name] = table[prop.name].astype(np.float64 if prop.count_dtype is None else np.int64)
            return offset + element.count * record_type.itemsize
    return _binary_records(data, offset, element, order, columns)


def _binary_records(data: bytes, offset: int, element: _Element, order: str, columns: dict) -> int:
    """Slow path: decode record by record (lists of varying length)."""
    values = {p.name: [] for p in element.properties}
    for _ in range(element.count):
        for prop in element.properties:
            if prop.count_dtype is None:
                (value,) = struct.unpack_from(order + np.dtype(prop.dtype).char, data, offset)
                offset += np.dtype(prop.dtype).itemsize
                values[prop.name].append(value)
            else:
                (length,) = struct.unpack_from(order + np.dtype(prop.count_dtype).char, data, offset)
                offset += np.dtype(prop.count_dtype).itemsize
                values[prop.name].append(np.frombuffer(data, order + prop.dtype, length, offset).astype(np.int64))
                if len(values[prop.name][-1]) != length:
                    raise ValueError("truncated")
                offset += length * np.dtype(prop.dtype).itemsize
    for prop in element.properties:
        column = values[prop.name]
        columns[element.name, prop.name] = column if prop.count_dtype else np.array(column, dtype=np.float64)
    return offset


def _mesh(columns: dict, elements: list[_Element], path: str) -> TriangleMesh:
    by_name = {e.name: e for e in elements}
    vertex, face = by_name.get("vertex"), by_name.get("face")
    if vertex is None or face is None:
        raise SceneError("a PLY mesh needs 'vertex' and 'face' elements", path, 1)
    names = {p.name for p in vertex.properties}
    if not {"x", "y", "z"} <= names:
        raise SceneError("the vertex element needs properties x, y, z", path, vertex.line, "vertex")
    positions = np.stack([columns["vertex", axis] for axis in "xyz"], axis=1)
    index_name = next((p.name for p in face.properties if p.name in ("vertex_indices", "vertex_index") and p.count_dtype), None)
    if index_name is None:
        raise SceneError("the face element needs a list property vertex_indices", path, face.line, "face")
    triangles = _fans(columns["face", index_name], path, face.line)
    if triangles.size and (triangles.min() < 0 or triangles.max() >= len(positions)):
        raise SceneError(f"a face index is out of range (have {len(positions)} vertices)", path, face.line, "face")
    if not np.all(np.isfinite(positions)):
        raise SceneError("non-finite vertex position", path, vertex.line, "vertex")
    normals_given = {"nx", "ny", "nz"} <= names
    if normals_given:
        normals = np.stack([columns["vertex", axis] for axis in ("nx", "ny", "nz")], axis=1)
        length = np.linalg.norm(normals, axis=1, keepdims=True)
        if not np.all(np.isfinite(length)) or np.any(length == 0.0):
            bad = int(np.argmax(~np.isfinite(length[:, 0]) | (length[:, 0] == 0.0)))
            raise SceneError(f"vertex {bad} has a zero or non-finite normal", path, vertex.line, "vertex")
        normals = normals / length
    else:
        normals = smooth_vertex_normals(positions, triangles)
    if not len(triangles):
        raise SceneError("the PLY file has no faces", path, face.line, "face")
    return TriangleMesh(positions, normals, triangles, computed_normals=not normals_given)


def _fans(faces, path: str, line: int) -> np.ndarray:
    """Triangles [T, 3] from polygons: a [F, k] array or a list of index sequences."""
    if isinstance(faces, np.ndarray):
        if faces.shape[1] < 3:
            raise SceneError("a face needs at least 3 corners", path, line, "face")
        parts = [faces[:, [0, k, k + 1]] for k in range(1, faces.shape[1] - 1)]
        triangles = np.stack(parts, axis=1).reshape(-1, 3)
        return np.ascontiguousarray(triangles, dtype=np.int32)
    triangles = []
    for number, polygon in enumerate(faces):
        if len(polygon) < 3:
            raise SceneError(f"face {number} has {len(polygon)} corners, needs at least 3", path, line, "face")
        triangles += [(polygon[0], polygon[k], polygon[k + 1]) for k in range(1, len(polygon) - 1)]
    return np.array(triangles, dtype=np.float64).astype(np.int32).reshape(-1, 3)
