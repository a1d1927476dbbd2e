"""What a stylize run writes into its output directory, each file atomically.

    mesh.ply, mesh.obj, mesh.glb   the stylized mesh (vertex colours) in the input file's frame
    field.pt                       checkpoint: style weights (incl. the Fourier matrix B), settings,
                                   optimiser, scheduler, RNG state, iteration, log: resumable and
                                   re-appliable (:func:`~text2mesh.pipeline.apply.apply_style`)
    render.png, turntable.gif      renders from the anchor and around it
    log.jsonl                      one JSON object per iteration
    loss.png                       loss and similarity curves
    config.json                    every resolved setting, the anchor included

A file is written to a temporary name beside its destination and renamed into place, so a reader
(or a crash) never sees half a file.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from text2mesh.errors import ConfigError
from text2mesh.io import save_mesh
from text2mesh.io.files import atomic_write, write_probe_error

__all__ = [
    "FILE_NAMES",
    "Checkpoint",
    "check_directory",
    "claim_directory",
    "earlier_outputs",
    "release_directory",
    "write_json",
    "write_log",
    "read_log",
    "save_checkpoint",
    "load_checkpoint",
    "save_meshes",
    "save_png",
    "save_gif",
    "plot_log",
]

FILE_NAMES = {
    "ply": "mesh.ply",
    "obj": "mesh.obj",
    "glb": "mesh.glb",
    "checkpoint": "field.pt",
    "render": "render.png",
    "turntable": "turntable.gif",
    "log": "log.jsonl",
    "plot": "loss.png",
    "config": "config.json",
}

CHECKPOINT_FORMAT = "text2mesh-style-field"
CHECKPOINT_VERSION = 1


def check_directory(directory: str | os.PathLike) -> None:
    """Fail early on an output directory that could not be created or written, creating nothing.

    The nearest existing folder on the path (the directory itself, or the ancestor its missing
    folders would be made in) gets a probe file, which is removed at once.

    Raises:
        ConfigError: the path or an ancestor is a file, or that folder is not writable.
    """
    path = Path(directory).expanduser().absolute()
    existing = path
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise ConfigError(f"--out {directory}: {existing} is a file, not a directory; choose another --out")
    error = write_probe_error(existing)
    if error is not None:
        reason = error.strerror or type(error).__name__
        raise ConfigError(f"--out {directory} is not writable ({reason}); choose another --out")


def claim_directory(directory: str | os.PathLike) -> list[Path]:
    """Create ``directory`` (and missing parents) and prove it writable with a probe file.

    Args:
        directory: the output directory.

    Returns:
        The directories this call created, deepest first (for :func:`release_directory`).

    Raises:
        ConfigError: the path is a file, cannot be created or is not writable. Nothing is left behind.
    """
    path = Path(directory).expanduser().absolute()
    if path.exists() and not path.is_dir():
        raise ConfigError(f"--out {directory} is a file, not a directory; choose another --out")
    missing = []
    parent = path
    while not parent.exists():
        missing.append(parent)
        parent = parent.parent
    created: list[Path] = []
    try:
        for folder in reversed(missing):
            folder.mkdir()
            created.insert(0, folder)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as error:
        release_directory(created)
        reason = error.strerror or type(error).__name__
        raise ConfigError(f"--out {directory} is not writable ({reason}); choose another --out") from None
    return created


def earlier_outputs(directory: str | os.PathLike) -> list[Path]:
    """The files of :data:`FILE_NAMES` that already exist in ``directory``."""
    path = Path(directory).expanduser()
    return [path / name for name in FILE_NAMES.values() if (path / name).is_file()]


def release_directory(created: list[Path]) -> None:
    """Remove the directories :func:`claim_directory` created, where they are still empty."""
    for folder in created:
        try:
            folder.rmdir()
        except OSError:
            break


def write_json(path: str | os.PathLike, data) -> None:
    """Write ``data`` as indented JSON, atomically."""
    with atomic_write(path, "w") as stream:
        json.dump(data, stream, indent=2, sort_keys=True)
        stream.write("\n")


def read_json_object(path: str | os.PathLike) -> dict | None:
    """The JSON object in ``path``; None when it is missing, unreadable or not an object."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def write_log(path: str | os.PathLike, records: list[dict]) -> None:
    """Write one JSON object per line, atomically."""
    with atomic_write(path, "w") as stream:
        for record in records:
            stream.write(json.dumps(record, sort_keys=True) + "\n")


def read_log(path: str | os.PathLike) -> list[dict]:
    """The records of a log.jsonl file (a torn last line, from a killed run, is ignored)."""
    records = []
    for line in Path(path).read_text().splitlines():
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return records


@dataclass
class Checkpoint:
    """The resumable state of a run (``field.pt``).

    Attributes:
        config: the resolved settings (``dataclasses.asdict`` of a StylizeConfig).
        anchor: (azimuth, elevation) in degrees.
        iteration: optimisation steps done.
        model: state dict of the style model (the Fourier matrix B is the buffer ``encoding.B``).
        optimizer, scheduler: their state dicts.
        generator: state of the view/augmentation generator (uint8 tensor).
        log: the per-iteration records so far.
        n_vertices: vertex count of the mesh the style was trained on.
        encoder: identity (weights hash) of the encoder the run used.
    """

    config: dict
    anchor: tuple[float, float]
    iteration: int
    model: dict
    optimizer: dict
    scheduler: dict
    generator: torch.Tensor
    log: list[dict]
    n_vertices: int
    encoder: str


def save_checkpoint(path: str | os.PathLike, checkpoint: Checkpoint) -> None:
    """Write ``checkpoint`` atomically with torch.save (tensors moved to the CPU)."""
    payload = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, **dataclasses.asdict(checkpoint)}
    buffer = io.BytesIO()
    torch.save(_to_cpu(payload), buffer)
    with atomic_write(path) as stream:
        stream.write(buffer.getvalue())


def _to_cpu(value):
    if isinstance(value, torch.Tensor):
        return value.detach().cpu()
    if isinstance(value, dict):
        return {k: _to_cpu(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_to_cpu(v) for v in value)
    return value


def load_checkpoint(path: str | os.PathLike,
                    missing: str = "--resume takes the --out directory of an earlier run") -> Checkpoint:
    """Read a ``field.pt`` written by :func:`save_checkpoint`.

    Args:
        path: the file, or a run directory that holds one.
        missing: what the message says to do when there is none.

    Raises:
        ConfigError: missing, unreadable or not a text2mesh checkpoint.
    """
    path = Path(path)
    if path.is_dir():
        path = path / FILE_NAMES["checkpoint"]
    if not path.is_file():
        raise ConfigError(f"{path}: no such checkpoint; {missing}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many kinds for a damaged or foreign file
        raise ConfigError(f"{path}: not a readable checkpoint ({str(error).splitlines()[0][:120]})") from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ConfigError(f"{path} is not a text2mesh style checkpoint")
    if payload.get("version") != CHECKPOINT_VERSION:
        raise ConfigError(f"{path} has checkpoint version {payload.get('version')}; this text2mesh reads {CHECKPOINT_VERSION}")
    fields = {f.name for f in dataclasses.fields(Checkpoint)}
    try:
        checkpoint = Checkpoint(**{k: v for k, v in payload.items() if k in fields})
    except TypeError as error:
        raise ConfigError(f"{path} is an incomplete checkpoint ({error})") from None
    checkpoint.anchor = tuple(float(a) for a in checkpoint.anchor)
    return checkpoint


def save_meshes(mesh, vertices: np.ndarray, colors: np.ndarray, directory: str | os.PathLike) -> list[Path]:
    """Write the stylized mesh as mesh.ply, mesh.obj and mesh.glb in the input file's frame.

    Args:
        mesh: the loaded :class:`~text2mesh.io.Mesh` (its normalization maps back to the file's frame).
        vertices: [V, 3] float, the displaced normalized vertices.
        colors: [V, 3] float in [0, 1], vertex colours.
        directory: the output directory.

    Returns:
        The written paths.
    """
    stylized = dataclasses.replace(mesh, vertices=np.asarray(vertices, dtype=np.float32))
    paths = [Path(directory) / FILE_NAMES[key] for key in ("ply", "obj", "glb")]
    for path in paths:
        save_mesh(stylized, path, colors=np.asarray(colors, dtype=np.float32))
    return paths


def _uint8(image) -> np.ndarray:
    array = image.detach().cpu().numpy() if isinstance(image, torch.Tensor) else np.asarray(image)
    if array.dtype == np.uint8:
        return array
    return np.round(np.clip(array, 0, 1) * 255).astype(np.uint8)


def save_png(path: str | os.PathLike, image) -> Path:
    """Write an [H, W, 3] image (float in [0, 1], or uint8) as PNG, atomically; parents are created.

    Returns:
        The path written.
    """
    with atomic_write(path) as stream:
        Image.fromarray(_uint8(image)).save(stream, format="PNG")
    return Path(path)


def save_gif(path: str | os.PathLike, frames, seconds_per_frame: float = 0.1) -> None:
    """Write [N, H, W, 3] float frames in [0, 1] as a looping GIF, atomically."""
    images = [Image.fromarray(frame) for frame in _uint8(frames)]
    with atomic_write(path) as stream:
        images[0].save(stream, format="GIF", save_all=True, append_images=images[1:],
                       duration=round(seconds_per_frame * 1000), loop=0)


def plot_log(path: str | os.PathLike, records: list[dict]) -> None:
    """Plot the loss and the similarity terms over the iterations as PNG, atomically."""
    # deferred: only the plots need matplotlib, with the Agg backend chosen before anything draws
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    figure = Figure(figsize=(9, 3.5), dpi=100)
    loss_axes, sim_axes = figure.subplots(1, 2)
    steps = [r["iteration"] for r in records]
    loss_axes.plot(steps, [r["loss"] for r in records], color="black", linewidth=1)
    loss_axes.set(xlabel="iteration", ylabel="loss", title="loss")
    for key, colour in (("sim_full", "tab:blue"), ("sim_local", "tab:orange"), ("sim_displ", "tab:green")):
        values = [r.get(key) for r in records]
        if any(v is not None for v in values):
            sim_axes.plot(steps, [np.nan if v is None else v for v in values], color=colour, linewidth=1, label=key[4:])
    sim_axes.set(xlabel="iteration", ylabel="cosine similarity", title="similarity to the target")
    if sim_axes.lines:
        sim_axes.legend(loc="lower right")
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    with atomic_write(path) as stream:
        stream.write(buffer.getvalue())
