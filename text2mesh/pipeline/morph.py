"""Morph between two stylizations of the same mesh (``cli.py morph``), the paper's morphing figure.

Two finished runs on one source mesh give every vertex two colours and two stylized positions
(the vertex displaced along its normal, in the source file's frame). Frame ``k`` of ``N + 1`` is
their linear interpolation at ``t = k / N``: the paper's rule, which interpolates each vertex's
colour and displacement (each run's re-fit of its displaced mesh into the frame, a similarity, is
interpolated with it). Frame 0 is run A's exported mesh and frame N run B's, exactly.

    morph_000.ply ... morph_N.ply    the frames (and .glb of each)
    morph.gif                        A -> B -> A, seen from A's anchor view
    morph_sheet.png                  every frame in one labelled grid
    morph.json                       the runs, the steps and the t of each frame
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from text2mesh.errors import ConfigError
from text2mesh.io import Mesh, load_mesh, save_mesh
from text2mesh.io.files import load_vertex_material
from text2mesh.io.colors import GRAY
from text2mesh.io.images import save_gif, save_png, tile_sheet
from text2mesh.pipeline.render.cameras import fit_in_view
from text2mesh.pipeline.render.preview import anchor_preview
from text2mesh.pipeline.render.shading import Material
from text2mesh.pipeline.run.claim import OutputFolder
from text2mesh.pipeline.run.folders import MorphFolder, RunFolder
from text2mesh.pipeline.run.logs import write_json
from text2mesh.pipeline.run.record import RunRecord

__all__ = ["MorphResult", "MAX_STEPS", "morph_runs"]

_log = logging.getLogger(__name__)

MAX_STEPS = 999
_LABEL_HEIGHT = 14


@dataclass
class MorphResult:
    """What :func:`morph_runs` wrote.

    Attributes:
        out_dir: the output directory.
        frames: morph_000.ply ... morph_N.ply, in order.
        files: every file written.
    """

    out_dir: Path
    frames: list[Path]
    files: list[Path]


@dataclass
class _Run:
    folder: Path
    mesh: Mesh  # the exported mesh.ply, in the source file's frame (not normalized)
    record: RunRecord
    material: tuple[np.ndarray, np.ndarray] | None = None  # a pbr run's (roughness [V], metallic [V])


def _read_run(run, label: str) -> _Run:
    folder = RunFolder(run)
    settings_file, mesh_file = folder.record_file, folder.mesh_ply
    if not folder.path.is_dir() or not settings_file.is_file() or not mesh_file.is_file():
        raise ConfigError(f"{label} {run} is not a stylize output folder (it needs {settings_file.name} and "
                          f"{mesh_file.name})")
    record = folder.read_record(fix="re-run the stylization")
    if not record.finished:
        raise ConfigError(f"{label} {run} is not finished; complete it with: stylize --resume {run}")
    # rendered upright, saved as the file
    mesh = load_mesh(mesh_file, frame=None, up=record.up)
    return _Run(folder.path, mesh, record, load_vertex_material(mesh_file, mesh))


def _check_same_source(a: _Run, b: _Run) -> None:
    source_a, source_b = (run.record.resolved.mesh for run in (a, b))
    counts = [(len(run.mesh.vertices), len(run.mesh.faces)) for run in (a, b)]
    if counts[0] != counts[1] or not np.array_equal(a.mesh.faces, b.mesh.faces):
        raise ConfigError(f"{a.folder} and {b.folder} were stylized on different meshes ({counts[0][0]} and "
                          f"{counts[1][0]} vertices); morph needs two runs of the same mesh")
    fingerprints = [None if source is None else source.fingerprint for source in (source_a, source_b)]
    same_frame = None not in (source_a, source_b) and np.allclose(
        source_a.center, source_b.center, rtol=0, atol=1e-6 * source_a.scale) and math.isclose(
        source_a.scale, source_b.scale, rel_tol=1e-6)
    if (None not in fingerprints and fingerprints[0] != fingerprints[1]) or not same_frame:
        raise ConfigError(f"{a.folder} and {b.folder} were stylized on meshes whose vertex positions differ; morph "
                          f"needs two runs of the same mesh")
    if (a.material is None) != (b.material is None):
        pbr, diffuse = (a, b) if a.material is not None else (b, a)
        raise ConfigError(f"{pbr.folder} learnt a material (--material pbr) and {diffuse.folder} did not: morph "
                          f"blends two runs of the same material kind")


def _render_frames(positions: list[np.ndarray], colors: list[np.ndarray], faces: np.ndarray, anchor, size: int,
                   background, materials: list | None = None) -> np.ndarray:
    """[K, S, S, 3] float renders of the frames from ``anchor``, all framed alike (no jumps); ``materials``:
    each frame's (roughness, metallic), shaded under the studio rig."""
    stacked = fit_in_view(torch.as_tensor(np.concatenate(positions), dtype=torch.float32))
    faces_t = torch.as_tensor(faces, dtype=torch.int64)
    shading = [None] * len(positions) if materials is None else [
        Material(*(torch.as_tensor(values, dtype=torch.float32) for values in material)) for material in materials]
    images = [anchor_preview(vertices, faces_t, torch.as_tensor(color, dtype=torch.float32), anchor, size, background,
                             fit=False, material=material).numpy()
              for vertices, color, material in zip(stacked.split([len(p) for p in positions]), colors, shading)]
    return np.stack(images)


def _blend(start, end, times: list[float]) -> list:
    """``(1 - t) start + t end`` at each of ``times``; the ends are the arrays themselves, not the formula's
    (which would turn a -0.0 into 0.0)."""
    return [start] + [(1 - t) * start + t * end for t in times[1:-1]] + [end]


def _contact_sheet(images: np.ndarray, times: list[float]) -> np.ndarray:
    """[H, W, 3] float grid of the frames, each labelled with its t."""
    sheet, draw, corners = tile_sheet(images, _LABEL_HEIGHT)
    size = images.shape[1]
    for (x, y), t in zip(corners, times):
        draw.text((x + 3, y + size + 1), f"t = {t:.3g}", fill=(0, 0, 0))
    return np.asarray(sheet, dtype=np.float32) / 255


def morph_runs(run_a, run_b, out, *, steps: int, overwrite: bool = False, frame_size: int = 256) -> MorphResult:
    """Interpolate two finished runs on one mesh into ``steps + 1`` frames and write them into ``out``.

    Args:
        run_a: the stylize output folder of t = 0 (its anchor is the view of the renders).
        run_b: the stylize output folder of t = 1.
        out: the output directory.
        steps: N, the number of intervals (frames at t = 0, 1/N, ..., 1); 1 to :data:`MAX_STEPS`.
        overwrite: replace an earlier morph in ``out``.
        frame_size: side in pixels of the GIF frames and the sheet's tiles.

    Raises:
        ConfigError: unfinished or unreadable runs, runs of different meshes, bad ``steps``, an
            occupied or unwritable ``out``. Nothing is written then.
    """
    if not isinstance(steps, int) or isinstance(steps, bool) or not 1 <= steps <= MAX_STEPS:
        raise ConfigError(f"--steps must be an integer from 1 to {MAX_STEPS}, got {steps!r}")
    a, b = _read_run(run_a, "RUN_A"), _read_run(run_b, "RUN_B")
    _check_same_source(a, b)
    morph = MorphFolder(out)
    folder = OutputFolder(out, morph.earlier_files(), holds="a morph")
    folder.check(overwrite)

    times = [k / steps for k in range(steps + 1)]
    positions_a, positions_b = (np.asarray(run.mesh.vertices, np.float64) for run in (a, b))
    colors_a, colors_b = (np.full((len(run.mesh.vertices), 3), GRAY) if run.mesh.colors is None
                          else np.asarray(run.mesh.colors, np.float64) for run in (a, b))
    positions, colors = _blend(positions_a, positions_b, times), _blend(colors_a, colors_b, times)
    materials = None
    if a.material is not None:  # both have one (checked): roughness and metallic blend like the colours
        materials = list(zip(*(_blend(np.asarray(x, np.float64), np.asarray(y, np.float64), times)
                               for x, y in zip(a.material, b.material))))
    anchor, background = a.record.anchor, a.record.background
    images = _render_frames(positions, colors, a.mesh.faces, anchor, frame_size, background, materials)

    written = morph.files(steps)
    with folder.writing(owned=written):
        for index, (vertices, color) in enumerate(zip(positions, colors)):
            frame = replace(a.mesh, vertices=vertices.astype(np.float32), colors=None)
            roughness, metallic = (None, None) if materials is None else materials[index]
            for suffix in (".ply", ".glb"):
                save_mesh(frame, morph.frame(index, suffix), colors=color, roughness=roughness, metallic=metallic)
        there_and_back = np.concatenate([images, images[-2:0:-1]])
        save_gif(morph.gif, there_and_back, seconds_per_frame=0.12)
        save_png(morph.sheet, _contact_sheet(images, times))
        record = {"run_a": str(a.folder.absolute()), "run_b": str(b.folder.absolute()), "steps": steps,
                  "t": times, "anchor": list(anchor), "up": a.mesh.normalization.up,
                  "frames": [morph.frame(k).name for k in range(steps + 1)]}
        write_json(morph.record_file, record)
    _log.info(f"morphed {a.folder} into {b.folder} in {steps + 1} frames")
    return MorphResult(morph.path, [morph.frame(k) for k in range(steps + 1)], written)
