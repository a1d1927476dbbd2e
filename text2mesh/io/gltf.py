"""glTF 2.0 (.gltf and binary .glb): scenes read with their node transforms, GLB written.

glTF stores vertex colours in linear light; this project's colours are sRGB-encoded (what the
renderer shows), so colours are converted on the way out and back on the way in.
"""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from text2mesh.errors import MeshError
from text2mesh.io.colors import linear_to_srgb, srgb_to_linear
from text2mesh.io.raw import RawMesh, polygons_from_rows

__all__ = ["read_gltf", "write_glb"]

_GLB_MAGIC = b"glTF"
_JSON_CHUNK, _BIN_CHUNK = 0x4E4F534A, 0x004E4942
_COMPONENTS = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_TRIANGLES, _STRIP, _FAN = 4, 5, 6


class _Document:
    def __init__(self, data: bytes, source: str, directory: Path | None):
        self.source = source
        binary = None
        if data[:4] == _GLB_MAGIC:
            self.json, binary = self._split_glb(data)
        else:
            try:
                self.json = json.loads(data.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError):
                raise MeshError(f"{source}: not a glTF file (neither GLB nor JSON); check the file or its extension") from None
        if not isinstance(self.json, dict) or not str(self.json.get("asset", {}).get("version", "")).startswith("2"):
            raise MeshError(f"{source}: not a glTF 2.0 file; re-export it as glTF 2.0")
        required = set(self.json.get("extensionsRequired", []))
        if required:
            raise MeshError(f"{source}: needs glTF extensions {sorted(required)} (e.g. compression); "
                            "export it without them, e.g. `gltf-transform copy` or Blender without Draco")
        self.buffers = [self._buffer(b, binary, directory) for b in self.json.get("buffers", [])]

    def _split_glb(self, data: bytes):
        if len(data) < 20:
            raise MeshError(f"{self.source}: GLB is shorter than its header; the file is truncated")
        _, version, _ = struct.unpack_from("<4sII", data, 0)
        if version != 2:
            raise MeshError(f"{self.source}: GLB version {version} is not supported; re-export as glTF 2.0")
        chunks, offset = {}, 12
        while offset + 8 <= len(data):
            length, kind = struct.unpack_from("<II", data, offset)
            chunks.setdefault(kind, data[offset + 8:offset + 8 + length])
            offset += 8 + length
        if _JSON_CHUNK not in chunks:
            raise MeshError(f"{self.source}: GLB has no JSON chunk; the file is corrupt, re-export it")
        try:
            document = json.loads(chunks[_JSON_CHUNK].decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise MeshError(f"{self.source}: GLB JSON chunk is invalid; the file is corrupt, re-export it") from None
        return document, chunks.get(_BIN_CHUNK)

    def _buffer(self, buffer: dict, binary: bytes | None, directory: Path | None) -> bytes:
        uri = buffer.get("uri")
        if uri is None:
            if binary is None:
                raise MeshError(f"{self.source}: a buffer has no data; the file is corrupt, re-export it")
            return binary
        if uri.startswith("data:"):
            return base64.b64decode(uri.partition(",")[2])
        if directory is None:
            raise MeshError(f"{self.source}: refers to external buffer {uri!r}; load it from a path, not a stream")
        path = directory / unquote(uri)
        if not path.is_file():
            raise MeshError(f"{self.source}: external buffer {path} is missing; keep the .bin next to the .gltf")
        return path.read_bytes()

    def accessor(self, index: int) -> np.ndarray:
        """Accessor ``index`` as a [count, width] array (normalized integers scaled to [0, 1])."""
        acc = self.json["accessors"][index]
        if "sparse" in acc:
            raise MeshError(f"{self.source}: sparse accessors are not supported; re-export without them")
        dtype, width, count = np.dtype(_COMPONENTS[acc["componentType"]]), _WIDTHS[acc["type"]], acc["count"]
        if "bufferView" not in acc:
            return np.zeros((count, width), dtype)
        view = self.json["bufferViews"][acc["bufferView"]]
        buffer = self.buffers[view["buffer"]]
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        stride = view.get("byteStride") or dtype.itemsize * width
        if count and start + stride * (count - 1) + dtype.itemsize * width > len(buffer):
            raise MeshError(f"{self.source}: accessor {index} reads past its buffer; the file is truncated")
        array = np.ndarray((count, width), dtype, buffer, start, (stride, dtype.itemsize)).copy()
        if acc.get("normalized") and dtype.kind in "ui":
            return np.maximum(array / np.iinfo(dtype).max, -1.0)
        return array


def _node_matrix(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T  # stored column-major
    x, y, z, w = node.get("rotation", (0.0, 0.0, 0.0, 1.0))
    rotation = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    matrix = np.eye(4)
    matrix[:3, :3] = rotation * np.asarray(node.get("scale", (1.0, 1.0, 1.0)), dtype=np.float64)
    matrix[:3, 3] = node.get("translation", (0.0, 0.0, 0.0))
    return matrix


def _triangles(indices: np.ndarray, mode: int) -> np.ndarray:
    n = len(indices)
    if mode == _TRIANGLES:
        return indices[: n // 3 * 3].reshape(-1, 3)
    i = np.arange(max(n - 2, 0))
    if mode == _STRIP:  # every other triangle of a strip is wound the other way
        even = i % 2 == 0
        return np.stack([np.where(even, indices[i], indices[i + 1]), np.where(even, indices[i + 1], indices[i]),
                         indices[i + 2]], 1)
    return np.stack([np.full(len(i), indices[0]), indices[i + 1], indices[i + 2]], 1)


def read_gltf(data: bytes, source: str, directory: Path | None = None) -> RawMesh:
    """Merge every triangle primitive of the default scene, each placed by its node's world transform."""
    doc = _Document(data, source, directory)
    nodes, meshes = doc.json.get("nodes", []), doc.json.get("meshes", [])
    scenes = doc.json.get("scenes", [])
    if scenes:
        roots = scenes[doc.json.get("scene", 0)].get("nodes", [])
    else:
        children = {c for node in nodes for c in node.get("children", [])}
        roots = [i for i in range(len(nodes)) if i not in children]
    positions, triangles, colors, skipped, offset = [], [], [], 0, 0
    has_uvs = False
    stack = [(index, np.eye(4), 0) for index in reversed(roots)]
    while stack:
        index, parent, depth = stack.pop()
        if depth > 256:
            raise MeshError(f"{source}: node hierarchy is cyclic or deeper than 256; the file is corrupt")
        node = nodes[index]
        world = parent @ _node_matrix(node)
        stack += [(child, world, depth + 1) for child in reversed(node.get("children", []))]
        if "mesh" not in node:
            continue
        for primitive in meshes[node["mesh"]].get("primitives", []):
            mode = primitive.get("mode", _TRIANGLES)
            if mode not in (_TRIANGLES, _STRIP, _FAN) or "POSITION" not in primitive.get("attributes", {}):
                skipped += 1
                continue
            points = doc.accessor(primitive["attributes"]["POSITION"]).astype(np.float64)
            points = points @ world[:3, :3].T + world[:3, 3]
            if "indices" in primitive:
                indices = doc.accessor(primitive["indices"]).reshape(-1).astype(np.int64)
            else:
                indices = np.arange(len(points), dtype=np.int64)
            faces = _triangles(indices, mode)
            if np.linalg.det(world[:3, :3]) < 0:  # a mirroring transform flips the winding
                faces = faces[:, [0, 2, 1]]
            color = None
            if "COLOR_0" in primitive["attributes"]:
                color = linear_to_srgb(doc.accessor(primitive["attributes"]["COLOR_0"])[:, :3])
            has_uvs = has_uvs or "TEXCOORD_0" in primitive["attributes"]
            positions.append(points)
            triangles.append(faces + offset)
            colors.append(color)
            offset += len(points)
    notes = [f"skipped {skipped} point or line primitives"] if skipped else []
    if len(positions) > 1:
        notes.append(f"merged {len(positions)} triangle primitives with their node transforms")
    if not positions:
        return RawMesh(np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0, np.int64), None, notes)
    merged_colors = None
    if any(c is not None for c in colors):
        merged_colors = np.concatenate([np.ones((len(p), 3)) if c is None else c for p, c in zip(positions, colors)])
        merged_colors = merged_colors.astype(np.float32)
    sizes, corners = polygons_from_rows(np.concatenate(triangles))
    return RawMesh(np.concatenate(positions), sizes, corners, merged_colors, notes, texture_coordinates=has_uvs)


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
