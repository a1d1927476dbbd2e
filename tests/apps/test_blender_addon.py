"""The Blender add-on in Debian's headless Blender (installed by scripts/bootstrap.sh): its zip installs and
enables, stylizes a moved, rotated, scaled UV sphere with two material slots through the real CLI with the
demo encoder, and the CLI's one-line error of an empty prompt becomes the operator's report.

One Blender session (blender_session.py) does both and writes what it saw to a JSON file; the tests read it.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.blender import run_blender
from text2mesh.apps.addon_zip import write_addon_zip

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
pytestmark = pytest.mark.slow


def _text2mesh_script() -> str:
    """The text2mesh console script of the Python running the tests (the venv's)."""
    script = Path(sys.executable).with_name("text2mesh")
    if not script.is_file():
        pytest.fail(f"{script} is missing: pip install -e . installs the text2mesh console script")
    return str(script)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("blender_addon")
    addon = write_addon_zip(tmp / "text2mesh_blender.zip")
    out = tmp / "session.json"
    # the add-on installs into these folders, not the user's own Blender configuration
    env = {**os.environ, "TEXT2MESH_EXECUTABLE": _text2mesh_script(), "PYTHONPATH": str(ROOT),
           "BLENDER_USER_SCRIPTS": str(tmp / "scripts"), "BLENDER_USER_CONFIG": str(tmp / "config")}
    done = run_blender(HERE / "blender_session.py", str(addon), str(tmp / "runs"), str(out), cwd=tmp, env=env,
                       timeout=300)
    assert out.is_file(), f"blender wrote no report:\n{done.stdout[-4000:]}\n{done.stderr[-3000:]}"
    return json.loads(out.read_text()), done.stdout


def test_the_operator_imports_the_result_as_a_new_object_in_the_originals_place(session):
    report, stdout = session
    assert report["raised"] is None and report["returned"] == ["FINISHED"], (report["raised"], stdout[-3000:])
    assert report["objects"] == ["Sphere", "Sphere (text2mesh)"]  # the preview object is gone
    result, before = report["result"], report["before"]
    # the original's transform, exactly: the same matrix, location, rotation and scale, no parent
    np.testing.assert_allclose(result["matrix"], before["matrix"], atol=1e-6)
    np.testing.assert_allclose(result["location"], [1, 2, 3], atol=1e-6)
    np.testing.assert_allclose(result["rotation"], np.radians([30, 10, 50]), atol=1e-6)
    np.testing.assert_allclose(result["scale"], [1.5, 1.0, 0.8], atol=1e-6)
    assert result["parent"] is None
    # in the same place: the world box of the modified original (modifiers applied), to the displacement's
    # reach (--max-displacement 0.1 of the unit sphere the CLI stylizes in; 2 iterations move far less)
    box, original = np.array(result["box"]), np.array(before["box"])
    radius = np.linalg.norm(original[1] - original[0]) / 2
    np.testing.assert_allclose(box, original, atol=0.1 * radius)
    np.testing.assert_allclose(box.mean(0), original.mean(0), atol=0.02 * radius)
    assert result["vertices"] >= 400  # the subdivision modifier's mesh (114 vertices without it)


def test_the_result_has_the_runs_textured_material(session):
    report, _ = session
    result = report["result"]
    assert result["material"] == "Sphere (text2mesh)"
    assert result["base_color_from"] == ["ShaderNodeTexImage"] and result["normal_from"] == ["ShaderNodeNormalMap"]
    assert len(result["images"]) == 2  # base colour and normal map, packed in the GLB


def test_the_original_is_left_untouched(session):
    report, _ = session
    before, after = report["before"], report["after"]
    assert after["matrix"] == before["matrix"] and after["vertices"] == before["vertices"]
    assert after["materials"] == before["materials"] == ["Red paint", "Blue"]


def test_the_run_folder_holds_the_export_with_its_materials_and_the_region_was_sent(session):
    report, _ = session
    run = Path(report["run_dir"])
    exported = (run / "input.obj").read_text().splitlines()
    assert [line for line in exported if line.startswith("usemtl")] == ["usemtl Red paint", "usemtl Blue"]
    record = json.loads((run / "config.json").read_text())
    assert json.dumps(record).count("material:Red paint") >= 1 and record["up"] == "+y"


def test_an_error_of_the_cli_becomes_one_report(session):
    report, _ = session
    empty = report["empty"]
    cli = subprocess.run([_text2mesh_script(), "stylize", str(Path(empty["run_dir"]) / "input.obj"), ""],
                         capture_output=True, text=True, timeout=120)
    (line,) = cli.stderr.splitlines()
    assert cli.returncode == 1 and line.startswith("error: ") and "PROMPT is empty" in line
    assert empty["returned"] == ["CANCELLED"] and empty["new_objects"] == 0
    assert empty["status"] == line
    assert empty["raised"].strip() == f"Error: {line}"  # bpy.ops raises an operator's ERROR report as it is


def test_the_live_preview_stands_where_the_original_does(session):
    report, _ = session
    preview, original = report["preview"], np.array(report["before"]["box"])
    radius = np.linalg.norm(original[1] - original[0]) / 2
    np.testing.assert_allclose(preview["box"], original, atol=0.1 * radius)
    assert preview["colors"] == 1 and preview["collections"] == preview["original_collections"] and preview["removed"]


def test_resume_of_a_finished_run_is_refused_in_one_report(session):
    report, _ = session
    assert report["resume_finished"].strip() == f"Error: text2mesh: no interrupted run to resume in {report['run_dir']}"
