"""Stanford PLY, ascii and binary (both byte orders): vertices, colours and polygon faces."""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from text2mesh.errors import MeshError
from text2mesh.io.colors import colors_as_uint8
from text2mesh.io.raw import RawMesh

__all__ = ["read_ply", "write_ply"]

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_STRUCT_CODES = {"i1": "b", "u1": "B", "i2": "h", "u2": "H", "i4": "i", "u4": "I", "f4": "f", "f8": "d"}
_COLOR_NAMES = (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue"))


@dataclass
class _Property:
    name: str
    dtype: str  # numpy type code of the value (of the items, for a list)
    count_dtype: str | None = None  # set for list properties


@dataclass
class _Ragged:
    """Rows of different lengths: ``sizes`` [N] and the concatenated ``values``."""

    sizes: np.ndarray
    values: np.ndarray


@dataclass
class _Element:
    name: str
    count: int
    properties: list[_Property]


_UV_NAMES = {"s", "t", "u", "v", "texture_u", "texture_v", "texture_s", "texture_t"}

def _parse_header(data: bytes, source: str) -> tuple[str, list[_Element], int]:
    if not data.startswith(b"ply"):
        raise MeshError(f"{source}: not a PLY file (it does not start with 'ply'); check the file or its extension")
    end = data.find(b"end_header")
    if end < 0:
        raise MeshError(f"{source}: PLY header has no 'end_header'; the file is truncated or corrupt")
    body = data.index(b"\n", end) + 1 if b"\n" in data[end:] else len(data)
    fmt = None
    elements: list[_Element] = []
    for line in data[:end].decode("latin-1").splitlines()[1:]:
        parts = line.split()
        if not parts or parts[0] in ("comment", "obj_info"):
            continue
        try:
            if parts[0] == "format":
                fmt = parts[1]
            elif parts[0] == "element":
                elements.append(_Element(parts[1], int(parts[2]), []))
            elif parts[0] == "property" and parts[1] == "list":
                elements[-1].properties.append(_Property(parts[4], _TYPES[parts[3]], _TYPES[parts[2]]))
            elif parts[0] == "property":
                elements[-1].properties.append(_Property(parts[2], _TYPES[parts[1]]))
        except (IndexError, KeyError, ValueError):
            raise MeshError(f"{source}: invalid PLY header line {line.strip()!r}; re-export the file") from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshError(f"{source}: unknown PLY format {fmt!r}; expected ascii or binary")
    return fmt, elements, body


def _truncated(source: str, element: _Element) -> MeshError:
    return MeshError(f"{source}: PLY data ends inside the {element.count} '{element.name}' elements; "
                     "the file is truncated, re-export it")


def _read_binary(data: bytes, offset: int, element: _Element, order: str, source: str) -> tuple[dict, int]:
    """Columns of one element: scalars as [N] arrays, lists as [N, K] arrays or lists of arrays."""
    props = element.properties
    if all(p.count_dtype is None for p in props):
        dtype = np.dtype([(f"p{i}", order + p.dtype) for i, p in enumerate(props)])
        if offset + dtype.itemsize * element.count > len(data):
            raise _truncated(source, element)
        table = np.frombuffer(data, dtype, element.count, offset)
        return {p.name: table[f"p{i}"] for i, p in enumerate(props)}, offset + dtype.itemsize * element.count
    # Lists usually all have the same length (triangles): guess it from the first row, verify.
    fields, position = [], offset
    for i, p in enumerate(props):
        if p.count_dtype is None:
            fields.append((f"p{i}", order + p.dtype))
            position += np.dtype(p.dtype).itemsize
            continue
        if position + np.dtype(p.count_dtype).itemsize > len(data) and element.count:
            raise _truncated(source, element)
        length = int(np.frombuffer(data, order + p.count_dtype, 1, position)[0]) if element.count else 0
        fields += [(f"n{i}", order + p.count_dtype), (f"p{i}", order + p.dtype, (length,))]
        position += np.dtype(p.count_dtype).itemsize + length * np.dtype(p.dtype).itemsize
    dtype = np.dtype(fields)
    if offset + dtype.itemsize * element.count <= len(data):
        table = np.frombuffer(data, dtype, element.count, offset)
        counts_match = all(
            (table[f"n{i}"] == dtype[f"p{i}"].shape[0]).all() for i, p in enumerate(props) if p.count_dtype)
        if counts_match:
            return {p.name: table[f"p{i}"] for i, p in enumerate(props)}, offset + dtype.itemsize * element.count
    if len(props) == 1:
        return _read_binary_polygons(data, offset, element, order, source)
    columns: dict = {p.name: [] for p in props}
    position = offset
    try:
        for _ in range(element.count):
            for p in props:
                if p.count_dtype is None:
                    columns[p.name].append(np.frombuffer(data, order + p.dtype, 1, position)[0])
                    position += np.dtype(p.dtype).itemsize
                else:
                    length = int(np.frombuffer(data, order + p.count_dtype, 1, position)[0])
                    position += np.dtype(p.count_dtype).itemsize
                    columns[p.name].append(np.frombuffer(data, order + p.dtype, length, position))
                    position += length * np.dtype(p.dtype).itemsize
    except ValueError:
        raise _truncated(source, element) from None
    return columns, position


def _read_binary_polygons(data: bytes, offset: int, element: _Element, order: str, source: str) -> tuple[dict, int]:
    """An element of one list property with rows of different lengths (mixed polygons).

    Only the row lengths are walked in Python; the indices are gathered in one vectorized step.
    """
    prop = element.properties[0]
    count_type, item_type = np.dtype(order + prop.count_dtype), np.dtype(order + prop.dtype)
    unpack = struct.Struct(order + _STRUCT_CODES[prop.count_dtype]).unpack_from
    starts, lengths, position = [], [], offset
    try:
        for _ in range(element.count):
            (length,) = unpack(data, position)
            starts.append(position + count_type.itemsize)
            lengths.append(int(length))
            position += count_type.itemsize + int(length) * item_type.itemsize
    except struct.error:
        raise _truncated(source, element) from None
    if position > len(data):
        raise _truncated(source, element)
    sizes = np.asarray(lengths, dtype=np.int64)
    first = np.repeat(np.asarray(starts, dtype=np.int64), sizes)
    within = np.arange(len(first)) - np.repeat(np.cumsum(sizes) - sizes, sizes)
    item_start = first + within * item_type.itemsize
    raw = np.frombuffer(data, np.uint8)[item_start[:, None] + np.arange(item_type.itemsize)]
    values = raw.reshape(-1).view(item_type)
    return {prop.name: _Ragged(sizes, values)}, position


def _read_ascii(tokens: list[bytes], start: int, element: _Element, source: str) -> tuple[dict, int]:
    props = element.properties
    # Fixed-length rows (all lists as long as the first row's) parse as one numeric table.
    row, position = [], start
    try:
        for p in props:
            if p.count_dtype is None:
                row.append(1)
                position += 1
            else:
                length = int(tokens[position]) if element.count else 0
                row.append(1 + length)
                position += 1 + length
    except (IndexError, ValueError):
        raise _truncated(source, element) from None
    width = sum(row)
    end = start + width * element.count
    if end > len(tokens):
        table = None
    else:
        try:
            table = np.array(tokens[start:end], dtype=np.float64).reshape(element.count, width)
        except ValueError:
            raise MeshError(f"{source}: non-numeric value in the PLY '{element.name}' data; re-export the file") from None
    columns: dict = {}
    if table is not None:
        column, fixed = 0, True
        for p, size in zip(props, row):
            if p.count_dtype is None:
                columns[p.name] = table[:, column]
            else:
                fixed &= bool((table[:, column] == size - 1).all())
                columns[p.name] = table[:, column + 1:column + size]
            column += size
        if fixed:
            return columns, end
    columns = {p.name: [] for p in props}
    position = start
    try:
        for _ in range(element.count):
            for p in props:
                if p.count_dtype is None:
                    columns[p.name].append(float(tokens[position]))
                    position += 1
                else:
                    length = int(tokens[position])
                    columns[p.name].append(np.array(tokens[position + 1:position + 1 + length], dtype=np.float64))
                    if len(columns[p.name][-1]) != length:
                        raise IndexError
                    position += 1 + length
    except (IndexError, ValueError):
        raise _truncated(source, element) from None
    return columns, position


def _faces_of(column) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(column, _Ragged):
        return column.sizes, column.values.astype(np.int64)
    if isinstance(column, np.ndarray):  # fixed-length rows: [F, K]
        rows = column.reshape(len(column), -1)
        return np.full(len(rows), rows.shape[1], np.int64), rows.astype(np.int64).reshape(-1)
    sizes = np.array([len(c) for c in column], dtype=np.int64)
    corners = np.concatenate(column).astype(np.int64) if column else np.zeros(0, np.int64)
    return sizes, corners


def read_ply(data: bytes, source: str, directory: Path | None = None) -> RawMesh:
    """Parse PLY bytes: ``x y z`` (+ ``red green blue``) vertices and ``vertex_indices`` faces."""
    fmt, elements, offset = _parse_header(data, source)
    tokens = data[offset:].split() if fmt == "ascii" else []
    position = 0 if fmt == "ascii" else offset
    order = ">" if fmt == "binary_big_endian" else "<"
    found: dict[str, dict] = {}
    for element in elements:
        if fmt == "ascii":
            columns, position = _read_ascii(tokens, position, element, source)
        else:
            columns, position = _read_binary(data, position, element, order, source)
        found.setdefault(element.name, columns)
    vertex = found.get("vertex")
    if vertex is None or not all(k in vertex for k in "xyz"):
        raise MeshError(f"{source}: PLY has no 'vertex' element with x, y, z; it is not a mesh file")
    vertices = np.stack([np.asarray(vertex[k], dtype=np.float64) for k in "xyz"], 1)
    colors, notes = None, []
    names = next((n for n in _COLOR_NAMES if all(k in vertex for k in n)), None)
    if names is not None:
        raw = np.stack([np.asarray(vertex[k], dtype=np.float64) for k in names], 1)
        kinds = {p.dtype for e in elements if e.name == "vertex" for p in e.properties if p.name in names}
        if kinds & {"f4", "f8"}:
            colors = np.clip(raw, 0, 1)
        else:
            colors = raw / (65535.0 if kinds & {"u2", "i2"} else 255.0)
        colors = colors.astype(np.float32)
    face = found.get("face", {})
    key = next((k for k in ("vertex_indices", "vertex_index") if k in face), None)
    if key is None:
        key = next((k for k, v in face.items() if isinstance(v, (list, _Ragged)) or v.ndim == 2), None)
    if key is None:
        sizes, corners = np.zeros(0, np.int64), np.zeros(0, np.int64)
    else:
        sizes, corners = _faces_of(face[key])
    has_uvs = bool(_UV_NAMES & set(vertex)) or "texcoord" in face
    return RawMesh(vertices, sizes, corners, colors, notes, texture_coordinates=has_uvs)


def write_ply(vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None) -> bytes:
    """Binary little-endian PLY bytes: float32 positions, uchar colours, int32 triangles."""
    vertex_fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colors is not None:
        vertex_fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    table = np.zeros(len(vertices), dtype=vertex_fields)
    for axis, name in enumerate("xyz"):
        table[name] = vertices[:, axis]
    if colors is not None:
        rgb = colors_as_uint8(colors)
        for channel, name in enumerate(("red", "green", "blue")):
            table[name] = rgb[:, channel]
    triangles = np.zeros(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    triangles["n"] = 3
    triangles["i"] = faces
    header = ["ply", "format binary_little_endian 1.0", "comment written by text2mesh",
              f"element vertex {len(vertices)}", "property float x", "property float y", "property float z"]
    if colors is not None:
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    header += [f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    return ("\n".join(header) + "\n").encode("ascii") + table.tobytes() + triangles.tobytes()
