"""Captioned renders for the demo encoder, made by the project's own rasterizer and shading.

Each style (see :mod:`.data`) is realised on its training mesh as per-vertex colours and normal
displacements, then rendered from several views drawn like the stylize loop's (Text2Mesh camera:
distance ~2, field of view pi/3, azimuth anywhere, elevation Gaussian around a low band), in
the stylize loop's frame (the mesh inside the unit sphere about its vertex centroid), over
mostly white, sometimes gray or coloured backgrounds. Images are stored as uint8; the stylize
loop's augmentations are applied later, per training batch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torchvision.transforms.v2 import functional as TF

from text2mesh.io import vertex_normals
from text2mesh.io.mesh import frame_normalization
from text2mesh.pipeline.render.cameras import look_at_cameras
from text2mesh.pipeline.render.shading import render
from text2mesh.pipeline.train.augment import global_augment, local_augment
from tools.demo_encoder.data import Style, caption, sample_style, training_mesh, twin_style, vertex_fields

__all__ = ["RenderSet", "render_styles", "make_render_set", "augment_batch", "CAPTIONS_PER_STYLE"]

CAPTIONS_PER_STYLE = 6


@dataclass
class RenderSet:
    """Renders of styles with captions.

    Attributes:
        images: ``[N, S, S, 3]`` uint8 renders.
        masks: ``[N, S, S]`` bool, True on the mesh.
        style_index: ``[N]`` int64, the style each render shows.
        styles: the ``M`` styles; styles ``2k`` and ``2k + 1`` are twins (see :func:`.data.twin_style`).
        captions: ``M`` lists of :data:`CAPTIONS_PER_STYLE` phrasings of each style.
        faint: ``[M]`` bool, whether each style's two-colour pattern was drawn faint (see
            :class:`.data.VertexFields`).
    """

    images: np.ndarray
    masks: np.ndarray
    style_index: np.ndarray
    styles: list[Style]
    captions: list[list[str]]
    faint: np.ndarray

    def save(self, path: Path) -> None:
        """Cache to ``path`` (.npz)."""
        np.savez(path, images=self.images, masks=self.masks, style_index=self.style_index,
                 styles=np.array([(s.object, s.pattern, ",".join(s.colours), int(s.bumpy), s.seed) for s in self.styles],
                                 dtype=object),
                 captions=np.array(self.captions, dtype=object), faint=self.faint)

    @classmethod
    def load(cls, path: Path) -> "RenderSet":
        data = np.load(path, allow_pickle=True)
        styles = [Style(o, p, tuple(c.split(",")) if c else (), bool(b), int(s)) for o, p, c, b, s in data["styles"]]
        return cls(data["images"], data["masks"], data["style_index"], styles, [list(c) for c in data["captions"]],
                   data["faint"])


def _backgrounds(rng: np.random.Generator, count: int) -> list[tuple[float, float, float]]:
    out = []
    for _ in range(count):
        roll = rng.random()
        if roll < 0.75:
            out.append((1.0, 1.0, 1.0))  # the stylize loop's background
        elif roll < 0.9:
            level = float(rng.uniform(0.15, 0.95))
            out.append((level, level, level))
        else:
            out.append(tuple(float(x) for x in rng.uniform(0.0, 1.0, 3)))
    return out


def render_styles(styles: list[Style], views: int, image_size: int, rng: np.random.Generator,
                  *, elevation_sigma: float = 0.45) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render every style from ``views`` random views.

    Args:
        styles: ``M`` styles.
        views: renders per style.
        image_size: square side ``S`` in pixels.
        rng: the source of views, backgrounds and scale jitter.
        elevation_sigma: standard deviation of the camera elevation (radians) around 0.2.

    Returns:
        ``(images, masks, faint)``: ``[M * views, S, S, 3]`` uint8 renders and ``[M * views, S, S]``
        bool foreground masks, style-major, and ``[M]`` bool, whether each style was drawn faint.
    """
    images = np.empty((len(styles) * views, image_size, image_size, 3), dtype=np.uint8)
    masks = np.empty((len(styles) * views, image_size, image_size), dtype=bool)
    faint = np.zeros(len(styles), dtype=bool)
    for i, style in enumerate(styles):
        base_vertices, faces = training_mesh(style.object)
        faces = torch.from_numpy(faces.copy())
        normals = vertex_normals(base_vertices, faces.numpy())
        fields = vertex_fields(style, base_vertices, normals)
        colours, displacement, faint[i] = fields.colours, fields.displacement, fields.faint
        # the stylize loop's frame: the undisplaced mesh fitted into the unit sphere about its
        # vertex centroid, so that it fills the view as it will there (see io.mesh.FRAMES)
        frame = frame_normalization(base_vertices, "sphere")
        scale = rng.uniform(0.85, 1.1) / frame.scale
        vertices = torch.from_numpy(((base_vertices + normals * displacement[:, None] - frame.center) * scale)
                                    .astype(np.float32))
        colour_tensor = None if colours is None else torch.from_numpy(colours)
        azimuth = torch.from_numpy(rng.uniform(0, 2 * math.pi, views))
        elevation = torch.from_numpy(np.clip(rng.normal(0.2, elevation_sigma, views), -1.3, 1.3))
        distance = float(rng.uniform(1.85, 2.2))
        cameras = look_at_cameras(azimuth, elevation, distance=distance)
        for k, background in enumerate(_backgrounds(rng, views)):
            view_cameras = type(cameras)(cameras.world_to_view[k:k + 1], cameras.fov[k:k + 1], cameras.eye[k:k + 1])
            result = render(vertices, faces, view_cameras, image_size, colour_tensor, background=background)
            images[i * views + k] = (result.image[0].numpy() * 255 + 0.5).astype(np.uint8)
            masks[i * views + k] = result.mask[0].numpy()
    return images, masks, faint


def make_render_set(count: int, views: int, image_size: int, seed: int, *, log=None) -> RenderSet:
    """Draw ``count`` styles (in twin pairs) from ``seed``, caption and render them from ``views`` views.

    Args:
        count: number of styles ``M`` (even).
        views: renders per style.
        image_size: square side in pixels.
        seed: seed of everything (styles, captions, views).
        log: optional ``callable(str)`` for progress lines.

    Returns:
        A :class:`RenderSet` of ``M * views`` images.
    """
    rng = np.random.default_rng(seed)
    styles = []
    for _ in range(count // 2):
        style = sample_style(rng)
        styles += [style, twin_style(style, rng)]
    count = len(styles)
    captions = [[caption(s, rng) for _ in range(CAPTIONS_PER_STYLE)] for s in styles]
    images, masks, faint = [], [], []
    chunk = 500
    for start in range(0, count, chunk):
        chunk_images, chunk_masks, chunk_faint = render_styles(styles[start:start + chunk], views, image_size, rng)
        images.append(chunk_images)
        masks.append(chunk_masks)
        faint.append(chunk_faint)
        if log is not None:
            log(f"rendered {min(start + chunk, count) * views}/{count * views} images")
    index = np.repeat(np.arange(count), views)
    return RenderSet(np.concatenate(images), np.concatenate(masks), index, styles, captions, np.concatenate(faint))


def _local_on_foreground(images: torch.Tensor, masks: torch.Tensor, generator: torch.Generator,
                         min_foreground: float, tries: int) -> torch.Tensor:
    """:func:`local_augment`, redrawn (up to ``tries`` times) where a crop shows too little mesh.

    The stylize loop's crops of empty background carry no signal a caption could describe, so
    training crops are redrawn until at least ``min_foreground`` of the crop is mesh.
    """
    out = images.clone()
    todo = torch.arange(len(images))
    background = (~masks).float()[:, None].expand(-1, 3, -1, -1)  # warps fill with 1 = background
    for _ in range(tries):
        state = generator.get_state()
        crops = local_augment(images[todo], generator)
        twin = torch.Generator(device=generator.device)
        twin.set_state(state)
        foreground = 1 - local_augment(background[todo], twin)[:, 0].mean(dim=(1, 2))
        good = foreground >= min_foreground
        out[todo[good]] = crops[good]
        todo = todo[~good]
        if len(todo) == 0:
            break
    if len(todo):
        out[todo] = global_augment(images[todo], generator)
    return out


def augment_batch(images: torch.Tensor, masks: torch.Tensor, generator: torch.Generator, *, plain: float = 0.5,
                  local: float = 0.2, min_foreground: float = 0.3) -> torch.Tensor:
    """The stylize loop's augmentations on a random part of a batch, plus mild exposure jitter.

    The default fractions are the training recipe's: half the images augmented like the stylize
    loop's views is enough for it, and more slows learning to read the patterns and bumps of whole
    renders, which is what the held-out accuracy measures.

    Args:
        images: ``[B, 3, S, S]`` float in [0, 1].
        masks: ``[B, S, S]`` bool foreground masks of ``images``.
        generator: the source of randomness (CPU).
        plain: fraction of images left unwarped.
        local: fraction given the local (10%-area crop + perspective) augmentation; the rest get
            the global perspective warp.
        min_foreground: least fraction of mesh pixels in a local crop (see :func:`_local_on_foreground`).

    Returns:
        ``[B, 3, S, S]`` float in [0, 1].
    """
    roll = torch.rand(len(images), generator=generator)
    out = images.clone()
    warp = (roll >= plain) & (roll < 1 - local)
    crop = roll >= 1 - local
    if warp.any():
        out[warp] = global_augment(images[warp], generator)
    if crop.any():
        out[crop] = _local_on_foreground(images[crop], masks[crop], generator, min_foreground, tries=4)
    # Blur and pixel noise teach the model to read colour and shape, not pixel-level texture an
    # optimiser could forge.
    blur = torch.rand(len(images), generator=generator) < 0.25
    if blur.any():
        sigma = float(0.4 + 0.8 * torch.rand((), generator=generator))
        out[blur] = TF.gaussian_blur(out[blur], [5, 5], [sigma, sigma])
    noisy = (torch.rand(len(images), 1, 1, 1, generator=generator) < 0.25).float()
    amount = 0.05 * torch.rand(len(images), 1, 1, 1, generator=generator)
    out = out + noisy * amount * torch.randn(out.shape, generator=generator)
    exposure = 1 + 0.08 * (2 * torch.rand(len(images), 1, 1, 1, generator=generator) - 1)
    return (out * exposure).clamp(0, 1)
