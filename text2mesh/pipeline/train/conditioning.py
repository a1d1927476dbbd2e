"""What conditions the gates of a ``--field xmesh`` run: one embedding per target, computed once.

X-Mesh conditions its field on the CLIP text embedding of its one prompt (raw, not normalized).
Here row 0 of the conditioning is the run's own target: its prompt's text embedding, else its
image's embedding, else the mean embedding of its first target mesh's renders from the ring of
views the final score uses (the anchor and every 45 degrees of azimuth at its elevation,
unaugmented: the mesh target has no fixed embedding in training, so the conditioning takes its
look from all around once). With ``--region``, row k is region k's prompt and each vertex takes the
row of its region (a run of regions alone gives the vertices outside them the first region's
prompt). The rows are the guiding encoder's, at its width (512 for ViT-B-32).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from text2mesh.pipeline.render.cameras import look_at_cameras
from text2mesh.pipeline.render.shading import render
from text2mesh.pipeline.render.views import turntable_views
from text2mesh.pipeline.settings.stylize import StylizeConfig
from text2mesh.pipeline.train.regions import Region
from text2mesh.pipeline.train.targets import TargetMesh

__all__ = ["Conditioning", "field_conditioning", "MESH_TARGET_VIEWS"]

MESH_TARGET_VIEWS = 8
"""Views of a mesh target's conditioning renders (the final score's ring)."""


@dataclass
class Conditioning:
    """The gates' conditioning.

    Attributes:
        embeddings: [C, D] float32 on the CPU, row 0 the run's target, row k region k's prompt.
        rows: [V] int64 on the run's device, each vertex's row (None: one row).
        source: what row 0 is ("text: ...", "image: ...", "mesh: ..."), for the record.
    """

    embeddings: torch.Tensor
    rows: torch.Tensor | None
    source: str


def _mesh_embedding(target: TargetMesh, encoder, config: StylizeConfig, anchor, size: int) -> torch.Tensor:
    """[1, D] the mean embedding of ``target``'s renders from the ring around ``anchor``."""
    views = turntable_views(anchor, MESH_TARGET_VIEWS)
    with torch.no_grad():
        cameras = look_at_cameras(views.azimuth, views.elevation, config.views.camera_distance,
                                  device=target.vertices.device)
        images = render(target.vertices, target.faces, cameras, size, target.colors,
                        config.views.background).image.permute(0, 3, 1, 2)
        return encoder.encode_image(images.to(encoder.device)).float().mean(dim=0, keepdim=True)


def field_conditioning(config: StylizeConfig, encoder, targets: torch.Tensor, names, target_meshes, *,
                       regions: tuple[Region, ...], owners: torch.Tensor | None, anchor, size: int) -> Conditioning:
    """The conditioning of an xmesh run (computed once, in the scene).

    Args:
        config: the run's settings.
        encoder: the guiding encoder.
        targets: [T, D] the run's text and image target embeddings (prompt first); names: their names.
        target_meshes: the mesh targets.
        regions: the run's regions (their ``targets`` [1, D] are their prompts' embeddings).
        owners: [V] int64 each vertex's region (0 the rest), or None without regions.
        anchor: (azimuth, elevation) in degrees of the run; size: the renders' side.
    """
    if len(targets):
        first, source = targets[:1].float(), names[0]
    elif target_meshes:
        first, source = _mesh_embedding(target_meshes[0], encoder, config, anchor, size), target_meshes[0].name
    else:  # regions alone: the faces outside them take the first region's prompt
        first, source = regions[0].targets.float(), f"text: {regions[0].prompt}"
    rows = [first.cpu()] + [region.targets.float().cpu() for region in regions]
    return Conditioning(torch.cat(rows), owners if regions else None, source)
