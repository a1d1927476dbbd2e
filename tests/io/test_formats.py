"""Every registered format read back from a procedural file, and the files trimesh alone misreads."""

import bz2
import gzip
import io
import json
import tarfile
import zipfile

import numpy as np
import pytest
import trimesh

from tests.common import procedural
from tests.io import helpers
from text2mesh.errors import MeshError
from text2mesh.io import load_mesh, mesh_from_arrays, save_mesh
from text2mesh.io.colors import linear_to_srgb
from text2mesh.io.formats import FORMATS, READABLE, WRITABLE
from text2mesh.io.statistics import run_info

VERTICES, FACES = procedural.torus(rings=12, segments=8)


def _trimesh(vertices=VERTICES, faces=FACES):
    return trimesh.Trimesh(np.asarray(vertices, np.float64), faces, process=False)


def _ours(ext):
    def write(directory):
        save_mesh(mesh_from_arrays(VERTICES, FACES, frame=None), directory / f"m{ext}")
        return directory / f"m{ext}"
    return write


def _bytes(name, make):
    def write(directory):
        (directory / name).write_bytes(make(directory))
        return directory / name
    return write


def _gltf(directory):
    for name, data in trimesh.exchange.gltf.export_gltf(trimesh.Scene(_trimesh())).items():
        (directory / name).write_bytes(data)
    return directory / "model.gltf"


def _archive(kind):
    """An archive of an OBJ (in a folder) and an OFF: two meshes, read in archive order."""

    def make(directory):
        members = {"parts/a.obj": _ours(".obj")(directory).read_bytes(),
                   "b.off": trimesh.exchange.off.export_off(_trimesh(VERTICES + 3)).encode()}
        buffer = io.BytesIO()
        if kind == "zip":
            with zipfile.ZipFile(buffer, "w") as archive:
                for name, data in members.items():
                    archive.writestr(name, data)
        else:
            with tarfile.open(fileobj=buffer, mode=f"w:{kind}") as archive:
                for name, data in members.items():
                    info = tarfile.TarInfo(name)
                    info.size = len(data)
                    archive.addfile(info, io.BytesIO(data))
        return buffer.getvalue()
    return make


def _zae(directory):
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        archive.writestr("mesh.dae", trimesh.exchange.dae.export_collada(_trimesh()))
    return buffer.getvalue()


# How each registered extension is written for the test, and whether the file keeps the vertex
# list (formats that store triangle corners separately come back with merged corners instead).
WRITERS = {
    ".obj": (_ours(".obj"), True),
    ".ply": (_ours(".ply"), True),
    ".glb": (_ours(".glb"), True),
    ".gltf": (_gltf, True),
    ".off": (_bytes("m.off", lambda d: trimesh.exchange.off.export_off(_trimesh()).encode()), True),
    ".stl": (_bytes("m.stl", lambda d: trimesh.exchange.stl.export_stl(_trimesh())), False),
    ".dae": (_bytes("m.dae", lambda d: trimesh.exchange.dae.export_collada(_trimesh())), False),
    ".zae": (_bytes("m.zae", _zae), False),
    ".3mf": (_bytes("m.3mf", lambda d: trimesh.exchange.threemf.export_3MF(_trimesh())), True),
    ".3dxml": (_bytes("m.3dxml", lambda d: helpers.three_dxml(VERTICES, FACES)), True),
    ".xaml": (_bytes("m.xaml", lambda d: helpers.xaml(VERTICES, FACES)), True),
    ".fbx": (_bytes("m.fbx", lambda d: helpers.ascii_fbx(VERTICES, FACES).encode()), False),
    ".zip": (_bytes("m.zip", _archive("zip")), True),
    ".tar.gz": (_bytes("m.tar.gz", _archive("gz")), True),
    ".tgz": (_bytes("m.tgz", _archive("gz")), True),
    ".tar.bz2": (_bytes("m.tar.bz2", _archive("bz2")), True),
    ".tbz2": (_bytes("m.tbz2", _archive("bz2")), True),
}
def _triangles(vertices, faces):
    """The triangles as sorted rows of rounded corner positions: the surface, whatever the numbering."""
    corners = np.round(np.asarray(vertices, np.float64)[faces], 5).reshape(len(faces), 9)
    return sorted(map(tuple, corners))


def test_every_registered_format_has_a_round_trip_writer():
    assert set(WRITERS) == set(READABLE)
    assert set(WRITABLE) <= set(READABLE)


@pytest.mark.parametrize("ext", READABLE)
def test_registry_round_trip(tmp_path, ext):
    write, keeps_order = WRITERS[ext]
    mesh = load_mesh(write(tmp_path), frame=None)
    expected_v, expected_f = VERTICES, FACES
    if FORMATS[ext].archive and ext != ".zae":  # the OBJ and the OFF (moved by 3) appended in archive order
        expected_v = np.concatenate([VERTICES, VERTICES + 3])
        expected_f = np.concatenate([FACES, FACES + len(VERTICES)])
        assert mesh.report.meshes_merged == 2
        assert "merged 2 meshes (scene nodes or archive members) with their transforms" in mesh.report.lines()
    else:
        assert mesh.report.meshes_merged == 0
    assert _triangles(mesh.vertices, mesh.faces) == _triangles(expected_v, expected_f)
    assert len(mesh.vertices) == len(expected_v)
    if keeps_order:
        np.testing.assert_allclose(mesh.vertices, expected_v, atol=1e-5)
        np.testing.assert_array_equal(mesh.faces, expected_f)
        np.testing.assert_array_equal(mesh.vertex_map, np.arange(len(expected_v)))


@pytest.mark.parametrize("ext,compress", [(".obj", gzip.compress), (".ply", bz2.compress), (".glb", gzip.compress),
                                          (".stl", bz2.compress)])
def test_compressed_single_files(tmp_path, ext, compress):
    path = WRITERS[ext][0](tmp_path)
    packed = tmp_path / f"packed{ext}.{'gz' if compress is gzip.compress else 'bz2'}"
    packed.write_bytes(compress(path.read_bytes()))
    mesh, plain = load_mesh(packed, frame=None), load_mesh(path, frame=None)
    np.testing.assert_array_equal(mesh.vertices, plain.vertices)
    np.testing.assert_array_equal(mesh.faces, plain.faces)
    with open(packed, "rb") as stream:  # a stream names its format with file_type
        assert len(load_mesh(stream, file_type=packed.name.partition(".")[2]).faces) == len(plain.faces)


def test_bz2_compressed_obj_with_polygons(tmp_path):
    (tmp_path / "q.obj.bz2").write_bytes(bz2.compress(helpers.polygon_obj(helpers.POLYGON_VERTICES,
                                                                          helpers.POLYGONS).encode()))
    mesh = load_mesh(tmp_path / "q.obj.bz2", frame=None)
    assert mesh.report.polygons_triangulated == 2 and len(mesh.faces) == 6


def test_corrupt_compression_is_one_line(tmp_path):
    (tmp_path / "bad.obj.gz").write_bytes(b"\x1f\x8b\x08 not really gzip")
    with pytest.raises(MeshError, match="not a valid gz file"):
        load_mesh(tmp_path / "bad.obj.gz")


@pytest.mark.parametrize("faces", [1, 3])
def test_ascii_ply_with_texture_coordinates_in_the_face_lists(tmp_path, faces):
    rows = [(0, 1, 2), (1, 3, 2), (0, 2, 3, 1)][:faces]
    header = ["ply", "format ascii 1.0", "element vertex 4", "property float x", "property float y", "property float z",
              f"element face {len(rows)}", "property list uchar int vertex_indices",
              "property list uchar float texcoord", "end_header"]
    body = ["0 0 0", "1 0 0", "0 1 0", "1 1 1"]
    body += [f"{len(r)} {' '.join(map(str, r))} {2 * len(r)} " + " ".join(["0.5"] * 2 * len(r)) for r in rows]
    (tmp_path / "uv.ply").write_text("\n".join(header + body) + "\n")
    mesh = load_mesh(tmp_path / "uv.ply", frame=None)
    assert mesh.report.texture_coordinates_dropped and len(mesh.vertices) == (3 if faces == 1 else 4)
    # three rows close a tetrahedron wound inwards, which the winding repair turns outward
    np.testing.assert_array_equal(np.sort(mesh.faces[:2], 1), np.sort([[0, 1, 2], [1, 3, 2]][:faces], 1))
    assert mesh.report.faces_rewound == (4 if faces == 3 else 0)
    assert mesh.report.polygons_triangulated == (faces == 3)


def test_obj_face_lines_mixing_slashes_and_bare_indices():
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0 0\nvn 0 0 1\nf 1/1/1 2 3//1\nf 2/1 4 3/1/1\n"
    mesh = load_mesh(io.BytesIO(text.encode()), "obj", frame=None)
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [1, 3, 2]])
    np.testing.assert_array_equal(mesh.vertex_map, [0, 1, 2, 3])


def test_off_with_the_counts_on_the_header_line():
    text = "OFF 4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n3 1 0 3\n"
    mesh = load_mesh(io.BytesIO(text.encode()), "off", frame=None)
    assert mesh.report.polygons_triangulated == 1 and mesh.report.duplicate_faces_removed == 0
    np.testing.assert_array_equal(mesh.faces[:2], [[0, 1, 2], [0, 2, 3]])


STRIP_VERTICES = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0, 2, 0], [1, 2, 0], [2, 0, 0], [2, 1, 0]]


def _strips_ply(rows, binary):
    header = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0",
              f"element vertex {len(STRIP_VERTICES)}", "property float x", "property float y", "property float z",
              f"element tristrips {len(rows)}", "property list int int vertex_indices", "end_header"]
    if binary:
        body = np.asarray(STRIP_VERTICES, "<f4").tobytes() + b"".join(
            np.int32(len(r)).tobytes() + np.asarray(r, "<i4").tobytes() for r in rows)
    else:
        body = ("".join(f"{x} {y} {z}\n" for x, y, z in STRIP_VERTICES)
                + "".join(f"{len(r)} {' '.join(map(str, r))}\n" for r in rows)).encode()
    return ("\n".join(header) + "\n").encode() + body


@pytest.mark.parametrize("binary", [False, True])
@pytest.mark.parametrize("rows", [[[0, 1, 2, 3, 4, 5, -1, 1, 6, 3, 7]], [[0, 1, 2, 3, 4, 5], [1, 6, 3, 7]]])
def test_ply_tristrips_decode_with_alternating_winding(tmp_path, binary, rows):
    (tmp_path / "s.ply").write_bytes(_strips_ply(rows, binary))
    mesh = load_mesh(tmp_path / "s.ply", frame=None)
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [2, 1, 3], [2, 3, 4], [4, 3, 5], [1, 6, 3], [3, 6, 7]])
    v = mesh.vertices[mesh.faces]
    assert (np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])[:, 2] > 0).all()  # all face +z, like the strip
    assert mesh.report.triangle_strips == 2 and "decoded 2 triangle strips into triangles" in mesh.report.lines()


def test_ragged_binary_ply_lists_with_an_element_after_the_faces(tmp_path):
    data = helpers.polygon_ply_binary(helpers.POLYGON_VERTICES, helpers.POLYGONS + [[0, 1, 2, 3, 4, 5]], extras=True)
    (tmp_path / "r.ply").write_bytes(data)
    mesh = load_mesh(tmp_path / "r.ply", frame=None)
    assert mesh.report.file_faces == 4 and mesh.report.polygons_triangulated == 3


def _two_mesh_glb(tmp_path):
    scene = trimesh.Scene()
    scene.add_geometry(_trimesh(), node_name="left", geom_name="a",
                       transform=trimesh.transformations.translation_matrix([-5, 0, 0]))
    scene.add_geometry(_trimesh(procedural.cube()[0], procedural.cube()[1]), node_name="right", geom_name="b",
                       transform=trimesh.transformations.translation_matrix([5, 0, 0]))
    (tmp_path / "two.glb").write_bytes(scene.export(file_type="glb"))
    return tmp_path / "two.glb"


def test_scene_meshes_merge_with_their_node_transforms_in_file_order(tmp_path):
    mesh = load_mesh(_two_mesh_glb(tmp_path), frame=None)
    cube_v, cube_f = procedural.cube()
    np.testing.assert_allclose(mesh.vertices[: len(VERTICES)], VERTICES + [-5, 0, 0], atol=1e-5)
    np.testing.assert_allclose(mesh.vertices[len(VERTICES):], cube_v + [5, 0, 0], atol=1e-5)
    np.testing.assert_array_equal(mesh.faces[len(FACES):], cube_f + len(VERTICES))
    assert mesh.report.meshes_merged == 2


def test_info_prints_the_merge(tmp_path):
    out = io.StringIO()
    run_info(str(_two_mesh_glb(tmp_path)), max_faces=10_000, as_json=False, stream=out)
    assert "merged 2 meshes" in out.getvalue()
    out = io.StringIO()
    run_info(str(_two_mesh_glb(tmp_path)), max_faces=10_000, as_json=True, stream=out)
    assert json.loads(out.getvalue())["repair"]["meshes_merged"] == 2


def test_glb_8_bit_colours_are_linear_light_and_read_as_srgb(tmp_path):
    stored = np.random.default_rng(4).integers(0, 256, (len(VERTICES), 4)).astype(np.uint8)
    colored = _trimesh()
    colored.visual.vertex_colors = stored  # trimesh writes them as normalized uint8 COLOR_0
    colored.export(tmp_path / "c.glb")
    mesh = load_mesh(tmp_path / "c.glb")
    np.testing.assert_allclose(mesh.colors, linear_to_srgb(stored[:, :3] / 255.0), atol=1e-6)


def test_collada_polylist_polygons_are_counted(tmp_path):
    (tmp_path / "p.dae").write_bytes(helpers.collada_polylist(helpers.POLYGON_VERTICES, helpers.POLYGONS))
    mesh = load_mesh(tmp_path / "p.dae", frame=None)
    assert mesh.report.polygons_triangulated == 2 and len(mesh.faces) == 6
    assert _triangles(mesh.vertices, mesh.faces) == _triangles(*load_obj_polygons())


def load_obj_polygons():
    mesh = load_mesh(io.BytesIO(helpers.polygon_obj(helpers.POLYGON_VERTICES, helpers.POLYGONS).encode()), "obj",
                     frame=None)
    return mesh.vertices, mesh.faces


def test_3dxml_part_is_placed_by_its_instance_matrix(tmp_path):
    cube_v, cube_f = procedural.cube()
    (tmp_path / "c.3dxml").write_bytes(helpers.three_dxml(cube_v, cube_f, [0, -1, 0, 1, 0, 0, 0, 0, 1, 5, 0, 0]))
    mesh = load_mesh(tmp_path / "c.3dxml", frame=None)
    rotated = cube_v.astype(np.float64) @ np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]]) + [5, 0, 0]
    np.testing.assert_allclose(mesh.vertices, rotated, atol=1e-6)
    np.testing.assert_array_equal(mesh.faces, cube_f)


def test_gltf_in_a_zip_folder_finds_its_buffer(tmp_path):
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, data in trimesh.exchange.gltf.export_gltf(trimesh.Scene(_trimesh())).items():
            archive.writestr(f"model/{name}", data)
        archive.writestr("__MACOSX/model/._model.gltf", b"\0\5\26\7 resource fork")
        archive.writestr("model/notes.txt", "not a mesh")
    (tmp_path / "g.zip").write_bytes(buffer.getvalue())
    mesh = load_mesh(tmp_path / "g.zip", frame=None)
    np.testing.assert_allclose(mesh.vertices, VERTICES, atol=1e-6)
    assert mesh.report.meshes_merged == 0


def test_archive_without_meshes(tmp_path):
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        archive.writestr("readme.txt", "nothing here")
    (tmp_path / "empty.zip").write_bytes(buffer.getvalue())
    with pytest.raises(MeshError, match="holds no mesh file"):
        load_mesh(tmp_path / "empty.zip")


def test_broken_member_names_the_member(tmp_path):
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        archive.writestr("good.obj", helpers.polygon_obj(helpers.POLYGON_VERTICES, helpers.POLYGONS))
        archive.writestr("bad.obj", "v 0 0 0\nf 1 2 3\n")
    (tmp_path / "mixed.zip").write_bytes(buffer.getvalue())
    with pytest.raises(MeshError, match=r"mixed\.zip:bad\.obj: face indices outside its 1 vertices"):
        load_mesh(tmp_path / "mixed.zip")


# --- the up axis of a mesh inside an archive or a compressed file ----------------------------------


def _zip(members: dict) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return buffer.getvalue()


def _z_up_vase():
    """``(a Y-up vase as a Z-up file stores it, its faces, the vase upright)``."""
    from text2mesh.io.mesh import up_rotation

    vertices, faces = procedural.vase(rows=10, segments=12)
    return vertices @ up_rotation("+z"), faces, vertices


def _tar_gz(members: dict) -> bytes:
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz") as archive:
        for name, data in members.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            archive.addfile(info, io.BytesIO(data))
    return buffer.getvalue()


def test_a_zipped_stl_stands_up_as_the_stl_does(tmp_path):
    from text2mesh.io.formats import file_up

    z_up, faces, upright = _z_up_vase()
    stl = trimesh.exchange.stl.export_stl(_trimesh(z_up, faces))
    (tmp_path / "vase.stl").write_bytes(stl)
    (tmp_path / "vase.zip").write_bytes(_zip({"print/vase.stl": stl}))
    (tmp_path / "vase.tar.gz").write_bytes(_tar_gz({"vase.stl": stl}))
    (tmp_path / "upright.stl").write_bytes(trimesh.exchange.stl.export_stl(_trimesh(upright, faces)))
    standing = load_mesh(tmp_path / "upright.stl", frame="sphere", up="+y")
    for name in ("vase.stl", "vase.zip", "vase.tar.gz"):
        assert file_up(tmp_path / name) == "+z", name
        mesh = load_mesh(tmp_path / name, frame="sphere", up=None)
        assert mesh.normalization.up == "+z", name
        np.testing.assert_allclose(mesh.vertices, standing.vertices, atol=1e-5)  # upright, not lying down
    text = io.StringIO()
    run_info(str(tmp_path / "vase.zip"), max_faces=10**6, as_json=False, stream=text)
    assert "up axis: +z (by the STL convention of its mesh print/vase.stl;" in text.getvalue()


def test_a_zipped_obj_keeps_plus_y_and_a_mixed_archive_says_which_it_took(tmp_path):
    from text2mesh.io.formats import file_up

    z_up, faces, upright = _z_up_vase()
    obj = helpers.polygon_obj(upright, faces).encode()
    (tmp_path / "vase.zip").write_bytes(_zip({"vase.obj": obj}))
    mesh = load_mesh(tmp_path / "vase.zip", frame="sphere", up=None)
    assert file_up(tmp_path / "vase.zip") == "+y" and mesh.normalization.up == "+y"
    np.testing.assert_allclose(mesh.vertices, mesh_from_arrays(upright, faces, frame="sphere").vertices, atol=1e-6)
    stl = trimesh.exchange.stl.export_stl(_trimesh(z_up + 5, faces))
    (tmp_path / "mixed.zip").write_bytes(_zip({"vase.obj": obj, "base.stl": stl}))
    mixed = load_mesh(tmp_path / "mixed.zip", frame=None, up=None)
    assert mixed.normalization.up == "+y" and file_up(tmp_path / "mixed.zip") == "+y"
    assert "up axis +y, the default: its meshes disagree (vase.obj +y, base.stl +z), pass --up to choose" in \
        mixed.report.lines()
    assert not any("disagree" in line for line in load_mesh(tmp_path / "mixed.zip", up="+z").report.lines())


def test_a_collada_file_in_a_zae_or_compressed_declares_its_up_axis(tmp_path):
    from text2mesh.io.formats import file_up

    z_up, faces, upright = _z_up_vase()
    text = trimesh.exchange.dae.export_collada(_trimesh(z_up, faces))
    text = (text.decode() if isinstance(text, bytes) else text).replace("<up_axis>Y_UP</up_axis>",
                                                                       "<up_axis>Z_UP</up_axis>")
    (tmp_path / "vase.zae").write_bytes(_zip({"vase.dae": text}))
    (tmp_path / "vase.dae.gz").write_bytes(gzip.compress(text.encode()))
    for name in ("vase.zae", "vase.dae.gz"):
        assert file_up(tmp_path / name) == "+z", name
        assert load_mesh(tmp_path / name, frame="sphere", up=None).normalization.up == "+z", name
    out = io.StringIO()
    run_info(str(tmp_path / "vase.zae"), max_faces=10**6, as_json=False, stream=out)
    assert "up axis: +z (as its mesh vase.dae declares;" in out.getvalue()
