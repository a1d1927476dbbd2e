"""A corpus of broken files, written procedurally for every format: each gives one MeshError line."""

import base64
import io
import json
import struct
import tarfile
import zipfile

import numpy as np
import pytest

from tests.common import procedural
from tests.io import helpers
from text2mesh.errors import MeshError
from text2mesh.io import load_mesh
from text2mesh.io.formats import READABLE
from text2mesh.io.writers import write_glb

CUBE_V, CUBE_F = procedural.cube()


def _glb(vertices, faces):
    return write_glb(np.asarray(vertices, np.float64), np.asarray(faces), None, np.zeros((len(vertices), 3), np.float32))


def _gltf(vertices, faces):
    """The GLB's JSON with its binary chunk as a data URI: one self-contained .gltf file."""
    data = _glb(vertices, faces)
    length = struct.unpack_from("<I", data, 12)[0]
    document = json.loads(data[20:20 + length])
    document["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(data[28 + length:]).decode()
    return json.dumps(document).encode()


def _stl(vertices, faces):
    corners = np.asarray(vertices, "<f4")[np.asarray(faces)]
    table = np.zeros(len(faces), [("normal", "<f4", 3), ("corners", "<f4", (3, 3)), ("attribute", "<u2")])
    table["corners"] = corners
    return struct.pack("<80sI", b"binary", len(faces)) + table.tobytes()


def _3mf(vertices, faces):
    vertex_xml = "".join(f'<vertex x="{x!r}" y="{y!r}" z="{z!r}"/>' for x, y, z in np.asarray(vertices, float).tolist())
    face_xml = "".join(f'<triangle v1="{a}" v2="{b}" v3="{c}"/>' for a, b, c in np.asarray(faces).tolist())
    model = ('<?xml version="1.0" encoding="UTF-8"?><model unit="millimeter" '
             'xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02"><resources><object id="1" type="model">'
             f"<mesh><vertices>{vertex_xml}</vertices><triangles>{face_xml}</triangles></mesh></object></resources>"
             '<build><item objectid="1"/></build></model>')
    return _zipped({"3D/3dmodel.model": model, "[Content_Types].xml": "<Types/>"})


def _zipped(members):
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return buffer.getvalue()


def _tarred(mode):
    def write(vertices, faces):
        data = helpers.polygon_obj(vertices, faces).encode()
        buffer = io.BytesIO()
        with tarfile.open(fileobj=buffer, mode=mode) as archive:
            info = tarfile.TarInfo("inner/mesh.obj")
            info.size = len(data)
            archive.addfile(info, io.BytesIO(data))
        return buffer.getvalue()
    return write


# Writers that take any vertices and faces, bad ones included (NaN, indices out of range).
WRITE = {
    ".obj": lambda v, f: helpers.polygon_obj(v, f).encode(),
    ".ply": lambda v, f: helpers.polygon_ply_binary(v, f),
    ".glb": _glb,
    ".gltf": _gltf,
    ".off": lambda v, f: helpers.polygon_off(v, f).encode(),
    ".stl": _stl,
    ".dae": helpers.collada_polylist,
    ".zae": lambda v, f: _zipped({"mesh.dae": helpers.collada_polylist(v, f)}),
    ".3mf": _3mf,
    ".3dxml": helpers.three_dxml,
    ".xaml": helpers.xaml,
    ".fbx": lambda v, f: helpers.ascii_fbx(v, f).encode(),
    ".zip": lambda v, f: _zipped({"inner/mesh.obj": helpers.polygon_obj(v, f)}),
    ".tar.gz": _tarred("w:gz"),
    ".tgz": _tarred("w:gz"),
    ".tar.bz2": _tarred("w:bz2"),
    ".tbz2": _tarred("w:bz2"),
}
NAN_V = np.where(np.arange(8)[:, None] == 3, np.nan, CUBE_V.astype(np.float64))
HAS_INDICES = set(READABLE) - {".stl"}  # STL stores positions only


def _cases():
    for ext in READABLE:
        valid = WRITE[ext](CUBE_V, CUBE_F)
        other = WRITE[".ply" if ext == ".obj" else ".obj"](CUBE_V, CUBE_F)  # another reader's file
        yield ext, "empty", b"", True
        yield ext, "junk", np.random.default_rng(len(ext)).integers(0, 256, 400).astype(np.uint8).tobytes(), True
        yield ext, "truncated", valid[: len(valid) * 3 // 5], False  # a text file cut at a line may still load
        yield ext, "nan", WRITE[ext](NAN_V, CUBE_F), True
        yield ext, "wrong_extension", other, True
        if ext in HAS_INDICES:
            yield ext, "past_the_end", WRITE[ext](CUBE_V, np.where(CUBE_F == 5, 40, CUBE_F)), True
            yield ext, "negative", WRITE[ext](CUBE_V, np.where(CUBE_F == 5, -20, CUBE_F)), True


CASES = list(_cases())


def test_every_format_has_a_corpus():
    assert set(WRITE) == set(READABLE)


@pytest.mark.parametrize("ext,kind,data,must_fail", CASES, ids=[f"{e}-{k}" for e, k, _, _ in CASES])
def test_broken_file_gives_one_mesh_error_line(tmp_path, ext, kind, data, must_fail):
    path = tmp_path / f"broken{ext}"
    path.write_bytes(data)
    try:
        mesh = load_mesh(path)
    except MeshError as error:
        text = str(error)
        assert "\n" not in text and str(path) in text and ";" in text, text
    else:
        assert not must_fail, f"{kind} {ext} loaded: {len(mesh.faces)} faces"
        assert np.isfinite(mesh.vertices).all() and np.isfinite(mesh.normals).all()
