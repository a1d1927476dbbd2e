"""The glTF 2.0 metallic-roughness BRDF (specification, appendix B) as differentiable torch functions.

For a base colour ``c`` (linear), roughness ``r`` and metallic ``m``, with ``alpha = r^2``::

    F0 = mix(0.04, c, m)                      F = F0 + (1 - F0) (1 - VH)^5       (Schlick)
    D = alpha^2 / (pi (NH^2 (alpha^2 - 1) + 1)^2)                                  (GGX / Trowbridge-Reitz)
    V = 0.5 / (NL sqrt(NV^2 (1 - alpha^2) + alpha^2) + NV sqrt(NL^2 (1 - alpha^2) + alpha^2))
                                                                                   (height-correlated Smith)
    f = (1 - F) c (1 - m) / pi + F D V

``V`` already holds the ``1 / (4 NL NV)`` of the microfacet model. Every function works on
broadcastable tensors (channel-last where there are channels), in any floating dtype, and has
finite gradients everywhere: cosines that divide are clamped to a small positive epsilon, vectors
are normalized with a clamped length, and roughness is clamped to :data:`MIN_ROUGHNESS`.
"""

from __future__ import annotations

import math

import torch

from text2mesh.pipeline.render.lights import LightRig

__all__ = ["MIN_ROUGHNESS", "DIELECTRIC_F0", "ggx_distribution", "smith_visibility", "schlick_fresnel",
           "environment_brdf", "radiance", "planar_radiance", "srgb_to_linear", "linear_to_srgb"]

MIN_ROUGHNESS = 0.04
"""Roughness is clamped to at least this (alpha >= 0.0016): the GGX peak ``1 / (pi alpha^2)`` stays
about 1.2e5 instead of diverging for a perfect mirror, which a float32 image cannot show anyway."""
DIELECTRIC_F0 = 0.04
"""Normal-incidence reflectance of non-metals (an index of refraction of 1.5)."""
_COSINE_EPSILON = 1e-4  # NL and NV below this are raised to it where they divide
_LENGTH_EPSILON = 1e-30  # squared length below which a vector is not scaled up further
_FEW_LIGHTS = 8  # up to this many lights are shaded one at a time


def ggx_distribution(n_dot_h: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """GGX (Trowbridge-Reitz) normal distribution ``D = alpha^2 / (pi (NH^2 (alpha^2 - 1) + 1)^2)``.

    Normalized so that the integral of ``D(h) (n . h)`` over the hemisphere is 1.

    Args:
        n_dot_h: ``[...]`` float, cosine between normal and half vector (clamped to [0, 1]).
        alpha: ``[...]`` float (broadcastable), ``roughness^2`` (> 0).

    Returns:
        ``[...]`` float, the density per steradian of half vectors.
    """
    a2 = alpha * alpha
    cos2 = n_dot_h.clamp(0, 1).square()
    return a2 / (math.pi * (cos2 * (a2 - 1) + 1).square())


def smith_visibility(n_dot_l: torch.Tensor, n_dot_v: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """Height-correlated Smith visibility ``V = G / (4 NL NV)`` for GGX.

    ``V = 0.5 / (NL sqrt(NV^2 (1 - a^2) + a^2) + NV sqrt(NL^2 (1 - a^2) + a^2))`` with ``a = alpha``.

    Args:
        n_dot_l: ``[...]`` float, cosine to the light; clamped to at least 1e-4 (it divides).
        n_dot_v: ``[...]`` float, cosine to the viewer; clamped likewise.
        alpha: ``[...]`` float (broadcastable), ``roughness^2``.

    Returns:
        ``[...]`` float, finite (at most ``1 / (4 * 1e-4 * alpha)``-ish at grazing angles).
    """
    a2 = alpha * alpha
    nl = n_dot_l.clamp(_COSINE_EPSILON, 1)
    nv = n_dot_v.clamp(_COSINE_EPSILON, 1)
    return 0.5 / (nl * (nv * nv * (1 - a2) + a2).sqrt() + nv * (nl * nl * (1 - a2) + a2).sqrt())


def _schlick_weight(v_dot_h: torch.Tensor) -> torch.Tensor:
    """``(1 - VH)^5``, the share of the way from F0 to 1 that Schlick's Fresnel goes."""
    x = 1 - v_dot_h.clamp(0, 1)
    x2 = x * x
    return x2 * x2 * x  # three products: pow(5) takes the slow general path on CPU


def schlick_fresnel(f0: torch.Tensor, v_dot_h: torch.Tensor) -> torch.Tensor:
    """Schlick's Fresnel ``F = F0 + (1 - F0) (1 - VH)^5``.

    Args:
        f0: ``[..., C]`` (or broadcastable) float reflectance at normal incidence.
        v_dot_h: ``[...]``-broadcastable float cosine between view and half vector (clamped to [0, 1]);
            give it a trailing singleton dimension to pair it with RGB ``f0``.

    Returns:
        The broadcast of both shapes: ``F0`` at ``VH = 1``, 1 at ``VH = 0``.
    """
    return f0 + (1 - f0) * _schlick_weight(v_dot_h)


def environment_brdf(roughness: torch.Tensor, n_dot_v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Karis' analytic approximation ("mobile") of the split-sum environment BRDF: ``(A, B)``.

    The specular reflection of a uniform environment of radiance ``L`` is ``L (F0 A + B)``. The fit
    is a closed form in roughness and ``NV``: with ``r = roughness (-1, -0.0275, -0.572, 0.022) +
    (1, 0.0425, 1.04, -0.04)`` and ``t = min(r0^2, 2^(-9.28 NV)) r0 + r1``, ``A = -1.04 t + r2``
    and ``B = 1.04 t + r3``.

    The fit is of Unreal Engine 4's split-sum table (separable Schlick-Smith visibility), not of
    this module's height-correlated ``V``, and it is coarse: at ``NV = 1`` it gives ``A + B`` =
    0.978, 0.835, 0.725, 0.615, 0.450 for roughness 0.04, 0.3, 0.5, 0.7, 1 where the directional
    albedo of a white metal under :func:`radiance`'s directional term integrates (numerically) to
    1.000, 0.991, 0.916, 0.698, 0.307. It only weighs the uniform ambient light, a small share of
    the studio rig.

    Args:
        roughness: ``[...]`` float perceptual roughness in [0, 1].
        n_dot_v: ``[...]`` float (broadcastable) cosine to the viewer, clamped to [0, 1].

    Returns:
        ``(A, B)``, each the broadcast ``[...]`` float.
    """
    r0 = 1 - roughness
    r1 = 0.0425 - 0.0275 * roughness
    r2 = 1.04 - 0.572 * roughness
    r3 = 0.022 * roughness - 0.04
    t = torch.minimum(r0 * r0, torch.exp2(-9.28 * n_dot_v.clamp(0, 1))) * r0 + r1
    return r2 - 1.04 * t, r3 + 1.04 * t


def radiance(base_linear: torch.Tensor, roughness: torch.Tensor, metallic: torch.Tensor, normal: torch.Tensor,
             view_dir: torch.Tensor, rig: LightRig) -> torch.Tensor:
    """Outgoing radiance towards the viewer of surfaces lit by ``rig``.

    ``sum_k f(l_k, v) E_k max(NL_k, 0)`` over the rig's directional lights plus the uniform
    environment: diffuse ``c_diff * ambient`` (a Lambertian surface under a uniform sky) and
    specular ``ambient * max(F0 A + B, 0)`` (:func:`environment_brdf`). Shadows and occlusion are
    not modelled. As in the glTF model, the diffuse lobe is weighted by ``1 - F`` of each light's
    own half vector, which does not conserve energy at grazing views: the directional albedo of a
    white smooth dielectric is 1.00 at normal incidence but 1.19 at 74 degrees and 1.64 at 86
    degrees (roughness 0.04; 1.02 at 57 degrees). Metals stay at or below 1.

    Args:
        base_linear: ``[..., 3]`` float base colour, linear (decode sRGB with :func:`srgb_to_linear`).
        roughness: ``[...]`` float in [0, 1], clamped to at least :data:`MIN_ROUGHNESS`.
        metallic: ``[...]`` float in [0, 1].
        normal: ``[..., 3]`` float surface normal (normalized here; a zero vector gives black, not NaN).
        view_dir: ``[..., 3]`` float direction from the surface towards the viewer (normalized here).
        rig: ``K`` lights; their directions are normalized here; their tensors should be on the
            inputs' device (they are cast to the inputs' dtype).

    Returns:
        ``[..., 3]`` linear radiance (not clamped: bright highlights exceed 1).
    """
    shape = torch.broadcast_shapes(base_linear.shape, normal.shape, view_dir.shape, roughness.shape + (1,),
                                   metallic.shape + (1,))
    planar = [t.expand(shape).unbind(-1) for t in (base_linear, normal, view_dir)]
    rgb = planar_radiance(planar[0], roughness.expand(shape[:-1]), metallic.expand(shape[:-1]), planar[1], planar[2],
                          rig)
    return torch.stack(rgb, -1)


def planar_radiance(base_linear, roughness: torch.Tensor, metallic: torch.Tensor, normal, view_dir,
                    rig: LightRig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`radiance` on planar vectors: the renderer's per-pixel layout.

    Every vector (base colour, normal, view direction, the result) is a tuple of three ``[...]``
    tensors, one per channel or coordinate. On the CPU this is several times faster than the
    channel-last form: every operation is on contiguous same-shape tensors, with no broadcasting
    over a trailing dimension of 3 and no skinny matrix products. The half vector never
    materializes either: with ``LV = l . v``, ``|l + v| = sqrt(2 + 2 LV)``, ``NH = (NL + NV) / |l + v|``
    and ``VH = |l + v| / 2``, so each light costs a handful of scalar operations per point.

    Args:
        base_linear: three ``[...]`` float, the linear base colour.
        roughness, metallic: ``[...]`` float in [0, 1] (broadcastable to the others).
        normal, view_dir: three ``[...]`` float each (normalized here).
        rig: ``K`` lights.

    Returns:
        Three ``[...]`` tensors, the linear radiance per channel.
    """
    dtype = base_linear[0].dtype
    directions = rig.directions.to(dtype)
    directions = directions * directions.square().sum(-1, keepdim=True).clamp(min=_LENGTH_EPSILON).rsqrt()
    colors, ambient = rig.colors.to(dtype), rig.ambient.to(dtype)
    # Light colours that need no gradient enter as Python numbers (fused into additions), and gray
    # lights (every rig here) as one channel: the sums below are then the same for R, G and B.
    fixed = not colors.requires_grad
    values = colors.tolist() if fixed else None
    channels = 1 if fixed and all(r == g == b for r, g, b in values) else 3
    n, v = _planar_normalized(normal), _planar_normalized(view_dir)
    rough = roughness.clamp(MIN_ROUGHNESS, 1)
    alpha = rough * rough
    a2 = alpha * alpha
    one_minus_a2 = 1 - a2
    n_dot_v = n[0] * v[0] + n[1] * v[1] + n[2] * v[2]
    nv = n_dot_v.clamp(_COSINE_EPSILON, 1)
    view_term = (nv * nv * one_minus_a2 + a2).sqrt()  # the light-independent half of smith_visibility
    # Per channel: sum_k E_k (1 - w_k) NL_k, sum_k E_k D V NL and sum_k E_k w_k D V NL, w = (1 - VH)^5.
    # With F = F0 + (1 - F0) w, the diffuse (1 - F) c / pi and specular F D V of all lights factor
    # into these three sums, so no per-light RGB values are made.
    sums = [[None] * channels for _ in range(3)]
    # A few lights (the rigs) go one by one on [...] tensors; many (a quadrature of the sphere) at
    # once along a trailing light dimension, whose sum then collapses it.
    many = directions.shape[0] > _FEW_LIGHTS
    groups = [(directions.T, slice(None))] if many else [(directions[k], k) for k in range(directions.shape[0])]
    if many:
        n, v = tuple(x[..., None] for x in n), tuple(x[..., None] for x in v)
        n_dot_v_k, nv_k, view_term_k, a2_k, one_minus_a2_k = (x[..., None] for x in (n_dot_v, nv, view_term, a2,
                                                                                     one_minus_a2))
    else:
        n_dot_v_k, nv_k, view_term_k, a2_k, one_minus_a2_k = n_dot_v, nv, view_term, a2, one_minus_a2
    for d, k in groups:
        n_dot_l = n[0] * d[0] + n[1] * d[1] + n[2] * d[2]
        l_dot_v = v[0] * d[0] + v[1] * d[1] + v[2] * d[2]
        half_length = (2 + 2 * l_dot_v).clamp(min=_COSINE_EPSILON).sqrt()  # |l + v|; 0 for a light straight behind
        n_dot_h = ((n_dot_l + n_dot_v_k) / half_length).clamp(max=1)
        lit = n_dot_l.clamp(min=0)
        nl = n_dot_l.clamp(_COSINE_EPSILON, 1)
        # D V NL, written out as ggx_distribution and smith_visibility compute them (sharing view_term).
        ggx = a2_k / (math.pi * (n_dot_h * n_dot_h * -one_minus_a2_k + 1).square())
        lobe = ggx * lit * 0.5 / (nl * view_term_k + nv_k * (nl * nl * one_minus_a2_k + a2_k).sqrt())
        x = 1 - half_length * 0.5  # 1 - VH, VH = |l + v| / 2 in [0, 1]
        x2 = x * x
        weight = x2 * x2 * x
        for total, term in zip(sums, (lit - weight * lit, lobe, weight * lobe)):
            for c in range(channels):
                if many:
                    total[c] = term @ colors[:, c]
                elif fixed:
                    total[c] = term * values[k][c] if total[c] is None else torch.add(total[c], term, alpha=values[k][c])
                else:
                    total[c] = term * colors[k, c] if total[c] is None else total[c] + term * colors[k, c]
    lambert, specular, grazing = ([total[c % channels] for c in range(3)] for total in sums)
    a, b = environment_brdf(rough, n_dot_v)
    out = []
    for c in range(3):
        f0 = DIELECTRIC_F0 + (base_linear[c] - DIELECTRIC_F0) * metallic
        diffuse = base_linear[c] * (1 - metallic)
        value = (1 - f0) * (diffuse * (1 / math.pi) * lambert[c] + grazing[c]) + f0 * specular[c]
        # The fit's B dips to -0.0024 at roughness 1: a black metal (F0 = 0) would reflect negative light.
        out.append(value + ambient[c] * (diffuse + (f0 * a + b).clamp(min=0)))
    return tuple(out)


def _planar_normalized(vector):
    """A planar vector scaled to unit length; a clamped squared length keeps the gradient finite at 0."""
    inverse = (vector[0] * vector[0] + vector[1] * vector[1] + vector[2] * vector[2]).clamp(min=_LENGTH_EPSILON).rsqrt()
    return tuple(x * inverse for x in vector)


def srgb_to_linear(value: torch.Tensor) -> torch.Tensor:
    """Decode sRGB (IEC 61966-2-1): ``v / 12.92`` up to 0.04045, ``((v + 0.055) / 1.055)^2.4`` above.

    Args:
        value: ``[...]`` float, nominally in [0, 1].

    Returns:
        ``[...]`` linear values; the gradient is finite everywhere (1 / 12.92 at 0).
    """
    # The power branch sees only its own domain, so the branch torch.where discards has no inf/NaN gradient.
    curve = ((value.clamp(min=0.04045) + 0.055) / 1.055).pow(2.4)
    return torch.where(value <= 0.04045, value / 12.92, curve)


def linear_to_srgb(value: torch.Tensor) -> torch.Tensor:
    """Encode linear values as sRGB: ``12.92 v`` up to 0.0031308, ``1.055 v^(1 / 2.4) - 0.055`` above.

    Args:
        value: ``[...]`` float, nominally in [0, 1] (clamp first: values above 1 extrapolate the curve).

    Returns:
        ``[...]`` encoded values; the gradient is finite everywhere (12.92 at 0, not the power's infinity).
    """
    curve = 1.055 * value.clamp(min=0.0031308).pow(1 / 2.4) - 0.055
    return torch.where(value <= 0.0031308, value * 12.92, curve)
