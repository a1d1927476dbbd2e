"""`cli.py anchor` and `cli.py view`: output formats, files written, one-line errors."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest

import cli
from tests.pipeline.anchor.anchor_meshes import angle_between, direction, striped_on_one_side
from tests.pipeline.viewer_fixtures import foreground, load_rgb, make_output_folder, red_fraction
from text2mesh.io import mesh_from_arrays, save_mesh

ROOT = Path(__file__).resolve().parents[1]
PROMPT = "a blue and yellow striped sphere"
SIDE = direction(200.0, 15.0)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    with pytest.MonkeyPatch.context() as patch:
        root = tmp_path_factory.mktemp("onnx-cache")
        patch.setenv("TEXT2MESH_CACHE", str(root))
        yield root


@pytest.fixture(scope="module")
def striped_ply(tmp_path_factory):
    mesh, colors = striped_on_one_side(SIDE)
    path = tmp_path_factory.mktemp("meshes") / "striped.ply"
    save_mesh(mesh, path, colors)
    return path


def _run(capsys, *argv):
    status = cli.main(list(argv))
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def test_anchor_text_output(cache, capsys, striped_ply):
    status, out, err = _run(capsys, "anchor", str(striped_ply), PROMPT, "--encoder", "demo", "--views", "32", "--top", "3")
    assert status == 0, err
    lines = out.splitlines()
    azimuth, elevation, score = (float(x) for x in lines[0].split())
    assert angle_between(direction(azimuth, elevation), SIDE) < 45.0
    assert -1 <= score <= 1
    assert len(lines) == 4 and lines[1].lstrip().startswith("#1")


@pytest.mark.slow
def test_anchor_json_sheet_and_score_map(cache, capsys, tmp_path, striped_ply):
    sheet, score_map = tmp_path / "sheet.png", tmp_path / "maps" / "score.ply"
    status, out, err = _run(capsys, "anchor", str(striped_ply), PROMPT, "--encoder", "demo", "--views", "16",
                            "--top", "4", "--json", "--sheet", str(sheet), "--score-map", str(score_map))
    assert status == 0, err
    result = json.loads(out)
    assert set(result) == {"azimuth", "elevation", "score", "spread", "flat", "top"} and result["flat"] is False
    assert len(result["top"]) == 4
    assert all(set(view) == {"azimuth", "elevation", "score", "neighbourhood"} for view in result["top"])
    assert {k: result["top"][0][k] for k in ("azimuth", "elevation", "score")} == {k: result[k] for k in ("azimuth", "elevation", "score")}
    ranking = [v["neighbourhood"] for v in result["top"]]
    assert ranking == sorted(ranking, reverse=True)
    image = load_rgb(sheet)
    assert image.shape == (4 * (128 + 26), 4 * 128, 3)  # 16 tiles of 128 px, 4 x 4
    assert foreground(image).mean() > 0.05
    colored = o3d.io.read_triangle_mesh(str(score_map))
    colors, points = np.asarray(colored.vertex_colors), np.asarray(colored.vertices)
    facing = points @ SIDE
    # viridis grows brighter with the score: the striped side is seen by the best-scoring views
    assert colors[facing > 0.3].mean() > colors[facing < -0.3].mean() + 0.1


@pytest.mark.slow
def test_gray_flag_ignores_the_file_colours(cache, capsys, striped_ply):
    status, out, err = _run(capsys, "anchor", str(striped_ply), PROMPT, "--encoder", "demo", "--views", "8", "--json")
    coloured = json.loads(out)["score"]
    status, out, err = _run(capsys, "anchor", str(striped_ply), PROMPT, "--encoder", "demo", "--views", "8", "--json",
                            "--gray")
    assert status == 0, err
    assert json.loads(out)["score"] < coloured  # a gray sphere matches the striped prompt less


@pytest.mark.parametrize(
    "extra, message",
    [(["--views", "0"], "--views"), (["--encoder", "no-such-model"], "no-such-model"),
     (["--elevation-band", "30", "-30"], "--elevation-band"), (["--sheet", "sheet.jpg"], "--sheet"),
     (["--top", "-1"], "--top"), (["--max-faces", "10"], "raise it with --max-faces")],
)
def test_anchor_bad_input_is_one_line(cache, capsys, striped_ply, extra, message):
    status, out, err = _run(capsys, "anchor", str(striped_ply), PROMPT, "--encoder", "demo", *extra)
    assert status == 1
    assert err.count("\n") == 1 and err.startswith("error: ") and message in err
    assert out == ""


def test_anchor_on_an_invisible_mesh_fails(cache, capsys, tmp_path):
    square = mesh_from_arrays(np.float32([[0, 0, 0], [1, 0, 0], [0, 0, 1], [1, 0, 1]]), np.int64([[0, 2, 1], [1, 2, 3]]))
    path, sheet = tmp_path / "square.ply", tmp_path / "sheet.png"
    save_mesh(square, path)
    status, _, err = _run(capsys, "anchor", str(path), "a red sphere", "--encoder", "demo", "--views", "8",
                          "--elevation-band", "0", "0", "--sheet", str(sheet))
    assert status == 1 and "no candidate view sees the mesh" in err and err.count("\n") == 1
    assert not sheet.exists()


@pytest.mark.slow
def test_anchor_exit_status_of_the_process(cache, tmp_path, striped_ply):
    result = subprocess.run([sys.executable, "cli.py", "anchor", str(striped_ply), PROMPT, "--views", "0"],
                            cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 1
    assert result.stderr.startswith("error: ") and "Traceback" not in result.stderr


def test_view_without_display(capsys, monkeypatch, tmp_path):
    monkeypatch.delenv("DISPLAY", raising=False)
    folder = make_output_folder(tmp_path)
    status, out, err = _run(capsys, "view", str(folder))
    assert status == 1 and err.count("\n") == 1 and "no display" in err and "--screenshot" in err
    shot = tmp_path / "shot.png"
    status, out, err = _run(capsys, "view", str(folder), "--screenshot", str(shot), "--size", "160", "120")
    assert status == 0, err
    assert out.splitlines() == [f"no display available: rendered {shot} offscreen"]
    image = load_rgb(shot)
    assert image.shape == (120, 160, 3) and red_fraction(image) > 0.05


def test_view_missing_path(capsys, tmp_path):
    status, out, err = _run(capsys, "view", str(tmp_path / "nothing"))
    assert status == 1 and err.startswith("error: ") and "does not exist" in err


@pytest.mark.parametrize("encoder", ["demo", "ViT-B-32"])
@pytest.mark.parametrize("prompt", ["", "   "])
def test_an_empty_prompt_is_refused_as_empty_before_any_encoder(capsys, striped_ply, encoder, prompt, monkeypatch):
    import text2mesh.encoders

    monkeypatch.setattr(text2mesh.encoders, "load_encoder", lambda *a, **k: pytest.fail("an encoder was loaded"))
    status, out, err = _run(capsys, "anchor", str(striped_ply), prompt, "--encoder", encoder)
    assert status == 1 and out == ""
    assert err == 'error: PROMPT is empty: give a text such as "a red vase"\n'


def test_apply_and_bake_of_a_missing_run_say_what_to_give(capsys, tmp_path, striped_ply):
    for argv in (["apply", str(tmp_path / "none"), str(striped_ply), "--out", str(tmp_path / "o")],
                 ["bake", str(tmp_path / "none")]):
        status, out, err = _run(capsys, *argv)
        assert status == 1 and "--resume" not in err
        assert err.startswith("error: ") and err.endswith("give the folder of a stylize run (its --out), or its field.pt\n")
