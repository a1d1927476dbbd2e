"""The sections of a stylize run's settings: the style field, the views, the augmentations, the
optimiser, the encoder and the outputs, one dataclass each (nested in
:class:`~text2mesh.pipeline.settings.stylize.StylizeConfig`), and the checks they share with the
other commands (texture size, elevation band).

Each field's docstring is its command-line help (see :mod:`text2mesh.cli_flags`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from text2mesh.config_fields import setting
from text2mesh.encoders.precision import PRECISIONS, check_precision
from text2mesh.errors import ConfigError
from text2mesh.io.colors import as_rgb
from text2mesh.io.mesh import UP_AXES
from text2mesh.pipeline.settings.checks import check_choice, check_count, check_fraction, check_positive, flag

__all__ = [
    "SYMMETRY_AXES", "MATERIALS", "ARCHITECTURES", "DISPLACEMENTS", "UP_CHOICES", "ANCHOR_ELEVATION_BAND", "BAKE_MODES", "FieldConfig", "ViewConfig",
    "AugmentConfig", "OptimConfig", "EncoderConfig", "OutputConfig", "check_texture_size", "check_elevation_band",
    "view_spread",
]

SYMMETRY_AXES = ("x", "y", "z")
MATERIALS = ("diffuse", "pbr")
"""What ``--material`` accepts: the reference's diffuse shading, or glTF's metallic-roughness material."""
ARCHITECTURES = ("nsf", "xmesh")
"""What ``--field`` accepts: the reference's neural style field, or X-Mesh's text-conditioned one."""
DISPLACEMENTS = ("normal", "free")
"""What ``--displacement`` accepts: a distance along the vertex normal (the reference), or a free 3-vector (X-Mesh)."""
UP_CHOICES = (*UP_AXES, "x", "y", "z")
"""What ``--up`` accepts: a signed axis, or an axis name for its positive direction."""
ANCHOR_ELEVATION_BAND = (-10.0, 60.0)
"""Elevations (degrees) the automatic anchor search considers by default: views from a little
below the horizon to well above it. The reference implementation's demos all train around
anchors 22 to 37 degrees up, CLIP's training photographs are mostly taken from eye height or
above, and a view from below shows the underside of a vase, a chair or a lamp, which the
final render, the turntable and the morph sheet then show."""


@dataclass
class FieldConfig:
    """The neural style field: Fourier features -> shared MLP -> colour and displacement branches."""

    n_frequencies: int = 256
    """Number of random Fourier frequencies of the vertex position encoding."""
    sigma: float = 5.0
    """Standard deviation of the Fourier frequency matrix B ~ N(0, sigma^2)."""
    width: int = 256
    """Width of every hidden layer of the field."""
    depth: int = 4
    """Hidden Linear(width)+ReLU layers of the shared MLP after its input layer (4: five linear layers, as the reference)."""
    branch_depth: int = 2
    """Number of Linear+ReLU layers of the colour and of the displacement branch."""
    max_displacement: float = 0.1
    """Largest displacement along the vertex normal, in units of the stylize frame (the unit sphere by default); with --displacement free, the largest length of the 3-vector (each axis at most this / sqrt(3))."""
    symmetry: str | None = setting(None, choices=SYMMETRY_AXES)
    """Symmetry prior: feed |coordinate| of this axis to the field, mirroring the style across it."""
    fourier: bool = setting(True, off="Feed the raw positions to the MLP instead of random Fourier features (ablation).")
    """Random Fourier features of the positions feed the MLP."""
    progressive: bool = setting(True, off=(
        "Open every Fourier frequency from the first iteration instead of progressively (the ramp opens them "
        "all after 2K^2/T steps: 88 of 1500, 328 of 400)."))
    """The progressive encoding: frequency k opens over the ramp of the reference implementation."""
    standardize: bool = False
    """Z-score each input coordinate over the vertices before the encoding (the ninja demo)."""
    field: bool = setting(True, off="Optimise a free colour and displacement per vertex instead of the neural field (ablation).")
    """The neural style field gives the colours and displacements (a function of position)."""
    architecture: str = setting("nsf", flag="--field", choices=ARCHITECTURES)
    """The style field's network: nsf (the reference's) or xmesh (X-Mesh's: LayerNorms, and a channel and a spatial gate made from the target's embedding between the trunk and the branches)."""
    displacement: str = setting("normal", choices=DISPLACEMENTS)
    """How a vertex moves: along its normal by one number (the reference), or by a free 3-vector (X-Mesh)."""
    color_only: bool = False
    """Stylize colours only; the geometry stays the input's."""
    geometry_only: bool = False
    """Stylize geometry only; the colour stays plain gray."""
    material: str = setting("diffuse", choices=MATERIALS)
    """What the colour branch learns: diffuse (the reference: a colour under its fixed light) or pbr (glTF's
    base colour, roughness and metallic, shaded by its BRDF under lights that turn every iteration)."""

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first invalid setting."""
        for name in ("n_frequencies", "width", "depth", "branch_depth"):
            check_positive(self, name)
        check_positive(self, "sigma", float)
        if not (isinstance(self.max_displacement, float) and self.max_displacement >= 0
                and math.isfinite(self.max_displacement)):
            raise ConfigError(f"{flag(self, 'max_displacement')} must be a finite number >= 0, "
                              f"got {self.max_displacement!r}")
        if self.symmetry is not None:
            check_choice(self, "symmetry", SYMMETRY_AXES)
        if self.color_only and self.geometry_only:
            raise ConfigError(f"{flag(self, 'color_only')} and {flag(self, 'geometry_only')} exclude each other: "
                              "pick one")
        check_choice(self, "material", MATERIALS)
        check_choice(self, "architecture", ARCHITECTURES)
        check_choice(self, "displacement", DISPLACEMENTS)
        if self.architecture != "nsf" and not self.field:
            raise ConfigError(f"{flag(self, 'architecture')} {self.architecture} is a network; "
                              f"{flag(self, 'field')} has none (a free colour per vertex): drop one of them")
        if self.material == "pbr" and self.geometry_only:
            raise ConfigError(f"{flag(self, 'material')} pbr learns a material, which {flag(self, 'geometry_only')} "
                              "leaves gray: drop one of them")


@dataclass
class ViewConfig:
    """Which views are rendered each iteration."""

    anchor: tuple[float, float] | None = setting(None, metavar=("AZIM", "ELEV"))
    """Anchor view in degrees (azimuth 0 on +x, elevation toward +y); default: searched automatically. A --region's anchor is always searched, on the region alone."""
    n_views: int = setting(5, flag="--views")
    """Views rendered per iteration: the anchor, and the others drawn from a Gaussian around it."""
    view_sigma: tuple[float, ...] = setting((45.0, 90.0), nargs="+", metavar="DEG")
    """Spread of the views around the anchor in degrees, ELEV [AZIM] (one value: azimuth twice it, as the reference's pi/std and 2 pi/std)."""
    render_size: int | None = None
    """Render size in pixels during optimisation; default: the encoder's input size."""
    camera_distance: float = 2.0
    """Distance of the cameras from the origin (the unit sphere just fills the view at 2)."""
    background: tuple[float, float, float] = setting((1.0, 1.0, 1.0), metavar=("R", "G", "B"))
    """Background colour of the renders, three numbers in [0, 1]."""
    elevation_band: tuple[float, float] = setting(ANCHOR_ELEVATION_BAND, metavar=("LOW", "HIGH"))
    """Lowest and highest elevation in degrees of the automatic anchor search's views (without --anchor)."""

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first invalid setting."""
        check_positive(self, "n_views")
        sigma = tuple(self.view_sigma)
        if not 1 <= len(sigma) <= 2 or not all(math.isfinite(s) and s >= 0 for s in sigma):
            raise ConfigError(f"{flag(self, 'view_sigma')} takes one or two finite numbers of degrees >= 0 (ELEV [AZIM]), got "
                              f"{' '.join(map(str, sigma))}")
        if self.render_size is not None and not 16 <= self.render_size <= 2048:
            raise ConfigError(f"{flag(self, 'render_size')} must be between 16 and 2048 pixels, got {self.render_size}")
        check_positive(self, "camera_distance", float)
        check_elevation_band(self.elevation_band)
        if as_rgb(self.background) is None:
            raise ConfigError(f"{flag(self, 'background')} takes three numbers in [0, 1] (R G B), got "
                              f"{' '.join(map(str, self.background))}")
        if self.anchor is not None:
            if len(self.anchor) != 2 or not all(math.isfinite(a) for a in self.anchor):
                raise ConfigError(f"{flag(self, 'anchor')} takes two finite angles in degrees (AZIM ELEV), got {self.anchor!r}")
            if not -90 <= self.anchor[1] <= 90:
                raise ConfigError(f"{flag(self, 'anchor')} elevation must lie in [-90, 90] degrees, got {self.anchor[1]}")


@dataclass
class AugmentConfig:
    """Image augmentations and loss terms."""

    n_augs: int = setting(1, flag="--augs")
    """Draws of the full colour term (whole image, perspective with probability 0.8); the loss sums over draws."""
    local_augs: int = 4
    """Draws of the local colour term (--crop-scale crop, then perspective); 0 turns the term off."""
    displ_augs: int = 4
    """Draws of the displacement term (gray renders of fresh views, --displ-crop-scale crop); 0 turns it off."""
    crop_scale: float = 0.1
    """Fraction of the image area the local colour term's crop keeps."""
    displ_crop_scale: float = 0.1
    """Fraction of the image area the displacement term's crop keeps."""
    augment: bool = setting(True, off="Show the encoder each plain render once, without augmentations (ablation).")
    """The encoder sees augmented draws of the renders."""
    crop: bool = setting(True, off="Do not crop for the local and displacement terms: they warp the whole image only (ablation).")
    """The local and displacement terms see cropped draws."""
    displ_loss: bool = setting(True, off=(
        "Drop the displacement term (gray renders of the displaced geometry) from the loss (ablation)."))
    """The loss includes the displacement term (gray renders of the displaced geometry)."""

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first invalid setting."""
        check_positive(self, "n_augs")
        check_count(self, "local_augs")
        check_count(self, "displ_augs")
        check_fraction(self, "crop_scale")
        check_fraction(self, "displ_crop_scale")


@dataclass
class OptimConfig:
    """The optimiser."""

    iterations: int = setting(1500, resume="extends")
    """Optimisation steps."""
    lr: float = 5e-4
    """Adam learning rate."""
    lr_decay: float = 0.9
    """Factor applied to the learning rate every --lr-step iterations."""
    lr_step: int = 100
    """Iterations between learning rate decays."""
    seed: int = 0
    """Seed of the field initialisation, the views and the augmentations."""

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first invalid setting."""
        check_positive(self, "iterations")
        check_positive(self, "lr", float)
        check_positive(self, "lr_decay", float)
        check_positive(self, "lr_step")
        check_count(self, "seed")


@dataclass
class EncoderConfig:
    """The CLIP model that scores the renders."""

    encoder: str = "ViT-B-32"
    """open_clip model name (e.g. ViT-B-32, ViT-L-14) or 'demo' for the built-in demo encoder."""
    pretrained: str = "openai"
    """open_clip pretrained tag of the weights."""
    clip_weights: str | None = None
    """Local CLIP checkpoint file to load instead of the pretrained tag."""
    allow_unknown_words: bool = False
    """With --encoder demo, run a prompt even when the demo encoder knows none of its words."""
    precision: str = setting("auto", choices=PRECISIONS)
    """Arithmetic of the encoder's image and text towers (autocast; the field, renderer and loss stay fp32): auto is fp16 on CUDA (as the reference runs CLIP there, with TF32 for the fp32 parts), bf16 on CPUs with bf16 instructions, fp32 otherwise."""

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first invalid setting."""
        if not self.encoder.strip():
            raise ConfigError(f"{flag(self, 'encoder')} is empty: give an open_clip model name such as ViT-B-32, or 'demo'")
        check_precision(self.precision)


BAKE_MODES = ("interpolate", "field")
"""How texture maps are filled (``--bake``)."""


def check_texture_size(size) -> None:
    """Raise ConfigError unless ``size`` is 0 (no texture) or a side in 16..8192 texels."""
    if isinstance(size, bool) or not isinstance(size, int) or not (size == 0 or 16 <= size <= 8192):
        raise ConfigError(f"{flag(OutputConfig, 'texture')} must be 0 (no texture) or a size in 16..8192 texels, got {size!r}")


@dataclass
class OutputConfig:
    """What is written besides the mesh."""

    preview_size: int = 512
    """Size in pixels of render.png."""
    turntable_frames: int = 36
    """Frames of turntable.gif (0: no turntable)."""
    turntable_size: int = 256
    """Size in pixels of the turntable frames."""
    texture: int = 1024
    """Side in texels of the baked texture maps (mesh_textured.glb/.obj, texture.png, normal.png, displacement.png); 0: none."""
    bake: str = setting("interpolate", choices=BAKE_MODES)
    """Texture colours: 'interpolate' the vertex colours (exactly what training rendered), or evaluate the style 'field' at each texel (smoother detail between vertices, though it was trained at the vertices only)."""
    preview_every: int | None = setting(None, resume="may change", in_job_id=False)
    """Every N iterations, replace preview.ply (the current stylized mesh) and preview.json (iteration, similarity, state), which cli.py view --follow shows live; default: about every 2% of the run; 0: never."""
    eval_every: int = 0
    """Every N iterations, log the evaluation encoder's clean 24-view similarity to the prompt (eval_similarity in log.jsonl: iterations to success, cli.py evaluate); 0: never."""
    eval_encoder: str = "ViT-B-32"
    """Evaluation encoder of --eval-every: an open_clip model name, or 'demo'."""
    eval_pretrained: str = "laion400m_e31"
    """Pretrained tag of the evaluation encoder (X-Mesh's choice for runs guided by OpenAI's ViT-B/32)."""
    progress: bool = setting(True, resume="may change", batch_owned=True, off=(
        "Hide the progress (a bar on a terminal, a plain line every 5% otherwise, with the ETA and the similarity)."))
    """Show the progress of the run."""

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first invalid setting."""
        check_positive(self, "preview_size")
        check_positive(self, "turntable_size")
        check_count(self, "turntable_frames")
        check_texture_size(self.texture)
        check_count(self, "eval_every")
        if self.preview_every is not None:
            check_count(self, "preview_every")


def check_elevation_band(band) -> tuple[float, float]:
    """``band`` as (low, high) floats; raise ConfigError unless -90 <= low <= high <= 90 degrees."""
    name = flag(ViewConfig, "elevation_band")
    if len(band) != 2:
        raise ConfigError(f"{name} takes two angles LOW HIGH, got {band}")
    low, high = (float(x) for x in band)
    if not (-90.0 <= low <= high <= 90.0):
        raise ConfigError(f"{name} must satisfy -90 <= LOW <= HIGH <= 90 degrees, got {low:g} {high:g}")
    return low, high


def view_spread(views: ViewConfig) -> tuple[float, float]:
    """(elevation, azimuth) spread in degrees of ``views.view_sigma`` (one value: azimuth twice it)."""
    sigma = tuple(views.view_sigma)
    return (float(sigma[0]), float(sigma[1] if len(sigma) > 1 else 2 * sigma[0]))
