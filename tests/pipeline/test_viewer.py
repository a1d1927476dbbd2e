"""The viewer without a display: finding what to show, offscreen screenshots, clear errors."""

import dataclasses
import json

import numpy as np
import pytest

from tests.pipeline.viewer_fixtures import (
    foreground,
    gray_fraction,
    gray_pixels,
    load_rgb,
    make_material_folder,
    make_output_folder,
    make_textured_folder,
    red_columns,
    red_fraction,
)
from text2mesh.errors import ConfigError, MeshError, Text2MeshError
from text2mesh.pipeline import viewer


@pytest.fixture(scope="module")
def output_folder(tmp_path_factory):
    return make_output_folder(tmp_path_factory.mktemp("viewer"))


@pytest.fixture
def no_display(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)


def test_resolve_output_folder_finds_mesh_and_original(output_folder):
    target = viewer.resolve_target(output_folder)
    assert target.mesh_path == output_folder / "mesh.ply"
    assert target.original_path == output_folder.parent / "input.obj"


def test_resolve_relative_original_and_plain_mesh_file(tmp_path, output_folder):
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "mesh.ply").write_bytes((output_folder / "mesh.ply").read_bytes())
    (folder / "base.obj").write_bytes((output_folder.parent / "input.obj").read_bytes())
    (folder / "config.json").write_text(json.dumps({"mesh": "base.obj"}))
    assert viewer.resolve_target(folder).original_path == folder / "base.obj"
    (folder / "config.json").write_text(json.dumps({"mesh": "gone.obj"}))
    assert viewer.resolve_target(folder).original_path is None  # a moved input is not an error
    assert viewer.resolve_target(folder / "mesh.ply") == viewer.ViewTarget(folder / "mesh.ply", None)


def test_resolve_errors(tmp_path):
    with pytest.raises(MeshError, match="does not exist"):
        viewer.resolve_target(tmp_path / "nothing")
    with pytest.raises(MeshError, match="mesh.ply"):
        viewer.resolve_target(tmp_path)
    (tmp_path / "mesh.ply").write_text("ply\n")
    (tmp_path / "config.json").write_text("{not json")
    with pytest.raises(ConfigError, match="config.json"):
        viewer.resolve_target(tmp_path)


def test_display_detection(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    assert viewer.display_available() is False
    monkeypatch.setenv("DISPLAY", ":917")  # no X server answers there
    assert viewer.display_available() is False


def test_bad_size_raises():
    with pytest.raises(ConfigError, match="--size"):
        viewer.ViewOptions(size=(0, 100))


def test_window_needs_a_display(no_display, output_folder):
    with pytest.raises(Text2MeshError, match="--screenshot"):
        viewer.show(viewer.resolve_target(output_folder), viewer.ViewOptions())


def test_offscreen_screenshot_shows_the_colours(no_display, tmp_path, output_folder):
    path = viewer.offscreen_screenshot(
        viewer.resolve_target(output_folder), viewer.ViewOptions(size=(160, 120)), tmp_path / "shot.png"
    )
    image = load_rgb(path)
    assert image.shape == (120, 160, 3)
    assert foreground(image).mean() > 0.05
    assert red_fraction(image) > 0.8 * foreground(image).mean()  # the rest: the shadowed rim


def test_offscreen_screenshot_gray_and_original(no_display, tmp_path, output_folder):
    target = viewer.resolve_target(output_folder)
    gray = load_rgb(viewer.offscreen_screenshot(target, viewer.ViewOptions(gray=True, size=(160, 120)), tmp_path / "g.png"))
    assert red_fraction(gray) == 0
    assert gray_fraction(gray) > 0.95
    both = load_rgb(
        viewer.offscreen_screenshot(target, viewer.ViewOptions(show_original=True, size=(200, 120)), tmp_path / "o.png")
    )
    red = red_columns(both)
    gray_columns = gray_pixels(both).any(axis=0)
    assert red.any() and gray_columns.any()
    assert np.flatnonzero(gray_columns).min() > np.flatnonzero(red).max()  # the original stands to the right


def test_screenshot_path_is_checked_first(no_display, tmp_path, output_folder):
    with pytest.raises(ConfigError, match="--screenshot"):
        viewer.offscreen_screenshot(viewer.resolve_target(output_folder), viewer.ViewOptions(), tmp_path / "shot.jpg")
    assert not list(tmp_path.iterdir())


def test_file_without_triangles_raises(no_display, tmp_path):
    cloud = tmp_path / "points.ply"
    cloud.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                     "property float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n")
    with pytest.raises(MeshError, match="no faces"):
        viewer.offscreen_screenshot(viewer.resolve_target(cloud), viewer.ViewOptions(), tmp_path / "shot.png")


def test_a_run_folder_opens_at_its_anchor(no_display, tmp_path, output_folder):
    folder = tmp_path / "anchored"
    folder.mkdir()
    (folder / "mesh.ply").write_bytes((output_folder / "mesh.ply").read_bytes())
    (folder / "config.json").write_text(json.dumps({"views": {"anchor": [200.0, -35.0]}}))
    target = viewer.resolve_target(folder)
    assert target.anchor == (200.0, -35.0)
    options = viewer.ViewOptions(size=(96, 96))
    at_anchor = load_rgb(viewer.offscreen_screenshot(target, options, tmp_path / "a.png"))
    explicit = load_rgb(viewer.offscreen_screenshot(target, options, tmp_path / "b.png", azimuth=200.0, elevation=-35.0))
    front = load_rgb(viewer.offscreen_screenshot(target, options, tmp_path / "c.png", azimuth=90.0, elevation=20.0))
    assert np.array_equal(at_anchor, explicit) and not np.array_equal(at_anchor, front)
    border = np.concatenate([at_anchor[0], at_anchor[-1], at_anchor[:, 0], at_anchor[:, -1]])
    assert (border > 0.98).all()  # framed with a margin


def test_offscreen_textured_screenshot_matches_the_vertex_colours(no_display, tmp_path):
    folder = make_textured_folder(tmp_path)
    target = viewer.resolve_target(folder)
    assert target.textured_path == folder / "mesh_textured.obj"
    options = viewer.ViewOptions(size=(160, 160))
    plain = load_rgb(viewer.offscreen_screenshot(target, options, tmp_path / "plain.png"))
    textured = load_rgb(viewer.offscreen_screenshot(target, dataclasses.replace(options, textured=True),
                                                    tmp_path / "textured.png"))
    both = foreground(plain) & foreground(textured)
    assert both.sum() > 0.3 * both.size
    assert np.abs(plain - textured)[both].mean() < 0.01
    # The colours vary over the sphere, so a wrong UV orientation could not pass.
    assert plain[both].std(axis=0).max() > 0.1


def test_textured_screenshot_without_a_bake_is_one_error(no_display, tmp_path, output_folder):
    with pytest.raises(ConfigError, match="bake the run"):
        viewer.offscreen_screenshot(viewer.resolve_target(output_folder), viewer.ViewOptions(textured=True),
                                    tmp_path / "shot.png")


def _pole_extent(image):
    """(height, width) in pixels of the foreground of a screenshot."""
    rows, cols = np.nonzero(foreground(image))
    return rows.max() - rows.min() + 1, cols.max() - cols.min() + 1


def test_a_z_up_stl_is_shown_upright_and_up_overrides_it(no_display, tmp_path):
    import trimesh

    from text2mesh.io import procedural

    vertices, faces = procedural.icosphere(3)
    stl = tmp_path / "post.stl"  # a post standing along z, as a Z-up tool writes it
    trimesh.Trimesh(vertices * [0.15, 0.15, 1.0], faces, process=False).export(stl)
    options = viewer.ViewOptions(size=(160, 160))
    upright = viewer.resolve_target(stl)
    assert upright.up == "+z"
    height, width = _pole_extent(load_rgb(viewer.offscreen_screenshot(upright, options, tmp_path / "a.png",
                                                                      azimuth=90.0, elevation=0.0)))
    assert height > 3 * width
    lying = viewer.resolve_target(stl, up="y")  # as the file's raw coordinates: the post lies down
    assert lying.up == "+y"
    height, width = _pole_extent(load_rgb(viewer.offscreen_screenshot(lying, options, tmp_path / "b.png",
                                                                      azimuth=0.0, elevation=0.0)))
    assert width > 3 * height


def test_a_run_folder_is_shown_with_its_recorded_up(tmp_path, output_folder):
    import shutil

    folder = tmp_path / "run"
    shutil.copytree(output_folder, folder)
    settings = json.loads((folder / "config.json").read_text())
    assert viewer.resolve_target(folder).up == settings.get("up", "+y")
    settings["up"] = "-x"
    (folder / "config.json").write_text(json.dumps(settings))
    assert viewer.resolve_target(folder).up == "-x"
    assert viewer.resolve_target(folder, up="z").up == "+z"


def _blue_fraction(image: np.ndarray) -> float:
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    return float(np.mean((b > 0.1) & (b > 3 * r) & (b > 3 * g)))


def test_a_running_run_is_shown_by_its_live_preview_and_a_finished_one_by_its_mesh(no_display, tmp_path,
                                                                                  output_folder):
    import shutil

    from tests.common import procedural
    from text2mesh.io import mesh_from_arrays, save_mesh
    from text2mesh.pipeline.run.folders import RunFolder
    from text2mesh.pipeline.run.watch import set_preview_state

    folder = tmp_path / "run"
    shutil.copytree(output_folder, folder)  # mesh.ply red: the run's last checkpointed mesh
    sphere = mesh_from_arrays(*procedural.icosphere(3))
    save_mesh(sphere, folder / "preview.ply", np.tile(np.float32((0.1, 0.1, 0.9)), (len(sphere.vertices), 1)))
    set_preview_state(RunFolder(folder).preview, "running", iteration=30, iterations=90, similarity=0.3)
    shot = tmp_path / "running.png"
    viewer.offscreen_screenshot(viewer.resolve_target(folder), viewer.ViewOptions(size=(160, 120)), shot)
    assert _blue_fraction(load_rgb(shot)) > 0.05 and red_fraction(load_rgb(shot)) == 0  # the preview, now
    set_preview_state(RunFolder(folder).preview, "finished", iteration=90, iterations=90, similarity=0.3)
    assert viewer.resolve_target(folder).mesh_path == folder / "mesh.ply"
    (folder / "mesh.ply").unlink()  # a run before its first checkpoint: only the preview exists
    set_preview_state(RunFolder(folder).preview, "stopped", iteration=30, iterations=90, similarity=0.3)
    assert viewer.resolve_target(folder).mesh_path == folder / "preview.ply"


def test_follow_of_a_mesh_file_is_one_line(tmp_path, capsys):
    import cli
    from tests.common import procedural
    from text2mesh.io import mesh_from_arrays, save_mesh

    mesh = tmp_path / "sphere.obj"
    save_mesh(mesh_from_arrays(*procedural.icosphere(1)), mesh)
    assert cli.main(["view", str(mesh), "--follow"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--follow" in err[0] and "run folder" in err[0]


def test_live_without_a_display_is_one_line_and_writes_nothing(no_display, tmp_path, capsys):
    import cli
    from tests.common import procedural
    from text2mesh.io import mesh_from_arrays, save_mesh

    mesh = tmp_path / "sphere.obj"
    save_mesh(mesh_from_arrays(*procedural.icosphere(1)), mesh)
    before = sorted(tmp_path.rglob("*"))
    assert cli.main(["stylize", str(mesh), "a red sphere", "--encoder", "demo", "--live", "--out",
                     str(tmp_path / "run")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--live" in err[0] and "--web" in err[0]
    assert sorted(tmp_path.rglob("*")) == before


def test_a_pbr_result_is_screenshot_with_its_material_as_the_renderer_shades_it(no_display, tmp_path):
    import math

    import torch

    from text2mesh.io import load_mesh
    from text2mesh.io.files import load_vertex_material
    from text2mesh.pipeline.render.cameras import fit_in_view, look_at_cameras
    from text2mesh.pipeline.render.shading import Material, render

    folder = make_material_folder(tmp_path)
    shot = load_rgb(viewer.offscreen_screenshot(viewer.resolve_target(folder), viewer.ViewOptions(size=(128, 128)),
                                                tmp_path / "pbr.png", azimuth=30.0, elevation=20.0))
    mesh = load_mesh(folder / "mesh.ply", frame=None)
    roughness, metallic = load_vertex_material(folder / "mesh.ply", mesh)
    with torch.no_grad():
        camera = look_at_cameras([math.radians(30.0)], [math.radians(20.0)])
        arrays = (fit_in_view(torch.as_tensor(mesh.vertices)), torch.as_tensor(mesh.faces), camera, 128,
                  torch.as_tensor(mesh.colors))
        shaded = render(*arrays, material=Material(torch.from_numpy(roughness), torch.from_numpy(metallic)))
        diffuse = render(*arrays)
    inside = shaded.mask[0].numpy()
    error = np.abs(shot[inside] - shaded.image[0].numpy()[inside]).mean()
    assert error < 0.01, error  # ray casting against the rasterizer: only edge pixels and the PNG's 8 bits differ
    assert np.abs(shot[inside] - diffuse.image[0].numpy()[inside]).mean() > 5 * error + 0.02
    gray = load_rgb(viewer.offscreen_screenshot(viewer.resolve_target(folder), viewer.ViewOptions(size=(128, 128), gray=True),
                                                tmp_path / "gray.png", azimuth=30.0, elevation=20.0))
    assert gray_fraction(gray) > 0.9  # gray geometry keeps the reference's light: no gold, no highlight
    with_original = load_rgb(viewer.offscreen_screenshot(viewer.resolve_target(folder),
                                                         viewer.ViewOptions(size=(200, 120), show_original=True),
                                                         tmp_path / "beside.png"))
    assert foreground(with_original).mean() > 0.1
