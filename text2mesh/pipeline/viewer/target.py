"""What the viewer shows: a run folder (its result, or its live preview), a morph folder or a mesh file.

``PATH`` is a stylize output folder (its ``mesh.ply``; the input mesh named by its
``config.json``), a morph folder (its frames, stepped through with ``N`` and ``B``) or any mesh
file. In the window, keys switch between the stylized colours and
plain gray geometry (``C``), show the original mesh beside the result (``O``) and switch to the
textured copy (``T``, ``mesh_textured.obj`` of a run baked with ``--texture``). Without a
display, a screenshot is rendered by Open3D raycasting, which needs no window system at all.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import dataclasses
import os
import sys
import time
from pathlib import Path

from text2mesh.errors import ConfigError, MeshError
from text2mesh.io.mesh import UP_AXES, check_up
from text2mesh.pipeline.run.folders import MorphFolder, RunFolder

__all__ = ["DEFAULT_VIEW", "ViewTarget", "ViewOptions", "resolve_target", "display_available", "check_follow",
           "wait_for_first_preview"]


@dataclasses.dataclass(frozen=True)
class ViewTarget:
    """What to show.

    Attributes:
        mesh_path: the stylized (or any) mesh file.
        original_path: the unstylized input mesh, when known and present; else None.
        anchor: (azimuth, elevation) in degrees of the run's anchor view, when known; views open there.
        frames: the frames of a morph folder, in order (``mesh_path`` is the one shown first).
        textured_path: the run's textured copy (``mesh_textured.obj``), when it was baked.
        up: the files' up axis, shown upwards (+y in the window, as the stylize camera sees it).
        run_folder: the stylize run folder shown, whose live preview ``--follow`` reloads (None otherwise).
    """

    mesh_path: Path
    original_path: Path | None
    anchor: tuple[float, float] | None = None
    frames: tuple[Path, ...] = ()
    textured_path: Path | None = None
    up: str = "+y"
    run_folder: Path | None = None


@dataclasses.dataclass(frozen=True)
class ViewOptions:
    """How to show it.

    Attributes:
        gray: start with plain gray geometry instead of the vertex colours.
        show_original: start with the original mesh beside the result.
        textured: start with the textured copy instead of the vertex colours.
        size: (width, height) of the window or screenshot in pixels.
        follow: reload a run folder's live preview whenever it changes (the camera stays).
    """

    gray: bool = False
    show_original: bool = False
    textured: bool = False
    size: tuple[int, int] = (960, 720)
    follow: bool = False

    def __post_init__(self) -> None:
        width, height = self.size
        if not (16 <= width <= 8192 and 16 <= height <= 8192):
            raise ConfigError(f"--size must be between 16 and 8192 pixels per side, got {width} {height}")


DEFAULT_VIEW = (90.0, 20.0)
"""Azimuth and elevation (degrees) of the view of a mesh that records no anchor."""


def _original_mesh(folder: Path, mesh: str | None) -> Path | None:
    if not isinstance(mesh, str) or not mesh:
        return None
    # A relative path was given relative to where stylize ran; try there and next to the folder.
    for candidate in (Path(mesh), folder / mesh, folder.parent / mesh):
        if candidate.is_file():
            return candidate
    return None


def _up_from_config(config: dict) -> str:
    up = config.get("up")
    return up if isinstance(up, str) and up in UP_AXES else "+y"


def _morph_target(morph: MorphFolder, frame: int) -> ViewTarget:
    path = morph.path
    frames = tuple(morph.frames())  # checks the record
    record = morph.read_record()
    missing = [f.name for f in frames if not f.is_file()]
    if missing:
        raise MeshError(f"{path} lacks {missing[0]} of its {len(frames)} frames; make the morph again")
    if not 0 <= frame < len(frames):
        raise ConfigError(f"--frame {frame}: {path} has frames 0 to {len(frames) - 1}")
    anchor = record.get("anchor")
    anchor = (float(anchor[0]), float(anchor[1])) if isinstance(anchor, list) and len(anchor) == 2 else None
    return ViewTarget(frames[frame], None, anchor, frames, up=_up_from_config(record))


def resolve_target(path, frame: int = 0, up: str | None = None) -> ViewTarget:
    """Find the mesh to show (and its original, or a morph's frames) from a folder or a mesh file path.

    Args:
        path: a stylize output folder holding ``mesh.ply``, a morph folder or a mesh file.
        frame: the morph frame shown first.
        up: the up axis of the files; default: the run's (recorded in its config.json), or for a
            mesh file its format's convention (+z for STL and 3MF, +y otherwise).

    Raises:
        MeshError: the path does not exist or the folder holds no ``mesh.ply`` and no morph.
        ConfigError: ``frame`` given for something other than a morph, or out of its range.
    """
    path = Path(path)
    if up is not None:
        return dataclasses.replace(resolve_target(path, frame), up=check_up(up))
    if path.is_dir() and MorphFolder(path).is_morph():
        return _morph_target(MorphFolder(path), frame)
    if frame != 0:
        raise ConfigError(f"--frame is for a morph folder; {path} is not one")
    if path.is_dir():
        run = RunFolder(path)
        mesh_path = run.shown_mesh()
        if not mesh_path.is_file():
            raise MeshError(f"{path} has no mesh.ply (nor the preview.ply of a running run): give a stylize output "
                            f"folder or a mesh file")
        record = run.read_record(fix="remove or fix it")  # None: a folder with only a mesh.ply
        textured = run.textured.obj if run.textured.obj.is_file() else None
        if record is None:
            return ViewTarget(mesh_path, None, None, textured_path=textured, run_folder=path)
        return ViewTarget(mesh_path, _original_mesh(path, record.config.mesh), record.anchor, textured_path=textured,
                          up=record.up, run_folder=path)
    if not path.is_file():
        raise MeshError(f"{path} does not exist: give a stylize output folder or a mesh file")
    from text2mesh.io.formats import file_up  # deferred: it imports trimesh (2 s), which --follow's checks need not

    return ViewTarget(path, None, up=file_up(path))


def _run_folders_in(folder: Path) -> list[str]:
    """The names of the run folders (a record, a preview or a batch job) right inside ``folder``."""
    try:
        children = sorted(child for child in folder.iterdir() if child.is_dir())
    except OSError:
        return []
    return [child.name for child in children if RunFolder(child).is_run()]


def check_follow(folder, wait_for_run: bool = False) -> None:
    """Refuse, in one line, a ``--follow`` that would wait on something no run will ever write.

    Args:
        folder: the path given to ``view --follow``.
        wait_for_run: a folder that does not exist yet is one a run is about to make (``--wait-for-run``).

    Raises:
        MeshError: the path does not exist (unless ``wait_for_run``) or is a file.
        ConfigError: a morph folder, or a folder that holds run folders rather than being one.
    """
    folder = Path(folder)
    if not folder.exists():
        if wait_for_run:
            return
        raise MeshError(f"--follow {folder}: no such folder; check the path (for a run about to start there, add "
                        f"--wait-for-run)")
    if not folder.is_dir():
        raise MeshError(f"--follow takes a stylize run folder; {folder} is a file")
    if MorphFolder(folder).is_morph():
        raise ConfigError(f"--follow reloads a running stylize run's preview and {folder} is a morph folder; view it "
                          f"without --follow (N and B step through its frames)")
    run = RunFolder(folder)
    own = run.is_run() or run.shown_mesh().is_file()
    runs = [] if own else _run_folders_in(folder)
    if runs:
        shown = ", ".join(runs[:3]) + (", ..." if len(runs) > 3 else "")
        raise ConfigError(f"--follow {folder}: this folder holds run folders ({shown}) rather than being one; follow "
                          f"one of them, e.g. view {folder / runs[0]} --follow")


def _waiting_for(folder: Path) -> str:
    """The line that says what ``--follow`` waits for in ``folder`` and how to stop waiting."""
    if not folder.exists():
        what = f"waiting for {folder} to appear and show a first preview (stylize --out {folder} makes it)"
    else:
        try:
            record = RunFolder(folder).read_record()
        except ConfigError:
            record = None
        if record is not None and record.config.output.preview_every == 0:
            what = (f"waiting for {RunFolder(folder).mesh_ply}: its run writes no preview (--preview-every 0), so the view opens "
                    f"when the run has finished")
        else:
            what = (f"waiting for the first preview of {folder} (stylize writes one after its set-up and then every "
                    f"--preview-every iterations)")
    return f"{what}; Ctrl-C stops waiting"


def wait_for_first_preview(folder, poll_s: float = 0.25, timeout_s: float | None = None) -> None:
    """Block until the run folder ``folder`` has something to show (a preview or a mesh.ply), for
    ``--follow`` opened as a run starts; says in one line what it waits for, once, if it has to wait.

    Call :func:`check_follow` first: this waits on whatever it is given.

    Raises:
        MeshError: nothing appeared within ``timeout_s`` seconds.
    """
    folder = Path(folder)
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    announced = False
    while not RunFolder(folder).shown_mesh().is_file():
        if not announced:
            print(_waiting_for(folder), flush=True)
            announced = True
        if deadline is not None and time.monotonic() > deadline:
            raise MeshError(f"{folder}: no preview.ply or mesh.ply appeared within {timeout_s:g} s; is a run writing "
                            f"there (with --preview-every above 0)?")
        time.sleep(poll_s)


def display_available() -> bool:
    """Whether a window can be opened: on Linux an X server must answer on $DISPLAY."""
    if not sys.platform.startswith("linux"):
        return True
    if not os.environ.get("DISPLAY"):
        return False
    library = ctypes.util.find_library("X11")
    if library is None:
        return True  # cannot ask without Xlib; let the window system decide
    xlib = ctypes.CDLL(library)
    xlib.XOpenDisplay.restype = ctypes.c_void_p
    xlib.XOpenDisplay.argtypes = [ctypes.c_char_p]
    xlib.XCloseDisplay.argtypes = [ctypes.c_void_p]
    connection = xlib.XOpenDisplay(None)
    if not connection:
        return False
    xlib.XCloseDisplay(connection)
    return True


