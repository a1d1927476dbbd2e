"""One iteration of the stylize loop, and the scene it reads.

The forward of an iteration (:func:`embed_terms`), the reference implementation's recipe: the
field gives every vertex a colour and a displacement; the displaced mesh is re-normalized into
the stylize frame; ``n_views`` cameras (the anchor, and draws around it) see it in colour, and a
fresh draw of cameras sees it in plain gray; the coloured renders get ``--augs`` whole-image
draws and ``--local-augs`` cropped draws, the gray ones ``--displ-augs`` cropped draws, each draw
shared by all views; every image goes through the encoder in one batch. :func:`iteration_step`
adds the loss and its backward. The gray render carries no colour, so its term reaches only the
shared and displacement layers.
"""

from __future__ import annotations

import hashlib
import logging
import time
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import torch

from text2mesh.encoders import load_encoder
from text2mesh.encoders.demo.vocabulary import check_demo_prompt
from text2mesh.errors import ConfigError
from text2mesh.io import load_mesh, subdivide_midpoint, subdivide_to_edge_length
from text2mesh.io.repair import TEXTURE_COORDINATES_DROPPED
from text2mesh.io.statistics import coarse_hint, is_coarse, outward_closed
from text2mesh.pipeline.anchor import AnchorConfig, flat_warning, search_anchor
from text2mesh.pipeline.augment import augment_views
from text2mesh.pipeline.cameras import look_at_cameras
from text2mesh.pipeline.config import StylizeConfig, view_spread
from text2mesh.pipeline.field import FieldOutput, displace, renormalize
from text2mesh.pipeline.losses import Similarities, stylize_loss
from text2mesh.pipeline.shading import render
from text2mesh.pipeline.targets import TargetMesh, check_target_files, embed_targets, read_target_meshes
from text2mesh.pipeline.views import Views, sample_views

__all__ = ["Scene", "TermEmbeddings", "StepResult", "Stopwatch", "prepare_scene",
           "stylized_geometry", "embed_terms", "iteration_step", "DEFAULT_IMAGE_ANCHOR"]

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


class Stopwatch:
    """Accumulates wall time per named section (synchronising CUDA so the times are real)."""

    def __init__(self, device: torch.device):
        self.device = device
        self.seconds: dict[str, float] = {}

    @contextmanager
    def __call__(self, name: str):
        self._sync()
        start = time.perf_counter()
        yield
        self._sync()
        self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - start

    def _sync(self) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)


@contextmanager
def _untimed(name: str):
    yield


def load_source_mesh(config: StylizeConfig):
    """The mesh a run stylizes: ``config.mesh`` loaded into its frame (``config.up`` turned onto +y)
    and refined as it asks."""
    return _refined(_loaded(config), config)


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


def prepare_scene(config: StylizeConfig, device: torch.device, encoder=None) -> Scene:
    """Load the mesh, the target meshes and the encoder, embed the targets and settle the anchor view.

    Args:
        config: validated settings; ``views.anchor`` None means: search it (with a text target)
            or :data:`DEFAULT_IMAGE_ANCHOR` (image and mesh targets only).
        device: where the run computes.
        encoder: an already loaded encoder to use instead of loading ``config.clip``; it runs at
            ``config.clip.precision`` (a copy sharing its weights when that differs).
    """
    loaded = _loaded(config)
    mesh = _refined(loaded, config)
    if mesh.report.texture_coordinates_dropped:
        warnings.warn(f"{config.mesh}: {TEXTURE_COORDINATES_DROPPED}", UserWarning, stacklevel=2)
    if config.clip.encoder == "demo":
        for flag, text in (("PROMPT", config.prompt), ("--geometry-prompt", config.geometry_prompt)):
            if text is not None:
                check_demo_prompt(text, flag, config.clip.allow_unknown_words)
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
    weld = mesh.shading_groups()
    # once everything the user gave has been accepted: the rounds of subdivision to add, if any
    advice = coarse_hint(loaded) if is_coarse(mesh) else None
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
        render_size=config.views.render_size or encoder.image_size,
        geometry_targets=None if targets.geometry is None else targets.geometry.to(device),
        target_names=targets.names,
        frame=config.frame,
        target_meshes=target_meshes,
        cull_backfaces=outward_closed(mesh.vertices, weld[mesh.faces]),
        weld=torch.as_tensor(weld, device=device) if (weld != np.arange(len(weld))).any() else None,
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


def stylized_geometry(model, scene: Scene, step: float | None = None,
                      color_only: bool = False) -> tuple[FieldOutput, torch.Tensor]:
    """The field's output and the displaced, re-normalized vertices [V, 3] (the input's when ``color_only``).

    Args:
        model: the style model.
        scene: the prepared scene.
        step: iterations done, for the progressive encoding (None: every frequency open).
        color_only: keep the input geometry.
    """
    out = model(scene.vertices, step)
    if scene.weld is not None:
        out = out.take(scene.weld)
    if color_only:
        return out, scene.vertices
    return out, renormalize(displace(scene.vertices, scene.normals, out.displacement), scene.frame)


@dataclass
class TermEmbeddings:
    """Encoder outputs of one iteration, per loss term, and what was drawn for them.

    Attributes:
        full: [A, N, D] coloured renders, whole-image augmentation (A draws of N views).
        local: [L, N, D] cropped coloured renders, or None when the term is off.
        displ: [G, N, D] cropped gray renders, or None when the term is off.
        views: the N views of the coloured renders.
        displ_views: the N views of the gray renders, or None.
        warped: per term, the number of its draws that applied the perspective warp.
        mesh_targets: per active term, [draws, M, D] the view-averaged embeddings of the M target
            meshes' renders through the same views and draws (no gradient); empty without mesh targets.
    """

    full: torch.Tensor
    local: torch.Tensor | None
    displ: torch.Tensor | None
    views: Views
    displ_views: Views | None
    warped: dict[str, int]
    mesh_targets: dict[str, torch.Tensor] = field(default_factory=dict)


def _render_views(vertices: torch.Tensor, faces: torch.Tensor, views: Views, config: StylizeConfig, size: int,
                  colors: torch.Tensor | None, cull_backfaces: bool = False) -> torch.Tensor:
    """[N, 3, S, S] shaded renders of ``views`` (``colors`` None: plain gray)."""
    cameras = look_at_cameras(views.azimuth, views.elevation, config.views.camera_distance, device=vertices.device)
    image = render(vertices, faces, cameras, size, colors, config.views.background,
                   cull_backfaces=cull_backfaces).image
    return image.permute(0, 3, 1, 2)


def _render_target_meshes(scene: Scene, views: Views, config: StylizeConfig, gray: bool) -> torch.Tensor | None:
    """[M * N, 3, S, S] renders of the M target meshes from ``views`` (mesh-major), or None."""
    if not scene.target_meshes:
        return None
    with torch.no_grad():
        return torch.cat([_render_views(target.vertices, target.faces, views, config, scene.render_size,
                                        None if gray else target.colors) for target in scene.target_meshes])


def embed_terms(model, scene: Scene, config: StylizeConfig, generator: torch.Generator,
                watch=None, step: float | None = None) -> TermEmbeddings:
    """Field, renders, augmentations and one batched encoder call: the forward of an iteration.

    Args:
        model: the style model (StyleField or VertexStyle) on the scene's device.
        scene: the prepared scene.
        config: the run's settings.
        generator: CPU generator of the views and augmentations (advanced by this call).
        watch: optional :class:`Stopwatch` timing the sections field, render, augment, encoder.
        step: iterations done before this one (the progressive encoding); None: all frequencies open.
    """
    watch = watch or _untimed
    net, aug = config.network, config.augmentation
    n_views = config.views.n_views
    use_displ = aug.displ_loss and not net.color_only and aug.displ_augs > 0
    spread = view_spread(config.views)
    with watch("field"):
        out, displaced = stylized_geometry(model, scene, step, net.color_only)
        if not (torch.isfinite(displaced).all() and torch.isfinite(out.colors).all()):
            # weights blown up by too large a step: say so, rather than let the renderer blame the mesh
            raise ConfigError("the style field's output is no longer finite: the optimisation diverged; "
                              "lower --lr and start again")
    with watch("render"):
        views = sample_views(scene.anchor, n_views, spread, generator)
        coloured = _render_views(displaced, scene.faces, views, config, scene.render_size,
                                 None if net.geometry_only else out.colors, scene.cull_backfaces)
        coloured_targets = _render_target_meshes(scene, views, config, gray=False)
        displ_views = sample_views(scene.anchor, n_views, spread, generator) if use_displ else None
        gray = (_render_views(displaced, scene.faces, displ_views, config, scene.render_size, None, scene.cull_backfaces)
                if use_displ else None)
        gray_targets = _render_target_meshes(scene, displ_views, config, gray=True) if use_displ else None
    with watch("augment"):
        if aug.augment:
            local_crop = aug.crop_scale if aug.crop else 1.0
            displ_crop = aug.displ_crop_scale if aug.crop else 1.0
            plan = {"full": (coloured, coloured_targets, 1.0, aug.n_augs),
                    "local": (coloured, coloured_targets, local_crop, aug.local_augs),
                    "displ": (gray, gray_targets, displ_crop, aug.displ_augs if use_displ else 0)}
        else:  # every draw would see the same images: each plain render is shown once
            plan = {"full": (coloured, coloured_targets, 1.0, 1), "local": (None, None, 1.0, 0),
                    "displ": (gray, gray_targets, 1.0, 1 if use_displ else 0)}
        batch, target_batch, counts, warped = [], [], {}, {}
        for term, (images, targets, crop, draws) in plan.items():
            counts[term], warped[term] = draws, 0
            for _ in range(draws):
                # the source's renders and the target meshes' share each draw
                shown = images if targets is None else torch.cat([images, targets])
                if aug.augment:
                    shown, draw = augment_views(shown, generator, crop)
                    warped[term] += draw.warped
                batch.append(shown[:n_views])
                if targets is not None:
                    target_batch.append(shown[n_views:])
    with watch("encoder"):
        embeddings = scene.encoder.encode_image(torch.cat(batch))
        if target_batch:
            with torch.no_grad():
                target_embeddings = scene.encoder.encode_image(torch.cat(target_batch).detach()).float()
    active = [t for t in plan if counts[t]]
    per_term = dict(zip(plan, embeddings.split([counts[t] * n_views for t in plan])))
    shaped = {t: (per_term[t].view(counts[t], n_views, -1) if counts[t] else None) for t in plan}
    mesh_targets = {}
    if target_batch:
        meshes = len(scene.target_meshes)
        per_target = target_embeddings.split([counts[t] * meshes * n_views for t in active])
        mesh_targets = {t: e.view(counts[t], meshes, n_views, -1).mean(dim=2) for t, e in zip(active, per_target)}
    return TermEmbeddings(shaped["full"], shaped["local"], shaped["displ"], views, displ_views, warped, mesh_targets)


@dataclass
class StepResult:
    """What one iteration did.

    Attributes:
        similarities: the loss (already back-propagated) and its terms.
        terms: the embeddings, views and augmentation draws of the iteration.
    """

    similarities: Similarities
    terms: TermEmbeddings

    def log_fields(self, target_names=()) -> dict:
        """The iteration's views in degrees, its augmentation draws and, given the targets' names,
        the full term's similarity to each target, for log.jsonl."""
        def degrees(views: Views | None):
            if views is None:
                return None
            return [[round(float(a), 4), round(float(e), 4)]
                    for a, e in zip(torch.rad2deg(views.azimuth), torch.rad2deg(views.elevation))]

        terms = self.terms
        draws = {"full": len(terms.full), "local": 0 if terms.local is None else len(terms.local),
                 "displ": 0 if terms.displ is None else len(terms.displ)}
        fields = {"views": degrees(terms.views), "displ_views": degrees(terms.displ_views), "draws": draws,
                  "warped": dict(terms.warped)}
        if target_names:
            fields["sim_targets"] = dict(zip(target_names, self.similarities.per_target))
        return fields


def iteration_step(model, scene: Scene, config: StylizeConfig, generator: torch.Generator,
                   watch=None, step: float | None = None) -> StepResult:
    """Forward and backward of one iteration (the optimiser step is the caller's).

    Args:
        model: the style model on the scene's device.
        scene: the prepared scene.
        config: the run's settings.
        generator: CPU generator of the views and augmentations.
        watch: optional :class:`Stopwatch` timing field, render, augment, encoder and backward.
        step: iterations done before this one (the progressive encoding); None: all frequencies open.

    Returns:
        The loss (already back-propagated), its terms, the views and the draws.
    """
    terms = embed_terms(model, scene, config, generator, watch, step)
    similarities = stylize_loss(terms.full, terms.local, terms.displ, scene.targets, scene.geometry_targets,
                                terms.mesh_targets)
    with (watch or _untimed)("backward"):
        similarities.loss.backward()
    return StepResult(similarities, terms)
