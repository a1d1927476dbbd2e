import numpy as np
import pytest

from tests.common import procedural


def _signed_volume(vertices, faces):
    a, b, c = (vertices[faces[:, k]].astype(np.float64) for k in range(3))
    return np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6


@pytest.mark.parametrize("make", [procedural.uv_sphere, procedural.icosphere, procedural.torus, procedural.cube, procedural.vase])
def test_closed_shapes_are_outward_and_consistently_wound(make):
    vertices, faces = make()
    assert vertices.dtype == np.float32 and faces.dtype == np.int64
    assert faces.min() >= 0 and faces.max() < len(vertices)
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    _, counts = np.unique(directed, axis=0, return_counts=True)
    assert counts.max() == 1, "each directed edge once: consistent winding, closed 2-manifold"
    assert _signed_volume(vertices, faces) > 0
    assert np.abs(vertices).max() <= 0.5 + 1e-6


def test_icosphere_volume_approaches_ball():
    vertices, faces = procedural.icosphere(4, radius=0.5)
    assert _signed_volume(vertices, faces) == pytest.approx(4 / 3 * np.pi * 0.125, rel=0.01)


def test_nonmanifold_fan_has_an_edge_shared_by_many_faces():
    vertices, faces = procedural.nonmanifold_fan(blades=3)
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert counts.max() == 3
