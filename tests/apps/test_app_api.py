"""The app through gradio_client: a job end to end, two clients at once, bad input, cancel and resume."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
import zipfile

import pytest
import trimesh

from tests.apps.helpers import ROOT, write_meshes
from text2mesh.pipeline.app.jobs import Job
from text2mesh.pipeline.run.folders import AppJobFolder

SMALL = {"texture": 32, "turntable_frames": 4}  # seconds, not minutes: tiny maps and a 4-frame turntable


def _vertices(glb) -> int:
    return len(trimesh.load(glb, force="mesh", process=False).vertices)


@pytest.mark.slow
def test_two_clients_at_once_each_get_their_own_result_end_to_end(client_for, app_server, tmp_path):
    meshes = write_meshes(tmp_path / "meshes")
    from gradio_client import handle_file

    results, errors = {}, []

    def run(name, **options):
        try:
            results[name] = client_for().predict(handle_file(str(meshes[name])), "a red sphere", 3, "demo",
                                                 api_name="/stylize", **SMALL, **options)
        except Exception as error:  # noqa: BLE001  (reported below, with which client)
            errors.append(f"{name}: {error!r}")

    # the sphere searches its anchor (the sheet); the ring is given one
    threads = [threading.Thread(target=run, args=("bands",)),
               threading.Thread(target=run, args=("ring",), kwargs={"anchor": "90 20"})]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=400)
    assert errors == []
    glb, textured, run_zip, turntable, plot, message = results["bands"]
    assert _vertices(glb) == 162 and _vertices(results["ring"][0]) == 128  # each its own mesh
    assert message.startswith("done: 3 iterations, final score")
    with zipfile.ZipFile(textured) as archive:
        assert {"mesh_textured.obj", "mesh_textured.mtl", "texture.png"} <= set(archive.namelist())
    with zipfile.ZipFile(run_zip) as archive:
        assert {"run/mesh.glb", "run/field.pt", "run/config.json", "run/log.jsonl"} <= set(archive.namelist())
    assert turntable.endswith(".gif") and plot.endswith(".png")
    runs = app_server.runs()
    assert len({path.parent for path in runs}) == 2 and len(runs) == 2  # two users, a folder each
    sphere = next(AppJobFolder(path) for path in runs if "bands" in AppJobFolder(path).request.read_text())
    assert sphere.sheet.is_file()  # the anchor search's contact sheet
    record = json.loads(sphere.run.record_file.read_text())
    assert record["clip"]["encoder"] == "demo" and record["optimizer"]["iterations"] == 3


def _cli_error(*args, cwd) -> str:
    done = subprocess.run([sys.executable, str(ROOT / "cli.py"), *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 1
    return done.stderr.strip().splitlines()[-1].removeprefix("error: ")


def test_bad_input_is_the_clis_one_line_message(client_for, tmp_path):
    from gradio_client import handle_file
    from gradio_client.exceptions import AppError

    meshes = write_meshes(tmp_path / "meshes")
    client = client_for()
    cases = [
        ((meshes["broken"], "a red sphere"), {}, _cli_error("info", "broken.obj", cwd=meshes["broken"].parent)),
        ((meshes["bands"], ""), {"anchor": "90 20"}, _cli_error("stylize", "x.obj", "", cwd=tmp_path)),
        ((meshes["bands"], "a red sphere"), {"anchor": "90 20", "regions": "lid=a blue lid"}, "lid"),
    ]
    for (mesh, prompt), options, expected in cases:
        with pytest.raises(AppError) as raised:
            client.predict(handle_file(str(mesh)), prompt, 3, "demo", api_name="/stylize", **SMALL, **options)
        message = str(raised.value)
        assert expected in message and "Traceback" not in message and "upload." not in message, message
    assert "group:left" in message  # an unknown part: the CLI's list of the file's parts


@pytest.mark.slow
def test_cancel_leaves_a_resumable_run(client_for, app_server, tmp_path):
    from gradio_client import handle_file

    meshes = write_meshes(tmp_path / "meshes")
    before = set(app_server.runs())
    client = client_for()
    job = client.submit(handle_file(str(meshes["bands"])), "a red sphere", 200, "demo", api_name="/stylize",
                        texture=0, turntable_frames=0, anchor="90 20")
    deadline, folder = time.monotonic() + 240, None
    while time.monotonic() < deadline:
        new = set(app_server.runs()) - before
        folder = AppJobFolder(new.pop()) if new else None
        state = folder.run.read_preview_state() if folder else None
        if state and state["iteration"] >= 2:
            break
        time.sleep(0.3)
    else:
        pytest.fail("the run showed no second iteration in 240 s")
    assert client.predict(api_name="/cancel").startswith("cancelled 1 run(s)")
    message = job.result(timeout=120)[-1]
    state = folder.run.read_preview_state()
    assert state["state"] == "stopped" and message.startswith(f"stopped after iteration {state['iteration']} of 200")
    assert folder.run.checkpoint.is_file()
    # the app's own resume (the page's Resume button runs it): the checkpoint continues, here for 2 iterations more
    updates = list(Job(folder, max_faces=10_000, threads=2).resume(iterations=state["iteration"] + 2))
    assert updates[-1].stage == "done", updates[-1]
    assert folder.run.read_preview_state()["iteration"] == state["iteration"] + 2
