"""Whole stylize runs in-process: outputs, determinism, interrupt + resume, bad input."""

import dataclasses
import json
import warnings
import os
import signal

import numpy as np
import pytest
import torch
from PIL import Image

from tests.common import make_tiny_encoder, procedural
from tests.pipeline.train.test_step import SIZE
from text2mesh.errors import ConfigError, EncoderError, Text2MeshError
from text2mesh.io import load_mesh, mesh_from_arrays, save_mesh
from text2mesh.pipeline.apply import apply_style
from text2mesh.pipeline.settings.stylize import (
    EncoderConfig,
    FieldConfig,
    OptimConfig,
    OutputConfig,
    StylizeConfig,
    ViewConfig,
    config_from_dict,
)
from text2mesh.pipeline.field.displacement import renormalize
from text2mesh.pipeline.run.folders import RunFolder
from text2mesh.pipeline.run.logs import read_log
from text2mesh.pipeline.stylize import stylize
from text2mesh.pipeline.train.prepare import DEFAULT_IMAGE_ANCHOR


@pytest.fixture(scope="module")
def encoder():
    # At the precision a run resolves (auto: bf16 on a CPU with bf16 instructions), so that a run uses
    # this very object: a copy at another precision would carry a test's patched encode_image along,
    # bound to this one's arithmetic.
    return make_tiny_encoder().at_precision("auto")


@pytest.fixture(scope="module")
def mesh_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("mesh") / "sphere.ply"
    vertices, faces = procedural.icosphere(2)
    save_mesh(mesh_from_arrays(vertices * 3 + 1, faces), path)  # off-centre, unnormalized frame
    return path

RUN_FILES = ("mesh.ply", "mesh.obj", "mesh.glb", "field.pt", "render.png", "turntable.gif", "log.jsonl", "loss.png",
             "config.json", "preview.ply", "preview.json")
"""What a run without --texture leaves in its folder."""


def run_config(mesh_file, out, iterations=3, seed=0, **changes) -> StylizeConfig:
    config = StylizeConfig(
        mesh=str(mesh_file), prompt="a red sphere", out=str(out),
        network=FieldConfig(width=32, n_frequencies=16),
        views=ViewConfig(anchor=(90.0, 10.0), n_views=2, render_size=SIZE),
        optimizer=OptimConfig(iterations=iterations, seed=seed, lr=5e-3),
        output=OutputConfig(preview_size=48, turntable_frames=3, turntable_size=32, progress=False, texture=0),
    )
    return dataclasses.replace(config, **changes)


def test_outputs_settings_and_reapply(tmp_path, mesh_file, encoder):
    out = tmp_path / "run"
    result = stylize(run_config(mesh_file, out), encoder=encoder)
    assert result.completed and result.iterations == 3 and result.anchor == (90.0, 10.0)
    assert sorted(p.name for p in out.iterdir()) == sorted(RUN_FILES)
    settings = json.loads((out / "config.json").read_text())
    assert settings["views"]["anchor"] == [90.0, 10.0] and settings["resolved"]["anchor_source"] == "given"
    assert settings["network"]["sigma"] == 5.0 and settings["augmentation"]["n_augs"] == 1
    assert settings["resolved"]["encoder"]["identity"] == encoder.identity
    assert config_from_dict(settings).optimizer == OptimConfig(iterations=3, seed=0, lr=5e-3)
    log = read_log(out / "log.jsonl")
    assert [r["iteration"] for r in log] == [1, 2, 3]
    assert all({"loss", "sim_full", "sim_local", "sim_displ", "lr", "seconds"} <= set(r) for r in log)
    for r in log:  # 1 full, 4 local and 4 displacement draws, one target
        assert r["loss"] == pytest.approx(-(r["sim_full"] + 4 * r["sim_local"] + 4 * r["sim_displ"]), abs=1e-5)
        assert r["draws"] == {"full": 1, "local": 4, "displ": 4} and len(r["views"]) == len(r["displ_views"]) == 2
        assert r["views"][0] == r["displ_views"][0] == [90.0, 10.0]  # view 0 is the anchor
    assert set(settings["final_score"]["targets"]) == {"text: a red sphere"}
    assert len(settings["final_score"]["views"]) == 8 and settings["final_score"]["views"][0] == [90.0, 10.0]
    assert result.final_score.targets == settings["final_score"]["targets"]

    # the mesh comes back in the input file's frame, with the field's colours, as the input moved
    # along its normals (the reference's export): not re-fitted to the input's bounding sphere
    original, stylized = load_mesh(mesh_file, frame=None), load_mesh(out / "mesh.ply", frame=None)
    assert stylized.faces.shape == original.faces.shape and stylized.colors is not None
    sphere = load_mesh(mesh_file, frame="sphere")
    assert np.abs(stylized.vertices - original.vertices).max() > 0
    assert settings["resolved"]["export_fit"] == {"center": [0.0, 0.0, 0.0], "scale": 1.0}
    saved = RunFolder(out).read_checkpoint()
    assert saved.iteration == 3 and saved.anchor == (90.0, 10.0) and "encoding.B" in saved.model
    # the style re-applied to the source, in whichever frame it is given, is the exported mesh
    for given in (load_mesh(mesh_file), sphere, load_mesh(mesh_file, frame=None)):
        styled = apply_style(out / "field.pt", given)
        np.testing.assert_allclose(styled.mesh.colors, stylized.colors[:, :3], atol=1 / 255 + 1e-6)
        rebuilt = styled.mesh.normalization.to_original(styled.mesh.vertices)
        np.testing.assert_allclose(rebuilt, stylized.vertices, atol=1e-4)
        # each vertex is the input's, moved by its displacement along its normal in the input's frame
        moved = sphere.vertices + styled.displacement[:, None] * sphere.normals
        np.testing.assert_allclose(sphere.normalization.to_original(moved), stylized.vertices, atol=1e-4)
        # and the re-normalized export is what the cameras saw
        np.testing.assert_allclose(renormalize(torch.as_tensor(moved)).numpy(),
                                   load_mesh(out / "mesh.ply", frame="sphere").vertices, atol=1e-4)
    with Image.open(out / "turntable.gif") as gif:
        assert gif.n_frames == 3
    with Image.open(out / "render.png") as png:
        assert png.size == (48, 48)
    assert not list(out.glob(".*"))  # no temporary files left behind


def test_same_seed_gives_byte_identical_meshes(tmp_path, mesh_file, encoder):
    first = stylize(run_config(mesh_file, tmp_path / "a"), encoder=encoder).out_dir
    second = stylize(run_config(mesh_file, tmp_path / "b"), encoder=encoder).out_dir
    other = stylize(run_config(mesh_file, tmp_path / "c", seed=1), encoder=encoder).out_dir
    for name in ("mesh.ply", "mesh.obj", "mesh.glb"):
        assert (first / name).read_bytes() == (second / name).read_bytes()
        assert (first / name).read_bytes() != (other / name).read_bytes()


def test_interrupt_then_resume_equals_uninterrupted(tmp_path, mesh_file, encoder, monkeypatch):
    iterations = 4
    reference = stylize(run_config(mesh_file, tmp_path / "whole", iterations), encoder=encoder).out_dir

    calls = {"n": 0}
    real = encoder.encode_image

    def encode_then_signal(images):
        calls["n"] += 1
        if calls["n"] == 2:  # a real SIGINT in the middle of iteration 2
            os.kill(os.getpid(), signal.SIGINT)
        return real(images)

    monkeypatch.setattr(encoder, "encode_image", encode_then_signal)
    stopped = stylize(run_config(mesh_file, tmp_path / "parts", iterations), encoder=encoder)
    monkeypatch.undo()
    assert not stopped.completed and stopped.iterations == 2
    parts = stopped.out_dir
    assert (parts / "mesh.ply").exists() and RunFolder(parts).read_checkpoint().iteration == 2
    assert not (parts / "render.png").exists()
    assert (parts / "mesh.ply").read_bytes() != (reference / "mesh.ply").read_bytes()

    resumed = stylize(StylizeConfig(resume=str(parts), output=OutputConfig(progress=False)), encoder=encoder)
    assert resumed.completed and resumed.iterations == iterations
    for name in ("mesh.ply", "mesh.obj", "mesh.glb"):
        assert (parts / name).read_bytes() == (reference / name).read_bytes()
    whole_log, parts_log = read_log(reference / "log.jsonl"), read_log(parts / "log.jsonl")
    assert [r["loss"] for r in whole_log] == [r["loss"] for r in parts_log]
    assert json.loads((parts / "config.json").read_text())["views"] == json.loads((reference / "config.json").read_text())["views"]


def test_image_and_text_targets(tmp_path, mesh_file, encoder):
    image = tmp_path / "target.png"
    Image.fromarray(np.full((40, 50, 3), (220, 30, 30), np.uint8)).save(image)
    result = stylize(run_config(mesh_file, tmp_path / "both", 1, image=str(image)), encoder=encoder)
    assert result.completed
    only_image = stylize(run_config(mesh_file, tmp_path / "img", 1, image=str(image), prompt=None), encoder=encoder)
    assert only_image.completed
    first = read_log(tmp_path / "both" / "log.jsonl")[0]
    # two targets: each term's reported similarity is the mean over them and its draws, the loss their sum
    assert first["loss"] == pytest.approx(-2 * (first["sim_full"] + 4 * first["sim_local"] + 4 * first["sim_displ"]),
                                          abs=1e-5)
    assert set(json.loads((tmp_path / "both" / "config.json").read_text())["final_score"]["targets"]) == {
        "text: a red sphere", f"image: {image}"}


def test_an_image_target_is_recorded_absolutely_and_a_changed_one_refuses_resume(tmp_path, mesh_file, encoder,
                                                                                   monkeypatch):
    work, elsewhere = tmp_path / "work", tmp_path / "elsewhere"
    work.mkdir(), elsewhere.mkdir()
    Image.fromarray(np.full((40, 50, 3), (220, 30, 30), np.uint8)).save(work / "target.png")
    monkeypatch.chdir(work)
    out = tmp_path / "run"
    assert stylize(run_config(mesh_file, out, 1, image="target.png"), encoder=encoder).completed
    record = json.loads((out / "config.json").read_text())
    image = str(work / "target.png")
    assert record["image"] == image and list(record["resolved"]["inputs"]) == [image]
    monkeypatch.chdir(elsewhere)  # a resume from another directory finds the image it recorded
    extended = stylize(StylizeConfig(resume=str(out), optimizer=OptimConfig(iterations=2),
                                     output=OutputConfig(progress=False)), encoder=encoder, given={"iterations"})
    assert extended.completed and extended.iterations == 2
    Image.fromarray(np.full((40, 50, 3), (30, 30, 220), np.uint8)).save(work / "target.png")
    with pytest.raises(ConfigError, match=rf"--resume {out}: --image \({image}\) changed since the run read it"):
        stylize(StylizeConfig(resume=str(out), optimizer=OptimConfig(iterations=3),
                              output=OutputConfig(progress=False)), encoder=encoder, given={"iterations"})
    assert json.loads((out / "config.json").read_text())["optimizer"]["iterations"] == 2


@pytest.mark.parametrize("change, error, match", [
    ({"prompt": "   "}, ConfigError, "PROMPT is empty"),
    ({"geometry_prompt": ""}, ConfigError, "--geometry-prompt is empty"),
    ({"preset": "teapot"}, ConfigError, "--preset 'teapot' is not a preset"),
    ({"prompt": None}, ConfigError, "no target"),
    ({"image": "/nonexistent/target.png"}, EncoderError, "target.png"),
    ({"mesh": "/nonexistent/mesh.obj"}, Text2MeshError, "mesh.obj"),
    ({"target_meshes": ("/nonexistent/target.ply",)}, Text2MeshError, "target.ply"),
    ({"network": FieldConfig(color_only=True, geometry_only=True)}, ConfigError, "--color-only"),
    ({"views": ViewConfig(anchor=(0.0, 120.0))}, ConfigError, "--anchor"),
    ({"device": "tpu"}, ConfigError, "--device"),
])
def test_bad_input_writes_nothing(tmp_path, mesh_file, encoder, change, error, match):
    out = tmp_path / "new" / "run"
    with pytest.raises(error, match=match):
        stylize(run_config(mesh_file, out, 1, **change), encoder=encoder)
    assert not (tmp_path / "new").exists()


def test_unwritable_output_directory(tmp_path, mesh_file, encoder):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(ConfigError, match="file is a file, not a directory"):  # a file where a folder must go
        stylize(run_config(mesh_file, blocker / "run", 1), encoder=encoder)
    with pytest.raises(ConfigError, match="/proc/run is not writable"):
        stylize(run_config(mesh_file, "/proc/run", 1), encoder=encoder)
    with pytest.raises(ConfigError, match="is a file"):
        stylize(run_config(mesh_file, blocker, 1), encoder=encoder)
    assert blocker.read_text() == "not a directory"


def test_resume_errors(tmp_path, mesh_file, encoder):
    with pytest.raises(ConfigError, match="no such checkpoint"):
        stylize(StylizeConfig(resume=str(tmp_path)), encoder=encoder)
    (tmp_path / "field.pt").write_bytes(b"garbage")
    with pytest.raises(ConfigError, match="not a readable checkpoint"):
        stylize(StylizeConfig(resume=str(tmp_path)), encoder=encoder)
    done = stylize(run_config(mesh_file, tmp_path / "done", 1), encoder=encoder).out_dir
    with pytest.raises(ConfigError, match="drop the PROMPT"):
        stylize(StylizeConfig(resume=str(done), prompt="a blue sphere"), encoder=encoder)
    with pytest.raises(ConfigError, match="other encoder weights"):  # (a run with iterations left to do)
        stylize(StylizeConfig(resume=str(done), optimizer=OptimConfig(iterations=2)), encoder=make_tiny_encoder(seed=1))
    with pytest.raises(ConfigError, match=r"--lr 0.01 would change its 0.005; drop --lr"):
        stylize(StylizeConfig(resume=str(done), optimizer=OptimConfig(lr=0.01)), encoder=encoder)
    with pytest.raises(ConfigError, match=r"--views 3 would change its 2"):
        stylize(StylizeConfig(resume=str(done), views=ViewConfig(n_views=3)), encoder=encoder)
    with pytest.raises(ConfigError, match="fewer than the 1 iterations"):
        stylize(StylizeConfig(resume=str(done), optimizer=OptimConfig(iterations=0)), encoder=encoder)


def test_explicit_flags_count_on_resume_even_at_their_default(tmp_path, mesh_file, encoder):
    done = stylize(run_config(mesh_file, tmp_path / "done", 1), encoder=encoder).out_dir  # saved lr 5e-3
    resume = StylizeConfig(resume=str(done), output=OutputConfig(progress=False))  # lr left at 5e-4
    with pytest.raises(ConfigError, match=r"--lr 0.0005 would change its 0.005"):
        stylize(resume, encoder=encoder, given={"lr"})
    before = {p.name: p.stat().st_mtime_ns for p in done.iterdir()}
    again = stylize(resume, encoder=encoder, given=set())  # not given: the saved lr, and nothing left to do
    assert again.iterations == 1 and again.already_complete and again.files == []
    assert {p.name: p.stat().st_mtime_ns for p in done.iterdir()} == before  # nothing re-rendered


def test_an_earlier_run_is_kept_unless_overwrite(tmp_path, mesh_file, encoder):
    out = tmp_path / "run"
    first = run_config(mesh_file, out, 1)
    stylize(dataclasses.replace(first, output=dataclasses.replace(first.output, texture=16)), encoder=encoder)
    assert (out / "texture.png").is_file()
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(ConfigError, match=r"already holds a stylize run .* --resume .* --overwrite"):
        stylize(run_config(mesh_file, out, 1, seed=1), encoder=encoder)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    with pytest.raises(EncoderError):  # a failed start keeps the earlier run too
        stylize(run_config(mesh_file, out, 1, overwrite=True, clip=EncoderConfig(encoder="NoSuchNet")))
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    no_turntable = dataclasses.replace(run_config(mesh_file, out, 1, seed=1, overwrite=True),
                                       output=OutputConfig(turntable_frames=0, texture=0, progress=False))
    stylize(no_turntable, encoder=encoder)
    assert not (out / "turntable.gif").exists()  # no stale file of the earlier run
    assert not (out / "texture.png").exists() and not (out / "mesh_textured.glb").exists()  # nor of its textures
    assert (out / "mesh.ply").read_bytes() != before["mesh.ply"]


@pytest.mark.slow
def test_resume_with_more_iterations_extends_the_run(tmp_path, mesh_file, encoder):
    # the progressive ramp depends on the planned length; without it an extension equals a longer run
    steady = FieldConfig(width=32, n_frequencies=16, progressive=False)
    reference = stylize(run_config(mesh_file, tmp_path / "whole", 5, network=steady), encoder=encoder).out_dir
    short = stylize(run_config(mesh_file, tmp_path / "short", 3, network=steady), encoder=encoder).out_dir
    extended = stylize(StylizeConfig(resume=str(short), optimizer=OptimConfig(iterations=5),
                                     output=OutputConfig(progress=False)), encoder=encoder)
    assert extended.completed and extended.iterations == 5
    for name in ("mesh.ply", "mesh.obj", "mesh.glb"):
        assert (short / name).read_bytes() == (reference / name).read_bytes()
    assert json.loads((short / "config.json").read_text())["optimizer"]["iterations"] == 5
    assert [r["loss"] for r in read_log(short / "log.jsonl")] == [r["loss"] for r in read_log(reference / "log.jsonl")]


def test_final_score_equals_an_independent_scoring_of_the_exported_mesh(tmp_path, mesh_file, encoder):
    from text2mesh.pipeline.render.cameras import look_at_cameras
    from text2mesh.pipeline.render.shading import render

    out = tmp_path / "scored"
    result = stylize(run_config(mesh_file, out, 2), encoder=encoder)
    exported = load_mesh(out / "mesh.ply", frame="sphere")  # back into the stylize frame
    azimuth = np.radians(90.0 + 45.0 * np.arange(8))
    cameras = look_at_cameras(torch.tensor(azimuth, dtype=torch.float32), np.radians(10.0))
    with torch.no_grad():
        images = render(torch.as_tensor(exported.vertices), torch.as_tensor(exported.faces), cameras, SIZE,
                        torch.as_tensor(exported.colors[:, :3])).image.permute(0, 3, 1, 2)
        embedding = encoder.encode_image(images).mean(0)
        target = encoder.encode_text(["a red sphere"])[0]
    expected = torch.nn.functional.cosine_similarity(embedding, target, dim=0).item()
    # the exported colours are 8-bit: the score agrees to about that precision
    assert result.final_score.targets["text: a red sphere"] == pytest.approx(expected, abs=2e-3)


def test_background_reaches_the_outputs(tmp_path, mesh_file, encoder):
    out = tmp_path / "black"
    stylize(run_config(mesh_file, out, 1, views=ViewConfig(anchor=(90.0, 10.0), n_views=2, render_size=SIZE,
                                                           background=(0.0, 0.0, 0.0))), encoder=encoder)
    with Image.open(out / "render.png") as png:
        assert png.convert("RGB").getpixel((0, 0)) == (0, 0, 0)
    assert json.loads((out / "config.json").read_text())["views"]["background"] == [0.0, 0.0, 0.0]


def test_geometry_prompt_steers_the_crop_terms_only(tmp_path, mesh_file, encoder):
    same = stylize(run_config(mesh_file, tmp_path / "same", 1, geometry_prompt="a red sphere"), encoder=encoder)
    plain = stylize(run_config(mesh_file, tmp_path / "plain", 1), encoder=encoder)
    other = stylize(run_config(mesh_file, tmp_path / "other", 1, geometry_prompt="a bumpy blue cube"), encoder=encoder)
    logs = [read_log(run.out_dir / "log.jsonl")[0] for run in (same, plain, other)]
    assert logs[0]["loss"] == logs[1]["loss"]  # the prompt itself as geometry prompt changes nothing
    assert logs[2]["sim_full"] == logs[1]["sim_full"]  # same first renders, same full target
    assert logs[2]["sim_local"] != logs[1]["sim_local"] and logs[2]["sim_displ"] != logs[1]["sim_displ"]


def test_a_preset_run_records_its_settings_and_anchor_source(tmp_path, mesh_file, encoder):
    config = run_config(mesh_file, tmp_path / "vase", 1, views=ViewConfig(n_views=2, render_size=SIZE), preset="vase",
                        prompt=None)
    result = stylize(config, encoder=encoder)
    settings = json.loads((tmp_path / "vase" / "config.json").read_text())
    assert settings["preset"] == "vase" and settings["prompt"] == "an image of a vase made of wicker"
    assert settings["resolved"]["anchor_source"] == "preset vase" and settings["optimizer"]["seed"] == 131
    assert result.anchor == pytest.approx((112.5, 36.0), abs=0.01)  # 1.96349 and 0.6283 radians
    assert settings["optimizer"]["iterations"] == 1  # given, so not the preset's 1500


@pytest.mark.parametrize("stretch", [(8.0, 1.0, 1.0), (1.0, 8.0, 1.0), (1.0, 1.0, 0.05)])
def test_previews_frame_the_whole_mesh_with_a_margin(tmp_path, encoder, stretch):
    # a long rod, a tall pillar, a flat slab, and a lopsided one (a bulge on one end)
    vertices, faces = procedural.uv_sphere(12, 24)
    vertices = vertices * np.array(stretch) + np.where(vertices[:, :1] > 0.3, 0.4, 0.0) * np.array(stretch)
    path = tmp_path / "odd.ply"
    save_mesh(mesh_from_arrays(vertices, faces), path)
    out = tmp_path / "run"
    stylize(run_config(path, out, 1, views=ViewConfig(anchor=(30.0, 20.0), n_views=2, render_size=SIZE),
                       output=OutputConfig(preview_size=96, turntable_frames=6, turntable_size=64, progress=False)),
            encoder=encoder)

    def border(image: np.ndarray) -> np.ndarray:
        return np.concatenate([image[0], image[-1], image[:, 0], image[:, -1]])

    with Image.open(out / "render.png") as png:
        preview = np.asarray(png.convert("RGB"), dtype=np.float64) / 255
    assert (border(preview) > 0.98).all()  # only background on the border
    assert (preview < 0.98).any(axis=-1).mean() > 0.02  # and the mesh is there
    with Image.open(out / "turntable.gif") as gif:
        for index in range(gif.n_frames):
            gif.seek(index)
            assert (border(np.asarray(gif.convert("RGB"), dtype=np.float64) / 255) > 0.97).all(), index


def test_an_extended_run_continues_the_ramp_it_started(tmp_path, mesh_file, encoder):
    short = stylize(run_config(mesh_file, tmp_path / "short", 2), encoder=encoder).out_dir
    stylize(StylizeConfig(resume=str(short), optimizer=OptimConfig(iterations=4), output=OutputConfig(progress=False)),
            encoder=encoder)
    assert int(RunFolder(short).read_checkpoint().model["ramp_iterations"]) == 2 and RunFolder(short).read_checkpoint().iteration == 4


def test_nothing_is_created_before_mesh_targets_and_encoder_are_accepted(tmp_path, mesh_file, encoder, monkeypatch):
    import text2mesh.pipeline.stylize as stylize_module

    out = tmp_path / "new" / "run"
    real_prepare = stylize_module.prepare_scene

    def prepare(config, device, given_encoder=None, *, recorded_regions=None):
        assert not (tmp_path / "new").exists()  # the slow, fallible preparation runs first
        return real_prepare(config, device, given_encoder, recorded_regions=recorded_regions)

    monkeypatch.setattr(stylize_module, "prepare_scene", prepare)
    assert stylize(run_config(mesh_file, out, 1), encoder=encoder).completed and (out / "mesh.ply").exists()


def test_subdivision_before_training_and_its_limits(tmp_path, mesh_file, encoder):
    base = load_mesh(mesh_file)
    out = tmp_path / "sub"
    stylize(run_config(mesh_file, out, 1, subdivide=1), encoder=encoder)
    stylized = load_mesh(out / "mesh.ply", frame=None)
    # midpoint: a vertex per edge, four faces per face; the outputs are the subdivided mesh
    edges = len(base.faces) * 3 // 2  # a closed triangle mesh
    assert len(stylized.vertices) == len(base.vertices) + edges and len(stylized.faces) == 4 * len(base.faces)
    settings = json.loads((out / "config.json").read_text())
    assert settings["subdivide"] == 1 and settings["resolved"]["mesh"]["faces"] == 4 * len(base.faces)
    split = stylize(run_config(mesh_file, tmp_path / "split", 1, max_edge_length=0.2), encoder=encoder).out_dir
    longest = load_mesh(split / "mesh.ply")
    assert len(longest.faces) > len(base.faces)
    with pytest.raises(ConfigError, match=r"--subdivide 3 would make 20480 faces of 320, more than --max-faces 5000"):
        stylize(run_config(mesh_file, tmp_path / "new" / "a", 1, subdivide=3, max_faces=5000), encoder=encoder)
    with pytest.raises(Text2MeshError, match="raise --max-faces"):
        stylize(run_config(mesh_file, tmp_path / "new" / "b", 1, max_edge_length=0.01, max_faces=5000), encoder=encoder)
    assert not (tmp_path / "new").exists()


def test_zero_iterations_are_refused(tmp_path, mesh_file, encoder):
    with pytest.raises(ConfigError, match="--iterations must be a positive integer, got 0"):
        stylize(run_config(mesh_file, tmp_path / "zero", 0), encoder=encoder)
    assert not (tmp_path / "zero").exists()


def test_a_diverging_run_says_so_and_leaves_nothing_behind(tmp_path, mesh_file, encoder, monkeypatch):
    # the field's tanh outputs absorb even absurd learning rates, so the blow-up is made directly:
    # the second optimiser step leaves a non-finite weight, as an overflow would
    real_step, steps = torch.optim.Adam.step, []

    def overflowing_step(self, closure=None):
        real_step(self, closure)
        steps.append(1)
        if len(steps) == 2:
            with torch.no_grad():
                self.param_groups[0]["params"][0].fill_(float("inf"))

    monkeypatch.setattr(torch.optim.Adam, "step", overflowing_step)
    out = tmp_path / "new" / "diverged"
    with pytest.raises(ConfigError, match="diverged.*lower --lr"):
        stylize(run_config(mesh_file, out, 4), encoder=encoder)
    assert len(steps) == 2 and not (tmp_path / "new").exists()


@pytest.mark.slow
def test_anchor_is_searched_when_not_given(tmp_path, mesh_file, encoder):
    from text2mesh.pipeline.anchor.search import AnchorConfig, search_anchor

    config = run_config(mesh_file, tmp_path / "searched", 1, views=ViewConfig(n_views=2, render_size=SIZE))
    result = stylize(config, encoder=encoder)
    expected = search_anchor(load_mesh(mesh_file, frame="sphere"), "a red sphere", encoder, AnchorConfig())
    assert result.anchor == pytest.approx((expected.azimuth, expected.elevation))
    settings = json.loads((tmp_path / "searched" / "config.json").read_text())
    assert settings["views"]["anchor"] == pytest.approx([expected.azimuth, expected.elevation])
    assert settings["resolved"]["anchor_source"] == "searched"


def test_image_only_target_uses_the_front_view(tmp_path, mesh_file, encoder):
    image = tmp_path / "target.png"
    Image.fromarray(np.full((32, 32, 3), (30, 30, 220), np.uint8)).save(image)
    config = run_config(mesh_file, tmp_path / "front", 1, image=str(image), prompt=None,
                        views=ViewConfig(n_views=2, render_size=SIZE))
    assert stylize(config, encoder=encoder).anchor == DEFAULT_IMAGE_ANCHOR
    settings = json.loads((tmp_path / "front" / "config.json").read_text())
    assert settings["resolved"]["anchor_source"] == "default front view"


def test_learning_rate_decays_by_its_factor_every_step(tmp_path, mesh_file, encoder):
    config = run_config(mesh_file, tmp_path / "decay", 5)
    config = dataclasses.replace(config, optimizer=dataclasses.replace(config.optimizer, lr_step=2, lr_decay=0.5))
    out = stylize(config, encoder=encoder).out_dir
    assert [r["lr"] for r in read_log(out / "log.jsonl")] == pytest.approx([5e-3, 5e-3, 2.5e-3, 2.5e-3, 1.25e-3])


def test_sphere_frame_fills_the_view_and_bounds_displacement_by_its_radius(tmp_path, mesh_file, encoder):
    box, sphere = load_mesh(mesh_file), load_mesh(mesh_file, frame="sphere")
    coverage, offsets = {}, {}
    from text2mesh.pipeline.render.cameras import look_at_cameras
    from text2mesh.pipeline.render.shading import render

    for frame in ("box", "sphere"):
        out = stylize(run_config(mesh_file, tmp_path / frame, 3, frame=frame), encoder=encoder).out_dir
        # the training renders' coverage (render.png frames every mesh alike, with a margin)
        framed = load_mesh(mesh_file, frame=frame)
        seen = render(torch.as_tensor(framed.vertices), torch.as_tensor(framed.faces),
                      look_at_cameras(np.radians(90.0), np.radians(10.0)), 64)
        coverage[frame] = float(seen.mask.float().mean())
        stylized = load_mesh(out / "mesh.ply", frame=None)
        offsets[frame] = np.abs(stylized.vertices - load_mesh(mesh_file, frame=None).vertices).max()
    assert coverage["sphere"] > 3 * coverage["box"]  # the bounding sphere just fills the view
    # a displacement of at most 0.1 of the frame, then the re-normalization's similarity (about as much)
    assert 0 < offsets["box"] <= 0.2 * box.normalization.scale
    assert 0 < offsets["sphere"] <= 0.2 * sphere.normalization.scale
    with pytest.raises(ConfigError, match="--frame must be one of box, sphere"):
        stylize(run_config(mesh_file, tmp_path / "bad", 1, frame="cube"), encoder=encoder)


def test_apply_reproduces_the_run_and_agrees_on_a_subdivided_copy(tmp_path, mesh_file, encoder):
    from text2mesh.io import subdivide_barycentric
    from text2mesh.pipeline.apply import apply_run

    run = stylize(run_config(mesh_file, tmp_path / "run", 3), encoder=encoder).out_dir
    stylized = load_mesh(run / "mesh.ply", frame=None)
    same = apply_run(run, mesh_file, tmp_path / "same", max_faces=10_000)
    assert sorted(p.name for p in same.files) == ["apply.json", "mesh.glb", "mesh.obj", "mesh.ply", "render.png"]
    again = load_mesh(same.out_dir / "mesh.ply", frame=None)
    np.testing.assert_allclose(again.vertices, stylized.vertices, atol=1e-5)
    np.testing.assert_array_equal(again.colors, stylized.colors)

    # a subdivided copy keeps the original vertices first: there it agrees with the run
    original = load_mesh(mesh_file, frame=None)
    finer = subdivide_barycentric(original, 1)
    finer_file = tmp_path / "finer.ply"
    save_mesh(finer, finer_file)
    result = apply_run(run, finer_file, tmp_path / "finer", max_faces=10_000)
    applied = load_mesh(result.out_dir / "mesh.ply", frame=None)
    shared = len(original.vertices)
    assert result.vertices == len(finer.vertices) > shared
    np.testing.assert_allclose(applied.vertices[:shared], stylized.vertices, atol=1e-4)
    assert np.abs(applied.colors[:shared] - stylized.colors).max() <= 1 / 255 + 1e-6


def test_apply_warns_about_another_object_and_refuses_what_it_cannot_do(tmp_path, mesh_file, encoder):
    from text2mesh.pipeline.apply import apply_run

    run = stylize(run_config(mesh_file, tmp_path / "run", 1), encoder=encoder).out_dir
    elsewhere = tmp_path / "elsewhere.ply"
    vertices, faces = procedural.icosphere(2)
    save_mesh(mesh_from_arrays(vertices * 10 + 40, faces, frame=None), elsewhere)
    with pytest.warns(UserWarning, match="probably not the object"):
        apply_run(run, elsewhere, tmp_path / "other", max_faces=10_000)
    with pytest.raises(ConfigError, match="already holds results"):
        apply_run(run, mesh_file, tmp_path / "other", max_faces=10_000)
    per_vertex = stylize(run_config(mesh_file, tmp_path / "pv", 1, network=FieldConfig(field=False)),
                         encoder=encoder).out_dir
    with pytest.raises(ConfigError, match="--no-field"):
        apply_run(per_vertex, mesh_file, tmp_path / "new" / "pv", max_faces=10_000)
    assert not (tmp_path / "new").exists()


def test_text_and_mesh_targets_are_named_logged_and_scored(tmp_path, mesh_file, encoder):
    target = tmp_path / "red.ply"
    vertices, faces = procedural.icosphere(1)
    save_mesh(mesh_from_arrays(vertices * 5, faces, colors=np.tile([[0.9, 0.1, 0.1]], (len(vertices), 1))), target)
    out = tmp_path / "run"
    result = stylize(run_config(mesh_file, out, 2, target_meshes=(str(target),)), encoder=encoder)
    names = ["text: a red sphere", f"mesh: {target}"]
    settings = json.loads((out / "config.json").read_text())
    assert settings["resolved"]["targets"] == names and settings["target_meshes"] == [str(target)]
    assert list(result.final_score.targets) == names
    record = read_log(out / "log.jsonl")[0]
    assert set(record["sim_targets"]) == set(names)
    assert record["sim_full"] == pytest.approx(np.mean(list(record["sim_targets"].values())), abs=1e-6)
    # the same run without the mesh target is another run: the mesh entered the loss
    alone = stylize(run_config(mesh_file, tmp_path / "text", 2), encoder=encoder)
    assert read_log(tmp_path / "text" / "log.jsonl")[0]["loss"] != pytest.approx(record["loss"], abs=1e-4)
    assert list(alone.final_score.targets) == names[:1]
    # a mesh target alone starts from the front view, as an image does
    only_mesh = stylize(run_config(mesh_file, tmp_path / "mesh", 1, prompt=None, target_meshes=(str(target),),
                                   views=ViewConfig(n_views=2, render_size=SIZE)), encoder=encoder)
    assert only_mesh.anchor == DEFAULT_IMAGE_ANCHOR and list(only_mesh.final_score.targets) == names[1:]


@pytest.mark.parametrize("iterations, said", [
    (512, None), (1500, None),  # the last frequency opens by half the run: nothing to say
    (511, "it opens its 256 frequencies over the first 257 of the 511 iterations"),
    (300, "by its end it has opened 175 of its 256 frequencies"),
])
def test_a_run_too_short_for_the_progressive_ramp_is_warned_once(iterations, said):
    import warnings

    from text2mesh.pipeline.stylize import _warn_short_ramp

    config = StylizeConfig(optimizer=OptimConfig(iterations=iterations))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _warn_short_ramp(config)
        _warn_short_ramp(dataclasses.replace(config, network=FieldConfig(progressive=False)))
    assert [str(w.message) for w in caught if said and said in str(w.message)] == [str(w.message) for w in caught]
    assert len(caught) == (0 if said is None else 1)


@pytest.mark.slow  # a 20,480-face run
def test_the_coarse_mesh_warning_judges_the_mesh_after_the_given_subdivision(tmp_path, mesh_file, encoder):
    with pytest.warns(UserWarning, match="coarse for a style field") as coarse:
        stylize(run_config(mesh_file, tmp_path / "as_is", 1), encoder=encoder)
    assert "--subdivide 3" in next(str(w.message) for w in coarse if "coarse" in str(w.message))
    with warnings.catch_warnings(record=True) as caught:  # following the hint: nothing left to say
        warnings.simplefilter("always")
        assert stylize(run_config(mesh_file, tmp_path / "fine", 1, subdivide=3), encoder=encoder).completed
    assert not [w for w in caught if "coarse" in str(w.message)]
