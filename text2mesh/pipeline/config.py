"""Settings of a stylize run; every default is the Text2Mesh paper's number.

Each field's docstring is its command-line help (see :mod:`text2mesh.configs`). The nested
dataclasses group the settings by component; :class:`StylizeConfig` is the whole run.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from text2mesh.errors import ConfigError
from text2mesh.io.mesh import DEFAULT_MAX_FACES

FRAMES = ("sphere", "box")
"""The frames a mesh can be stylized in (see ``StylizeConfig.frame``)."""

__all__ = [
    "FieldConfig",
    "ViewConfig",
    "AugmentConfig",
    "OptimConfig",
    "EncoderConfig",
    "OutputConfig",
    "StylizeConfig",
    "validate_config",
    "config_from_dict",
]

SYMMETRY_AXES = ("x", "y", "z")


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
    """Number of Linear+ReLU layers of the shared MLP."""
    branch_depth: int = 2
    """Number of Linear+ReLU layers of the colour and of the displacement branch."""
    max_displacement: float = 0.1
    """Largest displacement along the vertex normal, in units of the normalized mesh (unit box)."""
    symmetry: str | None = field(default=None, metadata={"choices": SYMMETRY_AXES})
    """Symmetry prior: feed |coordinate| of this axis to the field, mirroring the style across it."""
    fourier: bool = True
    """Encode positions with random Fourier features; --no-fourier feeds raw positions (ablation)."""
    field: bool = True
    """Use the neural field; --no-field optimises a colour and a displacement per vertex (ablation)."""
    color_only: bool = False
    """Stylize colours only; the geometry stays the input's."""
    geometry_only: bool = False
    """Stylize geometry only; the colour stays plain gray."""


@dataclass
class ViewConfig:
    """Which views are rendered each iteration."""

    anchor: tuple[float, float] | None = field(default=None, metadata={"metavar": ("AZIM", "ELEV")})
    """Anchor view in degrees (azimuth 0 on +x, elevation toward +y); default: searched automatically."""
    n_views: int = field(default=5, metadata={"flag": "--views"})
    """Views rendered per iteration, drawn from a Gaussian around the anchor."""
    view_sigma: float = 45.0
    """Standard deviation in degrees of the view Gaussian around the anchor (the paper's pi/4)."""
    render_size: int | None = None
    """Render size in pixels during optimisation; default: the encoder's input size."""
    camera_distance: float = 2.0
    """Distance of the cameras from the origin (the mesh lies in the unit box)."""


@dataclass
class AugmentConfig:
    """Image augmentations and loss terms."""

    n_augs: int = field(default=1, metadata={"flag": "--augs"})
    """Augmentation draws per iteration; the loss sums over them."""
    augment: bool = True
    """Augment the renders; --no-augment shows the encoder the plain renders (ablation)."""
    crop: bool = True
    """Local terms see a random crop of 10%% of the area; --no-crop warps only (ablation)."""
    displ_loss: bool = True
    """Score the gray render of the displaced geometry too; --no-displ-loss drops it (ablation)."""


@dataclass
class OptimConfig:
    """The optimiser."""

    iterations: int = 1500
    """Optimisation steps."""
    lr: float = 5e-4
    """Adam learning rate."""
    lr_decay: float = 0.9
    """Factor applied to the learning rate every --lr-step iterations."""
    lr_step: int = 100
    """Iterations between learning rate decays."""
    seed: int = 0
    """Seed of the field initialisation, the views and the augmentations."""


@dataclass
class EncoderConfig:
    """The CLIP model that scores the renders."""

    encoder: str = "ViT-B-32"
    """open_clip model name (e.g. ViT-B-32, ViT-L-14) or 'demo' for the built-in demo encoder."""
    pretrained: str = "openai"
    """open_clip pretrained tag of the weights."""
    clip_weights: str | None = None
    """Local CLIP checkpoint file to load instead of the pretrained tag."""


@dataclass
class OutputConfig:
    """What is written besides the mesh."""

    preview_size: int = 512
    """Size in pixels of render.png."""
    turntable_frames: int = 36
    """Frames of turntable.gif (0: no turntable)."""
    turntable_size: int = 256
    """Size in pixels of the turntable frames."""
    progress: bool = True
    """Show a progress bar with the ETA and the current similarity; --no-progress hides it."""


@dataclass
class StylizeConfig:
    """A whole stylize run."""

    mesh: str = ""
    """Input mesh file (.obj, .ply, .off, .stl, .glb, ...)."""
    max_faces: int = DEFAULT_MAX_FACES
    """Refuse meshes with more triangles than this."""
    frame: str = field(default="sphere", metadata={"choices": FRAMES})
    """Frame the mesh is stylized in: 'sphere' fits it into the unit sphere about its vertex centroid, as the reference implementation does (it fills the camera's view; --sigma and --max-displacement are relative to it); 'box' keeps the unit bounding box, where it covers about a fifth as many pixels."""
    prompt: str | None = None
    """Target text."""
    image: str | None = None
    """Target image file (with or instead of the text; losses are summed)."""
    out: str | None = None
    """Output directory; default: outputs/<mesh name> (with --resume: the resumed directory)."""
    overwrite: bool = False
    """Replace the outputs of an earlier run in --out (without it such a directory is refused)."""
    resume: str | None = None
    """Continue the run saved in this directory with its settings; --iterations N extends it, --out and --device may change."""
    device: str = "auto"
    """Torch device: auto (cuda when available), cpu, cuda, cuda:1, ..."""
    network: FieldConfig = field(default_factory=FieldConfig)
    views: ViewConfig = field(default_factory=ViewConfig)
    augmentation: AugmentConfig = field(default_factory=AugmentConfig)
    optimizer: OptimConfig = field(default_factory=OptimConfig)
    clip: EncoderConfig = field(default_factory=EncoderConfig)
    output: OutputConfig = field(default_factory=OutputConfig)


def _positive(name: str, value, kind=int) -> None:
    if not isinstance(value, kind) or isinstance(value, bool) or value <= 0:
        raise ConfigError(f"{name} must be a positive {kind.__name__}, got {value!r}")


def validate_config(config: StylizeConfig) -> None:
    """Raise :class:`ConfigError` naming the first invalid setting of ``config``."""
    if config.prompt is not None and not config.prompt.strip():
        raise ConfigError("the prompt is empty: give a text such as \"a red vase\" (or use --image FILE)")
    if config.prompt is None and config.image is None:
        raise ConfigError("no target: give a PROMPT and/or --image FILE")
    _positive("--max-faces", config.max_faces)
    if config.frame not in FRAMES:
        raise ConfigError(f"--frame must be one of {', '.join(FRAMES)}, got {config.frame!r}")
    net = config.network
    for name in ("n_frequencies", "width", "depth", "branch_depth"):
        _positive(f"--{name.replace('_', '-')}", getattr(net, name))
    _positive("--sigma", net.sigma, float)
    if not (isinstance(net.max_displacement, float) and net.max_displacement >= 0 and math.isfinite(net.max_displacement)):
        raise ConfigError(f"--max-displacement must be a finite number >= 0, got {net.max_displacement!r}")
    if net.symmetry is not None and net.symmetry not in SYMMETRY_AXES:
        raise ConfigError(f"--symmetry must be one of x, y, z, got {net.symmetry!r}")
    if net.color_only and net.geometry_only:
        raise ConfigError("--color-only and --geometry-only exclude each other: pick one")
    views = config.views
    _positive("--views", views.n_views)
    if not (math.isfinite(views.view_sigma) and views.view_sigma >= 0):
        raise ConfigError(f"--view-sigma must be a finite number of degrees >= 0, got {views.view_sigma!r}")
    if views.render_size is not None and not 16 <= views.render_size <= 2048:
        raise ConfigError(f"--render-size must be between 16 and 2048 pixels, got {views.render_size}")
    _positive("--camera-distance", views.camera_distance, float)
    if views.anchor is not None:
        if len(views.anchor) != 2 or not all(math.isfinite(a) for a in views.anchor):
            raise ConfigError(f"--anchor takes two finite angles in degrees (AZIM ELEV), got {views.anchor!r}")
        if not -90 <= views.anchor[1] <= 90:
            raise ConfigError(f"--anchor elevation must lie in [-90, 90] degrees, got {views.anchor[1]}")
    _positive("--augs", config.augmentation.n_augs)
    opt = config.optimizer
    if not isinstance(opt.iterations, int) or opt.iterations < 0:
        raise ConfigError(f"--iterations must be an integer >= 0, got {opt.iterations!r}")
    _positive("--lr", opt.lr, float)
    _positive("--lr-decay", opt.lr_decay, float)
    _positive("--lr-step", opt.lr_step)
    if not config.clip.encoder.strip():
        raise ConfigError("--encoder is empty: give an open_clip model name such as ViT-B-32, or 'demo'")
    out = config.output
    _positive("--preview-size", out.preview_size)
    _positive("--turntable-size", out.turntable_size)
    if out.turntable_frames < 0:
        raise ConfigError(f"--turntable-frames must be >= 0, got {out.turntable_frames}")


def config_from_dict(data: dict) -> StylizeConfig:
    """Rebuild a :class:`StylizeConfig` from :func:`dataclasses.asdict` output (e.g. config.json)."""

    nested = {c.__name__: c for c in (FieldConfig, ViewConfig, AugmentConfig, OptimConfig, EncoderConfig, OutputConfig)}

    def build(cls, values: dict):
        kwargs = {}
        for f in dataclasses.fields(cls):
            if f.name not in values:
                continue
            value = values[f.name]
            if f.type in nested:  # annotations are strings under postponed evaluation
                value = build(nested[f.type], value)
            elif isinstance(value, list):
                value = tuple(value)
            kwargs[f.name] = value
        return cls(**kwargs)

    try:
        return build(StylizeConfig, data)
    except TypeError as error:
        raise ConfigError(f"saved settings do not match this version of text2mesh: {error}") from None
