"""The writers: binary PLY, OBJ with ``v x y z r g b`` colours, GLB with vertex colours, and the
textured GLB and OBJ + MTL of a UV-mapped copy.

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

__all__ = ["write_ply", "write_obj", "write_glb", "write_textured_glb", "write_textured_obj"]

_GLB_MAGIC = b"glTF"
_JSON_CHUNK, _BIN_CHUNK = 0x4E4F534A, 0x004E4942


def write_ply(vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None,
              material: dict[str, np.ndarray] | None = None) -> bytes:
    """Binary little-endian PLY bytes: float32 positions, uchar colours, int32 triangles.

    Args:
        vertices: ``[V, 3]``; faces: ``[F, 3]``; colors: ``[V, 3]`` float in [0, 1], or None.
        material: ``{"roughness": [V], "metallic": [V]}`` float in [0, 1], written as float
            vertex properties of those names after the colours (kept exact: no 8-bit rounding,
            since a roughness step of 1/255 shows in a highlight); None writes none.
    """
    material = material or {}
    vertex_fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colors is not None:
        vertex_fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vertex_fields += [(name, "<f4") for name in material]
    table = np.zeros(len(vertices), dtype=vertex_fields)
    for axis, name in enumerate("xyz"):
        table[name] = vertices[:, axis]
    if colors is not None:
        rgb = colors_as_uint8(colors)
        for channel, name in enumerate(("red", "green", "blue")):
            table[name] = rgb[:, channel]
    for name, values in material.items():
        table[name] = values
    triangles = np.zeros(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    triangles["n"] = 3
    triangles["i"] = faces
    header = ["ply", "format binary_little_endian 1.0", "comment written by text2mesh",
              f"element vertex {len(vertices)}", "property float x", "property float y", "property float z"]
    if colors is not None:
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    header += [f"property float {name}" for name in material]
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


def _glb(document: dict, arrays: list[tuple[np.ndarray, int, str]], images: list[bytes] = ()) -> bytes:
    """Assemble a GLB: ``document`` plus one buffer of vertex/index arrays and embedded PNG images.

    Args:
        document: the glTF JSON without buffers, bufferViews, accessors and images.
        arrays: ``(array, target, type)``, one accessor each, numbered in order; ``target`` 34962
            for vertex attributes, 34963 for indices; the first is POSITION (gets min and max).
        images: PNG files, one glTF image each (numbered in order), in bufferViews after the arrays.
    """
    views, accessors, blob = [], [], b""
    for i, (array, target, kind) in enumerate(arrays):
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": array.nbytes, "target": target})
        accessor = {"bufferView": i, "componentType": 5125 if array.dtype == np.dtype("<u4") else 5126,
                    "count": int(len(array) if kind != "SCALAR" else array.size), "type": kind}
        if i == 0:
            accessor["min"] = array.min(0).astype(float).tolist() if len(array) else [0, 0, 0]
            accessor["max"] = array.max(0).astype(float).tolist() if len(array) else [0, 0, 0]
        accessors.append(accessor)
        blob = _padded(blob + array.tobytes(), b"\0")
    pictures = []
    for image in images:
        pictures.append({"bufferView": len(views), "mimeType": "image/png"})
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(image)})
        blob = _padded(blob + image, b"\0")
    document = {"asset": {"version": "2.0", "generator": "text2mesh"}, **document,
                "buffers": [{"byteLength": len(blob)}], "bufferViews": views, "accessors": accessors}
    if pictures:
        document["images"] = pictures
    json_chunk = _padded(json.dumps(document, separators=(",", ":")).encode("utf-8"), b" ")
    total = 12 + 8 + len(json_chunk) + 8 + len(blob)
    return (struct.pack("<4sII", _GLB_MAGIC, 2, total) + struct.pack("<II", len(json_chunk), _JSON_CHUNK) + json_chunk
            + struct.pack("<II", len(blob), _BIN_CHUNK) + blob)


def _one_mesh(attributes: dict, indices: int, material: dict) -> dict:
    return {"scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
            "meshes": [{"primitives": [{"attributes": attributes, "indices": indices, "material": 0, "mode": 4}]}],
            "materials": [material]}


# Matte and double-sided: the default glTF material is fully metallic, which renders colours
# nearly black; open meshes need both sides.
_MATTE = {"metallicFactor": 0.0, "roughnessFactor": 1.0}


def write_glb(vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None, normals: np.ndarray,
              material: dict[str, np.ndarray] | None = None) -> bytes:
    """GLB bytes: one mesh with POSITION, NORMAL, COLOR_0 (linear, float) and uint32 indices.

    Args:
        vertices, normals: ``[V, 3]``; faces: ``[F, 3]``; colors: ``[V, 3]`` float in [0, 1], or None.
        material: ``{"roughness": [V], "metallic": [V]}`` float in [0, 1]: the material's factors
            are their means (glTF has no per-vertex roughness or metallic attribute that viewers
            read; the textured copy carries them per texel). None: matte (metallic 0, roughness 1).
    """
    arrays = [(vertices.astype("<f4"), 34962, "VEC3"), (normals.astype("<f4"), 34962, "VEC3")]
    attributes = {"POSITION": 0, "NORMAL": 1}
    if colors is not None:
        arrays.append((srgb_to_linear(colors).astype("<f4"), 34962, "VEC3"))
        attributes["COLOR_0"] = 2
    arrays.append((faces.astype("<u4").reshape(-1), 34963, "SCALAR"))
    factors = _MATTE if not material else _mean_factors(material["roughness"], material["metallic"])
    document = {"pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1, 1], **factors}, "doubleSided": True}
    return _glb(_one_mesh(attributes, len(arrays) - 1, document), arrays)


def _mean_factors(roughness: np.ndarray, metallic: np.ndarray) -> dict[str, float]:
    """glTF's ``metallicFactor`` and ``roughnessFactor``: the means of ``[N]`` values, in [0, 1]."""
    def mean(values) -> float:
        return float(np.clip(np.mean(np.asarray(values, np.float64)), 0, 1)) if np.size(values) else 0.0

    return {"metallicFactor": mean(metallic), "roughnessFactor": mean(roughness)}


def write_textured_glb(vertices: np.ndarray, faces: np.ndarray, uvs: np.ndarray, *, normals: np.ndarray,
                       tangents: np.ndarray, color_png: bytes, normal_png: bytes,
                       metallic_roughness_png: bytes | None = None) -> bytes:
    """GLB bytes of a textured mesh: base colour and normal textures embedded (metallic 0, roughness 1).

    Args:
        vertices, normals: ``[V, 3]``; tangents: ``[V, 4]`` (xyz unit, w = +-1); uvs: ``[V, 2]``
            glTF texture coordinates; faces: ``[F, 3]``; the two textures as PNG files.
        metallic_roughness_png: glTF's packed ``metallicRoughnessTexture`` (G roughness, B
            metallic, linear), or None for the matte material. With it both factors are 1: the
            texture holds the values themselves (glTF multiplies the two).
    """
    arrays = [(vertices.astype("<f4"), 34962, "VEC3"), (normals.astype("<f4"), 34962, "VEC3"),
              (tangents.astype("<f4"), 34962, "VEC4"), (uvs.astype("<f4"), 34962, "VEC2"),
              (faces.astype("<u4").reshape(-1), 34963, "SCALAR")]
    attributes = {"POSITION": 0, "NORMAL": 1, "TANGENT": 2, "TEXCOORD_0": 3}
    pbr = {"baseColorTexture": {"index": 0}, **_MATTE}
    images = [color_png, normal_png]
    if metallic_roughness_png is not None:
        pbr = {"baseColorTexture": {"index": 0}, "metallicFactor": 1.0, "roughnessFactor": 1.0,
               "metallicRoughnessTexture": {"index": 2}}
        images.append(metallic_roughness_png)
    material = {"pbrMetallicRoughness": pbr, "normalTexture": {"index": 1}, "doubleSided": True}
    document = _one_mesh(attributes, 4, material)
    # Linear filtering with mipmaps, clamped at the edges (the charts are dilated for it).
    document["samplers"] = [{"magFilter": 9729, "minFilter": 9987, "wrapS": 33071, "wrapT": 33071}]
    document["textures"] = [{"sampler": 0, "source": k} for k in range(len(images))]
    return _glb(document, arrays, images)


def write_textured_obj(vertices: np.ndarray, faces: np.ndarray, uvs: np.ndarray, normals: np.ndarray,
                       material_file: str, maps: dict[str, str],
                       values: dict[str, float] | None = None) -> tuple[bytes, bytes]:
    """OBJ and MTL bytes of a textured mesh (``vt`` flipped to OBJ's bottom-up ``v``).

    Args:
        material_file: the MTL file's name, as the OBJ refers to it.
        maps: MTL statements to file names, e.g. ``{"map_Kd": "texture.png", "norm": "normal.png"}``.
        values: MTL statements to numbers, written before the maps, e.g. the PBR extension's
            ``{"Pr": 0.6, "Pm": 0.1}`` (roughness and metallic).
    """
    flipped = np.column_stack([uvs[:, 0], 1 - uvs[:, 1]])
    corners = faces + 1
    face_rows = np.repeat(corners, 3, axis=1)  # v/vt/vn share their index
    text = (f"# written by text2mesh\nmtllib {material_file}\n" + _rows(vertices.astype(np.float64), "v", "%.9g")
            + _rows(flipped.astype(np.float64), "vt", "%.9g") + _rows(normals.astype(np.float64), "vn", "%.6g")
            + "usemtl styled\n" + "".join(f"f {a}/{b}/{c} {d}/{e}/{f} {g}/{h}/{i}\n" for a, b, c, d, e, f, g, h, i
                                         in face_rows.tolist()))
    material = "# written by text2mesh\nnewmtl styled\nKa 0 0 0\nKd 1 1 1\nKs 0 0 0\nillum 1\n"
    material += "".join(f"{statement} {value:.6g}\n" for statement, value in (values or {}).items())
    material += "".join(f"{statement} {name}\n" for statement, name in maps.items())
    return text.encode("ascii"), material.encode("ascii")
