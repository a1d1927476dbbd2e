"""The ``view`` subcommand's flags; the viewer (torch, Open3D) is imported only when it runs, so ``--help`` stays fast."""

from __future__ import annotations

import argparse

from text2mesh.errors import Text2MeshError

__all__ = ["add_view_command"]


def add_view_command(sub) -> None:
    """Add ``view`` to the CLI's subparsers ``sub``."""
    from text2mesh.pipeline.settings.commands import add_up_flag, tcp_port

    parser = sub.add_parser(
        "view",
        help="open a stylized result in an Open3D window",
        description="Show a stylize output folder (its mesh.ply, or while it trains its live preview.ply, and the "
        "input mesh its config.json names), "
        "a morph folder (its frames) or any mesh file. Keys: C colour/gray geometry, O original mesh side by "
        "side, T textured copy/vertex colours, N/B next/previous morph frame, Q quit.",
    )
    parser.add_argument("path", metavar="PATH", help="stylize output folder, morph folder or mesh file")
    parser.add_argument("--frame", type=int, default=0, metavar="K",
                        help="with a morph folder: start at frame K (default: 0, run A)")
    parser.add_argument("--screenshot", metavar="FILE.png", help="save one frame as PNG and exit (offscreen without a display)")
    parser.add_argument("--gray", action="store_true", help="start with plain gray geometry")
    parser.add_argument("--original", action="store_true", help="start with the original mesh beside the result")
    parser.add_argument("--textured", action="store_true",
                        help="start with the run's textured copy (mesh_textured.obj) instead of its vertex colours")
    parser.add_argument("--size", type=int, nargs=2, default=(960, 720), metavar=("W", "H"), help="window size in pixels (default: 960 720)")
    parser.add_argument("--web", type=tcp_port, nargs="?", const=8888, default=None, metavar="PORT",
                        help="serve the viewer to a browser at http://localhost:PORT (default 8888), a WebGL page "
                        "that needs no display or GPU on the server (with --follow: live)")
    parser.add_argument("--follow", action="store_true",
                        help="with a run folder: reload its live preview (stylize --preview-every) whenever it "
                        "changes, keeping the camera, and print the iteration, similarity and state; opened before "
                        "the run's first preview, it says so and waits (Ctrl-C stops waiting)")
    parser.add_argument("--wait-for-run", action="store_true",
                        help="with --follow: a folder that does not exist yet is one a run is about to make; wait "
                        "for it instead of refusing the path")
    add_up_flag(parser, "a run's own, or a mesh file's format convention (+z for STL and 3MF, +y otherwise)")

    def run(args: argparse.Namespace) -> int:
        from text2mesh.pipeline import viewer

        if args.wait_for_run and not args.follow:
            raise Text2MeshError("--wait-for-run waits for the run that --follow follows; add --follow")
        if args.follow:
            viewer.check_follow(args.path, wait_for_run=args.wait_for_run)  # nothing that would wait forever
            if args.screenshot is None and args.frame == 0:  # --frame is refused below without a wait
                viewer.wait_for_first_preview(args.path)  # opened as the run starts: its first preview is to come
        target = viewer.resolve_target(args.path, frame=args.frame, up=args.up)
        options = viewer.ViewOptions(gray=args.gray, show_original=args.original, textured=args.textured,
                                     size=tuple(args.size), follow=args.follow and args.screenshot is None)
        if args.web is not None:
            if args.screenshot is not None:
                raise Text2MeshError("--web serves the view to a browser; --screenshot saves one frame: give one of them")
            viewer.serve_web(target, options, args.web)
        elif args.screenshot is None:
            viewer.show(target, options)
        elif viewer.display_available():
            viewer.window_screenshot(target, options, args.screenshot)
        else:
            viewer.offscreen_screenshot(target, options, args.screenshot)
            print(f"no display available: rendered {args.screenshot} offscreen")
        return 0

    parser.set_defaults(run=run)
