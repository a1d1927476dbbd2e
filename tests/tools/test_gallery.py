"""The gallery: the committed pictures, gallery.json and docs/gallery.md, and the script that makes them."""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image, ImageSequence

import cli
from text2mesh.io import load_mesh
from text2mesh.io.regions import part_face_counts
from tools import gallery
from tools.docs.examples import block_texts

ROOT = Path(__file__).resolve().parents[2]
IMAGES = ROOT / "docs" / "images" / "gallery"
PAGE = ROOT / "docs" / "gallery.md"
LINKED = {"vase_render.png", "vase_textured.png", "vase_turntable.gif", "regions.png", "pbr.png"}
"""The names the README and docs/ link to: they must stay."""
MAX_PNG, MAX_GIF, MAX_FOLDER = 150 * 1024, 400 * 1024, 1536 * 1024


def _manifest() -> list[dict]:
    return json.loads((IMAGES / gallery.MANIFEST).read_text())


def _console_blocks(text: str) -> list[str]:
    return [block.rstrip("\n") for block in block_texts(text, "console")]


def test_the_manifest_lists_exactly_the_pictures_in_the_folder():
    listed = [entry["image"] for entry in _manifest()]
    assert len(listed) == len(set(listed))
    assert set(listed) == {path.name for path in IMAGES.iterdir()} - {gallery.MANIFEST}
    assert LINKED <= set(listed)
    assert set(listed) == {picture.image for picture in gallery.PICTURES}


def test_every_picture_is_a_small_valid_png_or_gif():
    total = 0
    for entry in _manifest():
        path = IMAGES / entry["image"]
        total += path.stat().st_size
        with Image.open(path) as image:
            assert image.format == {".png": "PNG", ".gif": "GIF"}[path.suffix], path.name
            assert max(image.size) <= 256, path.name
            if image.format == "GIF":
                assert image.n_frames > 1 and image.info.get("loop") == 0, path.name
            image.verify()
        assert path.stat().st_size <= (MAX_GIF if path.suffix == ".gif" else MAX_PNG), path.name
    assert total <= MAX_FOLDER


def test_the_pictures_show_something_besides_the_background():
    """A run that made nothing (a blank or one-colour render) is caught before it is committed."""
    for entry in _manifest():
        with Image.open(IMAGES / entry["image"]) as image:
            colours = image.convert("RGB").getcolors(maxcolors=1 << 16)
        assert colours is None or len(colours) > 50, entry["image"]


def test_every_entry_says_the_demo_encoder_made_it_and_the_page_says_what_that_means():
    text = PAGE.read_text()
    assert "made by `make gallery`" in text and "built-in demo encoder" in text and "not CLIP" in text
    for entry in _manifest():
        assert set(entry) == {"image", "caption", "command", "encoder"}
        assert entry["encoder"] == "demo"
        assert "--encoder demo" in entry["command"]


def test_every_command_is_one_the_cli_parses_on_a_mesh_the_repository_has_or_the_script_writes():
    for entry in _manifest():
        words = shlex.split(entry["command"])
        assert words[:3] == ["python", "cli.py", "stylize"], entry["command"]
        args = cli.build_parser().parse_args(words[2:])
        assert args.command == "stylize" and args.encoder == "demo" and args.overwrite
        mesh = Path(args.mesh)
        if mesh.parts[:3] == ("outputs", "gallery", "meshes"):
            assert mesh.stem in gallery.MESHES, entry["command"]
        else:
            assert (ROOT / mesh).is_file() and mesh.parts[0] == "examples", entry["command"]


def test_the_page_shows_each_picture_its_caption_and_its_command_in_order():
    text = PAGE.read_text()
    assert text.startswith("# Gallery\n")
    sections = text.split("![")[1:]
    entries = _manifest()
    assert len(sections) == len(entries)
    for section, entry in zip(sections, entries):
        assert section.startswith(f"{entry['caption']}](images/gallery/{entry['image']})"), entry["image"]
        assert f"\n{entry['caption']}\n" in section
        assert _console_blocks(section) == [entry["command"]]


def test_the_committed_gallery_is_what_the_script_writes():
    """No hand edits: gallery.json and the page are the script's own for the default work folder."""
    entries = gallery.manifest(ROOT / "outputs" / "gallery")
    assert _manifest() == entries
    assert PAGE.read_text() == gallery.page(entries, "images/gallery", "outputs/gallery/meshes")


def test_commands_name_the_repository_relative_paths_or_absolute_ones_outside_it(tmp_path):
    vase, regions = gallery.RUNS[0], next(run for run in gallery.RUNS if run.name == "regions")
    inside = gallery.command(regions, ROOT / "outputs" / "gallery")
    assert inside[2] == "outputs/gallery/meshes/vase_parts.obj"
    assert inside[-3:] == ["--out", "outputs/gallery/regions", "--overwrite"]
    outside = gallery.command(vase, tmp_path / "work", iterations=7, draft=True)
    assert outside[2] == "examples/vase.obj" and outside[3] == vase.prompt
    assert outside[-3:] == ["--out", str((tmp_path / "work" / "vase").resolve()), "--overwrite"]
    assert outside[outside.index("--iterations") + 1] == "7"
    assert " ".join(gallery.DRAFT_OPTIONS) in " ".join(outside)
    assert "--preview-size" not in gallery.command(vase, tmp_path)


@pytest.mark.parametrize("word, shown", [
    ("a red vase", '"a red vase"'), ("--region", "--region"), ("it's red", '"it\'s red"'),
    ('a "red" vase', "'a \"red\" vase'"), ("$HOME", "'$HOME'"), ("", '""'),
])
def test_a_commands_words_are_quoted_as_the_readme_does_and_a_shell_reads_them_back(word, shown):
    assert gallery._quoted(word) == shown
    assert shlex.split(gallery._quoted(word)) == [word]


def test_the_procedural_meshes_load_and_the_regions_mesh_has_the_groups_its_run_names(tmp_path):
    gallery.write_meshes(tmp_path)
    for name in gallery.MESHES:
        assert len(load_mesh(tmp_path / "meshes" / f"{name}.obj").faces) > 1000, name
    counts = part_face_counts(load_mesh(tmp_path / "meshes" / "vase_parts.obj"))
    assert set(counts) == {"group:neck", "group:body"} and min(counts.values()) > 500
    regions = next(run for run in gallery.RUNS if run.name == "regions")
    named = [regions.options[i + 1] for i, word in enumerate(regions.options) if word == "--region"]
    assert named == ["neck", "body"]


def test_pictures_are_downsized_and_a_turntable_keeps_its_frames_and_loop(tmp_path):
    Image.new("RGB", (512, 512), (200, 30, 30)).save(tmp_path / "render.png")
    frames = [Image.new("RGB", (256, 256), (10 * i, 80, 200)) for i in range(5)]
    frames[0].save(tmp_path / "turntable.gif", save_all=True, append_images=frames[1:], loop=0, duration=80)
    gallery.save_picture(tmp_path / "render.png", tmp_path / "small.png", 256)
    gallery.save_picture(tmp_path / "turntable.gif", tmp_path / "small.gif", 160)
    with Image.open(tmp_path / "small.png") as image:
        assert image.size == (256, 256) and image.format == "PNG"
    with Image.open(tmp_path / "small.gif") as image:
        assert image.size == (160, 160) and image.info["loop"] == 0 and image.info["duration"] == 80
        assert len([frame.copy() for frame in ImageSequence.Iterator(image)]) == 5


def test_an_earlier_gallerys_pictures_that_this_one_lacks_are_removed_and_nothing_else(tmp_path):
    for name in ("old.png", "kept.png", "notes.txt"):
        (tmp_path / name).write_bytes(b"x")
    (tmp_path / gallery.MANIFEST).write_text(json.dumps([{"image": "old.png"}, {"image": "kept.png"},
                                                         {"image": "../outside.png"}]))
    (tmp_path.parent / "outside.png").write_bytes(b"x")
    gallery._remove_stale(tmp_path, {"kept.png"})
    assert sorted(path.name for path in tmp_path.iterdir()) == ["gallery.json", "kept.png", "notes.txt"]
    assert (tmp_path.parent / "outside.png").exists()


@pytest.mark.parametrize("argv, message", [
    (["--iterations", "0"], "error: argument --iterations: must be at least 1, not 0"),
    (["--jobs", "two"], "error: argument --jobs: not a whole number: 'two'"),
    (["--iteration", "3"], "error: unrecognized arguments: --iteration 3"),
])
def test_bad_options_are_one_error_line_and_exit_2(capsys, argv, message):
    with pytest.raises(SystemExit) as exit_:
        gallery.main(argv)
    assert exit_.value.code == 2
    assert capsys.readouterr().err.splitlines() == [f"{message} (see tools/gallery.py --help)"]


def test_an_images_folder_that_is_a_file_is_refused_in_one_line_before_any_run(tmp_path, capsys):
    (tmp_path / "images").write_text("not a folder")
    status = gallery.main(["--out-images", str(tmp_path / "images"), "--work", str(tmp_path / "work"),
                           "--page", str(tmp_path / "gallery.md")])
    assert status == 1
    assert capsys.readouterr().err.splitlines() == [f"error: {tmp_path / 'images'} is a file, not a folder"]
    assert not (tmp_path / "work").exists() and not (tmp_path / "gallery.md").exists()


@pytest.mark.slow
def test_a_failed_run_is_one_error_line_naming_it_and_its_log_and_no_picture_is_written(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(gallery, "RUNS", (gallery.Run("broken", "examples/missing.obj", "a red vase", (), 2),))
    monkeypatch.setattr(gallery, "PICTURES", (gallery.Picture("broken.png", "broken", "render.png", 64, "x"),))
    status = gallery.main(["--out-images", str(tmp_path / "images"), "--work", str(tmp_path / "work"),
                           "--page", str(tmp_path / "gallery.md")])
    assert status == 1
    error = capsys.readouterr().err.splitlines()
    assert len(error) == 1 and error[0].startswith("error: the run 'broken' failed: error: ")
    assert "missing.obj" in error[0] and error[0].endswith(f"(its log: {tmp_path / 'work' / 'broken.log'})")
    assert not (tmp_path / "images").exists() and not (tmp_path / "gallery.md").exists()


@pytest.mark.slow
def test_the_script_makes_every_picture_the_manifest_and_the_page_end_to_end(tmp_path):
    images, work, page = tmp_path / "docs" / "images" / "gallery", tmp_path / "work", tmp_path / "docs" / "gallery.md"
    images.mkdir(parents=True)
    (images / "stale.png").write_bytes(b"x")  # a picture an earlier gallery made and this one does not
    (images / gallery.MANIFEST).write_text(json.dumps([{"image": "stale.png"}]))
    done = subprocess.run([sys.executable, str(ROOT / "tools" / "gallery.py"), "--iterations", "2", "--draft",
                           "--out-images", str(images), "--work", str(work), "--page", str(page)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    entries = json.loads((images / gallery.MANIFEST).read_text())
    assert [entry["image"] for entry in entries] == [picture.image for picture in gallery.PICTURES]
    assert {path.name for path in images.iterdir()} == {entry["image"] for entry in entries} | {gallery.MANIFEST}
    for entry in entries:
        with Image.open(images / entry["image"]) as image:
            image.verify()
        words = shlex.split(entry["command"])
        args = cli.build_parser().parse_args(words[2:])
        assert args.iterations == 2 and Path(args.out).parent == work.resolve()
        assert json.loads((Path(args.out) / "config.json").read_text())["optimizer"]["iterations"] == 2
        assert "2 iterations" in entry["caption"] or "same run" in entry["caption"]
    text = page.read_text()
    assert f"The meshes under `{(work / 'meshes').resolve()}/` are procedural ones" in text
    assert _console_blocks(text) == [entry["command"] for entry in entries]
    assert all(f"](images/gallery/{entry['image']})" in text for entry in entries)
