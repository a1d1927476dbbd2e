"""Command-line front end: parses flags into configs and calls plain functions.

    python cli.py info MESH              statistics and repair report of a mesh
    python cli.py anchor MESH PROMPT     best view of MESH for PROMPT
    python cli.py stylize MESH PROMPT    stylize MESH toward PROMPT
    python cli.py view PATH              show a stylized result in an Open3D window

User mistakes print one line (``error: ...``) and exit 1; nothing is written on failure.
"""

from __future__ import annotations

import argparse
import sys

from text2mesh.errors import Text2MeshError

NOT_BUILT_EXIT = 2


def _not_built(name: str):
    def run(args: argparse.Namespace) -> int:
        print(f"error: '{name}' is not available in this version yet", file=sys.stderr)
        return NOT_BUILT_EXIT

    return run


# Each subcommand registers its flags and returns the function that runs it; the heavy imports
# happen inside those functions so that `--help` stays fast.


def _add_info(sub) -> None:
    parser = sub.add_parser("info", help="print a mesh's statistics and repair report")
    parser.add_argument("mesh", metavar="MESH", help="mesh file (.obj, .ply, .off, .stl, .glb, .gltf, .fbx)")
    parser.add_argument("--max-faces", type=int, default=2_000_000, metavar="N",
                        help="refuse meshes with more triangles than this (default: 2000000)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")

    def run(args: argparse.Namespace) -> int:
        from text2mesh.io.statistics import run_info

        return run_info(args.mesh, max_faces=args.max_faces, as_json=args.json)

    parser.set_defaults(run=run)


def _add_anchor(sub) -> None:
    parser = sub.add_parser("anchor", help="find the best view of a mesh for a prompt")
    parser.set_defaults(run=_not_built("anchor"))


def _add_stylize(sub) -> None:
    from text2mesh.configs import add_config_arguments, config_from_args
    from text2mesh.pipeline.config import StylizeConfig

    parser = sub.add_parser(
        "stylize",
        help="stylize a mesh toward a text prompt or image",
        usage="%(prog)s MESH [PROMPT] [--image FILE] [--out DIR] [options]  |  %(prog)s --resume DIR",
        description="Learn a neural style field (vertex colours and displacements along the normals) so that "
        "renders of MESH match PROMPT and/or --image in CLIP space. Writes mesh.ply/.obj/.glb, field.pt, "
        "render.png, turntable.gif, log.jsonl, loss.png and config.json into --out. Ctrl-C saves a "
        "checkpoint that --resume continues.",
    )
    parser.add_argument("mesh", nargs="?", default="", metavar="MESH",
                        help="input mesh file (.obj, .ply, .off, .stl, .glb, ...); optional with --resume")
    parser.add_argument("prompt", nargs="?", default=None, metavar="PROMPT",
                        help='target text, e.g. "a vase made of wicker" (optional with --image or --resume)')
    add_config_arguments(parser, StylizeConfig, skip=("mesh", "prompt"))

    def run(args: argparse.Namespace) -> int:
        from text2mesh.pipeline.stylize import stylize

        result = stylize(config_from_args(StylizeConfig, args, mesh=args.mesh, prompt=args.prompt))
        if not result.completed:
            print(f"stopped after iteration {result.iterations}; checkpoint and current mesh in {result.out_dir}; "
                  f"continue with: python cli.py stylize --resume {result.out_dir}", file=sys.stderr)
            return 130
        similarity = "n/a" if result.similarity is None else f"{result.similarity:.4f}"
        print(f"stylized mesh ({result.iterations} iterations, similarity {similarity}, anchor "
              f"{result.anchor[0]:.1f} {result.anchor[1]:.1f}) written to {result.out_dir}/")
        print(f"open it with: python cli.py view {result.out_dir}")
        return 0

    parser.set_defaults(run=run)


def _add_view(sub) -> None:
    parser = sub.add_parser("view", help="open a stylized result in an Open3D window")
    parser.set_defaults(run=_not_built("view"))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="text2mesh", description="Text-driven neural stylization of meshes.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (_add_info, _add_anchor, _add_stylize, _add_view):
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except Text2MeshError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
