"""The neural style field: a colour and a displacement for every vertex of a mesh.

    position [V, 3] -> (symmetry: |axis|) -> Fourier features [V, 3 + 2K]
        -> shared MLP (depth x Linear(width) + ReLU)
        -> colour branch (branch_depth x Linear(width) + ReLU, Linear(3), tanh)  -> 0.5 + tanh / 2
        -> displacement branch (same, Linear(1), tanh)                            -> max_d * tanh

Both final linear layers start at zero, so at initialisation every colour is exactly 0.5 (gray)
and every displacement exactly 0: the field reproduces the input mesh. Positions are those of the
normalized mesh (unit box). ``--no-field`` replaces the network by free per-vertex parameters
with the same output transforms (:class:`VertexStyle`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from text2mesh.errors import ConfigError
from text2mesh.pipeline.config import FieldConfig

__all__ = ["FieldOutput", "FourierFeatures", "StyleField", "VertexStyle", "build_field", "displace"]

_AXES = {"x": 0, "y": 1, "z": 2}


@dataclass
class FieldOutput:
    """What the field predicts for each vertex.

    Attributes:
        colors: [V, 3] float in [0, 1].
        displacement: [V] float in [-max_displacement, max_displacement], along the vertex normal.
    """

    colors: torch.Tensor
    displacement: torch.Tensor


def _check_positions(positions: torch.Tensor) -> None:
    if not isinstance(positions, torch.Tensor) or positions.ndim != 2 or positions.shape[1] != 3:
        shape = tuple(positions.shape) if isinstance(positions, torch.Tensor) else type(positions).__name__
        raise ConfigError(f"the style field takes vertex positions [V, 3], got {shape}")
    if not positions.is_floating_point():
        raise ConfigError(f"the style field takes float positions, got dtype {positions.dtype}")


def _linear(fan_in: int, fan_out: int, generator: torch.Generator, zero: bool = False) -> nn.Linear:
    """A Linear layer with torch's default initialisation drawn from ``generator`` (or zeros)."""
    layer = nn.Linear(fan_in, fan_out)
    with torch.no_grad():
        if zero:
            layer.weight.zero_()
            layer.bias.zero_()
        else:
            nn.init.kaiming_uniform_(layer.weight, a=math.sqrt(5), generator=generator)
            bound = 1 / math.sqrt(fan_in)
            nn.init.uniform_(layer.bias, -bound, bound, generator=generator)
    return layer


def _mlp(fan_in: int, width: int, depth: int, generator: torch.Generator) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(depth):
        layers += [_linear(fan_in if i == 0 else width, width, generator), nn.ReLU()]
    return nn.Sequential(*layers)


class FourierFeatures(nn.Module):
    """Random Fourier features ``[x, sin(2 pi x B), cos(2 pi x B)]`` with B ~ N(0, sigma^2).

    B is a buffer: it is saved with the weights, so a stored field re-applies exactly.
    """

    def __init__(self, n_frequencies: int, sigma: float, generator: torch.Generator):
        super().__init__()
        self.register_buffer("B", torch.randn(3, n_frequencies, generator=generator) * sigma)

    @property
    def out_features(self) -> int:
        return 3 + 2 * self.B.shape[1]

    def forward(self, positions: torch.Tensor) -> torch.Tensor:
        """positions [V, 3] -> [V, 3 + 2 * n_frequencies]."""
        angles = (2 * math.pi) * (positions @ self.B)
        return torch.cat([positions, torch.sin(angles), torch.cos(angles)], dim=1)


class StyleField(nn.Module):
    """The neural style field of the paper (see the module docstring).

    Attributes:
        encoding: FourierFeatures, or None with ``fourier=False``.
        shared: the shared MLP.
        color_branch: hidden layers + zero-initialised output of the colour, None with geometry_only.
        displacement_branch: the same for the displacement, None with color_only.
    """

    def __init__(self, config: FieldConfig, generator: torch.Generator | None = None):
        """Build the field; ``generator`` (CPU) makes the initialisation reproducible."""
        super().__init__()
        if generator is None:
            generator = torch.Generator().manual_seed(0)
        self.config = config
        self.symmetry_axis = _AXES[config.symmetry] if config.symmetry else None
        self.encoding = FourierFeatures(config.n_frequencies, config.sigma, generator) if config.fourier else None
        fan_in = self.encoding.out_features if self.encoding is not None else 3
        self.shared = _mlp(fan_in, config.width, config.depth, generator)
        self.color_branch = None if config.geometry_only else self._branch(3, generator)
        self.displacement_branch = None if config.color_only else self._branch(1, generator)

    def _branch(self, outputs: int, generator: torch.Generator) -> nn.Sequential:
        hidden = _mlp(self.config.width, self.config.width, self.config.branch_depth, generator)
        return nn.Sequential(*hidden, _linear(self.config.width, outputs, generator, zero=True))

    def forward(self, positions: torch.Tensor) -> FieldOutput:
        """positions [V, 3] float (normalized mesh) -> FieldOutput (colors [V, 3], displacement [V])."""
        _check_positions(positions)
        if self.symmetry_axis is not None:
            mirrored = positions.clone()
            mirrored[:, self.symmetry_axis] = positions[:, self.symmetry_axis].abs()
            positions = mirrored
        features = self.encoding(positions) if self.encoding is not None else positions
        hidden = self.shared(features)
        count = positions.shape[0]
        if self.color_branch is not None:
            colors = 0.5 + torch.tanh(self.color_branch(hidden)) / 2
        else:
            colors = positions.new_full((count, 3), 0.5)
        if self.displacement_branch is not None:
            displacement = self.config.max_displacement * torch.tanh(self.displacement_branch(hidden)[:, 0])
        else:
            displacement = positions.new_zeros(count)
        return FieldOutput(colors=colors, displacement=displacement)


class VertexStyle(nn.Module):
    """The ``--no-field`` ablation: a free colour and displacement per vertex, same output range."""

    def __init__(self, n_vertices: int, config: FieldConfig):
        super().__init__()
        if n_vertices <= 0:
            raise ConfigError(f"a per-vertex style needs at least one vertex, got {n_vertices}")
        self.config = config
        self.color_logits = None if config.geometry_only else nn.Parameter(torch.zeros(n_vertices, 3))
        self.displacement_logits = None if config.color_only else nn.Parameter(torch.zeros(n_vertices))

    def forward(self, positions: torch.Tensor) -> FieldOutput:
        """positions [V, 3] (only their count is used) -> FieldOutput."""
        _check_positions(positions)
        count = positions.shape[0]
        size = self.color_logits.shape[0] if self.color_logits is not None else self.displacement_logits.shape[0]
        if count != size:
            raise ConfigError(f"this per-vertex style was made for {size} vertices, the mesh has {count}")
        if self.color_logits is not None:
            colors = 0.5 + torch.tanh(self.color_logits) / 2
        else:
            colors = positions.new_full((count, 3), 0.5)
        if self.displacement_logits is not None:
            displacement = self.config.max_displacement * torch.tanh(self.displacement_logits)
        else:
            displacement = positions.new_zeros(count)
        return FieldOutput(colors=colors, displacement=displacement)


def build_field(config: FieldConfig, n_vertices: int, seed: int) -> nn.Module:
    """The style model a run optimises: :class:`StyleField`, or :class:`VertexStyle` with ``field=False``.

    Args:
        config: the field settings.
        n_vertices: vertex count of the mesh (used by the per-vertex ablation).
        seed: seed of the initialisation (CPU generator, so every device starts the same).
    """
    if config.field:
        return StyleField(config, torch.Generator().manual_seed(seed))
    return VertexStyle(n_vertices, config)


def displace(vertices: torch.Tensor, normals: torch.Tensor, displacement: torch.Tensor) -> torch.Tensor:
    """Move each vertex along its normal.

    Args:
        vertices: [V, 3] float.
        normals: [V, 3] float, unit length.
        displacement: [V] float.

    Returns:
        [V, 3] ``vertices + displacement[:, None] * normals``.
    """
    if vertices.shape != normals.shape or vertices.ndim != 2 or displacement.shape != vertices.shape[:1]:
        raise ConfigError(
            f"displace takes vertices [V, 3], normals [V, 3] and displacement [V], got "
            f"{tuple(vertices.shape)}, {tuple(normals.shape)}, {tuple(displacement.shape)}"
        )
    return vertices + displacement[:, None] * normals
