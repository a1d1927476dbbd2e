"""Re-apply a finished run's style field to another mesh of the same object (``cli.py apply``).

The field is a function of position in the run's stylize frame, so it can be evaluated on any
vertices placed in that frame: a remeshed or subdivided version of the source, or part of it. The
target mesh is mapped through the *source's* normalization (recorded in the run's settings), given
the field's colours and displacements along its own normals, and re-fitted by the similarity that
re-fitted the source at the end of its run; applied to the source mesh itself this reproduces the
run's own exported mesh.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import warnings
from pathlib import Path

import numpy as np
import torch

from text2mesh.errors import ConfigError
from text2mesh.io import load_mesh
from text2mesh.io.images import save_png
from text2mesh.io.mesh import Mesh
from text2mesh.pipeline.outputs.meshes import save_meshes
from text2mesh.pipeline.outputs.textured import texture_style
from text2mesh.pipeline.render.preview import anchor_preview
from text2mesh.pipeline.render.shading import Material
from text2mesh.pipeline.run.claim import OutputFolder, existing_files
from text2mesh.pipeline.field.displacement import displace, normal_component
from text2mesh.pipeline.run.folders import ApplyFolder, load_field
from text2mesh.pipeline.run.logs import write_json
from text2mesh.pipeline.settings.stylize import check_texture_size

__all__ = ["StyledMesh", "ApplyResult", "apply_style", "apply_run", "FRAME_TOLERANCE"]

_log = logging.getLogger(__name__)

FRAME_TOLERANCE = 0.15
"""A target whose own bounding sphere (in the source's frame) is off-centre or off-size by more
than this is probably another object: the style is still applied, with a warning."""


@dataclasses.dataclass
class StyledMesh:
    """A run's style evaluated on a mesh (:func:`apply_style`).

    Attributes:
        mesh: the styled mesh: its vertices [V, 3] float32 displaced, in the run's normalized frame,
            its ``normalization`` the run's source's (``save_mesh`` writes it in the source file's
            frame), its ``colors`` [V, 3] float32 in [0, 1] the field's.
        displacement: [V] float32 displacement along each vertex normal, in units of the run's
            stylize frame (zero for ``--color-only`` runs; a free offset's part along the normal).
        anchor: (azimuth, elevation) in degrees of the run's anchor view.
        background: the run's background colour.
        roughness, metallic: [V] float32 in [0, 1], the material of a ``--material pbr`` run; None without one.
    """

    mesh: Mesh
    displacement: np.ndarray
    anchor: tuple[float, float]
    background: tuple[float, float, float]
    roughness: np.ndarray | None = None
    metallic: np.ndarray | None = None

    @property
    def material(self) -> Material | None:
        """The renderer's material of the styled mesh (shaded under the studio rig), or None."""
        if self.roughness is None:
            return None
        return Material(torch.from_numpy(self.roughness), torch.from_numpy(self.metallic))


@dataclasses.dataclass
class ApplyResult:
    """What :func:`apply_run` wrote.

    Attributes:
        out_dir: the output directory.
        files: the files written (mesh.ply, mesh.obj, mesh.glb, render.png, apply.json).
        vertices: the target's vertex count.
    """

    out_dir: Path
    files: list[Path]
    vertices: int


def apply_style(run, mesh: Mesh, up: str | None = None) -> StyledMesh:
    """Evaluate the style field of a finished run on ``mesh``, in the run's frame.

    Args:
        run: a stylize output folder or its ``field.pt``.
        mesh: a loaded mesh of the same object (``load_mesh``; any normalization), e.g. the run's
            source mesh, a remesh or a subdivided copy of it.
        up: the up axis of ``mesh``'s file (see :data:`~text2mesh.io.mesh.UP_AXES`); default: the
            run's, as for a copy of its source.

    Returns:
        :class:`StyledMesh`; on the run's own source mesh its vertices and colours are the run's
        exported mesh (as ``save_mesh`` writes them).

    Raises:
        ConfigError: an unreadable run, a per-vertex style (``--no-field``), non-finite results.

    Warns:
        UserWarning: ``mesh`` sits off the run's frame (it is probably another object).
    """
    return _apply_loaded(run, load_field(run), mesh, up)


def _apply_loaded(run, loaded, mesh: Mesh, up: str | None = None) -> StyledMesh:
    """:func:`apply_style` with the run's ``(checkpoint, record, field)`` already loaded."""
    saved, record, model = loaded
    settings = record.config
    if settings.regions and settings.region_heads:
        raise ConfigError(f"{run} styled its regions with one branch each, tied to its mesh's faces; apply takes "
                          f"runs without --region (or made with --no-region-heads)")
    if settings.regions and settings.network.architecture == "xmesh":
        raise ConfigError(f"{run} conditioned each region's vertices on its own prompt (--field xmesh), tied to its "
                          f"mesh's faces; apply takes xmesh runs without --region")
    source = record.source_normalization(run, up)
    positions = source.to_normalized(mesh.normalization.to_original(mesh.vertices)).astype(np.float32)
    offset = float(np.linalg.norm(positions.mean(axis=0)))
    radius = float(np.linalg.norm(positions - positions.mean(axis=0), axis=1).max())
    if offset > FRAME_TOLERANCE or abs(radius - 1) > FRAME_TOLERANCE:
        warnings.warn(f"the mesh sits off the frame of {run} (centre {offset:.2f} away, radius {radius:.2f} instead "
                      f"of 1): it is probably not the object the run stylized", UserWarning, stacklevel=2)
    vertices = torch.from_numpy(positions)
    with torch.no_grad():
        style = model(vertices, saved.iteration).take(torch.from_numpy(mesh.shading_groups()))
        moved, displacement = vertices, torch.zeros(len(vertices))
        if not settings.network.color_only:
            fit = record.resolved.export_fit
            if fit is None:
                raise ConfigError(f"{run} does not record how its result was re-fitted (an earlier version made "
                                  f"it); stylize it again to apply it")
            # the normals as the run's frame sees them (mesh may have been loaded with another up)
            turn = mesh.normalization.rotation @ source.rotation.T
            normals = torch.from_numpy((np.asarray(mesh.normals, np.float64) @ turn).astype(np.float32))
            moved = displace(vertices, normals, style.displacement)  # along the normals, or a free offset
            displacement = normal_component(normals, style.displacement)  # what a height map can carry
            moved = (moved - torch.tensor(fit["center"])) / fit["scale"]
    if not math.isfinite(float(style.colors.sum() + moved.sum())):
        raise ConfigError(f"{run}: the saved style produced non-finite values on this mesh")
    styled = dataclasses.replace(mesh, vertices=moved.numpy().astype(np.float32), normalization=source,
                                 colors=style.colors.numpy().astype(np.float32))
    material = ([] if not style.has_material
                else [style.roughness.numpy().astype(np.float32), style.metallic.numpy().astype(np.float32)])
    return StyledMesh(styled, displacement.numpy().astype(np.float32), tuple(saved.anchor),
                      tuple(settings.views.background), *material)


def apply_run(run, mesh_path, out, *, max_faces: int, overwrite: bool = False, preview_size: int = 512,
              texture: int = 0, bake: str = "interpolate", up: str | None = None) -> ApplyResult:
    """Evaluate the style field of ``run`` on the mesh ``mesh_path`` and write the result into ``out``.

    Args:
        run: a stylize output folder or its ``field.pt``.
        mesh_path: the target mesh file.
        out: the output directory.
        max_faces: refuse target meshes with more triangles.
        overwrite: replace an earlier result in ``out``.
        preview_size: side of render.png in pixels.
        texture: side of baked texture maps of the styled target (0: none); bake: their mode.
        up: the target file's up axis; default: the run's (the target is a copy of its source).

    Raises:
        Text2MeshError: an unreadable run or mesh, a per-vertex style (``--no-field``) on another
            mesh, an unwritable or occupied ``out``. Nothing is written then.
    """
    check_texture_size(texture)
    loaded = load_field(run)  # an unreadable run fails before the mesh is read
    saved, record, model = loaded
    if bake == "field" and not record.config.network.field:
        raise ConfigError(f"{run} has no style field to bake with --bake field; use --bake interpolate")
    target = load_mesh(mesh_path, max_faces=max_faces)
    applied_folder = ApplyFolder(out)
    folder = OutputFolder(out, existing_files(applied_folder.files), holds="results",
                          advice="choose another --out or replace them with --overwrite")
    folder.check(overwrite)
    styled = _apply_loaded(run, loaded, target, up)
    preview = anchor_preview(torch.from_numpy(styled.mesh.vertices), torch.as_tensor(target.faces),
                             torch.from_numpy(styled.mesh.colors), styled.anchor, preview_size, styled.background,
                             material=styled.material)

    with folder.writing(owned=applied_folder.files):  # an earlier result goes whole: no stale texture beside it
        files = save_meshes(styled.mesh, styled.mesh.vertices, styled.mesh.colors, applied_folder.meshes,
                            styled.roughness, styled.metallic)
        save_png(applied_folder.render, preview)
        applied = {"run": str(Path(run).absolute()), "mesh": str(Path(mesh_path).absolute()),
                   "vertices": int(len(target.vertices)), "faces": int(len(target.faces)),
                   "anchor": list(styled.anchor)}
        if texture:
            textured = texture_style(applied_folder.textured, target, record.source_normalization(run, up), model,
                                     iteration=saved.iteration, color_only=record.config.network.color_only,
                                     size=texture, mode=bake, anchor=styled.anchor, background=styled.background,
                                     preview_size=preview_size)
            applied["texture"] = textured.record
            files += textured.files
        write_json(applied_folder.record_file, applied)
    _log.info(f"applied {run} to {len(target.vertices)} vertices of {mesh_path}")
    return ApplyResult(Path(out), files + [applied_folder.render, applied_folder.record_file],
                       int(len(target.vertices)))
