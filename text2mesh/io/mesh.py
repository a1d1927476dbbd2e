"""The repaired, normalized triangle mesh every stage works on, and how it is built."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from text2mesh.errors import MeshError
from text2mesh.io.colors import colors_as_float
from text2mesh.io.raw import RawMesh, polygons_from_rows
from text2mesh.io.repair import RepairReport, repair, unique_edges

__all__ = [
    "FRAMES", "UP_AXES", "Normalization", "Mesh", "mesh_from_arrays", "frame_normalization", "reframe",
    "vertex_normals", "build_mesh", "as_numpy", "up_rotation", "check_up",
]

DEFAULT_MAX_FACES = 2_000_000

FRAMES = ("box", "sphere")
"""The frames a mesh is normalized into: "box", the unit bounding box about its centre (its largest
side 1); "sphere", the unit sphere about its vertex centroid (the frame the Text2Mesh reference
implementation stylizes in: with the paper's camera the bounding sphere just fills the view, and
the paper's Fourier sigma and 0.1 displacement bound are relative to it)."""


UP_AXES = ("+x", "-x", "+y", "-y", "+z", "-z")
"""The axes a file may call up (``y`` and ``z`` are accepted for ``+y`` and ``+z``)."""

# Each up axis's rotation onto +y, as rows: Z-up (x, y, z) becomes Y-up (x, z, -y), the conversion
# glTF exporters apply to Z-up scenes; every matrix is a proper rotation (determinant +1).
_UP_ROTATIONS = {
    "+y": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "-y": ((1, 0, 0), (0, -1, 0), (0, 0, -1)),
    "+z": ((1, 0, 0), (0, 0, 1), (0, -1, 0)),
    "-z": ((1, 0, 0), (0, 0, -1), (0, 1, 0)),
    "+x": ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
    "-x": ((0, 1, 0), (-1, 0, 0), (0, 0, 1)),
}


def check_up(up) -> str:
    """``up`` in canonical form (``"+z"``); raise :class:`MeshError` naming the choices otherwise."""
    text = up.strip().lower() if isinstance(up, str) else up
    if isinstance(text, str) and text in ("x", "y", "z"):
        text = "+" + text
    if text not in _UP_ROTATIONS:
        raise MeshError(f"unknown up axis {up!r}; use one of {', '.join(UP_AXES)} (or y, z for +y, +z)")
    return text


def up_rotation(up: str) -> np.ndarray:
    """[3, 3] float64 rotation ``R`` that turns the file's ``up`` axis onto +y (``R @ up == (0, 1, 0)``)."""
    return np.array(_UP_ROTATIONS[check_up(up)], dtype=np.float64)


@dataclass(eq=False)
class Normalization:
    """The similarity that maps the file's frame into a normalized frame (see :data:`FRAMES`).

    ``normalized = (rotation @ original - center) / scale`` and
    ``original = rotation.T @ (normalized * scale + center)``.

    Attributes:
        center: [3] float64, the frame's origin after the rotation (the rotated bounding box's
            centre, or the vertex centroid).
        scale: the frame's unit in the file's units (the box's largest side, or the bounding
            sphere's radius; 1.0 when not normalized).
        up: the file's up axis (one of :data:`UP_AXES`), which the rotation turns onto +y.
    """

    center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    scale: float = 1.0
    up: str = "+y"

    @property
    def rotation(self) -> np.ndarray:
        """[3, 3] float64, the rotation applied before centring (see :func:`up_rotation`)."""
        return up_rotation(self.up)

    def to_original(self, points: np.ndarray) -> np.ndarray:
        """Map [N, 3] normalized points back into the file's frame (float64)."""
        rotated = np.asarray(points, dtype=np.float64) * self.scale + self.center
        return rotated if self.up == "+y" else rotated @ self.rotation

    def to_normalized(self, points: np.ndarray) -> np.ndarray:
        """Map [N, 3] points of the file's frame into the normalized frame (float64)."""
        points = np.asarray(points, dtype=np.float64)
        rotated = points if self.up == "+y" else points @ self.rotation.T
        return (rotated - self.center) / self.scale


@dataclass(eq=False)
class Mesh:
    """A repaired triangle mesh.

    Attributes:
        vertices: [V, 3] float32, in the frame ``normalization`` maps from the file's (see :data:`FRAMES`).
        faces: [F, 3] int64, counter-clockwise as in the file.
        normals: [V, 3] float32, unit length, area-weighted over the welded topology (vertices
            at one position share one normal), never NaN.
        normalization: maps ``vertices`` back to the file's frame (identity when not normalized).
        vertex_map: [V] int64, index of each vertex in the file's vertex list (-1 for vertices
            made by subdivision). For STL, Collada and FBX, whose readers hand every triangle
            corner over separately, the list is that of the merged corners; for scenes (glTF,
            3MF, 3DXML, Collada) the placed geometries' vertex lists appended in the file's
            geometry order, and for archives the members' lists in archive order.
        report: counts of every repair step.
        colors: [V, 3] float32 in [0, 1] from the file, or None when it has none.
        weld: [V] int64, the shading group of each vertex: the lowest index of the vertices at
            its position (:func:`~text2mesh.io.weld.weld_map`); None: every vertex alone. Split
            seam copies keep their own entries in every array and share their group's normal,
            colour and displacement.
        face_map: [F] int64, index of each face's polygon in the file's face list (subdivided
            faces keep their parent's; None: unknown, for meshes built without it).
        parts: the file's named face selections, ``"kind:name"`` -> [K] int64 sorted polygon
            indices of the file (see :attr:`~text2mesh.io.raw.RawMesh.parts`); read them with
            :func:`~text2mesh.io.regions.part_faces`.
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    normalization: Normalization
    vertex_map: np.ndarray
    report: RepairReport
    colors: np.ndarray | None = None
    weld: np.ndarray | None = None
    face_map: np.ndarray | None = None
    parts: dict[str, np.ndarray] = field(default_factory=dict)

    def shading_groups(self) -> np.ndarray:
        """[V] int64 :attr:`weld`, or every vertex its own group when it is None."""
        return np.arange(len(self.vertices), dtype=np.int64) if self.weld is None else self.weld


def as_numpy(value, name: str) -> np.ndarray:
    """``value`` (array-like or torch tensor on any device) as a numpy array."""
    if hasattr(value, "detach"):
        value = value.detach().cpu().numpy()
    try:
        return np.asarray(value)
    except (TypeError, ValueError) as error:
        raise MeshError(f"{name} is not an array ({error}); pass a numpy array or a tensor") from None


def _scatter_add(faces: np.ndarray, values: np.ndarray, count: int) -> np.ndarray:
    """Sum per-face [F, 3] ``values`` into each face's three vertices: [count, 3] float64."""
    corners = faces.reshape(-1)
    return np.stack([np.bincount(corners, np.repeat(values[:, axis], 3), minlength=count) for axis in range(3)], 1)


def _normals_and_fallbacks(vertices: np.ndarray, faces: np.ndarray,
                           weld: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """Unit area-weighted normals [V, 3] float32 and the count of fallbacks; ``weld`` shares them per group."""
    v = vertices.astype(np.float64)
    extent = float(np.abs(v).max()) if v.size else 0.0
    if extent > 0:  # directions do not depend on scale; this keeps cross products in range
        v = v / extent
    face_normals = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    # The unnormalized cross product is twice the face area times the unit normal: summing it is
    # area weighting. Welded, each face adds into its corners' groups.
    corners = faces if weld is None else weld[faces]
    sums = _scatter_add(corners, face_normals, len(v))
    lengths = np.linalg.norm(sums, axis=1)
    vanished = lengths <= 1e-12
    if weld is not None:  # the other members of a group take its normal below
        vanished &= weld == np.arange(len(v))
    fallbacks = int(vanished.sum())
    if fallbacks:
        # Opposite faces can cancel (folds, fins, zero-area fans): fall back to unweighted face
        # directions, then to the direction away from the centroid, then to +z.
        face_length = np.linalg.norm(face_normals, axis=1, keepdims=True)
        unit = np.divide(face_normals, face_length, out=np.zeros_like(face_normals), where=face_length > 0)
        unweighted = _scatter_add(corners, unit, len(v))
        radial = v - v.mean(0) if len(v) else v
        for candidate in (unweighted, radial):
            length = np.linalg.norm(candidate, axis=1)
            use = vanished & (length > 1e-9)
            sums[use], lengths[use] = candidate[use], length[use]
            vanished &= ~use
        sums[vanished], lengths[vanished] = (0.0, 0.0, 1.0), 1.0
    normals = (sums / np.maximum(lengths, 1e-300)[:, None]).astype(np.float32)
    return (normals if weld is None else normals[weld]), fallbacks


def _check_triangles(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise MeshError(f"vertices must have shape [V, 3], got {list(vertices.shape)}")
    if faces.ndim != 2 or faces.shape[1] != 3 or not np.issubdtype(faces.dtype, np.integer):
        raise MeshError(f"faces must be an integer array of shape [F, 3], got {faces.dtype} {list(faces.shape)}")
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise MeshError(f"faces index outside the {len(vertices)} vertices; check the face array")
    if not np.isfinite(vertices).all():
        raise MeshError("vertices contain NaN or infinite values; check what produced them")
    return vertices, faces.astype(np.int64)


def vertex_normals(vertices, faces) -> np.ndarray:
    """Area-weighted unit vertex normals that are never NaN.

    A vertex whose weighted sum vanishes (opposite faces cancelling, only degenerate faces, or no
    face at all) gets the sum of its faces' unit normals, else the direction away from the
    centroid, else +z.

    Args:
        vertices: [V, 3] float array (numpy or tensor).
        faces: [F, 3] integer array into ``vertices``.

    Returns:
        [V, 3] float32 unit vectors.
    """
    v, f = _check_triangles(as_numpy(vertices, "vertices"), as_numpy(faces, "faces"))
    return _normals_and_fallbacks(v, f)[0]


def frame_normalization(vertices: np.ndarray, frame: str | None, up: str = "+y") -> Normalization:
    """The normalization of [V, 3] file-frame ``vertices`` into ``frame`` (None: the file's own frame).

    The one place a frame is defined; :func:`build_mesh` and :func:`reframe` call it. The file's
    ``up`` axis is turned onto +y first (:func:`up_rotation`), then the frame is fitted.
    """
    _check_frame(frame)
    up = check_up(up)
    vertices = np.asarray(vertices, dtype=np.float64)
    if up != "+y":
        vertices = vertices @ up_rotation(up).T
    if frame is None:
        return Normalization(up=up)
    if frame == "box":
        low, high = vertices.min(0), vertices.max(0)
        center, scale = (low + high) / 2, float((high - low).max())
    else:
        center = vertices.mean(axis=0)
        scale = float(np.linalg.norm(vertices - center, axis=1).max())
    return Normalization(center=center, scale=scale if scale > 0 else 1.0, up=up)


def _check_frame(frame) -> None:
    if frame is not None and frame not in FRAMES:
        raise MeshError(f"unknown frame {frame!r}; use one of {', '.join(FRAMES)}, or None for the file's frame")


def _count_edges(report: RepairReport, faces: np.ndarray) -> None:
    """Set ``report``'s edge, non-manifold edge and boundary edge counts to those of ``faces`` [F, 3]."""
    _, counts, _ = unique_edges(faces)
    report.edges, report.nonmanifold_edges, report.boundary_edges = (len(counts), int((counts > 2).sum()),
                                                                     int((counts == 1).sum()))


def build_mesh(raw: RawMesh, source: str, *, max_faces: int, frame: str | None, up: str = "+y") -> Mesh:
    """Repair ``raw``, weld it for shading, wind it consistently, normalize it into ``frame``
    (see :data:`FRAMES`; None: keep the file's) with ``up`` turned onto +y, compute its normals."""
    if not isinstance(max_faces, (int, np.integer)) or isinstance(max_faces, bool) or max_faces < 1:
        raise MeshError(f"max_faces must be a positive integer, got {max_faces!r}")
    # deferred: scipy's graph and tree modules take half a second to import, and --help reads this module
    from text2mesh.io.weld import weld_map, welded_counts
    from text2mesh.io.winding import orient_shells

    _check_frame(frame)
    up = check_up(up)
    repaired = repair(raw, source, int(max_faces))
    # Winding is repaired across split seams (the weld by position), then the weld is final: the
    # copies whose repaired faces point apart (two sides of a double-sided layer) are kept apart.
    oriented = orient_shells(repaired.vertices, repaired.faces, weld_map(repaired.vertices))
    repaired.faces, repaired.report.faces_rewound = oriented.faces, oriented.rewound
    repaired.report.inner_shells_kept, repaired.report.inner_shells_turned = oriented.inner_kept, oriented.inner_turned
    weld = weld_map(repaired.vertices, repaired.faces)
    repaired.report.vertices_welded, repaired.report.welded_positions = welded_counts(weld)
    _count_edges(repaired.report, weld[repaired.faces])  # split seams closed: as shading and winding see it
    normalization = frame_normalization(repaired.vertices, frame, up)
    vertices = normalization.to_normalized(repaired.vertices)
    if np.abs(vertices).max() > np.finfo(np.float32).max:
        raise MeshError(f"{source}: coordinates up to {np.abs(vertices).max():.3g} do not fit in float32; "
                        "load it into a normalized frame")
    vertices = vertices.astype(np.float32)
    normals, fallbacks = _normals_and_fallbacks(vertices, repaired.faces, weld)
    repaired.report.normal_fallbacks = fallbacks
    return Mesh(vertices, repaired.faces, normals, normalization, repaired.vertex_map, repaired.report,
                repaired.colors, weld, repaired.face_map, raw.parts)


def mesh_from_arrays(vertices, faces, *, frame: str | None = "box", colors=None,
                     max_faces: int = DEFAULT_MAX_FACES, up: str = "+y") -> Mesh:
    """Build a :class:`Mesh` from arrays with the same repair, normals and normalization as a file.

    Args:
        vertices: [V, 3] float array (numpy or tensor).
        faces: [F, K] integer array, K >= 3 (polygons of K corners are triangulated).
        frame: the frame to normalize into (see :data:`FRAMES`); None keeps the given coordinates.
        colors: optional [V, 3] float in [0, 1] or uint8 vertex colours.
        max_faces: the largest triangle count accepted.
        up: the axis the arrays call up (see :data:`UP_AXES`), turned onto +y.

    Returns:
        The repaired mesh; ``report.source`` is ``"<arrays>"``.
    """
    v = as_numpy(vertices, "vertices")
    f = as_numpy(faces, "faces")
    if v.ndim != 2 or v.shape[1] != 3 or not np.issubdtype(v.dtype, np.number):
        raise MeshError(f"vertices must be a numeric array of shape [V, 3], got {v.dtype} {list(v.shape)}")
    if f.ndim != 2 or f.shape[1] < 3 or not np.issubdtype(f.dtype, np.integer):
        raise MeshError(f"faces must be an integer array of shape [F, K>=3], got {f.dtype} {list(f.shape)}")
    color_array = None
    if colors is not None:
        color_array = colors_as_float(colors, len(v))
    sizes, corners = polygons_from_rows(f)
    raw = RawMesh(v.astype(np.float64), sizes, corners, color_array)
    return build_mesh(raw, "<arrays>", max_faces=max_faces, frame=frame, up=up)


def reframe(mesh: Mesh, frame: str | None, up: str | None = None) -> Mesh:
    """The same mesh normalized into another frame, from its coordinates in the file's frame.

    Args:
        mesh: a loaded mesh (in any frame).
        frame: one of :data:`FRAMES`, or None for the file's own frame.
        up: the file's up axis to turn onto +y (see :data:`UP_AXES`); None keeps the mesh's.

    Returns:
        A new :class:`Mesh` with the same faces, colours, weld and vertex order (normals turned
        with the frame); exports still return to the file's frame.
    """
    original = mesh.normalization.to_original(mesh.vertices)
    normalization = frame_normalization(original, frame, mesh.normalization.up if up is None else up)
    vertices = normalization.to_normalized(original).astype(np.float32)
    normals = mesh.normals
    if normalization.up != mesh.normalization.up:
        turn = mesh.normalization.rotation @ normalization.rotation.T  # rows: old frame -> file -> new frame
        normals = (np.asarray(normals, dtype=np.float64) @ turn).astype(np.float32)
    return Mesh(vertices, mesh.faces, normals, normalization, mesh.vertex_map, mesh.report, mesh.colors, mesh.weld,
                mesh.face_map, mesh.parts)
