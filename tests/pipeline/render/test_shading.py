import math

import pytest
import torch

from tests.common import DEVICES, procedural
from tests.pipeline.render.test_rasterizer import pyramid, quad
from text2mesh.errors import ConfigError, MeshError
from text2mesh.pipeline.render.cameras import look_at_cameras
from text2mesh.pipeline.render.rasterizer import rasterize
from text2mesh.pipeline.render.shading import GRAY, Render, render, shade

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
