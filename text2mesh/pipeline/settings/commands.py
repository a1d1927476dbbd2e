"""Settings of the commands beside stylize: apply, bake, evaluate, morph and batch.

Each is a dataclass whose field docstrings are its flags' help, turned into flags by
:func:`~text2mesh.cli_flags.add_config_flags` as stylize's are. A field's ``parse``
(:class:`~text2mesh.config_fields.Setting`) is the function argparse reads its value with, so a
malformed value is refused before anything runs.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from text2mesh.config_fields import setting
from text2mesh.encoders.precision import PRECISIONS
from text2mesh.errors import Text2MeshError
from text2mesh.io.mesh import DEFAULT_MAX_FACES
from text2mesh.pipeline.settings.sections import BAKE_MODES, UP_CHOICES, check_texture_size

__all__ = ["add_up_flag", "positive_int", "positive_float", "tcp_port", "cosine", "texture_size", "ApplyConfig", "BakeConfig", "EvaluateConfig", "MorphConfig",
           "BatchConfig"]


def add_up_flag(parser, default: str) -> None:
    """Add ``--up AXIS`` (the mesh file's up axis) to ``parser``; ``default`` words what is used without it."""
    parser.add_argument("--up", choices=UP_CHOICES, metavar="AXIS",
                        help=f"the mesh file's up axis (+x -x +y -y +z -z, or y, z), shown upwards; default: {default}")


def _number_reader(name: str, convert, accepted, expected: str):
    """An argparse reader ``name`` of a number ``convert`` parses and ``accepted`` allows; a refusal says ``expected``."""
    def read(text: str):
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
        if not accepted(value):  # nan fails every comparison
            raise argparse.ArgumentTypeError(f"expected {expected}, got {value}")
        return value

    read.__name__ = read.__qualname__ = name
    read.__doc__ = f"argparse reader of {expected}."
    return read


positive_int = _number_reader("positive_int", int, lambda value: value >= 1, "a positive integer")
tcp_port = _number_reader("tcp_port", int, lambda value: 1 <= value <= 65535, "a TCP port in 1..65535")
cosine = _number_reader("cosine", float, lambda value: -1 <= value <= 1, "a cosine in [-1, 1]")
positive_float = _number_reader("positive_float", float, lambda value: 0 < value < float("inf"), "a positive number")


def texture_size(text: str) -> int:
    """argparse reader of a texture side: 0 (none) or 16..8192 texels."""
    try:
        value = int(text)
        check_texture_size(value)
    except (ValueError, Text2MeshError):
        raise argparse.ArgumentTypeError(f"expected 0 (no texture) or a size in 16..8192 texels, got {text!r}") from None
    return value


@dataclass
class BakeConfig:
    """``bake``: a finished run's textured copy."""

    source: str = setting("", positional=True, metavar="RUN")
    """Stylize output folder (or its field.pt)."""
    texture: int = setting(1024, parse=texture_size, metavar="SIZE")
    """Side in texels of the baked maps (mesh_textured.glb/.obj, texture.png, normal.png, displacement.png); 0: none."""
    bake: str = setting("interpolate", choices=BAKE_MODES)
    """Texture colours: interpolate the vertex colours (what training rendered), or evaluate the style field at each texel."""


@dataclass
class ApplyConfig:
    """``apply``: a finished run's style on another mesh of the same object."""

    source: str = setting("", positional=True, metavar="RUN")
    """Stylize output folder (or its field.pt)."""
    mesh: str = setting("", positional=True, metavar="MESH")
    """The mesh to style."""
    out: str = setting("", required=True, metavar="DIR")
    """Output directory."""
    overwrite: bool = False
    """Replace earlier results in --out."""
    preview_size: int = setting(512, parse=positive_int)
    """Size in pixels of render.png."""
    max_faces: int = setting(DEFAULT_MAX_FACES, parse=positive_int)
    """Refuse meshes with more triangles than this."""
    up: str | None = setting(None, choices=UP_CHOICES, metavar="AXIS")
    """The mesh file's up axis (+x -x +y -y +z -z, or y, z), shown upwards; default: the run's (MESH is a copy of its source)."""
    texture: int = setting(1024, parse=texture_size, metavar="SIZE")
    """Side in texels of the baked maps of the styled mesh (mesh_textured.glb/.obj and the maps); 0: none."""
    bake: str = setting("interpolate", choices=BAKE_MODES)
    """Texture colours: interpolate the vertex colours (what training rendered), or evaluate the style field at each texel."""


@dataclass
class EvaluateConfig:
    """``evaluate``: the field's protocol over finished runs."""

    runs: tuple[str, ...] = setting((), positional=True, metavar="RUN", nargs="+")
    """Stylize output folders, or batch folders (their finished jobs)."""
    encoder: str = "ViT-B-32"
    """Evaluation encoder (open_clip name or 'demo')."""
    pretrained: str = "laion400m_e31"
    """Its pretrained tag."""
    clip_weights: str | None = setting(None, metavar="FILE")
    """A local checkpoint of the evaluation encoder."""
    its_threshold: float = setting(0.22, parse=cosine, metavar="COS")
    """Cosine that counts as success (X-Mesh's)."""
    precision: str = setting("auto", choices=PRECISIONS)
    """Arithmetic of the evaluation encoder's towers: auto (bf16 on CPUs with bf16 instructions, fp32 otherwise), fp32, fp16, bf16."""
    out: str | None = setting(None, metavar="DIR")
    """Write DIR/metrics.csv and DIR/report.html over all the runs."""
    up: str | None = setting(None, choices=UP_CHOICES, metavar="AXIS")
    """The mesh files' up axis (+x -x +y -y +z -z, or y, z), shown upwards; default: each run's own (recorded in its config.json)."""


@dataclass
class MorphConfig:
    """``morph``: two finished runs on one mesh, interpolated."""

    run_a: str = setting("", positional=True, metavar="RUN_A")
    """Stylize output folder of t = 0."""
    run_b: str = setting("", positional=True, metavar="RUN_B")
    """Stylize output folder of t = 1."""
    steps: int = setting(8, parse=positive_int)
    """Intervals between A and B: N + 1 frames."""
    out: str = setting("", required=True, metavar="DIR")
    """Output directory."""
    overwrite: bool = False
    """Replace an earlier morph in --out."""
    frame_size: int = setting(256, parse=positive_int)
    """Size in pixels of the GIF frames and the sheet's tiles."""


@dataclass
class BatchConfig:
    """``batch``: where the jobs come from and how Ray runs them (the jobs' own settings are stylize's)."""

    jobs: str | None = setting(None, positional=True, metavar="JOBS", nargs="?")
    """Jobs file (.csv, .jsonl, .yaml)."""
    from_folder: str | None = setting(None, metavar="MESHES")
    """Instead of JOBS: every mesh file under this folder (subfolders too)."""
    prompts: str | None = setting(None, metavar="FILE")
    """With --from-folder: the prompts, one per line."""
    seeds: tuple[int, ...] = setting((), nargs="+", metavar="N")
    """With --from-folder: run each mesh and prompt once per seed (default: --seed)."""
    out: str = setting("", required=True, metavar="DIR")
    """Batch folder: one run folder per job."""
    address: str | None = setting(None, metavar="auto|HOST:PORT")
    """Join a running Ray cluster (default: start a local instance sized to this machine)."""
    cpus_per_job: float = setting(1.0, metavar="N")
    """CPUs each job holds, its torch threads."""
    gpus_per_job: float | None = setting(None, metavar="N")
    """GPUs each job holds (default: 1 when the cluster has GPUs, else 0)."""
