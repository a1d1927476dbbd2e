"""The neural style field: a colour and a displacement for every vertex of a mesh.

    position [V, 3] -> (symmetry: |axis|) -> (standardize: z-score) -> Fourier features [V, 3 + 2K]
        -> (progressive: frequency k scaled by alpha_k(t))
        -> shared MLP (Linear(3 + 2K -> width) + ReLU, then depth x Linear(width) + ReLU)
        -> colour branch (branch_depth x Linear(width) + ReLU, Linear(3), tanh)  -> 0.5 + tanh / 2
           (``--material pbr``: Linear(5), the base colour so, then roughness and metallic by a sigmoid)
        -> displacement branch (same, Linear(1), tanh)                            -> max_d * tanh
           (``--displacement free``: Linear(3), a free 3-vector, ``max_d / sqrt(3) * tanh`` per axis)

Both final linear layers start at zero, so at initialisation every colour is exactly 0.5 (gray)
and every displacement exactly 0: the field reproduces the input mesh. With ``--material pbr`` the
same zero start gives every vertex roughness :data:`START_ROUGHNESS` and metallic
:data:`START_METALLIC`, a plain dielectric. The material shares the colour branch (two more outputs of
its last layer): it is part of the appearance the colour term shapes, and costs the iteration nothing. Positions are those of the
mesh in the stylize frame (the unit sphere about its vertex mean by default), before any
displacement. ``--no-field`` replaces the network by free per-vertex parameters with the same
output transforms (:class:`VertexStyle`). ``--field xmesh`` is X-Mesh's text-conditioned variant of
this network (:mod:`text2mesh.pipeline.field.xmesh`); :func:`~text2mesh.pipeline.field.build.build_field`
makes the one a run asks for.

Progressive encoding (the reference implementation's, on by default): at step ``t`` (0 at the
first iteration) of a run of ``T`` iterations, frequency ``k`` of ``K`` is scaled by
``alpha_k(t) = clamp((t - tau k) / tau, 0, 1)`` with ``tau = 2K / T``, the same factor for its sine
and its cosine; the raw coordinates always pass. ``T`` is stored with the weights, so a resumed or
extended run continues the same ramp.

"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from text2mesh.errors import ConfigError
from text2mesh.io.colors import GRAY
from text2mesh.pipeline.render.shading import Material
from text2mesh.pipeline.settings.stylize import FieldConfig, StylizeConfig

__all__ = ["FieldOutput", "START_ROUGHNESS", "START_METALLIC", "material_from_raw", "uniform_material", "FourierFeatures", "StyleField", "VertexStyle", "progressive_weights",
           "region_branches", "displacement_outputs", "displacement_from_raw"]

_AXES = {"x": 0, "y": 1, "z": 2}

START_ROUGHNESS = 0.7
"""The roughness of every vertex before training (``--material pbr``): a matte dielectric."""
START_METALLIC = 0.02
"""The metallic of every vertex before training: near 0, a dielectric (a sigmoid never reaches 0)."""
_ROUGHNESS_SHIFT = math.log(START_ROUGHNESS / (1 - START_ROUGHNESS))
_METALLIC_SHIFT = math.log(START_METALLIC / (1 - START_METALLIC))


@dataclass
class FieldOutput:
    """What the field predicts for each vertex.

    Attributes:
        colors: [V, 3] float in [0, 1] (the base colour with a material).
        displacement: [V] float in [-max_displacement, max_displacement], along the vertex normal;
            with ``--displacement free`` [V, 3], a free offset of length at most max_displacement.
        roughness: [V] float in (0, 1), or None without a material (``--material diffuse``).
        metallic: [V] float in (0, 1), or None without a material.
    """

    colors: torch.Tensor
    displacement: torch.Tensor
    roughness: torch.Tensor | None = None
    metallic: torch.Tensor | None = None

    @property
    def has_material(self) -> bool:
        return self.roughness is not None

    @property
    def material(self) -> Material | None:
        """The renderer's :class:`~text2mesh.pipeline.render.shading.Material` of this output, or None."""
        return None if self.roughness is None else Material(self.roughness, self.metallic)

    def take(self, index: torch.Tensor) -> FieldOutput:
        """The outputs of the vertices ``index`` [V'] int64 names, e.g. each vertex's weld group
        (split seam copies then get exactly their group's colour and displacement)."""
        return self.apply(lambda values: values[index])

    def apply(self, function) -> FieldOutput:
        """This output with ``function`` applied to each of its tensors (None stays None)."""
        return FieldOutput(*(None if t is None else function(t)
                             for t in (self.colors, self.displacement, self.roughness, self.metallic)))

    def tensors(self) -> tuple[torch.Tensor, ...]:
        """The output's tensors, the material's last where there is one."""
        return tuple(t for t in (self.colors, self.displacement, self.roughness, self.metallic) if t is not None)


def uniform_material(count: int, device=None) -> Material:
    """The field's starting material on ``count`` vertices: a plain dielectric (e.g. for target meshes)."""
    return Material(torch.full((count,), START_ROUGHNESS, device=device), torch.full((count,), START_METALLIC, device=device))


def material_from_raw(raw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Roughness and metallic [V] from the colour branch's two material outputs ``raw`` [V, 2] (0: the start values)."""
    return torch.sigmoid(raw[:, 0] + _ROUGHNESS_SHIFT), torch.sigmoid(raw[:, 1] + _METALLIC_SHIFT)


def displacement_outputs(config: FieldConfig) -> int:
    """Outputs of the displacement branch's last layer: 1 along the normal, 3 for a free offset."""
    return 3 if config.displacement == "free" else 1


def displacement_from_raw(raw: torch.Tensor, config: FieldConfig) -> torch.Tensor:
    """The displacement of the branch's raw output ``raw`` [V, 1] or [V, 3] (0 gives 0).

    Returns:
        [V] ``max_d * tanh`` along the normal, or [V, 3] ``max_d / sqrt(3) * tanh`` per axis (X-Mesh's
        bound: the offset is at most max_d long, as far as the normal one can go).
    """
    if config.displacement == "free":
        return (config.max_displacement / math.sqrt(3)) * torch.tanh(raw)
    return config.max_displacement * torch.tanh(raw[:, 0])


def zero_displacement(count: int, config: FieldConfig, like: torch.Tensor) -> torch.Tensor:
    """The displacement of ``count`` unmoved vertices: [count] or, free, [count, 3] zeros."""
    return like.new_zeros((count, 3) if config.displacement == "free" else (count,))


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
    """``depth`` layers Linear + ReLU, the first from ``fan_in``."""
    layers: list[nn.Module] = []
    for i in range(depth):
        layers += [_linear(fan_in if i == 0 else width, width, generator), nn.ReLU()]
    return nn.Sequential(*layers)


def progressive_weights(step: float, n_frequencies: int, ramp_iterations: int) -> torch.Tensor:
    """The progressive encoding's factor of each frequency at ``step``.

    Args:
        step: iterations done before this one (0 at the first iteration).
        n_frequencies: K.
        ramp_iterations: T, the run's iteration count (``tau = 2K / T``).

    Returns:
        [K] float32 ``clamp((step - tau k) / tau, 0, 1)`` for k = 0..K-1.
    """
    tau = 2 * n_frequencies / ramp_iterations
    k = torch.arange(n_frequencies, dtype=torch.float64)
    return ((step - tau * k) / tau).clamp(0, 1).float()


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

    def forward(self, positions: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
        """positions [V, 3] -> [V, 3 + 2 * n_frequencies]; ``weights`` [K] scale each frequency's pair."""
        angles = (2 * math.pi) * (positions @ self.B)
        sin, cos = torch.sin(angles), torch.cos(angles)
        if weights is not None:
            weights = weights.to(device=positions.device, dtype=positions.dtype)
            sin, cos = sin * weights, cos * weights
        return torch.cat([positions, sin, cos], dim=1)


class StyleField(nn.Module):
    """The neural style field of the paper (see the module docstring).

    Attributes:
        encoding: FourierFeatures, or None with ``fourier=False``.
        shared: the shared MLP.
        color_branch: hidden layers + zero-initialised output of the colour, None with geometry_only.
        displacement_branch: the same for the displacement, None with color_only.
    """

    def __init__(self, config: FieldConfig, generator: torch.Generator | None = None, ramp_iterations: int = 1500,
                 branches: int = 1, heads: torch.Tensor | None = None):
        """Build the field.

        Args:
            config: the field settings.
            generator: CPU generator that makes the initialisation reproducible.
            ramp_iterations: T of the progressive encoding (the run's iteration count).
            branches: colour and displacement branches over the shared trunk: one, or one per
                region of a ``--region`` run plus one for the rest (made after the first, which
                keeps the initialisation of a run without regions).
            heads: [V] int64, with several branches, the branch of each vertex of the run's mesh
                (a buffer: saved with the weights; None: zeros, for a field loaded from them).
        """
        super().__init__()
        if generator is None:
            generator = torch.Generator().manual_seed(0)
        self.config = config
        self.symmetry_axis = _AXES[config.symmetry] if config.symmetry else None
        self.encoding = FourierFeatures(config.n_frequencies, config.sigma, generator) if config.fourier else None
        # saved with the weights: the ramp of a resumed run, and the standardization of a re-applied style
        self.register_buffer("ramp_iterations", torch.tensor(max(int(ramp_iterations), 1)))
        self.register_buffer("input_shift", torch.zeros(3))
        self.register_buffer("input_scale", torch.ones(3))
        fan_in = self.encoding.out_features if self.encoding is not None else 3
        # the input layer plus ``depth`` hidden layers, as the reference's shared trunk
        self.shared = self._trunk(fan_in, generator)
        self.color_outputs = 5 if config.material == "pbr" else 3  # pbr: base colour, roughness, metallic
        moves = displacement_outputs(config)
        self.color_branch = None if config.geometry_only else self._branch(self.color_outputs, generator)
        self.displacement_branch = None if config.color_only else self._branch(moves, generator)
        extra = range(max(int(branches), 1) - 1)
        if len(extra):
            self.register_buffer("vertex_heads", torch.zeros(0, dtype=torch.int64) if heads is None
                                 else torch.as_tensor(heads, dtype=torch.int64).cpu().clone())
        self.region_color_branches = nn.ModuleList(
            [] if self.color_branch is None else [self._branch(self.color_outputs, generator) for _ in extra])
        self.region_displacement_branches = nn.ModuleList(
            [] if self.displacement_branch is None else [self._branch(moves, generator) for _ in extra])

    @staticmethod
    def _by_head(branch: nn.Module, others: nn.ModuleList, hidden: torch.Tensor,
                 heads: torch.Tensor | None) -> torch.Tensor:
        """``branch(hidden)``, the rows of head k > 0 (``heads`` [V] int64) from ``others[k - 1]``."""
        out = branch(hidden)
        if heads is None or not len(others):
            return out
        out = out.clone()
        for k, other in enumerate(others, start=1):
            rows = heads == k
            out[rows] = other(hidden[rows])
        return out

    def _trunk(self, fan_in: int, generator: torch.Generator) -> nn.Sequential:
        return _mlp(fan_in, self.config.width, self.config.depth + 1, generator)

    def _branch(self, outputs: int, generator: torch.Generator) -> nn.Sequential:
        hidden = _mlp(self.config.width, self.config.width, self.config.branch_depth, generator)
        return nn.Sequential(*hidden, _linear(self.config.width, outputs, generator, zero=True))

    def field_input(self, positions: torch.Tensor) -> torch.Tensor:
        """[V, 3] positions as the network sees them: mirrored (symmetry), then standardized."""
        if self.symmetry_axis is not None:
            mirrored = positions.clone()
            mirrored[:, self.symmetry_axis] = positions[:, self.symmetry_axis].abs()
            positions = mirrored
        return (positions - self.input_shift.to(positions.dtype)) / self.input_scale.to(positions.dtype)

    def standardize_on(self, positions: torch.Tensor) -> None:
        """Fix the z-score of ``--standardize`` to the mean and std of ``positions`` [V, 3]."""
        with torch.no_grad():
            self.input_shift.zero_()
            self.input_scale.fill_(1.0)
            mirrored = self.field_input(positions.to(self.input_shift.device, torch.float32))
            std = mirrored.std(dim=0) if len(mirrored) > 1 else torch.ones(3)
            self.input_shift.copy_(mirrored.mean(dim=0))
            self.input_scale.copy_(torch.where(std > 0, std, torch.ones_like(std)))  # a flat axis stays as it is

    def forward(self, positions: torch.Tensor, step: float | None = None,
                heads: torch.Tensor | None = None) -> FieldOutput:
        """The style of each vertex.

        Args:
            positions: [V, 3] float, the vertices in the stylize frame (undisplaced).
            step: iterations done (progressive encoding); None: every frequency fully open.
            heads: [V] int64, the branch of each position (0: the first; k: region k's); None:
                the field's own ``vertex_heads`` (a field of several branches takes only its mesh's
                vertices), else the first branch for all.

        Returns:
            FieldOutput (colors [V, 3], displacement [V]; roughness, metallic [V] with a material).
        """
        _check_positions(positions)
        heads = self._heads(positions, heads)
        return self._outputs(self.hidden(positions, step), heads)

    def _heads(self, positions: torch.Tensor, heads: torch.Tensor | None) -> torch.Tensor | None:
        """``heads``, or the field's own ``vertex_heads`` for its mesh's vertices (see :meth:`forward`)."""
        if heads is None and hasattr(self, "vertex_heads"):
            if positions.shape[0] != len(self.vertex_heads):
                raise ConfigError(f"this style field has one branch per region of its mesh's {len(self.vertex_heads)} "
                                  f"vertices; it styles those vertices only, not {positions.shape[0]} other points")
            heads = self.vertex_heads.to(positions.device)
        return heads

    def hidden(self, positions: torch.Tensor, step: float | None = None) -> torch.Tensor:
        """[V, width] the shared trunk's output at ``positions`` [V, 3] (mirrored, standardized, encoded)."""
        positions = self.field_input(positions)
        weights = None
        if self.encoding is not None and self.config.progressive and step is not None:
            weights = progressive_weights(step, self.config.n_frequencies, int(self.ramp_iterations))
        features = self.encoding(positions, weights) if self.encoding is not None else positions
        return self.shared(features)

    def _outputs(self, hidden: torch.Tensor, heads: torch.Tensor | None) -> FieldOutput:
        """The branches' FieldOutput of the trunk's ``hidden`` [V, width] (``heads`` [V] or None)."""
        count = hidden.shape[0]
        roughness = metallic = None
        if self.color_branch is not None:
            raw = self._by_head(self.color_branch, self.region_color_branches, hidden, heads)
            colors = 0.5 + torch.tanh(raw[:, :3] if self.color_outputs > 3 else raw) / 2
            if self.color_outputs > 3:
                roughness, metallic = material_from_raw(raw[:, 3:])
        else:
            colors = hidden.new_full((count, 3), GRAY)
        if self.displacement_branch is not None:
            raw = self._by_head(self.displacement_branch, self.region_displacement_branches, hidden, heads)
            displacement = displacement_from_raw(raw, self.config)
        else:
            displacement = zero_displacement(count, self.config, hidden)
        return FieldOutput(colors, displacement, roughness, metallic)


class VertexStyle(nn.Module):
    """The ``--no-field`` ablation: a free colour and displacement per vertex, same output range."""

    def __init__(self, n_vertices: int, config: FieldConfig):
        super().__init__()
        if n_vertices <= 0:
            raise ConfigError(f"a per-vertex style needs at least one vertex, got {n_vertices}")
        self.config = config
        self.color_logits = None if config.geometry_only else nn.Parameter(torch.zeros(n_vertices, 3))
        # [V] along the normal (the layout earlier runs saved), [V, 3] free
        shape = (n_vertices, 3) if config.displacement == "free" else (n_vertices,)
        self.displacement_logits = None if config.color_only else nn.Parameter(torch.zeros(shape))
        self.material_logits = (nn.Parameter(torch.zeros(n_vertices, 2)) if config.material == "pbr"
                                and self.color_logits is not None else None)

    def forward(self, positions: torch.Tensor, step: float | None = None,
                heads: torch.Tensor | None = None) -> FieldOutput:
        """positions [V, 3] (only their count is used) -> FieldOutput; ``step`` and ``heads`` are
        ignored (every vertex is free already)."""
        _check_positions(positions)
        count = positions.shape[0]
        size = self.color_logits.shape[0] if self.color_logits is not None else self.displacement_logits.shape[0]
        if count != size:
            raise ConfigError(f"this per-vertex style was made for {size} vertices, the mesh has {count}")
        if self.color_logits is not None:
            colors = 0.5 + torch.tanh(self.color_logits) / 2
        else:
            colors = positions.new_full((count, 3), GRAY)
        if self.displacement_logits is not None:
            logits = self.displacement_logits
            displacement = displacement_from_raw(logits if logits.dim() == 2 else logits[:, None], self.config)
        else:
            displacement = zero_displacement(count, self.config, positions)
        roughness, metallic = (None, None) if self.material_logits is None else material_from_raw(self.material_logits)
        return FieldOutput(colors, displacement, roughness, metallic)


def region_branches(config: StylizeConfig) -> int:
    """How many colour and displacement branches the run's style field has (one per region and the rest)."""
    return len(config.regions) + 1 if config.regions and config.region_heads else 1
