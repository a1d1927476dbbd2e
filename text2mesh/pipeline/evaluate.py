"""The field's evaluation protocol (as X-Mesh defines it): multi-view score and iterations to success.

**MES** is 100 times the mean, over 24 fixed views (8 azimuths evenly spaced from 0, at elevations
-30, 0 and 30 degrees), of the cosine between the evaluation encoder's embedding of the stylized
mesh's render and of the run's prompt. The renders are the training renderer's (its shading, the
run's background and camera distance, the mesh in the run's frame), at the evaluation encoder's
input size, through that encoder's own preprocessing. The evaluation encoder should not be the
guiding one (a run scored by its own guide is flattered): the default is ViT-B-32 with the
``laion400m_e31`` weights, X-Mesh's choice for models guided by OpenAI's ViT-B/32.

**ITS** (iterations to success) is the first logged iteration whose clean evaluation similarity
(``eval_similarity`` in ``log.jsonl``) exceeds a threshold (X-Mesh: 0.22), or the run's
iteration budget when it never does.
"""

from __future__ import annotations

import csv
import io
import math
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from text2mesh.encoders.clip import DEMO_NAME
from text2mesh.errors import ConfigError, Text2MeshError
from text2mesh.io import load_mesh
from text2mesh.io.files import atomic_write, load_vertex_material
from text2mesh.pipeline.outputs.score import multiview_score
from text2mesh.pipeline.render.lights import LightRig
from text2mesh.pipeline.render.shading import Material
from text2mesh.pipeline.report import write_report
from text2mesh.pipeline.run.folders import ReportFolder, RunFolder, run_folders_in
from text2mesh.pipeline.run.inputs import check_inputs
from text2mesh.pipeline.run.logs import write_json
from text2mesh.pipeline.run.record import RunRecord
from text2mesh.pipeline.train.prepare import source_regions
from text2mesh.pipeline.train.regions import check_recorded_faces, region_frame

__all__ = ["DEFAULT_EVAL_ENCODER", "ITS_THRESHOLD", "RunMetrics",
           "check_its_threshold", "iterations_to_success", "evaluate_run",
           "evaluate_runs", "judge_note", "write_metrics_table", "evaluate_command"]

DEFAULT_EVAL_ENCODER = ("ViT-B-32", "laion400m_e31")
ITS_THRESHOLD = 0.22


@dataclass
class RunMetrics:
    """One run's scores.

    Attributes:
        run: the run folder; mesh: its input mesh file; prompt: the text it was scored against.
        mes: 100 x the mean cosine over the 24 views; per_view: the 24 cosines.
        its: iterations to success, None when the run logged no evaluation similarity.
        encoder: the evaluation encoder's identity; precision: the arithmetic it ran at.
        regions: a ``--region`` run's MES of each region's prompt, from the 24 views framed on
            that region (its bounding sphere); ``mes`` is then the mean of these and PROMPT's.
    """

    run: str
    mesh: str
    prompt: str
    mes: float
    per_view: list[float]
    its: int | None
    its_threshold: float
    encoder: str
    precision: str = "fp32"
    regions: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict:
        return dict(self.__dict__)


def iterations_to_success(records: list[dict], threshold: float = ITS_THRESHOLD,
                          budget: int | None = None) -> int | None:
    """First iteration whose ``eval_similarity`` exceeds ``threshold``; ``budget`` when none does.

    Returns:
        None when no record carries an ``eval_similarity`` (the run was made without --eval-every).
    """
    scored = [r for r in records if isinstance(r.get("eval_similarity"), (int, float))]
    if not scored:
        return None
    for record in scored:
        if record["eval_similarity"] > threshold:
            return int(record["iteration"])
    return int(budget if budget is not None else records[-1]["iteration"])


def check_its_threshold(threshold) -> None:
    """Raise ConfigError unless ``threshold`` is a cosine in [-1, 1]."""
    if not (isinstance(threshold, (int, float)) and math.isfinite(threshold) and -1 <= threshold <= 1):
        raise ConfigError(f"--its-threshold must be a cosine in [-1, 1], got {threshold!r}")


def _run_prompt(record: RunRecord, run: Path) -> str:
    prompt = record.config.prompt
    if record.config.regions and prompt is None:
        return "; ".join(f"{name}: {text}" for name, text in record.config.regions)
    if not isinstance(prompt, str) or not prompt.strip():
        raise ConfigError(f"{run} has no text prompt to score against (image or mesh targets only); "
                          f"evaluate runs made with a prompt")
    return prompt


def _run_shading(mesh_file, mesh, record) -> dict:
    """``{"material", "lights"}`` for :func:`multiview_score`: a pbr run's material from its mesh.ply under
    the light rig it recorded (empty for a diffuse run: the reference's shading)."""
    material = load_vertex_material(mesh_file, mesh)
    if material is None:
        return {}
    lights = record.resolved.lights
    return {"material": Material(*(torch.from_numpy(values) for values in material)),
            "lights": LightRig.from_json(lights) if lights else None}


def evaluate_run(run, encoder, *, its_threshold: float = ITS_THRESHOLD, up: str | None = None) -> RunMetrics:
    """Score a finished run (its exported ``mesh.ply``) and write ``RUN/metrics.json``.

    Raises:
        ConfigError: not a finished run folder, or a run without a text prompt.
    """
    folder = RunFolder(run)
    run, mesh_file = folder.path, folder.mesh_ply
    if not (folder.record_file.is_file() and mesh_file.is_file()):
        raise ConfigError(f"{run} is not a finished stylize run (it needs {mesh_file.name} and "
                          f"{folder.record_file.name})")
    record = folder.read_record()
    prompt = _run_prompt(record, run)
    if not record.finished:  # the final score is written with the outputs, once every iteration is done
        raise ConfigError(f"{run} is not finished (stopped, still running, or its outputs were interrupted); "
                          f"finish it with: stylize --resume {run}")
    check_its_threshold(its_threshold)
    mesh = load_mesh(mesh_file, frame=record.config.frame, up=up or record.up)  # the run's camera up
    colors = None if mesh.colors is None else torch.as_tensor(mesh.colors, dtype=torch.float32)
    shading = _run_shading(mesh_file, mesh, record)
    vertices = torch.as_tensor(mesh.vertices, dtype=torch.float32)
    faces = torch.as_tensor(mesh.faces, dtype=torch.int64)
    views = {"camera_distance": float(record.config.views.camera_distance), "background": record.background}
    mes, per_view = None, []
    if record.config.prompt is not None:
        mes, per_view = multiview_score(vertices, faces, colors, encoder, record.config.prompt, **views, **shading)
    regions = {}
    for name, text, selected in _region_faces(record, mesh, folder):
        center, radius = region_frame(mesh.vertices, mesh.faces[selected])
        framed = (vertices - torch.as_tensor(center, dtype=torch.float32)) / radius
        regions[name], _ = multiview_score(framed, faces, colors, encoder, text, **views, **shading)
    if regions:
        scores = [*([mes] if mes is not None else []), *regions.values()]
        mes = sum(scores) / len(scores)
    records = folder.read_log()
    budget = record.config.optimizer.iterations
    metrics = RunMetrics(str(run), str(record.config.mesh or ""), prompt, mes, per_view,
                         iterations_to_success(records, its_threshold, budget), float(its_threshold),
                         encoder.identity, getattr(encoder, "precision", "fp32"), regions)
    write_json(folder.metrics, metrics.to_json())
    return metrics


def _region_faces(record: RunRecord, mesh, run: RunFolder) -> list[tuple[str, str, np.ndarray]]:
    """``(name, prompt, [F] bool faces of the exported mesh)`` of each region of a ``--region`` run,
    selected again in its source mesh (the exported mesh keeps its faces in order)."""
    if not record.config.regions:
        return []
    check_inputs(record.config, record.resolved.inputs, run.path, regions_only=True, fix="restore it to evaluate the run")
    with warnings.catch_warnings():  # an overlap was said when the run was made
        warnings.simplefilter("ignore")
        source, owner = source_regions(record.config)
    check_recorded_faces(owner, record.config, record.resolved.regions, run.path)
    if len(source.faces) != len(mesh.faces):
        raise ConfigError(f"{run.path}: {run.mesh_ply.name} has {len(mesh.faces)} faces, its source mesh now "
                          f"{len(source.faces)}: the regions cannot be found again; stylize it again")
    return [(name, text, np.isin(mesh.face_map, np.flatnonzero(owner == index)))
            for index, (name, text) in enumerate(record.config.regions)]


def evaluate_runs(runs, encoder, *, its_threshold: float = ITS_THRESHOLD, up: str | None = None,
                  progress: Callable[[str], None] | None = None) -> tuple[list[RunMetrics], dict[Path, str]]:
    """Score every run that can be scored; the others are reported, not fatal.

    Args:
        runs: run folders.
        encoder: the evaluation encoder.
        its_threshold, up: as :func:`evaluate_run`.
        progress: called with a line before each run is scored (None: silent).

    Returns:
        ``(metrics of the scored runs, {run: why} of those that could not be scored)``.
    """
    scored, skipped = [], {}
    for index, run in enumerate(map(Path, runs), start=1):
        if progress is not None:
            progress(f"evaluate: {index}/{len(runs)} {run}")
        try:
            scored.append(evaluate_run(run, encoder, its_threshold=its_threshold, up=up))
        except Text2MeshError as error:
            skipped[run] = str(error)
    return scored, skipped


def judge_note(encoder) -> str | None:
    """What a reader of the scores must know about the judge: the demo encoder is no CLIP (None for CLIP)."""
    if encoder.name != DEMO_NAME:
        return None
    return ("the judge is the built-in demo encoder, not CLIP: its scores only rank the colours, patterns and "
            "smooth/bumpy it knows, so an unstyled mesh can score well; judge with a CLIP model for MES that "
            "compares with published numbers")


def write_metrics_table(path, metrics: list[RunMetrics]) -> Path:
    """``metrics.csv``: one row per run, then the mean per mesh and over all runs."""
    rows = [{"run": m.run, "mesh": m.mesh, "prompt": m.prompt, "mes": f"{m.mes:.4f}",
             "its": "" if m.its is None else m.its} for m in metrics]
    for mesh in dict.fromkeys(m.mesh for m in metrics):
        scores = [m.mes for m in metrics if m.mesh == mesh]
        rows.append({"run": "mean", "mesh": mesh, "prompt": f"{len(scores)} runs", "mes": f"{sum(scores) / len(scores):.4f}",
                     "its": ""})
    rows.append({"run": "mean", "mesh": "all", "prompt": f"{len(metrics)} runs",
                 "mes": f"{sum(m.mes for m in metrics) / len(metrics):.4f}", "its": ""})
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=["run", "mesh", "prompt", "mes", "its"])
    writer.writeheader()
    writer.writerows(rows)
    with atomic_write(path) as stream:  # parents are created
        stream.write(text.getvalue().encode("utf-8"))
    return Path(path)


def evaluate_command(paths: list[str], load_judge: Callable[[], object], *, its_threshold: float,
                     out: str | None = None, up: str | None = None) -> int:
    """Score every run of ``paths`` (run folders, or batch folders for their finished jobs) with the
    encoder ``load_judge()`` returns (loaded once there is something to score).

    Prints a line per scored run on stdout, a ``skipped RUN: why`` line per run it cannot score and
    its progress on stderr; with ``out``, writes ``out/metrics.csv`` and ``out/report.html``.

    Returns:
        The exit status: 0, or 1 when a run was skipped.

    Raises:
        Text2MeshError: a path that does not exist, or nothing to score.
    """
    missing = [path for path in paths if not Path(path).exists()]
    if missing:  # a typo is said before the encoder loads, not as a run that "could not be scored"
        raise Text2MeshError(f"{', '.join(missing)}: no such {'folder' if len(missing) == 1 else 'folders'}; give "
                             f"stylize output folders or batch folders")
    runs = run_folders_in(paths)
    if not runs:
        raise Text2MeshError(f"{', '.join(paths)}: no finished runs to evaluate")
    encoder = load_judge()
    results, skipped = evaluate_runs(runs, encoder, its_threshold=its_threshold, up=up,
                                     progress=lambda line: print(line, file=sys.stderr, flush=True))
    for metrics in results:
        its = "no eval_similarity logged" if metrics.its is None else f"ITS {metrics.its}"
        regions = "".join(f", region {name} MES {value:.2f}" for name, value in metrics.regions.items())
        print(f"{metrics.run}: MES {metrics.mes:.2f}{regions}, {its}")
    for run, why in skipped.items():
        print(f"skipped {run}: {why}", file=sys.stderr)
    note = judge_note(encoder)
    if note:
        print(f"note: {note}")
    if out and results:
        outcomes = [run.read_outcome() for run in runs]
        print(f"table: {write_metrics_table(ReportFolder(out).metrics_table, results)}, "
              f"page: {write_report(out, runs, outcomes, note=note)}")
    if not results:
        raise Text2MeshError(f"none of the {len(runs)} runs could be scored (see the lines above)")
    return 1 if skipped else 0
