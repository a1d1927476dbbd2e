"""Settings of a stylize run; every default is the recipe of the Text2Mesh reference implementation's demos.

Each field's docstring is its command-line help (see :mod:`text2mesh.cli_flags`). :class:`StylizeConfig`
is the whole run; its sections (the style field, views, augmentations, optimiser, encoder, outputs) are
the dataclasses of :mod:`~text2mesh.pipeline.settings.sections`, re-exported here. :class:`AnchorConfig`
is the anchor search's. What ``--resume`` and a batch do with a setting is its field's
:class:`~text2mesh.config_fields.Setting`, gathered in :data:`RESUME_MAY_SET`, :data:`BATCH_OWNED` and
:data:`NOT_IN_JOB_ID`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from text2mesh.config_dicts import config_from_dict as _config_from_dict
from text2mesh.config_fields import leaf_fields, setting, setting_of
from text2mesh.errors import ConfigError
from text2mesh.io.mesh import DEFAULT_MAX_FACES, FRAMES, UP_AXES
from text2mesh.io.regions import REST
from text2mesh.pipeline.settings.checks import check_choice, check_count, check_positive, flag
from text2mesh.pipeline.settings.sections import (
    ANCHOR_ELEVATION_BAND,
    ARCHITECTURES,
    DISPLACEMENTS,
    BAKE_MODES,
    MATERIALS,
    UP_CHOICES,
    AugmentConfig,
    EncoderConfig,
    FieldConfig,
    OptimConfig,
    OutputConfig,
    ViewConfig,
    check_elevation_band,
    check_texture_size,
    view_spread,
)

__all__ = [
    "BAKE_MODES",
    "MATERIALS",
    "ARCHITECTURES",
    "DISPLACEMENTS",
    "check_texture_size",
    "check_elevation_band",
    "UP_CHOICES",
    "REGION_GRADIENTS",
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
    "RESUME_MAY_SET",
    "BATCH_OWNED",
    "NOT_IN_JOB_ID",
]

REGION_GRADIENTS = ("own", "all")
"""What a region's term trains (``--region-gradient``): its own vertices, or every vertex."""

@dataclass
class StylizeConfig:
    """A whole stylize run."""

    mesh: str = setting("", resume="checked")
    """Input mesh file (.obj, .ply, .off, .stl, .glb, .gltf, .dae, .3mf, .fbx, ... or an archive of them)."""
    max_faces: int = DEFAULT_MAX_FACES
    """Refuse meshes with more triangles than this (also after --subdivide / --max-edge-length)."""
    subdivide: int = 0
    """Rounds of midpoint subdivision before training (each splits every triangle into four, halving every edge)."""
    max_edge_length: float | None = None
    """Before training, split edges longer than this (in the stylize frame: the unit sphere by default) until none is."""
    up: str | None = setting(None, choices=UP_CHOICES)
    """The mesh file's up axis, turned onto the camera's +y before the mesh is framed (outputs stay in the file's frame); default: the file's own (a Collada up_axis) or its format's convention, +z for STL and 3MF, +y otherwise."""
    frame: str = setting("sphere", choices=FRAMES)
    """Frame the mesh is stylized in: 'sphere' fits it into the unit sphere about its vertex centroid, as the reference implementation does (it fills the camera's view; --sigma and --max-displacement are relative to it); 'box' keeps the unit bounding box, where it covers about a fifth as many pixels."""
    prompt: str | None = setting(None, resume="checked")
    """Target text (with --region: the style of the faces outside every region)."""
    regions: tuple[tuple[str, str], ...] = setting((), flag="--region", repeated=True,
                                                            metavar=("NAME", "PROMPT"))
    """A part of the mesh and its own prompt; repeat for several. NAME is a part the file names (an OBJ group, object or material, a glTF node, mesh or material, a PLY label value: see `info MESH`, and `group:NAME` where two kinds share a name), @FILE for a file of face indices (a first line 'vertices' for vertex indices), or 'rest' for the faces outside every other region (as PROMPT)."""
    region_gradient: str = setting("own", choices=REGION_GRADIENTS)
    """What a region's term trains: 'own', the colours and displacements of its own vertices only (the other regions show their current style in its renders, without gradient); 'all', every vertex (the ablation the masking was measured against)."""
    region_heads: bool = setting(True, off=(
        "Regions share the style field's colour and displacement branches (the ablation the per-region branches "
        "were measured against)."))
    """Give each region (and the rest) its own colour and displacement branch over the style field's shared trunk, so that one region's prompt does not pull the others' colours."""
    geometry_prompt: str | None = None
    """Text the local colour and displacement terms compare with instead of PROMPT (the reference's normprompt)."""
    preset: str | None = None
    """Settings of one of the reference implementation's demos (see --list-presets); flags given override them."""
    image: str | None = None
    """Target image file (with or instead of the text; losses are summed)."""
    target_meshes: tuple[str, ...] = setting((), flag="--target-mesh", nargs="+", metavar="FILE")
    """Target mesh files: each iteration the renders of the mesh from the same views and augmentations are its target (with or instead of the text and image; losses are summed)."""
    target_gray: bool = False
    """Render the target meshes plain gray even when their files have vertex colours."""
    out: str | None = setting(None, resume="may change", batch_owned=True)
    """Output directory; default: outputs/<mesh name> (with --resume: the resumed directory)."""
    overwrite: bool = setting(False, resume="may change", batch_owned=True)
    """Replace the outputs of an earlier run in --out (without it such a directory is refused)."""
    resume: str | None = setting(None, resume="may change", batch_owned=True)
    """Continue the run saved in this directory with its settings; --iterations N extends it, --out and --device may change."""
    device: str = setting("auto", resume="may change", batch_owned=True)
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
            raise ConfigError(f"no target: give a PROMPT, {flag(self, 'image')} FILE, {flag(self, 'target_meshes')} "
                              f"FILE and/or {flag(self, 'regions')} NAME PROMPT")
        region = flag(self, "regions")
        if REST in [name for name, _ in self.regions] and self.prompt is not None:
            raise ConfigError(f"PROMPT and {region} rest both style the faces outside the regions; give one of them")
        if self.output.eval_every and not self.prompt:
            eval_every = flag(self.output, "eval_every")
            raise ConfigError(f"{eval_every} scores the renders against PROMPT; give a prompt or drop {eval_every}")
        bake = flag(self.output, "bake")
        if self.output.bake == "field" and self.regions and self.region_heads:
            raise ConfigError(f"{bake} field samples the style field between vertices, where a {region} run's "
                              f"branches are not defined; use {bake} interpolate (the default) or "
                              f"{flag(self, 'region_heads')}")
        if self.output.bake == "field" and self.regions and self.network.architecture == "xmesh":
            raise ConfigError(f"{bake} field samples the style field between vertices, where a {region} run of "
                              f"{flag(self.network, 'architecture')} xmesh has no conditioning (each region's "
                              f"vertices take their own prompt's); use {bake} interpolate (the default)")
        if self.output.bake == "field" and not self.network.field:
            raise ConfigError(f"{bake} field needs the style field; a {flag(self.network, 'field')} run has colours at "
                              f"its vertices only (use {bake} interpolate)")

    def validate_values(self) -> None:
        """Raise :class:`ConfigError` naming the first setting whose value is wrong whatever the others are.

        A preset or a resumed run may still supply the mesh, the target and the settings left at their
        defaults, so this is what the command line checks before it imports torch (seconds).
        """
        for shown, text in (("PROMPT", self.prompt), (flag(self, "geometry_prompt"), self.geometry_prompt)):
            if text is not None and not text.strip():
                raise ConfigError(f"{shown} is empty: give a text such as \"a red vase\" (or use --image FILE)")
        self._validate_regions()
        check_positive(self, "max_faces")
        check_count(self, "subdivide")
        if self.max_edge_length is not None:
            check_positive(self, "max_edge_length", float)
        check_choice(self, "frame", FRAMES)
        if self.up is not None:
            check_choice(self, "up", UP_CHOICES, f"{', '.join(UP_AXES)} (or x, y, z)")
        for section in (self.network, self.views, self.augmentation, self.optimizer, self.clip, self.output):
            section.validate()

    def _validate_regions(self) -> None:
        names, region = [name for name, _ in self.regions], flag(self, "regions")
        for name, prompt in self.regions:
            if not name.strip() or name == "@":
                raise ConfigError(f"{region} has an empty NAME: give a part name (see `info MESH`) or @FILE")
            if not prompt.strip():
                raise ConfigError(f"{region} {name} has an empty PROMPT: give a text such as \"a red seat\"")
            if names.count(name) > 1:
                raise ConfigError(f"{region} {name} is given {names.count(name)} times; give each region once")
        check_choice(self, "region_gradient", REGION_GRADIENTS)


@dataclass
class AnchorConfig:
    """How the anchor view is searched."""

    n_views: int = setting(64, flag="--views")
    """Number of candidate views, spread uniformly over the elevation band."""
    elevation_band: tuple[float, float] = setting(ANCHOR_ELEVATION_BAND, metavar=("LOW", "HIGH"))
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
            raise ConfigError(f"{flag(self, 'n_views')} must be a positive number of candidate views, got {self.n_views}")
        if not isinstance(self.views_per_batch, int) or self.views_per_batch < 1:
            raise ConfigError(f"{flag(self, 'views_per_batch')} must be at least 1, got {self.views_per_batch}")
        self.elevation_band = check_elevation_band(self.elevation_band)
        if not (isinstance(self.smoothing, (int, float)) and 0.0 <= self.smoothing <= 180.0):
            raise ConfigError(f"{flag(self, 'smoothing')} must be an angle between 0 and 180 degrees, got {self.smoothing}")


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
    start = (f"{flag(optim, 'iterations')} {optim.iterations} at {flag(optim, 'lr')} {optim.lr:g} is too short to show a style: it starts "
             f"gray and flat and tints it uniformly first")
    if needed is None:
        return f"{start}, and this learning rate schedule decays before a pattern or relief can show; raise {flag(optim, 'lr')}"
    return f"{start}; a pattern or relief shows after about {needed} iterations at this rate: give {flag(optim, 'iterations')} {needed} or more"


def validate_config(config: StylizeConfig) -> None:
    """Raise :class:`ConfigError` naming the first invalid setting of ``config`` (:meth:`StylizeConfig.validate`)."""
    config.validate()

def config_from_dict(data: dict, where: str = "the saved settings") -> StylizeConfig:
    """Rebuild a :class:`StylizeConfig` from :func:`dataclasses.asdict` output (e.g. config.json).

    A config.json object holds the run's record beside its settings (``resolved``, ``final_score``, ...),
    so top-level keys that are no setting are passed over, as they always were; inside a section
    (``network``, ``views``, ...) an unknown key is an error.

    Raises:
        ConfigError: an unknown setting in a section, or a value of the wrong type (``where`` starts the message).
    """
    names = {f.name for f in fields(StylizeConfig)}
    return _config_from_dict(StylizeConfig, {k: v for k, v in data.items() if k in names}, where)


def _settings_where(rule) -> frozenset[str]:
    return frozenset(name for name, (f, _) in leaf_fields(StylizeConfig).items() if rule(setting_of(f)))


RESUME_MAY_SET = _settings_where(lambda spec: spec.resume != "must match")
"""Settings a resumed run takes from its command line, extends the run with, or checks by a rule of
its own; every other setting given with ``--resume`` must match the saved run."""
BATCH_OWNED = _settings_where(lambda spec: spec.batch_owned)
"""Settings a batch decides for every job (where it writes, whether it resumes, on which device)."""
NOT_IN_JOB_ID = _settings_where(lambda spec: not spec.in_job_id)
"""Settings of how a run is shown, which do not make it another batch job (left out of a job's id)."""
