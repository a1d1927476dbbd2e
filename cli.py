"""Command-line front end: parses flags into configs and calls plain functions.

    python cli.py info MESH              statistics and repair report of a mesh
    python cli.py anchor MESH PROMPT     best view of MESH for PROMPT
    python cli.py stylize MESH PROMPT    stylize MESH toward PROMPT
    python cli.py apply RUN MESH --out DIR   apply a finished run's style to another mesh
    python cli.py bake RUN --texture SIZE   bake a finished run into textured GLB/OBJ and maps
    python cli.py evaluate RUN...        multi-view score (MES) and iterations to success of runs
    python cli.py batch JOBS --out DIR   many stylize runs on Ray (a local instance or a cluster)
    python cli.py morph RUN_A RUN_B --steps N --out DIR   interpolate two runs on one mesh
    python cli.py view PATH              show a stylized result in an Open3D window
    python cli.py app [--port 7860]      the web app (Gradio) and its /stylize API
    python cli.py blender-addon --out FILE.zip   write the Blender add-on (stylize from Blender's sidebar)

User mistakes print one line (``error: ...``) and exit 1; nothing is written on failure.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import textwrap

from text2mesh.apps.addon_zip import add_command as add_blender_addon
from text2mesh.docs_links import docs_link
from text2mesh.errors import ConfigError, Text2MeshError
from text2mesh.pipeline.app.command import add_app_command  # its flags only: Gradio is imported when it runs
from text2mesh.pipeline.settings.commands import add_up_flag
from text2mesh.pipeline.viewer.command import add_view_command


def _invoked() -> str:
    """The command as the user typed it, for hints: ``python cli.py`` or the ``text2mesh`` script."""
    return "python cli.py" if os.path.basename(sys.argv[0]) == "cli.py" else "text2mesh"


class _HelpFormatter(argparse.HelpFormatter):
    """argparse's help, wrapped only at spaces: a flag (``--max-edge-length``) or the docs page's address
    stays in one piece, to be copied as it is."""

    def _split_lines(self, text: str, width: int) -> list[str]:
        return textwrap.wrap(" ".join(text.split()), width, break_on_hyphens=False, break_long_words=False)

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        return textwrap.fill(" ".join(text.split()), width, initial_indent=indent, subsequent_indent=indent,
                             break_on_hyphens=False, break_long_words=False)


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as one line (no usage block), like every other error of the CLI, and no
    prefix matching of flags (``--iteration 20`` is an error, not ``--iterations``); subparsers are made of it."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **{"formatter_class": _HelpFormatter, **kwargs, "allow_abbrev": False})

    def error(self, message: str):
        self.exit(2, f"error: {message} (see {self.prog} --help)\n")


_MESH_FORMATS = (".obj .ply .off .stl .glb .gltf .dae .zae .3mf .3dxml .xaml .fbx, an archive of them (.zip .tar.gz .tgz "
                 ".tar.bz2 .tbz2), or any of them compressed (.gz .bz2)")


def _warn(*lines: str | None) -> None:
    """Each line given as one warning (printed ``warning: ...``); None says nothing."""
    import warnings

    for line in filter(None, lines):
        warnings.warn(line, UserWarning, stacklevel=2)


def _add_max_faces(parser) -> None:
    from text2mesh.io.mesh import DEFAULT_MAX_FACES
    from text2mesh.pipeline.settings.commands import positive_int

    parser.add_argument("--max-faces", type=positive_int, default=DEFAULT_MAX_FACES, metavar="N",
                        help=f"refuse meshes with more triangles than this (default: {DEFAULT_MAX_FACES})")


# Each _add_<command> adds its subparser and flags, and sets the function that runs it as the parser's
# default ``run`` (main calls ``args.run(args)``); heavy imports happen in it, so `--help` stays fast.


def _add_info(sub) -> None:
    parser = sub.add_parser("info", help="print a mesh's statistics and repair report")
    parser.add_argument("mesh", metavar="MESH", help=f"mesh file ({_MESH_FORMATS})")
    _add_max_faces(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    add_up_flag(parser, "the format's convention (+z for STL and 3MF, +y otherwise)")

    def run(args: argparse.Namespace) -> int:
        from text2mesh.io.statistics import run_info

        return run_info(args.mesh, max_faces=args.max_faces, as_json=args.json, up=args.up)

    parser.set_defaults(run=run)


def _add_anchor(sub) -> None:
    from text2mesh.cli_flags import add_config_flags, config_from_flags
    from text2mesh.pipeline.settings.stylize import AnchorConfig, EncoderConfig

    parser = sub.add_parser(
        "anchor", help="find the best view of a mesh for a prompt",
        description="Render the mesh from views spread over a sphere (Open3D), score each against the "
        "prompt (ONNX encoder) and print the best as 'azimuth elevation score' (degrees), then the top views.",
    )
    parser.add_argument("mesh", metavar="MESH", help=f"mesh file ({_MESH_FORMATS})")
    parser.add_argument("prompt", metavar="PROMPT", help="text the view should match")
    add_config_flags(parser, AnchorConfig)
    add_config_flags(parser, EncoderConfig)
    _add_max_faces(parser)
    add_up_flag(parser, "the format's convention (+z for STL and 3MF, +y otherwise)")
    parser.add_argument("--top", type=int, default=5, metavar="K", help="also list the K best views (default: 5)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    parser.add_argument("--sheet", metavar="FILE.png", help="write a contact sheet of all candidate views")
    parser.add_argument("--score-map", metavar="FILE.ply", help="write the mesh coloured by the score of the view facing each vertex")
    parser.add_argument("--gray", action="store_true", help="render plain gray even when the mesh file has vertex colours")

    def run(args: argparse.Namespace) -> int:
        config = config_from_flags(AnchorConfig, args)  # the values first: torch and Open3D take seconds to import
        clip = config_from_flags(EncoderConfig, args)
        clip.validate()
        if args.top < 0:
            raise ConfigError(f"--top must be >= 0, got {args.top}")
        if not args.prompt.strip():
            raise ConfigError('PROMPT is empty: give a text such as "a red vase"')
        from text2mesh.pipeline.anchor.command import anchor_command
        from text2mesh.pipeline.anchor.search import flat_warning

        result = anchor_command(args.mesh, args.prompt, config, clip, max_faces=args.max_faces, up=args.up,
                                gray=args.gray, sheet=args.sheet, score_map=args.score_map)
        _warn(flat_warning(result) if result.flat else None)
        if args.json:
            print(json.dumps(result.to_json(args.top)))
            return 0
        print(f"{result.azimuth:.1f} {result.elevation:.1f} {result.score:.4f}")
        for rank, view in enumerate(result.top(args.top), start=1):
            print(f"  #{rank}: azimuth {view.azimuth:6.1f}  elevation {view.elevation:5.1f}  score {view.score:.4f}"
                  f"  neighbourhood {view.neighbourhood:.4f}")
        return 0

    parser.set_defaults(run=run)


def _add_stylize(sub) -> None:
    from text2mesh.cli_flags import add_config_flags, config_from_flags, flags_given
    from text2mesh.encoders.precision import speed_warning
    from text2mesh.pipeline.settings.stylize import StylizeConfig, short_run_warning

    parser = sub.add_parser(
        "stylize",
        help="stylize a mesh toward a text prompt or image",
        usage="%(prog)s MESH [PROMPT] [--image FILE] [--target-mesh FILE ...] [--out DIR] [options]  |  "
        "%(prog)s --resume DIR",
        description="Learn a neural style field (vertex colours and displacements along the normals) so that "
        "renders of MESH match PROMPT, --image and/or --target-mesh in CLIP space (several targets sum). Writes mesh.ply/.obj/.glb, field.pt, "
        "render.png, turntable.gif, log.jsonl, loss.png and config.json into --out. Ctrl-C saves a "
        "checkpoint that --resume continues.",
    )
    parser.add_argument("mesh", nargs="?", default="", metavar="MESH",
                        help=f"input mesh file ({_MESH_FORMATS}); optional with --resume")
    parser.add_argument("prompt", nargs="?", default=None, metavar="PROMPT",
                        help='target text, e.g. "a vase made of wicker" (optional with --image, --target-mesh or --resume)')
    add_config_flags(parser, StylizeConfig, skip=("mesh", "prompt"))
    parser.add_argument("--list-presets", action="store_true", help="print the presets' prompts and settings, and exit")
    parser.add_argument("--live", action="store_true",
                        help="open the viewer on the run as it trains (view DIR --follow in a process of its own: "
                        "closing it does not stop the run, Ctrl-C here still checkpoints it)")

    def run(args: argparse.Namespace) -> int:
        if args.list_presets:
            from text2mesh.pipeline.settings.presets import describe_presets

            print(describe_presets())
            return 0
        config = config_from_flags(StylizeConfig, args, {"mesh": args.mesh, "prompt": args.prompt})
        config.validate_values()  # before the imports of torch and the pipeline (seconds), not after
        _warn(None if config.resume else short_run_warning(config),  # a resumed run keeps its schedule
              speed_warning(config.clip.precision, config.device, config.clip.encoder))  # torch only for bf16/fp16
        from text2mesh.pipeline.stylize import stylize

        live = _open_live_view(config) if args.live else None
        try:
            result = stylize(config, given=flags_given(args))
        except BaseException:
            if live is not None:  # the run did not start, or failed: nothing more will be shown
                live.terminate()
            raise
        if result.already_complete:
            print(f"{result.out_dir} is complete ({result.iterations} iterations); nothing was redone. Train it "
                  f"longer with: {_invoked()} stylize --resume {result.out_dir} --iterations N (N > {result.iterations})")
            return 0
        if not result.completed:
            left = "every iteration is done, make the outputs with: " if result.outputs_missing else "continue with: "
            print(f"stopped after iteration {result.iterations}; checkpoint and current mesh in {result.out_dir}; "
                  f"{left}{_invoked()} stylize --resume {result.out_dir}", file=sys.stderr)
            return 130
        similarity = "n/a" if result.similarity is None else f"{result.similarity:.4f}"
        print(f"stylized mesh ({result.iterations} iterations, similarity {similarity}, anchor "
              f"{result.anchor[0]:.1f} {result.anchor[1]:.1f}) written to {result.out_dir}/")
        score = result.final_score
        if score is not None:
            shown = ", ".join([f"{name} {value:.4f}" for name, value in score.targets.items()]
                              + [f"region {name} {value:.4f}" for name, value in score.regions.items()])
            print(f"final score ({len(score.views)} views, no augmentation): {shown}")
        print(f"open it with: {_invoked()} view {result.out_dir}")
        return 0

    parser.set_defaults(run=run)


def _open_live_view(config):
    """Start ``view OUT --follow`` beside the run: the window in its own process (its main thread is the GUI's)."""
    import subprocess

    from text2mesh.pipeline import viewer
    from text2mesh.pipeline.stylize import run_folder

    if not viewer.display_available():
        raise Text2MeshError("--live opens a window and there is no display; watch the run from here with "
                             f"{_invoked()} view DIR --follow --web (a browser), or drop --live")
    if config.output.preview_every == 0:
        raise Text2MeshError("--live shows the run's preview, which --preview-every 0 turns off; drop one of them")
    folder = run_folder(config)
    # the folder appears only once the run has loaded its mesh and encoder: the view waits for it
    child = subprocess.Popen([sys.executable, os.path.abspath(__file__), "view", folder, "--follow", "--wait-for-run"])
    print(f"live view of {folder} opened (pid {child.pid}); closing it does not stop the run", flush=True)
    return child


def _add_apply(sub) -> None:
    from text2mesh.cli_flags import add_config_flags, config_from_flags
    from text2mesh.pipeline.settings.commands import ApplyConfig

    parser = sub.add_parser(
        "apply",
        help="apply a finished run's style to another mesh of the same object",
        description="Evaluate the style field of a stylize run on another mesh of the same object (a remesh, a "
        "subdivided copy, a part) in the run's frame, and write mesh.ply/.obj/.glb, render.png and apply.json.",
    )
    add_config_flags(parser, ApplyConfig)

    def run(args: argparse.Namespace) -> int:
        from text2mesh.pipeline.apply import apply_run

        config = config_from_flags(ApplyConfig, args)
        result = apply_run(config.source, config.mesh, config.out, max_faces=config.max_faces,
                           overwrite=config.overwrite, preview_size=config.preview_size, texture=config.texture,
                           bake=config.bake, up=config.up)
        print(f"styled mesh ({result.vertices} vertices) written to {result.out_dir}/")
        print(f"open it with: {_invoked()} view {result.out_dir}")
        return 0

    parser.set_defaults(run=run)


def _add_bake(sub) -> None:
    from text2mesh.cli_flags import add_config_flags, config_from_flags
    from text2mesh.pipeline.settings.commands import BakeConfig

    parser = sub.add_parser(
        "bake",
        help="bake a finished run into textured GLB/OBJ files and texture maps",
        description="Unwrap a finished run's input mesh (xatlas) and bake its style: texture.png (base colour), "
        "normal.png (tangent-space relief), displacement.png (16-bit, for a displacement modifier), "
        "mesh_textured.glb and mesh_textured.obj/.mtl (the undisplaced mesh with the maps) and "
        "render_textured.png, into the run's folder; config.json records it.",
    )
    add_config_flags(parser, BakeConfig)

    def run(args: argparse.Namespace) -> int:
        config = config_from_flags(BakeConfig, args)
        if config.texture == 0:
            raise Text2MeshError("--texture 0 bakes nothing; give a size such as 1024")
        from text2mesh.pipeline.bake import bake_run

        result = bake_run(config.source, config.texture, config.bake)
        print(f"{config.texture} x {config.texture} {config.bake} bake ({result.record['charts']} charts) written: "
              + ", ".join(path.name for path in result.files))
        return 0

    parser.set_defaults(run=run)


def _add_evaluate(sub) -> None:
    from text2mesh.cli_flags import add_config_flags, config_from_flags
    from text2mesh.pipeline.settings.commands import EvaluateConfig

    parser = sub.add_parser(
        "evaluate",
        help="score finished runs by the field's protocol: multi-view score (MES) and iterations to success",
        description="Render each run's mesh from 24 fixed views (8 azimuths from 0 at elevations -30, 0 and 30), "
        "embed them with the evaluation encoder (by default ViT-B-32 laion400m_e31, not the guiding encoder) and "
        "report MES = 100 x the mean cosine with the run's prompt, and ITS, the first logged iteration whose "
        "eval_similarity (stylize --eval-every) exceeds --its-threshold. Writes RUN/metrics.json, and with "
        "--out DIR a metrics.csv of every run, the mean per mesh and overall, and report.html (a sortable grid of "
        "their renders and scores).",
    )
    add_config_flags(parser, EvaluateConfig)

    def run(args: argparse.Namespace) -> int:
        from text2mesh.encoders import load_encoder
        from text2mesh.encoders.precision import speed_warning

        config = config_from_flags(EvaluateConfig, args)  # its values are checked as argparse reads them
        _warn(speed_warning(config.precision, "cpu", config.encoder))  # the judge runs on the CPU
        from text2mesh.pipeline.evaluate import evaluate_command

        def judge():
            return load_encoder(config.encoder, config.pretrained, weights=config.clip_weights,
                                precision=config.precision)

        return evaluate_command(list(config.runs), judge, its_threshold=config.its_threshold, out=config.out,
                                up=config.up)

    parser.set_defaults(run=run)


def _add_batch(sub) -> None:
    from text2mesh.cli_flags import add_config_flags, config_from_flags, flags_given
    from text2mesh.pipeline.settings.commands import BatchConfig
    from text2mesh.pipeline.settings.stylize import BATCH_OWNED, StylizeConfig

    parser = sub.add_parser(
        "batch",
        help="run many stylize jobs on Ray (a local instance, or a cluster with --address)",
        usage="%(prog)s JOBS --out DIR [options]  |  %(prog)s --from-folder MESHES --prompts FILE [--seeds N ...] "
        "--out DIR [options]",
        description="Run the jobs of JOBS (CSV, JSONL or YAML rows of mesh, prompt or image or target_mesh, and any "
        "stylize setting by name), or every mesh of a folder x every prompt of a file x --seeds, each into "
        "DIR/<job id>/ (the id follows the job's settings). Stylize options below apply to every job; a row's "
        "own settings win. Rerunning the command skips finished jobs and continues interrupted ones; Ctrl-C or "
        "SIGTERM checkpoints the running jobs. Writes DIR/summary.csv and DIR/report.html. Exit status: the "
        "number of failed jobs (at most 100), 130 when interrupted.",
    )
    add_config_flags(parser, BatchConfig)
    add_config_flags(parser, StylizeConfig, skip=("mesh", "prompt", *BATCH_OWNED))

    def run(args: argparse.Namespace) -> int:
        batch = config_from_flags(BatchConfig, args)
        base = config_from_flags(StylizeConfig, args, {"mesh": "", "prompt": None})
        base.validate_values()  # a bad flag is the command line's, not a job's: said before torch is imported
        from text2mesh.pipeline.batch.driver import run_batch
        from text2mesh.pipeline.batch.jobs import batch_jobs

        given = flags_given(args, StylizeConfig) - BATCH_OWNED  # the jobs' settings (--out is the batch's)
        jobs = batch_jobs(batch.jobs, batch.from_folder, batch.prompts, batch.seeds, base, given)
        result = run_batch(jobs, batch.out, address=batch.address, cpus_per_job=batch.cpus_per_job,
                           gpus_per_job=batch.gpus_per_job)
        counts = {status: sum(r.get("status") == status for r in result.outcomes.values())
                  for status in ("done", "failed", "stopped")}
        print(f"{len(jobs)} jobs: {counts['done']} done ({result.earlier} earlier), {counts['failed']} failed, "
              f"{counts['stopped']} stopped; {result.summary}, {result.report}")
        if result.interrupted:
            print("interrupted: the running jobs saved checkpoints; rerun the same command to continue",
                  file=sys.stderr)
            return 130
        return min(result.failed, 100)

    parser.set_defaults(run=run)


def _add_morph(sub) -> None:
    from text2mesh.cli_flags import add_config_flags, config_from_flags
    from text2mesh.pipeline.settings.commands import MorphConfig

    parser = sub.add_parser(
        "morph",
        help="interpolate two finished runs on the same mesh",
        description="Interpolate every vertex's colour and displacement between two finished stylize runs on the "
        "same mesh, as the paper's morphing figure: writes morph_000.ply ... morph_N.ply (and .glb), morph.gif "
        "(A -> B -> A from A's anchor), morph_sheet.png and morph.json. Frame 0 is A's mesh, frame N is B's.",
    )
    add_config_flags(parser, MorphConfig)

    def run(args: argparse.Namespace) -> int:
        from text2mesh.pipeline.morph import morph_runs

        config = config_from_flags(MorphConfig, args)
        result = morph_runs(config.run_a, config.run_b, config.out, steps=config.steps, overwrite=config.overwrite,
                            frame_size=config.frame_size)
        print(f"{len(result.frames)} frames written to {result.out_dir}/ (morph.gif, morph_sheet.png)")
        print(f"step through them with: {_invoked()} view {result.out_dir}")
        return 0

    parser.set_defaults(run=run)


def build_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand; a parsed namespace's ``run`` runs the command it names."""
    parser = _Parser(prog=_invoked(), description="Text-driven neural stylization of meshes.", epilog=docs_link("index"))
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (_add_info, _add_anchor, _add_stylize, _add_apply, _add_bake, _add_evaluate, _add_batch, _add_morph,
                add_view_command, add_app_command, add_blender_addon):
        add(sub)
    for name, command in sub.choices.items():
        command.epilog = docs_link(f"reference/cli/{name}")
    return parser


def _console_messages() -> logging.Handler:
    """Print the package's progress messages (loading, anchor search, the anchor found) on stderr."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    package = logging.getLogger("text2mesh")
    package.setLevel(logging.INFO)
    package.addHandler(handler)
    return handler


def _print_error(error: Exception, as_json: bool) -> None:
    """One line on stderr: ``error: ...``, or with --json one JSON object ``{"error": ...}``; an OSError (a write
    that failed after the checks: disk full, a folder removed meanwhile) names its file."""
    message = f"{error.filename or 'a file'}: {error.strerror or error}" if isinstance(error, OSError) else str(error)
    print(json.dumps({"error": message}) if as_json else f"error: {message}", file=sys.stderr)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A library warning as one line of ours, without the source location."""
    print(f"warning: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the process exit status."""
    import warnings

    parser = build_parser()
    args = parser.parse_args(argv)
    shown, warnings.showwarning = warnings.showwarning, _show_warning
    messages = _console_messages()
    try:
        return int(args.run(args) or 0)
    except (Text2MeshError, OSError) as error:
        _print_error(error, getattr(args, "json", False))
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = shown
        logging.getLogger("text2mesh").removeHandler(messages)


if __name__ == "__main__":
    sys.exit(main())
