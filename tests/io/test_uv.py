import numpy as np
import pytest

from tests.common import procedural
from text2mesh.errors import MeshError
from text2mesh.io.uv import unwrap


@pytest.mark.parametrize("name", ["icosphere", "torus", "nonmanifold_fan"])
def test_unwrap_splits_seams_only_in_the_copy(name):
    vertices, faces = getattr(procedural, name)()
    layout = unwrap(vertices, faces, 256)
    # The copy's faces are the mesh's faces, in order, through the vertex map.
    np.testing.assert_array_equal(layout.vertex_map[layout.faces], faces)
    assert set(layout.vertex_map.tolist()) == set(range(len(vertices)))
    assert len(layout.vertex_map) >= len(vertices) and layout.charts >= 1
    assert layout.uvs.dtype == np.float32 and (layout.uvs >= 0).all() and (layout.uvs <= 1).all()
    # Charts are scaled alike: every face's UV area relative to its 3D area is about the same.
    uv = layout.uvs[layout.faces].astype(np.float64)
    edge1, edge2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    uv_area = 0.5 * np.abs(edge1[:, 0] * edge2[:, 1] - edge1[:, 1] * edge2[:, 0])
    p = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    ratio = uv_area / area
    assert np.percentile(ratio, 90) / np.percentile(ratio, 10) < 3


def test_unwrap_refuses_an_empty_mesh():
    vertices, faces = procedural.icosphere(1)
    with pytest.raises(MeshError, match="no faces"):
        unwrap(vertices, faces[:0], 64)
