"""Starting the web app: the data directory, the queue, the cleanup of old runs, the launch."""

from __future__ import annotations

import ipaddress
import os
import signal
import threading
import warnings
from dataclasses import dataclass

from text2mesh.errors import Text2MeshError

__all__ = ["AppOptions", "serve", "default_concurrency", "exposure_warning"]


@dataclass(frozen=True)
class AppOptions:
    """The ``app`` command's flags (see its ``--help``)."""

    host: str = "127.0.0.1"
    port: int = 7860
    data_dir: str = "outputs/app"
    concurrency: int | None = None
    queue_size: int = 64
    keep_hours: float = 24.0
    max_upload_mb: float = 50.0
    max_faces: int = 500_000
    root_path: str = ""


def default_concurrency() -> int:
    """Runs at once by default: one per GPU, else one per 4 CPU cores (a CPU run uses every thread it gets, and
    two runs sharing 2 cores each take twice as long as one run after the other)."""
    import torch  # deferred: seconds to import, and only the default needs it

    gpus = torch.cuda.device_count() if torch.cuda.is_available() else 0
    return gpus if gpus else max(1, (os.cpu_count() or 1) // 4)


def exposure_warning(host: str) -> str | None:
    """The warning for an address other machines can reach; None for a loopback one."""
    try:
        local = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:  # a host name: it may resolve to anything
        local = False
    if local:
        return None
    return (f"serving on {host}: anyone who can reach this machine can upload meshes and run jobs on it, with no "
            "login; keep it on 127.0.0.1 behind a reverse proxy that authenticates (docs: tutorials/web-app.md)")


def _cleanup_loop(store, running, stop: threading.Event) -> None:
    """Remove old runs now and then, for as long as the app serves (never a running one)."""
    interval = max(5.0, min(600.0, store.keep_s / 4))
    while not stop.is_set():
        store.remove_old(running.folders())
        stop.wait(interval)


def serve(options: AppOptions) -> int:
    """Serve the app until Ctrl-C; the running jobs are then stopped as Ctrl-C stops a run (checkpoints kept).

    Raises:
        Text2MeshError: Gradio is not installed.
    """
    os.environ.setdefault("GRADIO_ANALYTICS_ENABLED", "False")  # no calls home from a tool meant to run offline
    try:
        import gradio  # noqa: F401  (the check: the extra may not be installed)
    except ImportError:
        raise Text2MeshError("the web app needs Gradio: pip install 'text2mesh[app]' (or make setup)") from None
    from text2mesh.pipeline.app.running import Running
    from text2mesh.pipeline.app.store import Store, UploadLimits
    from text2mesh.pipeline.app.ui import build_app

    exposed = exposure_warning(options.host)
    if exposed:
        warnings.warn(exposed, UserWarning, stacklevel=2)
    store = Store(options.data_dir, UploadLimits(options.max_upload_mb, options.max_faces), options.keep_hours)
    running = Running()
    concurrency = options.concurrency or default_concurrency()
    threads = max(1, (os.cpu_count() or 1) // concurrency)
    demo = build_app(store, running, threads=threads, concurrency=concurrency)
    demo.queue(default_concurrency_limit=4, max_size=options.queue_size)
    stop = threading.Event()
    threading.Thread(target=_cleanup_loop, args=(store, running, stop), daemon=True, name="cleanup").start()
    root = options.root_path.rstrip("/")
    print(f"serving text2mesh at http://{options.host}:{options.port}{root}/ ({concurrency} run(s) at once, "
          f"{threads} thread(s) each; data in {store.root})", flush=True)
    # SIGTERM (a service manager, a container's stop) shuts down as Ctrl-C does: the running jobs checkpoint
    previous = signal.signal(signal.SIGTERM, _interrupt) if threading.current_thread() is threading.main_thread() else None
    try:
        demo.launch(server_name=options.host, server_port=options.port, root_path=root or None,
                    max_file_size=int(options.max_upload_mb * 2**20), allowed_paths=[str(store.root)],
                    show_error=True, ssr_mode=False, quiet=True)
    finally:
        stop.set()
        stopped = running.cancel_all()
        if stopped:
            saved = running.wait(120)
            print(f"stopped {stopped} running job(s); " + ("each saved its checkpoint (Resume on the page)" if saved
                  else "some were still saving after 120 s"), flush=True)
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return 0


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt
