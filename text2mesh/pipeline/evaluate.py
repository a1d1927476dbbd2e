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
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from text2mesh.encoders.clip import DEMO_NAME
from text2mesh.errors import ConfigError, Text2MeshError
from text2mesh.io import load_mesh
from text2mesh.io.files import atomic_write
from text2mesh.pipeline.cameras import look_at_cameras
from text2mesh.pipeline.outputs import FILE_NAMES, read_log, write_json
from text2mesh.pipeline.shading import render

__all__ = ["EVAL_ELEVATIONS", "EVAL_AZIMUTHS", "DEFAULT_EVAL_ENCODER", "ITS_THRESHOLD", "RunMetrics",
           "check_its_threshold", "evaluation_views", "multiview_score", "iterations_to_success", "evaluate_run",
           "evaluate_runs", "judge_note", "write_metrics_table"]

EVAL_AZIMUTHS = tuple(45.0 * k for k in range(8))
EVAL_ELEVATIONS = (-30.0, 0.0, 30.0)
DEFAULT_EVAL_ENCODER = ("ViT-B-32", "laion400m_e31")
ITS_THRESHOLD = 0.22
METRICS_FILE = "metrics.json"


def evaluation_views() -> tuple[torch.Tensor, torch.Tensor]:
    """The 24 views ``(azimuth [24], elevation [24])`` in radians, elevation-major."""
    elevation, azimuth = torch.meshgrid(torch.tensor(EVAL_ELEVATIONS), torch.tensor(EVAL_AZIMUTHS), indexing="ij")
    return torch.deg2rad(azimuth.reshape(-1)), torch.deg2rad(elevation.reshape(-1))


@dataclass
class RunMetrics:
    """One run's scores.

    Attributes:
        run: the run folder; mesh: its input mesh file; prompt: the text it was scored against.
        mes: 100 x the mean cosine over the 24 views; per_view: the 24 cosines.
        its: iterations to success, None when the run logged no evaluation similarity.
        encoder: the evaluation encoder's identity; precision: the arithmetic it ran at.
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

    def to_json(self) -> dict:
        return dict(self.__dict__)


def multiview_score(vertices: torch.Tensor, faces: torch.Tensor, colors: torch.Tensor | None, encoder, prompt: str,
                    camera_distance: float = 2.0, background=(1.0, 1.0, 1.0)) -> tuple[float, list[float]]:
    """MES and the per-view cosines of a mesh (in its stylize frame) against ``prompt``."""
    azimuth, elevation = evaluation_views()
    cameras = look_at_cameras(azimuth, elevation, camera_distance, device=vertices.device)
    with torch.no_grad():
        images = render(vertices, faces, cameras, encoder.image_size, colors, background).image.permute(0, 3, 1, 2)
        image = torch.nn.functional.normalize(encoder.encode_image(images.to(encoder.device)), dim=-1)
        text = torch.nn.functional.normalize(encoder.encode_text([prompt]), dim=-1)
    cosines = (image @ text.T)[:, 0].cpu()
    return 100 * float(cosines.mean()), [float(c) for c in cosines]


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


def _run_prompt(settings: dict, run: Path) -> str:
    prompt = settings.get("prompt")
    if not isinstance(prompt, str) or not prompt.strip():
        raise ConfigError(f"{run} has no text prompt to score against (image or mesh targets only); "
                          f"evaluate runs made with a prompt")
    return prompt


def evaluate_run(run, encoder, *, its_threshold: float = ITS_THRESHOLD, up: str | None = None) -> RunMetrics:
    """Score a finished run (its exported ``mesh.ply``) and write ``RUN/metrics.json``.

    Raises:
        ConfigError: not a finished run folder, or a run without a text prompt.
    """
    run = Path(run)
    config_file, mesh_file = run / FILE_NAMES["config"], run / FILE_NAMES["ply"]
    if not (config_file.is_file() and mesh_file.is_file()):
        raise ConfigError(f"{run} is not a finished stylize run (it needs {mesh_file.name} and {config_file.name})")
    try:
        settings = json.loads(config_file.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        raise ConfigError(f"{config_file} is not readable JSON ({error}); stylize the run again") from None
    prompt = _run_prompt(settings, run)
    if "final_score" not in settings:  # written with the outputs, once every iteration is done
        raise ConfigError(f"{run} is not finished (stopped, still running, or its outputs were interrupted); "
                          f"finish it with: stylize --resume {run}")
    check_its_threshold(its_threshold)
    up = up or (settings.get("up") if isinstance(settings.get("up"), str) else "+y")  # the run's camera up
    mesh = load_mesh(mesh_file, frame=settings.get("frame", "sphere"), up=up)
    views = settings.get("views", {})
    colors = None if mesh.colors is None else torch.as_tensor(mesh.colors, dtype=torch.float32)
    mes, per_view = multiview_score(torch.as_tensor(mesh.vertices, dtype=torch.float32),
                                    torch.as_tensor(mesh.faces, dtype=torch.int64), colors, encoder, prompt,
                                    float(views.get("camera_distance", 2.0)),
                                    tuple(views.get("background", (1.0, 1.0, 1.0))))
    log_file = run / FILE_NAMES["log"]
    records = read_log(log_file) if log_file.is_file() else []
    budget = settings.get("optimizer", {}).get("iterations")
    metrics = RunMetrics(str(run), str(settings.get("mesh", "")), prompt, mes, per_view,
                         iterations_to_success(records, its_threshold, budget), float(its_threshold),
                         encoder.identity, getattr(encoder, "precision", "fp32"))
    write_json(run / METRICS_FILE, metrics.to_json())
    return metrics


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
