"""What a run is stylized toward: texts, images and meshes (the paper's target modalities).

Texts and images are embedded once. A mesh target has no fixed embedding: per the paper, its
target in an iteration is the average embedding of its renders from the views drawn for the
source in that iteration, through the same augmentation draw as the source renders it is compared
with; it is recomputed every iteration, without gradient. A target mesh is framed as the source is
(its own unit sphere in the default frame) and rendered with its own vertex colours, or plain gray
when its file has none or with ``--target-gray``. The displacement term, which sees the source in
plain gray, sees the target mesh in plain gray too. Several targets of any kinds sum their
similarities in the loss.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from text2mesh.encoders import encode_image_file
from text2mesh.encoders.images import read_image_file
from text2mesh.io import load_mesh
from text2mesh.pipeline.settings.stylize import StylizeConfig

__all__ = ["TargetMesh", "Targets", "read_target_meshes", "embed_targets", "check_target_files",
           "mesh_target_name"]


@dataclass
class TargetMesh:
    """A mesh to stylize toward.

    Attributes:
        name: "mesh: <file>", as the log, config.json and the final score name it.
        vertices: [V, 3] float32 positions in the stylize frame, on the run's device.
        faces: [F, 3] int64.
        colors: [V, 3] float32 in [0, 1], or None to render it plain gray.
    """

    name: str
    vertices: torch.Tensor
    faces: torch.Tensor
    colors: torch.Tensor | None


@dataclass
class Targets:
    """The targets of a run.

    Attributes:
        embeddings: [T, D] float32 embeddings of the text and image targets of the full term
            (T may be 0 when only meshes are given).
        geometry: [T', D] embeddings the local and displacement terms compare with instead
            (``--geometry-prompt``), or None.
        names: T names ("text: ...", "image: ...").
        meshes: the mesh targets.
    """

    embeddings: torch.Tensor
    geometry: torch.Tensor | None
    names: tuple[str, ...]
    meshes: tuple[TargetMesh, ...]


def mesh_target_name(path: str) -> str:
    return f"mesh: {path}"


def read_target_meshes(config: StylizeConfig, device: torch.device) -> tuple[TargetMesh, ...]:
    """Load ``config.target_meshes`` into the stylize frame (before the slow encoder load, so a bad
    file fails first, with the same one-line errors as the source mesh)."""
    meshes = []
    for path in config.target_meshes:
        mesh = load_mesh(path, max_faces=config.max_faces, frame=config.frame)
        colors = None if config.target_gray or mesh.colors is None else torch.as_tensor(mesh.colors, device=device)
        meshes.append(TargetMesh(mesh_target_name(path), torch.as_tensor(mesh.vertices, dtype=torch.float32, device=device),
                                 torch.as_tensor(mesh.faces, dtype=torch.int64, device=device),
                                 None if colors is None else colors.float()))
    return tuple(meshes)


def check_target_files(config: StylizeConfig) -> None:
    """Fail on an unreadable target image before the slow encoder load."""
    if config.image is not None:
        read_image_file(config.image, 8)


def embed_targets(encoder, config: StylizeConfig, meshes: tuple[TargetMesh, ...]) -> Targets:
    """Embed the text and image targets once; the mesh targets are embedded per iteration."""
    texts, images, names = [], [], []
    if config.prompt is not None:
        texts.append(encoder.encode_text([config.prompt]))
        names.append(f"text: {config.prompt}")
    if config.image is not None:
        images.append(encode_image_file(encoder, config.image))
        names.append(f"image: {config.image}")
    fixed = [e.float() for e in texts + images]
    embeddings = torch.cat(fixed) if fixed else torch.zeros(0, encoder.embed_dim)
    geometry = None
    if config.geometry_prompt is not None:
        geometry = torch.cat([encoder.encode_text([config.geometry_prompt]).float()] + [e.float() for e in images])
    return Targets(embeddings, geometry, tuple(names), meshes)
