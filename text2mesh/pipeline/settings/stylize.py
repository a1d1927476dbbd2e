"""Settings of a stylize run; every default is the recipe of the Text2Mesh reference implementation's demos.

Each field's docstring is its command-line help (see :mod:`text2mesh.cli_flags`). The nested
dataclasses group the settings by component; :class:`StylizeConfig` is the whole run.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from text2mesh.cli_flags import leaf_fields
from text2mesh.encoders.precision import PRECISIONS, check_precision
from text2mesh.errors import ConfigError
from text2mesh.io.colors import as_rgb
from text2mesh.io.mesh import DEFAULT_MAX_FACES, FRAMES, UP_AXES
from text2mesh.io.regions import REST

__all__ = [
    "BAKE_MODES",
    "check_texture_size",
    "check_elevation_band",
    "UP_CHOICES",
    "BATCH_OWNED",
    "ANCHOR_ELEVATION_BAND",
    "FieldConfig",
    "ViewConfig",
    "AugmentConfig",
    "OptimConfig",
    "EncoderConfig",
    "OutputConfig",
    "StylizeConfig",
    "AnchorConfig",
    "validate_config",
    "short_run_warning",
    "view_spread",
    "config_from_dict",
]

SYMMETRY_AXES = ("x", "y", "z")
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
    """Largest displacement along the vertex normal, in units of the stylize frame (the unit sphere by default)."""
    symmetry: str | None = field(default=None, metadata={"choices": SYMMETRY_AXES})
    """Symmetry prior: feed |coordinate| of this axis to the field, mirroring the style across it."""
    fourier: bool = dataclasses.field(default=True, metadata={
        "off": "Feed the raw positions to the MLP instead of random Fourier features (ablation)."})
    """Random Fourier features of the positions feed the MLP."""
    progressive: bool = dataclasses.field(default=True, metadata={
        "off": "Open every Fourier frequency from the first iteration instead of progressively (the ramp opens them "
               "all after 2K^2/T steps: 88 of 1500, 328 of 400)."})
    """The progressive encoding: frequency k opens over the ramp of the reference implementation."""
    standardize: bool = False
    """Z-score each input coordinate over the vertices before the encoding (the ninja demo)."""
    field: bool = dataclasses.field(default=True, metadata={
        "off": "Optimise a free colour and displacement per vertex instead of the neural field (ablation)."})
    """The neural style field gives the colours and displacements (a function of position)."""
    color_only: bool = False
    """Stylize colours only; the geometry stays the input's."""
    geometry_only: bool = False
    """Stylize geometry only; the colour stays plain gray."""

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first invalid setting."""
        for name in ("n_frequencies", "width", "depth", "branch_depth"):
            _positive(f"--{name.replace('_', '-')}", getattr(self, name))
        _positive("--sigma", self.sigma, float)
        if not (isinstance(self.max_displacement, float) and self.max_displacement >= 0
                and math.isfinite(self.max_displacement)):
            raise ConfigError(f"--max-displacement must be a finite number >= 0, got {self.max_displacement!r}")
        if self.symmetry is not None and self.symmetry not in SYMMETRY_AXES:
            raise ConfigError(f"--symmetry must be one of x, y, z, got {self.symmetry!r}")
        if self.color_only and self.geometry_only:
            raise ConfigError("--color-only and --geometry-only exclude each other: pick one")


@dataclass
class ViewConfig:
    """Which views are rendered each iteration."""

    anchor: tuple[float, float] | None = field(default=None, metadata={"metavar": ("AZIM", "ELEV")})
    """Anchor view in degrees (azimuth 0 on +x, elevation toward +y); default: searched automatically. A --region's anchor is always searched, on the region alone."""
    n_views: int = field(default=5, metadata={"flag": "--views"})
    """Views rendered per iteration: the anchor, and the others drawn from a Gaussian around it."""
    view_sigma: tuple[float, ...] = field(default=(45.0, 90.0), metadata={"nargs": "+", "metavar": "DEG"})
    """Spread of the views around the anchor in degrees, ELEV [AZIM] (one value: azimuth twice it, as the reference's pi/std and 2 pi/std)."""
    render_size: int | None = None
    """Render size in pixels during optimisation; default: the encoder's input size."""
    camera_distance: float = 2.0
    """Distance of the cameras from the origin (the unit sphere just fills the view at 2)."""
    background: tuple[float, float, float] = field(default=(1.0, 1.0, 1.0), metadata={"metavar": ("R", "G", "B")})
    """Background colour of the renders, three numbers in [0, 1]."""
    elevation_band: tuple[float, float] = field(default=ANCHOR_ELEVATION_BAND, metadata={"metavar": ("LOW", "HIGH")})
    """Lowest and highest elevation in degrees of the automatic anchor search's views (without --anchor)."""

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first invalid setting."""
        _positive("--views", self.n_views)
        sigma = tuple(self.view_sigma)
        if not 1 <= len(sigma) <= 2 or not all(math.isfinite(s) and s >= 0 for s in sigma):
            raise ConfigError(f"--view-sigma takes one or two finite numbers of degrees >= 0 (ELEV [AZIM]), got "
                              f"{' '.join(map(str, sigma))}")
        if self.render_size is not None and not 16 <= self.render_size <= 2048:
            raise ConfigError(f"--render-size must be between 16 and 2048 pixels, got {self.render_size}")
        _positive("--camera-distance", self.camera_distance, float)
        check_elevation_band(self.elevation_band)
        if as_rgb(self.background) is None:
            raise ConfigError(f"--background takes three numbers in [0, 1] (R G B), got "
                              f"{' '.join(map(str, self.background))}")
        if self.anchor is not None:
            if len(self.anchor) != 2 or not all(math.isfinite(a) for a in self.anchor):
                raise ConfigError(f"--anchor takes two finite angles in degrees (AZIM ELEV), got {self.anchor!r}")
            if not -90 <= self.anchor[1] <= 90:
                raise ConfigError(f"--anchor elevation must lie in [-90, 90] degrees, got {self.anchor[1]}")


@dataclass
class AugmentConfig:
    """Image augmentations and loss terms."""

    n_augs: int = field(default=1, metadata={"flag": "--augs"})
    """Draws of the full colour term (whole image, perspective with probability 0.8); the loss sums over draws."""
    local_augs: int = 4
    """Draws of the local colour term (--crop-scale crop, then perspective); 0 turns the term off."""
    displ_augs: int = 4
    """Draws of the displacement term (gray renders of fresh views, --displ-crop-scale crop); 0 turns it off."""
    crop_scale: float = 0.1
    """Fraction of the image area the local colour term's crop keeps."""
    displ_crop_scale: float = 0.1
    """Fraction of the image area the displacement term's crop keeps."""
    augment: bool = field(default=True, metadata={
        "off": "Show the encoder each plain render once, without augmentations (ablation)."})
    """The encoder sees augmented draws of the renders."""
    crop: bool = field(default=True, metadata={
        "off": "Do not crop for the local and displacement terms: they warp the whole image only (ablation)."})
    """The local and displacement terms see cropped draws."""
    displ_loss: bool = field(default=True, metadata={
        "off": "Drop the displacement term (gray renders of the displaced geometry) from the loss (ablation)."})
    """The loss includes the displacement term (gray renders of the displaced geometry)."""

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first invalid setting."""
        _positive("--augs", self.n_augs)
        _count("--local-augs", self.local_augs)
        _count("--displ-augs", self.displ_augs)
        _fraction("--crop-scale", self.crop_scale)
        _fraction("--displ-crop-scale", self.displ_crop_scale)


@dataclass
class OptimConfig:
    """The optimiser."""

    iterations: int = field(default=1500, metadata={"resume": "extends"})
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
        _positive("--iterations", self.iterations)
        _positive("--lr", self.lr, float)
        _positive("--lr-decay", self.lr_decay, float)
        _positive("--lr-step", self.lr_step)
        _count("--seed", self.seed)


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
    precision: str = field(default="auto", metadata={"choices": PRECISIONS})
    """Arithmetic of the encoder's image and text towers (autocast; the field, renderer and loss stay fp32): auto is fp16 on CUDA (as the reference runs CLIP there, with TF32 for the fp32 parts), bf16 on CPUs with bf16 instructions, fp32 otherwise."""

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first invalid setting."""
        if not self.encoder.strip():
            raise ConfigError("--encoder is empty: give an open_clip model name such as ViT-B-32, or 'demo'")
        check_precision(self.precision)


BAKE_MODES = ("interpolate", "field")
"""How texture maps are filled (``--bake``)."""
REGION_GRADIENTS = ("own", "all")
"""What a region's term trains (``--region-gradient``): its own vertices, or every vertex."""


def check_texture_size(size) -> None:
    """Raise ConfigError unless ``size`` is 0 (no texture) or a side in 16..8192 texels."""
    if isinstance(size, bool) or not isinstance(size, int) or not (size == 0 or 16 <= size <= 8192):
        raise ConfigError(f"--texture must be 0 (no texture) or a size in 16..8192 texels, got {size!r}")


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
    bake: str = field(default="interpolate", metadata={"choices": BAKE_MODES})
    """Texture colours: 'interpolate' the vertex colours (exactly what training rendered), or evaluate the style 'field' at each texel (smoother detail between vertices, though it was trained at the vertices only)."""
    preview_every: int | None = field(default=None, metadata={"resume": "may change", "job id": "ignored"})
    """Every N iterations, replace preview.ply (the current stylized mesh) and preview.json (iteration, similarity, state), which cli.py view --follow shows live; default: about every 2% of the run; 0: never."""
    eval_every: int = 0
    """Every N iterations, log the evaluation encoder's clean 24-view similarity to the prompt (eval_similarity in log.jsonl: iterations to success, cli.py evaluate); 0: never."""
    eval_encoder: str = "ViT-B-32"
    """Evaluation encoder of --eval-every: an open_clip model name, or 'demo'."""
    eval_pretrained: str = "laion400m_e31"
    """Pretrained tag of the evaluation encoder (X-Mesh's choice for runs guided by OpenAI's ViT-B/32)."""
    progress: bool = field(default=True, metadata={
        "resume": "may change", "batch": "owned",
        "off": "Hide the progress (a bar on a terminal, a plain line every 5% otherwise, with the ETA and the "
               "similarity)."})
    """Show the progress of the run."""

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first invalid setting."""
        _positive("--preview-size", self.preview_size)
        _positive("--turntable-size", self.turntable_size)
        _count("--turntable-frames", self.turntable_frames)
        check_texture_size(self.texture)
        _count("--eval-every", self.eval_every)
        if self.preview_every is not None:
            _count("--preview-every", self.preview_every)


@dataclass
class StylizeConfig:
    """A whole stylize run."""

    mesh: str = field(default="", metadata={"resume": "checked"})
    """Input mesh file (.obj, .ply, .off, .stl, .glb, .gltf, .dae, .3mf, .fbx, ... or an archive of them)."""
    max_faces: int = DEFAULT_MAX_FACES
    """Refuse meshes with more triangles than this (also after --subdivide / --max-edge-length)."""
    subdivide: int = 0
    """Rounds of midpoint subdivision before training (each splits every triangle into four, halving every edge)."""
    max_edge_length: float | None = None
    """Before training, split edges longer than this (in the stylize frame: the unit sphere by default) until none is."""
    up: str | None = field(default=None, metadata={"choices": UP_CHOICES})
    """The mesh file's up axis, turned onto the camera's +y before the mesh is framed (outputs stay in the file's frame); default: the file's own (a Collada up_axis) or its format's convention, +z for STL and 3MF, +y otherwise."""
    frame: str = field(default="sphere", metadata={"choices": FRAMES})
    """Frame the mesh is stylized in: 'sphere' fits it into the unit sphere about its vertex centroid, as the reference implementation does (it fills the camera's view; --sigma and --max-displacement are relative to it); 'box' keeps the unit bounding box, where it covers about a fifth as many pixels."""
    prompt: str | None = field(default=None, metadata={"resume": "checked"})
    """Target text (with --region: the style of the faces outside every region)."""
    regions: tuple[tuple[str, str], ...] = field(default=(), metadata={"flag": "--region", "repeated": True,
                                                                      "metavar": ("NAME", "PROMPT")})
    """A part of the mesh and its own prompt; repeat for several. NAME is a part the file names (an OBJ group, object or material, a glTF node, mesh or material, a PLY label value: see `info MESH`, and `group:NAME` where two kinds share a name), @FILE for a file of face indices (a first line 'vertices' for vertex indices), or 'rest' for the faces outside every other region (as PROMPT)."""
    region_gradient: str = field(default="own", metadata={"choices": REGION_GRADIENTS})
    """What a region's term trains: 'own', the colours and displacements of its own vertices only (the other regions show their current style in its renders, without gradient); 'all', every vertex (the ablation the masking was measured against)."""
    region_heads: bool = field(default=True, metadata={"off": "Regions share the style field's colour and displacement branches (the ablation the per-region branches were measured against)."})
    """Give each region (and the rest) its own colour and displacement branch over the style field's shared trunk, so that one region's prompt does not pull the others' colours."""
    geometry_prompt: str | None = None
    """Text the local colour and displacement terms compare with instead of PROMPT (the reference's normprompt)."""
    preset: str | None = None
    """Settings of one of the reference implementation's demos (see --list-presets); flags given override them."""
    image: str | None = None
    """Target image file (with or instead of the text; losses are summed)."""
    target_meshes: tuple[str, ...] = field(default=(), metadata={"flag": "--target-mesh", "nargs": "+", "metavar": "FILE"})
    """Target mesh files: each iteration the renders of the mesh from the same views and augmentations are its target (with or instead of the text and image; losses are summed)."""
    target_gray: bool = False
    """Render the target meshes plain gray even when their files have vertex colours."""
    out: str | None = field(default=None, metadata={"resume": "may change", "batch": "owned"})
    """Output directory; default: outputs/<mesh name> (with --resume: the resumed directory)."""
    overwrite: bool = field(default=False, metadata={"resume": "may change", "batch": "owned"})
    """Replace the outputs of an earlier run in --out (without it such a directory is refused)."""
    resume: str | None = field(default=None, metadata={"resume": "may change", "batch": "owned"})
    """Continue the run saved in this directory with its settings; --iterations N extends it, --out and --device may change."""
    device: str = field(default="auto", metadata={"resume": "may change", "batch": "owned"})
    """Torch device: auto (cuda when available), cpu, cuda, cuda:1, ..., or mps (Apple GPUs; untested)."""
    network: FieldConfig = field(default_factory=FieldConfig)
    views: ViewConfig = field(default_factory=ViewConfig)
    augmentation: AugmentConfig = field(default_factory=AugmentConfig)
    optimizer: OptimConfig = field(default_factory=OptimConfig)
    clip: EncoderConfig = field(default_factory=EncoderConfig)
    output: OutputConfig = field(default_factory=OutputConfig)

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first invalid setting: the values on their own
        (:meth:`validate_values`), then the settings that depend on one another."""
        self.validate_values()
        if self.prompt is None and self.image is None and not self.target_meshes and not self.regions:
            raise ConfigError("no target: give a PROMPT, --image FILE, --target-mesh FILE and/or --region NAME PROMPT")
        if REST in [name for name, _ in self.regions] and self.prompt is not None:
            raise ConfigError("PROMPT and --region rest both style the faces outside the regions; give one of them")
        if self.output.eval_every and not self.prompt:
            raise ConfigError("--eval-every scores the renders against PROMPT; give a prompt or drop --eval-every")
        if self.output.bake == "field" and self.regions and self.region_heads:
            raise ConfigError("--bake field samples the style field between vertices, where a --region run's "
                              "branches are not defined; use --bake interpolate (the default) or --no-region-heads")
        if self.output.bake == "field" and not self.network.field:
            raise ConfigError("--bake field needs the style field; a --no-field run has colours at its vertices only "
                              "(use --bake interpolate)")

    def validate_values(self) -> None:
        """Raise :class:`ConfigError` naming the first setting whose value is wrong whatever the others are.

        A preset or a resumed run may still supply the mesh, the target and the settings left at their
        defaults, so this is what the command line checks before it imports torch (seconds).
        """
        for flag, text in (("PROMPT", self.prompt), ("--geometry-prompt", self.geometry_prompt)):
            if text is not None and not text.strip():
                raise ConfigError(f"{flag} is empty: give a text such as \"a red vase\" (or use --image FILE)")
        self._validate_regions()
        _positive("--max-faces", self.max_faces)
        _count("--subdivide", self.subdivide)
        if self.max_edge_length is not None:
            _positive("--max-edge-length", self.max_edge_length, float)
        if self.frame not in FRAMES:
            raise ConfigError(f"--frame must be one of {', '.join(FRAMES)}, got {self.frame!r}")
        if self.up is not None and self.up not in UP_CHOICES:
            raise ConfigError(f"--up must be one of {', '.join(UP_AXES)} (or x, y, z), got {self.up!r}")
        for section in (self.network, self.views, self.augmentation, self.optimizer, self.clip, self.output):
            section.validate()

    def _validate_regions(self) -> None:
        names = [name for name, _ in self.regions]
        for name, prompt in self.regions:
            if not name.strip() or name == "@":
                raise ConfigError("--region has an empty NAME: give a part name (see `info MESH`) or @FILE")
            if not prompt.strip():
                raise ConfigError(f"--region {name} has an empty PROMPT: give a text such as \"a red seat\"")
            if names.count(name) > 1:
                raise ConfigError(f"--region {name} is given {names.count(name)} times; give each region once")
        if self.region_gradient not in REGION_GRADIENTS:
            raise ConfigError(f"--region-gradient must be one of {', '.join(REGION_GRADIENTS)}, got {self.region_gradient!r}")


@dataclass
class AnchorConfig:
    """How the anchor view is searched."""

    n_views: int = field(default=64, metadata={"flag": "--views"})
    """Number of candidate views, spread uniformly over the elevation band."""
    elevation_band: tuple[float, float] = field(
        default=ANCHOR_ELEVATION_BAND, metadata={"metavar": ("LOW", "HIGH")}
    )
    """Lowest and highest camera elevation of the candidates, in degrees (within -90..90; views from below show undersides)."""
    views_per_batch: int = 16
    """Candidate views rendered and scored together (memory grows with it)."""
    smoothing: float = 45.0
    """Spread in degrees of the Gaussian over the view sphere that averages neighbouring candidates'
    scores before the best is picked: the stylize loop trains on views drawn around the anchor with
    this spread (its --view-sigma), so the anchor whose neighbourhood scores best wins; 0 picks the
    single best view."""
    quantized: bool = False
    """Score with the int8-quantized image tower: faster on CPU, scores differ slightly."""

    def __post_init__(self) -> None:  # the search is given this config directly: checked when made
        self.validate()

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first invalid setting (the band is kept as floats)."""
        if not isinstance(self.n_views, int) or self.n_views < 1:
            raise ConfigError(f"--views must be a positive number of candidate views, got {self.n_views}")
        if not isinstance(self.views_per_batch, int) or self.views_per_batch < 1:
            raise ConfigError(f"--views-per-batch must be at least 1, got {self.views_per_batch}")
        self.elevation_band = check_elevation_band(self.elevation_band)
        if not (isinstance(self.smoothing, (int, float)) and 0.0 <= self.smoothing <= 180.0):
            raise ConfigError(f"--smoothing must be an angle between 0 and 180 degrees, got {self.smoothing}")


def check_elevation_band(band) -> tuple[float, float]:
    """``band`` as (low, high) floats; raise ConfigError unless -90 <= low <= high <= 90 degrees."""
    if len(band) != 2:
        raise ConfigError(f"--elevation-band takes two angles LOW HIGH, got {band}")
    low, high = (float(x) for x in band)
    if not (-90.0 <= low <= high <= 90.0):
        raise ConfigError(f"--elevation-band must satisfy -90 <= LOW <= HIGH <= 90 degrees, got {low:g} {high:g}")
    return low, high


def _positive(name: str, value, kind=int) -> None:
    if (not isinstance(value, kind) or isinstance(value, bool) or not math.isfinite(value) or value <= 0):
        raise ConfigError(f"{name} must be a positive {'integer' if kind is int else 'number'}, got {value!r}")


def _count(name: str, value) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise ConfigError(f"{name} must be an integer >= 0, got {value!r}")


def _fraction(name: str, value) -> None:
    if not (isinstance(value, float) and math.isfinite(value) and 0 < value <= 1):
        raise ConfigError(f"{name} must be a fraction of the image area in (0, 1], got {value!r}")


def view_spread(views: ViewConfig) -> tuple[float, float]:
    """(elevation, azimuth) spread in degrees of ``views.view_sigma`` (one value: azimuth twice it)."""
    sigma = tuple(views.view_sigma)
    return (float(sigma[0]), float(sigma[1] if len(sigma) > 1 else 2 * sigma[0]))


# How far Adam must carry the style before it shows. Adam moves each weight by about the learning rate a
# step, and the field starts from zero-initialised last layers (gray, undisplaced): the first steps
# learn a uniform tint, a pattern needs the weights to grow. Measured with the demo encoder on the
# example vase at lr 5e-4, --no-progressive (the ramp only slows it): the vertex colours' spread (std
# over the vertices, the largest channel) passes 0.04 (10/255, where a pattern starts to show) after
# 50 iterations (spots), 70 (stripes, checks); at 40 it is 0.017, 0.006, 0.003 beside a 0.13 tint;
# relief ("bumpy": displacement std 0.005 of the radius, half a pixel) likewise about 50-80. At lr
# 1e-3 the stripes took no fewer iterations (0.043 at 100), so a higher rate does not shorten it.
# A --no-field run's free per-vertex logits move at most lr a step: 0.5 + tanh(x)/2 changes 0.04
# once the sum of the learning rates reaches 0.08.
_VISIBLE_AFTER = 70
_VISIBLE_TRAVEL = {True: 70 * 5e-4, False: 2 * 0.04}  # sum of the learning rates, field / --no-field


def short_run_warning(config: StylizeConfig) -> str | None:
    """One line when ``config`` stops before its style can show at its learning rate (None otherwise)."""
    optim = config.optimizer
    travel, needed, lr = _VISIBLE_TRAVEL[config.network.field], None, optim.lr
    for iteration in range(1, 100 * _VISIBLE_AFTER):  # the schedule's first iterations, summed
        travel -= lr
        lr *= optim.lr_decay if iteration % optim.lr_step == 0 else 1.0  # StepLR; a product overflows to inf, not an error
        if travel <= 0 and iteration >= _VISIBLE_AFTER:
            needed = iteration
            break
    if needed is not None and optim.iterations >= needed:
        return None
    start = (f"--iterations {optim.iterations} at --lr {optim.lr:g} is too short to show a style: it starts "
             f"gray and flat and tints it uniformly first")
    if needed is None:
        return f"{start}, and this learning rate schedule decays before a pattern or relief can show; raise --lr"
    return f"{start}; a pattern or relief shows after about {needed} iterations at this rate: give --iterations {needed} or more"


def validate_config(config: StylizeConfig) -> None:
    """Raise :class:`ConfigError` naming the first invalid setting of ``config`` (:meth:`StylizeConfig.validate`)."""
    config.validate()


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
                value = tuple(tuple(item) if isinstance(item, list) else item for item in value)
            kwargs[f.name] = value
        return cls(**kwargs)

    try:
        return build(StylizeConfig, data)
    except TypeError as error:
        raise ConfigError(f"saved settings do not match this version of text2mesh: {error}") from None


def marked_settings(key: str) -> frozenset[str]:
    """Names of the run settings whose field metadata carries ``key``.

    ``"resume"``: a resumed run takes the setting from its command line ("may change"), extends the
    run with it ("extends") or checks it against the saved run ("checked"); every other setting
    must match the saved run. ``"batch"``: the batch sets it for every job ("owned"). ``"job id"``: how a
    run is shown, which does not make it another job ("ignored": left out of a batch job's id).
    """
    return frozenset(name for name, (f, _) in leaf_fields(StylizeConfig).items() if key in f.metadata)


BATCH_OWNED = marked_settings("batch")
"""Settings a batch decides for every job (where it writes, whether it resumes, on which device)."""
