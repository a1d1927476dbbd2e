"""The material's maps (``--material pbr``): baked from the vertices or the field, against the values they came from."""

import dataclasses

import numpy as np
import pytest
import torch

from tests.common import procedural
from tests.pipeline.outputs.test_texture_bake import _bilinear, _stencil_covered
from text2mesh.io import mesh_from_arrays
from text2mesh.io.uv import unwrap
from text2mesh.pipeline.field.build import build_field
from text2mesh.pipeline.outputs import textured
from text2mesh.pipeline.outputs.texture_bake import bake_maps
from text2mesh.pipeline.run.folders import RunFolder
from text2mesh.pipeline.settings.sections import FieldConfig

SIZE = 256
ROUGH = torch.tensor([0.0, 0.35, 0.0], dtype=torch.float64)  # roughness 0.5 + 0.35 y: a gradient bottom to top
METAL = torch.tensor([-0.3, 0.0, 0.2], dtype=torch.float64)  # metallic 0.5 - 0.3 x + 0.2 z


def _linear_material(points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Linear in position: on a flat triangle the field's value at a point is the barycentric mix of its corners'."""
    points = points.double()
    return (0.5 + points @ ROUGH).float(), (0.5 + points @ METAL).float()


@pytest.fixture(scope="module")
def sphere():
    mesh = mesh_from_arrays(*procedural.icosphere(3), frame="sphere")
    layout = unwrap(mesh.vertices, mesh.faces, SIZE)
    colors = np.clip(0.5 + 0.3 * mesh.vertices * [1.0, -1.0, 0.5], 0, 1).astype(np.float32)
    height = (0.02 * mesh.vertices[:, 0]).astype(np.float32)
    roughness, metallic = (value.numpy() for value in _linear_material(torch.from_numpy(mesh.vertices)))
    assert 0 < roughness.min() and roughness.max() < 1 and 0 < metallic.min() and metallic.max() < 1
    return mesh, layout, colors, height, roughness, metallic


def _bake(sphere, material: bool = True, **options):
    mesh, layout, colors, height, roughness, metallic = sphere
    extra = {"roughness": roughness, "metallic": metallic} if material else {}
    return bake_maps(mesh.vertices, mesh.normals, mesh.faces, layout, size=SIZE, colors=colors, displacement=height,
                     **extra, **options)


def _field(points):
    """A style field's answer with a material: colours and relief smooth in position, the linear material."""
    colors = torch.sigmoid(points * torch.tensor([1.0, -1.0, 0.5]))
    return (colors, 0.02 * points[:, 0], *_linear_material(points))


@pytest.mark.parametrize("mode", ["interpolate", "field"])
def test_the_baked_maps_sample_back_to_the_vertex_roughness_and_metallic(sphere, mode):
    mesh, layout, colors, height, roughness, metallic = sphere
    bake = _bake(sphere, field_style=_field if mode == "field" else None)
    assert bake.mode == mode and bake.has_material
    assert bake.roughness.shape == bake.metallic.shape == (SIZE, SIZE) and bake.roughness.dtype == np.float32
    seam = np.bincount(layout.vertex_map)[layout.vertex_map] > 1
    usable = ~seam & _stencil_covered(bake.coverage, layout.uvs)
    assert usable.mean() > 0.5
    for baked, expected in ((bake.roughness, roughness), (bake.metallic, metallic)):
        sampled = _bilinear(baked[..., None], layout.uvs)[:, 0]
        error = np.abs(sampled - expected[layout.vertex_map])[usable]
        assert error.max() < 1 / 255, f"{mode}: {error.max() * 255:.2f} / 255"
    # where the charts are, the values span what the vertices do (a gradient, not a constant)
    assert np.ptp(bake.roughness[bake.coverage]) > 0.5 * np.ptp(roughness)


def test_a_linear_field_bakes_the_same_material_maps_as_its_vertex_values(sphere):
    """On flat triangles a linear function at a texel is the barycentric mix of its corners' values: the bakes agree."""
    by_vertices, by_field = _bake(sphere), _bake(sphere, field_style=_field)
    np.testing.assert_allclose(by_field.roughness, by_vertices.roughness, atol=2e-6)
    np.testing.assert_allclose(by_field.metallic, by_vertices.metallic, atol=2e-6)


def test_the_field_bake_is_the_fields_material_at_each_texel(sphere):
    mesh, layout, *_ = sphere

    def bumpy(points):  # not linear: the texels must be the field's own values, not a mix of the corners'
        colors, moved, _, _ = _field(points)
        return colors, moved, torch.sigmoid(4 * points[:, 1] * points[:, 0]), torch.sigmoid(3 * points[:, 2] ** 2 - 1)

    bake = _bake(sphere, field_style=bumpy)
    from text2mesh.pipeline.render.uv_rasterizer import uv_rasterize

    face_ids, bary = uv_rasterize(torch.from_numpy(layout.uvs), torch.from_numpy(layout.faces), SIZE)
    hit = (face_ids >= 0).nonzero().squeeze(1)
    corners = torch.from_numpy(mesh.vertices[layout.vertex_map]).double()[torch.from_numpy(layout.faces)[face_ids[hit]]]
    points = (bary[hit][:, :, None] * corners).sum(1).float()
    with torch.no_grad():
        _, _, roughness, metallic = bumpy(points)
    rows, cols = (hit // SIZE).numpy(), (hit % SIZE).numpy()
    np.testing.assert_allclose(bake.roughness[rows, cols], roughness.numpy(), atol=1e-6)
    np.testing.assert_allclose(bake.metallic[rows, cols], metallic.numpy(), atol=1e-6)


@pytest.mark.parametrize("mode", ["interpolate", "field"])
def test_the_material_leaves_the_diffuse_maps_exactly_as_they_are(sphere, mode):
    diffuse_field = (lambda points: _field(points)[:2]) if mode == "field" else None
    plain = _bake(sphere, material=False, field_style=diffuse_field)
    pbr = _bake(sphere, field_style=_field if mode == "field" else None)
    assert not plain.has_material and plain.roughness is None and plain.metallic is None
    for name in ("color", "displacement", "normal", "coverage", "normals", "tangents"):
        np.testing.assert_array_equal(getattr(pbr, name), getattr(plain, name), err_msg=name)


def test_the_material_is_dilated_into_the_gutter_and_the_rest_is_matte(sphere):
    bake = _bake(sphere, padding=3)
    frontier = bake.coverage.copy()
    for _ in range(3):
        padded = np.pad(frontier, 1)
        frontier = np.any([padded[i:i + SIZE, j:j + SIZE] for i in range(3) for j in range(3)], axis=0)
    gutter = frontier & ~bake.coverage
    assert gutter.any() and (~frontier).any()
    inside = bake.roughness[bake.coverage]
    assert inside.min() - 1e-6 <= bake.roughness[gutter].min() and bake.roughness[gutter].max() <= inside.max() + 1e-6
    assert (bake.roughness[~frontier] == 1).all() and (bake.metallic[~frontier] == 0).all()


def test_a_half_material_or_a_field_that_disagrees_with_the_vertices_is_refused(sphere):
    mesh, layout, colors, height, roughness, metallic = sphere
    with pytest.raises(ValueError, match="roughness and metallic together"):
        bake_maps(mesh.vertices, mesh.normals, mesh.faces, layout, size=64, colors=colors, displacement=height,
                  roughness=roughness)
    with pytest.raises(ValueError, match="returned no roughness and metallic"):
        _bake(sphere, field_style=lambda points: _field(points)[:2])
    with pytest.raises(ValueError, match="returned a roughness and metallic"):
        _bake(sphere, material=False, field_style=_field)


def _pbr_field(vertices: np.ndarray) -> torch.nn.Module:
    """A small ``--material pbr`` field whose zero-started last layers are drawn at random: the material varies."""
    config = FieldConfig(n_frequencies=16, width=32, depth=1, branch_depth=1, material="pbr")
    model = build_field(config, torch.from_numpy(vertices), seed=3)
    generator = torch.Generator().manual_seed(7)
    with torch.no_grad():
        for branch in (model.color_branch, model.displacement_branch):
            branch[-1].weight.copy_(torch.randn(branch[-1].weight.shape, generator=generator) * 4)
    return model


@pytest.mark.parametrize("mode", ["interpolate", "field"])
def test_texture_style_bakes_the_fields_material_welded_copies_taking_their_groups(tmp_path, monkeypatch, mode):
    mesh = mesh_from_arrays(*procedural.icosphere(2), frame="sphere")
    weld = np.arange(len(mesh.vertices))
    weld[1::7] = 0  # split seam copies, as a loaded file's welded groups: each takes its group's style
    mesh = dataclasses.replace(mesh, weld=weld)
    model = _pbr_field(mesh.vertices)
    seen = {}
    real = textured.bake_styled

    def spy(*args, **kwargs):
        seen.update(kwargs)
        seen["bake"] = real(*args, **kwargs)
        return seen["bake"]

    monkeypatch.setattr(textured, "bake_styled", spy)
    copy = RunFolder(tmp_path).textured
    result = textured.texture_style(copy, mesh, mesh.normalization, model, iteration=0, color_only=False, size=64,
                                    mode=mode, anchor=(30.0, 20.0), preview_size=32, progress=False)
    with torch.no_grad():
        style = model(torch.from_numpy(mesh.vertices), 0)
    np.testing.assert_array_equal(seen["roughness"], style.roughness.numpy()[weld])
    np.testing.assert_array_equal(seen["metallic"], style.metallic.numpy()[weld])
    assert np.ptp(seen["roughness"]) > 0.05 and np.ptp(seen["metallic"]) > 0.01
    bake = seen["bake"]
    assert bake.has_material and bake.mode == mode
    assert copy.complete(material=True) and set(copy.material_maps) <= set(result.files)
    inside = bake.coverage
    assert result.record["material"] == {"roughness": pytest.approx(float(bake.roughness[inside].mean())),
                                         "metallic": pytest.approx(float(bake.metallic[inside].mean()))}
    # the baked maps agree with the vertices' values (the field bake: the field's own at each point, welded or
    # not), loosely: at 64 texels a bilinear sample mixes a vertex's neighbours, and the welded copies make
    # jumps between neighbours (the exact checks are above)
    sampled = _bilinear(bake.roughness[..., None], bake.layout.uvs)[:, 0]
    usable = _stencil_covered(bake.coverage, bake.layout.uvs)
    expected = seen["roughness"] if mode == "interpolate" else style.roughness.numpy()
    error = np.abs(sampled - expected[bake.layout.vertex_map])[usable]
    assert error.max() < 0.1 * np.ptp(seen["roughness"]) and np.median(error) < 0.01 * np.ptp(seen["roughness"]) + 2e-3
