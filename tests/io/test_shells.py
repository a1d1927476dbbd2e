"""Nested shells: a cavity (a shell inside an odd number of others) keeps facing inward."""

import io

import numpy as np
import pytest

from tests.common import procedural
from tests.io import helpers
from text2mesh.io import mesh_from_arrays
from text2mesh.io.shells import containment_depth
from text2mesh.io.statistics import run_info

SPHERE, SPHERE_FACES = procedural.icosphere(3)
INWARD = SPHERE_FACES[:, [0, 2, 1]]


def shells(*placed):
    """One mesh of spheres, each ``(scale, offset, faces)``: vertices and faces appended in order."""
    vertices = [SPHERE * scale + np.asarray(offset, np.float32) for scale, offset, _ in placed]
    faces = [f + i * len(SPHERE) for i, (_, _, f) in enumerate(placed)]
    return np.concatenate(vertices), np.concatenate(faces)


def signed_volumes(vertices, faces, count):
    """The signed volume of each of ``count`` equal-sized shells of ``faces``, in order."""
    corners = vertices[faces].astype(np.float64)
    volume = np.einsum("ij,ij->i", corners[:, 0], np.cross(corners[:, 1], corners[:, 2])) / 6
    return volume.reshape(count, -1).sum(1)


def test_a_cavity_that_faces_inward_is_kept_as_it_is():
    vertices, faces = shells((1.0, 0, SPHERE_FACES), (0.5, 0, INWARD))  # a hollow ball
    mesh = mesh_from_arrays(vertices, faces, frame=None)
    np.testing.assert_array_equal(mesh.faces, faces)
    assert mesh.report.faces_rewound == 0
    assert (mesh.report.inner_shells_kept, mesh.report.inner_shells_turned) == (1, 0)
    assert any(line.startswith("kept 1 inner shell facing inward") for line in mesh.report.lines())
    # the normals of the inner wall point into the hollow, towards the centre
    inner = slice(len(SPHERE), None)
    assert ((mesh.normals[inner] * mesh.vertices[inner]).sum(1) < 0).all()


def test_an_inner_shell_that_faced_outward_is_turned_inward():
    vertices, faces = shells((1.0, 0, SPHERE_FACES), (0.5, [0.05, -0.1, 0.08], SPHERE_FACES))
    mesh = mesh_from_arrays(vertices, faces, frame=None)
    outer, inner = signed_volumes(vertices, mesh.faces, 2)
    assert outer > 0 and inner < 0
    np.testing.assert_array_equal(mesh.faces[len(SPHERE_FACES):], INWARD + len(SPHERE))
    assert mesh.report.faces_rewound == len(SPHERE_FACES)
    assert (mesh.report.inner_shells_kept, mesh.report.inner_shells_turned) == (0, 1)
    assert any(line.startswith("turned 1 inner shell inward") for line in mesh.report.lines())


def test_three_levels_alternate_and_mixed_windings_are_made_consistent_first():
    rng = np.random.default_rng(4)
    placed = [(1.0, 0, INWARD), (0.7, [0.05, 0, 0], SPHERE_FACES), (0.35, [0.1, 0.05, 0], INWARD)]
    vertices, faces = shells(*placed)
    scrambled = faces.copy()
    flip = rng.random(len(faces)) < 0.3
    scrambled[flip] = scrambled[flip][:, [0, 2, 1]]
    mesh = mesh_from_arrays(vertices, scrambled, frame=None)
    volumes = signed_volumes(vertices, mesh.faces, 3)
    assert volumes[0] > 0 and volumes[1] < 0 and volumes[2] > 0  # solid, hollow, solid core
    assert mesh.report.inner_shells_kept + mesh.report.inner_shells_turned == 1


def test_spheres_side_by_side_both_face_outward():
    vertices, faces = shells((0.5, [-0.6, 0, 0], SPHERE_FACES), (0.5, [0.6, 0, 0], INWARD))
    mesh = mesh_from_arrays(vertices, faces, frame=None)
    assert (signed_volumes(vertices, mesh.faces, 2) > 0).all()
    assert mesh.report.inner_shells_kept == mesh.report.inner_shells_turned == 0
    assert not any("inner shell" in line for line in mesh.report.lines())


def test_a_shell_that_pokes_out_of_another_is_not_a_cavity():
    # an eye: most of it inside the head, its front outside and seen
    vertices, faces = shells((1.0, 0, SPHERE_FACES), (0.3, [0, 0, 0.4], INWARD))
    mesh = mesh_from_arrays(vertices, faces, frame=None)
    assert (signed_volumes(vertices, mesh.faces, 2) > 0).all()


def test_cubes_on_a_grid_nest_by_rays_that_graze_no_edge():
    cube, cube_faces = procedural.cube(size=1.0)
    # the inner cube's corners lie on the outer one's axes and diagonals: rays along them would hit edges
    vertices = np.concatenate([cube, cube * 0.5, cube * 0.5 + [2, 0, 0]])
    faces = np.concatenate([cube_faces, cube_faces + 8, cube_faces + 16])
    label = np.repeat([0, 1, 2], len(cube_faces))
    closed = np.ones(3, dtype=bool)
    np.testing.assert_array_equal(containment_depth(vertices, faces, label, closed), [0, 1, 0])


def test_an_open_surface_encloses_nothing():
    vertices, faces = shells((1.0, 0, SPHERE_FACES), (0.5, 0, SPHERE_FACES))
    label = np.repeat([0, 1], len(SPHERE_FACES))
    np.testing.assert_array_equal(containment_depth(vertices, faces, label, np.array([True, True])), [0, 1])
    np.testing.assert_array_equal(containment_depth(vertices, faces, label, np.array([False, True])), [0, 0])


@pytest.mark.parametrize("turned", [False, True])
def test_info_says_what_it_kept_or_turned(tmp_path, turned):
    vertices, faces = shells((1.0, 0, SPHERE_FACES), (0.5, 0, SPHERE_FACES if turned else INWARD))
    path = tmp_path / "hollow.obj"
    path.write_text(helpers.polygon_obj(vertices, faces))
    out = io.StringIO()
    run_info(str(path), max_faces=10**6, as_json=False, stream=out)
    expected = "turned 1 inner shell inward" if turned else "kept 1 inner shell facing inward"
    assert f"  {expected} (a closed shell inside an odd number of others bounds a cavity" in out.getvalue()
    assert f"re-wound {len(SPHERE_FACES) if turned else 0} faces" in out.getvalue()
