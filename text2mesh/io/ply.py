"""Stanford PLY: trimesh decodes binary element tables, the faces are taken as the file stores them.

The polygons come from the raw tables trimesh keeps (``metadata["_ply_raw"]``), not from its
triangles, so that they are fan-triangulated and counted by the repair like every other format's.
Files are walked here row by row where trimesh's reader falls short: binary files whose lists
differ in length from row to row (polygon meshes: trimesh sizes every list by the first row's),
and ascii files (trimesh parses them line by line, several times slower, and fails on a single
row of two lists). ``tristrips`` elements (strips with -1 restarts, as scanners wrote them) are
decoded here too.
"""

from __future__ import annotations

import io
import struct

import numpy as np
from trimesh.exchange.ply import load_ply

from text2mesh.errors import MeshError
from text2mesh.io.raw import RawMesh, parts_of_labels

__all__ = ["read_ply", "read_vertex_properties"]

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_COLOR_NAMES = (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue"))
_STRUCT = {"i1": "b", "u1": "B", "i2": "h", "u2": "H", "i4": "i", "u4": "I", "f4": "f", "f8": "d"}
_UV_NAMES = {"s", "t", "u", "v", "texture_u", "texture_v", "texture_s", "texture_t"}
LABEL_NAMES = ("label", "part", "segment", "region", "group", "material_index", "object_id")
"""Integer face or vertex properties read as part labels (the first present): a face property's
value ``v`` makes the part ``label:v``; a vertex property's gives each face the label most of its
corners carry (the lowest value on a tie)."""


def _truncated(source: str, name: str) -> MeshError:
    return MeshError(f"{source}: PLY data ends inside the '{name}' elements; the file is truncated, re-export it")


def _trimesh_tables(data: bytes) -> dict | None:
    """``{element: (rows, table)}`` of a binary file as trimesh decodes it, or None where it cannot."""
    try:
        elements = load_ply(io.BytesIO(data), fix_texture=False, skip_materials=True)["metadata"]["_ply_raw"]
    except Exception:  # whatever it is, the walker below reads the file or says what is wrong with it
        return None
    tables = {}
    for name, element in elements.items():
        rows, table = element["length"], element.get("data")
        if not isinstance(table, np.ndarray) or len(table) != rows:
            return None
        # Lists are a count and the items, sized by the first row: every count must agree.
        if any(table[k].dtype.names and not (table[k]["f0"] == table[k]["f1"].shape[-1]).all()
               for k in table.dtype.names):
            return None
        tables[name] = (rows, table)
    return tables


def _header(data: bytes, source: str) -> tuple[str, list, int]:
    end = data.find(b"end_header")
    if end < 0:
        raise MeshError(f"{source}: PLY header has no 'end_header'; the file is truncated or corrupt")
    fmt, elements = None, []
    for line in data[:end].decode("latin-1").splitlines()[1:]:
        parts = line.split()
        try:
            if parts[:1] == ["format"]:
                fmt = parts[1]
            elif parts[:1] == ["element"]:
                elements.append((parts[1], int(parts[2]), []))
            elif parts[:2] == ["property", "list"]:
                elements[-1][2].append((parts[4], _TYPES[parts[3]], _TYPES[parts[2]]))
            elif parts[:1] == ["property"]:
                elements[-1][2].append((parts[2], _TYPES[parts[1]], None))
        except (IndexError, KeyError, ValueError):
            raise MeshError(f"{source}: invalid PLY header line {line.strip()!r}; re-export the file") from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshError(f"{source}: unknown PLY format {fmt!r}; expected ascii or binary")
    return fmt, elements, data.find(b"\n", end) + 1 or len(data)


def _walked_tables(data: bytes, source: str) -> dict:
    """``{element: (rows, {property: values or (sizes, values)})}``, reading row after row."""
    fmt, elements, start = _header(data, source)
    ascii_tokens = np.array(data[start:].split(), dtype=object) if fmt == "ascii" else None
    order = ">" if fmt == "binary_big_endian" else "<"
    position, tables = (0 if fmt == "ascii" else start), {}
    for name, count, properties in elements:
        if all(count_kind is None for _, _, count_kind in properties):  # fixed rows: one table
            if ascii_tokens is not None:
                end = position + count * len(properties)
                rows = ascii_tokens[position:end].astype(np.float64).reshape(count, -1) if end <= len(ascii_tokens) else None
            else:
                dtype = np.dtype([(p, order + kind) for p, kind, _ in properties])
                end = position + count * dtype.itemsize
                rows = np.frombuffer(data, dtype, count, position) if end <= len(data) else None
            if rows is None:
                raise _truncated(source, name)
            table = {p: (rows[:, i].astype(kind) if ascii_tokens is not None else rows[p])
                     for i, (p, kind, _) in enumerate(properties)}
            tables.setdefault(name, (count, table))
            position = end
            continue
        starts, sizes = ({p: [] for p, _, _ in properties} for _ in range(2))
        try:  # only the list lengths are read in Python; the values are gathered below
            for _ in range(count):
                for prop, kind, count_kind in properties:
                    length = 1
                    if count_kind and ascii_tokens is not None:
                        length, position = int(ascii_tokens[position]), position + 1
                    elif count_kind:
                        length = struct.unpack_from(order + _STRUCT[count_kind], data, position)[0]
                        position += np.dtype(count_kind).itemsize
                    starts[prop].append(position)
                    sizes[prop].append(length)
                    position += length * (1 if ascii_tokens is not None else np.dtype(kind).itemsize)
        except (IndexError, ValueError, struct.error):
            raise _truncated(source, name) from None
        if position > (len(ascii_tokens) if ascii_tokens is not None else len(data)):
            raise _truncated(source, name)
        table = {}
        for prop, kind, count_kind in properties:
            length = np.asarray(sizes[prop], np.int64)
            first = np.repeat(np.asarray(starts[prop], np.int64), length)
            within = np.arange(len(first)) - np.repeat(np.cumsum(length) - length, length)
            if ascii_tokens is not None:
                values = ascii_tokens[first + within].astype(np.float64).astype(kind)
            else:
                item = np.dtype(order + kind)
                picked = first + within * item.itemsize
                values = np.frombuffer(data, np.uint8)[picked[:, None] + np.arange(item.itemsize)].reshape(-1).view(item)
            table[prop] = (length, values) if count_kind else values
        tables.setdefault(name, (count, table))
    return tables


def _names(table) -> set:
    return set(table.dtype.names or ()) if isinstance(table, np.ndarray) else set(table)


def _scalar(table, name: str) -> np.ndarray:
    return np.asarray(table[name]).reshape(-1)


def _lists(column, rows: int) -> tuple[np.ndarray, np.ndarray]:
    """``(sizes, values)`` of a list property, walked or decoded by trimesh (fields f0 count, f1 items)."""
    if isinstance(column, tuple):
        return column
    items = column["f1"].reshape(rows, -1)
    return np.full(rows, items.shape[1], np.int64), items.reshape(-1)


def _strip_triangles(sizes: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, int]:
    """Triangles of strips (restarting at each -1 and each row), every other one wound the other way."""
    sequence = np.insert(values.astype(np.int64), np.cumsum(sizes)[:-1], -1)
    restart = sequence < 0
    position = np.arange(len(sequence))
    start = np.maximum.accumulate(np.where(restart, position + 1, 0))  # where each strip begins
    i = position[:-2]
    a, b, c = sequence[i], sequence[i + 1], sequence[i + 2]
    odd = (i - start[i]) % 2 == 1
    triangles = np.stack([np.where(odd, b, a), np.where(odd, a, b), c], 1)[(a >= 0) & (b >= 0) & (c >= 0)]
    lengths = np.diff(np.concatenate([[-1], np.flatnonzero(restart), [len(sequence)]])) - 1
    return triangles.reshape(-1, 3), int((lengths >= 3).sum())


def read_ply(data: bytes, source: str, resolver=None) -> RawMesh:
    """Parse PLY bytes: ``x y z`` (+ colour) vertices, ``face`` polygons and ``tristrips``.

    Args:
        data: the file's bytes.
        source: the file name for messages.
        resolver: unused (PLY refers to no other file this project reads).
    """
    if not data.startswith(b"ply"):
        raise MeshError(f"{source}: not a PLY file (it does not start with 'ply'); check the file or its extension")
    binary = b"format ascii" not in data[:data.find(b"end_header")]
    tables = (_trimesh_tables(data) if binary else None) or _walked_tables(data, source)
    _, vertex = tables.get("vertex", (0, {}))
    names = _names(vertex)
    if not {"x", "y", "z"} <= names:
        raise MeshError(f"{source}: PLY has no 'vertex' element with x, y, z; it is not a mesh file")
    vertices = np.stack([_scalar(vertex, k).astype(np.float64) for k in "xyz"], 1)
    colors = None
    channels = next((n for n in _COLOR_NAMES if set(n) <= names), None)
    if channels is not None:
        stacked = np.stack([_scalar(vertex, k) for k in channels], 1)
        if stacked.dtype.kind == "f":
            colors = np.clip(np.nan_to_num(stacked), 0, 1).astype(np.float32)
        else:  # 8 or 16 bits per channel
            colors = (stacked / (65535.0 if stacked.dtype.itemsize == 2 else 255.0)).astype(np.float32)
    sizes, corners = np.zeros(0, np.int64), np.zeros(0)
    rows, face = tables.get("face", (0, {}))
    key = next((k for k in ("vertex_indices", "vertex_index") if k in _names(face)), None)
    if key is not None:
        sizes, corners = _lists(face[key], rows)
    strips = 0
    rows, tristrips = tables.get("tristrips", (0, {}))
    if "vertex_indices" in _names(tristrips):
        triangles, strips = _strip_triangles(*_lists(tristrips["vertex_indices"], rows))
        sizes = np.concatenate([sizes, np.full(len(triangles), 3, np.int64)])
        corners = np.concatenate([corners, triangles.reshape(-1)])
    uvs = bool(_UV_NAMES & names) or "texcoord" in _names(face)
    corners = corners.astype(np.int64)
    return RawMesh(vertices, sizes, corners, colors, texture_coordinates=uvs, strips=strips,
                   parts=_label_parts(vertex, face, sizes, corners))


def read_vertex_properties(data: bytes, source: str, names) -> dict[str, np.ndarray]:
    """Scalar vertex properties of PLY bytes by name, e.g. the ``roughness`` and ``metallic`` of a
    ``--material pbr`` run's mesh.ply: ``{name: [V] float64}`` for each of ``names`` the file has.

    Raises:
        MeshError: not a PLY file, or one that cannot be read.
    """
    if not data.startswith(b"ply"):
        raise MeshError(f"{source}: not a PLY file (it does not start with 'ply'); check the file or its extension")
    binary = b"format ascii" not in data[:data.find(b"end_header")]
    tables = (_trimesh_tables(data) if binary else None) or _walked_tables(data, source)
    _, vertex = tables.get("vertex", (0, {}))
    return {name: _scalar(vertex, name).astype(np.float64) for name in names if name in _names(vertex)}


def _integer_labels(table) -> np.ndarray | None:
    """The first integer :data:`LABEL_NAMES` property of ``table``, or None."""
    for name in LABEL_NAMES:
        if name in _names(table):
            values = _scalar(table, name)
            if values.dtype.kind in "iu":
                return values.astype(np.int64)
    return None


def _label_parts(vertex, face, sizes: np.ndarray, corners: np.ndarray) -> dict[str, np.ndarray]:
    """Parts from a face label property, else from a vertex label property (see :data:`LABEL_NAMES`)."""
    faces = len(sizes)
    labels = _integer_labels(face) if faces else None  # the face element's rows come first, then strips
    if labels is None:
        vertex_labels = _integer_labels(vertex)
        if vertex_labels is None or not faces or len(corners) == 0:
            return {}
        corner_labels = vertex_labels[np.clip(corners, 0, len(vertex_labels) - 1)]  # bad indices: the repair says
        values = np.unique(corner_labels)
        starts = np.cumsum(sizes) - sizes
        counts = np.stack([np.add.reduceat((corner_labels == v).astype(np.int64), np.minimum(starts, len(corners) - 1))
                           for v in values], 1)
        counts[sizes == 0] = 0
        labels = values[np.argmax(counts, axis=1)]  # argmax takes the first, the lowest value, on a tie
    return parts_of_labels("label", labels)
