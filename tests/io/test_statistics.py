import io
import json

import numpy as np
import pytest

from tests.common import procedural
from text2mesh.errors import MeshError
from text2mesh.io import MeshStatistics, mesh_from_arrays, mesh_statistics
from text2mesh.io.statistics import outward_closed, run_info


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
