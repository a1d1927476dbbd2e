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
from text2mesh.io.mesh import Normalization
from text2mesh.pipeline import outputs
from text2mesh.pipeline.config import config_from_dict
from text2mesh.pipeline.field import build_field

__all__ = ["ApplyResult", "apply_run", "FRAME_TOLERANCE"]

_log = logging.getLogger(__name__)

FRAME_TOLERANCE = 0.15
"""A target whose own bounding sphere (in the source's frame) is off-centre or off-size by more
than this is probably another object: the style is still applied, with a warning."""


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


def _source_normalization(settings: dict, run) -> Normalization:
    mesh = settings.get("resolved", {}).get("mesh", {})
    if "center" not in mesh or "scale" not in mesh:
        raise ConfigError(f"{run}: its settings do not record the source mesh's frame; re-run the stylization")
    return Normalization(center=np.asarray(mesh["center"], dtype=np.float64), scale=float(mesh["scale"]))


def apply_run(run, mesh_path, out, *, max_faces: int, overwrite: bool = False, preview_size: int = 512) -> ApplyResult:
    """Evaluate the style field of ``run`` on the mesh ``mesh_path`` and write the result into ``out``.

    Args:
        run: a stylize output folder or its ``field.pt``.
        mesh_path: the target mesh file.
        out: the output directory.
        max_faces: refuse target meshes with more triangles.
        overwrite: replace an earlier result in ``out``.
        preview_size: side of render.png in pixels.

    Raises:
        Text2MeshError: an unreadable run or mesh, a per-vertex style (``--no-field``) on another
            mesh, an unwritable or occupied ``out``. Nothing is written then.
    """
    from text2mesh.io import load_mesh
    from text2mesh.pipeline.cameras import fit_in_view, look_at_cameras
    from text2mesh.pipeline.shading import render
    from text2mesh.pipeline.views import turntable_views

    saved = outputs.load_checkpoint(run)
    settings = config_from_dict(saved.config)
    if not settings.network.field:
        raise ConfigError(f"{run} learnt a colour per vertex (--no-field), which cannot be applied to another mesh")
    source = _source_normalization(saved.config, run)
    target = load_mesh(mesh_path, max_faces=max_faces)
    earlier = outputs.earlier_outputs(out)
    if earlier and not overwrite:
        raise ConfigError(f"--out {out} already holds results ({earlier[0].name}, ...); choose another --out or "
                          f"replace them with --overwrite")
    outputs.check_directory(out)

    positions = source.to_normalized(target.normalization.to_original(target.vertices)).astype(np.float32)
    offset = float(np.linalg.norm(positions.mean(axis=0)))
    radius = float(np.linalg.norm(positions - positions.mean(axis=0), axis=1).max())
    if offset > FRAME_TOLERANCE or abs(radius - 1) > FRAME_TOLERANCE:
        warnings.warn(f"{mesh_path} sits off the run's frame (centre {offset:.2f} away, radius {radius:.2f} instead "
                      f"of 1): it is probably not the object {run} was stylized on", UserWarning, stacklevel=2)
    model = build_field(settings.network, torch.zeros(saved.n_vertices, 3), settings.optimizer.seed)
    model.load_state_dict(saved.model)
    vertices = torch.from_numpy(positions)
    with torch.no_grad():
        style = model(vertices, saved.iteration)
        moved = vertices
        fit = saved.config.get("resolved", {}).get("export_fit")
        if not settings.network.color_only:
            if fit is None:
                raise ConfigError(f"{run} does not record how its result was re-fitted (an earlier version made "
                                  f"it); stylize it again to apply it")
            moved = vertices + style.displacement[:, None] * torch.as_tensor(target.normals)
            moved = (moved - torch.tensor(fit["center"])) / fit["scale"]
        colors = style.colors
        if not math.isfinite(float(colors.sum() + moved.sum())):
            raise ConfigError(f"{run}: the saved style produced non-finite values on {mesh_path}")
        anchor = tuple(saved.anchor)
        views = turntable_views(anchor, 1)
        preview = render(fit_in_view(moved), torch.as_tensor(target.faces), look_at_cameras(views.azimuth, views.elevation),
                         preview_size, colors, settings.views.background).image[0]

    created = outputs.claim_directory(out)
    try:
        framed = dataclasses.replace(target, normalization=source)
        files = outputs.save_meshes(framed, moved.numpy(), colors.numpy(), out)
        outputs.save_png(Path(out) / outputs.FILE_NAMES["render"], preview)
        record = {"run": str(Path(run).absolute()), "mesh": str(Path(mesh_path).absolute()),
                  "vertices": int(len(target.vertices)), "faces": int(len(target.faces)), "anchor": list(anchor)}
        outputs.write_json(Path(out) / "apply.json", record)
    except BaseException:
        for name in (*outputs.FILE_NAMES.values(), "apply.json"):
            (Path(out) / name).unlink(missing_ok=True)
        outputs.release_directory(created)
        raise
    _log.info(f"applied {run} to {len(target.vertices)} vertices of {mesh_path}")
    return ApplyResult(Path(out), files + [Path(out) / outputs.FILE_NAMES["render"], Path(out) / "apply.json"],
                       int(len(target.vertices)))
