"""One iteration of a ``--material pbr`` run: the material's renders, its gradients and its lights."""

import pytest
import torch

from tests.common import DEVICES
from tests.pipeline.train.test_step import small_config, tiny_scene
from text2mesh.pipeline.field.build import build_field
from text2mesh.pipeline.render import lights as light_rigs
from text2mesh.pipeline.render import shading
from text2mesh.pipeline.settings.stylize import FieldConfig
from text2mesh.pipeline.train import step as stylize_step
from text2mesh.pipeline.train.losses import view_averaged_similarity
from text2mesh.pipeline.train.step import embed_terms, iteration_step

PBR = FieldConfig(width=32, n_frequencies=16, material="pbr")


def _material_rows(model):
    """The gradient of the colour branch's last layer: rows 0-2 base colour, 3 roughness, 4 metallic."""
    return model.color_branch[-1].weight.grad


def test_the_coloured_term_reaches_roughness_and_metallic_and_the_gray_term_does_not():
    scene, config = tiny_scene(), small_config(network=PBR)
    model = build_field(config.network, scene.vertices, seed=0)
    terms = embed_terms(model, scene, config, torch.Generator().manual_seed(0))
    (-view_averaged_similarity(terms.full, scene.targets).sum()).backward()
    grad = _material_rows(model)
    assert all(torch.count_nonzero(grad[row]) > 0 for row in (3, 4)), "roughness and metallic get no gradient"
    model.zero_grad(set_to_none=True)
    terms = embed_terms(model, scene, config, torch.Generator().manual_seed(0))
    (-view_averaged_similarity(terms.displ, scene.targets).sum()).backward()
    assert _material_rows(model) is None or torch.count_nonzero(_material_rows(model)) == 0


def test_the_coloured_renders_are_shaded_by_the_material_under_a_turned_rig_and_the_gray_ones_are_not(monkeypatch):
    scene, config = tiny_scene(), small_config(network=PBR)
    seen, turned = [], []
    real_render, real_turn = shading.render, light_rigs.turned_rig

    def render(vertices, faces, cameras, size, colors=None, background=(1.0, 1.0, 1.0), cull_backfaces=False,
               material=None, lights=None):
        seen.append((colors is not None, material is not None, lights))
        return real_render(vertices, faces, cameras, size, colors, background, cull_backfaces=cull_backfaces,
                           material=material, lights=lights)

    def turned_rig(rig, generator):
        turned.append(real_turn(rig, generator))
        return turned[-1]

    monkeypatch.setattr(stylize_step, "render", render)
    monkeypatch.setattr(stylize_step, "turned_rig", turned_rig)
    model = build_field(config.network, scene.vertices, seed=0)
    for _ in range(2):
        iteration_step(model, scene, config, torch.Generator().manual_seed(len(turned)))
    assert [(c, m) for c, m, _ in seen] == [(True, True), (False, False)] * 2
    assert seen[0][2] is turned[0] and seen[1][2] is None and seen[2][2] is turned[1]
    # a new turn every iteration, never the studio rig itself
    studio = light_rigs.studio_rig().directions
    assert not torch.allclose(turned[0].directions, turned[1].directions)
    assert not torch.allclose(turned[0].directions, studio)


def test_a_pbr_iteration_differs_from_a_diffuse_one_only_where_the_material_shows():
    scene = tiny_scene()
    diffuse, pbr = small_config(), small_config(network=PBR)
    results = {}
    for name, config in (("diffuse", diffuse), ("pbr", pbr)):
        model = build_field(config.network, scene.vertices, seed=0)
        results[name] = embed_terms(model, scene, config, torch.Generator().manual_seed(0))
    # the same coloured views; the material changes the coloured embeddings
    assert torch.equal(results["diffuse"].views.azimuth, results["pbr"].views.azimuth)
    assert not torch.allclose(results["diffuse"].full, results["pbr"].full)


@pytest.mark.parametrize("device", DEVICES)
def test_a_material_iteration_runs_on_the_fields_device(device):
    # the studio rig is built on the CPU: the step's turned rig must be on the mesh's device
    scene, config = tiny_scene(device), small_config(network=PBR)
    model = build_field(config.network, scene.vertices, seed=0).to(device)
    result = iteration_step(model, scene, config, torch.Generator().manual_seed(0))
    assert result.terms.full.device.type == device and torch.isfinite(torch.as_tensor(result.similarities.loss))
    assert torch.count_nonzero(_material_rows(model)[3:]) > 0
