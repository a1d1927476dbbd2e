"""A web app job: the real command line in a subprocess, watched through its run folder.

A job never runs the pipeline in the server's process: it starts ``cli.py anchor`` (for the search's
contact sheet) and then ``cli.py stylize`` on the job's own folder, so a crash, a leak or a hang of
one run cannot take the server or another user's run with it, and what the app does is exactly what
the command line does. Progress is read from the files the run writes (``preview.json``,
``preview.ply``), cancelling is the SIGINT of a Ctrl-C (the run saves its checkpoint and
``stylize --resume`` continues it), and a failure is the CLI's own one-line ``error: ...``.
"""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import threading
import time
import zipfile
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from text2mesh.errors import Text2MeshError
from text2mesh.io.files import atomic_write
from text2mesh.pipeline.run.folders import AppJobFolder
from text2mesh.pipeline.settings.stylize import StylizeConfig

__all__ = ["JobError", "JobSettings", "Update", "Job", "cli_defaults", "parse_regions", "make_downloads"]

_POLL_S = 0.4
_LIVE_EVERY_S = 4.0  # a new GLB for the browser at most this often: the 3D view shows nothing while it loads one


class JobError(Text2MeshError):
    """A job that failed: its message is the CLI's one line (without ``error:``)."""


def cli_defaults() -> dict:
    """The command line's defaults of what the app asks for, read from the settings (one source of truth)."""
    config = StylizeConfig()
    return {"iterations": config.optimizer.iterations, "encoder": config.clip.encoder, "seed": config.optimizer.seed,
            "texture": config.output.texture, "material": config.network.material,
            "turntable_frames": config.output.turntable_frames}


@dataclass(frozen=True)
class JobSettings:
    """What a user asks of one stylize job; a value equal to the CLI's default is not passed as a flag, so that a
    preset's own settings hold unless the user changed them.

    Attributes:
        prompt: the target text (may be empty when every face is in a region).
        regions: ``(part name, prompt)`` pairs, as ``--region NAME PROMPT``.
        anchor: ``(azimuth, elevation)`` in degrees; None: searched (with a contact sheet), or the preset's.
        allow_unknown_words: the demo encoder's ``--allow-unknown-words``.
    """

    prompt: str = ""
    iterations: int = field(default_factory=lambda: cli_defaults()["iterations"])
    encoder: str = field(default_factory=lambda: cli_defaults()["encoder"])
    regions: tuple[tuple[str, str], ...] = ()
    preset: str | None = None
    seed: int = field(default_factory=lambda: cli_defaults()["seed"])
    texture: int = field(default_factory=lambda: cli_defaults()["texture"])
    material: str = field(default_factory=lambda: cli_defaults()["material"])
    anchor: tuple[float, float] | None = None
    turntable_frames: int = field(default_factory=lambda: cli_defaults()["turntable_frames"])
    allow_unknown_words: bool = False

    def stylize_args(self, mesh: Path, out: Path, max_faces: int) -> list[str]:
        """The ``stylize`` command line of the job (after the program)."""
        args = ["stylize", str(mesh)] + ([self.prompt] if self.prompt.strip() or not self.regions else [])
        args += ["--out", str(out), "--max-faces", str(max_faces)]
        defaults = cli_defaults()
        for name, flag in (("iterations", "--iterations"), ("encoder", "--encoder"), ("seed", "--seed"),
                           ("texture", "--texture"), ("material", "--material"),
                           ("turntable_frames", "--turntable-frames")):
            if getattr(self, name) != defaults[name]:
                args += [flag, str(getattr(self, name))]
        if self.preset:
            args += ["--preset", self.preset]
        for name, prompt in self.regions:
            args += ["--region", name, prompt]
        if self.anchor is not None:
            args += ["--anchor", *(f"{angle:g}" for angle in self.anchor)]
        return args + (["--allow-unknown-words"] if self.allow_unknown_words else [])

    def anchor_args(self, mesh: Path, sheet: Path, max_faces: int) -> list[str] | None:
        """The ``anchor`` command line that finds the anchor stylize would search and draws its sheet; None when
        stylize searches none (an anchor given, a preset's, or no prompt)."""
        if self.anchor is not None or self.preset or not self.prompt.strip():
            return None
        args = ["anchor", str(mesh), self.prompt, "--json", "--top", "0", "--sheet", str(sheet),
                "--encoder", self.encoder, "--max-faces", str(max_faces)]
        return args + (["--allow-unknown-words"] if self.allow_unknown_words else [])


def parse_regions(text: str | None) -> tuple[tuple[str, str], ...]:
    """``NAME=PROMPT; NAME=PROMPT`` (a batch CSV's ``region`` cell) as pairs.

    Raises:
        JobError: an entry without ``=``.
    """
    pairs = []
    for entry in filter(None, (part.strip() for part in (text or "").split(";"))):
        name, equals, prompt = entry.partition("=")
        if not equals:
            raise JobError(f"regions: {entry!r} is not NAME=PROMPT (entries are separated by ';')")
        pairs.append((name.strip(), prompt.strip()))
    return tuple(pairs)


@dataclass
class Update:
    """What a job shows now.

    Attributes:
        stage: ``anchor``, ``training``, ``finishing``, ``done`` or ``stopped``.
        text: one line for the user (iteration, similarity, time left, or the outcome).
        fraction: of the whole job done, in [0, 1].
        live: the latest preview as GLB; sheet: the anchor search's contact sheet (None until there is one).
        fresh: False for a heartbeat that repeats the last update (nothing to redraw).
    """

    stage: str
    text: str
    fraction: float = 0.0
    live: Path | None = None
    sheet: Path | None = None
    fresh: bool = True


def cli_program() -> list[str]:
    """The interpreter and the command line's script: the one installed with the package, wherever it is."""
    spec = importlib.util.find_spec("cli")
    if spec is None or spec.origin is None:
        raise JobError("cannot find the text2mesh command line (cli.py); reinstall the package")
    return [sys.executable, spec.origin]


def last_error(console: Path, returncode: int) -> str:
    """The CLI's one-line error from its console file (its stderr); never a traceback."""
    return error_line(console.read_text(encoding="utf-8", errors="replace") if console.is_file() else "", returncode)


def error_line(stderr: str, returncode: int) -> str:
    """The CLI's one-line error from the text of its stderr; never a traceback."""
    for line in reversed(stderr.splitlines()):
        if line.startswith("error: "):
            return line[len("error: "):]
        if line.startswith('{"error": '):  # a --json command's error (anchor --json)
            try:
                return str(json.loads(line)["error"])
            except (ValueError, KeyError):
                continue
    return f"the run failed (exit status {returncode}) without a message; its console.log is in the run's zip"


class Job:
    """One job of one user, in ``folder``; :meth:`run` and :meth:`resume` yield :class:`Update` as it goes.

    Args:
        folder: the job's folder (the upload is already in it for :meth:`run`).
        max_faces: the app's ``--max-faces``.
        threads: torch threads of the run (the machine's cores shared by the concurrent jobs).
    """

    def __init__(self, folder: AppJobFolder, *, max_faces: int, threads: int, shown_name: str = "the mesh"):
        self.folder = folder
        self.shown_name = shown_name
        self.max_faces = max_faces
        self._env = {**os.environ, "OMP_NUM_THREADS": str(threads), "PYTHONUNBUFFERED": "1"}
        self._process: subprocess.Popen | None = None
        self._cancelled = threading.Event()
        self._lock = threading.Lock()

    @property
    def active(self) -> bool:
        """Whether a subprocess of the job is running."""
        with self._lock:
            return self._process is not None and self._process.poll() is None

    @property
    def cancelled(self) -> bool:
        return self._cancelled.is_set()

    def cancel(self) -> None:
        """Stop the job as Ctrl-C stops the command line: the run saves a checkpoint that :meth:`resume` continues."""
        self._cancelled.set()
        with self._lock:
            if self._process is not None and self._process.poll() is None:
                self._process.send_signal(signal.SIGINT)

    def _start(self, args: list[str]) -> subprocess.Popen:
        with self._lock:
            if self._cancelled.is_set():
                raise _Cancelled
            with open(self.folder.console, "ab") as err, open(self.folder.answer, "wb") as out:
                # a session of its own: a Ctrl-C in the server's terminal reaches the server, which stops each job
                self._process = subprocess.Popen([*cli_program(), *args], stdout=out, stderr=err,
                                                 stdin=subprocess.DEVNULL, env=self._env, start_new_session=True)
            return self._process

    def _error(self, returncode: int) -> JobError:
        """The CLI's message, with the upload's name for our copy's path and the job's id for its folder."""
        message = last_error(self.folder.console, returncode)
        upload = self.folder.uploaded()
        if upload is not None:
            message = message.replace(str(upload), self.shown_name)
        return JobError(message.replace(str(self.folder.path), self.folder.path.name))

    def run(self, settings: JobSettings) -> Iterator[Update]:
        """Search the anchor (with its sheet) and stylize the upload.

        Raises:
            JobError: the CLI refused the input or the run failed (its one-line message).
        """
        mesh = self.folder.uploaded()
        self.folder.request.write_text(json.dumps({"settings": asdict(settings), "upload_name": self.shown_name},
                                                  indent=2), encoding="utf-8")
        try:
            anchor_args = settings.anchor_args(mesh, self.folder.sheet, self.max_faces)
            if anchor_args is not None:
                yield Update("anchor", "searching the anchor view (the sheet shows every candidate)", 0.02)
                anchor = yield from self._anchor(anchor_args)
                yield Update("anchor", f"anchor: azimuth {anchor[0]:.1f}, elevation {anchor[1]:.1f}", 0.05,
                             sheet=self.folder.sheet if self.folder.sheet.is_file() else None)
                settings = replace(settings, anchor=anchor)  # the search stylize would repeat, given to it
            yield from self._stylize(settings.stylize_args(mesh, self.folder.run.path, self.max_faces))
        except _Cancelled:
            yield Update("stopped", "cancelled before the training began: nothing to resume", 0.0)

    def resume(self, iterations: int | None = None) -> Iterator[Update]:
        """Continue the job's stopped run (``stylize --resume``), or extend it to ``iterations``."""
        args = ["stylize", "--resume", str(self.folder.run.path)]
        yield Update("training", "resuming the run", 0.05)
        try:
            yield from self._stylize(args + ([] if iterations is None else ["--iterations", str(iterations)]))
        except _Cancelled:
            yield Update("stopped", "cancelled before the run resumed", 0.0)

    def _heartbeats(self, process: subprocess.Popen, last: Update) -> Iterator[Update]:
        """Repeat ``last`` now and then while ``process`` runs: a caller that goes away (a closed page, a cancelled
        API call) closes this generator only at a yield, and the ``finally`` of the caller then stops the run."""
        try:
            while process.poll() is None:
                time.sleep(_POLL_S)
                yield replace(last, fresh=False)
        finally:
            if process.poll() is None:
                self.cancel()
                process.wait()

    def _anchor(self, args: list[str]) -> Iterator[Update]:
        process = self._start(args)
        yield from self._heartbeats(process, Update("anchor", "searching the anchor view", 0.02))
        if self._cancelled.is_set():
            raise _Cancelled
        if process.returncode != 0:
            raise self._error(process.returncode)
        found = json.loads(self.folder.answer.read_text(encoding="utf-8"))
        return float(found["azimuth"]), float(found["elevation"])

    def _stylize(self, args: list[str]) -> Iterator[Update]:
        process = self._start(args)
        watch = _Watch(self.folder)
        sheet = self.folder.sheet if self.folder.sheet.is_file() else None
        last = Update("training", "loading the mesh and the encoder", 0.05, sheet=sheet)
        try:
            while process.poll() is None:
                update = watch.poll(sheet)
                last = update or last
                yield update or replace(last, fresh=False)  # a yield each poll: see _heartbeats
                time.sleep(_POLL_S)
        finally:
            if process.poll() is None:  # the caller went away (a closed page, a cancelled API call): checkpoint
                self.cancel()
                process.wait()
        if process.returncode == 0:
            yield Update("done", watch.finished_text(), 1.0, live=watch.live, sheet=sheet)
        elif process.returncode == 130 or self._cancelled.is_set():
            state = self.folder.run.read_preview_state() or {}
            resumable = self.folder.run.checkpoint.is_file()
            shown = (f"stopped after iteration {state.get('iteration')} of {state.get('iterations')}; its checkpoint "
                     "is kept: Resume it under 'Your runs' (or stylize --resume the run's zip)") if resumable \
                else "stopped before its first checkpoint"
            yield Update("stopped", shown, watch.fraction, live=watch.live, sheet=sheet)
        else:
            raise self._error(process.returncode)


class _Cancelled(Exception):
    """Cancelled before a subprocess was started."""


class _Watch:
    """Reads a running job's preview: the progress line, the time left and the live mesh as GLB."""

    def __init__(self, folder: AppJobFolder):
        self.folder = folder
        self.live: Path | None = None
        self.fraction = 0.05
        self._seen: tuple | None = None
        self._first: tuple[float, int] | None = None
        self._last_live = 0.0
        self._last_state: dict = {}

    def poll(self, sheet: Path | None) -> Update | None:
        state = self.folder.run.read_preview_state()
        if state is None or not isinstance(state.get("iteration"), int) or not state.get("iterations"):
            return None
        key = (state["iteration"], state["state"])
        if key == self._seen:
            return None
        self._seen, self._last_state = key, state
        now, done, total = time.monotonic(), state["iteration"], state["iterations"]
        if self._first is None:
            self._first = (now, done)
        self.fraction = 0.05 + 0.9 * done / total
        if now - self._last_live >= _LIVE_EVERY_S or state["state"] != "running":
            self._convert(done)
            self._last_live = now
        similarity = state.get("similarity")
        shown = f"iteration {done} of {total}" + ("" if similarity is None else f", similarity {similarity:.4f}")
        started, first = self._first
        if state["state"] == "running" and done > first:
            left = (now - started) / (done - first) * (total - done)
            shown += f", about {_duration(left)} left"
        elif state["state"] == "finishing":
            shown += ", making the outputs (final score, turntable, textures)"
        stage = "finishing" if state["state"] == "finishing" else "training"
        return Update(stage, shown, self.fraction, live=self.live, sheet=sheet)

    def _convert(self, iteration: int) -> None:
        """preview.ply as GLB (the browser's 3D view reads GLB with vertex colours), the older ones removed."""
        import trimesh  # deferred: the server imports it only once a run shows a preview

        try:
            mesh = trimesh.load(self.folder.run.preview.mesh, force="mesh", process=False)
            target = self.folder.live_mesh(iteration)
            mesh.export(target)
        except (OSError, ValueError):  # a preview replaced while read: the next one comes soon
            return
        for old in self.folder.live_meshes():
            if old != target and old != self.live:
                old.unlink(missing_ok=True)
        self.live = target

    def finished_text(self) -> str:
        record = self.folder.run.read_record_or_none()
        score = None if record is None or record.final_score is None else record.final_score.get("targets")
        shown = "" if not score else ", final score " + ", ".join(f"{v:.4f}" for v in score.values())
        return f"done: {self._last_state.get('iterations', '?')} iterations{shown}"


def _duration(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.0f} min"


def make_downloads(folder: AppJobFolder) -> list[Path]:
    """The downloads of a finished run: mesh.glb, the textured OBJ (zip) when there is one, the run folder (zip)."""
    run = folder.run
    files = [run.meshes[2]]
    textured = run.textured
    if textured.obj.is_file():
        parts = [textured.obj, textured.mtl, textured.color, textured.normal, textured.displacement]
        _zip(folder.textured_zip, [(path, path.name) for path in parts if path.is_file()])
        files.append(folder.textured_zip)
    _zip(folder.run_zip, [(path, f"run/{path.name}") for path in sorted(run.path.iterdir()) if path.is_file()])
    return files + [folder.run_zip]


def _zip(target: Path, members: list[tuple[Path, str]]) -> None:
    # written aside and moved into place: a download never sees half a zip
    with atomic_write(target) as stream, zipfile.ZipFile(stream, "w", zipfile.ZIP_DEFLATED) as archive:
        for path, name in members:
            archive.write(path, name)
