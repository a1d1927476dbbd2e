"""Mesh statistics and the ``info`` command's report."""

from __future__ import annotations

import json
import sys
from dataclasses import asdict, dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from text2mesh.errors import MeshError
from text2mesh.io.files import load_mesh
from text2mesh.io.formats import file_up_and_how
from text2mesh.io.mesh import DEFAULT_MAX_FACES, Mesh, check_up, reframe
from text2mesh.io.repair import unique_edges
from text2mesh.io.regions import part_face_counts
from text2mesh.io.shells import containment_depth
from text2mesh.io.subdivide import edge_length_counts

__all__ = ["MeshStatistics", "mesh_statistics", "outward_closed", "run_info", "coarse_hint", "is_coarse",
           "midpoint_rounds", "up_hint"]


@dataclass
class MeshStatistics:
    """Geometry and topology of a mesh, measured in the input file's frame.

    The topology is the welded one (:mod:`text2mesh.io.weld`): the copies of a split seam are one
    point, as they are for the normals, the winding, the culling and the style field, so a closed
    surface exported with split seams counts as closed. What the file's own vertices make of it
    is kept beside (``unwelded_*``).

    Attributes:
        vertices: vertex count (the file's, none merged).
        faces: triangle count.
        edges: distinct edge count.
        bounds_min: [3] smallest coordinates.
        bounds_max: [3] largest coordinates.
        surface_area: sum of the triangle areas.
        edge_length_min, edge_length_mean, edge_length_max: over the distinct edges.
        nonmanifold_edges: edges of more than two faces.
        boundary_edges: edges of one face.
        components: connected pieces (through shared vertices).
        euler_characteristic: V - E + F, V the welded positions.
        unwelded_boundary_edges: boundary edges between the file's own vertices (split seams open).
        unwelded_components: connected pieces through the file's own vertices.
    """

    vertices: int
    faces: int
    edges: int
    bounds_min: list[float]
    bounds_max: list[float]
    surface_area: float
    edge_length_min: float
    edge_length_mean: float
    edge_length_max: float
    nonmanifold_edges: int
    boundary_edges: int
    components: int
    euler_characteristic: int
    unwelded_boundary_edges: int = 0
    unwelded_components: int = 0

    def lines(self) -> list[str]:
        """Human-readable lines."""
        low = ", ".join(f"{x:.6g}" for x in self.bounds_min)
        high = ", ".join(f"{x:.6g}" for x in self.bounds_max)
        boundary, components = f"boundary edges: {self.boundary_edges}", f"connected components: {self.components}"
        # where the weld closed split seams, say what the file's own vertices would have shown
        if self.unwelded_boundary_edges != self.boundary_edges:
            boundary += f" (after the weld; {self.unwelded_boundary_edges} between the file's own vertices)"
        if self.unwelded_components != self.components:
            components += f" (after the weld; {self.unwelded_components} through the file's own vertices)"
        return [
            f"vertices: {self.vertices}",
            f"faces: {self.faces}",
            f"edges: {self.edges}",
            f"bounds: [{low}] to [{high}]",
            f"surface area: {self.surface_area:.6g}",
            f"edge length: min {self.edge_length_min:.6g}, mean {self.edge_length_mean:.6g}, max {self.edge_length_max:.6g}",
            f"non-manifold edges: {self.nonmanifold_edges}",
            boundary,
            components,
            f"euler characteristic: {self.euler_characteristic}",
        ]


def _pieces(faces: np.ndarray, edges: np.ndarray, count: int) -> int:
    """Connected pieces of the vertices ``faces`` use, joined by ``edges`` [E, 2] (indices below ``count``)."""
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(count, count))
    _, labels = connected_components(graph, directed=False)
    return len(np.unique(labels[np.unique(faces)]))


def mesh_statistics(mesh: Mesh) -> MeshStatistics:
    """Measure ``mesh`` in its original frame (``mesh.normalization`` undone), its topology welded.

    Args:
        mesh: a :class:`Mesh` with at least one face.
    """
    if not isinstance(mesh, Mesh):
        raise MeshError(f"expected a Mesh, got {type(mesh).__name__}")
    vertices = mesh.normalization.to_original(mesh.vertices)
    faces = mesh.faces
    if len(faces) == 0:
        raise MeshError("the mesh has no faces; statistics need at least one triangle")
    n = len(vertices)
    welded = mesh.shading_groups()[faces]
    edges, counts, _ = unique_edges(welded)
    lengths = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)  # a group's first copy stands for it
    area = 0.5 * np.linalg.norm(np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]],
                                         vertices[faces[:, 2]] - vertices[faces[:, 0]]), axis=1).sum()
    own_edges, own_counts, _ = unique_edges(faces)
    return MeshStatistics(
        vertices=n, faces=len(faces), edges=len(edges),
        bounds_min=vertices.min(0).tolist(), bounds_max=vertices.max(0).tolist(),
        surface_area=float(area), edge_length_min=float(lengths.min()), edge_length_mean=float(lengths.mean()),
        edge_length_max=float(lengths.max()), nonmanifold_edges=int((counts > 2).sum()),
        boundary_edges=int((counts == 1).sum()), components=_pieces(welded, edges, n),
        euler_characteristic=int(len(np.unique(welded)) - len(edges) + len(faces)),
        unwelded_boundary_edges=int((own_counts == 1).sum()), unwelded_components=_pieces(faces, own_edges, n))


def outward_closed(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Whether every component of the mesh is closed and consistently wound, and every one a camera
    outside can see is wound outwards.

    Then a camera outside the mesh sees only faces wound counter-clockwise towards it, so a
    renderer may drop the others (back-face culling) without changing the image. A shell inside
    another closed shell is hidden from such a camera whichever way it faces, so the cavities that
    winding repair turns inward (:mod:`text2mesh.io.shells`) do not prevent culling.

    Args:
        vertices: ``[V, 3]`` float positions; faces: ``[F, 3]`` int64 indices.
    """
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) == 0:
        return False
    n = int(faces.max()) + 1
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    keys = np.sort(directed[:, 0] * n + directed[:, 1])
    # Each directed edge exactly once, and its reverse exactly once: closed and consistently wound.
    if (np.diff(keys) == 0).any() or not np.array_equal(keys, np.sort(directed[:, 1] * n + directed[:, 0])):
        return False
    corners = np.asarray(vertices, dtype=np.float64)[faces]
    volumes = np.einsum("ij,ij->i", corners[:, 0], np.cross(corners[:, 1], corners[:, 2]))
    graph = coo_matrix((np.ones(len(directed)), (directed[:, 0], directed[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    # Signed volume per shell: positive when it is wound outwards; only the outermost ones are seen.
    present, shell = np.unique(labels[faces[:, 0]], return_inverse=True)
    seen = containment_depth(vertices, faces, shell, np.ones(len(present), dtype=bool)) == 0
    return bool((np.bincount(shell, weights=volumes)[seen] > 0).all())


COARSE_VERTICES = 5000
"""Fewer vertices than this carry little detail: the style is one colour and displacement per vertex."""
COARSE_EDGE = 0.1
"""Edges longer than this fraction of the bounding radius (about the vertex mean) are coarse."""
_SLACK = 1 + 1e-5
"""Float32 positions: an edge split to exactly COARSE_EDGE of the radius may measure a hair longer."""


def _radius(mesh: Mesh) -> float:
    """The bounding radius about the vertex mean of the mesh's own vertices, in its (normalized) units.

    Vertices a subdivision added (``vertex_map`` -1) are left out: they would move the mean, so
    the radius, and with it the judgement, would drift with the subdivision that is judged. In the
    stylize frame ("sphere") it is 1, the unit of ``--max-edge-length``.
    """
    own = mesh.vertices[mesh.vertex_map >= 0] if (mesh.vertex_map >= 0).any() else mesh.vertices
    own = np.asarray(own, dtype=np.float64)
    return float(np.linalg.norm(own - own.mean(0), axis=1).max()) or 1.0


def _longest_edge(mesh: Mesh) -> float:
    """The longest edge as a fraction of :func:`_radius` (frame-free)."""
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    edges, _, _ = unique_edges(mesh.faces)
    return float(np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1).max()) / _radius(mesh)


def is_coarse(mesh: Mesh) -> bool:
    """Fewer than :data:`COARSE_VERTICES` vertices, or an edge longer than :data:`COARSE_EDGE`."""
    return len(mesh.vertices) < COARSE_VERTICES or _longest_edge(mesh) > COARSE_EDGE * _SLACK


def midpoint_rounds(mesh: Mesh) -> int:
    """The rounds of midpoint subdivision after which ``mesh`` is no longer coarse (0: it is not).

    A round halves every edge and maps (V, E, F) to (V + E, 2E + 3F, 4F), so the count is exact.
    """
    vertices, faces = len(mesh.vertices), len(mesh.faces)
    edges = len(unique_edges(mesh.faces)[0])
    longest, rounds = _longest_edge(mesh), 0
    while vertices < COARSE_VERTICES or longest > COARSE_EDGE * _SLACK:
        vertices, edges, faces, longest, rounds = vertices + edges, 2 * edges + 3 * faces, 4 * faces, longest / 2, rounds + 1
    return rounds


def _edge_length_fix(mesh: Mesh, max_faces: int) -> tuple[float, int] | None:
    """``(edge length, faces)``: the longest ``--max-edge-length`` (two significant digits, in the
    mesh's units) after which ``mesh`` is no longer coarse within ``max_faces``, or None.

    Only the long edges are split, so a CAD mesh of a few huge triangles beside fine detail stays
    small where midpoint subdivision multiplies every face. The split keeps the mesh's own
    vertices, so the radius stays and no edge is left longer than the length: the vertex count
    decides.
    """
    limit = COARSE_EDGE * _radius(mesh) * _SLACK
    start = COARSE_EDGE * _radius(mesh)
    for halvings in range(16):
        length = float(f"{start / 2 ** halvings:.2g}")
        if length > limit:  # rounded up past the threshold
            continue
        counts = edge_length_counts(mesh, length, max_faces=max_faces)
        if counts is None:  # more faces than allowed; a shorter length needs more still
            return None
        if counts[0] >= COARSE_VERTICES:
            return length, counts[1]
    return None


def coarse_hint(mesh: Mesh, *, max_faces: int = DEFAULT_MAX_FACES, refined: Mesh | None = None, subdivide: int = 0,
                max_edge_length: float | None = None) -> str | None:
    """A hint naming the subdivision that makes ``mesh`` fine enough for a style field, else None.

    The hint never names a subdivision that ``max_faces`` refuses: when ``--subdivide`` would
    exceed it (long edges beside many small faces, as CAD exports have), it names a
    ``--max-edge-length`` that fits, and when neither fits, the smaller of the two with the
    ``--max-faces`` it needs. Following it makes the hint go away: ``info`` on the stylized
    (subdivided) mesh.ply says nothing.

    Args:
        mesh: the mesh as loaded, in the frame ``--max-edge-length`` is measured in (the stylize
            frame; ``info`` passes the default "sphere").
        max_faces: ``--max-faces``.
        refined: the mesh after the user's own ``--subdivide`` / ``--max-edge-length``, which is the
            one judged (None: ``mesh``); the hint names flags to use instead of those.
        subdivide, max_edge_length: the user's flags that made ``refined``.
    """
    judged = mesh if refined is None else refined
    if not is_coarse(judged):
        return None
    given = " ".join(([f"--subdivide {subdivide}"] if subdivide else [])
                     + ([f"--max-edge-length {max_edge_length:g}"] if max_edge_length is not None else []))
    state = (f"coarse for a style field ({len(judged.vertices)} vertices, longest edge {_longest_edge(judged):.2f} of the "
             f"bounding radius{' after ' + given if given else ''})")
    instead = f" instead of {given}" if given else ""
    rounds = midpoint_rounds(mesh)
    faces = len(mesh.faces) * 4 ** rounds
    midpoint = f"--subdivide {rounds} (midpoint subdivision: {len(mesh.faces)} -> {faces} faces)"
    # the reference's own remedy first, unless the user chose edge lengths
    if faces <= max_faces and max_edge_length is None:
        return f"{state}: stylize it with {midpoint}{instead}"
    fix = _edge_length_fix(mesh, max_faces)
    if fix is not None:
        return (f"{state}: stylize it with --max-edge-length {fix[0]:g} (splits the long edges only: "
                f"{len(mesh.faces)} -> {fix[1]} faces){instead}")
    if faces <= max_faces:
        return f"{state}: stylize it with {midpoint}{instead}"
    # neither fits: the one with fewer faces, and the --max-faces it needs
    fix = _edge_length_fix(mesh, min(faces - 1, max(4 * max_faces, DEFAULT_MAX_FACES)))
    if fix is not None:
        return (f"{state}: stylize it with --max-edge-length {fix[0]:g} --max-faces {fix[1]} (splits the long edges "
                f"only: {len(mesh.faces)} -> {fix[1]} faces, more than --max-faces {max_faces} allows){instead}")
    return (f"{state}: stylize it with --subdivide {rounds} --max-faces {faces} (midpoint subdivision: "
            f"{len(mesh.faces)} -> {faces} faces, more than --max-faces {max_faces} allows){instead}")


FLAT_DEGREES = 10.0
"""Faces within this angle of an axis count as flat across it."""
BASE_SHARE = 0.025
"""The share of the surface a flat base must have for the up-axis hint. On the paper's own Y-up meshes
the flat area at the box's extremes across another axis is at most 2.0% (a horse's flank), across
+y 3-21% where they stand on a base (vase, lamp, candle)."""


def up_hint(mesh: Mesh, up: str) -> str | None:
    """A one-line hint when a simple cue of the geometry disagrees with the ``up`` axis assumed, else None.

    Measured in the file's frame. The first cue is a flat base: faces within :data:`FLAT_DEGREES` of
    an axis that lie at the bounding box's side across it (the foot of a lamp, the bottom of a vase).
    A base across another axis of at least :data:`BASE_SHARE` of the surface and twice ``up``'s is a
    hint, unless the box is twice as tall along ``up`` as along either other axis (a post's flat
    faces are its sides). Then, unless ``up``'s base is twice any other, the second cue: a box three
    times taller along another axis than along ``up`` and the third.
    """
    axis = "xyz".index(check_up(up)[1])
    vertices = mesh.normalization.to_original(mesh.vertices)
    corners = vertices[mesh.faces]
    cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    area = np.linalg.norm(cross, axis=1)
    unit = np.divide(cross, area[:, None], out=np.zeros_like(cross), where=area[:, None] > 0)
    low, high = vertices.min(0), vertices.max(0)
    extent = high - low
    near = 0.02 * float(extent.max())
    centre = corners.mean(1)
    base = np.zeros(3)
    for k in range(3):
        flat = np.abs(unit[:, k]) >= np.cos(np.radians(FLAT_DEGREES))
        side = (centre[:, k] - low[k] <= near) | (high[k] - centre[:, k] <= near)
        base[k] = area[flat & side].sum() / max(float(area.sum()), 1e-300)
    best = int(np.argmax(base))
    # a thing twice as tall along up as across (a post, a bottle) stands as assumed: its flat faces are sides
    tall_as_assumed = extent[axis] >= 2 * max(extent[k] for k in range(3) if k != axis)
    if base[best] >= BASE_SHARE and best != axis and base[best] >= 2 * base[axis] and not tall_as_assumed:
        name = "xyz"[best]
        return (f"{100 * base[best]:.0f}% of the surface is a flat side across {name} (a base?) against "
                f"{100 * base[axis]:.0f}% across the assumed up {up}: if {name} is up, pass --up {name} (or --up -{name})")
    others = max(base[k] for k in range(3) if k != axis)
    if base[axis] >= BASE_SHARE and base[axis] >= 2 * others:  # it stands on a base across the assumed up
        return None
    tall = int(np.argmax(extent))
    third = 3 - tall - axis
    if tall != axis and extent[tall] >= 3 * max(extent[axis], extent[third]):
        name = "xyz"[tall]
        return (f"the bounding box is {extent[tall] / max(extent[axis], 1e-300):.1f}x taller along {name} than "
                f"along the assumed up {up}: if {name} is up, pass --up {name} (or --up -{name})")
    return None


def run_info(path: str, *, max_faces: int, as_json: bool, stream=None, up: str | None = None) -> int:
    """Load ``path`` and print its statistics, repair report, up axis and hints (text or one JSON object).

    Args:
        up: the up axis to assume; None: the file's own or its format's (:func:`~text2mesh.io.formats.up_of`).

    Returns:
        The exit status (0).
    """
    stream = stream or sys.stdout
    assumed, source = file_up_and_how(path) if up is None else (check_up(up), "given")
    mesh = load_mesh(path, max_faces=max_faces, frame="box")
    statistics = mesh_statistics(mesh)
    # --max-edge-length is measured in stylize's default frame, the unit sphere
    upright, coarse = up_hint(mesh, assumed), coarse_hint(reframe(mesh, "sphere"), max_faces=max_faces)
    parts = part_face_counts(mesh)
    if as_json:
        json.dump({"file": str(path), "statistics": asdict(statistics), "repair": asdict(mesh.report),
                   "up": assumed, "up_hint": upright, "hint": coarse, "parts": parts,
                   "normalization": {"center": mesh.normalization.center.tolist(), "scale": mesh.normalization.scale}},
                  stream, indent=2)
        stream.write("\n")
        return 0
    stream.write(f"{path}\n")
    for line in statistics.lines():
        stream.write(f"  {line}\n")
    stream.write(f"  up axis: {assumed} ({source}; stylize turns it onto the camera's +y)\n")
    stream.write("repair:\n")
    for line in mesh.report.lines():
        stream.write(f"  {line}\n")
    if parts:
        stream.write("parts (stylize --region NAME PROMPT; the kind may be left out where the name is unique):\n")
        for key, count in parts.items():
            stream.write(f"  {key}: {count} faces\n")
    else:
        stream.write("parts: none named (stylize --region @FILE PROMPT selects faces by index)\n")
    for hint in (upright, coarse):
        if hint is not None:
            stream.write(f"hint: {hint}\n")
    return 0
