"""Meshes as users bring them: split seam vertices, mixed winding, Z-up files, coarse meshes."""

import io
import json
import struct

import numpy as np
import pytest
import trimesh

from tests.common import procedural
from tests.gltf import validate_gltf
from text2mesh.errors import MeshError
from text2mesh.io import load_mesh, mesh_from_arrays, save_mesh, subdivide_midpoint, vertex_normals
from text2mesh.io.formats import FORMATS, file_up
from text2mesh.io.mesh import UP_AXES, check_up, reframe, up_rotation
from text2mesh.io.statistics import coarse_hint, is_coarse, midpoint_rounds, outward_closed, run_info, up_hint
from text2mesh.io.weld import weld_map
from text2mesh.io.winding import orient_faces


def split_along_seam(vertices, faces, side=0):
    """A copy split along a seam as an exporter splits it along a UV seam: each vertex shared by the
    faces on both sides of the plane x = mean x gets a copy (appended) that the faces beyond it use.

    Returns:
        (vertices, faces, seam): ``seam[i]`` is the original of appended copy ``len(vertices) + i``.
    """
    faces = faces.copy()
    right = vertices[faces].mean(1)[:, side] > vertices[:, side].mean()
    seam = np.intersect1d(faces[right], faces[~right])
    assert len(seam) > 0
    copies = np.arange(len(vertices))
    copies[seam] = len(vertices) + np.arange(len(seam))
    faces[right] = copies[faces[right]]
    return np.concatenate([vertices, vertices[seam]]), faces, seam


def flip_some(faces, share=0.3, seed=0):
    flipped = np.random.default_rng(seed).random(len(faces)) < share
    result = faces.copy()
    result[flipped] = faces[flipped][:, [0, 2, 1]]
    return result, flipped


# --- welding ---------------------------------------------------------------------------------------


def test_split_seam_copies_share_the_normal_of_the_unsplit_mesh():
    vertices, faces = procedural.icosphere(3)
    split, split_faces, used = split_along_seam(vertices, faces)
    whole = mesh_from_arrays(vertices, faces, frame=None)
    mesh = mesh_from_arrays(split, split_faces, frame=None)
    assert len(mesh.vertices) == len(split)  # nothing merged, file order kept
    np.testing.assert_array_equal(mesh.vertices, split.astype(np.float32))
    np.testing.assert_array_equal(mesh.weld[len(vertices):], used)
    assert mesh.report.vertices_welded == 2 * len(used) and mesh.report.welded_positions == len(used)
    np.testing.assert_array_equal(mesh.normals[len(vertices):], mesh.normals[used])
    # the oracle: the welded normals are the unsplit mesh's (up to summation order), and the sphere's radial direction
    np.testing.assert_allclose(mesh.normals[: len(vertices)], whole.normals, atol=1e-6)
    radial = vertices / np.linalg.norm(vertices, axis=1, keepdims=True)
    assert np.degrees(np.arccos(np.clip((mesh.normals[: len(vertices)] * radial).sum(1), -1, 1))).max() < 3
    # without the weld each copy has its own normal (each half fan's): a displacement would tear the seam
    unwelded = vertex_normals(split, split_faces)
    assert np.degrees(np.arccos(np.clip((unwelded[used] * unwelded[len(vertices):]).sum(1), -1, 1))).max() > 5


def test_weld_tolerance_is_relative_to_the_bounding_radius():
    vertices, faces = procedural.icosphere(2)
    for scale in (1e-4, 1.0, 1e6):
        split, split_faces, used = split_along_seam(vertices * scale, faces)
        near = split.copy()
        near[len(vertices):] += 1e-7 * scale  # float32 rounding of an exporter's transform
        np.testing.assert_array_equal(weld_map(near)[len(vertices):], used)
        far = split.copy()
        far[len(vertices):] += 1e-3 * scale  # a real gap, kept apart
        np.testing.assert_array_equal(weld_map(far), np.arange(len(split)))


def test_glb_with_split_vertices_keeps_its_vertex_list_and_reports_the_weld(tmp_path):
    vertices, faces = procedural.uv_sphere(12, 24)
    soup = vertices[faces].reshape(-1, 3)  # every face its own corners (flat-shaded export)
    path = tmp_path / "split.glb"
    trimesh.Trimesh(soup, np.arange(len(soup)).reshape(-1, 3), process=False).export(path)
    mesh = load_mesh(path, frame="sphere")
    assert len(mesh.vertices) == len(soup)
    assert mesh.report.welded_positions == len(np.unique(soup.round(6), axis=0))
    groups = mesh.weld
    for group in np.unique(groups)[:50]:
        members = np.flatnonzero(groups == group)
        assert (mesh.normals[members] == mesh.normals[members[0]]).all()
    assert outward_closed(mesh.vertices, groups[mesh.faces])  # closed once welded: the renders may cull
    assert not outward_closed(mesh.vertices, mesh.faces)
    assert any("welded" in line and f"{mesh.report.vertices_welded} vertices" in line for line in mesh.report.lines())


def test_saved_normals_follow_the_weld(tmp_path):
    vertices, faces = procedural.icosphere(2)
    split, split_faces, used = split_along_seam(vertices, faces)
    mesh = mesh_from_arrays(split, split_faces, frame=None)
    save_mesh(mesh, tmp_path / "out.glb")
    assert validate_gltf(tmp_path / "out.glb")[0]["errors"] == 0
    normals = glb_attribute(tmp_path / "out.glb", "NORMAL")  # what the file holds, read by the spec
    assert len(normals) == len(split)
    np.testing.assert_array_equal(normals[len(vertices):], normals[used])


def glb_attribute(path, name):
    """The float32 [N, 3] vertex attribute ``name`` of a GLB's first primitive, parsed by the glTF spec."""
    data = path.read_bytes()
    json_length = struct.unpack_from("<I", data, 12)[0]
    document = json.loads(data[20:20 + json_length])
    binary = data[20 + json_length + 8:]
    accessor = document["accessors"][document["meshes"][0]["primitives"][0]["attributes"][name]]
    view = document["bufferViews"][accessor["bufferView"]]
    start = view.get("byteOffset", 0) + accessor.get("byteOffset", 0)
    return np.frombuffer(binary, np.float32, accessor["count"] * 3, start).reshape(-1, 3)


# --- winding ---------------------------------------------------------------------------------------


def test_random_flips_are_undone_exactly_and_a_consistent_mesh_is_left_alone():
    vertices, faces = procedural.icosphere(3)
    identity = np.arange(len(vertices))
    same, count = orient_faces(vertices, faces, identity)
    assert count == 0 and same is faces
    flipped, which = flip_some(faces)
    repaired, count = orient_faces(vertices, flipped, identity)
    assert count == which.sum()
    np.testing.assert_array_equal(repaired, faces)
    mesh = mesh_from_arrays(vertices, flipped, frame=None)
    assert mesh.report.faces_rewound == which.sum()
    np.testing.assert_array_equal(mesh.faces, faces)


def test_winding_agrees_with_trimesh():
    """trimesh's fix_winding and fix_inversion are the oracle (slow, fine on a small mesh)."""
    vertices, faces = procedural.torus(rings=24, segments=12)
    flipped, _ = flip_some(faces, 0.4, seed=3)
    ours, _ = orient_faces(vertices, flipped, np.arange(len(vertices)))
    theirs = trimesh.Trimesh(vertices, flipped.copy(), process=False)
    trimesh.repair.fix_normals(theirs)
    assert theirs.is_winding_consistent and theirs.volume > 0
    checked = trimesh.Trimesh(vertices, ours, process=False)
    assert checked.is_winding_consistent and checked.volume > 0
    np.testing.assert_array_equal(np.sort(ours, 1), np.sort(theirs.faces, 1))
    np.testing.assert_allclose(checked.face_normals, theirs.face_normals, atol=1e-12)


def test_each_closed_part_turns_outward_and_open_parts_follow_their_majority():
    sphere, sphere_faces = procedural.icosphere(2)
    cube, cube_faces = procedural.cube()
    grid = np.array([[x, 0.0, z] for z in range(4) for x in range(4)], float) + 3
    grid_faces = np.array([f for r in range(3) for c in range(3) for f in
                           ([4 * r + c, 4 * r + c + 4, 4 * r + c + 1], [4 * r + c + 1, 4 * r + c + 4, 4 * r + c + 5])])
    inward = sphere_faces[:, ::-1]  # the whole sphere wound inwards
    flipped_grid, _ = flip_some(grid_faces, 0.3, seed=1)
    vertices = np.concatenate([sphere, cube + 2, grid])
    faces = np.concatenate([inward, cube_faces + len(sphere), flipped_grid + len(sphere) + len(cube)])
    repaired, _ = orient_faces(vertices, faces, np.arange(len(vertices)))
    parts = trimesh.Trimesh(vertices, repaired, process=False).split(only_watertight=False)
    volumes = sorted(part.volume for part in parts if part.is_watertight)
    assert len(volumes) == 2 and min(volumes) > 0
    sheet = repaired[len(sphere_faces) + len(cube_faces):]
    normals = np.cross(vertices[sheet[:, 1]] - vertices[sheet[:, 0]], vertices[sheet[:, 2]] - vertices[sheet[:, 0]])
    majority = np.sign(np.cross(grid[grid_faces[:, 1]] - grid[grid_faces[:, 0]],
                                grid[grid_faces[:, 2]] - grid[grid_faces[:, 0]])[:, 1])[0]
    assert (np.sign(normals[:, 1]) == majority).all()  # 70% of the sheet kept its side; the rest joined it


def test_flipped_faces_across_a_split_seam_are_repaired_through_the_weld():
    vertices, faces = procedural.icosphere(2)
    split, split_faces, _ = split_along_seam(vertices, faces)
    flipped, which = flip_some(split_faces, 0.3, seed=2)
    mesh = mesh_from_arrays(split, flipped, frame=None)
    np.testing.assert_array_equal(mesh.faces, split_faces)
    assert mesh.report.faces_rewound == which.sum()


def test_big_scan_repairs_in_seconds():
    vertices, faces = procedural.icosphere(6)  # 82k faces; bench/io_formats.py times 300k+
    flipped, which = flip_some(faces, 0.3)
    repaired, count = orient_faces(vertices, flipped, weld_map(vertices))
    assert count == which.sum() and np.array_equal(repaired, faces)


# --- up axis ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("up", UP_AXES)
def test_every_up_axis_is_a_proper_rotation_onto_plus_y(up):
    rotation = up_rotation(up)
    np.testing.assert_array_equal(rotation @ rotation.T, np.eye(3))
    assert np.linalg.det(rotation) == pytest.approx(1)
    axis = np.zeros(3)
    axis["xyz".index(up[1])] = 1.0 if up[0] == "+" else -1.0
    np.testing.assert_array_equal(rotation @ axis, [0, 1, 0])


def test_up_shorthands_and_errors():
    assert check_up("z") == "+z" and check_up(" -X ") == "-x" and check_up("+y") == "+y"
    with pytest.raises(MeshError, match="unknown up axis 'w'"):
        check_up("w")


def test_format_conventions():
    assert file_up("part.stl") == "+z" and file_up("part.STL.gz") == "+z" and file_up("print.3mf") == "+z"
    assert file_up("scene.glb") == "+y" and file_up("mesh.obj") == "+y"
    assert {suffix for suffix, fmt in FORMATS.items() if fmt.up != "+y"} == {".stl", ".3mf"}


def test_z_up_file_loads_upright_and_saves_back_in_its_own_frame(tmp_path):
    vertices, faces = procedural.vase()
    rotation = up_rotation("+z")
    z_up = vertices @ rotation  # rows: the Y-up vase as a Z-up file stores it
    path = tmp_path / "vase.obj"
    save_mesh(mesh_from_arrays(z_up, faces, frame=None), path)
    upright = load_mesh(path, frame="sphere", up="z")
    reference = load_mesh(io.BytesIO(path.read_bytes()), "obj", frame="sphere")
    reference = reframe(reference, "sphere", "+y")
    yup = mesh_from_arrays(vertices, faces, frame="sphere")
    np.testing.assert_allclose(upright.vertices, yup.vertices, atol=1e-6)
    np.testing.assert_allclose(upright.normals, yup.normals, atol=1e-5)
    np.testing.assert_allclose(upright.normalization.to_original(upright.vertices), z_up, atol=1e-6)
    save_mesh(upright, tmp_path / "back.ply")
    np.testing.assert_allclose(load_mesh(tmp_path / "back.ply", frame=None).vertices, z_up, atol=1e-6)
    turned = reframe(reference, "sphere", "+z")  # reframe turns the normals along with the vertices
    np.testing.assert_allclose(turned.vertices, yup.vertices, atol=1e-6)
    np.testing.assert_allclose(turned.normals, yup.normals, atol=1e-5)


def test_info_prints_the_up_axis_and_hints_at_a_better_one(tmp_path, capsys):
    vertices, faces = procedural.vase()
    stl = tmp_path / "vase.stl"
    obj = tmp_path / "vase_z.obj"
    save_mesh(mesh_from_arrays(vertices @ up_rotation("+z"), faces, frame=None), obj)
    trimesh.Trimesh(vertices @ up_rotation("+z"), faces, process=False).export(stl)
    run_info(str(stl), max_faces=10**6, as_json=False)
    text = capsys.readouterr().out
    assert "up axis: +z (by the STL convention" in text and "--up" not in text.split("repair:")[1]
    run_info(str(obj), max_faces=10**6, as_json=True)
    record = json.loads(capsys.readouterr().out)
    assert record["up"] == "+y" and "pass --up z" in record["up_hint"]
    run_info(str(obj), max_faces=10**6, as_json=True, up="z")
    assert json.loads(capsys.readouterr().out)["up_hint"] is None


def test_up_hint_reads_a_flat_base_or_a_tall_box():
    # a wide, low slab lying on its base in a Z-up file: 65% of its surface is flat across z, 26% across y
    vertices, faces = procedural.cube()
    slab = mesh_from_arrays(vertices * [3.0, 1.0, 0.4], faces, frame=None)
    assert up_hint(slab, "+z") is None
    assert "65% of the surface is a flat side across z" in up_hint(slab, "+y") and "--up z" in up_hint(slab, "+y")
    sphere = mesh_from_arrays(*procedural.icosphere(3), frame=None)
    assert up_hint(sphere, "+y") is None  # nothing flat, nothing tall: no hint
    pole = mesh_from_arrays(procedural.icosphere(3)[0] * [0.2, 0.2, 1.0], procedural.icosphere(3)[1], frame=None)
    assert "5.0x taller along z" in up_hint(pole, "+y") and up_hint(pole, "+z") is None


# --- subdivision and the coarse hint ---------------------------------------------------------------


def test_midpoint_subdivision_halves_the_longest_edge():
    mesh = mesh_from_arrays(*procedural.icosphere(1), frame="sphere")

    def longest(m):
        edges = np.concatenate([m.faces[:, [0, 1]], m.faces[:, [1, 2]], m.faces[:, [2, 0]]])
        return np.linalg.norm(m.vertices[edges[:, 0]] - m.vertices[edges[:, 1]], axis=1).max()

    finer = subdivide_midpoint(mesh, 1)
    assert longest(finer) == pytest.approx(longest(mesh) / 2, rel=1e-6)
    assert len(finer.faces) == 4 * len(mesh.faces)


@pytest.mark.parametrize("subdivisions", [0, 1, 2, 3])
def test_following_the_coarse_hint_makes_it_go_away(subdivisions):
    mesh = mesh_from_arrays(*procedural.icosphere(subdivisions), frame="sphere")
    rounds = midpoint_rounds(mesh)
    hint = coarse_hint(mesh)
    assert rounds >= 1 and f"--subdivide {rounds} " in hint
    followed = subdivide_midpoint(mesh, rounds)
    assert not is_coarse(followed) and coarse_hint(followed) is None
    if rounds > 1:  # and it asks for no more than needed
        assert is_coarse(subdivide_midpoint(mesh, rounds - 1))


def test_split_seams_stay_welded_through_subdivision():
    vertices, faces = procedural.icosphere(2)
    split, split_faces, used = split_along_seam(vertices, faces)
    finer = subdivide_midpoint(mesh_from_arrays(split, split_faces, frame=None), 1)
    whole = subdivide_midpoint(mesh_from_arrays(vertices, faces, frame=None), 1)
    # the seam's edge midpoints are new copies of one another and share their normal
    assert finer.report.welded_positions > len(used)
    for group in np.unique(finer.weld):
        members = np.flatnonzero(finer.weld == group)
        assert (finer.normals[members] == finer.normals[members[0]]).all()
    # every extra vertex of the split copy is the one copy of a position the whole mesh has once
    assert finer.report.welded_positions == len(finer.vertices) - len(whole.vertices)
    assert finer.report.vertices_welded == 2 * finer.report.welded_positions


def test_double_sided_layers_are_not_welded_and_split_hard_edges_are():
    # a card stored as two coincident layers, the back wound the other way: each side keeps its own
    # normal (they would cancel into nothing if welded) and moves apart along it
    front = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    card = mesh_from_arrays(np.concatenate([front, front]), np.array([[0, 1, 2], [0, 2, 3], [4, 6, 5], [4, 7, 6]]),
                            frame=None)
    assert card.report.vertices_welded == 0 and card.report.faces_rewound == 0
    np.testing.assert_allclose(card.normals[:4], [[0, 0, 1]] * 4, atol=1e-6)
    np.testing.assert_allclose(card.normals[4:], [[0, 0, -1]] * 4, atol=1e-6)
    # a cube with split normals (flat-shaded export: 24 vertices): the corners' copies, 90 degrees
    # apart, are welded and the cube does not open
    vertices, faces = procedural.cube()
    soup = vertices[faces].reshape(-1, 3)
    cube = mesh_from_arrays(soup, np.arange(len(soup)).reshape(-1, 3), frame=None)
    assert cube.report.welded_positions == 8
    corner = np.flatnonzero(cube.weld == cube.weld[0])
    assert len(corner) > 1 and (cube.normals[corner] == cube.normals[corner[0]]).all()


def test_a_collada_file_declares_its_up_axis(tmp_path, capsys):
    vertices, faces = procedural.vase(rows=8, segments=12)
    text = trimesh.exchange.dae.export_collada(trimesh.Trimesh(vertices @ up_rotation("+z"), faces, process=False))
    text = text.decode() if isinstance(text, bytes) else text
    assert "<up_axis>Y_UP</up_axis>" in text
    y_file, z_file = tmp_path / "y.dae", tmp_path / "z.dae"
    y_file.write_text(text)
    z_file.write_text(text.replace("<up_axis>Y_UP</up_axis>", "<up_axis>Z_UP</up_axis>"))
    assert file_up(y_file) == "+y" and file_up(z_file) == "+z"
    declared = load_mesh(z_file, frame="sphere", up=None)
    assert declared.normalization.up == "+z"
    np.testing.assert_array_equal(declared.vertices, load_mesh(z_file, frame="sphere", up="z").vertices)
    assert load_mesh(y_file, frame="sphere", up=None).normalization.up == "+y"
    run_info(str(z_file), max_faces=10**6, as_json=False)
    assert "up axis: +z (as the file declares" in capsys.readouterr().out
