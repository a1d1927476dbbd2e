"""The clean final score against an oracle written out here: a ring of single renders, averaged, compared."""

import math

import numpy as np
import pytest
import torch

from tests.common import procedural
from text2mesh.encoders import load_encoder
from text2mesh.io import mesh_from_arrays
from text2mesh.pipeline.outputs.score import RING_VIEWS, final_score
from text2mesh.pipeline.render.cameras import look_at_cameras
from text2mesh.pipeline.render.shading import render
from text2mesh.pipeline.train.targets import TargetMesh


@pytest.fixture(scope="module")
def demo():
    return load_encoder("demo")


@pytest.fixture(scope="module")
def sphere():
    mesh = mesh_from_arrays(*procedural.icosphere(3), frame="sphere")
    vertices = torch.tensor(mesh.vertices)
    colors = torch.stack([0.5 + 0.5 * vertices[:, 0], 0.3 + 0 * vertices[:, 1], 0.5 - 0.5 * vertices[:, 0]], 1)
    return vertices, torch.tensor(mesh.faces), colors.clamp(0, 1)


def _ring_embedding(encoder, vertices, faces, colors, anchor, distance, background) -> torch.Tensor:
    """The mean embedding of 8 single renders at the anchor's elevation, from its azimuth in steps of 45 degrees."""
    embeddings = []
    for k in range(8):
        camera = look_at_cameras([math.radians(anchor[0] + 45 * k)], [math.radians(anchor[1])], distance)
        with torch.no_grad():
            image = render(vertices, faces, camera, encoder.image_size, colors, background).image.permute(0, 3, 1, 2)
            embeddings.append(encoder.encode_image(image)[0])
    return torch.stack(embeddings).mean(0)


def test_the_score_is_the_cosine_of_the_ring_s_mean_embedding_with_each_target(demo, sphere):
    vertices, faces, colors = sphere
    anchor, distance, background = (30.0, 20.0), 2.4, (0.2, 0.2, 0.6)  # none of them the defaults
    prompts = ["a red sphere", "a blue sphere"]
    targets = demo.encode_text(prompts)
    score = final_score(vertices, faces, colors, demo, targets=targets, names=prompts, anchor=anchor,
                        image_size=demo.image_size, camera_distance=distance, background=background)
    mean = _ring_embedding(demo, vertices, faces, colors, anchor, distance, background)
    expected = torch.nn.functional.cosine_similarity(mean[None], targets).tolist()
    assert RING_VIEWS == 8 and list(score.targets) == prompts
    np.testing.assert_allclose(list(score.targets.values()), expected, atol=1e-5)
    assert score.mean == pytest.approx(sum(expected) / 2, abs=1e-5)
    assert score.views[0] == (30.0, 20.0) and score.views[1] == (75.0, 20.0)
    assert len(score.views) == 8 and {e for _, e in score.views} == {20.0}
    # the settings are used: from the default distance and background the cosines differ
    default = final_score(vertices, faces, colors, demo, targets=targets, names=prompts, anchor=anchor,
                          image_size=demo.image_size)
    assert np.abs(np.array(list(default.targets.values())) - expected).max() > 1e-3
    assert score.to_json()["mean"] == score.mean and score.to_json()["augmentation"] is None


def test_a_mesh_target_is_its_own_ring_s_mean_embedding(demo, sphere):
    vertices, faces, colors = sphere
    anchor = (90.0, 10.0)
    other = TargetMesh(name="mesh: other.ply", vertices=vertices * 0.8, faces=faces, colors=1 - colors)
    score = final_score(vertices, faces, colors, demo, targets=demo.encode_text(["a red sphere"]), names=["a red sphere"],
                        anchor=anchor, image_size=demo.image_size, target_meshes=[other])
    assert list(score.targets) == ["a red sphere", "mesh: other.ply"]
    goal = _ring_embedding(demo, other.vertices, faces, other.colors, anchor, 2.0, (1.0, 1.0, 1.0))
    mean = _ring_embedding(demo, vertices, faces, colors, anchor, 2.0, (1.0, 1.0, 1.0))
    expected = float(torch.nn.functional.cosine_similarity(mean, goal, dim=0))
    assert score.targets["mesh: other.ply"] == pytest.approx(expected, abs=1e-5)


def test_the_views_are_recorded_in_degrees_to_four_decimals(demo, sphere):
    vertices, faces, colors = sphere
    score = final_score(vertices, faces, colors, demo, targets=demo.encode_text(["a red sphere"]), names=["a red sphere"],
                        anchor=(30.123456, 12.345678), image_size=demo.image_size)
    assert score.views[0] == (30.1235, 12.3457) and score.views[2] == (120.1235, 12.3457)
