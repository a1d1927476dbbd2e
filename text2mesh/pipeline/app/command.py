"""The ``app`` subcommand's flags; Gradio is imported only when it runs, so ``--help`` stays fast."""

from __future__ import annotations

import argparse

__all__ = ["add_app_command", "DEFAULT_MAX_UPLOAD_MB", "DEFAULT_APP_MAX_FACES"]

DEFAULT_MAX_UPLOAD_MB = 50.0
DEFAULT_APP_MAX_FACES = 500_000
"""Tighter than the CLI's 2,000,000: a web app's users share its machine."""


def add_app_command(sub) -> None:
    """Add ``app`` to the CLI's subparsers ``sub``."""
    from text2mesh.pipeline.settings.commands import positive_float, positive_int, tcp_port

    parser = sub.add_parser(
        "app",
        help="serve the web app (Gradio): stylize from a browser or through its /stylize API",
        description="Serve a web page where users upload a mesh (or pick an example), see what info says of it, "
        "give prompts and settings, watch the run train (progress, live 3D preview, anchor sheet) and download "
        "the result; the same as an API endpoint /stylize (gradio_client). Each job is the stylize command in a "
        "subprocess, in the user's own folder under --data-dir. Needs the app extra: pip install '.[app]'.",
    )
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to listen on (default: 127.0.0.1, this machine only; 0.0.0.0 exposes the app "
                        "to the network, with a warning)")
    parser.add_argument("--port", type=tcp_port, default=7860, help="TCP port (default: 7860)")
    parser.add_argument("--data-dir", default="outputs/app", metavar="DIR",
                        help="where uploads and runs are kept, a folder per user (default: outputs/app)")
    parser.add_argument("--concurrency", type=positive_int, default=None, metavar="N",
                        help="runs at once, the others wait in the queue (default: one per GPU, or one per 4 CPU "
                        "cores); the cores are shared among them")
    parser.add_argument("--queue-size", type=positive_int, default=64, metavar="N",
                        help="runs that may wait in the queue; more are refused (default: 64)")
    parser.add_argument("--keep-hours", type=positive_float, default=24.0, metavar="H",
                        help="remove a run untouched for this long (default: 24)")
    parser.add_argument("--max-upload-mb", type=positive_float, default=DEFAULT_MAX_UPLOAD_MB, metavar="MB",
                        help=f"largest upload in megabytes (default: {DEFAULT_MAX_UPLOAD_MB:g})")
    parser.add_argument("--max-faces", type=positive_int, default=DEFAULT_APP_MAX_FACES, metavar="N",
                        help=f"refuse meshes with more triangles (default: {DEFAULT_APP_MAX_FACES})")
    parser.add_argument("--root-path", default="", metavar="PATH",
                        help="the URL path the app is served under behind a reverse proxy (e.g. /text2mesh)")

    def run(args: argparse.Namespace) -> int:
        from text2mesh.pipeline.app.server import AppOptions, serve

        return serve(AppOptions(host=args.host, port=args.port, data_dir=args.data_dir,
                                concurrency=args.concurrency, queue_size=args.queue_size, keep_hours=args.keep_hours,
                                max_upload_mb=args.max_upload_mb, max_faces=args.max_faces,
                                root_path=args.root_path))

    parser.set_defaults(run=run)
