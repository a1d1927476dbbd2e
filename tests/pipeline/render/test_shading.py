import math

import pytest
import torch

from tests.common import DEVICES, procedural
from tests.pipeline.render.reference_shading import reference_shade
from tests.pipeline.render.test_rasterizer import pyramid, quad
from text2mesh.errors import ConfigError, MeshError
from text2mesh.pipeline.render.cameras import look_at_cameras
from text2mesh.pipeline.render.lights import LightRig, studio_rig
from text2mesh.pipeline.render.pbr import linear_to_srgb, radiance, srgb_to_linear
from text2mesh.pipeline.render.rasterizer import rasterize
from text2mesh.pipeline.render.shading import GRAY, Material, Render, render, shade

SH0, SH1 = 0.5 / math.sqrt(math.pi), math.sqrt(3) / (2 * math.sqrt(math.pi))


def sphere(device="cpu", dtype=torch.float32, **kwargs):
    vertices, faces = procedural.uv_sphere(**kwargs)
    return torch.tensor(vertices, dtype=dtype, device=device), torch.tensor(faces, device=device)


@pytest.mark.parametrize("device", DEVICES)
def test_smoke_layout(device):
    vertices, faces = sphere(device)
    cameras = look_at_cameras([0.0, 1.0, 2.0], [0.2, 0.2, 0.2], device=device)
    out = render(vertices, faces, cameras, 32)
    assert isinstance(out, Render)
    assert out.image.shape == (3, 32, 32, 3) and out.image.dtype == torch.float32
    assert out.mask.shape == out.face_ids.shape == out.depth.shape == (3, 32, 32)
    assert out.image.min() >= 0 and out.image.max() <= 1
    assert (out.image[~out.mask] == 1).all()  # white background by default


def test_gray_facing_plane_has_the_spherical_harmonic_value():
    # The quad faces the azimuth-0 camera: its view-space normal is (0, 0, 1).
    vertices, faces = quad(torch.float32)
    cameras = look_at_cameras(0.0, 0.0)
    out = render(vertices, faces, cameras, 16, background=(0.0, 0.0, 0.0))
    expected = GRAY * (SH0 + SH1)
    torch.testing.assert_close(out.image[out.mask], torch.full((int(out.mask.sum()), 3), expected))
    assert (out.image[~out.mask] == 0).all()
    # Seen from 45 degrees above, it is (0, -sin 45, cos 45): nx + ny + nz = 0.
    out = render(vertices, faces, look_at_cameras(0.0, math.pi / 4), 16)
    expected = GRAY * SH0
    torch.testing.assert_close(out.image[out.mask], torch.full((int(out.mask.sum()), 3), expected))


def test_colours_are_albedo_times_light_and_clamped():
    vertices, faces = quad(torch.float32)
    cameras = look_at_cameras(0.0, 0.0)
    colors = torch.tensor([[1.0, 0.2, 0.0]]).expand(4, 3)
    out = render(vertices, faces, cameras, 16, colors=colors)
    light = SH0 + SH1
    torch.testing.assert_close(out.image[out.mask][0], torch.tensor([light, 0.2 * light, 0.0]))
    # From (azimuth 0.6, elevation -0.6) the normal is (0.56, 0.46, 0.68): the light exceeds 1.
    bright = render(vertices, faces, look_at_cameras(0.6, -0.6), 16, colors=torch.ones(4, 3))
    assert (bright.image[bright.mask] == 1.0).all()


def test_two_sided_lighting_and_normals_follow_the_geometry():
    vertices, faces = quad(torch.float32)
    cameras = look_at_cameras(0.0, 0.0)
    front = render(vertices, faces, cameras, 16)
    back = render(vertices, faces[:, [0, 2, 1]], cameras, 16)
    torch.testing.assert_close(front.image, back.image)
    # Tilting the quad (a displacement) changes its shading.
    tilted = vertices.clone()
    tilted[:2, 0] += 0.2
    assert not torch.allclose(render(tilted, faces, cameras, 16).image[front.mask], front.image[front.mask])


def test_smooth_normals_approach_the_true_sphere_normals():
    vertices, faces = sphere(rings=12, segments=24)
    cameras = look_at_cameras(0.3, 0.2)
    flat = render(vertices, faces, cameras, 64, background=(0.0, 0.0, 0.0))
    smooth = render(vertices, faces, cameras, 64, background=(0.0, 0.0, 0.0), smooth_normals=True)
    assert torch.equal(flat.mask, smooth.mask)
    # Light the exact sphere normal at each hit point, in view space.
    rays = cameras.pixel_rays(64)
    points = rays * flat.depth[..., None]  # view-space hit points
    centre = cameras.world_to_view_points(torch.zeros(1, 3))[:, None]  # sphere centre in view space
    normals = torch.nn.functional.normalize(points - centre, dim=-1)
    exact = (GRAY * (SH0 + SH1 * normals.sum(-1))).clamp(0, 1)[flat.mask]
    flat_error = (flat.image[..., 0][flat.mask] - exact).abs().mean()
    smooth_error = (smooth.image[..., 0][flat.mask] - exact).abs().mean()
    assert smooth_error < 0.5 * flat_error


def test_shade_accepts_batched_colours_and_vertices():
    vertices, faces = sphere(rings=8, segments=12)
    cameras = look_at_cameras([0.0, 1.0], [0.0, 0.0])
    colors = torch.stack([torch.zeros(len(vertices), 3), torch.ones(len(vertices), 3)])
    out = shade(rasterize(vertices, faces, cameras, 16), vertices, faces, cameras, colors)
    assert (out.image[0][out.mask[0]] == 0).all() and (out.image[1][out.mask[1]] > 0).any()
    batched = torch.stack([vertices, vertices])
    again = render(batched, faces, cameras, 16, colors=colors)
    torch.testing.assert_close(again.image, out.image)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("build", [quad, pyramid])
def test_gradcheck_colours_and_vertices(device, build):
    vertices, faces = build()
    vertices, faces = vertices.to(device).requires_grad_(), faces.to(device)
    generator = torch.Generator().manual_seed(0)
    colors = (0.2 + 0.6 * torch.rand(len(vertices), 3, generator=generator, dtype=torch.float64)).to(device)
    colors.requires_grad_()
    cameras = look_at_cameras([0.0, 0.3], [0.05, -0.2], device=device)
    # Away from saturation: the clamp is inactive at every foreground pixel.
    image = render(vertices, faces, cameras, 12, colors=colors).image
    assert 0 < image.min() and image[render(vertices, faces, cameras, 12).mask].max() < 1

    mask = render(vertices, faces, cameras, 12).mask  # fixed: visibility has no gradient

    def shaded(v, c):
        return render(v, faces, cameras, 12, colors=c, background=(0.1, 0.2, 0.3)).image[mask]

    def shaded_smooth(v):
        return render(v, faces, cameras, 12, smooth_normals=True).image[mask]

    assert torch.autograd.gradcheck(shaded, (vertices, colors), eps=1e-6, atol=1e-5)
    assert torch.autograd.gradcheck(shaded_smooth, (vertices,), eps=1e-6, atol=1e-5)


@pytest.mark.parametrize("smooth", [False, True])
def test_finite_difference_of_a_vertex_displacement(smooth):
    vertices, faces = sphere(dtype=torch.float64, rings=10, segments=16)
    cameras = look_at_cameras([0.0, 0.4], [0.0, 0.2])
    # A vertex on the equator facing the cameras, far from the silhouettes.
    index = int(torch.argmax(vertices[:, 0] - vertices[:, 1].abs() - vertices[:, 2].abs()))
    normal = vertices[index] / vertices[index].norm()
    weights = torch.rand(2, 96, 96, 3, generator=torch.Generator().manual_seed(1), dtype=torch.float64)

    def loss(amount):
        moved = vertices.clone()
        moved[index] = moved[index] + amount * normal
        return (render(moved, faces, cameras, 96, smooth_normals=smooth).image * weights).sum()

    amount = torch.zeros((), dtype=torch.float64, requires_grad=True)
    (analytic,) = torch.autograd.grad(loss(amount), amount)
    step = 1e-3
    numeric = (loss(torch.tensor(step)) - loss(torch.tensor(-step))) / (2 * step)
    assert analytic.abs() > 1e-3
    assert torch.sign(analytic) == torch.sign(numeric)
    assert abs(analytic.item() - numeric.item()) < 0.1 * abs(numeric.item())


def test_invalid_inputs_raise():
    vertices, faces = quad(torch.float32)
    cameras = look_at_cameras(0.0, 0.0)
    fragments = rasterize(vertices, faces, cameras, 8)
    with pytest.raises(MeshError):
        shade(fragments, vertices, faces, cameras, colors=torch.ones(3, 3))
    with pytest.raises(MeshError):
        shade(fragments, vertices, faces, cameras, colors=torch.ones(4, 3, dtype=torch.int64))
    for background in ((1.0, 1.0), (0.0, 2.0, 0.0), "white", (float("nan"), 0, 0)):
        with pytest.raises(ConfigError):
            render(vertices, faces, cameras, 8, background=background)
    with pytest.raises(ConfigError):
        shade(fragments, vertices, faces, look_at_cameras([0.0, 1.0], [0.0, 0.0]))


def test_shading_other_vertices_than_rasterized_recomputes_the_corners():
    vertices, faces = sphere(rings=8, segments=12)
    cameras = look_at_cameras([0.0, 1.0], [0.3, -0.3])
    fragments = rasterize(vertices, faces, cameras, 24)
    same = shade(fragments, vertices, faces, cameras)
    copy = shade(fragments, vertices.clone(), faces, cameras)
    torch.testing.assert_close(same.image, copy.image)
    moved = shade(fragments, vertices * 1.05, faces, cameras)  # a uniform scale keeps the flat normals
    torch.testing.assert_close(moved.image, same.image)
    tilted = vertices.clone()
    tilted[:, 0] *= 1.5
    assert not torch.allclose(shade(fragments, tilted, faces, cameras).image, same.image)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("smooth", [False, True])
def test_without_a_material_the_shading_is_bit_for_bit_the_reference_recipe(dtype, smooth):
    vertices, faces = sphere(dtype=dtype, rings=10, segments=16)
    generator = torch.Generator().manual_seed(3)
    vertices = vertices + 0.02 * torch.randn(vertices.shape, generator=generator, dtype=dtype)
    cameras = look_at_cameras([0.0, 1.0, 2.5], [0.3, -0.2, 0.9])
    colours = torch.rand(len(vertices), 3, generator=generator, dtype=dtype)
    for colors in (None, colours, torch.stack([colours, colours.flip(0), colours * 0.5])):
        expected = reference_shade(rasterize(vertices, faces, cameras, 40), vertices, faces, cameras, colors,
                                   (0.1, 0.2, 0.3), smooth_normals=smooth)
        for lights in (None, studio_rig()):  # a rig without a material is checked, then unused
            out = render(vertices, faces, cameras, 40, colors=colors, background=(0.1, 0.2, 0.3),
                         smooth_normals=smooth, material=None, lights=lights)
            assert torch.equal(out.image, expected)
        # A second shading of one render (the colour, then the gray pass) reuses the cached light.
        fragments = rasterize(vertices, faces, cameras, 40)
        first = shade(fragments, vertices, faces, cameras, colors, smooth_normals=smooth)
        gray = shade(fragments, vertices, faces, cameras, None, smooth_normals=smooth)
        assert torch.equal(first.image, reference_shade(fragments, vertices, faces, cameras, colors,
                                                        smooth_normals=smooth))
        assert torch.equal(gray.image, reference_shade(fragments, vertices, faces, cameras, None,
                                                       smooth_normals=smooth))


def uniform_material(count, roughness, metallic, dtype=torch.float32):
    return Material(torch.full((count,), roughness, dtype=dtype), torch.full((count,), metallic, dtype=dtype))


@pytest.mark.parametrize("device", DEVICES)
def test_material_smoke_layout(device):
    vertices, faces = sphere(device)
    cameras = look_at_cameras([0.0, 1.0, 2.0], [0.2, 0.2, 0.2], device=device)
    material = uniform_material(len(vertices), 0.4, 0.5)
    material = Material(material.roughness.to(device), material.metallic.to(device))
    out = render(vertices, faces, cameras, 32, colors=torch.full((len(vertices), 3), 0.6, device=device),
                 material=material, lights=studio_rig().to(device))
    assert out.image.shape == (3, 32, 32, 3) and out.image.dtype == torch.float32
    assert out.image.min() >= 0 and out.image.max() <= 1
    assert (out.image[~out.mask] == 1).all()
    assert out.image[out.mask].std() > 0.02  # lit, not flat


def test_material_shading_of_a_facing_plane_is_the_brdf_of_the_studio_rig():
    # The quad faces the azimuth-0 camera: view-space normal (0, 0, 1); each pixel's view direction
    # points from its point on the quad back to the camera at the origin.
    vertices, faces = quad(torch.float64)
    cameras = look_at_cameras(0.0, 0.0)
    base = torch.tensor([0.8, 0.5, 0.2], dtype=torch.float64)
    material = uniform_material(4, 0.3, 0.6, torch.float64)
    out = render(vertices, faces, cameras, 16, colors=base.expand(4, 3), material=material,
                 background=(0.0, 0.0, 0.0))
    rays = cameras.pixel_rays(16).double()[out.mask]
    points = rays * out.depth[out.mask][:, None]
    normal = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).expand_as(points)
    linear = radiance(srgb_to_linear(base).expand_as(points), torch.full((len(points),), 0.3, dtype=torch.float64),
                      torch.full((len(points),), 0.6, dtype=torch.float64), normal, -points, studio_rig())
    torch.testing.assert_close(out.image[out.mask], linear_to_srgb(linear.clamp(0, 1)))
    assert (out.image[~out.mask] == 0).all()
    # Back faces are turned to the camera as in the diffuse shading.
    back = render(vertices, faces[:, [0, 2, 1]], cameras, 16, colors=base.expand(4, 3), material=material,
                  background=(0.0, 0.0, 0.0))
    torch.testing.assert_close(back.image, out.image)


def test_material_gray_mesh_uses_the_gray_base_and_shares_the_render_geometry():
    vertices, faces = sphere(rings=10, segments=16)
    cameras = look_at_cameras([0.0, 1.5], [0.2, -0.3])
    material = uniform_material(len(vertices), 0.5, 0.2)
    fragments = rasterize(vertices, faces, cameras, 32)
    coloured = shade(fragments, vertices, faces, cameras, torch.full((len(vertices), 3), 0.3), material=material)
    gray = shade(fragments, vertices, faces, cameras, None, material=material)
    explicit = render(vertices, faces, cameras, 32, colors=torch.full((len(vertices), 3), GRAY), material=material)
    torch.testing.assert_close(gray.image, explicit.image)
    darker = coloured.image[coloured.mask] - gray.image[gray.mask]  # a darker base is darker, but highlights
    assert (darker <= 0).all() and darker.mean() < -0.05  # saturate alike
    # The same pixels as rasterizing again, and as a diffuse render (shading never moves the mask).
    again = render(vertices, faces, cameras, 32, colors=torch.full((len(vertices), 3), 0.3), material=material)
    torch.testing.assert_close(coloured.image, again.image)
    assert torch.equal(gray.mask, render(vertices, faces, cameras, 32).mask)


def test_material_per_vertex_and_batched_values_interpolate_like_colours():
    vertices, faces = sphere(rings=8, segments=12)
    cameras = look_at_cameras([0.0, 1.0], [0.0, 0.0])
    generator = torch.Generator().manual_seed(2)
    roughness, metallic = torch.rand(2, len(vertices), generator=generator)
    colors = torch.rand(len(vertices), 3, generator=generator)
    single = render(vertices, faces, cameras, 24, colors=colors, material=Material(roughness, metallic))
    batched = render(torch.stack([vertices, vertices]), faces, cameras, 24, colors=torch.stack([colors, colors]),
                     material=Material(torch.stack([roughness, roughness]), metallic))
    torch.testing.assert_close(batched.image, single.image)
    # A dimmer rig darkens the image; rough metal spreads its highlights (a lower peak, once dim
    # enough that the smooth one does not saturate).
    dim = LightRig(studio_rig().directions, studio_rig().colors * 0.5, studio_rig().ambient)
    assert render(vertices, faces, cameras, 24, colors=colors, material=Material(roughness, metallic),
                  lights=dim).image[single.mask].mean() < single.image[single.mask].mean()
    faint = LightRig(dim.directions, dim.colors * 0.002, dim.ambient * 0)
    peak = [render(vertices, faces, cameras, 64, smooth_normals=True, material=uniform_material(len(vertices), r, 1.0),
                   colors=torch.full((len(vertices), 3), 0.7), lights=faint, background=(0.0, 0.0, 0.0)).image.amax()
            for r in (0.15, 0.8)]
    assert 1 > peak[0] > 10 * peak[1]  # measured 0.237 and 0.0077


@pytest.mark.parametrize("smooth", [False, True])
def test_finite_differences_of_a_material_render(smooth):
    vertices, faces = sphere(dtype=torch.float64, rings=10, segments=16)
    cameras = look_at_cameras([0.0, 0.4], [0.0, 0.2])
    index = int(torch.argmax(vertices[:, 0] - vertices[:, 1].abs() - vertices[:, 2].abs()))
    normal = vertices[index] / vertices[index].norm()
    weights = torch.rand(2, 64, 64, 3, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    colors = torch.tensor([0.7, 0.4, 0.3], dtype=torch.float64).expand(len(vertices), 3)

    def loss(amount, roughness, metallic):
        moved = vertices.clone()
        moved[index] = moved[index] + amount * normal
        material = Material(roughness.expand(len(vertices)), metallic.expand(len(vertices)))
        return (render(moved, faces, cameras, 64, colors=colors, smooth_normals=smooth, material=material).image
                * weights).sum()

    point = [torch.tensor(value, dtype=torch.float64, requires_grad=True) for value in (0.0, 0.45, 0.3)]
    analytic = torch.autograd.grad(loss(*point), point)
    for which, step in ((0, 1e-3), (1, 1e-4), (2, 1e-4)):
        up = [p.detach().clone() for p in point]
        down = [p.detach().clone() for p in point]
        up[which] += step
        down[which] -= step
        numeric = (loss(*up) - loss(*down)) / (2 * step)
        assert abs(analytic[which].item()) > 1e-2
        assert abs(analytic[which].item() - numeric.item()) < 0.05 * abs(numeric.item()), which


def test_gradcheck_material_render_on_a_pyramid():
    vertices, faces = pyramid()
    vertices = vertices.requires_grad_()
    generator = torch.Generator().manual_seed(4)
    colors = (0.2 + 0.5 * torch.rand(len(vertices), 3, generator=generator, dtype=torch.float64)).requires_grad_()
    roughness = (0.3 + 0.4 * torch.rand(len(vertices), generator=generator, dtype=torch.float64)).requires_grad_()
    metallic = (0.2 + 0.5 * torch.rand(len(vertices), generator=generator, dtype=torch.float64)).requires_grad_()
    cameras = look_at_cameras([0.0, 0.3], [0.05, -0.2])
    mask = render(vertices, faces, cameras, 10).mask
    # Four random projections of the image: a backward per output would dominate the check's time.
    projection = torch.rand(int(mask.sum()) * 3, 4, generator=generator, dtype=torch.float64)

    def shaded(v, c, r, m):
        image = render(v, faces, cameras, 10, colors=c, smooth_normals=True, material=Material(r, m)).image[mask]
        assert 0 < image.min() and image.max() < 1  # away from the clamp
        return image.reshape(-1) @ projection

    assert torch.autograd.gradcheck(shaded, (vertices, colors, roughness, metallic), eps=1e-6, atol=1e-5)


def test_invalid_materials_and_lights_raise():
    vertices, faces = quad(torch.float32)
    cameras = look_at_cameras(0.0, 0.0)
    good = uniform_material(4, 0.5, 0.0)
    bad_materials = [
        Material(torch.full((3,), 0.5), good.metallic),  # one value short
        Material(good.roughness, torch.full((2, 4), 0.5)),  # batched for 2 views, 1 camera
        Material(good.roughness, torch.zeros(4, dtype=torch.int64)),  # not floating point
        Material(torch.full((4,), 1.5), good.metallic),  # out of [0, 1]
        Material(good.roughness, torch.tensor([0.0, float("nan"), 0.0, 0.0])),
        Material(good.roughness, [0.0] * 4),  # not a tensor
    ]
    for material in bad_materials:
        with pytest.raises(MeshError):
            render(vertices, faces, cameras, 8, material=material)
    with pytest.raises(ConfigError):
        render(vertices, faces, cameras, 8, material=(0.5, 0.0))
    rig = studio_rig()
    bad_rigs = [
        "studio",
        LightRig(rig.directions[:, :2], rig.colors, rig.ambient),
        LightRig(rig.directions, rig.colors[:2], rig.ambient),
        LightRig(rig.directions, -rig.colors, rig.ambient),
        LightRig(rig.directions, rig.colors, torch.tensor([0.1, float("inf"), 0.1])),
        LightRig(torch.zeros(3, 3), rig.colors, rig.ambient),
    ]
    for lights in bad_rigs:
        with pytest.raises(ConfigError):
            render(vertices, faces, cameras, 8, material=good, lights=lights)
        with pytest.raises(ConfigError):  # checked even where a material does not use it
            render(vertices, faces, cameras, 8, lights=lights)
