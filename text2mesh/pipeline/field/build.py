"""The style model a run optimises, made from its settings: the reference's field, X-Mesh's, or the
per-vertex ablation (a module of its own, as it names both networks)."""

from __future__ import annotations

import torch
from torch import nn

from text2mesh.errors import ConfigError
from text2mesh.pipeline.field.network import StyleField, VertexStyle
from text2mesh.pipeline.field.xmesh import XMeshField
from text2mesh.pipeline.settings.stylize import FieldConfig

__all__ = ["build_field"]


def build_field(config: FieldConfig, vertices: torch.Tensor, seed: int, iterations: int = 1500,
                branches: int = 1, heads: torch.Tensor | None = None, *, conditioning: torch.Tensor | None = None,
                conditions: torch.Tensor | None = None) -> nn.Module:
    """The style model a run optimises: :class:`StyleField`, X-Mesh's field with ``architecture="xmesh"``
    (:class:`~text2mesh.pipeline.field.xmesh.XMeshField`), or :class:`VertexStyle` with ``field=False``.

    Args:
        config: the field settings.
        vertices: [V, 3] float, the mesh in the stylize frame (its count sizes the per-vertex
            ablation; ``standardize`` takes its statistics).
        seed: seed of the initialisation (CPU generator, so every device starts the same).
        iterations: the run's iteration count, T of the progressive encoding.
        branches, heads: the field's branches and each vertex's (see :class:`StyleField`).
        conditioning: [C, D] float, xmesh only: the embeddings that condition its gates (row 0 the
            run's target); conditions: [V] int64 each vertex's row (needed with C > 1).

    Raises:
        ConfigError: an xmesh field without its conditioning.
    """
    if not config.field:
        return VertexStyle(len(vertices), config)
    generator = torch.Generator().manual_seed(seed)
    if config.architecture == "xmesh":
        if conditioning is None:
            raise ConfigError("the xmesh style field needs its conditioning embeddings (the target's)")
        model = XMeshField(config, generator, iterations, branches, heads, conditioning=conditioning,
                           conditions=conditions, points=torch.as_tensor(vertices))
    else:
        model = StyleField(config, generator, iterations, branches, heads)
    if config.standardize:
        model.standardize_on(torch.as_tensor(vertices))
    return model


