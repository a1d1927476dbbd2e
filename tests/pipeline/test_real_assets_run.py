"""Whole stylize runs on meshes as users bring them: split seams, mixed winding, Z-up files, coarse meshes."""

import dataclasses
import json
import warnings

import numpy as np
import pytest
import trimesh

from tests.common import make_tiny_encoder, procedural
from tests.io.test_real_assets import flip_some, split_along_seam
from tests.pipeline.test_stylize_run import run_config
from text2mesh.errors import ConfigError
from text2mesh.io import load_mesh, mesh_from_arrays, save_mesh
from text2mesh.io.mesh import up_rotation
from text2mesh.io.statistics import run_info
from text2mesh.pipeline.apply import apply_style
from text2mesh.pipeline.evaluate import evaluate_run
from text2mesh.pipeline.settings.stylize import AnchorConfig, OptimConfig, OutputConfig, StylizeConfig
from text2mesh.pipeline.stylize import stylize


@pytest.fixture(scope="module")
def encoder():
    return make_tiny_encoder()


def ellipsoid():
    """An icosphere stretched along y and off the origin: its orientation shows in every render."""
    vertices, faces = procedural.icosphere(2)
    return vertices * [0.6, 1.2, 0.8] + [0.3, -0.2, 0.1], faces


def write_obj(path, vertices, faces):
    save_mesh(mesh_from_arrays(vertices, faces, frame=None), path)
    return path


def ply_arrays(path):
    """Vertices and colours of a PLY exactly as stored, read by trimesh (the oracle, not our reader)."""
    loaded = trimesh.load(path, process=False)
    return np.asarray(loaded.vertices, np.float32), np.asarray(loaded.visual.vertex_colors)[:, :3]


@pytest.mark.parametrize("field", [True, False], ids=["field", "per-vertex"])
def test_split_seams_stay_closed_in_the_result_and_in_apply(tmp_path, encoder, field):
    """With --no-field every copy has parameters of its own: only the weld keeps them together."""
    vertices, faces = ellipsoid()
    split, split_faces, seam = split_along_seam(vertices, faces)
    path = write_obj(tmp_path / "split.obj", split, split_faces)
    config = run_config(path, tmp_path / "run", 3)
    config = dataclasses.replace(config, network=dataclasses.replace(config.network, field=field))
    out = stylize(config, encoder=encoder).out_dir
    result, colors = ply_arrays(out / "mesh.ply")
    assert len(result) == len(split)  # the file's vertex list, in its order
    copies = slice(len(vertices), None)
    np.testing.assert_array_equal(result[copies], result[seam])  # exactly, in float32
    np.testing.assert_array_equal(colors[copies], colors[seam])
    assert np.abs(result - split.astype(np.float32)).max() > 1e-4  # the field did move the surface
    if not field:
        return  # a per-vertex style applies to its own mesh only
    styled = apply_style(out, load_mesh(path))
    np.testing.assert_array_equal(styled.mesh.vertices[copies], styled.mesh.vertices[seam])
    np.testing.assert_array_equal(styled.displacement[copies], styled.displacement[seam])


def test_randomly_flipped_faces_give_the_same_result_as_the_consistent_mesh(tmp_path, encoder):
    vertices, faces = ellipsoid()
    flipped, which = flip_some(faces, 0.3)
    assert which.any()
    runs = []
    for name, mesh_faces in (("consistent", faces), ("flipped", flipped)):
        path = write_obj(tmp_path / f"{name}.obj", vertices, mesh_faces)
        runs.append(stylize(run_config(path, tmp_path / name, 3), encoder=encoder).out_dir)
    assert (runs[0] / "mesh.ply").read_bytes() == (runs[1] / "mesh.ply").read_bytes()


def test_up_z_on_a_z_up_copy_is_the_y_up_run_turned(tmp_path, encoder):
    vertices, faces = ellipsoid()
    rotation = up_rotation("+z")
    y_file = write_obj(tmp_path / "y.obj", vertices, faces)
    z_file = write_obj(tmp_path / "z.obj", vertices @ rotation, faces)  # rows: what a Z-up exporter stores
    y_run = stylize(run_config(y_file, tmp_path / "y", 3), encoder=encoder).out_dir
    z_run = stylize(run_config(z_file, tmp_path / "z", 3, up="z"), encoder=encoder).out_dir
    y_result, y_colors = ply_arrays(y_run / "mesh.ply")
    z_result, z_colors = ply_arrays(z_run / "mesh.ply")
    radius = np.linalg.norm(vertices - vertices.mean(0), axis=1).max()
    np.testing.assert_allclose(z_result, y_result @ rotation, atol=1e-5 * radius)  # in the Z-up file's frame
    assert np.abs(z_result - y_result).max() > 0.1 * radius  # a frame that ignored --up would fail above
    np.testing.assert_array_equal(z_colors, y_colors)
    settings = json.loads((z_run / "config.json").read_text())
    assert settings["up"] == "+z" and json.loads((y_run / "config.json").read_text())["up"] == "+y"

    # evaluate renders each run upright (the same 24 views, the same scores); apply maps a copy of
    # the source through the run's up and writes it back in the file's frame
    y_score, z_score = (evaluate_run(run, encoder) for run in (y_run, z_run))
    np.testing.assert_allclose(z_score.per_view, y_score.per_view, atol=1e-3)
    lying = evaluate_run(z_run, encoder, up="y")
    assert np.abs(np.asarray(lying.per_view) - np.asarray(y_score.per_view)).max() > 1e-3
    styled = apply_style(z_run, load_mesh(z_file))
    np.testing.assert_allclose(styled.mesh.normalization.to_original(styled.mesh.vertices), z_result,
                               atol=1e-4 * radius)

    with pytest.raises(ConfigError, match=r"--up \+y would change its \+z"):
        stylize(StylizeConfig(resume=str(z_run), up="y", output=OutputConfig(progress=False)), encoder=encoder)
    resumed = stylize(StylizeConfig(resume=str(z_run), optimizer=OptimConfig(iterations=4),
                                    output=OutputConfig(progress=False)), encoder=encoder)
    assert resumed.iterations == 4 and json.loads((z_run / "config.json").read_text())["up"] == "+z"


def test_an_stl_is_z_up_by_default(tmp_path, encoder):
    vertices, faces = ellipsoid()
    stl = tmp_path / "part.stl"
    trimesh.Trimesh(vertices @ up_rotation("+z"), faces, process=False).export(stl)
    y_run = stylize(run_config(write_obj(tmp_path / "y.obj", vertices, faces), tmp_path / "y", 1), encoder=encoder)
    stl_run = stylize(run_config(stl, tmp_path / "stl", 1), encoder=encoder)
    settings = [json.loads((run.out_dir / "config.json").read_text()) for run in (y_run, stl_run)]
    assert settings[1]["up"] == "+z"
    # the stylize frame's centre is the upright mesh's, whichever way the file stores it
    np.testing.assert_allclose(settings[1]["resolved"]["mesh"]["center"], settings[0]["resolved"]["mesh"]["center"],
                               atol=1e-6)


@pytest.mark.slow
def test_the_searched_anchor_stays_in_the_elevation_band(tmp_path, encoder):
    assert AnchorConfig().elevation_band == (-10.0, 60.0)
    path = write_obj(tmp_path / "e.obj", *ellipsoid())
    searched = dataclasses.replace(run_config(path, tmp_path / "default", 1), views=dataclasses.replace(
        run_config(path, tmp_path, 1).views, anchor=None))
    low, high = AnchorConfig().elevation_band
    default = stylize(searched, encoder=encoder)
    assert low <= default.anchor[1] <= high
    narrow = dataclasses.replace(searched, out=str(tmp_path / "narrow"),
                                 views=dataclasses.replace(searched.views, elevation_band=(30.0, 45.0)))
    result = stylize(narrow, encoder=encoder)
    assert 30.0 <= result.anchor[1] <= 45.0
    assert json.loads((tmp_path / "narrow" / "config.json").read_text())["views"]["elevation_band"] == [30.0, 45.0]


@pytest.mark.slow
def test_stylize_says_a_mesh_is_coarse_once_and_following_the_hint_silences_info(tmp_path, encoder, capsys):
    path = write_obj(tmp_path / "ball.obj", *procedural.icosphere(4))  # the hint asks for --subdivide 1
    with pytest.warns(UserWarning, match=r"coarse for a style field .* --subdivide 1 ") as caught:
        stylize(run_config(path, tmp_path / "coarse", 1), encoder=encoder)
    assert sum("coarse for a style field" in str(w.message) for w in caught) == 1
    with warnings.catch_warnings(record=True) as followed:
        warnings.simplefilter("always")
        out = stylize(run_config(path, tmp_path / "fine", 1, subdivide=1), encoder=encoder).out_dir
    assert not [w for w in followed if "coarse" in str(w.message)]
    run_info(str(out / "mesh.ply"), max_faces=10**6, as_json=False)
    assert "hint:" not in capsys.readouterr().out
