"""One iteration of the stylize loop, and the scene it reads.

The forward of an iteration (:func:`embed_terms`): the field gives every vertex a colour and a
displacement; ``n_views`` cameras are drawn around the anchor; the displaced mesh is rasterized
once and shaded twice (with the field's colours, and in plain gray); per augmentation draw the
coloured render is augmented globally and locally and the gray render locally; every image goes
through the encoder in one batch. :func:`iteration_step` adds the loss and its backward.
The gray render carries no colour, so its term reaches only the shared and displacement layers.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass

import torch

from text2mesh.errors import ConfigError
from text2mesh.pipeline.augment import global_augment, local_augment
from text2mesh.pipeline.config import StylizeConfig
from text2mesh.pipeline.field import FieldOutput, displace
from text2mesh.pipeline.losses import Similarities, stylize_loss
from text2mesh.pipeline.views import sample_views

__all__ = ["Scene", "TermEmbeddings", "Stopwatch", "in_frame", "prepare_scene", "resolve_device", "stylized_geometry",
           "embed_terms", "iteration_step", "DEFAULT_IMAGE_ANCHOR"]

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
        targets: [T, D] float32 target embeddings (texts and/or images), computed once.
        anchor: (azimuth, elevation) in degrees.
        render_size: side of the renders in pixels.
    """

    mesh: object
    vertices: torch.Tensor
    normals: torch.Tensor
    faces: torch.Tensor
    encoder: object
    targets: torch.Tensor
    anchor: tuple[float, float]
    render_size: int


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


def resolve_device(name: str) -> torch.device:
    """``auto`` -> cuda when available, else cpu; anything else must name an available device."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError):
        raise ConfigError(f"--device {name!r} is not a device; use auto, cpu, cuda or cuda:N") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"--device {name}: CUDA is not available here; use --device cpu")
    if device.type not in ("cpu", "cuda"):
        raise ConfigError(f"--device {name}: only cpu and cuda devices are supported")
    return device


def _load_targets(encoder, prompt: str | None, image: str | None) -> torch.Tensor:
    from text2mesh.encoders import encode_image_file

    targets = []
    if prompt is not None:
        targets.append(encoder.encode_text([prompt]))
    if image is not None:
        targets.append(encode_image_file(encoder, image))
    return torch.cat(targets).float()


def in_frame(mesh, frame: str):
    """``mesh`` (a normalized :class:`~text2mesh.io.Mesh`) in the stylize frame ``frame`` (see
    ``StylizeConfig.frame``): fitted into the unit sphere for "sphere", unchanged for "box"."""
    from text2mesh.io import fit_unit_sphere

    return fit_unit_sphere(mesh) if frame == "sphere" else mesh


def prepare_scene(config: StylizeConfig, device: torch.device, encoder=None) -> Scene:
    """Load the mesh and the encoder, embed the targets and settle the anchor view.

    Args:
        config: validated settings; ``views.anchor`` None means: search it (text targets) or
            :data:`DEFAULT_IMAGE_ANCHOR` (image-only targets).
        device: where the run computes.
        encoder: an already loaded encoder to use instead of loading ``config.clip``.
    """
    from text2mesh.encoders import load_encoder
    from text2mesh.io import load_mesh

    from text2mesh.encoders.images import read_image_file

    mesh = in_frame(load_mesh(config.mesh, max_faces=config.max_faces), config.frame)
    if config.image is not None:
        read_image_file(config.image, 8)  # a bad target file fails before the slow encoder load
    if encoder is None:
        pretrained = None if config.clip.pretrained.lower() == "none" else config.clip.pretrained
        # randomly initialised weights (--pretrained none) follow the run's seed too
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.optimizer.seed)
            encoder = load_encoder(config.clip.encoder, pretrained, weights=config.clip.clip_weights, device=device)
    targets = _load_targets(encoder, config.prompt, config.image).to(device)
    anchor = config.views.anchor
    if anchor is None:
        anchor = _search_anchor(mesh, config.prompt, encoder) if config.prompt else DEFAULT_IMAGE_ANCHOR
    return Scene(
        mesh=mesh,
        vertices=torch.as_tensor(mesh.vertices, dtype=torch.float32, device=device),
        normals=torch.as_tensor(mesh.normals, dtype=torch.float32, device=device),
        faces=torch.as_tensor(mesh.faces, dtype=torch.int64, device=device),
        encoder=encoder,
        targets=targets,
        anchor=(float(anchor[0]), float(anchor[1])),
        render_size=config.views.render_size or encoder.image_size,
    )


def _search_anchor(mesh, prompt: str, encoder) -> tuple[float, float]:
    from text2mesh.pipeline.anchor import AnchorConfig, search_anchor

    result = search_anchor(mesh, prompt, encoder, AnchorConfig())
    return result.azimuth, result.elevation


def stylized_geometry(model, scene: Scene, color_only: bool = False) -> tuple[FieldOutput, torch.Tensor]:
    """The field's output and the displaced vertices [V, 3] (the input's when ``color_only``)."""
    out = model(scene.vertices)
    displaced = scene.vertices if color_only else displace(scene.vertices, scene.normals, out.displacement)
    return out, displaced


@dataclass
class TermEmbeddings:
    """Encoder outputs of one iteration, per loss term.

    Attributes:
        full: [A, N, D] globally augmented coloured renders (A draws of N views).
        local: [A, N, D] locally augmented coloured renders.
        displ: [A, N, D] locally augmented gray renders, or None when the term is off.
    """

    full: torch.Tensor
    local: torch.Tensor
    displ: torch.Tensor | None


def embed_terms(model, scene: Scene, config: StylizeConfig, generator: torch.Generator,
                watch=None) -> TermEmbeddings:
    """Field, renders, augmentations and one batched encoder call: the forward of an iteration.

    Args:
        model: the style model (StyleField or VertexStyle) on the scene's device.
        scene: the prepared scene.
        config: the run's settings.
        generator: CPU generator of the views and augmentations (advanced by this call).
        watch: optional :class:`Stopwatch` timing the sections field, render, augment, encoder.
    """
    from text2mesh.pipeline.cameras import look_at_cameras
    from text2mesh.pipeline.rasterizer import rasterize
    from text2mesh.pipeline.shading import shade

    watch = watch or _untimed
    net, aug = config.network, config.augmentation
    use_displ = aug.displ_loss and not net.color_only  # without displacement the gray render is constant
    with watch("field"):
        out, displaced = stylized_geometry(model, scene, net.color_only)
    with watch("render"):
        views = sample_views(scene.anchor, config.views.n_views, config.views.view_sigma, generator)
        cameras = look_at_cameras(views.azimuth, views.elevation, config.views.camera_distance,
                                  device=scene.vertices.device)
        fragments = rasterize(displaced, scene.faces, cameras, scene.render_size)  # once for both shadings
        colors = None if net.geometry_only else out.colors
        full = shade(fragments, displaced, scene.faces, cameras, colors).image.permute(0, 3, 1, 2)
        gray = None
        if use_displ:
            gray = full if net.geometry_only else shade(fragments, displaced, scene.faces, cameras).image.permute(0, 3, 1, 2)
    with watch("augment"):
        if aug.augment:
            draws = aug.n_augs
            batch = []
            for _ in range(draws):
                batch += [global_augment(full, generator), local_augment(full, generator, crop=aug.crop)]
                if gray is not None:
                    batch.append(local_augment(gray, generator, crop=aug.crop))
        else:  # every draw would see the same images: encode them once
            draws = 1
            batch = [full] + ([gray] if gray is not None else [])
        images = torch.cat(batch)
    with watch("encoder"):
        embeddings = scene.encoder.encode_image(images)
    terms = len(batch) // draws
    embeddings = embeddings.view(draws, terms, config.views.n_views, -1)
    if aug.augment:
        return TermEmbeddings(embeddings[:, 0], embeddings[:, 1], embeddings[:, 2] if terms == 3 else None)
    return TermEmbeddings(embeddings[:, 0], embeddings[:, 0], embeddings[:, 1] if terms == 2 else None)


def iteration_step(model, scene: Scene, config: StylizeConfig, generator: torch.Generator,
                   watch=None) -> Similarities:
    """Forward and backward of one iteration (the optimiser step is the caller's).

    Args:
        model: the style model on the scene's device.
        scene: the prepared scene.
        config: the run's settings.
        generator: CPU generator of the views and augmentations.
        watch: optional :class:`Stopwatch` timing field, render, augment, encoder and backward.

    Returns:
        The loss (already back-propagated) and its terms.
    """
    embeddings = embed_terms(model, scene, config, generator, watch)
    similarities = stylize_loss(embeddings.full, embeddings.local, embeddings.displ, scene.targets)
    with (watch or _untimed)("backward"):
        similarities.loss.backward()
    return similarities
