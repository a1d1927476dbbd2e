"""Formats read by trimesh's loaders (glTF, STL, Collada, 3MF, 3DXML, XAML), flattened into one RawMesh.

The loaders are called directly rather than through ``trimesh.load``: they hand over the arrays as
the file stores them, before a ``Trimesh`` is built, which would quantize vertex colours to 8 bits
and (for loaders that do not ask otherwise) merge vertices. The style field is per vertex, so each
geometry keeps its own vertex list in file order; a scene's geometries are placed by their node
transforms and appended in the file's geometry order.
"""

from __future__ import annotations

import io
import json
import logging
import re
import struct

import numpy as np
from trimesh.exchange.load import mesh_loaders
from trimesh.scene.transforms import SceneGraph
from trimesh.visual.texture import TextureVisuals

from text2mesh.errors import MeshError
from text2mesh.io.colors import linear_to_srgb
from text2mesh.io.raw import RawMesh, concatenate, merge_identical_positions, polygons_from_rows

__all__ = ["damaged", "load_with_trimesh", "flatten", "read_gltf", "read_stl", "read_collada", "scene_reader"]

# trimesh logs its warnings through the "trimesh" logger; with no handler anywhere Python's
# last-resort handler prints them on stderr, where the CLI promises a single error line.
logging.getLogger("trimesh").addHandler(logging.NullHandler())


def damaged(source: str, name: str, error: Exception) -> MeshError:
    """The one-line error for a file its reader failed on, whatever the reader raised."""
    if isinstance(error, OSError):  # the resolver did not find a file the mesh refers to
        return MeshError(f"{source}: a file it refers to is missing or unreadable ({error.filename or error}); "
                         "keep it next to the mesh file")
    detail = " ".join(str(error).split()).removeprefix(f"{type(error).__name__}: ")[:60]
    article = "an" if name[0] in "AEFHILMNORSX" else "a"
    return MeshError(f"{source}: not {article} {name} file, or a damaged one ({type(error).__name__}"
                     f"{': ' + detail if detail else ''}); check the file and its extension, or re-export it")


def load_with_trimesh(file_type: str, data: bytes, source: str, name: str, resolver) -> dict:
    """The keyword arguments trimesh's ``file_type`` loader makes of ``data`` (a mesh or a scene)."""
    try:
        return mesh_loaders[file_type](file_obj=io.BytesIO(data), file_type=file_type, resolver=resolver,
                                       skip_materials=True)
    except Exception as error:  # the loaders and the libraries under them raise anything on a bad file
        raise damaged(source, name, error) from None


def _colors(values, count: int, linear: bool) -> np.ndarray | None:
    if values is None:
        return None
    colors = np.asarray(values)
    if colors.ndim == 1:
        colors = np.tile(colors, (count, 1))
    if colors.ndim != 2 or colors.shape[0] != count or colors.shape[1] < 3:
        return None
    colors = colors[:, :3]
    if colors.dtype.kind in "ui":  # normalized integers
        colors = colors / np.iinfo(colors.dtype).max
    colors = np.clip(np.nan_to_num(colors.astype(np.float64)), 0, 1)
    return (linear_to_srgb(colors) if linear else colors).astype(np.float32)


def _part(geometry: dict, matrix: np.ndarray, name: str, linear: bool, soup: bool) -> RawMesh:
    vertices = np.asarray(geometry["vertices"], np.float64).reshape(-1, 3)
    faces = np.asarray(geometry["faces"], np.int64)
    faces = faces.reshape(len(faces), -1)
    vertices = vertices @ matrix[:3, :3].T + matrix[:3, 3]
    if np.linalg.det(matrix[:3, :3]) < 0:  # a mirroring transform turns the faces inside out
        faces = np.concatenate([faces[:, :1], faces[:, :0:-1]], 1)
    colors = _colors(geometry.get("vertex_colors"), len(vertices), linear)
    notes = []
    if soup and len(faces):
        merged, faces, kept = merge_identical_positions(vertices, faces)
        notes.append(f"{name} as read has no shared vertices: merged {len(vertices)} triangle corners at identical "
                     f"positions into {len(merged)} vertices")
        vertices, colors = merged, None if colors is None else colors[kept]
    visual = geometry.get("visual")
    uvs = isinstance(visual, TextureVisuals) and visual.uv is not None
    return RawMesh(vertices, *polygons_from_rows(faces), colors, notes, texture_coordinates=uvs)


def flatten(loaded: dict, source: str, name: str, *, linear_colors: bool = False, soup: bool = False,
            materials: dict[str, str] | None = None) -> RawMesh:
    """One mesh of a loader's output: every placed surface geometry in its world frame.

    Args:
        loaded: the keyword arguments of a mesh (``vertices``, ``faces``, ...) or of a scene
            (``geometry`` by name and ``graph`` edges).
        source: the file name for messages.
        name: the format, for notes.
        linear_colors: the format stores vertex colours in linear light (glTF): convert to sRGB.
        soup: the loader hands every triangle corner over separately: merge identical positions.
        materials: geometry key -> its material's name, for the ``material:NAME`` parts.
    """
    geometry = loaded.get("geometry")
    if geometry is None:
        placed = [(loaded, np.eye(4), None, None)]
    elif loaded.get("graph"):
        graph = SceneGraph()
        for edge in loaded["graph"]:
            graph.update(**edge)  # each edge is a set of SceneGraph.update's arguments
        order = {key: i for i, key in enumerate(geometry)}
        instances = sorted(((node, *graph[node]) for node in graph.nodes_geometry),
                           key=lambda t: order.get(t[2], len(order)))
        placed = [(geometry[key], matrix, key, node) for node, matrix, key in instances if key in geometry]
    else:
        placed = [(g, np.eye(4), key, None) for key, g in geometry.items()]
    surfaces = [p for p in placed if isinstance(p[0], dict) and p[0].get("faces") is not None and len(p[0]["faces"])]
    if not surfaces:  # points or lines only: the repair says there are no faces
        points = [np.asarray(g["vertices"]).reshape(-1, 3) for g, *_ in placed if isinstance(g, dict) and "vertices" in g]
        return RawMesh(np.concatenate(points) if points else np.zeros((0, 3)), np.zeros(0, np.int64),
                       np.zeros(0, np.int64))
    pieces = []
    for surface, matrix, key, node in surfaces:
        piece = _part(surface, matrix, name, linear_colors, soup)
        every = np.arange(len(piece.face_sizes), dtype=np.int64)
        # each placed geometry is a part by its node's name and by its geometry's (a scene's meshes)
        named = (("node", node), ("mesh", key), ("material", (materials or {}).get(key)))
        piece.parts = {f"{kind}:{label}": every for kind, label in named if label}
        pieces.append(piece)
    raw = concatenate(pieces, [f"{source} (mesh {key!r})" for _, _, key, _ in surfaces])
    if len(placed) > len(surfaces):
        raw.notes.append(f"skipped {len(placed) - len(surfaces)} point or line geometries")
    return raw


def scene_reader(file_type: str, name: str, soup: bool = False):
    """A reader of ``file_type`` files through trimesh's loader and :func:`flatten`."""

    def read(data: bytes, source: str, resolver=None) -> RawMesh:
        return flatten(load_with_trimesh(file_type, data, source, name, resolver), source, name, soup=soup)

    return read


def read_stl(data: bytes, source: str, resolver=None) -> RawMesh:
    """STL, binary or ascii: triangles with their own corners, merged at identical positions."""
    binary = len(data) >= 84 and 84 + 50 * struct.unpack_from("<I", data, 80)[0] == len(data)
    if not binary and data.lstrip()[:5].lower() != b"solid":
        raise MeshError(f"{source}: neither a binary STL (size does not match its triangle count) nor an ascii "
                        "STL (no 'solid' header); check the file or re-export it")
    return flatten(load_with_trimesh("stl", data, source, "STL", resolver), source, "STL", soup=True)


def read_collada(data: bytes, source: str, resolver=None) -> RawMesh:
    """Collada: pycollada fan-triangulates ``<polylist>`` polygons; they are counted from the file."""
    if re.search(rb"<float_array[^>]*>[^<]*(nan|inf)", data, re.IGNORECASE):  # pycollada reads them as 0
        raise MeshError(f"{source}: NaN or infinite numbers in its float arrays; fix or delete them in a mesh editor")
    raw = flatten(load_with_trimesh("dae", data, source, "Collada", resolver), source, "Collada", soup=True)
    raw.polygons = sum(int((np.array(counts.split(), dtype=np.int64) > 3).sum())
                       for counts in re.findall(rb"<vcount>([^<]*)</vcount>", data))
    return raw


def _gltf_document(data: bytes, source: str) -> dict:
    """The glTF JSON (of a .gltf file or a GLB's first chunk), checked for what trimesh cannot read."""
    text = data
    if data[:4] == b"glTF":
        if len(data) < 20:
            raise MeshError(f"{source}: GLB is shorter than its header; the file is truncated, re-export it")
        text = data[20:20 + struct.unpack_from("<I", data, 12)[0]]
    try:
        document = json.loads(text.decode("utf-8"))
    except ValueError:  # also UnicodeDecodeError
        raise MeshError(f"{source}: not a glTF file (neither GLB nor JSON); check the file or its extension") from None
    asset = document.get("asset") if isinstance(document, dict) else None
    if not str(asset.get("version", "") if isinstance(asset, dict) else "").startswith("2"):
        raise MeshError(f"{source}: not a glTF 2.0 file; re-export it as glTF 2.0")
    if document.get("extensionsRequired"):
        # trimesh decodes no compression itself and would hand over zeros in its place
        raise MeshError(f"{source}: needs glTF extensions {sorted(document['extensionsRequired'])} (e.g. compression); "
                        "export it without them, e.g. `gltf-transform copy` or Blender without Draco")
    return document


# The primitive modes trimesh's glTF loader makes a geometry of (points, lines, triangles, strips),
# one geometry per primitive in the document's order.
_LOADED_MODES = (0, 1, 4, 5)


def _gltf_materials(document: dict, loaded: dict) -> dict[str, str]:
    """Geometry key -> the name of its primitive's material (its index where unnamed), from the document."""
    primitives = [p for m in document.get("meshes", []) if isinstance(m, dict) for p in m.get("primitives", [])
                  if isinstance(p, dict) and p.get("mode", 4) in _LOADED_MODES]
    keys = list(loaded.get("geometry") or {})
    if len(keys) != len(primitives):  # not the layout trimesh is known to make: no material parts
        return {}
    materials = document.get("materials", [])
    names = {}
    for key, primitive in zip(keys, primitives):
        index = primitive.get("material")
        if isinstance(index, int) and 0 <= index < len(materials):
            names[key] = str(materials[index].get("name") or index)
    return names


def read_gltf(data: bytes, source: str, resolver=None) -> RawMesh:
    """glTF 2.0 (.gltf with its buffers, or .glb): every triangle primitive placed by its node.

    glTF stores vertex colours in linear light; this project's colours are sRGB-encoded (what the
    renderer shows), so they are converted here and back when GLB is written.
    """
    document = _gltf_document(data, source)
    external = [b["uri"] for b in document.get("buffers", []) if not str(b.get("uri", "data:")).startswith("data:")]
    if external and resolver is None:
        raise MeshError(f"{source}: refers to external buffer {external[0]!r}; load it from a path, not a stream")
    loaded = load_with_trimesh("glb" if data[:4] == b"glTF" else "gltf", data, source, "glTF", resolver)
    raw = flatten(loaded, source, "glTF", linear_colors=True, materials=_gltf_materials(document, loaded))
    # Materials are not loaded (they would decode every texture image), so look for UVs here.
    raw.texture_coordinates = any("TEXCOORD_0" in p.get("attributes", {})
                                  for m in document.get("meshes", []) for p in m.get("primitives", []))
    return raw
