import math

import numpy as np
import pytest
import torch

from text2mesh.io import colors as numpy_colors
from text2mesh.pipeline.render.lights import LightRig
from text2mesh.pipeline.render.pbr import (
    DIELECTRIC_F0,
    MIN_ROUGHNESS,
    environment_brdf,
    ggx_distribution,
    linear_to_srgb,
    radiance,
    schlick_fresnel,
    smith_visibility,
    srgb_to_linear,
)

F64 = torch.float64
UP = torch.tensor([[0.0, 0.0, 1.0]], dtype=F64)


def tensor(*values):
    return torch.tensor(values, dtype=F64)


def dark_rig(directions, colors) -> LightRig:
    return LightRig(torch.as_tensor(directions, dtype=F64), torch.as_tensor(colors, dtype=F64), torch.zeros(3, dtype=F64))


def test_fresnel_limits_and_f0_of_dielectrics_and_metals():
    f0 = tensor(0.04, 0.5, 0.9)
    torch.testing.assert_close(schlick_fresnel(f0, tensor(1.0)), f0)
    torch.testing.assert_close(schlick_fresnel(f0, tensor(0.0)), torch.ones(3, dtype=F64))
    torch.testing.assert_close(schlick_fresnel(f0, tensor(0.5)), f0 + (1 - f0) / 32)
    # F0 = mix(0.04, base, metallic), seen as the specular reflection straight back along the normal.
    base = tensor(0.7, 0.3, 0.2)
    rig = dark_rig([[0.0, 0.0, 1.0]], [[1.0, 1.0, 1.0]])
    for metallic, expected_f0 in ((0.0, torch.full((3,), DIELECTRIC_F0, dtype=F64)), (1.0, base)):
        # Base 0 and base b differ by the diffuse lobe only when metallic is 0; at metallic 1 there is none.
        lit = radiance(base[None], tensor(0.5), tensor(metallic), UP, UP, rig)[0]
        alpha = tensor(0.25)
        lobe = ggx_distribution(tensor(1.0), alpha) * smith_visibility(tensor(1.0), tensor(1.0), alpha)
        torch.testing.assert_close(lit - base * (1 - metallic) * (1 - expected_f0) / math.pi, expected_f0 * lobe)


@pytest.mark.parametrize("roughness", [MIN_ROUGHNESS, 0.1, 0.3, 0.6, 1.0])
def test_ggx_is_normalized_over_the_hemisphere(roughness):
    # integral of D(h) (n.h) d omega = 2 pi int_0^{pi/2} D(cos t) cos t sin t dt; tan t = alpha tan u
    # spreads the points like the peak (the substitution that samples GGX), so 4000 midpoints suffice.
    alpha = roughness**2
    u = (torch.arange(4000, dtype=F64) + 0.5) * (math.pi / 2 / 4000)
    theta = torch.atan(alpha * torch.tan(u))
    dtheta = alpha / (torch.cos(u) ** 2 + (alpha * torch.sin(u)) ** 2) * (math.pi / 2 / 4000)
    integral = 2 * math.pi * (ggx_distribution(torch.cos(theta), tensor(alpha)) * torch.cos(theta)
                              * torch.sin(theta) * dtheta).sum()
    assert abs(integral.item() - 1) < 1e-4


def hemisphere_rig(view: torch.Tensor, roughness: float, rings: int = 1200, segments: int = 48) -> LightRig:
    """Lights whose irradiances are quadrature weights of the hemisphere of incoming directions.

    Then ``radiance`` with no ambient is the directional albedo ``int f(l, v) (n.l) d omega_l``. The
    points are placed by half vector (``l = reflect(v, h)``, ``d omega_l = 4 (v.h) d omega_h``), dense
    near the normal (``tan t = s tan u``) so that the specular peak of a smooth surface is resolved.
    """
    s = max(roughness**2, 0.15)
    u = (torch.arange(rings, dtype=F64) + 0.5) * (math.pi / 2 / rings)
    theta = torch.atan(s * torch.tan(u))
    dtheta = s / (torch.cos(u) ** 2 + (s * torch.sin(u)) ** 2) * (math.pi / 2 / rings)
    phi = (torch.arange(segments, dtype=F64) + 0.5) * (2 * math.pi / segments)
    t, p = torch.meshgrid(theta, phi, indexing="ij")
    area = (torch.sin(t) * dtheta[:, None] * (2 * math.pi / segments)).reshape(-1)
    h = torch.stack([torch.sin(t) * torch.cos(p), torch.sin(t) * torch.sin(p), torch.cos(t)], -1).reshape(-1, 3)
    v_dot_h = h @ view
    light = 2 * v_dot_h[:, None] * h - view
    keep = (light[:, 2] > 0) & (v_dot_h > 0)
    weight = 4 * v_dot_h[keep] * area[keep]
    return dark_rig(light[keep], weight[:, None].expand(-1, 3))


def directional_albedo(base: float, metallic: float, roughness: float, view_angle: float) -> float:
    view = tensor(math.sin(view_angle), 0.0, math.cos(view_angle))
    rig = hemisphere_rig(view, roughness)
    value = radiance(torch.full((1, 3), base, dtype=F64), tensor(roughness), tensor(metallic), UP, view[None], rig)
    return value[0, 0].item()


@pytest.mark.parametrize("roughness", [MIN_ROUGHNESS, 0.3, 0.7, 1.0])
def test_white_furnace_energy(roughness):
    # A white metal reflects at most what arrives (the quadrature is good to ~1.3e-3: 1.0013 at the
    # sharpest peak, roughness 0.04, normal incidence); smooth ones nearly all of it (single scattering loses 1 - E at high roughness:
    # measured 0.31 at roughness 1, normal incidence).
    for angle in (0.0, 0.5, 1.0, 1.3, 1.5):
        assert directional_albedo(1.0, 1.0, roughness, angle) <= 1 + 2e-3
    # The white dielectric too, up to 57 degrees; beyond, glTF's (1 - F(v.h)) weighting of the diffuse
    # lobe is known not to conserve energy (see radiance): 1.64 at 86 degrees for a smooth surface.
    for angle in (0.0, 0.5, 1.0):
        assert directional_albedo(1.0, 0.0, roughness, angle) <= 1.02
    assert directional_albedo(1.0, 0.0, roughness, 0.0) >= 0.97


def test_smooth_metal_reflects_nearly_everything_at_normal_incidence():
    assert abs(directional_albedo(1.0, 1.0, MIN_ROUGHNESS, 0.0) - 1) < 2e-3
    assert abs(directional_albedo(1.0, 1.0, 0.1, 0.0) - 1) < 2e-3
    # Roughness 1: alpha = 1, D = 1/pi and V = 0.5 / (NL + NV): the albedo is 1 - ln 2 exactly.
    assert abs(directional_albedo(1.0, 1.0, 1.0, 0.0) - (1 - math.log(2))) < 2e-3


@pytest.mark.parametrize("roughness", [0.1, 0.5, 1.0])
def test_lambert_limit_of_the_diffuse_lobe(roughness):
    # For metallic 0 the specular lobe depends on F0 = 0.04 alone, so base b minus base 0 is the
    # diffuse lobe: b / pi * E * NL * (1 - F), F being Schlick's of v.h with F0 = 0.04.
    generator = torch.Generator().manual_seed(0)
    normal = torch.nn.functional.normalize(torch.randn(64, 3, generator=generator, dtype=F64), dim=1)
    normal[:, 2] = normal[:, 2].abs() + 0.3
    normal = torch.nn.functional.normalize(normal, dim=1)
    view = UP.expand(64, 3)
    light = torch.nn.functional.normalize(tensor(0.3, 0.4, 0.8), dim=0)
    irradiance = tensor(2.0, 1.0, 0.5)
    rig = dark_rig(light[None], irradiance[None])
    base = torch.rand(64, 3, generator=generator, dtype=F64)
    rough, metal = torch.full((64,), roughness, dtype=F64), torch.zeros(64, dtype=F64)
    diffuse = radiance(base, rough, metal, normal, view, rig) - radiance(torch.zeros_like(base), rough, metal, normal,
                                                                         view, rig)
    half = torch.nn.functional.normalize(light + view, dim=1)
    fresnel = DIELECTRIC_F0 + (1 - DIELECTRIC_F0) * (1 - (view * half).sum(1, keepdim=True)) ** 5
    n_dot_l = (normal @ light).clamp(min=0)[:, None]
    torch.testing.assert_close(diffuse, base / math.pi * irradiance * n_dot_l * (1 - fresnel))


def test_visibility_and_distribution_closed_forms():
    # alpha = 1: D = 1/pi everywhere, V = 0.5 / (NL + NV).
    torch.testing.assert_close(ggx_distribution(tensor(0.2, 0.9), tensor(1.0)), torch.full((2,), 1 / math.pi, dtype=F64))
    torch.testing.assert_close(smith_visibility(tensor(0.3), tensor(0.6), tensor(1.0)), tensor(0.5 / 0.9))
    # Peak of D at NH = 1: 1 / (pi alpha^2); V at NL = NV = 1: 1/4 for every alpha.
    torch.testing.assert_close(ggx_distribution(tensor(1.0), tensor(0.09)), tensor(1 / (math.pi * 0.09**2)))
    torch.testing.assert_close(smith_visibility(tensor(1.0), tensor(1.0), tensor(0.3)), tensor(0.25))


def test_environment_brdf_closed_form_values():
    a, b = environment_brdf(tensor(0.0), tensor(1.0))
    t = 2 ** -9.28 + 0.0425
    torch.testing.assert_close((a, b), (tensor(1.04 - 1.04 * t), tensor(-0.04 + 1.04 * t)))
    a, b = environment_brdf(tensor(1.0), tensor(0.3))
    torch.testing.assert_close((a, b), (tensor(0.468 - 1.04 * 0.015), tensor(-0.018 + 1.04 * 0.015)))
    # Smooth and head-on the environment is mirrored with F0 (A ~ 1, B ~ 0); grazing, B grows.
    a, b = environment_brdf(tensor(0.0), tensor(0.05))
    assert b > 0.5 and a + b <= 1


def test_srgb_curves_match_the_numpy_ones_and_have_finite_gradients_at_zero():
    values = torch.linspace(0, 1, 257, dtype=F64)
    np.testing.assert_allclose(srgb_to_linear(values).numpy(), numpy_colors.srgb_to_linear(values.numpy()), atol=1e-12)
    np.testing.assert_allclose(linear_to_srgb(values).numpy(), numpy_colors.linear_to_srgb(values.numpy()), atol=1e-12)
    torch.testing.assert_close(linear_to_srgb(srgb_to_linear(values)), values)
    zero = torch.zeros(2, dtype=F64, requires_grad=True)
    (up,) = torch.autograd.grad(linear_to_srgb(zero).sum(), zero)
    (down,) = torch.autograd.grad(srgb_to_linear(zero).sum(), zero)
    torch.testing.assert_close(up, torch.full((2,), 12.92, dtype=F64))
    torch.testing.assert_close(down, torch.full((2,), 1 / 12.92, dtype=F64))
    # Both branches meet: across the threshold the curve moves by about its slope times the step, no
    # jump (the standard's pieces meet with slopes 3% apart, so only within 5%).
    for threshold, function, slope in ((0.04045, srgb_to_linear, 1 / 12.92), (0.0031308, linear_to_srgb, 12.92)):
        x = torch.tensor([threshold - 1e-6, threshold + 1e-6], dtype=F64)
        assert abs((function(x)[1] - function(x)[0]).item() / 2e-6 - slope) < 0.05 * slope


def random_inputs(count: int, generator: torch.Generator):
    base = 0.1 + 0.8 * torch.rand(count, 3, generator=generator, dtype=F64)
    roughness = 0.2 + 0.7 * torch.rand(count, generator=generator, dtype=F64)
    metallic = 0.1 + 0.8 * torch.rand(count, generator=generator, dtype=F64)
    normal = torch.nn.functional.normalize(torch.randn(count, 3, generator=generator, dtype=F64) * 0.3 + UP, dim=1)
    view = torch.nn.functional.normalize(torch.randn(count, 3, generator=generator, dtype=F64) * 0.3 + UP, dim=1)
    return base, roughness, metallic, normal, view


def test_gradcheck_radiance():
    generator = torch.Generator().manual_seed(3)
    inputs = [x.requires_grad_() for x in random_inputs(6, generator)]
    directions = torch.tensor([[0.5, 0.6, 0.8], [-0.7, 0.1, 0.6]], dtype=F64, requires_grad=True)
    colors = tensor(1.5, 1.2, 1.0).expand(2, 3)
    ambient = tensor(0.1, 0.1, 0.12).requires_grad_()

    def lit(base, roughness, metallic, normal, view, directions, ambient):
        return radiance(base, roughness, metallic, normal, view, LightRig(directions, colors, ambient))

    assert torch.autograd.gradcheck(lit, (*inputs, directions, ambient), eps=1e-6, atol=1e-6)


def test_gradients_stay_finite_at_degenerate_inputs():
    # Zero normal, a light straight behind the viewer's direction, grazing and back-facing cosines,
    # roughness and metallic at their bounds, black and white bases.
    normal = torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]],
                          dtype=F64, requires_grad=True)
    view = UP.expand(5, 3).clone().requires_grad_()
    base = torch.tensor([[0.0] * 3, [1.0] * 3, [0.5] * 3, [0.0] * 3, [1.0] * 3], dtype=F64, requires_grad=True)
    roughness = tensor(0.0, 0.0, 1.0, 0.5, 0.04).requires_grad_()
    metallic = tensor(0.0, 1.0, 0.5, 1.0, 0.0).requires_grad_()
    directions = torch.tensor([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]], dtype=F64, requires_grad=True)
    rig = LightRig(directions, torch.ones(3, 3, dtype=F64), torch.full((3,), 0.1, dtype=F64))
    out = radiance(base, roughness, metallic, normal, view, rig)
    assert torch.isfinite(out).all()
    grads = torch.autograd.grad(out.sum(), (normal, view, base, roughness, metallic, directions))
    assert all(torch.isfinite(g).all() for g in grads)
    # The smoothest shading is the clamped one: roughness 0 shades as MIN_ROUGHNESS.
    again = radiance(base, tensor(MIN_ROUGHNESS, MIN_ROUGHNESS, 1.0, 0.5, 0.04), metallic, normal, view, rig)
    torch.testing.assert_close(out, again)


def test_radiance_broadcasts_channel_last_shapes_in_float32():
    rig = LightRig(torch.tensor([[0.0, 0.0, 1.0]]), torch.ones(1, 3), torch.zeros(3))
    base = torch.full((2, 4, 3), 0.5)
    out = radiance(base, torch.full((2, 4), 0.5), torch.zeros(2, 4), torch.tensor([0.0, 0.0, 1.0]).expand(2, 4, 3),
                   torch.tensor([0.0, 0.0, 2.0]).expand(2, 4, 3), rig)
    assert out.shape == (2, 4, 3) and out.dtype == torch.float32
    assert torch.allclose(out, out[0, 0])


def test_inverse_rendering_recovers_a_uniform_material():
    # Independent of CLIP: renders of a sphere of known material under three turned rigs, fitted by
    # image MSE from a neutral start. Measured after 200 steps: roughness 0.3499, metallic 0.7983,
    # base (0.6996, 0.2996, 0.1987); the tolerance is 0.02. ~8 s on one core.
    from text2mesh.io.procedural import uv_sphere
    from text2mesh.pipeline.render.cameras import look_at_cameras
    from text2mesh.pipeline.render.lights import studio_rig, turned_rig
    from text2mesh.pipeline.render.rasterizer import rasterize
    from text2mesh.pipeline.render.shading import Material, shade

    vertices, faces = (torch.tensor(a) for a in uv_sphere(rings=16, segments=32))
    count = len(vertices)
    cameras = look_at_cameras([0.0, 1.6, 3.2, 4.8], [0.3, -0.2, 0.5, 0.0])
    fragments = rasterize(vertices, faces, cameras, 48)  # the geometry is fixed: rasterize once
    generator = torch.Generator().manual_seed(0)
    rigs = [turned_rig(studio_rig(), generator) for _ in range(3)]

    def images(base, roughness, metallic):
        material = Material(roughness.expand(count), metallic.expand(count))
        return [shade(fragments, vertices, faces, cameras, base.expand(count, 3), smooth_normals=True,
                      material=material, lights=rig).image for rig in rigs]

    # The tensors are small (a few thousand pixels): a second thread only adds synchronization.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with torch.no_grad():
            targets = images(torch.tensor([0.7, 0.3, 0.2]), torch.tensor(0.35), torch.tensor(0.8))
        logits = [torch.zeros(3), torch.tensor(math.log(0.7 / 0.3)), torch.tensor(math.log(0.02 / 0.98))]
        logits = [x.requires_grad_() for x in logits]  # base 0.5, roughness 0.7, metallic 0.02
        optimizer = torch.optim.Adam(logits, lr=0.06)
        for _ in range(200):
            optimizer.zero_grad()
            loss = sum(((image - target) ** 2).mean() for image, target in zip(images(*(x.sigmoid() for x in logits)),
                                                                                targets))
            loss.backward()
            optimizer.step()
    finally:
        torch.set_num_threads(threads)
    base, roughness, metallic = (x.detach().sigmoid() for x in logits)
    assert abs(roughness.item() - 0.35) < 0.02 and abs(metallic.item() - 0.8) < 0.02
    assert (base - torch.tensor([0.7, 0.3, 0.2])).abs().max() < 0.02
