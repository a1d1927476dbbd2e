"""Named parts of every kind of file, kept through repair and subdivision, and selecting regions by them."""

import io
import json
import zipfile

import numpy as np
import pytest
import trimesh

from tests.common import procedural
from text2mesh.errors import MeshError
from text2mesh.io import load_mesh, subdivide_midpoint, subdivide_to_edge_length
from text2mesh.io.regions import assign_regions, part_face_counts, part_faces, region_polygons
from text2mesh.io.statistics import run_info

# A quad seat (two triangles once split) and three triangle legs; the last face is degenerate.
CHAIR_OBJ = """\
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 0 0 1
v 1 0 1
o chair
g seat top
usemtl wood
f 1 2 3 4
g legs
usemtl metal
f 1 2 6 5
usemtl wood
f 1 4 5
f 1 1 2
"""


@pytest.fixture
def chair(tmp_path):
    path = tmp_path / "chair.obj"
    path.write_text(CHAIR_OBJ)
    return load_mesh(path)


def _corner_sets(mesh, selected):
    return {tuple(sorted(int(i) for i in mesh.vertex_map[face])) for face in mesh.faces[selected]}


def test_obj_groups_objects_and_materials_are_parts_with_the_faces_under_them(chair):
    assert part_face_counts(chair) == {"group:seat": 2, "group:top": 2, "group:legs": 3, "object:chair": 5,
                                       "material:wood": 3, "material:metal": 2}
    # the face lists, by the file's vertices: the degenerate face was dropped from the legs
    assert _corner_sets(chair, part_faces(chair, "group:seat")) == {(0, 1, 2), (0, 2, 3)}
    assert _corner_sets(chair, part_faces(chair, "material:metal")) == {(0, 1, 5), (0, 4, 5)}
    assert chair.face_map.tolist() == [0, 0, 1, 1, 2]


@pytest.mark.parametrize("refine", [lambda m: subdivide_midpoint(m, 2), lambda m: subdivide_to_edge_length(m, 0.2)],
                         ids=["midpoint", "edge-length"])
def test_subdivided_faces_stay_in_their_parts(chair, refine):
    fine = refine(chair)
    counts = part_face_counts(fine)
    assert sum(counts[k] for k in ("group:seat", "group:legs")) == len(fine.faces)
    # every child face lies inside its parent's polygon: its centroid is in the parent's plane and box
    seat = fine.vertices[fine.faces[part_faces(fine, "group:seat")]].mean(1)
    seat_plane = chair.vertices[chair.faces[part_faces(chair, "group:seat")]].reshape(-1, 3)
    assert np.allclose(seat[:, 2], seat_plane[0, 2]) and np.ptp(seat_plane[:, 2]) == 0
    area = lambda m, s: np.linalg.norm(np.cross(*(m.vertices[m.faces[s]][:, k] - m.vertices[m.faces[s]][:, 0]
                                                  for k in (1, 2))), axis=1).sum()
    for key in ("group:seat", "material:metal", "material:wood"):
        assert area(fine, part_faces(fine, key)) == pytest.approx(area(chair, part_faces(chair, key)), rel=1e-5)


def test_ply_face_labels_and_vertex_labels(tmp_path):
    vertices, faces = procedural.icosphere(2)
    labels = (vertices[faces].mean(1)[:, 1] > 0).astype(np.int32)  # upper and lower half
    header = ("ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\n{}"
              "element face {}\nproperty list uchar int vertex_indices\n{}end_header\n")
    path = tmp_path / "faces.ply"
    path.write_text(header.format(len(vertices), "", len(faces), "property int label\n")
                    + "".join(f"{x} {y} {z}\n" for x, y, z in vertices)
                    + "".join(f"3 {a} {b} {c} {label}\n" for (a, b, c), label in zip(faces, labels)))
    mesh = load_mesh(path)
    assert part_face_counts(mesh) == {"label:0": int((labels == 0).sum()), "label:1": int((labels == 1).sum())}
    assert (part_faces(mesh, "label:1") == (labels[mesh.face_map] == 1)).all()

    vertex_labels = (vertices[:, 1] > 0).astype(np.uint8)
    path = tmp_path / "vertices.ply"
    path.write_text(header.format(len(vertices), "property uchar part\n", len(faces), "")
                    + "".join(f"{x} {y} {z} {p}\n" for (x, y, z), p in zip(vertices, vertex_labels))
                    + "".join(f"3 {a} {b} {c}\n" for a, b, c in faces))
    mesh = load_mesh(path)
    majority = (vertex_labels[faces].sum(1) >= 2)[mesh.face_map]  # two of three corners above
    assert (part_faces(mesh, "label:1") == majority).all() and (part_faces(mesh, "label:0") == ~majority).all()


def _two_node_scene():
    scene = trimesh.Scene()
    for name, offset in (("left", -1.5), ("right", 1.5)):
        box = trimesh.creation.box()
        material = trimesh.visual.material.PBRMaterial(name=f"{name}_paint", baseColorFactor=[200, 20, 20, 255])
        box.visual = trimesh.visual.TextureVisuals(material=material)
        scene.add_geometry(box, node_name=name, geom_name=f"{name}_box",
                           transform=trimesh.transformations.translation_matrix([offset, 0, 0]))
    return scene


def test_gltf_nodes_meshes_and_materials_are_parts_placed_where_the_nodes_put_them(tmp_path):
    path = tmp_path / "scene.glb"
    path.write_bytes(_two_node_scene().export(file_type="glb"))
    mesh = load_mesh(path, frame=None)
    counts = part_face_counts(mesh)
    assert counts == {"node:left": 12, "mesh:left_box": 12, "material:left_paint": 12,
                      "node:right": 12, "mesh:right_box": 12, "material:right_paint": 12}
    right = mesh.vertices[mesh.faces[part_faces(mesh, "node:right")]]
    left = mesh.vertices[mesh.faces[np.isin(mesh.face_map, region_polygons(mesh, "left"))]]
    assert (right[..., 0] > 0.9).all() and (left[..., 0] < -0.9).all()


def test_archive_members_keep_their_parts_at_their_offsets(tmp_path):
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        archive.writestr("a.obj", CHAIR_OBJ)
        archive.writestr("b.obj", CHAIR_OBJ.replace("g legs", "g feet"))
    path = tmp_path / "two.zip"
    path.write_bytes(buffer.getvalue())
    mesh = load_mesh(path)
    counts = part_face_counts(mesh)
    assert counts["group:seat"] == 4 and counts["group:legs"] == counts["group:feet"] == 3
    # the second member's four polygons follow the first's: its legs are its polygons 1 and 2
    assert sorted(set(mesh.face_map[part_faces(mesh, "group:feet")])) == [5, 6]


def test_bare_names_index_files_and_overlaps(chair, tmp_path):
    assert region_polygons(chair, "seat").tolist() == region_polygons(chair, "group:seat").tolist() == [0]
    faces = tmp_path / "faces.txt"
    faces.write_text("# the second polygon\n1,\n")
    vertices = tmp_path / "vertices.txt"
    vertices.write_text("vertices\n0 1 4 5\n")
    assert region_polygons(chair, f"@{faces}").tolist() == region_polygons(chair, f"@{vertices}").tolist() == [1]
    region, notes = assign_regions(chair, ["wood", "legs"])
    assert region.tolist() == [0, 0, 1, 1, 1]
    assert notes == ["--region wood and --region legs share 1 faces: they take legs's prompt (the later region wins)"]


@pytest.mark.parametrize("names, text, message", [
    (["chair_back"], "", "--region chair_back: the mesh has no part of that name; its parts are group:seat, "
                         "group:top, group:legs, object:chair, material:wood, material:metal (see `info MESH`)"),
    (["@missing.txt"], None, "--region @missing.txt: cannot be read (No such file or directory); check the path"),
    (["@{}"], "0 3 9\n", "index 9 is outside the 4 faces of the mesh (indices count from 0)"),
    (["@{}"], "vertices 0 x\n", "'x' is not an index; list 0-based vertices indices"),
    (["@{}"], "# nothing\n", "the file lists no indices"),
    (["@{}"], "1 99999999999999999999999\n", "an index is too large"),
    (["@{}"], "3\n", "none of its faces is left in the mesh after repair"),
    (["legs", "metal", "wood"], "", "--region legs: every one of its faces is in a later region"),
])
def test_bad_regions_raise_one_line_naming_the_fix(chair, tmp_path, names, text, message):
    listing = tmp_path / "listing.txt"
    if text is not None:
        listing.write_text(text)
    names = [name.format(listing) for name in names]
    with pytest.raises(MeshError) as raised:
        assign_regions(chair, names)
    assert message in str(raised.value) and "\n" not in str(raised.value)


def test_ambiguous_bare_name_asks_for_the_kind(tmp_path):
    path = tmp_path / "same.obj"
    path.write_text(CHAIR_OBJ.replace("usemtl metal", "usemtl legs"))  # material:legs differs from group:legs
    with pytest.raises(MeshError, match=r"has 2 parts of that name \(group:legs, material:legs\)"):
        region_polygons(load_mesh(path), "legs")


def test_info_lists_the_parts_with_their_face_counts(tmp_path, capsys):
    path = tmp_path / "chair.obj"
    path.write_text(CHAIR_OBJ)
    run_info(str(path), max_faces=100, as_json=False)
    text = capsys.readouterr().out
    assert "  group:legs: 3 faces\n" in text and "  material:wood: 3 faces\n" in text
    run_info(str(path), max_faces=100, as_json=True)
    assert json.loads(capsys.readouterr().out)["parts"]["group:seat"] == 2
    plain = tmp_path / "plain.obj"
    plain.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    run_info(str(plain), max_faces=100, as_json=False)
    assert "parts: none named (stylize --region @FILE PROMPT selects faces by index)" in capsys.readouterr().out


def test_a_namespaced_part_name_is_found_by_its_whole_name(tmp_path):
    # Maya and other exporters write namespaced names ("chair:seat"): the bare name is everything
    # after the kind, colons included
    path = tmp_path / "namespaced.obj"
    path.write_text(CHAIR_OBJ.replace("g seat top", "g chair:seat").replace("g legs", "g chair:legs"))
    mesh = load_mesh(path)
    assert region_polygons(mesh, "chair:seat").tolist() == [0]
    assert region_polygons(mesh, "chair:legs").tolist() == region_polygons(mesh, "group:chair:legs").tolist()


def test_selected_polygons_are_int64_indices_sorted_once(chair, tmp_path):
    listing = tmp_path / "faces.txt"
    listing.write_text("2 1 2 1\n")
    polygons = region_polygons(chair, f"@{listing}")
    assert polygons.dtype == np.int64 and polygons.tolist() == [1, 2]


def test_a_mesh_without_parts_says_to_select_faces_by_index(tmp_path):
    path = tmp_path / "plain.obj"
    path.write_text("".join(line + "\n" for line in CHAIR_OBJ.splitlines() if line[:2] in ("v ", "f ")))
    with pytest.raises(MeshError) as raised:
        region_polygons(load_mesh(path), "seat")
    assert str(raised.value) == ("--region seat: the mesh has no part of that name; the file names no parts (OBJ "
                                 "groups or materials, glTF nodes, PLY labels); select faces with --region @FILE, a "
                                 "file of face indices")


def test_a_long_list_of_parts_is_cut_with_the_count_of_the_rest(tmp_path):
    path = tmp_path / "many.obj"
    vertices = "v 0 0 0\nv 1 0 0\nv 0 1 0\n"
    path.write_text(vertices + "".join(f"g part{k:02d}\nf 1 2 3\n" for k in range(15)))
    with pytest.raises(MeshError) as raised:
        region_polygons(load_mesh(path), "seat")
    shown = ", ".join(f"group:part{k:02d}" for k in range(12))
    assert f"its parts are {shown} and 3 more (see `info MESH`)" in str(raised.value)
