"""`cli.py morph`: two finished runs on one mesh interpolated into frames."""

import json

import numpy as np
import pytest
from PIL import Image

import cli
from tests.common import make_tiny_encoder, procedural
from tests.pipeline.test_stylize_run import run_config
from text2mesh.errors import ConfigError
from text2mesh.io import load_mesh, mesh_from_arrays, save_mesh
from text2mesh.pipeline import viewer
from text2mesh.pipeline.morph import morph_runs
from text2mesh.pipeline.settings.stylize import OptimConfig
from text2mesh.pipeline.stylize import stylize


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two finished runs on one mesh (different prompts and seeds), and one on another mesh."""
    root = tmp_path_factory.mktemp("morph")
    encoder = make_tiny_encoder()
    vertices, faces = procedural.icosphere(2)
    mesh_file, other_file, moved_file = root / "sphere.ply", root / "other.ply", root / "moved.ply"
    save_mesh(mesh_from_arrays(vertices * 2, faces), mesh_file)
    save_mesh(mesh_from_arrays(*procedural.icosphere(1)), other_file)
    moved = vertices.copy()
    moved[0] *= 1.2  # same faces, one vertex elsewhere
    save_mesh(mesh_from_arrays(moved * 2, faces), moved_file)
    made = {}
    for name, mesh, prompt, seed in (("a", mesh_file, "a red sphere", 0), ("b", mesh_file, "a blue sphere", 1),
                                     ("other", other_file, "a red sphere", 0), ("moved", moved_file, "a red sphere", 0)):
        config = run_config(mesh, root / name, 3, seed=seed, prompt=prompt,
                            optimizer=OptimConfig(iterations=3, seed=seed, lr=0.05))
        made[name] = stylize(config, encoder=encoder).out_dir
    return made


def test_endpoints_are_the_runs_meshes_and_the_midpoint_their_average(tmp_path, runs):
    result = morph_runs(runs["a"], runs["b"], tmp_path / "morph", steps=2, frame_size=64)
    assert [p.name for p in result.frames] == ["morph_000.ply", "morph_001.ply", "morph_002.ply"]
    a, b = (load_mesh(runs[k] / "mesh.ply", frame=None) for k in ("a", "b"))
    assert not np.array_equal(a.colors, b.colors) and not np.array_equal(a.vertices, b.vertices)
    first, middle, last = (load_mesh(p, frame=None) for p in result.frames)
    for frame, run in ((first, a), (last, b)):
        np.testing.assert_array_equal(frame.vertices, run.vertices)
        np.testing.assert_array_equal(frame.colors, run.colors)
        np.testing.assert_array_equal(frame.faces, run.faces)
    # the endpoints are the runs' files byte for byte
    assert (result.out_dir / "morph_000.ply").read_bytes() == (runs["a"] / "mesh.ply").read_bytes()
    assert (result.out_dir / "morph_002.ply").read_bytes() == (runs["b"] / "mesh.ply").read_bytes()
    average = (a.vertices.astype(np.float64) + b.vertices) / 2
    np.testing.assert_allclose(middle.vertices, average, rtol=0, atol=1e-6 * np.abs(average).max())
    assert np.abs(middle.colors - (a.colors.astype(np.float64) + b.colors) / 2).max() <= 0.5 / 255 + 1e-6
    glb = load_mesh(result.out_dir / "morph_001.glb", frame=None)
    np.testing.assert_allclose(glb.vertices, middle.vertices, atol=1e-6)


def test_gif_plays_there_and_back_and_the_sheet_and_record(tmp_path, runs):
    result = morph_runs(runs["a"], runs["b"], tmp_path / "morph", steps=4, frame_size=48)
    gif = Image.open(result.out_dir / "morph.gif")
    assert gif.n_frames == 8 and gif.size == (48, 48)  # 0 1 2 3 4 3 2 1, then it loops
    frames = []
    for index in range(gif.n_frames):
        gif.seek(index)
        frames.append(np.asarray(gif.convert("RGB"), dtype=np.int16))
    assert np.abs(frames[3] - frames[5]).max() <= 2 and np.abs(frames[0] - frames[4]).mean() > 0.5
    sheet = Image.open(result.out_dir / "morph_sheet.png")
    assert sheet.width == 3 * 48 and sheet.height >= 2 * 48  # 5 tiles in a 3-column grid
    record = json.loads((result.out_dir / "morph.json").read_text())
    assert record["steps"] == 4 and record["t"] == [0, 0.25, 0.5, 0.75, 1]
    assert record["anchor"] == json.loads((runs["a"] / "config.json").read_text())["views"]["anchor"]


@pytest.mark.parametrize("pair, match", [
    (("a", "other"), "different meshes"),
    (("a", "moved"), "vertex positions differ"),
])
def test_runs_of_different_meshes_are_refused_in_one_line(tmp_path, runs, capsys, pair, match):
    out = tmp_path / "morph"
    code = cli.main(["morph", str(runs[pair[0]]), str(runs[pair[1]]), "--out", str(out)])
    error = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(error) == 1 and match in error[0] and error[0].startswith("error: ")
    assert not out.exists()


def test_unfinished_runs_bad_steps_and_occupied_folders(tmp_path, runs):
    unfinished = tmp_path / "stopped"
    unfinished.mkdir()
    (unfinished / "mesh.ply").write_bytes((runs["a"] / "mesh.ply").read_bytes())
    settings = json.loads((runs["a"] / "config.json").read_text())
    del settings["final_score"]
    (unfinished / "config.json").write_text(json.dumps(settings))
    with pytest.raises(ConfigError, match="not finished; complete it with: stylize --resume"):
        morph_runs(unfinished, runs["b"], tmp_path / "m1", steps=2)
    with pytest.raises(ConfigError, match="not a stylize output folder"):
        morph_runs(tmp_path / "nowhere", runs["b"], tmp_path / "m2", steps=2)
    settings_only = tmp_path / "settings_only"  # config.json without its mesh.ply
    settings_only.mkdir()
    (settings_only / "config.json").write_bytes((runs["a"] / "config.json").read_bytes())
    with pytest.raises(ConfigError, match="not a stylize output folder"):
        morph_runs(runs["a"], settings_only, tmp_path / "m2", steps=2)
    with pytest.raises(ConfigError, match="--steps must be an integer from 1"):
        morph_runs(runs["a"], runs["b"], tmp_path / "m3", steps=0)
    assert not any((tmp_path / name).exists() for name in ("m1", "m2", "m3"))
    out = tmp_path / "done"
    morph_runs(runs["a"], runs["b"], out, steps=3, frame_size=32)
    (out / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="already holds a morph"):
        morph_runs(runs["a"], runs["b"], out, steps=1)
    morph_runs(runs["a"], runs["b"], out, steps=1, overwrite=True, frame_size=32)
    assert sorted(p.name for p in out.iterdir()) == ["morph.gif", "morph.json", "morph_000.glb", "morph_000.ply",
                                                      "morph_001.glb", "morph_001.ply", "morph_sheet.png", "notes.txt"]


def test_cli_morph_and_view_steps_through_its_frames(tmp_path, runs, capsys):
    out = tmp_path / "morph"
    assert cli.main(["morph", str(runs["a"]), str(runs["b"]), "--steps", "3", "--out", str(out),
                     "--frame-size", "32"]) == 0
    printed = capsys.readouterr().out
    assert "4 frames written" in printed and f"view {out}" in printed
    target = viewer.resolve_target(out, frame=2)
    assert target.mesh_path == out / "morph_002.ply" and len(target.frames) == 4
    assert target.original_path is None and target.anchor is not None
    with pytest.raises(ConfigError, match="--frame 4: .* has frames 0 to 3"):
        viewer.resolve_target(out, frame=4)
    with pytest.raises(ConfigError, match="--frame is for a morph folder"):
        viewer.resolve_target(runs["a"], frame=1)
    shots = []
    for frame in (0, 3):
        shot = tmp_path / f"frame{frame}.png"
        assert cli.main(["view", str(out), "--frame", str(frame), "--screenshot", str(shot), "--size", "64", "64"]) == 0
        shots.append(np.asarray(Image.open(shot).convert("RGB"), dtype=np.int16))
    assert np.abs(shots[0] - shots[1]).mean() > 0.5  # run A's colours, then run B's


def _gif_frames(path) -> list[np.ndarray]:
    gif = Image.open(path)
    frames = []
    for index in range(gif.n_frames):
        gif.seek(index)
        frames.append(np.asarray(gif.convert("RGB"), dtype=np.float64))
    return frames


def test_a_quarter_frame_is_three_quarters_a_and_the_gif_walks_a_to_b_and_back(tmp_path, runs):
    """Frames weigh A by 1 - t (an asymmetric t tells 1 - t from t), and the GIF plays them in order."""
    result = morph_runs(runs["a"], runs["b"], tmp_path / "morph", steps=4, frame_size=48)
    a, b = (load_mesh(runs[k] / "mesh.ply", frame=None) for k in ("a", "b"))
    quarter = load_mesh(result.frames[1], frame=None)
    expected = 0.75 * a.vertices.astype(np.float64) + 0.25 * b.vertices
    np.testing.assert_allclose(quarter.vertices, expected, rtol=0, atol=1e-6 * np.abs(expected).max())
    colours = 0.75 * a.colors.astype(np.float64) + 0.25 * b.colors
    assert np.abs(quarter.colors - colours).max() <= 0.5 / 255 + 1e-6
    assert np.abs(quarter.colors - (0.25 * a.colors.astype(np.float64) + 0.75 * b.colors)).max() > 2 / 255
    # Each GIF frame drifts further from A's render until B's, then comes back: 0 1 2 3 4 3 2 1.
    frames = _gif_frames(result.out_dir / "morph.gif")
    distance = [np.abs(frame - frames[0]).mean() for frame in frames]
    assert all(distance[k] < distance[k + 1] for k in range(4)), distance
    assert all(distance[k] > distance[k + 1] for k in range(4, 7)), distance
    # The sheet's tiles, row by row in a 3-column grid, are the same frames in the same order.
    sheet = np.asarray(Image.open(result.out_dir / "morph_sheet.png").convert("RGB"), dtype=np.float64)
    for index in range(5):
        row, column = divmod(index, 3)
        tile = sheet[row * (48 + 14):row * (48 + 14) + 48, column * 48:(column + 1) * 48]
        errors = [np.abs(tile - frame).mean() for frame in frames[:5]]
        assert int(np.argmin(errors)) == index and errors[index] < 3, (index, errors)


def test_the_frames_are_seen_on_run_a_s_background_from_its_anchor(tmp_path, runs):
    """Run A's background and anchor (azimuth 270: the camera on -z) frame every render."""
    mesh = load_mesh(runs["a"] / "mesh.ply", frame=None)
    red, green = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    painted = np.where(mesh.vertices[:, 2:] < 0, red, green)  # the side the camera sees is red
    settings = json.loads((runs["a"] / "config.json").read_text())
    settings["views"].update(background=[0.0, 0.0, 1.0], anchor=[270.0, 10.0])
    folders = []
    for name in ("a", "b"):
        folder = tmp_path / name
        folder.mkdir()
        save_mesh(mesh, folder / "mesh.ply", colors=painted)
        (folder / "config.json").write_text(json.dumps(settings))
        folders.append(folder)
    result = morph_runs(*folders, tmp_path / "morph", steps=1, frame_size=48)
    first = _gif_frames(result.out_dir / "morph.gif")[0]
    np.testing.assert_allclose(first[0, 0], [0, 0, 255], atol=2)  # a corner shows the background
    surface = np.abs(first - [0, 0, 255]).sum(-1) > 60
    assert surface.mean() > 0.2
    reds, greens = first[surface][:, 0], first[surface][:, 1]
    assert (reds > greens + 30).mean() > 0.95, "the render does not face the anchor's side"
    assert json.loads((result.out_dir / "morph.json").read_text())["anchor"] == [270.0, 10.0]


def test_the_result_and_the_record_name_exactly_the_files_written(tmp_path, runs):
    result = morph_runs(runs["a"], runs["b"], tmp_path / "morph", steps=3, frame_size=32)
    on_disk = sorted(p.name for p in result.out_dir.iterdir())
    assert sorted(p.name for p in result.files) == on_disk and len(set(result.files)) == len(result.files)
    record = json.loads((result.out_dir / "morph.json").read_text())
    assert record["frames"] == [p.name for p in result.frames] == [f"morph_00{k}.ply" for k in range(4)]
    assert all(p.is_file() for p in result.frames)


def test_a_morph_that_fails_while_writing_leaves_nothing_and_says_why(tmp_path, runs, monkeypatch):
    from text2mesh.pipeline import morph

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(morph, "save_png", full_disk)  # the sheet, after the frames and the GIF
    with pytest.raises(OSError, match="No space left"):
        morph_runs(runs["a"], runs["b"], tmp_path / "morph", steps=2, frame_size=32)
    assert not (tmp_path / "morph").exists()


def test_runs_whose_frames_differ_by_rounding_only_are_the_same_mesh(tmp_path, runs):
    """The check of the two runs' frames is relative to the mesh's size: a 1000-unit mesh whose recorded
    centres differ by 5e-4 (float rounding at that size) is one mesh."""
    folders = []
    for name, shift in (("a", 0.0), ("b", 5e-4)):
        folder = tmp_path / name
        folder.mkdir()
        (folder / "mesh.ply").write_bytes((runs[name] / "mesh.ply").read_bytes())
        settings = json.loads((runs[name] / "config.json").read_text())
        mesh = settings["resolved"]["mesh"]
        mesh.update(scale=1000.0, center=[c * 1000 + shift for c in mesh["center"]])
        (folder / "config.json").write_text(json.dumps(settings))
        folders.append(folder)
    assert len(morph_runs(*folders, tmp_path / "morph", steps=1, frame_size=32).frames) == 2
