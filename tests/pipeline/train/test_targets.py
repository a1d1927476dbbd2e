"""Mesh targets as a run reads them: framed, coloured from the file (or gray), within --max-faces."""

import numpy as np
import pytest
import torch

from tests.common import procedural
from text2mesh.errors import MeshError
from text2mesh.io import mesh_from_arrays, save_mesh
from text2mesh.pipeline.settings.stylize import StylizeConfig
from text2mesh.pipeline.train.targets import mesh_target_name, read_target_meshes


@pytest.fixture
def painted(tmp_path):
    """An off-centre icosphere with a colour per vertex (red to blue along x)."""
    vertices, faces = procedural.icosphere(1)
    colors = np.stack([(vertices[:, 0] + 1) / 2, np.full(len(vertices), 0.25), (1 - vertices[:, 0]) / 2], axis=1)
    path = tmp_path / "painted.ply"
    save_mesh(mesh_from_arrays(vertices * 2 + 5, faces, frame=None), path, colors=colors.astype(np.float32))
    return path, colors, faces


def test_a_target_mesh_is_framed_as_the_source_and_keeps_its_colours(painted):
    path, colors, faces = painted
    (target,) = read_target_meshes(StylizeConfig(target_meshes=(str(path),)), torch.device("cpu"))
    assert target.name == mesh_target_name(str(path)) == f"mesh: {path}"
    assert target.vertices.dtype == torch.float32 and target.faces.dtype == torch.int64
    radius = (target.vertices - target.vertices.mean(0)).norm(dim=1)
    assert float(radius.max()) == pytest.approx(1.0, abs=1e-5)  # the unit sphere of the default frame
    assert target.colors.dtype == torch.float32
    np.testing.assert_allclose(target.colors.numpy(), colors, atol=1 / 255 + 1e-6)  # 8-bit in the file


def test_a_gray_target_and_a_colourless_file_render_plain_gray(painted, tmp_path):
    path, _, faces = painted
    (gray,) = read_target_meshes(StylizeConfig(target_meshes=(str(path),), target_gray=True), torch.device("cpu"))
    assert gray.colors is None
    plain = tmp_path / "plain.ply"
    save_mesh(mesh_from_arrays(*procedural.icosphere(1), frame=None), plain)
    (uncoloured,) = read_target_meshes(StylizeConfig(target_meshes=(str(plain),)), torch.device("cpu"))
    assert uncoloured.colors is None


def test_a_target_mesh_over_max_faces_is_refused_like_the_source(painted):
    path, _, faces = painted
    with pytest.raises(MeshError, match=rf"{len(faces)} faces exceed the limit of {len(faces) - 1}; raise it with "
                                        rf"--max-faces {len(faces)}"):
        read_target_meshes(StylizeConfig(target_meshes=(str(path),), max_faces=len(faces) - 1), torch.device("cpu"))
