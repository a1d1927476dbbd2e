"""Pictures of an anchor search: a contact sheet of the candidates and a score map on the mesh.

The contact sheet shows every candidate render with its rank, angles, score and (in brackets) its
neighbourhood score, by which the candidates are ranked; the winner is framed in red.
The score map colours each vertex by the score of the candidate view that looks straight at it
(the candidate whose direction from the centre is closest to the vertex's), so the mesh itself
shows where the prompt is best seen from, as in the paper's appendix figure.
"""

from __future__ import annotations

import errno
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from text2mesh.errors import ConfigError
from text2mesh.io import save_mesh
from text2mesh.io.files import write_probe_error
from text2mesh.io.images import save_png, tile_sheet
from text2mesh.pipeline.anchor.search import candidate_cameras
from text2mesh.pipeline.render.raycast import raycast_render

if TYPE_CHECKING:
    from text2mesh.io import Mesh
    from text2mesh.pipeline.anchor.search import AnchorResult

__all__ = ["check_output_path", "score_map_colors", "write_score_map", "contact_sheet", "write_contact_sheet"]

_WINNER_RGB = (220, 30, 30)
_LABEL_HEIGHT = 26


def check_output_path(path, suffixes: tuple[str, ...], flag: str) -> Path:
    """Fail early (before any work) on an output path that cannot be written.

    Missing parent folders are fine (they are created when the file is written).

    Args:
        path: the file to be written.
        suffixes: accepted lower-case extensions, e.g. (".png",).
        flag: the command-line flag that named the path, for the message.

    Raises:
        ConfigError: a wrong extension, a directory in the way, or a parent that is a file.
    """
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        raise ConfigError(f"{flag} {path}: the file name must end in {' or '.join(suffixes)}")
    if path.is_dir():
        raise ConfigError(f"{flag} {path} is a directory; give a file name ending in {' or '.join(suffixes)}")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(f"{flag} {path}: {parent} is a file, not a folder")
            error = write_probe_error(parent)
            if error is not None:
                reason = "" if error.errno == errno.ENOENT else f" ({error.strerror or type(error).__name__})"
                raise ConfigError(f"{flag} {path}: folder {parent} is not writable{reason}; choose another path")
            break
    return path


def _directions(azimuth_deg: np.ndarray, elevation_deg: np.ndarray) -> np.ndarray:
    """Unit vectors from the origin toward the candidate cameras: [N, 3] float64.

    Taken from the cameras' eye positions, so they follow the cameras' angle convention exactly.
    """
    eyes = candidate_cameras(azimuth_deg, elevation_deg).eye.detach().cpu().double().numpy()
    return eyes / np.linalg.norm(eyes, axis=1, keepdims=True)


def score_map_colors(mesh: Mesh, result: AnchorResult, colormap: str = "viridis") -> np.ndarray:
    """Colour each vertex by the score of the candidate view that looks most directly at it.

    Args:
        mesh: the searched (normalized, centred) mesh; vertices [V, 3].
        result: the search result whose candidates carry the scores.
        colormap: a matplotlib colormap name; the lowest candidate score maps to its start, the
            highest to its end.

    Returns:
        [V, 3] float32 colours in [0, 1].
    """
    # deferred: only the plots need matplotlib, with the Agg backend chosen before anything draws
    from matplotlib import colormaps

    views = np.array([(c.azimuth, c.elevation, c.score) for c in result.candidates], dtype=np.float64)
    directions = _directions(views[:, 0], views[:, 1])
    points = np.asarray(mesh.vertices, dtype=np.float64)
    lengths = np.linalg.norm(points, axis=1, keepdims=True)
    # A vertex at the centre has no direction of its own: its normal says where it faces.
    fallback = np.asarray(mesh.normals, dtype=np.float64)
    points = np.where(lengths > 1e-9, points / np.maximum(lengths, 1e-12), fallback)
    nearest = np.argmax(points @ directions.T, axis=1)
    scores = views[nearest, 2]
    low, high = views[:, 2].min(), views[:, 2].max()
    unit = (scores - low) / (high - low) if high > low else np.full_like(scores, 0.5)
    return colormaps[colormap](unit)[:, :3].astype(np.float32)


def write_score_map(mesh: Mesh, result: AnchorResult, path) -> Path:
    """Write the mesh coloured by :func:`score_map_colors` (PLY/OBJ/GLB by extension, atomically)."""
    path = Path(path)
    save_mesh(mesh, path, score_map_colors(mesh, result))
    return path


def contact_sheet(
    mesh: Mesh, result: AnchorResult, *, tile_size: int = 128, colors: np.ndarray | None = None
):
    """Render every candidate into one labelled grid, best first, the winner framed.

    Args:
        mesh: the searched mesh; vertices [V, 3] float32, faces [F, 3] int64.
        result: the search result (its candidates are rendered in rank order).
        tile_size: side of each tile in pixels, at least 96.
        colors: the [V, 3] vertex colours in [0, 1] the search rendered with, or None for gray.

    Returns:
        A ``PIL.Image.Image`` in RGB.
    """
    if tile_size < 96:  # the labels need the room
        raise ConfigError(f"contact sheet tiles must be at least 96 pixels, got {tile_size}")
    views = result.candidates
    azimuth = np.array([v.azimuth for v in views])
    elevation = np.array([v.elevation for v in views])
    cameras = candidate_cameras(azimuth, elevation)
    rendered = raycast_render(
        np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.int64), cameras, tile_size, colors=colors
    )
    sheet, draw, corners = tile_sheet(rendered.image.clamp(0, 1).numpy(), _LABEL_HEIGHT)
    cell_h = tile_size + _LABEL_HEIGHT
    for rank, (view, (x, y)) in enumerate(zip(views, corners)):
        winner = rank == 0
        text_rgb = _WINNER_RGB if winner else (0, 0, 0)
        draw.text((x + 3, y + tile_size + 1), f"#{rank + 1} az {view.azimuth:.0f} el {view.elevation:.0f}", fill=text_rgb)
        draw.text((x + 3, y + tile_size + 13), f"{view.score:.3f} ({view.neighbourhood:.3f})", fill=text_rgb)
        if winner:
            draw.rectangle([x, y, x + tile_size - 1, y + cell_h - 1], outline=_WINNER_RGB, width=3)
    return sheet


def write_contact_sheet(
    mesh: Mesh, result: AnchorResult, path, *, tile_size: int = 128, colors: np.ndarray | None = None
) -> Path:
    """Write :func:`contact_sheet` as a PNG, atomically (a failed write leaves no file).

    Args:
        mesh, result, tile_size, colors: as for :func:`contact_sheet`.
        path: the .png file to write.
    """
    path = check_output_path(path, (".png",), "--sheet")
    return save_png(path, np.asarray(contact_sheet(mesh, result, tile_size=tile_size, colors=colors)))
