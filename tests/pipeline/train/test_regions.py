"""Regions in training: selection into the scene, framing, the masked gradient and the per-region branches."""

import dataclasses

import numpy as np
import pytest
import torch
from PIL import Image

from tests.common import make_tiny_encoder, procedural
from text2mesh.errors import ConfigError, MeshError
from text2mesh.io import load_mesh, subdivide_midpoint
from text2mesh.pipeline.field.build import build_field
from text2mesh.pipeline.field.network import FieldOutput
from text2mesh.pipeline.outputs.score import RING_VIEWS, region_scores
from text2mesh.pipeline.render.cameras import look_at_cameras
from text2mesh.pipeline.render.shading import render
from text2mesh.pipeline.render.views import turntable_views
from text2mesh.pipeline.settings.stylize import FieldConfig, StylizeConfig, ViewConfig
from text2mesh.pipeline.train.losses import stylize_loss
from text2mesh.pipeline.train.prepare import Scene
from text2mesh.pipeline.train.regions import driven_style, faces_digest, framed, prepare_regions, select_regions
from text2mesh.pipeline.train.step import embed_terms, iteration_step, stylized_geometry
from text2mesh.pipeline.train.targets import embed_targets

SIZE = 32
REGIONS = (("left", "a red sphere"), ("right", "a blue sphere"))


@pytest.fixture(scope="module")
def encoder():
    return make_tiny_encoder()


@pytest.fixture
def bands(tmp_path):
    vertices, faces, labels, names = procedural.banded_sphere(2)
    path = tmp_path / "bands.obj"
    path.write_text(procedural.parts_obj(vertices, faces, labels, names))
    return path, np.sort(labels)  # the file lists the faces group by group: its polygons' labels


def _config(path, prompt="a green sphere", regions=REGIONS, **fields) -> StylizeConfig:
    return StylizeConfig(mesh=str(path), prompt=prompt, regions=regions, network=FieldConfig(width=32, n_frequencies=16),
                         views=ViewConfig(n_views=2, anchor=(90.0, 15.0)), **fields)


def _scene(path, config, encoder, mesh=None) -> Scene:
    mesh = mesh or load_mesh(path, frame="sphere")
    targets = embed_targets(encoder, config, ())
    setup = prepare_regions(mesh, select_regions(mesh, config), config, encoder, torch.device("cpu"))
    return Scene(mesh=mesh, vertices=torch.as_tensor(mesh.vertices), normals=torch.as_tensor(mesh.normals),
                 faces=torch.as_tensor(mesh.faces), encoder=encoder, targets=targets.embeddings, anchor=(90.0, 15.0),
                 render_size=SIZE, regions=setup.regions, rest=setup.rest, heads=setup.heads)


def test_regions_are_the_groups_framed_on_their_bounding_spheres(bands, encoder):
    path, labels = bands
    scene = _scene(path, _config(path), encoder)
    left, right = scene.regions
    assert left.faces.tolist() == (labels[scene.mesh.face_map] == 0).tolist()
    assert (right.faces == (labels[scene.mesh.face_map] == 2)).all()
    corners = scene.vertices[torch.as_tensor(np.unique(scene.mesh.faces[left.faces]))]
    moved = framed(corners, left)
    torch.testing.assert_close(moved.mean(0), torch.zeros(3), atol=1e-5, rtol=0)
    assert moved.norm(dim=1).max().item() == pytest.approx(1.0, abs=1e-5)
    assert left.center[0] < -0.3 and right.center[0] > 0.3  # a cap's sphere about its centroid is as wide as the mesh's
    # the driven vertices are the corners of the region's faces; the rest's those of the middle band
    middle = np.unique(scene.mesh.faces[labels[scene.mesh.face_map] == 1])
    assert set(torch.nonzero(scene.rest)[:, 0].tolist()) == set(middle.tolist())
    assert set(torch.nonzero(left.driven)[:, 0].tolist()) == set(np.unique(scene.mesh.faces[left.faces]).tolist())
    # a border vertex (in the left band and the middle) takes the branch of its faces' region
    border = np.intersect1d(np.unique(scene.mesh.faces[left.faces]), middle)
    assert len(border) and (scene.heads[border] == 1).all()  # the middle band is the rest, branch 0; left 1


def test_subdivision_keeps_the_regions_and_welded_copies_share_a_branch(tmp_path, encoder):
    vertices, faces, labels, names = procedural.banded_sphere(1)
    # split every vertex into one copy per face: a soup, welded for shading
    soup = vertices[faces].reshape(-1, 3)
    path = tmp_path / "soup.obj"
    path.write_text(procedural.parts_obj(soup, np.arange(len(soup)).reshape(-1, 3), labels, names))
    mesh = subdivide_midpoint(load_mesh(path, frame="sphere"), 1)
    scene = _scene(path, _config(path), encoder, mesh)
    weld = torch.as_tensor(mesh.shading_groups())
    assert (scene.heads == scene.heads[weld]).all() and (scene.rest == scene.rest[weld]).all()
    assert int(scene.regions[0].faces.sum()) == 4 * int((np.asarray(labels) == 0).sum())


def test_driven_style_stops_the_gradient_of_every_other_vertex():
    colors = torch.rand(6, 3, requires_grad=True)
    displacement = torch.rand(6, requires_grad=True)
    driven = torch.tensor([True, False, True, False, False, True])
    style = driven_style(FieldOutput(colors, displacement), driven)
    torch.testing.assert_close(style.colors, colors)  # the values are the field's
    (style.colors.sum() + (2 * style.displacement).sum()).backward()
    assert colors.grad[:, 0].tolist() == driven.float().tolist()
    assert displacement.grad.tolist() == (2 * driven.float()).tolist()


def test_a_region_term_trains_only_its_branch_and_its_vertices(bands, encoder):
    path, _ = bands
    config = _config(path)
    scene = _scene(path, config, encoder)
    model = build_field(config.network, scene.vertices, seed=0, branches=3, heads=scene.heads)
    with torch.no_grad():  # move the zero-initialised outputs, as a few steps would
        for branch in [model.color_branch, *model.region_color_branches]:
            branch[-1].weight.normal_(0, 0.05)
    terms = embed_terms(model, scene, config, torch.Generator().manual_seed(0), region=scene.regions[1])
    (-(terms.full.sum() + terms.local.sum())).backward()
    touched = [any(p.grad is not None and p.grad.abs().sum() > 0 for p in branch.parameters())
               for branch in [model.color_branch, *model.region_color_branches]]
    assert touched == [False, False, True]  # the right region is branch 2
    assert model.shared[0].weight.grad.abs().sum() > 0  # the trunk learns from every term


def test_without_heads_the_first_branch_serves_every_region(bands, encoder):
    path, _ = bands
    config = _config(path, region_heads=False)
    scene = _scene(path, config, encoder)
    assert scene.heads is None
    with_heads = build_field(config.network, scene.vertices, seed=0, branches=3, heads=torch.zeros(len(scene.vertices), dtype=torch.int64))
    alone = build_field(config.network, scene.vertices, seed=0)
    # the extra branches are drawn after the others: a run without regions starts as before
    shared = {k: v for k, v in with_heads.state_dict().items() if not k.startswith(("region_", "vertex_heads"))}
    assert shared.keys() == alone.state_dict().keys()
    assert all(torch.equal(shared[k], alone.state_dict()[k]) for k in shared)


def test_one_step_sums_the_global_and_region_losses(bands, encoder):
    path, _ = bands
    config = _config(path)
    scene = _scene(path, config, encoder)
    model = build_field(config.network, scene.vertices, seed=0, branches=3, heads=scene.heads)
    step = iteration_step(model, scene, config, torch.Generator().manual_seed(0))
    fields = step.log_fields(("text: a green sphere",))
    assert set(fields["sim_regions"]) == {"left", "right"}
    assert len(fields["sim_targets"]) == 1
    parts = [step.regions["left"].full, step.regions["right"].full]
    assert step.similarities.full != pytest.approx(sum(parts) / 2)  # the global term is in the mean too
    assert any(p.grad is not None for p in model.parameters())


def test_regions_without_a_global_prompt_train_no_rest(bands, encoder):
    path, _ = bands
    config = _config(path, prompt=None)
    scene = _scene(path, config, encoder)
    assert scene.rest is None and not scene.has_global_target
    model = build_field(config.network, scene.vertices, seed=0, branches=3, heads=scene.heads)
    step = iteration_step(model, scene, config, torch.Generator().manual_seed(0))
    assert step.log_fields()["sim_regions"].keys() == {"left", "right"}
    assert step.similarities.per_target == ()


@pytest.mark.parametrize("regions, prompt, message", [
    ((("left", "a red sphere"), ("middle", "a green sphere"), ("right", "a blue sphere")), "a sphere",
     "the regions cover every face, so PROMPT"),
    ((("seat", "a red sphere"),), None, "--region seat: "),
])
def test_bad_regions_are_refused(bands, regions, prompt, message):
    path, _ = bands
    with pytest.raises((ConfigError, MeshError), match=message):
        select_regions(load_mesh(path, frame="sphere"), _config(path, prompt=prompt, regions=regions))


def test_region_score_is_the_cosine_of_its_framed_ring(bands, encoder):
    path, _ = bands
    scene = _scene(path, _config(path), encoder)
    colors = torch.rand(len(scene.vertices), 3, generator=torch.Generator().manual_seed(1))
    scores = region_scores(scene.vertices, scene.faces, colors, encoder, scene.regions, image_size=SIZE)
    for region in scene.regions:  # the oracle: render the ring by hand, average, compare
        views = turntable_views(region.anchor, RING_VIEWS)
        cameras = look_at_cameras(views.azimuth, views.elevation, 2.0)
        moved = (scene.vertices - region.center) / region.radius
        images = render(moved, scene.faces, cameras, SIZE, colors).image.permute(0, 3, 1, 2)
        with torch.no_grad():
            image = torch.nn.functional.normalize(encoder.encode_image(images).float().mean(0), dim=-1)
            text = torch.nn.functional.normalize(encoder.encode_text([region.prompt]).float()[0], dim=-1)
        assert scores[region.name] == pytest.approx(float(image @ text), abs=1e-5)
    unframed = region_scores(scene.vertices, scene.faces, colors, encoder,
                             [dataclasses.replace(r, center=torch.zeros(3), radius=1.0) for r in scene.regions],
                             image_size=SIZE)
    assert unframed != pytest.approx(scores, abs=1e-4)  # the framing is what is scored


def test_a_field_of_region_branches_styles_its_own_vertices_only(bands, encoder):
    path, _ = bands
    config = _config(path)
    scene = _scene(path, config, encoder)
    model = build_field(config.network, scene.vertices, seed=0, branches=3, heads=scene.heads)
    with torch.no_grad():
        for branch in [model.color_branch, *model.region_color_branches]:
            branch[-1].weight.normal_(0, 0.5)
    own = model(scene.vertices)  # the field's saved branch of each vertex
    explicit = model(scene.vertices, heads=scene.heads)
    torch.testing.assert_close(own.colors, explicit.colors)
    first = model(scene.vertices, heads=torch.zeros_like(scene.heads))
    differs = (own.colors - first.colors).abs().sum(1) > 0
    assert differs.tolist() == (scene.heads > 0).tolist()  # exactly the region vertices use other branches
    with pytest.raises(ConfigError, match="one branch per region of its mesh's"):
        model(scene.vertices[:10])



def test_a_region_s_three_terms_compare_with_its_own_prompt_beside_a_geometry_prompt_and_an_image(
        bands, encoder, tmp_path):
    # --geometry-prompt and --image are PROMPT's (the rest's): a region's local and displacement
    # terms (8 of its 9 draws) still compare with the region's prompt, and only with it
    path, _ = bands
    image = tmp_path / "target.png"
    Image.new("RGB", (16, 16), (200, 40, 40)).save(image)
    config = _config(path, geometry_prompt="a bumpy sphere", image=str(image))
    mesh = load_mesh(path, frame="sphere")
    setup = prepare_regions(mesh, select_regions(mesh, config), config, encoder, torch.device("cpu"))
    for region, (_, prompt) in zip(setup.regions, REGIONS):
        assert region.geometry_targets is None  # the terms use ``targets``: the prompt alone
        torch.testing.assert_close(region.targets, encoder.encode_text([prompt]).float())
    # the rest keeps the geometry prompt and the image as its crop terms' targets
    assert embed_targets(encoder, config, ()).geometry.shape[0] == 2


def test_in_a_run_of_regions_alone_the_geometry_prompt_joins_each_region_s_crop_terms(bands, encoder):
    path, _ = bands
    config = _config(path, prompt=None, geometry_prompt="a bumpy sphere")
    mesh = load_mesh(path, frame="sphere")
    setup = prepare_regions(mesh, select_regions(mesh, config), config, encoder, torch.device("cpu"))
    geometry = encoder.encode_text(["a bumpy sphere"]).float()
    for region, (_, prompt) in zip(setup.regions, REGIONS):
        torch.testing.assert_close(region.geometry_targets,
                                   torch.cat([encoder.encode_text([prompt]).float(), geometry]))


def test_recorded_region_anchors_are_used_instead_of_a_search(bands, encoder, monkeypatch):
    from text2mesh.pipeline.train import regions as regions_module

    path, _ = bands
    config = _config(path)
    mesh = load_mesh(path, frame="sphere")
    searched = prepare_regions(mesh, select_regions(mesh, config), config, encoder, torch.device("cpu"))
    monkeypatch.setattr(regions_module, "search_anchor", lambda *a, **k: pytest.fail("searched again"))
    kept = prepare_regions(mesh, select_regions(mesh, config), config, encoder, torch.device("cpu"),
                           anchors=[(10.0, 20.0), (30.0, -5.0)])
    assert [r.anchor for r in kept.regions] == [(10.0, 20.0), (30.0, -5.0)]
    assert all(a.center.tolist() == b.center.tolist() for a, b in zip(searched.regions, kept.regions))


def test_a_vertex_index_file_selects_in_the_mesh_as_read_then_in_its_subdivision(tmp_path):
    vertices, faces = procedural.icosphere(1)
    path = tmp_path / "plain.obj"
    path.write_text(procedural.parts_obj(vertices, faces, np.zeros(len(faces), int), ["all"]))
    upper = np.flatnonzero(vertices[:, 1] > -0.1)
    listing = tmp_path / "upper.txt"
    listing.write_text("vertices\n" + " ".join(map(str, upper)) + "\n")
    loaded = load_mesh(path, frame="sphere")
    config = _config(path, prompt="a green sphere", regions=((f"@{listing}", "a red sphere"),))
    wanted = np.isin(faces, upper).all(axis=1)
    fine = subdivide_midpoint(loaded, 1)
    owner = select_regions(fine, config, loaded)
    assert int((owner == 0).sum()) == 4 * int(wanted.sum()) > 0
    assert (owner[fine.face_map == np.flatnonzero(wanted)[0]] == 0).all()


def test_one_field_pass_gives_the_gradient_of_one_pass_per_term(bands, encoder):
    """The oracle: each term runs the field itself and back-propagates through it."""
    path, _ = bands
    config = _config(path)
    scene = _scene(path, config, encoder)

    def kicked():
        model = build_field(config.network, scene.vertices, seed=0, branches=3, heads=scene.heads)
        with torch.no_grad():
            generator = torch.Generator().manual_seed(3)
            for branch in [model.color_branch, *model.region_color_branches, model.displacement_branch,
                           *model.region_displacement_branches]:
                branch[-1].weight.copy_(torch.randn(branch[-1].weight.shape, generator=generator) * 0.05)
        return model

    once = kicked()
    iteration_step(once, scene, config, torch.Generator().manual_seed(0))
    each = kicked()
    generator = torch.Generator().manual_seed(0)
    for region in (None, *scene.regions):
        terms = embed_terms(each, scene, config, generator, region=region)
        goal = scene.targets if region is None else region.targets
        geometry = scene.geometry_targets if region is None else region.geometry_targets
        stylize_loss(terms.full, terms.local, terms.displ, goal, geometry).loss.backward()
    for (name, a), b in zip(once.named_parameters(), each.parameters()):
        assert (a.grad is None) == (b.grad is None), name
        if a.grad is not None:
            torch.testing.assert_close(a.grad, b.grad, rtol=1e-4, atol=1e-6, msg=name)
    assert once.shared[0].weight.grad.abs().sum() > 0


def test_region_borders_stay_closed_on_a_mesh_of_split_vertices(tmp_path, encoder):
    vertices, faces, labels, names = procedural.banded_sphere(2)
    soup = vertices[faces].reshape(-1, 3)  # every corner its own vertex, as flat-shaded exports write
    path = tmp_path / "soup.obj"
    path.write_text(procedural.parts_obj(soup, np.arange(len(soup)).reshape(-1, 3), labels, names))
    config = _config(path)
    scene = _scene(path, config, encoder)
    model = build_field(config.network, scene.vertices, seed=0, branches=3, heads=scene.heads)
    with torch.no_grad():
        for branch in [model.displacement_branch, *model.region_displacement_branches]:
            branch[-1].weight.normal_(0, 0.5)
    style, displaced = stylized_geometry(model, scene)
    weld = torch.as_tensor(scene.mesh.shading_groups())
    assert style.displacement.abs().max() > 0.01  # the surface did move
    assert torch.equal(displaced, displaced[weld])  # every copy where its group's first vertex went: no crack


def test_a_region_is_recorded_with_its_faces_digest_anchor_and_framing(bands, encoder):
    path, labels = bands
    scene = _scene(path, _config(path), encoder)
    left = scene.regions[0]
    described = left.describe()
    assert set(described) == {"name", "prompt", "faces", "faces_sha256", "anchor", "center", "radius"}
    assert described["name"] == "left" and described["prompt"] == "a red sphere"
    assert described["faces"] == int(left.faces.sum()) == int((labels[scene.mesh.face_map] == 0).sum())
    assert described["faces_sha256"] == faces_digest(left.faces) != faces_digest(scene.regions[1].faces)
    assert described["anchor"] == list(left.anchor) and described["radius"] == pytest.approx(left.radius)
    assert described["center"] == pytest.approx(left.center.tolist())


def test_a_flat_region_search_says_its_views_still_frame_the_region(bands, encoder, monkeypatch):
    from text2mesh.pipeline.anchor.search import AnchorResult
    from text2mesh.pipeline.train import regions as regions_module

    path, _ = bands
    config = _config(path, regions=REGIONS[:1])
    mesh = load_mesh(path, frame="sphere")
    monkeypatch.setattr(regions_module, "search_anchor", lambda *a, **k: AnchorResult(30.0, 10.0, 0.2, [], 0.001, True))
    with pytest.warns(UserWarning) as caught:
        setup = prepare_regions(mesh, select_regions(mesh, config), config, encoder, torch.device("cpu"))
    assert setup.regions[0].anchor == (30.0, 10.0)
    (message,) = [str(w.message) for w in caught if "nearly flat" in str(w.message)]
    assert message.startswith("--region left: the anchor search's scores are nearly flat")
    assert message.endswith("; its views are drawn around it all the same (its renders still frame the region)")
