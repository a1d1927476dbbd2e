"""The web app's data directory: a folder per user, their jobs, uploads taken in, old runs removed.

Layout under the data directory::

    users/<user key>/<job id>/     an AppJobFolder (upload, request.json, anchor sheet, run/, downloads)
    users/<user key>/staged/       uploads checked by ``info`` and not yet given to a job
    examples/                      the bundled example meshes, written at start

A user key is a digest of the user's identity (a browser's own random id, or an API client's
session), so no folder name carries what a user typed; an upload's name is only shown, never used
as a path: the file is copied under a name of ours with a suffix of checked characters.
"""

from __future__ import annotations

import hashlib
import re
import secrets
import shutil
import subprocess
import time
from pathlib import Path, PurePosixPath

from text2mesh.pipeline.app.jobs import JobError, cli_program, error_line
from text2mesh.pipeline.run.folders import AppJobFolder

__all__ = ["Store", "UploadLimits"]

_SUFFIX_PART = re.compile(r"\.[a-z0-9]{1,6}")
_COMPRESSED = (".gz", ".bz2")
_JOB_ID = re.compile(r"\d{8}-\d{6}-[0-9a-f]{6}")
_STAGED = "staged"


class UploadLimits:
    """What an upload may be.

    Args:
        max_mb: the largest file in megabytes.
        max_faces: the most triangles (the CLI's ``--max-faces``).
    """

    def __init__(self, max_mb: float, max_faces: int):
        self.max_bytes = int(max_mb * 1024 * 1024)
        self.max_mb = max_mb
        self.max_faces = max_faces


def _suffix(name: str) -> str:
    """The upload's format suffix (``.obj``, ``.ply.gz``, ``.tar.bz2``), lower case, of checked characters only."""
    parts = PurePosixPath(PurePosixPath(name.replace("\\", "/")).name.lower()).suffixes
    taken = parts[-2:] if len(parts) >= 2 and parts[-1] in _COMPRESSED else parts[-1:]
    if not taken or not all(_SUFFIX_PART.fullmatch(part) for part in taken):
        raise JobError(f"{PurePosixPath(name).name or 'the upload'}: no mesh file extension (.obj, .ply, .glb, ...)")
    return "".join(taken)


class Store:
    """The data directory of one app.

    Args:
        root: the data directory (made if missing).
        limits: what uploads may be.
        keep_hours: jobs untouched for longer are removed by :meth:`remove_old`.
    """

    def __init__(self, root: str | Path, limits: UploadLimits, keep_hours: float):
        self.root = Path(root).resolve()
        self.limits = limits
        self.keep_s = keep_hours * 3600
        (self.root / "users").mkdir(parents=True, exist_ok=True)

    def user_dir(self, owner: str) -> Path:
        key = hashlib.sha256(owner.encode("utf-8")).hexdigest()[:24]
        return self.root / "users" / key

    def new_job(self, owner: str) -> AppJobFolder:
        """A fresh job folder of ``owner``, named by the time and a random part."""
        job_id = f"{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(3)}"
        folder = AppJobFolder(self.user_dir(owner) / job_id)
        folder.path.mkdir(parents=True)
        return folder

    def job(self, owner: str, job_id: str) -> AppJobFolder:
        """``owner``'s job ``job_id``.

        Raises:
            JobError: no such job of this user (or not a job id at all).
        """
        folder = AppJobFolder(self.user_dir(owner) / job_id)
        if not _JOB_ID.fullmatch(job_id or "") or not folder.path.is_dir():
            raise JobError(f"no run {job_id!r} among your runs (runs are removed {self.keep_s / 3600:g} h after "
                           "their last change)")
        return folder

    def jobs(self, owner: str) -> list[AppJobFolder]:
        """``owner``'s jobs, the newest first."""
        folder = self.user_dir(owner)
        if not folder.is_dir():
            return []
        return [AppJobFolder(path) for path in sorted(folder.iterdir(), reverse=True)
                if path.is_dir() and _JOB_ID.fullmatch(path.name)]

    def take_upload(self, source: str | Path, name: str, target: Path | AppJobFolder) -> Path:
        """Copy an uploaded file into the app's folders under a name of ours; returns the copy.

        Args:
            source: the uploaded file (Gradio's temporary copy).
            name: the name it was uploaded under: only its suffix is used, after checking.
            target: a job folder (the copy is its upload), or a folder of staged uploads.

        Raises:
            JobError: no file, a file over the size limit, or a name without a usable suffix.
        """
        source = Path(source)
        if not source.is_file():
            raise JobError("no mesh file was uploaded")
        size = source.stat().st_size
        if size > self.limits.max_bytes:
            raise JobError(f"{PurePosixPath(name).name}: {size / 2**20:.1f} MB, more than this app's limit of "
                           f"{self.limits.max_mb:g} MB")
        suffix = _suffix(name)
        if isinstance(target, AppJobFolder):
            copy = target.upload(suffix)
        else:
            target.mkdir(parents=True, exist_ok=True)
            copy = target / f"{secrets.token_hex(8)}{suffix}"
        shutil.copyfile(source, copy)
        return copy

    def stage(self, owner: str, source: str | Path, name: str) -> Path:
        """Take an upload in for ``owner`` before any job uses it (:meth:`take_upload`)."""
        return self.take_upload(source, name, self.user_dir(owner) / _STAGED)

    def staged(self, path: str | Path) -> Path:
        """A staged upload, checked to be one (a browser sends its path back).

        Any user's staged folder is accepted: a page can upload before its first load has given it its own id,
        and a staged name is 16 random hex digits that only the uploading page was told.

        Raises:
            JobError: not a staged upload (any more).
        """
        candidate = Path(path).resolve()
        users = (self.root / "users").resolve()
        if candidate.parent.name != _STAGED or candidate.parent.parent.parent != users or not candidate.is_file():
            raise JobError("upload the mesh again: this app no longer has it")
        return candidate

    def mesh_info(self, path: Path, shown_name: str) -> tuple[str, list[str]]:
        """What ``info`` says of ``path`` (the upload's name shown in place of ours) and its named parts.

        Raises:
            JobError: the CLI's one-line message for a file it cannot read.
        """
        done = subprocess.run([*cli_program(), "info", str(path), "--max-faces", str(self.limits.max_faces)],
                              capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)
        if done.returncode != 0:
            raise JobError(error_line(done.stderr, done.returncode).replace(str(path), shown_name))
        text = done.stdout.replace(str(path), shown_name)
        return text, _parts(text)

    def remove_old(self, running: set[Path]) -> int:
        """Remove the jobs and staged uploads untouched for longer than the app keeps them; returns how many."""
        cutoff, removed = time.time() - self.keep_s, 0
        for user in (self.root / "users").iterdir():
            if not user.is_dir():
                continue
            for entry in list(user.iterdir()):
                if entry.resolve() in running:
                    continue
                if entry.name == _STAGED:
                    for staged in entry.iterdir():
                        if staged.stat().st_mtime < cutoff:
                            staged.unlink(missing_ok=True)
                            removed += 1
                elif _JOB_ID.fullmatch(entry.name) and _newest(entry) < cutoff:
                    shutil.rmtree(entry, ignore_errors=True)
                    removed += 1
        return removed

    def examples(self) -> dict[str, Path]:
        """The bundled example meshes (procedural, written once): shown name -> file."""
        from text2mesh.io import procedural

        folder = self.root / "examples"
        folder.mkdir(exist_ok=True)
        made = {}
        vertices, faces, labels, names = procedural.banded_sphere()
        meshes = {"banded sphere (parts left, middle, right)": ("banded_sphere.obj", vertices, faces, labels, names)}
        for shown, (make, file) in {"vase": (procedural.vase, "vase.obj"),
                                    "torus": (procedural.torus, "torus.obj")}.items():
            vertices, faces = make()
            meshes[shown] = (file, vertices, faces, [0] * len(faces), [file.split(".")[0]])
        for shown, (file, vertices, faces, labels, names) in meshes.items():
            path = folder / file
            if not path.is_file():
                path.write_text(procedural.parts_obj(vertices, faces, labels, names), encoding="utf-8")
            made[shown] = path
        return made


def _newest(folder: Path) -> float:
    """The latest change of anything in ``folder`` (a run still writing counts as touched)."""
    return max([folder.stat().st_mtime, *(path.stat().st_mtime for path in folder.rglob("*"))])


def _parts(info_text: str) -> list[str]:
    """The part names of ``info``'s ``parts (...)`` block (``  group:seat: 2400 faces`` lines)."""
    lines = info_text.splitlines()
    start = next((i for i, line in enumerate(lines) if line.startswith("parts (")), None)
    if start is None:
        return []
    parts = []
    for line in lines[start + 1:]:
        if not line.startswith("  ") or ": " not in line:
            break
        parts.append(line.strip().rsplit(": ", 1)[0])
    return parts
