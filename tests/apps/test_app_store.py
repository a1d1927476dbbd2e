"""The app's parts without a server: uploads, user folders, cleanup, the job's command lines, the exposure warning."""

from __future__ import annotations

import os
import time

import pytest

from text2mesh.pipeline.app.jobs import JobError, JobSettings, parse_regions
from text2mesh.pipeline.app.server import exposure_warning
from text2mesh.pipeline.app.store import Store, UploadLimits


def _store(tmp_path, max_mb=1.0, keep_hours=1.0) -> Store:
    return Store(tmp_path / "data", UploadLimits(max_mb, 1000), keep_hours)


def test_an_upload_is_copied_under_a_name_of_ours_and_never_its_own(tmp_path):
    store = _store(tmp_path)
    source = tmp_path / "x.obj"
    source.write_text("v 0 0 0\n")
    job = store.new_job("browser:a")
    for name, suffix in (("../../etc/passwd.obj", ".obj"), ("C:\\evil\\Mesh.PLY", ".ply"), ("a.b.ply.gz", ".ply.gz"),
                         ("scan.tar.bz2", ".tar.bz2")):
        copy = store.take_upload(source, name, job)
        assert copy == job.upload(suffix) and copy.parent == job.path and copy.read_text() == "v 0 0 0\n"
    for name in ("noextension", "x.ob$j", "x.<script>"):
        with pytest.raises(JobError, match="no mesh file extension"):
            store.take_upload(source, name, job)


def test_an_upload_over_the_size_limit_is_refused_by_name(tmp_path):
    store = _store(tmp_path, max_mb=0.001)
    big = tmp_path / "big.obj"
    big.write_bytes(b"v 0 0 0\n" * 1000)
    with pytest.raises(JobError, match=r"^big.obj: 0.0 MB, more than this app's limit of 0.001 MB$"):
        store.stage("browser:a", big, "big.obj")


def test_each_user_has_a_folder_and_sees_only_their_runs(tmp_path):
    store = _store(tmp_path)
    mine, theirs = store.new_job("browser:a"), store.new_job("browser:b")
    assert mine.path.parent != theirs.path.parent
    assert "browser" not in str(mine.path)  # a digest, not what the client sent
    assert store.jobs("browser:a") == [mine] and store.job("browser:a", mine.path.name) == mine
    for job_id in (theirs.path.name, "../" + theirs.path.name, "nonsense"):
        with pytest.raises(JobError, match="among your runs"):
            store.job("browser:a", job_id)
    staged = store.stage("browser:a", _obj(tmp_path), "m.obj")
    assert store.staged(str(staged)) == staged and staged.parent.parent == mine.path.parent
    for elsewhere in (_obj(tmp_path), mine.path / "x.obj", staged.with_name("gone.obj")):
        with pytest.raises(JobError, match="upload the mesh again"):
            store.staged(str(elsewhere))


def _obj(tmp_path):
    path = tmp_path / "m.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    return path


def test_old_runs_are_removed_but_not_running_or_recent_ones(tmp_path):
    store = _store(tmp_path, keep_hours=1.0)
    old, running, recent = (store.new_job("browser:a") for _ in range(3))
    for folder in (old, running, recent):
        (folder.path / "note.txt").write_text("x")
    staged = store.stage("browser:a", _obj(tmp_path), "m.obj")
    past = time.time() - 2 * 3600
    for path in (old.path, old.path / "note.txt", running.path, running.path / "note.txt", staged):
        os.utime(path, (past, past))
    assert store.remove_old({running.path.resolve()}) == 2
    assert not old.path.exists() and not staged.exists() and running.path.is_dir() and recent.path.is_dir()


def test_the_job_passes_only_what_differs_from_the_clis_defaults(tmp_path):
    mesh, out, sheet = tmp_path / "upload.obj", tmp_path / "run", tmp_path / "sheet.png"
    plain = JobSettings(prompt="a red vase")
    assert plain.stylize_args(mesh, out, 100) == ["stylize", str(mesh), "a red vase", "--out", str(out),
                                                  "--max-faces", "100"]
    assert plain.anchor_args(mesh, sheet, 100)[:3] == ["anchor", str(mesh), "a red vase"]
    given = JobSettings(prompt="", iterations=3, encoder="demo", regions=(("left", "a red part"),), seed=2,
                        texture=0, material="pbr", anchor=(90.0, 20.0), turntable_frames=4)
    args = given.stylize_args(mesh, out, 100)
    assert args[:3] == ["stylize", str(mesh), "--out"]  # no PROMPT: the regions cover the mesh
    assert " ".join(args[4:]).endswith("--max-faces 100 --iterations 3 --encoder demo --seed 2 --texture 0 "
                                       "--material pbr --turntable-frames 4 --region left a red part --anchor 90 20")
    assert given.anchor_args(mesh, sheet, 100) is None  # an anchor given: nothing to search
    assert JobSettings(prompt="x", preset="vase").anchor_args(mesh, sheet, 100) is None  # the preset's anchor
    assert parse_regions(" seat = a red seat; legs=chrome legs ;") == (("seat", "a red seat"), ("legs", "chrome legs"))
    with pytest.raises(JobError, match="is not NAME=PROMPT"):
        parse_regions("seat a red seat")


def test_an_address_others_reach_gets_a_warning():
    assert exposure_warning("127.0.0.1") is None and exposure_warning("localhost") is None
    assert exposure_warning("::1") is None
    for host in ("0.0.0.0", "192.168.1.4", "example.org"):
        assert "anyone who can reach this machine" in exposure_warning(host)
