import io
import json
import re

import numpy as np
import pytest

from tests.common import procedural
from text2mesh.errors import MeshError
from text2mesh.io import (MeshStatistics, mesh_from_arrays, mesh_statistics, subdivide_midpoint,
                          subdivide_to_edge_length)
from text2mesh.io.statistics import coarse_hint, is_coarse, outward_closed, run_info


def test_cube_statistics_in_the_original_frame():
    vertices, faces = procedural.cube(size=0.8)
    stats = mesh_statistics(mesh_from_arrays(vertices + 3, faces))  # normalized inside, measured outside
    assert isinstance(stats, MeshStatistics)
    assert (stats.vertices, stats.faces, stats.edges) == (8, 12, 18)
    np.testing.assert_allclose(stats.bounds_min, [2.6] * 3, atol=1e-6)
    np.testing.assert_allclose(stats.bounds_max, [3.4] * 3, atol=1e-6)
    assert np.isclose(stats.surface_area, 6 * 0.8**2, rtol=1e-6)
    assert np.isclose(stats.edge_length_min, 0.8, rtol=1e-6)
    assert np.isclose(stats.edge_length_max, 0.8 * 2**0.5, rtol=1e-6)
    assert np.isclose(stats.edge_length_mean, (12 * 0.8 + 6 * 0.8 * 2**0.5) / 18, rtol=1e-6)
    assert (stats.nonmanifold_edges, stats.boundary_edges, stats.components, stats.euler_characteristic) == (0, 0, 1, 2)


def test_torus_genus_and_two_components():
    v, f = procedural.torus(rings=10, segments=6)
    assert mesh_statistics(mesh_from_arrays(v, f)).euler_characteristic == 0
    both = mesh_from_arrays(np.concatenate([v, v + 2]), np.concatenate([f, f + len(v)]))
    assert mesh_statistics(both).components == 2


def test_fan_counts_nonmanifold_and_boundary_edges():
    stats = mesh_statistics(mesh_from_arrays(*procedural.nonmanifold_fan(blades=4)))
    assert stats.nonmanifold_edges == 1 and stats.boundary_edges == 12


def test_statistics_need_a_mesh():
    with pytest.raises(MeshError):
        mesh_statistics(procedural.cube())


def test_run_info_text_and_json(tmp_path):
    v, f = procedural.cube()
    path = tmp_path / "cube.obj"
    path.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in v) + "".join(f"f {a+1} {b+1} {c+1}\n" for a, b, c in f))
    text = io.StringIO()
    assert run_info(str(path), max_faces=100, as_json=False, stream=text) == 0
    for expected in ("vertices: 8", "faces: 12", "surface area: 3.84", "boundary edges: 0", "removed 0 duplicate"):
        assert expected in text.getvalue()
    out = io.StringIO()
    run_info(str(path), max_faces=100, as_json=True, stream=out)
    document = json.loads(out.getvalue())
    assert document["statistics"]["faces"] == 12 and document["repair"]["file_faces"] == 12
    assert np.isclose(document["normalization"]["scale"], 0.8)


def test_outward_closed_accepts_only_closed_meshes_wound_outwards():
    vertices, faces = procedural.icosphere(subdivisions=1)
    assert outward_closed(vertices, faces)
    assert not outward_closed(vertices, faces[:, [0, 2, 1]])  # closed but wound inwards
    assert not outward_closed(vertices, faces[1:])  # a hole
    mixed = faces.copy()
    mixed[0] = mixed[0, [0, 2, 1]]
    assert not outward_closed(vertices, mixed)  # one face against its neighbours
    assert not outward_closed(*procedural.nonmanifold_fan())
    # Nested shells: the outer one must face outward; the inner one is hidden inside it, so its
    # winding does not matter (a cavity faces inward, as winding repair leaves it).
    nested = np.concatenate([vertices, vertices * 0.5])
    inner_out, inner_in = (np.concatenate([faces, inner + len(vertices)]) for inner in (faces, faces[:, [0, 2, 1]]))
    assert outward_closed(nested, inner_out) and outward_closed(nested, inner_in)
    assert not outward_closed(nested, np.concatenate([faces[:, [0, 2, 1]], faces + len(vertices)]))
    # Side by side, both are seen: one inverted fails.
    apart = np.concatenate([vertices, vertices + [3.0, 0.0, 0.0]])
    assert outward_closed(apart, inner_out)
    assert not outward_closed(apart, inner_in)
    # An unused vertex is no shell.
    assert outward_closed(np.concatenate([vertices, [[5.0, 5.0, 5.0]]]), faces)
    assert not outward_closed(vertices, faces[:0])


# --- the coarse-mesh hint ----------------------------------------------------------------------------


def cad_cylinder():
    """A CAD-style cylinder: a finely divided side (5120 vertices) and two caps of long fan triangles."""
    return procedural.surface_of_revolution(np.full(32, 0.5), np.linspace(-0.5, 0.5, 32), segments=160)


def followed(mesh, hint, max_faces):
    """``mesh`` refined as ``hint`` says (its --subdivide or --max-edge-length, within its --max-faces or
    ``max_faces``), by the functions stylize refines with."""
    faces = re.search(r"--max-faces (\d+)", hint)
    limit = int(faces.group(1)) if faces else max_faces
    rounds = re.search(r"stylize it with --subdivide (\d+)", hint)
    if rounds:
        assert len(mesh.faces) * 4 ** int(rounds.group(1)) <= limit  # what stylize checks before subdividing
        return subdivide_midpoint(mesh, int(rounds.group(1)))
    length = re.search(r"stylize it with --max-edge-length ([0-9.e-]+)", hint)
    return subdivide_to_edge_length(mesh, float(length.group(1)), max_faces=limit)


def test_long_edges_beside_fine_detail_get_an_edge_length_that_fits_max_faces():
    mesh = mesh_from_arrays(*cad_cylinder(), frame="sphere")
    assert "--subdivide 3 (midpoint subdivision: 10240 -> 655360 faces)" in coarse_hint(mesh)  # it fits: as before
    hint = coarse_hint(mesh, max_faces=100_000)
    assert "stylize it with --max-edge-length 0.1 (splits the long edges only: 10240 -> 18560 faces)" in hint
    assert "--subdivide" not in hint
    refined = followed(mesh, hint, 100_000)
    assert len(refined.faces) == 18560 and not is_coarse(refined) and coarse_hint(refined, max_faces=100_000) is None


@pytest.mark.parametrize("max_faces", [1_000, 20_000, 300_000])
@pytest.mark.parametrize("shape", ["cube", "vase", "torus", "cad"])
def test_the_hint_never_names_what_max_faces_refuses_and_following_it_silences_it(shape, max_faces):
    arrays = cad_cylinder() if shape == "cad" else getattr(procedural, shape)()
    mesh = mesh_from_arrays(*arrays, frame="sphere")
    hint = coarse_hint(mesh, max_faces=max_faces)
    refined = followed(mesh, hint, max_faces)
    if f"more than --max-faces {max_faces} allows" not in hint:  # it fits the user's limit
        assert "--max-faces" not in hint and len(refined.faces) <= max_faces
    assert not is_coarse(refined)


def test_the_hint_judges_the_mesh_after_the_users_own_subdivision():
    mesh = mesh_from_arrays(*procedural.icosphere(3), frame="sphere")  # needs two rounds
    enough = subdivide_midpoint(mesh, 2)
    assert coarse_hint(mesh, refined=enough, subdivide=2) is None
    once = subdivide_midpoint(mesh, 1)
    hint = coarse_hint(mesh, refined=once, subdivide=1)
    assert hint.startswith(f"coarse for a style field ({len(once.vertices)} vertices, longest edge")
    assert "after --subdivide 1): stylize it with --subdivide 2 " in hint and hint.endswith("instead of --subdivide 1")
    # an edge length that splits every edge short enough but leaves too few vertices: a shorter one
    cube = mesh_from_arrays(*procedural.cube(), frame="sphere")
    split = subdivide_to_edge_length(cube, 0.1)
    hint = coarse_hint(cube, refined=split, max_edge_length=0.1)
    assert "stylize it with --max-edge-length 0.05 " in hint and hint.endswith("instead of --max-edge-length 0.1")
    assert not is_coarse(followed(cube, hint, 2_000_000))
    assert coarse_hint(cube, refined=subdivide_to_edge_length(cube, 0.05), max_edge_length=0.05) is None


def test_an_edge_split_to_exactly_the_threshold_is_not_coarse():
    # the unit sphere frame: --max-edge-length 0.1 leaves edges of 0.1 of the radius (in float32)
    mesh = mesh_from_arrays(*cad_cylinder(), frame="sphere")
    refined = subdivide_to_edge_length(mesh, 0.1)
    assert len(refined.vertices) >= 5000 and not is_coarse(refined)
