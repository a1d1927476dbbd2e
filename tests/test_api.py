"""The public API: its names, and the Python API page's example run as written."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import text2mesh
from tools.docs.examples import block_texts

ROOT = Path(__file__).resolve().parents[1]


def test_the_public_names_resolve_and_are_documented():
    assert set(text2mesh.__all__) >= {"load_mesh", "save_mesh", "load_encoder", "StylizeConfig", "stylize",
                                      "search_anchor", "apply_style"}
    for name in text2mesh.__all__:
        value = getattr(text2mesh, name)
        if name != "__version__":
            assert value.__doc__ and value.__doc__.strip(), name
    assert "apply_style" in dir(text2mesh)


@pytest.mark.slow
def test_the_python_api_page_example_runs(tmp_path):
    page = (ROOT / "docs" / "reference" / "python.md").read_text()
    section = page.split("# Python API", 1)[1].split("\n## ", 1)[0]
    code = block_texts(section, "python")[0]
    code = code.replace('"outputs/api', f'"{tmp_path}/api')  # the example's output folder, here a temporary one
    script = tmp_path / "example.py"
    script.write_text(code)
    env = {"PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "TEXT2MESH_CACHE": str(tmp_path / "cache"), "PATH": "/usr/bin:/bin",
           "HOME": str(tmp_path)}
    done = subprocess.run([sys.executable, str(script)], cwd=ROOT, capture_output=True, text=True, timeout=600,
                          env=env)
    assert done.returncode == 0, done.stderr
    assert "text: a blue and yellow striped vase" in done.stdout
    written = {p.name for p in (tmp_path / "api").iterdir()}
    assert {"mesh.ply", "mesh.glb", "field.pt", "config.json", "vase_again.glb"} <= written
    again = text2mesh.load_mesh(tmp_path / "api" / "vase_again.glb", frame=None)
    run = text2mesh.load_mesh(tmp_path / "api" / "mesh.glb", frame=None)
    np.testing.assert_allclose(again.vertices, run.vertices, atol=1e-4)  # the style re-applied to the same mesh
