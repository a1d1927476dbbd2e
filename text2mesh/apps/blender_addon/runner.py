"""The text2mesh command as a child process: its command line, its progress and its outcome.

Nothing here imports bpy, so the tests exercise it outside Blender, and nothing imports text2mesh: the
add-on runs inside Blender's own Python, which has no torch. The run folder's files are therefore named
here by the names the CLI gives them (``text2mesh/pipeline/run/folders.py`` is the one place in the
package that names them; ``tests/apps/test_blender_addon_runner.py`` checks that these names agree).
"""

from __future__ import annotations

import collections
import json
import os
import shlex
import shutil
import signal
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

RECORD = "config.json"
"""The run's record: written when the run starts; its presence makes a folder resumable."""
CHECKPOINT = "field.pt"
TEXTURED = "mesh_textured.glb"
PREVIEW = "preview.json"
PREVIEW_MESH = "preview.ply"
INPUT = "input.obj"
"""The add-on's own files in the run folder: the exported object, and where it stood (see scene_io)."""
PLACEMENT = "blender.json"

INTERRUPTED = 130
"""The CLI's exit status after Ctrl-C / SIGINT, once it has saved its checkpoint."""


class RunError(Exception):
    """A run that could not start or that failed: its message is one line, shown as a Blender report."""


@dataclass
class Request:
    """What the panel asks for, as plain values (the operator copies them out of ``scene.text2mesh``)."""

    prompt: str = ""
    iterations: int = 0
    encoder: str = "ViT-B-32"
    preset: str = ""
    seed: int = 0
    texture: int = 1024
    material: str = "diffuse"
    regions: list[tuple[str, str]] = field(default_factory=list)
    """(usemtl name, prompt) of each material slot with a prompt."""
    regions_cover_all: bool = False
    """Whether the regions hold every face: the CLI then refuses a PROMPT for the faces outside them."""
    extra: str = ""
    """More flags, as typed on a shell (e.g. ``--turntable-frames 0 --views 3``)."""


def find_executable(preferred: str) -> str:
    """The text2mesh console script: the preference when set, otherwise ``text2mesh`` on PATH.

    Raises:
        RunError: when neither names an executable file.
    """
    if preferred:
        path = os.path.expanduser(preferred)
        if os.path.isfile(path) and os.access(path, os.X_OK):
            return path
        raise RunError(f"text2mesh: the executable in the add-on's preferences is not a program: {preferred}")
    found = shutil.which("text2mesh")
    if found is None:
        raise RunError("text2mesh: no text2mesh command on PATH; set its path in the add-on's preferences "
                       "(pip install text2mesh installs it)")
    return found


def stylize_command(executable: str, request: Request, run_dir: Path) -> list[str]:
    """The ``text2mesh stylize`` command line of ``request`` on ``run_dir``'s exported mesh.

    The exported OBJ is Y-up (see scene_io), so ``--up y`` makes the camera's up Blender's +Z. The prompt
    is left out when the regions hold every face (it would style none, and the CLI refuses it) and when
    it is empty with a preset (the preset's prompt is the default); otherwise it is passed as it is, an
    empty one included, so that the CLI, not the add-on, says what is missing.
    """
    command = [executable, "stylize", str(run_dir / INPUT)]
    if not request.regions_cover_all and (request.prompt.strip() or not request.preset):
        command.append(request.prompt)
    command += ["--out", str(run_dir), "--up", "y", "--encoder", request.encoder, "--seed", str(request.seed),
                "--texture", str(request.texture), "--material", request.material]
    if request.iterations > 0:  # 0: the CLI's (or the preset's) own count
        command += ["--iterations", str(request.iterations)]
    if request.preset:
        command += ["--preset", request.preset]
    for name, prompt in request.regions:
        command += ["--region", f"material:{name}", prompt]
    try:
        command += shlex.split(request.extra)
    except ValueError as error:
        raise RunError(f"text2mesh: the extra flags do not parse: {error}") from None
    return command


def resume_command(executable: str, run_dir: Path) -> list[str]:
    """``text2mesh stylize --resume DIR``: the interrupted run continues with its own settings."""
    return [executable, "stylize", "--resume", str(run_dir)]


def resumable(run_dir: str) -> bool:
    """Whether ``run_dir`` holds a run that started (its record and checkpoint) but made no textured copy."""
    folder = Path(run_dir) if run_dir else None
    return bool(folder and (folder / RECORD).is_file() and (folder / CHECKPOINT).is_file()
                and not (folder / TEXTURED).is_file())


def read_progress(run_dir: Path) -> dict | None:
    """The run's preview.json (iteration, iterations, similarity, state), or None before its first."""
    try:
        return json.loads((run_dir / PREVIEW).read_text())
    except (OSError, ValueError):  # not written yet, or caught half-replaced on a system without atomic rename
        return None


def describe(progress: dict | None, last_line: str) -> str:
    """One status-bar line: the iteration and similarity once the preview has them, else the CLI's latest line."""
    if progress and progress.get("iterations"):
        similarity = progress.get("similarity")
        shown = f", similarity {similarity:.4f}" if isinstance(similarity, (int, float)) else ""
        return f"text2mesh: {progress.get('iteration', 0)}/{progress['iterations']} iterations{shown}"
    return f"text2mesh: {last_line}" if last_line else "text2mesh: starting"


class Run:
    """One running command; its stderr is drained by a thread (a full pipe would stall the run)."""

    def __init__(self, command: list[str], run_dir: Path):
        self.command, self.run_dir = command, run_dir
        self.lines: collections.deque[str] = collections.deque(maxlen=200)
        try:
            self.process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                            stderr=subprocess.PIPE, text=True, errors="replace")
        except OSError as error:
            raise RunError(f"text2mesh: cannot start {command[0]}: {error.strerror or error}") from None
        self._reader = threading.Thread(target=self._drain, daemon=True)
        self._reader.start()

    def _drain(self) -> None:
        for line in self.process.stderr:
            if line.strip():
                self.lines.append(line.rstrip("\n"))

    def finished(self) -> bool:
        """Whether the process has exited (and all of its stderr has been read)."""
        if self.process.poll() is None:
            return False
        self._reader.join(timeout=5)
        return True

    def status(self) -> str:
        """The status-bar line of the run as it stands."""
        return describe(read_progress(self.run_dir), self.lines[-1] if self.lines else "")

    def cancel(self) -> None:
        """Ask the run to stop as Ctrl-C does: it saves its checkpoint at the next safe point and exits."""
        if self.process.poll() is None:
            # Windows has no SIGINT for a child: SIGTERM there is TerminateProcess, without a checkpoint
            self.process.send_signal(signal.SIGINT if os.name == "posix" else signal.SIGTERM)

    def wait(self, on_status=None, every: float = 1.0) -> int:
        """Block until the process exits, calling ``on_status(line)`` whenever the status line changes."""
        shown = None
        while not self.finished():
            line = self.status()
            if on_status is not None and line != shown:
                on_status(line)
                shown = line
            time.sleep(every)
        return self.process.returncode

    def error(self) -> str:
        """The one-line error of a failed run: the CLI's ``error: ...`` line, else its last line."""
        for line in reversed(self.lines):
            if line.startswith("error: "):
                return line
        last = self.lines[-1] if self.lines else "no output"
        return f"text2mesh exited with status {self.process.returncode}: {last}"


def read_ply(path: Path) -> tuple:
    """Positions ``[V, 3]``, triangles ``[F, 3]`` and colours ``[V, 3]`` in 0..1 (or None) of a preview.ply.

    Reads the binary little-endian layout the CLI writes (float positions, optional uchar colours and
    float material values, uchar-counted int triangles); numpy ships with Blender.
    """
    import numpy as np

    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    types = {"float": "<f4", "uchar": "u1", "int": "<i4", "double": "<f8"}
    fields, vertices, faces, element = [], 0, 0, None
    for line in header:
        words = line.split()
        if words[:1] == ["element"]:
            element = words[1]
            vertices, faces = (int(words[2]), faces) if element == "vertex" else (vertices, int(words[2]))
        elif words[:1] == ["property"] and element == "vertex":
            fields.append((words[2], types[words[1]]))
    table = np.frombuffer(data, dtype=fields, count=vertices, offset=end)
    triangles = np.frombuffer(data, dtype=[("n", "u1"), ("i", "<i4", (3,))], count=faces,
                              offset=end + table.nbytes)["i"]
    positions = np.stack([table[a] for a in "xyz"], axis=1).astype(np.float32)
    names = table.dtype.names
    colors = (np.stack([table[c] for c in ("red", "green", "blue")], axis=1) / 255.0
              if "red" in names else None)
    return positions, np.ascontiguousarray(triangles), colors
