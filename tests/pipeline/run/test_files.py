"""The run folder's names and the transaction that claims it: replacing a run leaves none of its files."""

import pytest

from text2mesh.errors import ConfigError
from text2mesh.pipeline.run.files import (FILE_NAMES, JOB_FILE, METRICS_FILE, RUN_FOLDER_FILES, TEXTURE_FILES,
                                          OutputFolder, earlier_outputs)


def _earlier_run(folder, names):
    folder.mkdir()
    for name in names:
        (folder / name).write_text("from the earlier run")


def test_replacing_a_run_removes_every_file_it_left_its_scores_included(tmp_path):
    """evaluate's metrics.json stayed beside the new run, with the earlier run's scores."""
    run = tmp_path / "run"
    _earlier_run(run, [*FILE_NAMES.values(), *TEXTURE_FILES.values(), METRICS_FILE, JOB_FILE, "notes.txt"])
    folder = OutputFolder(run, earlier_outputs(run), holds="a stylize run")
    with pytest.raises(ConfigError, match="already holds a stylize run"):
        folder.check(overwrite=False)
    folder.check(overwrite=True)
    with folder.writing(owned=FILE_NAMES.values()):
        (run / FILE_NAMES["ply"]).write_text("the new run")
    # the new run's file; a batch's job.json (the batch's record of the job) and the user's own file stay
    assert sorted(p.name for p in run.iterdir()) == sorted([FILE_NAMES["ply"], JOB_FILE, "notes.txt"])
    assert set(RUN_FOLDER_FILES) == {*FILE_NAMES.values(), *TEXTURE_FILES.values(), METRICS_FILE}


def test_a_folder_holding_only_scores_of_a_run_is_an_earlier_run(tmp_path):
    run = tmp_path / "run"
    _earlier_run(run, [METRICS_FILE])
    assert earlier_outputs(run) == [run / METRICS_FILE]
    assert earlier_outputs(run, [FILE_NAMES["ply"]]) == []  # apply and morph name their own files
