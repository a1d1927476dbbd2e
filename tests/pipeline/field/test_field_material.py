"""The style field's material outputs (``--material pbr``): start values, ranges, parity of the diffuse field."""

import dataclasses

import pytest
import torch

from text2mesh.errors import ConfigError
from text2mesh.pipeline.field.network import (
    START_METALLIC,
    START_ROUGHNESS,
    FieldOutput,
    StyleField,
    material_from_raw,
)
from text2mesh.pipeline.field.build import build_field
from text2mesh.pipeline.settings.stylize import FieldConfig

PBR = dataclasses.replace(FieldConfig(), material="pbr")


def _positions(count=64, seed=0):
    return torch.rand(count, 3, generator=torch.Generator().manual_seed(seed)) - 0.5


def test_a_pbr_field_starts_as_a_plain_dielectric_and_the_input_mesh():
    out = StyleField(PBR)(_positions())
    assert torch.equal(out.colors, torch.full_like(out.colors, 0.5))
    assert torch.equal(out.displacement, torch.zeros(64))
    assert out.has_material and out.roughness.shape == (64,) and out.metallic.shape == (64,)
    assert torch.allclose(out.roughness, torch.full((64,), START_ROUGHNESS), atol=1e-6)
    assert torch.allclose(out.metallic, torch.full((64,), START_METALLIC), atol=1e-6)
    assert 0.6 <= START_ROUGHNESS <= 0.8 and START_METALLIC <= 0.05


def test_the_diffuse_field_is_unchanged_by_the_material_setting():
    """The pbr field differs only in its colour branch's last layer (two more zero rows): every other weight is
    drawn as before, so a diffuse run stays the reference's, and the diffuse field has no material."""
    diffuse = build_field(FieldConfig(), _positions(), seed=5).state_dict()
    pbr = build_field(PBR, _positions(), seed=5).state_dict()
    assert diffuse.keys() == pbr.keys()
    for key in diffuse:
        if key.startswith("color_branch.4."):
            assert pbr[key].shape[0] == 5 and torch.equal(pbr[key][:3], diffuse[key])
        else:
            assert torch.equal(diffuse[key], pbr[key]), key
    assert not StyleField(FieldConfig())(_positions()).has_material


def test_material_ranges_when_saturated_and_values_written_out():
    raw = torch.tensor([[0.0, 0.0], [40.0, 40.0], [-40.0, -40.0], [1.0, -1.0]])
    roughness, metallic = material_from_raw(raw)
    assert roughness[0] == pytest.approx(START_ROUGHNESS, abs=1e-6) and metallic[0] == pytest.approx(START_METALLIC, abs=1e-6)
    assert roughness[1] == pytest.approx(1.0) and metallic[1] == pytest.approx(1.0)
    assert roughness[2] >= 0 and roughness[2] < 1e-12 and metallic[2] < 1e-12
    # sigmoid(1 + logit(0.7)) and sigmoid(-1 + logit(0.02)), written out
    assert roughness[3] == pytest.approx(0.7 * 2.718281828 / (0.7 * 2.718281828 + 0.3), rel=1e-6)
    assert metallic[3] == pytest.approx(0.02 / (0.02 + 0.98 * 2.718281828), rel=1e-5)


def test_every_region_branch_learns_its_own_material():
    heads = torch.tensor([0] * 32 + [1] * 32)
    model = StyleField(PBR, branches=2, heads=heads)
    with torch.no_grad():
        model.region_color_branches[0][-1].bias[3:] = torch.tensor([2.0, 3.0])
    out = model(_positions())
    assert torch.allclose(out.roughness[:32], torch.full((32,), START_ROUGHNESS), atol=1e-6)
    assert torch.all(out.roughness[32:] > 0.9) and torch.all(out.metallic[32:] > 0.2)


def test_the_material_receives_gradients_through_the_colour_branch():
    model = StyleField(PBR)
    out = model(_positions())
    (out.roughness.sum() + 2 * out.metallic.sum()).backward()
    last = model.color_branch[-1]
    assert torch.count_nonzero(last.weight.grad[3:]) > 0 and torch.count_nonzero(last.weight.grad[:3]) == 0
    assert last.bias.grad[3] == pytest.approx(float((out.roughness * (1 - out.roughness)).detach().sum()), rel=1e-5)


def test_the_per_vertex_ablation_has_a_free_material():
    model = build_field(dataclasses.replace(PBR, field=False), _positions(10), seed=0)
    out = model(_positions(10))
    assert torch.allclose(out.roughness, torch.full((10,), START_ROUGHNESS), atol=1e-6)
    assert model.material_logits.shape == (10, 2) and model.material_logits.requires_grad


def test_field_output_take_and_apply_carry_the_material():
    out = FieldOutput(torch.rand(4, 3), torch.rand(4), torch.rand(4), torch.rand(4))
    taken = out.take(torch.tensor([3, 0]))
    assert torch.equal(taken.roughness, out.roughness[[3, 0]]) and torch.equal(taken.metallic, out.metallic[[3, 0]])
    assert len(out.tensors()) == 4 and len(FieldOutput(torch.rand(4, 3), torch.rand(4)).tensors()) == 2
    assert FieldOutput(torch.rand(4, 3), torch.rand(4)).take(torch.tensor([1])).roughness is None


@pytest.mark.parametrize("bad, message", [({"material": "glossy"}, "--material must be one of diffuse, pbr"),
                                          ({"material": "pbr", "geometry_only": True}, "--geometry-only")])
def test_bad_material_settings_are_refused(bad, message):
    with pytest.raises(ConfigError, match=message):
        dataclasses.replace(FieldConfig(), **bad).validate()
