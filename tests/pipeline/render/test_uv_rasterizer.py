"""The UV-space rasterizer (text2mesh.pipeline.render.uv_rasterizer) against the geometry of its charts."""

import numpy as np
import pytest
import torch

from tests.common import procedural
from text2mesh.errors import ConfigError, MeshError
from text2mesh.io import mesh_from_arrays
from text2mesh.io.uv import unwrap
from text2mesh.pipeline.render.uv_rasterizer import uv_rasterize

SIZE = 512


@pytest.fixture(scope="module")
def sphere():
    mesh = mesh_from_arrays(*procedural.icosphere(3), frame="sphere")
    return mesh, unwrap(mesh.vertices, mesh.faces, SIZE)


def test_uv_rasterize_finds_each_texel_centre_in_its_face(sphere):
    mesh, layout = sphere
    face_ids, bary = uv_rasterize(torch.from_numpy(layout.uvs), torch.from_numpy(layout.faces), SIZE)
    hit = (face_ids >= 0).nonzero().squeeze(1)
    assert bary[hit].min() > -1e-9 and torch.allclose(bary[hit].sum(1), torch.ones(len(hit), dtype=torch.float64))
    # The barycentric mix of the face's UV corners is the texel centre.
    corners = torch.from_numpy(layout.uvs).double()[torch.from_numpy(layout.faces)[face_ids[hit]]]  # [N, 3, 2]
    centre = torch.stack([(hit % SIZE).double() + 0.5, (hit // SIZE).double() + 0.5], 1) / SIZE
    torch.testing.assert_close((bary[hit][:, :, None] * corners).sum(1), centre, atol=1e-9, rtol=0)
    # As many texels as the charts' area holds (up to their borders).
    uv = layout.uvs[layout.faces].astype(np.float64)
    e1, e2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum() * SIZE * SIZE
    assert abs(len(hit) - area) < 0.02 * area



def test_uv_rasterize_refuses_malformed_inputs_in_one_line():
    uvs, faces = torch.tensor([[0.1, 0.1], [0.9, 0.1], [0.5, 0.9]]), torch.tensor([[0, 1, 2]])
    with pytest.raises(MeshError, match=r"uvs must be .* \[V, 2\]"):
        uv_rasterize(uvs[:, :1], faces, 8)
    with pytest.raises(MeshError, match="int64"):
        uv_rasterize(uvs, faces.int(), 8)
    with pytest.raises(MeshError, match="outside 0..2"):
        uv_rasterize(uvs, faces + 1, 8)
    with pytest.raises(MeshError, match="NaN"):
        uv_rasterize(torch.full_like(uvs, float("nan")), faces, 8)
    with pytest.raises(ConfigError, match="positive integer"):
        uv_rasterize(uvs, faces, 0)
    face_ids, bary = uv_rasterize(uvs, faces, 8)
    assert face_ids.shape == (64,) and face_ids.dtype == torch.int64 and bary.shape == (64, 3)
    assert bary.dtype == torch.float64 and (face_ids >= 0).any() and (bary[face_ids < 0] == 0).all()
