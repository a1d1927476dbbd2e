import json
import subprocess
import sys

import numpy as np
import pytest

import cli
from tests.common import procedural
from tests.io import helpers


@pytest.fixture
def quad_mesh(tmp_path):
    path = tmp_path / "quads.obj"
    path.write_text(helpers.polygon_obj(helpers.POLYGON_VERTICES, helpers.POLYGONS) + "f 1 2 3\n")
    return path


def test_info_prints_statistics_and_repair_report(quad_mesh, capsys):
    assert cli.main(["info", str(quad_mesh)]) == 0
    out = capsys.readouterr().out
    assert "faces: 6" in out and "triangulated 2 polygons" in out and "removed 1 duplicate faces" in out


def test_info_json(quad_mesh, capsys):
    assert cli.main(["info", str(quad_mesh), "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    assert document["statistics"]["faces"] == 6
    assert document["repair"]["polygons_triangulated"] == 2 and document["repair"]["duplicate_faces_removed"] == 1


def _bad_inputs(tmp_path):
    (tmp_path / "empty.ply").write_bytes(b"")
    (tmp_path / "mesh.xyz").write_text("1 2 3\n")
    (tmp_path / "cloud.obj").write_text("v 0 0 0\nv 1 1 1\n")
    (tmp_path / "past.off").write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 5\n")
    helpers.write_with_open3d(tmp_path / "cube.ply", *procedural.cube())
    return [
        (["info", str(tmp_path / "missing.obj")], "no such file"),
        (["info", str(tmp_path)], "is a directory"),
        (["info", str(tmp_path / "mesh.xyz")], "unknown mesh format"),
        (["info", str(tmp_path / "empty.ply")], "is empty"),
        (["info", str(tmp_path / "cloud.obj")], "no faces"),
        (["info", str(tmp_path / "past.off")], "past the 3 vertices"),
        (["info", str(tmp_path / "cube.ply"), "--max-faces", "10"], "--max-faces 12"),
    ]


def test_bad_inputs_print_one_error_line_and_exit_1(tmp_path, capsys):
    for argv, message in _bad_inputs(tmp_path):
        before = sorted(p.name for p in tmp_path.iterdir())
        assert cli.main(argv) == 1, argv
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], captured.err
        assert captured.out == "" and sorted(p.name for p in tmp_path.iterdir()) == before


@pytest.mark.parametrize("case", [0, 6])
def test_bad_input_through_the_real_process(tmp_path, case):
    argv, message = _bad_inputs(tmp_path)[case]
    result = subprocess.run([sys.executable, "cli.py", *argv], capture_output=True, text=True, timeout=120)
    assert result.returncode == 1
    assert "Traceback" not in result.stderr and message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("command", [["info"], ["anchor"]])
def test_json_errors_are_json(tmp_path, capsys, command):
    args = [*command, str(tmp_path / "missing.obj")] + (["a red sphere", "--encoder", "demo"] if command == ["anchor"] else [])
    assert cli.main([*args, "--json"]) == 1
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert captured.out == "" and len(lines) == 1
    assert "missing.obj" in json.loads(lines[0])["error"]


def test_info_hints_at_subdivision_for_a_coarse_mesh(tmp_path, capsys):
    coarse, fine = tmp_path / "coarse.obj", tmp_path / "fine.ply"
    from text2mesh.io import mesh_from_arrays, save_mesh

    save_mesh(mesh_from_arrays(*procedural.icosphere(2)), coarse)  # 162 vertices
    save_mesh(mesh_from_arrays(*procedural.icosphere(6)), fine)  # 40962 vertices, short edges
    assert cli.main(["info", str(coarse)]) == 0
    assert "hint: coarse for a style field (162 vertices" in capsys.readouterr().out
    assert cli.main(["info", str(fine), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["hint"] is None


def test_info_counts_boundaries_and_components_after_the_weld(tmp_path, capsys):
    # a flat-shaded export: every triangle has its own three corners (36 vertices), welded on load
    vertices, faces = procedural.cube()
    soup = vertices[faces].reshape(-1, 3)
    path = tmp_path / "flat.obj"
    path.write_text(helpers.polygon_obj(soup, np.arange(len(soup)).reshape(-1, 3)))
    assert cli.main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "welded 36 vertices at 8 shared positions" in out
    assert "boundary edges: 0 (after the weld; 36 between the file's own vertices)" in out
    assert "connected components: 1 (after the weld; 12 through the file's own vertices)" in out
    assert "euler characteristic: 2" in out and "edges: 18" in out
    assert "kept 0 non-manifold edges (0.0% of 18) and 0 boundary edges" in out
    assert cli.main(["info", str(path), "--json"]) == 0
    statistics = json.loads(capsys.readouterr().out)["statistics"]
    assert (statistics["boundary_edges"], statistics["components"]) == (0, 1)
    assert (statistics["unwelded_boundary_edges"], statistics["unwelded_components"]) == (36, 12)


def test_info_on_a_cad_mesh_names_an_edge_length_that_stylize_then_accepts(tmp_path, capsys):
    from text2mesh.io import mesh_from_arrays, save_mesh
    from text2mesh.io.statistics import is_coarse
    from text2mesh.pipeline.settings.stylize import StylizeConfig
    from text2mesh.pipeline.train.prepare import load_source_mesh

    # a finely divided side with two caps of long fan triangles: --subdivide 3 would make 655,360 faces
    path = tmp_path / "part.ply"
    save_mesh(mesh_from_arrays(*procedural.surface_of_revolution(np.full(32, 0.5), np.linspace(-0.5, 0.5, 32),
                                                                  segments=160)), path)
    assert cli.main(["info", str(path), "--max-faces", "100000"]) == 0
    hint = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("hint: coarse"))
    assert "--subdivide" not in hint and "stylize it with --max-edge-length 0.1 " in hint
    mesh = load_source_mesh(StylizeConfig(mesh=str(path), max_faces=100_000, max_edge_length=0.1))  # as stylize does
    assert len(mesh.faces) <= 100_000 and not is_coarse(mesh)
