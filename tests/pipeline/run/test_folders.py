"""The folders as objects: the names of their files, the folder a batch stands for, and the transaction that claims a
folder: replacing a run leaves none of its files."""

import pytest

from text2mesh.errors import ConfigError
from text2mesh.pipeline.run.claim import OutputFolder, existing_files
from text2mesh.pipeline.run.folders import ApplyFolder, BatchFolder, MorphFolder, RunFolder, run_folders_in

RUN_FILES = ["mesh.ply", "mesh.obj", "mesh.glb", "field.pt", "render.png", "turntable.gif", "log.jsonl", "loss.png",
             "config.json", "preview.ply", "preview.json"]
DIFFUSE_TEXTURED = ["mesh_textured.glb", "mesh_textured.obj", "mesh_textured.mtl", "texture.png", "normal.png",
                    "displacement.png", "render_textured.png"]
MATERIAL_MAPS = ["metallic_roughness.png", "roughness.png", "metallic.png"]
TEXTURED = [*DIFFUSE_TEXTURED, *MATERIAL_MAPS]


def _earlier_run(folder, names):
    folder.mkdir()
    for name in names:
        (folder / name).write_text("from the earlier run")


def test_replacing_a_run_removes_every_file_it_left_its_scores_included(tmp_path):
    """evaluate's metrics.json stayed beside the new run, with the earlier run's scores."""
    run = RunFolder(tmp_path / "run")
    _earlier_run(run.path, [*RUN_FILES, *TEXTURED, "metrics.json", "job.json", "batch.log", "notes.txt"])
    folder = OutputFolder(run.path, existing_files(run.files), holds="a stylize run")
    with pytest.raises(ConfigError, match="already holds a stylize run"):
        folder.check(overwrite=False)
    folder.check(overwrite=True)
    with folder.writing(owned=run.trained_files):
        run.mesh_ply.write_text("the new run")
    # the new run's file; a batch's job.json and batch.log (the batch's record of the job) and the user's own file stay
    assert sorted(p.name for p in run.path.iterdir()) == sorted(["mesh.ply", "job.json", "batch.log", "notes.txt"])
    assert sorted(p.name for p in run.files) == sorted([*RUN_FILES, *TEXTURED, "metrics.json"])


def test_a_textured_copy_is_complete_with_the_files_of_its_kind(tmp_path):
    """A diffuse copy has no material maps and is whole without them; a copy with a material needs all three."""
    copy = RunFolder(tmp_path).textured
    assert [p.name for p in copy.written(material=False)] == DIFFUSE_TEXTURED
    assert [p.name for p in copy.written(material=True)] == TEXTURED
    assert [p.name for p in copy.material_maps] == MATERIAL_MAPS
    assert sorted(p.name for p in copy.files) == sorted(TEXTURED)
    for name in DIFFUSE_TEXTURED:
        (tmp_path / name).write_text("")
    assert copy.complete(material=False) and not copy.complete(material=True)
    for name in MATERIAL_MAPS[:2]:
        (tmp_path / name).write_text("")
    assert not copy.complete(material=True)
    (tmp_path / MATERIAL_MAPS[2]).write_text("")
    assert copy.complete(material=True) and copy.complete(material=False)
    copy.render.unlink()
    assert not copy.complete(material=True) and not copy.complete(material=False)


def test_a_folder_holding_only_scores_of_a_run_is_an_earlier_run(tmp_path):
    run = RunFolder(tmp_path / "run")
    _earlier_run(run.path, ["metrics.json"])
    assert existing_files(run.files) == [run.metrics]
    assert existing_files(ApplyFolder(run.path).files) == []  # apply and morph name their own files


def test_a_failed_command_removes_what_it_wrote_and_the_folders_it_made(tmp_path):
    run = RunFolder(tmp_path / "new" / "run")
    folder = OutputFolder(run.path, [], holds="a stylize run")
    with pytest.raises(RuntimeError, match="half way"):
        with folder.writing(owned=run.trained_files):
            run.checkpoint.write_text("half")
            raise RuntimeError("half way")
    assert not (tmp_path / "new").exists()


def test_each_folder_names_its_files_and_a_folder_object_stands_for_its_path(tmp_path):
    apply, morph, batch = ApplyFolder(tmp_path), MorphFolder(tmp_path), BatchFolder(tmp_path)
    assert sorted(p.name for p in apply.files) == sorted(["mesh.ply", "mesh.obj", "mesh.glb", "render.png",
                                                          "apply.json", *TEXTURED])
    assert [p.name for p in morph.files(1)] == ["morph_000.ply", "morph_000.glb", "morph_001.ply", "morph_001.glb",
                                                 "morph.gif", "morph_sheet.png", "morph.json"]
    assert (batch.summary.name, batch.metrics_table.name, batch.report.name) == ("summary.csv", "metrics.csv",
                                                                                "report.html")
    assert batch.job("a1") == RunFolder(tmp_path / "a1") and str(batch.job("a1")) == str(tmp_path / "a1")
    assert RunFolder.holding(tmp_path) == RunFolder(tmp_path)
    (tmp_path / "field.pt").write_bytes(b"")
    assert RunFolder.holding(tmp_path / "field.pt") == RunFolder(tmp_path)
    (tmp_path / "morph_007.ply").write_text("")
    (tmp_path / "mesh.ply").write_text("")
    assert morph.earlier_files() == [tmp_path / "morph_007.ply"] and not morph.is_morph()


def test_a_run_shows_its_preview_while_it_trains_and_its_mesh_afterwards(tmp_path):
    from text2mesh.pipeline.run.watch import set_preview_state

    run = RunFolder(tmp_path)
    assert not run.is_run() and run.shown_mesh() == run.mesh_ply
    run.preview.mesh.write_text("preview")
    set_preview_state(run.preview, "running", iteration=1, iterations=9, similarity=None)
    run.mesh_ply.write_text("checkpointed mesh")
    assert run.is_run() and run.shown_mesh() == run.preview.mesh
    set_preview_state(run.preview, "finished", iteration=9, iterations=9, similarity=None)
    assert run.shown_mesh() == run.mesh_ply and run.read_log() == [] and run.read_record() is None


def test_batch_folders_stand_for_their_finished_jobs_and_plain_folders_for_themselves(tmp_path):
    for batch, rows in (("first", [("a", "done"), ("b", "failed")]), ("second", [("c", "done"), ("d", "done")])):
        (tmp_path / batch).mkdir()
        lines = "".join(f"{job},{status}\n" for job, status in rows)
        (tmp_path / batch / "summary.csv").write_text("id,status\n" + lines)
    runs = run_folders_in([tmp_path / "first", tmp_path / "run", tmp_path / "second"])
    assert [run.path for run in runs] == [tmp_path / "first" / "a", tmp_path / "run", tmp_path / "second" / "c",
                                          tmp_path / "second" / "d"]
