import dataclasses
import math

import pytest
import torch

from tests.common import DEVICES, procedural
from text2mesh.errors import ConfigError
from text2mesh.pipeline.field.displacement import displace, renormalize
from text2mesh.pipeline.field.build import build_field
from text2mesh.pipeline.field.network import FourierFeatures, StyleField, VertexStyle, progressive_weights
from text2mesh.pipeline.settings.stylize import FieldConfig


def _positions(count=200, seed=0):
    return torch.rand(count, 3, generator=torch.Generator().manual_seed(seed)) - 0.5


def _randomize_outputs(model, scale=3.0):
    """Give the zero-initialised output layers weights, so the field is no longer the identity."""
    gen = torch.Generator().manual_seed(9)
    with torch.no_grad():
        for branch in (model.color_branch, model.displacement_branch):
            if branch is not None:
                branch[-1].weight.copy_(torch.randn(branch[-1].weight.shape, generator=gen) * scale)
                branch[-1].bias.copy_(torch.randn(branch[-1].bias.shape, generator=gen) * scale)


@pytest.mark.parametrize("device", DEVICES)
def test_shapes_dtype_device(device):
    model = StyleField(FieldConfig()).to(device)
    out = model(_positions().to(device))
    assert out.colors.shape == (200, 3) and out.displacement.shape == (200,)
    assert out.colors.dtype == torch.float32 and out.colors.device.type == device


def test_architecture_is_the_papers():
    model = StyleField(FieldConfig())
    linears = lambda seq: [m for m in seq if isinstance(m, torch.nn.Linear)]  # noqa: E731
    shared = linears(model.shared)
    # the reference's trunk: the input layer, then depth (4) hidden layers
    assert [(m.in_features, m.out_features) for m in shared] == [(3 + 512, 256)] + [(256, 256)] * 4
    color, displacement = linears(model.color_branch), linears(model.displacement_branch)
    assert [(m.in_features, m.out_features) for m in color] == [(256, 256)] * 2 + [(256, 3)]
    assert [(m.in_features, m.out_features) for m in displacement] == [(256, 256)] * 2 + [(256, 1)]
    assert sum(isinstance(m, torch.nn.ReLU) for m in model.modules()) == 5 + 2 + 2


def test_exact_identity_at_init():
    vertices, faces = procedural.icosphere(2)
    vertices = torch.from_numpy(vertices)
    normals = torch.nn.functional.normalize(vertices, dim=1)
    out = StyleField(FieldConfig())(vertices)
    assert torch.equal(out.colors, torch.full_like(out.colors, 0.5))
    assert torch.equal(out.displacement, torch.zeros_like(out.displacement))
    assert torch.equal(displace(vertices, normals, out.displacement), vertices)


def test_output_layers_zero_and_hidden_layers_not():
    model = StyleField(FieldConfig())
    for branch in (model.color_branch, model.displacement_branch):
        assert torch.count_nonzero(branch[-1].weight) == 0 and torch.count_nonzero(branch[-1].bias) == 0
        assert all(torch.count_nonzero(m.weight) > 0 for m in branch[:-1] if isinstance(m, torch.nn.Linear))
    assert all(torch.count_nonzero(m.weight) > 0 for m in model.shared if isinstance(m, torch.nn.Linear))


def test_ranges_when_saturated():
    config = FieldConfig(max_displacement=0.07)
    model = StyleField(config)
    _randomize_outputs(model, scale=50.0)
    out = model(_positions(2000))
    assert out.colors.min() >= 0 and out.colors.max() <= 1
    assert out.displacement.abs().max() <= 0.07 + 1e-7
    # saturated: the range is actually used, not just respected
    assert out.colors.min() < 0.01 and out.colors.max() > 0.99 and out.displacement.abs().max() > 0.069


def test_output_transforms_numeric():
    model = StyleField(FieldConfig(width=16, n_frequencies=8))
    _randomize_outputs(model)
    positions = _positions(10)
    hidden = model.shared(model.encoding(positions))
    out = model(positions)
    torch.testing.assert_close(out.colors, 0.5 + 0.5 * torch.tanh(model.color_branch(hidden)))
    torch.testing.assert_close(out.displacement, 0.1 * torch.tanh(model.displacement_branch(hidden)[:, 0]))


def test_fourier_features_numeric_and_distribution():
    enc = FourierFeatures(4096, 5.0, torch.Generator().manual_seed(1))
    assert enc.B.shape == (3, 4096)
    assert enc.B.std().item() == pytest.approx(5.0, rel=0.03) and abs(enc.B.mean().item()) < 0.15
    x = _positions(7).double()
    b = enc.B.double()
    expected = torch.cat([x, torch.sin(2 * math.pi * x @ b), torch.cos(2 * math.pi * x @ b)], 1)
    torch.testing.assert_close(enc.double()(x), expected)


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_symmetry_mirrors_the_style(axis):
    index = "xyz".index(axis)
    model = StyleField(FieldConfig(symmetry=axis, width=64, n_frequencies=32))
    plain = StyleField(FieldConfig(width=64, n_frequencies=32))
    _randomize_outputs(model)
    _randomize_outputs(plain)
    positions = _positions()
    mirrored = positions.clone()
    mirrored[:, index] *= -1
    a, b = model(positions), model(mirrored)
    torch.testing.assert_close(a.colors, b.colors, rtol=0, atol=0)
    torch.testing.assert_close(a.displacement, b.displacement, rtol=0, atol=0)
    assert not torch.allclose(plain(positions).colors, plain(mirrored).colors, atol=1e-4)


def test_no_fourier_feeds_positions():
    model = StyleField(FieldConfig(fourier=False))
    assert model.encoding is None and model.shared[0].in_features == 3
    assert model(_positions()).colors.shape == (200, 3)


def test_color_only_and_geometry_only():
    color_only = StyleField(FieldConfig(color_only=True))
    _randomize_outputs(color_only)
    out = color_only(_positions())
    assert color_only.displacement_branch is None and torch.count_nonzero(out.displacement) == 0
    assert out.colors.std() > 0.01
    geometry_only = StyleField(FieldConfig(geometry_only=True))
    _randomize_outputs(geometry_only)
    out = geometry_only(_positions())
    assert geometry_only.color_branch is None and torch.equal(out.colors, torch.full_like(out.colors, 0.5))
    assert out.displacement.abs().max() > 0.01


def test_seeded_initialisation():
    a = build_field(FieldConfig(), _positions(10), seed=3).state_dict()
    b = build_field(FieldConfig(), _positions(10), seed=3).state_dict()
    c = build_field(FieldConfig(), _positions(10), seed=4).state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not torch.equal(a["encoding.B"], c["encoding.B"])
    assert not torch.equal(a["shared.0.weight"], c["shared.0.weight"])


def test_vertex_style_ablation():
    config = dataclasses.replace(FieldConfig(), field=False)
    model = build_field(config, _positions(50), seed=0)
    assert isinstance(model, VertexStyle)
    out = model(_positions(50))
    assert torch.equal(out.colors, torch.full((50, 3), 0.5)) and torch.count_nonzero(out.displacement) == 0
    with torch.no_grad():
        model.color_logits.normal_(0, 30)
        model.displacement_logits.normal_(0, 30)
    out = model(_positions(50))
    assert out.colors.min() >= 0 and out.colors.max() <= 1 and out.displacement.abs().max() <= 0.1
    with pytest.raises(ConfigError, match="50 vertices"):
        model(_positions(49))


def test_gradcheck():
    model = StyleField(FieldConfig(width=8, depth=2, branch_depth=1, n_frequencies=4)).double()
    _randomize_outputs(model, scale=0.5)
    positions = _positions(5).double().requires_grad_()

    def run(x):
        out = model(x)
        return out.colors, out.displacement

    assert torch.autograd.gradcheck(run, (positions,))


def test_displace_numeric_and_errors():
    vertices = torch.zeros(2, 3)
    normals = torch.tensor([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    moved = displace(vertices, normals, torch.tensor([0.5, -0.25]))
    torch.testing.assert_close(moved, torch.tensor([[0.0, 0.5, 0.0], [-0.25, 0.0, 0.0]]))
    with pytest.raises(ConfigError):
        displace(vertices, normals, torch.zeros(3))


@pytest.mark.parametrize("bad", [torch.zeros(5, 2), torch.zeros(5), torch.zeros(5, 3, dtype=torch.int64)])
def test_bad_positions_raise(bad):
    with pytest.raises(ConfigError):
        StyleField(FieldConfig(width=8, n_frequencies=4))(bad)


# --- progressive encoding -----------------------------------------------------------------------

def test_progressive_ramp_values_written_out():
    # alpha_k(t) = clamp((t - tau k) / tau, 0, 1), tau = 2K / T; K = 256, T = 1500: tau = 512 / 1500
    tau = 512 / 1500
    weights = progressive_weights(0, 256, 1500)
    assert torch.count_nonzero(weights) == 0  # the first iteration sees the raw coordinates only
    weights = progressive_weights(1, 256, 1500)
    # (1 - tau k) / tau: 2.93 and 1.93 (clamped to 1), 0.93, then negative
    assert weights[0].item() == 1.0 and weights[1].item() == 1.0
    assert weights[2].item() == pytest.approx((1 - 2 * tau) / tau, abs=1e-6)
    assert torch.count_nonzero(weights[3:]) == 0
    weights = progressive_weights(10, 256, 1500)
    expected = torch.tensor([min(1.0, max(0.0, (10 - tau * k) / tau)) for k in range(256)])
    torch.testing.assert_close(weights, expected, atol=1e-6, rtol=0)
    # every frequency is open after 256 tau = 87.4 steps, none before 87
    assert progressive_weights(87, 256, 1500)[-1].item() < 1
    assert torch.equal(progressive_weights(88, 256, 1500), torch.ones(256))


def test_progressive_encoding_scales_sine_and_cosine_alike_and_passes_the_coordinates():
    model = StyleField(FieldConfig(width=16, n_frequencies=8), ramp_iterations=4)  # tau = 4
    _randomize_outputs(model)
    positions = _positions(6)
    step = 9  # alpha = [1, 1, 0.25, 0, 0, 0, 0, 0]
    alpha = torch.tensor([1.0, 1.0, 0.25, 0, 0, 0, 0, 0])
    angles = 2 * math.pi * positions @ model.encoding.B
    features = torch.cat([positions, torch.sin(angles) * alpha, torch.cos(angles) * alpha], 1)
    hidden = model.shared(features)
    out = model(positions, step)
    torch.testing.assert_close(out.colors, 0.5 + 0.5 * torch.tanh(model.color_branch(hidden)))
    # no step: every frequency open; --no-progressive: the step is ignored
    torch.testing.assert_close(model(positions).colors, model(positions, 10**6).colors)
    model.config = dataclasses.replace(model.config, progressive=False)
    torch.testing.assert_close(model(positions, 0).colors, model(positions).colors)


def test_ramp_length_is_saved_with_the_weights():
    saved = build_field(FieldConfig(width=8, n_frequencies=4), _positions(5), seed=0, iterations=40).state_dict()
    assert int(saved["ramp_iterations"]) == 40
    extended = build_field(FieldConfig(width=8, n_frequencies=4), _positions(5), seed=0, iterations=80)
    extended.load_state_dict(saved)  # an extended run keeps the ramp it started with
    assert int(extended.ramp_iterations) == 40


# --- standardization ----------------------------------------------------------------------------

def test_standardize_is_a_z_score_after_the_symmetry():
    positions = _positions(300) * torch.tensor([1.0, 3.0, 0.5]) + torch.tensor([0.2, 0.0, -0.1])
    model = build_field(FieldConfig(width=16, n_frequencies=8, standardize=True, symmetry="z"), positions, seed=0)
    mirrored = positions.clone()
    mirrored[:, 2] = mirrored[:, 2].abs()
    expected = (mirrored - mirrored.mean(0)) / mirrored.std(0)
    torch.testing.assert_close(model.field_input(positions), expected, atol=1e-5, rtol=0)
    plain = build_field(FieldConfig(width=16, n_frequencies=8), positions, seed=0)
    assert torch.equal(plain.field_input(positions), positions)


# --- re-normalization ---------------------------------------------------------------------------

def test_renormalize_invariants():
    vertices = _positions(50) * 3 + torch.tensor([1.0, -2.0, 0.5])
    fitted = renormalize(vertices)
    torch.testing.assert_close(fitted.mean(0), torch.zeros(3), atol=1e-6, rtol=0)
    assert fitted.norm(dim=1).max().item() == pytest.approx(1.0, abs=1e-6)
    # a similarity: the shape is kept (distance ratios), and a fitted mesh is a fixed point
    ratio = torch.pdist(fitted) / torch.pdist(vertices)
    torch.testing.assert_close(ratio, torch.full_like(ratio, ratio[0].item()), atol=1e-5, rtol=0)
    torch.testing.assert_close(renormalize(fitted), fitted, atol=1e-6, rtol=0)
    boxed = renormalize(vertices, "box")
    extent = boxed.max(0).values - boxed.min(0).values
    assert extent.max().item() == pytest.approx(1.0, abs=1e-6)
    torch.testing.assert_close(boxed.max(0).values + boxed.min(0).values, torch.zeros(3), atol=1e-6, rtol=0)


@pytest.mark.parametrize("frame", ["sphere", "box"])
def test_renormalize_gradcheck(frame):
    vertices = (_positions(6).double() * 2).requires_grad_()
    assert torch.autograd.gradcheck(lambda v: renormalize(v, frame), (vertices,))
