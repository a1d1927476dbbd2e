"""The scene a run reads, prepared once: the mesh as stylized, its targets, the encoder and the anchor."""

from __future__ import annotations

import hashlib
import logging
import warnings
from dataclasses import dataclass

import numpy as np
import torch

from text2mesh.encoders import load_encoder
from text2mesh.encoders.demo.vocabulary import check_demo_prompt
from text2mesh.errors import ConfigError
from text2mesh.io import load_mesh, subdivide_midpoint, subdivide_to_edge_length
from text2mesh.io.repair import TEXTURE_COORDINATES_DROPPED
from text2mesh.io.statistics import coarse_hint, outward_closed
from text2mesh.pipeline.anchor.search import AnchorConfig, flat_warning, search_anchor
from text2mesh.pipeline.settings.stylize import StylizeConfig
from text2mesh.pipeline.train.conditioning import Conditioning, field_conditioning
from text2mesh.pipeline.train.regions import Region, check_recorded_faces, prepare_regions, select_regions
from text2mesh.pipeline.train.targets import TargetMesh, check_target_files, embed_targets, read_target_meshes

__all__ = ["Scene", "prepare_scene", "load_source_mesh", "source_regions", "mesh_fingerprint", "guide_encoder_key",
           "load_guide_encoder", "DEFAULT_IMAGE_ANCHOR"]

_log = logging.getLogger(__name__)


DEFAULT_IMAGE_ANCHOR = (90.0, 0.0)
"""Anchor (degrees) of an image-only run without --anchor: the front view, camera on +z."""


@dataclass
class Scene:
    """Everything an iteration reads, prepared once per run.

    Attributes:
        mesh: the loaded, normalized mesh.
        vertices: [V, 3] float32 normalized positions on the run's device.
        normals: [V, 3] float32 unit vertex normals (the displacement directions).
        faces: [F, 3] int64.
        encoder: the frozen encoder.
        targets: [T, D] float32 target embeddings of the full term (text and/or image), computed once.
        anchor: (azimuth, elevation) in degrees.
        render_size: side of the renders in pixels.
        geometry_targets: [T', D] targets of the local and displacement terms (None: ``targets``).
        target_names: one name per row of ``targets`` ("text: ...", "image: ...").
        frame: the stylize frame ("sphere" or "box") displaced meshes are re-normalized into.
        target_meshes: the mesh targets, rendered every iteration from its views.
        cull_backfaces: the mesh is closed and wound outwards, so the renders skip its back faces
            (the same images, about half the rasterization); open meshes are drawn two-sided.
        weld: [V] int64 each vertex's weld group (``mesh.weld``): the field's output of the group
            is every member's; None when no two vertices share a position.
        regions: the ``--region`` parts, each with its own prompt, framing and anchor.
        rest: [V] bool, the vertices the global targets train when there are regions (the
            corners of the faces outside them); None: every vertex.
        heads: [V] int64, each vertex's branch of the style field (see
            :class:`~text2mesh.pipeline.train.regions.RegionSetup`); None: one branch.
        conditioning: the embeddings that condition a ``--field xmesh`` run's gates and each
            vertex's row (:mod:`~text2mesh.pipeline.train.conditioning`); None for ``nsf``.
    """

    mesh: object
    vertices: torch.Tensor
    normals: torch.Tensor
    faces: torch.Tensor
    encoder: object
    targets: torch.Tensor
    anchor: tuple[float, float]
    render_size: int
    geometry_targets: torch.Tensor | None = None
    target_names: tuple[str, ...] = ()
    frame: str = "sphere"
    target_meshes: tuple[TargetMesh, ...] = ()
    cull_backfaces: bool = False
    weld: torch.Tensor | None = None
    regions: tuple[Region, ...] = ()
    rest: torch.Tensor | None = None
    heads: torch.Tensor | None = None
    conditioning: Conditioning | None = None

    @property
    def has_global_target(self) -> bool:
        """The run has a PROMPT, image or mesh target besides its regions' prompts."""
        return len(self.targets) > 0 or bool(self.target_meshes)


def load_source_mesh(config: StylizeConfig):
    """The mesh a run stylizes: ``config.mesh`` loaded into its frame (``config.up`` turned onto +y)
    and refined as it asks."""
    return _refined(_loaded(config), config)


def source_regions(config: StylizeConfig) -> tuple[object, np.ndarray | None]:
    """``(the mesh as stylized, each of its faces' region)``: the regions of ``config.regions``
    selected again in ``config.mesh`` (see :func:`~text2mesh.pipeline.train.regions.select_regions`)."""
    loaded = _loaded(config)
    mesh = _refined(loaded, config)
    return mesh, select_regions(mesh, config, loaded)


def _loaded(config: StylizeConfig):
    return load_mesh(config.mesh, max_faces=config.max_faces, frame=config.frame, up=config.up or "+y")


def mesh_fingerprint(mesh) -> str:
    """Hash of the mesh as stylized (positions in the stylize frame and faces): same mesh, same hash."""
    digest = hashlib.sha256(np.ascontiguousarray(mesh.vertices, dtype=np.float32).tobytes())
    digest.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    return digest.hexdigest()


def _refined(mesh, config: StylizeConfig):
    """``mesh`` subdivided as ``--subdivide`` and ``--max-edge-length`` ask, within ``--max-faces``."""
    if config.subdivide:
        faces = len(mesh.faces) * 4 ** config.subdivide
        if faces > config.max_faces:
            raise ConfigError(f"--subdivide {config.subdivide} would make {faces} faces of {len(mesh.faces)}, more "
                              f"than --max-faces {config.max_faces}; subdivide less or raise --max-faces")
        mesh = subdivide_midpoint(mesh, config.subdivide)
    if config.max_edge_length is not None:
        mesh = subdivide_to_edge_length(mesh, config.max_edge_length, max_faces=config.max_faces)
    if config.subdivide or config.max_edge_length is not None:
        _log.info(f"subdivided: {len(mesh.vertices)} vertices, {len(mesh.faces)} faces")
    return mesh


def prepare_scene(config: StylizeConfig, device: torch.device, encoder=None, *,
                  recorded_regions: list[dict] | None = None) -> Scene:
    """Load the mesh, the target meshes and the encoder, embed the targets and settle the anchor view.

    Args:
        config: validated settings; ``views.anchor`` None means: search it (with a text target)
            or :data:`DEFAULT_IMAGE_ANCHOR` (image and mesh targets only).
        device: where the run computes.
        encoder: an already loaded encoder to use instead of loading ``config.clip``; it runs at
            ``config.clip.precision`` (a copy sharing its weights when that differs).
        recorded_regions: the regions a resumed run recorded (``resolved.regions``): their faces must
            be selected again, and their anchors are kept (None: a new run; anchors searched).
    """
    loaded = _loaded(config)
    mesh = _refined(loaded, config)
    if mesh.report.texture_coordinates_dropped:
        warnings.warn(f"{config.mesh}: {TEXTURE_COORDINATES_DROPPED}", UserWarning, stacklevel=2)
    if config.clip.encoder == "demo":
        for flag, text in (("PROMPT", config.prompt), ("--geometry-prompt", config.geometry_prompt),
                           *((f"--region {name}", prompt) for name, prompt in config.regions)):
            if text is not None:
                check_demo_prompt(text, flag, config.clip.allow_unknown_words)
    owner = select_regions(mesh, config, loaded)  # before the slow encoder load: an unknown part name fails at once
    anchors = None
    if recorded_regions and owner is not None and len(recorded_regions) == len(config.regions):
        check_recorded_faces(owner, config, recorded_regions, f"--resume {config.resume}")
        anchors = [tuple(region["anchor"]) for region in recorded_regions]
    check_target_files(config)  # a bad target file fails before the slow encoder load
    target_meshes = read_target_meshes(config, device)
    if encoder is None:
        encoder = load_guide_encoder(config, device)
    encoder = encoder.at_precision(config.clip.precision)
    targets = embed_targets(encoder, config, target_meshes)
    anchor = config.views.anchor
    if anchor is None:
        anchor = (_search_anchor(mesh, config.prompt, encoder, config.views.elevation_band) if config.prompt
                  else DEFAULT_IMAGE_ANCHOR)
    geometry = None if targets.geometry is None else targets.geometry.to(device)
    regions = prepare_regions(mesh, owner, config, encoder, device, anchors=anchors)
    render_size = config.views.render_size or encoder.image_size
    conditioning = None
    if config.network.field and config.network.architecture == "xmesh":
        conditioning = field_conditioning(config, encoder, targets.embeddings, targets.names, target_meshes,
                                          regions=regions.regions, owners=regions.owners, anchor=anchor,
                                          size=render_size)
    weld = mesh.shading_groups()
    # once everything the user gave has been accepted: judged after the user's own subdivision, and
    # the advice (flags to use instead) fits within --max-faces
    advice = coarse_hint(loaded, refined=mesh, max_faces=config.max_faces, subdivide=config.subdivide,
                         max_edge_length=config.max_edge_length)
    if advice is not None:
        warnings.warn(f"{config.mesh}: {advice}", UserWarning, stacklevel=2)
    return Scene(
        mesh=mesh,
        vertices=torch.as_tensor(mesh.vertices, dtype=torch.float32, device=device),
        normals=torch.as_tensor(mesh.normals, dtype=torch.float32, device=device),
        faces=torch.as_tensor(mesh.faces, dtype=torch.int64, device=device),
        encoder=encoder,
        targets=targets.embeddings.to(device),
        anchor=(float(anchor[0]), float(anchor[1])),
        render_size=render_size,
        geometry_targets=geometry,
        target_names=targets.names,
        frame=config.frame,
        target_meshes=target_meshes,
        cull_backfaces=outward_closed(mesh.vertices, weld[mesh.faces]),
        weld=torch.as_tensor(weld, device=device) if (weld != np.arange(len(weld))).any() else None,
        regions=regions.regions,
        rest=regions.rest,
        heads=regions.heads,
        conditioning=conditioning,
    )


def guide_encoder_key(config: StylizeConfig, device: torch.device) -> tuple:
    """What identifies the encoder :func:`load_guide_encoder` loads: equal keys, interchangeable encoders."""
    clip = config.clip
    random_weights = clip.pretrained.lower() == "none" and clip.clip_weights is None
    return (clip.encoder, clip.pretrained, clip.clip_weights, str(device),
            config.optimizer.seed if random_weights else None)


def load_guide_encoder(config: StylizeConfig, device: torch.device):
    """The encoder that guides a run: ``config.clip`` on ``device``."""
    _log.info(f"loading the encoder {config.clip.encoder}")
    pretrained = None if config.clip.pretrained.lower() == "none" else config.clip.pretrained
    # randomly initialised weights (--pretrained none) follow the run's seed too
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.optimizer.seed)
        return load_encoder(config.clip.encoder, pretrained, weights=config.clip.clip_weights, device=device)


def _search_anchor(mesh, prompt: str, encoder, elevation_band: tuple[float, float]) -> tuple[float, float]:
    config = AnchorConfig(elevation_band=tuple(elevation_band))
    _log.info(f"searching the anchor view: {config.n_views} views rendered and scored against the prompt")
    result = search_anchor(mesh, prompt, encoder, config)
    if result.flat:
        warnings.warn(flat_warning(result), UserWarning, stacklevel=2)
    return result.azimuth, result.elevation
