"""The web app under test: `cli.py app` in a subprocess on a free loopback port, small meshes, loopback-only sockets."""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.common import ctrl_c_as_in_a_terminal
from text2mesh.io import procedural

ROOT = Path(__file__).resolve().parents[2]
_CONNECT, _CREATE_CONNECTION = socket.socket.connect, socket.create_connection  # before the suite refuses them
_LOOPBACK = ("127.0.0.1", "::1", "localhost")


def allow_loopback(monkeypatch) -> None:
    """Let this test's sockets reach this machine's loopback only (the app under test); anything else is refused."""

    def connect(self, address):
        if not (isinstance(address, tuple) and address[0] in _LOOPBACK):
            raise OSError(f"network access is disabled in tests (not loopback: {address!r})")
        return _CONNECT(self, address)

    def create_connection(address, *args, **kwargs):
        if address[0] not in _LOOPBACK:
            raise OSError(f"network access is disabled in tests (not loopback: {address!r})")
        return _CREATE_CONNECTION(address, *args, **kwargs)

    monkeypatch.setattr(socket.socket, "connect", connect)
    monkeypatch.setattr(socket, "create_connection", create_connection)


def write_meshes(folder: Path) -> dict[str, Path]:
    """Small OBJ meshes: the banded sphere (162 vertices, parts left/middle/right), a torus (128 vertices)."""
    folder.mkdir(parents=True, exist_ok=True)
    vertices, faces, labels, names = procedural.banded_sphere(subdivisions=2)
    (folder / "bands.obj").write_text(procedural.parts_obj(vertices, faces, labels, names))
    vertices, faces = procedural.torus(rings=16, segments=8)
    (folder / "ring.obj").write_text(procedural.parts_obj(vertices, faces, [0] * len(faces), ["ring"]))
    (folder / "broken.obj").write_text("this is not a mesh\nf 1 2 x\n")
    return {"bands": folder / "bands.obj", "ring": folder / "ring.obj", "broken": folder / "broken.obj"}


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class AppServer:
    """`cli.py app` serving ``data`` on a free port until :meth:`stop`."""

    def __init__(self, data: Path, cache: Path, concurrency: int = 2):
        self.data, self.port = data, _free_port()
        self.url = f"http://127.0.0.1:{self.port}/"
        env = {**os.environ, "TEXT2MESH_CACHE": str(cache), "GRADIO_TEMP_DIR": str(data.parent / "gradio"),
               "GRADIO_ANALYTICS_ENABLED": "False", "PYTHONPATH": str(ROOT)}
        self.log = data.parent / "app.log"
        with open(self.log, "wb") as log:
            self.process = subprocess.Popen(
                [sys.executable, str(ROOT / "cli.py"), "app", "--data-dir", str(data), "--port", str(self.port),
                 "--concurrency", str(concurrency), "--keep-hours", "1"],
                cwd=data.parent, env=env, stdout=log, stderr=subprocess.STDOUT, preexec_fn=ctrl_c_as_in_a_terminal)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                pytest.fail(f"the app exited: {self.log.read_text()}")
            with contextlib.suppress(OSError), socket.socket() as probe:
                _CONNECT(probe, ("127.0.0.1", self.port))
                return
            time.sleep(0.3)
        self.stop()
        pytest.fail(f"the app did not listen within 120 s: {self.log.read_text()}")

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()  # SIGTERM: the app checkpoints its running jobs and exits
            try:
                self.process.wait(timeout=120)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=30)

    def runs(self) -> list[Path]:
        """Every job folder of every user."""
        return sorted(path for path in (self.data / "users").glob("*/*") if path.name != "staged")


@pytest.fixture(scope="module")
def app_server(tmp_path_factory):
    base = tmp_path_factory.mktemp("app")
    server = AppServer(base / "data", base / "cache")
    yield server
    server.stop()


@pytest.fixture
def client_for(app_server, monkeypatch, tmp_path):
    """A function making a gradio_client of the app (each one its own session: its own user)."""
    from gradio_client import Client

    allow_loopback(monkeypatch)
    return lambda: Client(app_server.url, verbose=False, download_files=str(tmp_path / "downloads"))
