"""Scores of a finished mesh: the run's clean final score, and ``evaluate``'s multi-view score.

The final score says how well the result matches each target, without augmentation.

The per-iteration similarities of the log are measured on augmented renders from random views,
so they are noisy and depend on the recipe. This score renders the stylized mesh from a fixed ring
of views at the anchor's elevation (the anchor first, then evenly spaced azimuths) and reports the
cosine of the view-averaged embedding with each target: the number to compare runs by. A mesh
target's embedding is the average embedding of its own renders from the same ring. A material is
shaded under the fixed studio rig (:func:`~text2mesh.pipeline.render.lights.studio_rig`), the
lights a run records.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from text2mesh.pipeline.render.cameras import Cameras, look_at_cameras
from text2mesh.pipeline.field.network import uniform_material
from text2mesh.pipeline.render.lights import LightRig
from text2mesh.pipeline.render.shading import Material, render
from text2mesh.pipeline.render.views import turntable_views
from text2mesh.pipeline.train.losses import view_averaged_similarity
from text2mesh.pipeline.train.regions import framed

__all__ = ["FinalScore", "final_score", "region_scores", "RING_VIEWS", "EVAL_AZIMUTHS", "EVAL_ELEVATIONS", "evaluation_views",
           "multiview_score"]

RING_VIEWS = 8
"""Views of the ring: the anchor and 7 more at 45-degree steps of azimuth."""


@dataclass
class FinalScore:
    """Scores of the finished result.

    Attributes:
        targets: target name -> cosine similarity of the view-averaged embedding.
        views: the (azimuth, elevation) views in degrees.
        regions: region name -> the same score of its prompt, from the ring of views around its
            anchor framed on it (empty without regions).
    """

    targets: dict[str, float]
    views: list[tuple[float, float]]
    regions: dict[str, float] = field(default_factory=dict)

    @property
    def mean(self) -> float:
        """The mean over the targets and the regions."""
        values = [*self.targets.values(), *self.regions.values()]
        return sum(values) / len(values)

    def to_json(self) -> dict:
        data = {"targets": self.targets, "mean": self.mean, "views": [list(v) for v in self.views],
                "augmentation": None}
        return {**data, "regions": self.regions} if self.regions else data


def _view_embeddings(vertices: torch.Tensor, faces: torch.Tensor, colors: torch.Tensor | None, encoder, *,
                     cameras: Cameras, size: int, background, material: Material | None = None,
                     lights: LightRig | None = None) -> torch.Tensor:
    """``[N, D]`` the encoder's embeddings of the mesh's renders through ``cameras`` (no gradient)."""
    images = render(vertices, faces, cameras, size, colors, background, material=material,
                    lights=lights).image.permute(0, 3, 1, 2)
    return encoder.encode_image(images.to(encoder.device))


def final_score(vertices: torch.Tensor, faces: torch.Tensor, colors: torch.Tensor | None, encoder, *,
                targets: torch.Tensor, names, anchor: tuple[float, float], image_size: int,
                camera_distance: float = 2.0, background=(1.0, 1.0, 1.0), target_meshes=(),
                material: Material | None = None) -> FinalScore:
    """Score a stylized mesh against its targets from a fixed ring of views.

    Args:
        vertices: [V, 3] float, the stylized mesh in the stylize frame.
        faces: [F, 3] int64.
        colors: [V, 3] float in [0, 1], or None for plain gray.
        encoder: the run's encoder (``encode_image`` of [B, 3, S, S] images in [0, 1]).
        targets: [T, D] target embeddings.
        names: T target names.
        anchor: (azimuth, elevation) in degrees.
        image_size: render size S.
        camera_distance: distance of the cameras from the origin.
        background: the renders' background colour.
        target_meshes: :class:`~text2mesh.pipeline.train.targets.TargetMesh` targets, scored after ``targets``
            (with a material, in the field's starting material, as in training).
        material: the mesh's roughness and metallic (``colors`` its base colour), or None (diffuse).
    """
    views = turntable_views(anchor, RING_VIEWS)
    with torch.no_grad():
        cameras = look_at_cameras(views.azimuth, views.elevation, camera_distance, device=vertices.device)

        def embedded(mesh_vertices, mesh_faces, mesh_colors, mesh_material):
            return _view_embeddings(mesh_vertices, mesh_faces, mesh_colors, encoder, cameras=cameras, size=image_size,
                                    background=background, material=mesh_material).float()

        goals = [targets.float()] + [
            embedded(t.vertices, t.faces, t.colors, None if material is None
                     else uniform_material(len(t.vertices), t.vertices.device)).mean(dim=0, keepdim=True)
            for t in target_meshes]
        similarity = view_averaged_similarity(embedded(vertices, faces, colors, material), torch.cat(goals))
        names = list(names) + [t.name for t in target_meshes]
    degrees = [(round(float(a), 4), round(float(e), 4))
               for a, e in zip(torch.rad2deg(views.azimuth), torch.rad2deg(views.elevation))]
    return FinalScore({name: float(s) for name, s in zip(names, similarity)}, degrees)


def region_scores(vertices: torch.Tensor, faces: torch.Tensor, colors: torch.Tensor | None, encoder, regions, *,
                  image_size: int, camera_distance: float = 2.0, background=(1.0, 1.0, 1.0),
                  material: Material | None = None) -> dict[str, float]:
    """Each region's :func:`final_score` of its prompt, from the ring around its anchor framed on it.

    Args:
        vertices: [V, 3] float, the stylized mesh in the stylize frame.
        faces, colors, encoder, image_size, camera_distance, background, material: as :func:`final_score`.
        regions: the run's :class:`~text2mesh.pipeline.train.regions.Region` list.

    Returns:
        Region name -> cosine similarity.
    """
    return {region.name: final_score(framed(vertices, region), faces, colors, encoder, targets=region.targets,
                                     names=["region"], anchor=region.anchor, image_size=image_size,
                                     camera_distance=camera_distance, background=background,
                                     material=material).targets["region"]
            for region in regions}


EVAL_AZIMUTHS = tuple(45.0 * k for k in range(8))
EVAL_ELEVATIONS = (-30.0, 0.0, 30.0)
"""The 24 views of ``evaluate``'s multi-view score (MES): 8 azimuths at each of 3 elevations, in degrees."""


def evaluation_views() -> tuple[torch.Tensor, torch.Tensor]:
    """The 24 views ``(azimuth [24], elevation [24])`` in radians, elevation-major."""
    elevation, azimuth = torch.meshgrid(torch.tensor(EVAL_ELEVATIONS), torch.tensor(EVAL_AZIMUTHS), indexing="ij")
    return torch.deg2rad(azimuth.reshape(-1)), torch.deg2rad(elevation.reshape(-1))


def multiview_score(vertices: torch.Tensor, faces: torch.Tensor, colors: torch.Tensor | None, encoder, prompt: str, *,
                    camera_distance: float = 2.0, background=(1.0, 1.0, 1.0),
                    material: Material | None = None, lights: LightRig | None = None) -> tuple[float, list[float]]:
    """MES and the per-view cosines of a mesh (in its stylize frame) against ``prompt`` (``material``: as
    :func:`final_score`, shaded under ``lights``, by default the studio rig)."""
    azimuth, elevation = evaluation_views()
    cameras = look_at_cameras(azimuth, elevation, camera_distance, device=vertices.device)
    with torch.no_grad():
        embeddings = _view_embeddings(vertices, faces, colors, encoder, cameras=cameras, size=encoder.image_size,
                                      background=background, material=material, lights=lights)
        image = torch.nn.functional.normalize(embeddings, dim=-1)
        text = torch.nn.functional.normalize(encoder.encode_text([prompt]), dim=-1)
    cosines = (image @ text.T)[:, 0].cpu()
    return 100 * float(cosines.mean()), [float(c) for c in cosines]
