"""Regions of a run: a part of the mesh with its own prompt, framed and masked.

Each region's prompt is compared with renders framed on the region's bounding sphere, from views
drawn around the anchor that sees the region best. The whole mesh is in those renders, showing
every region's current style, but the gradient of a region's term reaches only the colours and
displacements of its own vertices (:func:`driven_style`): the others are detached. One style
field serves the whole mesh: its trunk learns from every term, and each region (and the rest)
has its own colour and displacement branch, so that no region's prompt pulls another's colours
through shared last layers. ``bench/regions.py`` measured the choice (docs/tutorials/regions.md: Several prompts,
one mesh).
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import warnings
from dataclasses import dataclass

import numpy as np
import torch

from text2mesh.errors import ConfigError
from text2mesh.io.regions import assign_regions
from text2mesh.pipeline.anchor.search import AnchorConfig, flat_warning, search_anchor
from text2mesh.pipeline.field.network import FieldOutput
from text2mesh.pipeline.settings.stylize import StylizeConfig

__all__ = ["Region", "RegionSetup", "select_regions", "prepare_regions", "driven_style", "framed",
           "region_frame", "faces_digest", "check_recorded_faces"]

_log = logging.getLogger(__name__)


@dataclass
class Region:
    """One ``--region NAME PROMPT``.

    Attributes:
        name: as given (a part name or ``@FILE``).
        prompt: its text target.
        faces: [F] bool, the faces it styles (a face in several regions is the last one's).
        driven: [V] bool on the run's device, the vertices its term trains: the corners of its faces
            (None with ``--region-gradient all``: every vertex).
        center: [3] float32 on the run's device, its bounding sphere's centre (vertex centroid) in
            the stylize frame.
        radius: that sphere's radius (> 0).
        anchor: (azimuth, elevation) in degrees of the view that sees it best.
        targets: [1, D] float32, the prompt's embedding.
        geometry_targets: [2, D] the local and displacement terms' targets: the prompt's and
            ``--geometry-prompt``'s, in a run of regions alone (None: ``targets``).
    """

    name: str
    prompt: str
    faces: np.ndarray
    driven: torch.Tensor | None
    center: torch.Tensor
    radius: float
    anchor: tuple[float, float]
    targets: torch.Tensor
    geometry_targets: torch.Tensor | None = None

    def describe(self) -> dict:
        """The region as the run record keeps it."""
        return {"name": self.name, "prompt": self.prompt, "faces": int(self.faces.sum()),
                "faces_sha256": faces_digest(self.faces),
                "anchor": [float(a) for a in self.anchor], "center": [float(c) for c in self.center.cpu()],
                "radius": float(self.radius)}


def faces_digest(faces: np.ndarray) -> str:
    """SHA-256 of the indices of a [F] bool face selection: the same faces, the same digest."""
    return hashlib.sha256(np.flatnonzero(faces).astype(np.int64).tobytes()).hexdigest()


def check_recorded_faces(owner: np.ndarray, config: StylizeConfig, recorded: list[dict] | None, where) -> None:
    """Refuse regions selected again (``owner``, [F] int64) whose faces differ from those the run recorded.

    Raises:
        ConfigError: a region's faces changed (its file, or the mesh's parts, were edited).
    """
    if not recorded or len(recorded) != len(config.regions):  # a record that predates the digests
        return
    for index, ((name, _), kept) in enumerate(zip(config.regions, recorded)):
        digest = kept.get("faces_sha256") if isinstance(kept, dict) else None
        if digest is not None and faces_digest(owner == index) != digest:
            raise ConfigError(f"{where}: --region {name} selects other faces than the run styled (the index file "
                              f"or the mesh's parts were edited); restore them, or start a new run")


def region_frame(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, float]:
    """``(centre [3], radius)`` of the bounding sphere about the centroid of the corners of ``faces``."""
    points = vertices[np.unique(faces)].astype(np.float64)
    center = points.mean(axis=0)
    radius = float(np.linalg.norm(points - center, axis=1).max())
    return center, radius if radius > 0 else 1.0


def framed(vertices: torch.Tensor, region: Region) -> torch.Tensor:
    """[V, 3] vertices moved so that ``region``'s bounding sphere is the unit sphere (the cameras' frame)."""
    return (vertices - region.center) / region.radius


def driven_style(style: FieldOutput, driven: torch.Tensor | None) -> FieldOutput:
    """``style`` whose gradient reaches only the ``driven`` [V] bool vertices (None: all of them)."""
    if driven is None:
        return style
    return style.apply(lambda values: torch.where(driven.view(-1, *[1] * (values.dim() - 1)), values, values.detach()))


def select_regions(mesh, config: StylizeConfig, loaded=None) -> np.ndarray | None:
    """Each face's region, checked before any work: ``[F] int64`` (-1 outside every region), or None
    without regions. Faces in several regions go to the last; a warning line says so for each pair.
    ``loaded`` is the mesh as read when ``mesh`` is its subdivision (vertex index files name its vertices).

    Raises:
        MeshError, ConfigError: a region that cannot be selected, or regions that leave the
            global target (PROMPT, an image or mesh target) no face.
    """
    if not config.regions:
        return None
    owner, notes = assign_regions(mesh, [name for name, _ in config.regions], config.mesh, loaded=loaded)
    for note in notes:
        warnings.warn(note, UserWarning, stacklevel=3)
    if _has_global_target(config) and not (owner < 0).any():
        raise ConfigError("the regions cover every face, so PROMPT (the style of the faces outside them) has none "
                          "to style; drop PROMPT or a --region")
    return owner


def _has_global_target(config: StylizeConfig) -> bool:
    return config.prompt is not None or config.image is not None or bool(config.target_meshes)


def prepare_regions(mesh, owner: np.ndarray | None, config: StylizeConfig, encoder, device: torch.device, *,
                    anchors: list[tuple[float, float]] | None = None) -> RegionSetup:
    """The run's regions, the vertices the global target trains and each vertex's field branch.

    A region's three terms compare with its own prompt. ``--geometry-prompt`` is PROMPT's, like the
    image and mesh targets (the rest's); only in a run of regions alone, where it has no rest to
    shape, do the regions' local and displacement terms compare with it too.

    Args:
        mesh: the mesh as stylized (refined), its faces remembering their file polygons.
        owner: [F] int64 each face's region (:func:`select_regions`), or None without regions.
        config: validated settings. Each region's anchor is searched on the region alone, framed
            on it (``views.anchor`` is the global target's; a region seen from it may hide).
        encoder: the guiding encoder, at the run's precision.
        device: where the run computes.
        anchors: each region's (azimuth, elevation) as the run recorded them (a resumed run keeps
            its own); None: searched.

    Returns:
        :class:`RegionSetup` (empty without regions).
    """
    if owner is None:
        return RegionSetup()
    weld = mesh.shading_groups()
    regions = []
    geometry = None
    if config.geometry_prompt is not None and not _has_global_target(config):
        geometry = encoder.encode_text([config.geometry_prompt]).float().to(device)
    for index, (name, prompt) in enumerate(config.regions):
        faces = owner == index
        center, radius = region_frame(mesh.vertices, mesh.faces[faces])
        if anchors is None:
            anchor = _search_region_anchor(mesh, faces, center, radius, name, prompt, encoder=encoder, config=config)
        else:
            anchor = anchors[index]
        driven = _driven(mesh, faces, weld, device) if config.region_gradient == "own" else None
        own = encoder.encode_text([prompt]).float().to(device)
        regions.append(Region(name, prompt, faces, driven,
                              torch.as_tensor(center, dtype=torch.float32, device=device), radius,
                              (float(anchor[0]), float(anchor[1])), own,
                              None if geometry is None else torch.cat([own, geometry])))
    _log.info("regions: " + "; ".join(f"{r.name} ({int(r.faces.sum())} faces, anchor {r.anchor[0]:.0f} "
                                      f"{r.anchor[1]:.0f}): {r.prompt!r}" for r in regions))
    own = config.region_gradient == "own"
    rest = _driven(mesh, owner < 0, weld, device) if _has_global_target(config) and own else None
    # a vertex on a border takes the later region's branch (and conditioning), as its faces do
    corner_head = np.zeros(len(mesh.vertices), dtype=np.int64)
    np.maximum.at(corner_head, mesh.faces.reshape(-1), np.repeat(owner + 1, 3))
    group_head = np.zeros(len(mesh.vertices), dtype=np.int64)
    np.maximum.at(group_head, weld, corner_head)  # welded copies share one output: one branch
    owners = torch.as_tensor(group_head[weld], device=device)
    return RegionSetup(tuple(regions), rest, owners if config.region_heads else None, owners)


@dataclass
class RegionSetup:
    """What the regions add to a run's scene.

    Attributes:
        regions: one :class:`Region` per ``--region``.
        rest: [V] bool, the vertices the global target trains (the corners of the faces outside
            every region); None: every vertex (no regions, or ``--region-gradient all``).
        heads: [V] int64, each vertex's branch of the style field (0 the rest, k region k); None:
            one branch for all (no regions, or ``--no-region-heads``).
        owners: [V] int64, each vertex's region (0 the rest, k region k), with or without
            per-region branches (``--field xmesh`` conditions each on its region's prompt); None:
            no regions.
    """

    regions: tuple[Region, ...] = ()
    rest: torch.Tensor | None = None
    heads: torch.Tensor | None = None
    owners: torch.Tensor | None = None


def _driven(mesh, faces: np.ndarray, weld: np.ndarray, device) -> torch.Tensor:
    """[V] bool: the corners of ``faces`` and every vertex welded to one (they share one output)."""
    corner = np.zeros(len(mesh.vertices), dtype=bool)
    corner[mesh.faces[faces].reshape(-1)] = True
    group = np.zeros(len(mesh.vertices), dtype=bool)
    group[weld[corner]] = True
    return torch.as_tensor(group[weld], device=device)


def _search_region_anchor(mesh, faces, center, radius, name, prompt, *, encoder, config) -> tuple[float, float]:
    alone = dataclasses.replace(mesh, vertices=((mesh.vertices - center) / radius).astype(np.float32),
                                faces=mesh.faces[faces])
    search = AnchorConfig(elevation_band=tuple(config.views.elevation_band))
    _log.info(f"searching the anchor view of --region {name}: {search.n_views} views of the region alone")
    result = search_anchor(alone, prompt, encoder, search)
    if result.flat:
        advice = "its views are drawn around it all the same (its renders still frame the region)"
        warnings.warn(f"--region {name}: {flat_warning(result, advice)}", UserWarning, stacklevel=4)
    return result.azimuth, result.elevation
