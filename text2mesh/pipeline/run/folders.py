"""The folders the commands write, each as one object: the typed path of every file, and its readers.

Only this module knows the files' names; everything else asks a folder object for a path. A stylize
run folder (:class:`RunFolder`)::

    mesh.ply, mesh.obj, mesh.glb   the stylized mesh (vertex colours) in the input file's frame
    field.pt                       checkpoint: style weights (incl. the Fourier matrix B), settings,
                                   optimiser, scheduler, RNG state, iteration, log: resumable and
                                   re-appliable (:func:`~text2mesh.pipeline.apply.apply_style`)
    render.png, turntable.gif      renders from the anchor and around it
    log.jsonl                      one JSON object per iteration
    loss.png                       loss and similarity curves
    config.json                    every resolved setting, the anchor included (:mod:`.record`)
    preview.ply, preview.json      the live preview while it runs (:mod:`.watch`); at the end mesh.ply
    mesh_textured.*, *.png maps    the textured copy (``--texture``, ``bake``): :class:`TexturedCopy`
    metrics.json                   ``evaluate``'s scores of the run
    job.json, batch.log            a batch's record of the job and its worker's log (in a batch's run folders)

``apply`` writes an :class:`ApplyFolder`, ``morph`` a :class:`MorphFolder`; a :class:`BatchFolder`
holds one run folder per job, its summary and log; ``evaluate --out`` and batches write the
:class:`ReportFolder` files (the metrics table and the report page); each job of the web app
(``app``) is an :class:`AppJobFolder` holding its run folder.
"""

from __future__ import annotations

import csv
import os
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from typing import TYPE_CHECKING

from text2mesh.errors import ConfigError
from text2mesh.pipeline.run.logs import read_json_object, read_log
from text2mesh.pipeline.run.record import RunRecord
from text2mesh.pipeline.run.watch import PreviewFiles, read_preview_state

if TYPE_CHECKING:
    from text2mesh.pipeline.field.network import StyleField, VertexStyle
    from text2mesh.pipeline.run.checkpoint import Checkpoint

__all__ = ["TexturedCopy", "RunFolder", "ApplyFolder", "MorphFolder", "ReportFolder", "BatchFolder", "AppJobFolder",
           "checkpoint_file", "load_field", "run_folders_in"]

_TEXTURED = {"glb": "mesh_textured.glb", "obj": "mesh_textured.obj", "mtl": "mesh_textured.mtl",
             "color": "texture.png", "normal": "normal.png", "displacement": "displacement.png",
             "render": "render_textured.png", "metallic_roughness": "metallic_roughness.png",
             "roughness": "roughness.png", "metallic": "metallic.png"}
_MORPH_FILE = re.compile(r"morph(_\d{3,}\.(ply|glb)|\.gif|_sheet\.png|\.json)")


class _Folder:
    """A folder's path; ``folder.path / name`` is written here and nowhere else."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)

    def __fspath__(self) -> str:  # a folder object goes wherever a path does, and reads as one in messages
        return str(self.path)

    def __str__(self) -> str:
        return str(self.path)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self.path)!r})"

    def __eq__(self, other) -> bool:
        return type(other) is type(self) and other.path == self.path

    def __hash__(self) -> int:
        return hash((type(self), self.path))


@dataclass(frozen=True)
class TexturedCopy:
    """The textured copy's files (``--texture``, ``bake``): they are made, and removed, together.

    A copy of a style with a material (``--material pbr``) has three maps more; a diffuse copy has
    none of them, so what a complete copy is depends on which it is (:meth:`written`).

    Attributes:
        glb, obj, mtl: the textured meshes (the OBJ's material library beside it).
        color, normal, displacement: the maps (PNG), named in the MTL by their file names.
        render: the textured copy rendered from the anchor.
        metallic_roughness: the material's map as glTF packs it (G roughness, B metallic), the
            GLB's ``metallicRoughnessTexture`` (the GLB embeds it; the file is for other tools).
        roughness, metallic: the material's maps as 8-bit grayscale, the MTL's ``map_Pr`` and ``map_Pm``.
    """

    glb: Path
    obj: Path
    mtl: Path
    color: Path
    normal: Path
    displacement: Path
    render: Path
    metallic_roughness: Path
    roughness: Path
    metallic: Path

    @classmethod
    def in_folder(cls, folder: Path) -> TexturedCopy:
        return cls(**{kind: folder / name for kind, name in _TEXTURED.items()})

    @property
    def material_maps(self) -> tuple[Path, ...]:
        """The maps only a copy with a material has."""
        return (self.metallic_roughness, self.roughness, self.metallic)

    @property
    def files(self) -> tuple[Path, ...]:
        """Every file a copy may have, the material's maps included: what replacing or removing one removes."""
        return (*self.written(material=False), *self.material_maps)

    def written(self, *, material: bool) -> tuple[Path, ...]:
        """The files a copy with (``material``) or without a material is made of."""
        diffuse = (self.glb, self.obj, self.mtl, self.color, self.normal, self.displacement, self.render)
        return (*diffuse, *self.material_maps) if material else diffuse

    def complete(self, *, material: bool) -> bool:
        """Whether every file of a copy with (``material``, see the record's ``"material"``) or without
        a material is there."""
        return all(path.is_file() for path in self.written(material=material))


class _MeshFiles(_Folder):
    """A folder holding a stylized mesh as mesh.ply, mesh.obj and mesh.glb, its render and a textured copy."""

    @property
    def meshes(self) -> tuple[Path, Path, Path]:
        """mesh.ply, mesh.obj, mesh.glb: the stylized mesh (vertex colours) in the input file's frame."""
        return self.path / "mesh.ply", self.path / "mesh.obj", self.path / "mesh.glb"

    @property
    def mesh_ply(self) -> Path:
        return self.meshes[0]

    @property
    def render(self) -> Path:
        """render.png, from the anchor view."""
        return self.path / "render.png"

    @property
    def textured(self) -> TexturedCopy:
        return TexturedCopy.in_folder(self.path)


class RunFolder(_MeshFiles):
    """A stylize run's folder (its ``--out``).

    Args:
        path: the folder (it need not exist yet).
    """

    @classmethod
    def holding(cls, run: str | os.PathLike) -> RunFolder:
        """The run folder of ``run``: a run folder, or the folder of its ``field.pt``."""
        path = Path(run)
        return cls(path.parent if path.is_file() else path)

    @property
    def checkpoint(self) -> Path:
        """field.pt: the resumable state and the style field."""
        return self.path / "field.pt"

    @property
    def record_file(self) -> Path:
        """config.json: the run's record (:class:`~.record.RunRecord`)."""
        return self.path / "config.json"

    @property
    def log(self) -> Path:
        """log.jsonl: one JSON object per iteration."""
        return self.path / "log.jsonl"

    @property
    def plot(self) -> Path:
        """loss.png: the loss and similarity curves."""
        return self.path / "loss.png"

    @property
    def turntable(self) -> Path:
        return self.path / "turntable.gif"

    @property
    def preview(self) -> PreviewFiles:
        """preview.ply and preview.json, the live preview."""
        return PreviewFiles(self.path / "preview.ply", self.path / "preview.json")

    @property
    def metrics(self) -> Path:
        """metrics.json: ``evaluate``'s scores of the run."""
        return self.path / "metrics.json"

    @property
    def job(self) -> Path:
        """job.json: a batch's record of the job run here."""
        return self.path / "job.json"

    @property
    def job_log(self) -> Path:
        """batch.log: what a batch's worker said running the job here (and an unexpected error's traceback)."""
        return self.path / "batch.log"

    @property
    def trained_files(self) -> tuple[Path, ...]:
        """Every file a stylize run writes (it owns them: a failed new run removes them)."""
        preview = self.preview
        return (*self.meshes, self.checkpoint, self.render, self.turntable, self.log, self.plot, self.record_file,
                preview.mesh, preview.state, *self.textured.files)

    @property
    def files(self) -> tuple[Path, ...]:
        """Every file of the run but a batch's job.json: the run's own and ``evaluate``'s scores of it,
        so that replacing a run (``--overwrite``) leaves none of its files beside the new one."""
        return (*self.trained_files, self.metrics)

    def is_run(self) -> bool:
        """Whether the folder has what a run (or a batch's job) writes first: a record, a preview or a job.json."""
        return any(path.is_file() for path in (self.record_file, self.preview.state, self.job))

    def shown_mesh(self) -> Path:
        """The mesh to show: the live preview while it trains (or before its first mesh.ply), else mesh.ply."""
        state = self.read_preview_state()
        training = state is not None and state["state"] in ("running", "finishing")
        preview = self.preview.mesh
        return preview if preview.is_file() and (training or not self.mesh_ply.is_file()) else self.mesh_ply

    def read_record(self, fix: str = "stylize the run again") -> RunRecord | None:
        """The run's record (config.json); None when it has none.

        Args:
            fix: what the message says to do about an unreadable record.

        Raises:
            ConfigError: the file is not readable JSON, or not a record this version reads.
        """
        return RunRecord.read(self.record_file, fix)

    def read_record_or_none(self) -> RunRecord | None:
        """:meth:`read_record`, or None for a record that is missing or unreadable (for summaries that show what
        they can)."""
        try:
            return self.read_record()
        except ConfigError:
            return None

    def write_record(self, record: RunRecord) -> Path:
        """Write the record as config.json, atomically."""
        record.write(self.record_file)
        return self.record_file

    def read_checkpoint(self, missing: str = "--resume takes the --out directory of an earlier run") -> Checkpoint:
        """field.pt (:func:`~.checkpoint.load_checkpoint`); ``missing`` says what to do when there is none."""
        from text2mesh.pipeline.run.checkpoint import load_checkpoint  # deferred: torch, which a viewer need not load

        return load_checkpoint(self.checkpoint, missing)

    def read_log(self) -> list[dict]:
        """The records of log.jsonl; [] when there is none."""
        return read_log(self.log) if self.log.is_file() else []

    def read_preview_state(self) -> dict | None:
        """preview.json; None when there is none (yet) or it is unreadable."""
        return read_preview_state(self.preview)

    def read_metrics(self) -> dict | None:
        """metrics.json; None when there is none or it is unreadable."""
        return read_json_object(self.metrics)

    def read_outcome(self) -> dict | None:
        """The job.json of a batch's job; None when it has none (or an unreadable one)."""
        return read_json_object(self.job)


def checkpoint_file(run: str | os.PathLike) -> Path:
    """The checkpoint of ``run``: a run folder's field.pt, or ``run`` itself when it is a file."""
    path = Path(run)
    return RunFolder(path).checkpoint if path.is_dir() else path


def load_field(run: str | os.PathLike, per_vertex_ok: bool = False) -> tuple[Checkpoint, RunRecord, StyleField | VertexStyle]:
    """``(checkpoint, record, style field)`` of a finished run (``model(points, iteration)``).

    Args:
        run: a stylize output folder or its ``field.pt``.
        per_vertex_ok: also load a per-vertex style (``--no-field``), which only the run's own
            vertices can be given.

    Raises:
        ConfigError: an unreadable run, or a per-vertex style (``--no-field``), which is no
            function of position.
    """
    # deferred: torch, which the folders' other readers (a viewer's checks) need not load
    import torch

    from text2mesh.pipeline.field.build import build_field
    from text2mesh.pipeline.field.network import region_branches
    from text2mesh.pipeline.run.checkpoint import load_checkpoint

    saved = load_checkpoint(checkpoint_file(run), "give the folder of a stylize run (its --out), or its field.pt")
    record = RunRecord.from_json(saved.config, run)
    settings = record.config
    if not settings.network.field and not per_vertex_ok:
        raise ConfigError(f"{run} learnt a colour per vertex (--no-field), which is no function of position: it "
                          f"cannot be applied to another mesh or baked with --bake field")
    branches = region_branches(settings)
    heads = torch.zeros(saved.n_vertices, dtype=torch.int64) if branches > 1 else None  # the saved ones replace them
    # an xmesh field's conditioning and gate points are buffers of the checkpoint: these shapes, their values
    conditioning = saved.model.get("conditioning")
    conditions = saved.model.get("vertex_conditions")
    model = build_field(settings.network, torch.zeros(saved.n_vertices, 3), settings.optimizer.seed,
                        branches=branches, heads=heads, conditioning=conditioning, conditions=conditions)
    model.load_state_dict(saved.model)
    return saved, record, model


class ApplyFolder(_MeshFiles):
    """``apply``'s ``--out``: the style on another mesh, its render, apply.json and maybe a textured copy."""

    @property
    def record_file(self) -> Path:
        """apply.json: what was applied to what."""
        return self.path / "apply.json"

    @property
    def files(self) -> tuple[Path, ...]:
        """Every file ``apply`` may write."""
        return (*self.meshes, self.render, self.record_file, *self.textured.files)


class MorphFolder(_Folder):
    """``morph``'s ``--out``: the frames (morph_000.ply, .glb, ...), morph.gif, morph_sheet.png, morph.json."""

    @property
    def record_file(self) -> Path:
        return self.path / "morph.json"

    @property
    def gif(self) -> Path:
        return self.path / "morph.gif"

    @property
    def sheet(self) -> Path:
        return self.path / "morph_sheet.png"

    def frame(self, index: int, suffix: str = ".ply") -> Path:
        """Frame ``index``'s file (morph_000.ply, ...)."""
        return self.path / f"morph_{index:03d}{suffix}"

    def files(self, steps: int) -> list[Path]:
        """Every file a morph of ``steps`` steps writes."""
        frames = [self.frame(k, suffix) for k in range(steps + 1) for suffix in (".ply", ".glb")]
        return [*frames, self.gif, self.sheet, self.record_file]

    def is_morph(self) -> bool:
        return self.record_file.is_file()

    def earlier_files(self) -> list[Path]:
        """The files of an earlier morph in the folder, whatever its number of steps."""
        if not self.path.is_dir():
            return []
        return sorted(path for path in self.path.iterdir() if _MORPH_FILE.fullmatch(path.name))

    def read_record(self) -> dict:
        """morph.json.

        Raises:
            ConfigError: it is missing or not a readable morph record.
        """
        record = read_json_object(self.record_file)
        if record is None:
            raise ConfigError(f"{self.record_file} is not a readable morph record; make the morph again")
        return record

    def frames(self) -> list[Path]:
        """The frames in order (from morph.json), or [] when the folder is not a morph.

        Raises:
            ConfigError: morph.json is not a readable morph record.
        """
        if not self.is_morph():
            return []
        try:
            steps = int(self.read_record()["steps"])
        except (ValueError, KeyError, TypeError):
            raise ConfigError(f"{self.record_file} is not a readable morph record; make the morph again") from None
        return [self.frame(k) for k in range(steps + 1)]


class ReportFolder(_Folder):
    """Where ``evaluate --out`` (and a batch) write the metrics table and the report page."""

    @property
    def metrics_table(self) -> Path:
        """metrics.csv: one row per run."""
        return self.path / "metrics.csv"

    @property
    def report(self) -> Path:
        """report.html: the sortable grid of every run."""
        return self.path / "report.html"


class BatchFolder(ReportFolder):
    """A batch's ``--out``: one run folder per job (named by its id), summary.csv, the report."""

    @property
    def summary(self) -> Path:
        """summary.csv: one row per job."""
        return self.path / "summary.csv"

    def job(self, job_id: str) -> RunFolder:
        """The run folder of job ``job_id``."""
        return RunFolder(self.path / job_id)

    def is_batch(self) -> bool:
        return self.summary.is_file()

    def finished_jobs(self) -> list[RunFolder]:
        """The run folders of the jobs summary.csv says are done."""
        with open(self.summary, newline="", encoding="utf-8") as stream:
            rows = list(csv.DictReader(stream))
        return [self.job(row["id"]) for row in rows if row.get("status") == "done" and row.get("id")]


class AppJobFolder(_Folder):
    """One job of the web app: the uploaded mesh under a name of ours, what was asked, the anchor search's sheet,
    the CLI's console, the run folder, the live view's meshes and the downloads made from the run."""

    def upload(self, suffix: str) -> Path:
        """The uploaded mesh: ``upload`` and its format's suffix, never the name it was uploaded under."""
        return self.path / f"upload{suffix}"

    def uploaded(self) -> Path | None:
        """The uploaded mesh, or None when there is none."""
        return next(iter(sorted(self.path.glob("upload.*"))), None)

    @property
    def request(self) -> Path:
        """request.json: the settings the job was asked for and the upload's original name (shown, never opened)."""
        return self.path / "request.json"

    @property
    def sheet(self) -> Path:
        """The anchor search's contact sheet of every candidate view."""
        return self.path / "anchor_sheet.png"

    @property
    def console(self) -> Path:
        """What the CLI printed on stderr (progress lines, warnings, the one-line error)."""
        return self.path / "console.log"

    @property
    def answer(self) -> Path:
        """What the CLI printed on stdout (``anchor --json``'s object, stylize's summary)."""
        return self.path / "answer.txt"

    @property
    def run(self) -> RunFolder:
        return RunFolder(self.path / "run")

    def live_mesh(self, iteration: int) -> Path:
        """The live preview after ``iteration`` as GLB, for the browser's 3D view (a new name each time: the
        browser and Gradio's cache key files by name)."""
        return self.path / f"live_{iteration:06d}.glb"

    def live_meshes(self) -> list[Path]:
        return sorted(self.path.glob("live_*.glb"))

    @property
    def textured_zip(self) -> Path:
        """The textured OBJ, its MTL and maps, as one download."""
        return self.path / "textured_obj.zip"

    @property
    def run_zip(self) -> Path:
        """The whole run folder as one download."""
        return self.path / "run.zip"


def run_folders_in(paths: Iterable[str | os.PathLike]) -> list[RunFolder]:
    """Run folders from ``paths``: a batch folder (it has summary.csv) stands for its finished jobs."""
    runs = []
    for path in paths:
        batch = BatchFolder(path)
        runs += batch.finished_jobs() if batch.is_batch() else [RunFolder(path)]
    return runs

