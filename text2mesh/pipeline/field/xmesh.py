"""X-Mesh's text-conditioned style field (``--field xmesh``, X-Mesh, ICCV 2023).

The reference's network (:class:`~text2mesh.pipeline.field.network.StyleField`) with two changes:

    trunk:    every hidden Linear + ReLU is followed by a LayerNorm(width) (the branches' too)
    between trunk and branches, the text-guided gates, conditioned by an embedding ``t`` [D]:
        channel gate: h [P, W] -> h * sigmoid(mean over the points of g_c(h; t))   (one scale per channel)
        spatial gate: h [P, W] -> h * sigmoid(mean over the channels of g_s(h; t)) (one scale per point)
    where each g is a two-layer MLP W -> W/8 -> W (a ReLU between) whose weights and biases are
    *generated* from ``t``: a layer from ``a`` inputs to ``b`` outputs takes the matrix
    ``P = reshape(U t + u, [a + 1, R]) @ V`` [a + 1, b] (rank R = 30; ``U``, ``u`` a Linear(D -> (a + 1) R),
    ``V`` a [R, b] parameter), its first ``a`` rows the weight, its last row the bias:
    ``y = x @ P[:a] + P[a]``. ``V`` starts at zero, so every generated layer is zero at the
    start, g is 0 and both gates are sigmoid(0) = 0.5: the branches first see a quarter of the trunk's
    features (the zero-initialised last layers still make the mesh gray and unmoved).

The channel gate's mean runs over the points of the run's own mesh (``gate_points``, a buffer),
whatever points the field is evaluated at: X-Mesh takes it over the points it is given, which
in its training are always the mesh's vertices, so on those this is X-Mesh's gate, and elsewhere
(``apply``, ``--bake field``) the field stays a function of position instead of depending on
which other points come with it.

Conditioning (``conditioning`` [C, D], a buffer saved in ``field.pt``): row 0 is the run's own
target (its prompt's text embedding, else its image's or first target mesh's), rows 1.. each
``--region``'s prompt; ``vertex_conditions`` [V] (with C > 1) names each vertex's row. Each row's
gates are computed over its own vertices (the channel mean over them): a region is styled as
X-Mesh styles a mesh under its one prompt. Embeddings are the encoder's raw, unnormalized outputs,
as X-Mesh feeds CLIP's ``encode_text``.

Parameter order (``named_parameters``): the reference's (``shared.*``, ``color_branch.*``,
``displacement_branch.*``, region branches), the LayerNorms in their place after each ReLU, then
``gates.channel.first.{V, factor.weight, factor.bias}``, ``gates.channel.second.{...}``,
``gates.spatial.first.{...}``, ``gates.spatial.second.{...}``. The initialisation draws from the
run's generator in that order (the LayerNorms and every ``V`` draw nothing).
"""

from __future__ import annotations

import torch
from torch import nn

from text2mesh.errors import ConfigError
from text2mesh.pipeline.field.network import FieldOutput, StyleField, _check_positions, _linear
from text2mesh.pipeline.settings.stylize import FieldConfig

__all__ = ["GATE_RANK", "GATE_REDUCTION", "GeneratedLinear", "TextGate", "TextGates", "XMeshField"]

GATE_RANK = 30
"""Rank of the generated gate layers' parameter matrices (X-Mesh's k)."""
GATE_REDUCTION = 8
"""Width of the gates' hidden layer: the field's width divided by this (X-Mesh's reduction ratio)."""


def _normed_mlp(fan_in: int, width: int, depth: int, generator: torch.Generator) -> list[nn.Module]:
    """``depth`` x (Linear, ReLU, LayerNorm), the first from ``fan_in``: X-Mesh's hidden layers."""
    layers: list[nn.Module] = []
    for i in range(depth):
        layers += [_linear(fan_in if i == 0 else width, width, generator), nn.ReLU(), nn.LayerNorm(width)]
    return layers


class GeneratedLinear(nn.Module):
    """A linear layer whose weight and bias a low-rank generator makes from an embedding.

    Attributes:
        factor: Linear(D -> (fan_in + 1) * rank), the first factor U (from the embedding).
        V: [rank, fan_out] the second factor, zero at the start.
    """

    def __init__(self, text_dim: int, fan_in: int, fan_out: int, generator: torch.Generator, rank: int = GATE_RANK):
        super().__init__()
        self.fan_in, self.rank = fan_in, rank
        self.factor = _linear(text_dim, (fan_in + 1) * rank, generator)
        self.V = nn.Parameter(torch.zeros(rank, fan_out))

    def parameters_for(self, text: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(weight [fan_in, fan_out], bias [fan_out])`` generated from ``text`` [D]."""
        matrix = self.factor(text).view(self.fan_in + 1, self.rank) @ self.V
        return matrix[:-1], matrix[-1]

    def forward(self, x: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        """x [P, fan_in] -> [P, fan_out] ``x @ weight + bias``."""
        weight, bias = self.parameters_for(text)
        return torch.addmm(bias, x, weight)


class TextGate(nn.Module):
    """The gates' MLP: GeneratedLinear(W -> W / 8), ReLU, GeneratedLinear(W / 8 -> W)."""

    def __init__(self, width: int, text_dim: int, generator: torch.Generator):
        super().__init__()
        inner = max(width // GATE_REDUCTION, 1)
        self.first = GeneratedLinear(text_dim, width, inner, generator)
        self.second = GeneratedLinear(text_dim, inner, width, generator)

    def forward(self, x: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        """x [P, W], text [D] -> logits [P, W]."""
        return self.second(torch.relu(self.first(x, text)), text)


class TextGates(nn.Module):
    """X-Mesh's text-guided module: the channel gate, then the spatial gate."""

    def __init__(self, width: int, text_dim: int, generator: torch.Generator):
        super().__init__()
        self.channel = TextGate(width, text_dim, generator)
        self.spatial = TextGate(width, text_dim, generator)

    def forward(self, hidden: torch.Tensor, reference: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        """Gate ``hidden`` [P, W] by ``text`` [D]; the channel scale [1, W] is the mean over
        ``reference`` [Q, W] (the points it is taken over, e.g. ``hidden`` itself)."""
        channel = torch.sigmoid(self.channel(reference, text).mean(dim=0, keepdim=True))
        hidden = hidden * channel
        spatial = torch.sigmoid(self.spatial(hidden, text).mean(dim=1, keepdim=True))
        return hidden * spatial


class XMeshField(StyleField):
    """X-Mesh's style field (see the module docstring); the reference's settings shape it as they shape
    :class:`~text2mesh.pipeline.field.network.StyleField` (width, depth, branches, material, displacement).

    Attributes:
        gates: the :class:`TextGates` between the trunk and the branches.
        conditioning: [C, D] buffer, the embeddings that condition the gates.
        vertex_conditions: [V] int64 buffer (only with C > 1), each run vertex's row of ``conditioning``.
        gate_points: [V, 3] buffer, the run's vertices in the stylize frame (the channel gate's points).
    """

    def __init__(self, config: FieldConfig, generator: torch.Generator, ramp_iterations: int, branches: int,
                 heads: torch.Tensor | None, *, conditioning: torch.Tensor, conditions: torch.Tensor | None,
                 points: torch.Tensor):
        """Build the field.

        Args:
            config, generator, ramp_iterations, branches, heads: as :class:`StyleField`'s.
            conditioning: [C, D] float, the conditioning embeddings (row 0 the run's target).
            conditions: [V] int64 each vertex's row (None: row 0 for all; needed with C > 1).
            points: [V, 3] float, the run's vertices in the stylize frame.
        """
        super().__init__(config, generator, ramp_iterations, branches, heads)
        conditioning = torch.as_tensor(conditioning, dtype=torch.float32).detach().cpu()
        if conditioning.ndim != 2 or not len(conditioning):
            raise ConfigError(f"the xmesh field takes conditioning embeddings [C, D], got {tuple(conditioning.shape)}")
        points = torch.as_tensor(points, dtype=torch.float32).detach().cpu()
        self.register_buffer("conditioning", conditioning.clone())
        self.register_buffer("gate_points", points.clone())
        if len(conditioning) > 1:
            if conditions is None or len(conditions) != len(points):
                raise ConfigError(f"the xmesh field has {len(conditioning)} conditioning embeddings and needs each of "
                                  f"its {len(points)} vertices' row")
            self.register_buffer("vertex_conditions", torch.as_tensor(conditions, dtype=torch.int64).cpu().clone())
        self.gates = TextGates(config.width, conditioning.shape[1], generator)

    def _trunk(self, fan_in: int, generator: torch.Generator) -> nn.Sequential:
        return nn.Sequential(*_normed_mlp(fan_in, self.config.width, self.config.depth + 1, generator))

    def _branch(self, outputs: int, generator: torch.Generator) -> nn.Sequential:
        hidden = _normed_mlp(self.config.width, self.config.width, self.config.branch_depth, generator)
        return nn.Sequential(*hidden, _linear(self.config.width, outputs, generator, zero=True))

    def forward(self, positions: torch.Tensor, step: float | None = None,
                heads: torch.Tensor | None = None) -> FieldOutput:
        """The style of each point, as :meth:`StyleField.forward`.

        On the run's own vertices (equal to ``gate_points``) the trunk runs once; elsewhere the
        channel gate is taken over ``gate_points`` (one more trunk pass over them). A field of
        several conditioning rows styles its mesh's vertices only (the row of any other point is
        not defined).

        Raises:
            ConfigError: other points than the run's vertices given to a field of several rows.
        """
        _check_positions(positions)
        heads = self._heads(positions, heads)
        hidden = self.hidden(positions, step)
        points = self.gate_points.to(positions.device, positions.dtype)
        own = positions.shape == points.shape and torch.equal(positions, points)
        reference = hidden if own else self.hidden(points, step)
        rows = self._rows(positions)
        text = self.conditioning.to(positions.device)
        if rows is None:
            return self._outputs(self.gates(hidden, reference, text[0]), heads)
        gated = hidden.new_zeros(hidden.shape)
        reference_rows = self.vertex_conditions.to(positions.device)
        for row in range(len(text)):
            mine = rows == row
            if mine.any():  # a row without vertices (a region another one covers) gates nothing
                gated = gated.index_put((mine,), self.gates(hidden[mine], reference[reference_rows == row], text[row]))
        return self._outputs(gated, heads)

    def _rows(self, positions: torch.Tensor) -> torch.Tensor | None:
        """[V] each point's conditioning row, or None when there is one row."""
        if not hasattr(self, "vertex_conditions"):
            return None
        if positions.shape[0] != len(self.vertex_conditions):
            raise ConfigError(f"this style field is conditioned per region of its mesh's {len(self.vertex_conditions)} "
                              f"vertices; it styles those vertices only, not {positions.shape[0]} other points")
        return self.vertex_conditions.to(positions.device)
