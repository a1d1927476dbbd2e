"""The writers: binary PLY, OBJ with ``v x y z r g b`` colours, and GLB with vertex colours.

They stay short and exact rather than going through trimesh's exporters, which are not equal:
trimesh writes OBJ colours from 8-bit RGBA (losing the float colours), glTF colours as 8-bit sRGB
values where glTF wants linear light and without the matte double-sided material vertex colours
need, and PLY with an alpha channel (and it needs a ``Trimesh`` built first).
"""

from __future__ import annotations

import json
import struct

import numpy as np

from text2mesh.io.colors import colors_as_uint8, srgb_to_linear

__all__ = ["write_ply", "write_obj", "write_glb"]

_GLB_MAGIC = b"glTF"
_JSON_CHUNK, _BIN_CHUNK = 0x4E4F534A, 0x004E4942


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


def _rows(array: np.ndarray, prefix: str, fmt: str) -> str:
    line = prefix + " " + " ".join([fmt] * array.shape[1]) + "\n"
    return "".join(line % tuple(row) for row in array.tolist())


def write_obj(vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None) -> bytes:
    """OBJ bytes: ``v x y z [r g b]`` lines (colours as floats in [0, 1]) and 1-based faces."""
    table = vertices if colors is None else np.concatenate([vertices, colors], 1)
    text = "# written by text2mesh\n" + _rows(table.astype(np.float64), "v", "%.9g") + _rows(faces + 1, "f", "%d")
    return text.encode("ascii")


def _padded(data: bytes, fill: bytes) -> bytes:
    return data + fill * (-len(data) % 4)


def write_glb(vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None, normals: np.ndarray) -> bytes:
    """GLB bytes: one mesh with POSITION, NORMAL, COLOR_0 (linear, float) and uint32 indices."""
    arrays = [vertices.astype("<f4"), normals.astype("<f4")]
    attributes = {"POSITION": 0, "NORMAL": 1}
    if colors is not None:
        arrays.append(srgb_to_linear(colors).astype("<f4"))
        attributes["COLOR_0"] = 2
    arrays.append(faces.astype("<u4").reshape(-1))
    views, accessors, blob = [], [], b""
    for i, array in enumerate(arrays):
        is_index = i == len(arrays) - 1
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": array.nbytes,
                      "target": 34963 if is_index else 34962})
        accessor = {"bufferView": i, "componentType": 5125 if is_index else 5126,
                    "count": int(len(array)), "type": "SCALAR" if is_index else "VEC3"}
        if i == 0:
            accessor["min"] = vertices.min(0).astype(float).tolist() if len(vertices) else [0, 0, 0]
            accessor["max"] = vertices.max(0).astype(float).tolist() if len(vertices) else [0, 0, 0]
        accessors.append(accessor)
        blob = _padded(blob + array.tobytes(), b"\0")
    document = {
        "asset": {"version": "2.0", "generator": "text2mesh"},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": attributes, "indices": len(arrays) - 1, "material": 0, "mode": 4}]}],
        # Matte and double-sided: the default glTF material is fully metallic, which renders
        # vertex colours nearly black; open meshes need both sides.
        "materials": [{"pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1, 1], "metallicFactor": 0.0,
                                                "roughnessFactor": 1.0}, "doubleSided": True}],
        "buffers": [{"byteLength": len(blob)}], "bufferViews": views, "accessors": accessors,
    }
    json_chunk = _padded(json.dumps(document, separators=(",", ":")).encode("utf-8"), b" ")
    total = 12 + 8 + len(json_chunk) + 8 + len(blob)
    return (struct.pack("<4sII", _GLB_MAGIC, 2, total) + struct.pack("<II", len(json_chunk), _JSON_CHUNK) + json_chunk
            + struct.pack("<II", len(blob), _BIN_CHUNK) + blob)
