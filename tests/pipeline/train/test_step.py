"""One iteration of the stylize loop, on a real (tiny, randomly initialised) open_clip model."""

import dataclasses

import numpy as np
import pytest
import torch

from tests.common import DEVICES, make_tiny_encoder, procedural
from text2mesh.io import mesh_from_arrays
from text2mesh.pipeline.field.build import build_field
from text2mesh.pipeline.render import rasterizer, shading
from text2mesh.pipeline.render.cameras import look_at_cameras
from text2mesh.pipeline.settings.stylize import AugmentConfig, FieldConfig, StylizeConfig, ViewConfig
from text2mesh.pipeline.train import step as stylize_step
from text2mesh.pipeline.train.losses import draw_matched_similarity, view_averaged_similarity
from text2mesh.pipeline.train.prepare import Scene
from text2mesh.pipeline.train.step import StepResult, embed_terms, iteration_step, stylized_geometry
from text2mesh.pipeline.train.stopwatch import Stopwatch
from text2mesh.pipeline.train.targets import TargetMesh

SIZE = 32


def tiny_scene(device="cpu", encoder=None, prompt="a red sphere") -> Scene:
    mesh = mesh_from_arrays(*procedural.icosphere(2), frame="sphere")
    encoder = encoder or make_tiny_encoder(device)
    return Scene(
        mesh=mesh,
        vertices=torch.as_tensor(mesh.vertices, device=device),
        normals=torch.as_tensor(mesh.normals, device=device),
        faces=torch.as_tensor(mesh.faces, device=device),
        encoder=encoder,
        targets=encoder.encode_text([prompt]),
        anchor=(90.0, 10.0),
        render_size=SIZE,
    )


def small_config(**sections) -> StylizeConfig:
    network = sections.pop("network", FieldConfig(width=32, n_frequencies=16))
    views = sections.pop("views", ViewConfig(n_views=3))
    return StylizeConfig(mesh="unused", prompt="a red sphere", network=network, views=views, **sections)


def _kick(model):
    """Move the zero-initialised output layers, as a few optimiser steps would."""
    gen = torch.Generator().manual_seed(5)
    with torch.no_grad():
        for branch in (model.color_branch, model.displacement_branch):
            branch[-1].weight.copy_(torch.randn(branch[-1].weight.shape, generator=gen) * 0.05)


def _grads(module):
    return [p.grad for p in module.parameters()]


def _is_zero(grads):
    return all(g is None or torch.count_nonzero(g) == 0 for g in grads)


def test_gray_term_reaches_only_shared_and_displacement_layers():
    scene, config = tiny_scene(), small_config()
    model = build_field(config.network, scene.vertices, seed=0)
    _kick(model)
    terms = embed_terms(model, scene, config, torch.Generator().manual_seed(0))
    (-view_averaged_similarity(terms.displ, scene.targets).sum()).backward()
    assert _is_zero(_grads(model.color_branch))
    assert not _is_zero(_grads(model.displacement_branch))
    assert not _is_zero(_grads(model.shared))

    model.zero_grad(set_to_none=True)
    terms = embed_terms(model, scene, config, torch.Generator().manual_seed(0))
    (-view_averaged_similarity(terms.full, scene.targets).sum()).backward()
    assert not _is_zero(_grads(model.color_branch))  # the coloured term does reach the colours


def test_two_renders_and_one_encoder_call_per_iteration(monkeypatch):
    scene, config = tiny_scene(), small_config(augmentation=AugmentConfig(n_augs=2, local_augs=3, displ_augs=4))
    calls = {"render": [], "encode": []}
    real_render, real_encode = shading.render, scene.encoder.encode_image

    def render(vertices, faces, cameras, size, colors=None, background=(1.0, 1.0, 1.0), cull_backfaces=False,
               material=None, lights=None):
        assert material is None and lights is None  # a diffuse run shades as the reference
        calls["render"].append("colour" if colors is not None else "gray")
        return real_render(vertices, faces, cameras, size, colors, background, cull_backfaces=cull_backfaces)

    def encode(images):
        calls["encode"].append(images.shape[0])
        return real_encode(images)

    monkeypatch.setattr(stylize_step, "render", render)
    monkeypatch.setattr(scene.encoder, "encode_image", encode)
    model = build_field(config.network, scene.vertices, seed=0)
    step = iteration_step(model, scene, config, torch.Generator().manual_seed(0))
    # the coloured views, then the gray render of its own fresh views
    assert calls == {"render": ["colour", "gray"], "encode": [(2 + 3 + 4) * 3]}  # draws x views
    sims = step.similarities
    assert sims.displ is not None and sims.local is not None and sims.loss.requires_grad
    assert step.log_fields()["draws"] == {"full": 2, "local": 3, "displ": 4}


def test_displacement_term_sees_its_own_views_and_both_start_at_the_anchor():
    scene, config = tiny_scene(), small_config()
    model = build_field(config.network, scene.vertices, seed=0)
    terms = embed_terms(model, scene, config, torch.Generator().manual_seed(0))
    assert not torch.equal(terms.views.azimuth[1:], terms.displ_views.azimuth[1:])
    for views in (terms.views, terms.displ_views):
        assert torch.rad2deg(views.azimuth[0]).item() == pytest.approx(scene.anchor[0], abs=1e-4)
        assert torch.rad2deg(views.elevation[0]).item() == pytest.approx(scene.anchor[1], abs=1e-4)
    fields = StepResult(None, terms).log_fields()
    assert len(fields["views"]) == len(fields["displ_views"]) == 3
    assert fields["views"][0] == [pytest.approx(90.0, abs=1e-3), pytest.approx(10.0, abs=1e-3)]
    assert 0 <= fields["warped"]["local"] <= 4 and fields["draws"] == {"full": 1, "local": 4, "displ": 4}


def test_init_renders_the_input_mesh_in_gray():
    scene, config = tiny_scene(), small_config()
    model = build_field(config.network, scene.vertices, seed=0)
    out, displaced = stylized_geometry(model, scene)
    # no displacement yet: the re-normalization of a mesh already in the unit sphere keeps it
    torch.testing.assert_close(displaced, scene.vertices, atol=1e-6, rtol=0)
    cameras = look_at_cameras([0.3, 2.0], [0.1, -0.4])
    fragments = rasterizer.rasterize(displaced, scene.faces, cameras, SIZE)
    coloured = shading.shade(fragments, displaced, scene.faces, cameras, out.colors).image
    gray = shading.shade(fragments, displaced, scene.faces, cameras).image
    assert fragments.mask.any()
    # equal up to the rounding of barycentric interpolation of the constant 0.5 albedo
    torch.testing.assert_close(coloured, gray, atol=1e-6, rtol=0)


def test_displaced_mesh_is_renormalized_and_gradients_flow_through_it():
    scene, config = tiny_scene(), small_config()
    model = build_field(config.network, scene.vertices, seed=0)
    _kick(model)
    out, displaced = stylized_geometry(model, scene, step=100)
    raw = scene.vertices + out.displacement[:, None] * scene.normals
    assert abs(raw.norm(dim=1).max().item() - 1) > 1e-3  # the displaced mesh left the unit sphere's fit
    torch.testing.assert_close(displaced.mean(0), torch.zeros(3), atol=1e-6, rtol=0)
    assert displaced.norm(dim=1).max().item() == pytest.approx(1.0, abs=1e-6)
    displaced.sum().backward()
    assert not _is_zero(_grads(model.displacement_branch))


def test_in_the_box_frame_the_displaced_mesh_is_fitted_back_into_the_unit_box():
    scene, config = tiny_scene(), small_config()
    scene = Scene(**{**scene.__dict__, "frame": "box"})
    model = build_field(config.network, scene.vertices, seed=0)
    _kick(model)
    _, displaced = stylized_geometry(model, scene, step=100)
    low, high = displaced.min(dim=0).values, displaced.max(dim=0).values
    torch.testing.assert_close((low + high) / 2, torch.zeros(3), atol=1e-6, rtol=0)  # the box's centre
    assert (high - low).max().item() == pytest.approx(1.0, abs=1e-6)  # its largest side, not the sphere's radius
    assert displaced.norm(dim=1).max().item() < 0.9


def test_term_layout_and_ablations():
    scene = tiny_scene()
    gen = lambda: torch.Generator().manual_seed(1)  # noqa: E731
    model = build_field(FieldConfig(width=32, n_frequencies=16), scene.vertices, seed=0)
    terms = embed_terms(model, scene, small_config(augmentation=AugmentConfig(n_augs=2)), gen())
    assert terms.full.shape == (2, 3, 32) and terms.local.shape == terms.displ.shape == (4, 3, 32)
    assert not torch.allclose(terms.full[0], terms.local[0])

    # --no-augment: each plain render is shown once; no local term repeats the coloured render
    plain = embed_terms(model, scene, small_config(augmentation=AugmentConfig(augment=False, n_augs=4)), gen())
    assert plain.full.shape == plain.displ.shape == (1, 3, 32) and plain.local is None
    sims = iteration_step(model, scene, small_config(augmentation=AugmentConfig(augment=False)), gen()).similarities
    expected = -(view_averaged_similarity(plain.full, scene.targets).sum()
                 + view_averaged_similarity(plain.displ, scene.targets).sum())
    assert sims.loss.item() == pytest.approx(expected.item(), rel=1e-5) and sims.local is None

    no_crop = embed_terms(model, scene, small_config(augmentation=AugmentConfig(crop=False)), gen())
    cropped = embed_terms(model, scene, small_config(augmentation=AugmentConfig(crop=True)), gen())
    assert no_crop.full.shape == (1, 3, 32) and no_crop.local.shape == (4, 3, 32)
    assert torch.equal(no_crop.full, cropped.full)  # the global term is drawn first, the same
    assert not torch.allclose(no_crop.local, cropped.local, atol=1e-4)  # the flag reaches the local term

    no_displ = embed_terms(model, scene, small_config(augmentation=AugmentConfig(displ_loss=False)), gen())
    assert no_displ.displ is None and no_displ.displ_views is None
    no_local = embed_terms(model, scene, small_config(augmentation=AugmentConfig(local_augs=0, displ_augs=1)), gen())
    assert no_local.local is None and no_local.displ.shape == (1, 3, 32)

    color_only = FieldConfig(width=32, n_frequencies=16, color_only=True)
    model_c = build_field(color_only, scene.vertices, seed=0)
    assert embed_terms(model_c, scene, small_config(network=color_only), gen()).displ is None

    per_vertex = FieldConfig(field=False)
    model_v = build_field(per_vertex, scene.vertices, seed=0)
    sims = iteration_step(model_v, scene, small_config(network=per_vertex), gen()).similarities
    # the free per-vertex parameters get gradients from the loss, whose terms are cosines
    assert torch.count_nonzero(model_v.color_logits.grad) > 0 and torch.count_nonzero(model_v.displacement_logits.grad) > 0
    assert -1 <= sims.full <= 1 and -1 <= sims.local <= 1 and torch.isfinite(sims.loss)


def test_geometry_targets_steer_the_crop_terms_only():
    scene = tiny_scene()
    geometry = scene.encoder.encode_text(["a bumpy sphere"])
    scene_g = Scene(**{**scene.__dict__, "geometry_targets": geometry})
    config = small_config()
    model = build_field(config.network, scene.vertices, seed=0)
    _kick(model)
    step = iteration_step(model, scene_g, config, torch.Generator().manual_seed(2))
    terms = step.terms
    expected = -(view_averaged_similarity(terms.full, scene.targets).sum()
                 + view_averaged_similarity(terms.local, geometry).sum()
                 + view_averaged_similarity(terms.displ, geometry).sum())
    assert step.similarities.loss.item() == pytest.approx(expected.item(), rel=1e-5)


def test_seeded_iteration_is_reproducible():
    scene, config = tiny_scene(), small_config()
    model = build_field(config.network, scene.vertices, seed=0)
    _kick(model)
    a = embed_terms(model, scene, config, torch.Generator().manual_seed(3))
    b = embed_terms(model, scene, config, torch.Generator().manual_seed(3))
    c = embed_terms(model, scene, config, torch.Generator().manual_seed(4))
    assert torch.equal(a.full, b.full) and torch.equal(a.displ, b.displ)
    assert not torch.equal(a.full, c.full)


@pytest.mark.parametrize("device", DEVICES)
def test_stopwatch_sections_and_device(device):
    scene, config = tiny_scene(device), small_config()
    model = build_field(config.network, scene.vertices, seed=0).to(device)
    watch = Stopwatch(torch.device(device))
    iteration_step(model, scene, config, torch.Generator().manual_seed(0), watch)
    assert set(watch.seconds) == {"field", "render", "augment", "encoder", "backward"}
    assert all(t > 0 for t in watch.seconds.values())



def test_crop_scales_reach_their_own_term_only():
    scene = tiny_scene()
    model = build_field(FieldConfig(width=32, n_frequencies=16), scene.vertices, seed=0)
    _kick(model)
    embed = lambda **aug: embed_terms(model, scene, small_config(augmentation=AugmentConfig(**aug)),  # noqa: E731
                                      torch.Generator().manual_seed(4))
    base = embed()
    wider = embed(crop_scale=0.4)
    # every crop up to 0.75 of the area fits at its first aspect ratio, so both runs draw alike
    assert torch.equal(base.full, wider.full) and torch.equal(base.displ, wider.displ)
    assert not torch.allclose(base.local, wider.local, atol=1e-4)
    wider_displ = embed(displ_crop_scale=0.4)
    assert torch.equal(base.local, wider_displ.local) and not torch.allclose(base.displ, wider_displ.displ, atol=1e-4)


def test_training_renders_use_the_background(monkeypatch):
    scene = tiny_scene()
    seen = []
    real_encode = scene.encoder.encode_image
    monkeypatch.setattr(scene.encoder, "encode_image", lambda images: seen.append(images) or real_encode(images))
    config = small_config(views=ViewConfig(n_views=3, background=(0.0, 0.2, 1.0)),
                          augmentation=AugmentConfig(augment=False))
    model = build_field(config.network, scene.vertices, seed=0)
    embed_terms(model, scene, config, torch.Generator().manual_seed(0))
    corners = seen[0][:, :, 0, 0]  # the top-left pixel of every coloured and gray render is background
    torch.testing.assert_close(corners, torch.tensor([[0.0, 0.2, 1.0]]).expand(6, 3))


def _with_target_meshes(scene: Scene, *targets) -> Scene:
    return dataclasses.replace(scene, target_meshes=tuple(targets))


def _sphere_target(colors=None, name="mesh: target") -> TargetMesh:
    mesh = mesh_from_arrays(*procedural.icosphere(2), frame="sphere")
    return TargetMesh(name, torch.as_tensor(mesh.vertices), torch.as_tensor(mesh.faces),
                      None if colors is None else torch.as_tensor(colors, dtype=torch.float32))


def test_mesh_target_embedding_is_the_mean_of_its_renders_from_the_iterations_views():
    scene = tiny_scene()
    coarse = procedural.icosphere(1)
    red = _sphere_target(np.tile([[0.9, 0.1, 0.1]], (len(scene.vertices), 1)), "mesh: red")
    other = mesh_from_arrays(*coarse, frame="sphere")
    gray_other = TargetMesh("mesh: other", torch.as_tensor(other.vertices), torch.as_tensor(other.faces), None)
    scene = _with_target_meshes(scene, red, gray_other)
    config = small_config(augmentation=AugmentConfig(augment=False))
    model = build_field(config.network, scene.vertices, seed=0)
    terms = embed_terms(model, scene, config, torch.Generator().manual_seed(0))

    # the oracle: render each target from the views this iteration drew, encode, average the views
    def expected(target, views, gray):
        cameras = look_at_cameras(views.azimuth, views.elevation)
        images = shading.render(target.vertices, target.faces, cameras, SIZE,
                                None if gray else target.colors).image.permute(0, 3, 1, 2)
        with torch.no_grad():
            return scene.encoder.encode_image(images).mean(dim=0)

    assert set(terms.mesh_targets) == {"full", "displ"}  # no local term without augmentations
    for term, views, gray in (("full", terms.views, False), ("displ", terms.displ_views, True)):
        assert terms.mesh_targets[term].shape == (1, 2, scene.encoder.embed_dim)
        for index, target in enumerate((red, gray_other)):
            torch.testing.assert_close(terms.mesh_targets[term][0, index], expected(target, views, gray),
                                       atol=1e-5, rtol=1e-5)
    assert not terms.mesh_targets["full"].requires_grad


def test_a_mesh_target_identical_to_the_source_matches_every_draw():
    """The target sees the same views and the same augmentation draw as the source: a target that
    looks exactly like the untrained source (the same sphere, albedo 0.5) matches every draw."""
    scene = tiny_scene()
    gray_source = _sphere_target(np.full((len(scene.vertices), 3), 0.5))
    scene = _with_target_meshes(scene, gray_source)
    config = small_config(augmentation=AugmentConfig(n_augs=2, local_augs=3, displ_augs=2))
    model = build_field(config.network, scene.vertices, seed=0)
    step = iteration_step(model, scene, config, torch.Generator().manual_seed(1), step=0)
    terms = step.terms
    for term, embeddings in (("full", terms.full), ("local", terms.local), ("displ", terms.displ)):
        matched = draw_matched_similarity(embeddings.detach(), terms.mesh_targets[term])
        assert matched.shape == (len(embeddings), 1)
        torch.testing.assert_close(matched, torch.ones_like(matched), atol=1e-4, rtol=0)
    # and a draw's target is not another draw's: the draws differ, so do their targets
    local = terms.mesh_targets["local"][:, 0]
    assert (1 - torch.nn.functional.cosine_similarity(local[0], local[1], dim=0)) > 1e-4
    assert step.log_fields(("text: a red sphere", "mesh: target"))["sim_targets"].keys() == {
        "text: a red sphere", "mesh: target"}
