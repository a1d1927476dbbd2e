"""X-Mesh's field (``--field xmesh``): its forward against a plain slow implementation of the same
equations, the gates' start at 0.5, its parameter order, per-region conditioning and free offsets."""

import math

import pytest
import torch

from text2mesh.errors import ConfigError
from text2mesh.pipeline.field.build import build_field
from text2mesh.pipeline.field.displacement import displace
from text2mesh.pipeline.field.xmesh import GATE_RANK, XMeshField
from text2mesh.pipeline.settings.stylize import FieldConfig

CONFIG = FieldConfig(width=16, n_frequencies=8, depth=2, branch_depth=2, architecture="xmesh", displacement="free",
                     progressive=False)
TEXT = 12


def _field(config=CONFIG, rows=1, conditions=None, count=20, seed=0):
    generator = torch.Generator().manual_seed(seed)
    points = torch.rand(count, 3, generator=generator) * 2 - 1
    conditioning = torch.randn(rows, TEXT, generator=generator) * 3  # raw (unnormalized) embeddings
    return build_field(config, points, seed, conditioning=conditioning, conditions=conditions), points


def _randomize(model, seed=1):
    """Every parameter drawn at random: the zero starts (V, the last layers) would hide the gates."""
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.copy_(torch.randn(parameter.shape, generator=generator) * 0.5)


def _slow_layer_norm(row, weight, bias, eps):
    mean = sum(row) / len(row)
    variance = sum((v - mean) ** 2 for v in row) / len(row)
    return [(v - mean) / math.sqrt(variance + eps) * float(w) + float(b) for v, w, b in zip(row, weight, bias)]


def _slow_linear(row, layer):
    weight, bias = layer.weight.double(), layer.bias.double()
    return [float(bias[o]) + sum(float(weight[o, i]) * row[i] for i in range(len(row))) for o in range(len(bias))]


def _slow_mlp(row, sequential):
    """Linear, then ReLU, then LayerNorm, module by module, one number at a time."""
    for module in sequential:
        if isinstance(module, torch.nn.Linear):
            row = _slow_linear(row, module)
        elif isinstance(module, torch.nn.ReLU):
            row = [max(v, 0.0) for v in row]
        else:
            row = _slow_layer_norm(row, module.weight.double(), module.bias.double(), module.eps)
    return row


def _slow_generated(row, generated, text):
    """y = x @ P[:a] + P[a], P = reshape(U t + u, [a + 1, R]) @ V, written out as sums."""
    fan_in, rank = generated.fan_in, GATE_RANK
    flat = _slow_linear([float(t) for t in text], generated.factor)
    factor = [[flat[i * rank + k] for k in range(rank)] for i in range(fan_in + 1)]
    V = generated.V.double()
    matrix = [[sum(factor[i][k] * float(V[k, j]) for k in range(rank)) for j in range(V.shape[1])]
              for i in range(fan_in + 1)]
    return [matrix[fan_in][j] + sum(row[i] * matrix[i][j] for i in range(fan_in)) for j in range(V.shape[1])]


def _slow_gate_logits(row, gate, text):
    return _slow_generated([max(v, 0.0) for v in _slow_generated(row, gate.first, text)], gate.second, text)


def _slow_forward(model, points, text):
    """colours [P, 3] and offsets [P, 3] of the equations of the module docstring, in float64 loops."""
    B = model.encoding.B.double()
    rows = []
    for point in points.double().tolist():
        angles = [2 * math.pi * sum(point[a] * float(B[a, k]) for a in range(3)) for k in range(B.shape[1])]
        rows.append(_slow_mlp(point + [math.sin(a) for a in angles] + [math.cos(a) for a in angles], model.shared))
    channel_logits = [_slow_gate_logits(row, model.gates.channel, text) for row in rows]
    channel = [1 / (1 + math.exp(-sum(c[j] for c in channel_logits) / len(rows))) for j in range(len(rows[0]))]
    rows = [[v * s for v, s in zip(row, channel)] for row in rows]
    gated = []
    for row in rows:
        logits = _slow_gate_logits(row, model.gates.spatial, text)
        scale = 1 / (1 + math.exp(-sum(logits) / len(logits)))
        gated.append([v * scale for v in row])
    colors = [[0.5 + math.tanh(v) / 2 for v in _slow_mlp(row, model.color_branch)] for row in gated]
    bound = model.config.max_displacement / math.sqrt(3)
    offsets = [[bound * math.tanh(v) for v in _slow_mlp(row, model.displacement_branch)] for row in gated]
    return torch.tensor(colors, dtype=torch.float64), torch.tensor(offsets, dtype=torch.float64)


def test_the_forward_is_the_slow_implementation_of_its_equations():
    model, points = _field()
    _randomize(model)
    colors, offsets = _slow_forward(model, points, model.conditioning[0].double())
    style = model(points)
    assert style.displacement.shape == (len(points), 3)
    assert torch.allclose(style.colors.double(), colors, atol=1e-5)
    assert torch.allclose(style.displacement.double(), offsets, atol=1e-6)


def test_zero_generators_give_gates_of_one_half_and_the_field_starts_gray_and_unmoved():
    model, points = _field()
    hidden = model.hidden(points)
    text = model.conditioning[0]
    for gate in (model.gates.channel, model.gates.spatial):
        assert torch.equal(torch.sigmoid(gate(hidden, text)), torch.full_like(hidden, 0.5))
    assert torch.equal(model.gates(hidden, hidden, text), hidden * 0.25)
    style = model(points)
    assert torch.equal(style.colors, torch.full_like(style.colors, 0.5))
    assert torch.equal(style.displacement, torch.zeros(len(points), 3))


def test_the_parameter_order_is_the_documented_one():
    model, _ = _field()
    names = [name for name, _ in model.named_parameters()]
    gates = [f"gates.{gate}.{layer}.{p}" for gate in ("channel", "spatial") for layer in ("first", "second")
             for p in ("V", "factor.weight", "factor.bias")]
    assert names[-len(gates):] == gates
    assert names[:6] == ["shared.0.weight", "shared.0.bias", "shared.2.weight", "shared.2.bias",
                         "shared.3.weight", "shared.3.bias"]  # Linear, ReLU, LayerNorm, Linear, ...
    assert names[len(names) - len(gates) - 1] == "displacement_branch.6.bias"
    generated = model.gates.channel.first
    assert generated.factor.out_features == (CONFIG.width + 1) * GATE_RANK and generated.V.shape == (GATE_RANK, 2)
    assert {name for name, _ in model.named_buffers()} >= {"conditioning", "gate_points", "encoding.B"}


def test_off_its_vertices_the_field_is_a_function_of_position():
    """The channel gate averages over the run's own vertices, so a point's style does not depend on
    which other points are styled with it (X-Mesh's averages over whatever it is given)."""
    model, points = _field()
    _randomize(model)
    full = model(points)
    some = model(points[3:9].clone() + 0)  # other tensors, the same positions
    alone = model(points[5:6])
    assert torch.allclose(some.colors, full.colors[3:9], atol=1e-6)
    assert torch.allclose(alone.displacement, full.displacement[5:6], atol=1e-7)


def test_each_conditioning_row_gates_its_own_vertices():
    conditions = torch.tensor([0] * 12 + [1] * 8)
    model, points = _field(rows=2, conditions=conditions)
    _randomize(model)
    style = model(points)
    hidden = model.hidden(points)
    for row in (0, 1):
        mine = conditions == row
        gated = model.gates(hidden[mine], hidden[mine], model.conditioning[row])
        expected = model._outputs(gated, None)
        assert torch.allclose(style.colors[mine], expected.colors, atol=1e-6)
    with pytest.raises(ConfigError, match="conditioned per region"):
        model(points[:5])


def test_the_normal_displacement_and_a_pbr_colour_branch_fit_the_same_network():
    model, points = _field(FieldConfig(width=16, n_frequencies=8, architecture="xmesh", material="pbr"))
    assert isinstance(model, XMeshField)
    assert model.color_branch[-1].out_features == 5 and model.displacement_branch[-1].out_features == 1
    style = model(points)
    assert style.displacement.shape == (len(points),) and style.has_material


def test_free_offsets_move_vertices_by_the_vector_and_are_bounded():
    model, points = _field()
    with torch.no_grad():
        model.displacement_branch[-1].bias.fill_(100.0)
    offsets = model(points).displacement
    assert torch.allclose(offsets, torch.full_like(offsets, 0.1 / math.sqrt(3)))
    normals = torch.nn.functional.normalize(torch.randn(len(points), 3), dim=1)
    assert torch.equal(displace(points, normals, offsets), points + offsets)  # the normals play no part


def test_the_xmesh_field_needs_its_conditioning_and_the_network():
    with pytest.raises(ConfigError, match="conditioning"):
        build_field(CONFIG, torch.zeros(4, 3), 0)
    with pytest.raises(ConfigError, match="--no-field"):
        FieldConfig(architecture="xmesh", field=False).validate()


def test_the_nsf_field_is_unchanged_by_the_new_settings():
    points = torch.rand(30, 3)
    plain = build_field(FieldConfig(width=16, n_frequencies=8), points, 3)
    assert all(torch.equal(a, b) for a, b in zip(plain.state_dict().values(),
                                                 build_field(FieldConfig(width=16, n_frequencies=8,
                                                                         architecture="nsf"), points, 3)
                                                 .state_dict().values()))
    free = build_field(FieldConfig(width=16, n_frequencies=8, displacement="free"), points, 3)
    # the free branch's last layer is zero, so every draw before and after it is the same
    shared = {k: v for k, v in free.state_dict().items() if not k.startswith("displacement_branch.4")}
    assert all(torch.equal(v, plain.state_dict()[k]) for k, v in shared.items())
    assert free(points).displacement.shape == (30, 3)


def test_a_per_vertex_style_takes_free_offsets_too():
    model = build_field(FieldConfig(field=False, displacement="free"), torch.zeros(7, 3), 0)
    assert model.displacement_logits.shape == (7, 3) and model(torch.zeros(7, 3)).displacement.shape == (7, 3)
    assert build_field(FieldConfig(field=False), torch.zeros(7, 3), 0).displacement_logits.shape == (7,)
