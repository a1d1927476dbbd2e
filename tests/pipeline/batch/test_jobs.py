"""A batch's jobs: the three file formats, typed settings, stable ids, the folder cross product, errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from text2mesh.errors import ConfigError
from text2mesh.pipeline.batch.jobs import folder_jobs, read_jobs
from text2mesh.pipeline.settings.stylize import StylizeConfig

ROWS = [
    {"mesh": "meshes/vase.obj", "prompt": "a red vase", "seed": 3, "iterations": 7, "anchor": [90, 15],
     "progressive": False},
    {"mesh": "meshes/vase.obj", "image": "target.png", "target_mesh": ["cow.ply", "other.obj"], "lr": 0.001},
]
CSV = """mesh,prompt,image,target_mesh,seed,iterations,anchor,progressive,lr
meshes/vase.obj,a red vase,,,3,7,90 15,false,
meshes/vase.obj,,target.png,cow.ply; other.obj,,,,,0.001
"""
YAML = """
- {mesh: meshes/vase.obj, prompt: a red vase, seed: 3, iterations: 7, anchor: [90, 15], progressive: false}
- mesh: meshes/vase.obj
  image: target.png
  target-mesh: [cow.ply, other.obj]
  lr: 0.001
"""


def write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture
def job_files(tmp_path) -> dict[str, Path]:
    return {
        "csv": write(tmp_path, "jobs.csv", CSV),
        "jsonl": write(tmp_path, "jobs.jsonl", "\n".join(json.dumps(row) for row in ROWS) + "\n\n"),
        "yaml": write(tmp_path, "jobs.yaml", YAML),
    }


def test_the_three_formats_give_the_same_jobs(job_files, tmp_path):
    jobs = {kind: read_jobs(path, StylizeConfig(), set()) for kind, path in job_files.items()}
    assert [j.id for j in jobs["csv"]] == [j.id for j in jobs["jsonl"]] == [j.id for j in jobs["yaml"]]
    assert [j.config for j in jobs["csv"]] == [j.config for j in jobs["jsonl"]] == [j.config for j in jobs["yaml"]]
    first, second = jobs["csv"]
    assert first.config.mesh == str(tmp_path / "meshes" / "vase.obj")  # relative to the jobs file
    assert first.config.optimizer.seed == 3 and first.config.optimizer.iterations == 7
    assert first.config.views.anchor == (90.0, 15.0) and first.config.network.progressive is False
    assert second.config.image == str(tmp_path / "target.png")
    assert second.config.target_meshes == (str(tmp_path / "cow.ply"), str(tmp_path / "other.obj"))
    assert second.config.optimizer.lr == 0.001 and second.config.optimizer.seed == 0
    assert first.given == {"mesh", "prompt", "seed", "iterations", "anchor", "progressive"}
    assert first.id.startswith("vase-a-red-vase-") and second.id.startswith("vase-target-")
    assert first.target == "a red vase" and second.target == "target.png"


def test_ids_follow_the_settings_only(tmp_path):
    base = StylizeConfig()
    one = write(tmp_path, "a.jsonl", '{"mesh": "m.obj", "prompt": "a red vase"}\n{"mesh": "m.obj", "prompt": "a red vase", "seed": 1}\n')
    swapped = write(tmp_path, "b.jsonl", '{"seed": 1, "prompt": "a red vase", "mesh": "m.obj"}\n{"prompt": "a red vase", "mesh": "m.obj"}\n')
    a, b = read_jobs(one, base, set()), read_jobs(swapped, base, set())
    assert [a[0].id, a[1].id] == [b[1].id, b[0].id]  # row order and key order do not matter
    assert a[0].id != a[1].id  # the seed does
    explicit_default = write(tmp_path, "c.jsonl", '{"mesh": "m.obj", "prompt": "a red vase", "seed": 0}\n')
    assert read_jobs(explicit_default, base, set())[0].id == a[0].id  # a default spelt out is the same job
    longer = read_jobs(one, StylizeConfig(optimizer=base.optimizer.__class__(iterations=20)), {"iterations"})
    assert longer[0].id != a[0].id  # settings from the command line count
    renamed = write(tmp_path, "d.jsonl", '{"mesh": "m.obj", "prompt": "a red vase", "id": "my-run_1"}\n')
    assert read_jobs(renamed, base, set())[0].id == "my-run_1"
    # where and how the batch runs a job is not the job: the same id on another device, without progress
    elsewhere = StylizeConfig(device="cpu", output=base.output.__class__(progress=False))
    assert read_jobs(one, elsewhere, {"device", "progress"})[0].id == a[0].id
    watched = StylizeConfig(output=base.output.__class__(preview_every=5))  # how a run is shown is not the job
    assert read_jobs(one, watched, {"preview_every"})[0].id == a[0].id
    quoted = write(tmp_path, "e.jsonl", '{"mesh": "m.obj", "prompt": "\\"a red vase\\" (v2)"}\n')
    slug = read_jobs(quoted, base, set())[0].id
    assert slug.startswith("m-a-red-vase-v2-") and "--" not in slug  # punctuation leaves no dash behind
    long_name = write(tmp_path, "f.jsonl", '{"mesh": "an_unusually_long_scan_name_v12.obj", "prompt": "a red vase"}\n')
    assert read_jobs(long_name, base, set())[0].id.startswith("an-unusually-long-scan-n-a-red-vase-")  # 24 of the name


@pytest.mark.parametrize("word, value", [("true", True), ("Yes", True), ("1", True), ("false", False), ("no", False),
                                         ("0", False)])
def test_a_csv_boolean_cell_reads_as_its_word_says(tmp_path, word, value):
    job, = read_jobs(write(tmp_path, "jobs.csv", f"mesh,prompt,progressive\nm.obj,a red vase,{word}\n"),
                     StylizeConfig(), set())
    assert job.config.network.progressive is value


def test_a_yaml_file_may_hold_its_list_under_jobs(tmp_path):
    job, = read_jobs(write(tmp_path, "jobs.yaml", "jobs:\n  - mesh: m.obj\n    prompt: a red vase\n    seed: 3\n"),
                     StylizeConfig(), set())
    assert job.config.optimizer.seed == 3 and job.config.prompt == "a red vase"


def test_a_row_wins_over_the_command_line_and_keeps_a_preset_from_overriding_it(tmp_path):
    base = StylizeConfig(optimizer=StylizeConfig().optimizer.__class__(iterations=20, seed=5))
    path = write(tmp_path, "jobs.jsonl", '{"mesh": "m.obj", "preset": "vase", "seed": 2}\n')
    job, = read_jobs(path, base, {"iterations", "seed"})
    assert job.config.optimizer.iterations == 20 and job.config.optimizer.seed == 2
    assert job.config.preset == "vase" and "preset" in job.given


def test_rows_give_the_up_axis_and_the_anchor_band(tmp_path):
    path = write(tmp_path, "jobs.csv", "mesh,prompt,up,elevation_band\nscan.obj,a red vase,z,20 45\npart.stl,a red vase,,\n")
    z_up, stl = read_jobs(path, StylizeConfig(), set())
    assert z_up.config.up == "z" and z_up.config.views.elevation_band == (20.0, 45.0)
    assert stl.config.up is None and stl.config.views.elevation_band == (-10.0, 60.0)  # the STL convention, later
    plain = read_jobs(write(tmp_path, "plain.csv", "mesh,prompt\nscan.obj,a red vase\n"), StylizeConfig(), set())
    assert plain[0].id != z_up.id


def test_a_row_sets_the_encoder_s_precision(tmp_path):
    path = write(tmp_path, "jobs.csv", "mesh,prompt,precision\nscan.obj,a red vase,bf16\nscan.obj,a red vase,\n")
    reduced, default = read_jobs(path, StylizeConfig(), set())
    assert reduced.config.clip.precision == "bf16" and default.config.clip.precision == "auto"
    assert reduced.id != default.id


def test_folder_cross_product(tmp_path):
    folder = tmp_path / "meshes"
    (folder / "sub").mkdir(parents=True)
    for name in ("b.obj", "a.ply", "sub/c.off.gz", "notes.txt"):
        (folder / name).write_text("")
    prompts = write(tmp_path, "prompts.txt", "a red vase\n\n# a comment\na vase made of wicker\n")
    jobs = folder_jobs(folder, prompts, (0, 1), StylizeConfig(), set())
    assert len(jobs) == 3 * 2 * 2
    assert [Path(j.config.mesh).name for j in jobs[::4]] == ["a.ply", "b.obj", "c.off.gz"]
    assert [(j.config.prompt, j.config.optimizer.seed) for j in jobs[:4]] == [
        ("a red vase", 0), ("a red vase", 1), ("a vase made of wicker", 0), ("a vase made of wicker", 1)]
    assert len({j.id for j in jobs}) == 12
    single = folder_jobs(folder, prompts, (), StylizeConfig(optimizer=StylizeConfig().optimizer.__class__(seed=4)), {"seed"})
    assert {j.config.optimizer.seed for j in single} == {4} and len(single) == 6


@pytest.mark.parametrize("name, text, message", [
    ("jobs.csv", "mesh,prompt,colour\nm.obj,a red vase,red\n", "jobs.csv line 1: unknown column 'colour'; the columns"),
    # a header typo is line 1's, even when the rows leave its cells empty (they were dropped unread)
    ("jobs.csv", "mesh,promt,seed\nm.obj,,1\n", "jobs.csv line 1: unknown column 'promt' (did you mean prompt?)"),
    ("jobs.csv", "mseh,prompt\nm.obj,a red vase\n", "jobs.csv line 1: unknown column 'mseh' (did you mean mesh?)"),
    ("jobs.csv", "mesh,prompt,out\nm.obj,a red vase,elsewhere\n", "jobs.csv line 1: out is set by the batch"),
    ("jobs.jsonl", '{"mesh": "m.obj", "promt": "a red vase"}\n', "jobs.jsonl line 1: unknown setting 'promt' (did"),
    ("jobs.csv", "mesh,prompt,iterations\nm.obj,a red vase,many\n", "iterations must be an integer, got 'many'"),
    ("jobs.csv", "mesh,prompt,progressive\nm.obj,a red vase,maybe\n", "progressive must be true or false"),
    ("jobs.csv", "mesh,prompt\nm.obj,a red vase,extra\n", "more cells than the header"),
    ("jobs.csv", "prompt\na red vase\n", "jobs.csv line 1: a jobs CSV needs a mesh column"),
    ("jobs.csv", "m.obj,a red vase\n", "jobs.csv line 1: a jobs CSV needs a header row with a mesh column"),
    ("jobs.csv", "mesh,prompt\nm.obj,a red vase\nm.obj,a red vase\n", "line 2 and jobs.csv line 3 are the same job"),
    ("jobs.csv", "mesh,prompt\n", "the batch has no jobs"),
    ("jobs.jsonl", '{"mesh": "m.obj", "prompt": "a red vase"}\n[1, 2]\n', "jobs.jsonl line 2: each line must be a JSON object"),
    ("jobs.jsonl", '{"mesh": "m.obj", "prompt": \n', "jobs.jsonl line 1: not JSON"),
    ("jobs.jsonl", '{"prompt": "a red vase"}\n', "no mesh"),
    ("jobs.jsonl", '{"mesh": "m.obj"}\n', "no target"),
    ("jobs.jsonl", '{"mesh": "m.obj", "prompt": "a red vase", "iterations": 0}\n', "line 1: --iterations"),
    ("jobs.jsonl", '{"mesh": "m.obj", "prompt": "a red vase", "id": "../up"}\n', "is not a folder name"),
    ("jobs.jsonl", '{"mesh": "m.obj", "prompt": "a red vase", "up": "w"}\n', "line 1: --up must be one of +x, -x"),
    ("jobs.csv", "mesh,prompt,elevation_band\nm.obj,a red vase,50 20\n", "line 2: --elevation-band must satisfy"),
    ("jobs.csv", "mesh,prompt,precision\nm.obj,a red vase,half\n", "line 2: --precision must be one of auto, fp32"),
    ("jobs.csv", "mesh,prompt,encoder\nm.obj,a red vase,demo\nm.obj,quantum chromodynamics,demo\n",
     "jobs.csv line 3: prompt 'quantum chromodynamics': the demo encoder knows none of its words"),
    ("jobs.yaml", "mesh: m.obj\n", "a list of mappings"),
    ("jobs.yaml", "- [unclosed\n", "not YAML"),
    ("jobs.txt", "m.obj\n", "jobs files are .csv, .jsonl, .yaml, .yml"),
])
def test_bad_jobs_files_are_one_line(tmp_path, name, text, message):
    with pytest.raises(ConfigError) as error:
        read_jobs(write(tmp_path, name, text), StylizeConfig(), set())
    assert message in str(error.value) and "\n" not in str(error.value)


def test_missing_files_and_folders(tmp_path):
    with pytest.raises(ConfigError, match="no such jobs file"):
        read_jobs(tmp_path / "missing.csv", StylizeConfig(), set())
    prompts = write(tmp_path, "prompts.txt", "a red vase\n")
    with pytest.raises(ConfigError, match="no such folder"):
        folder_jobs(tmp_path / "nowhere", prompts, (), StylizeConfig(), set())
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="no mesh files in it"):
        folder_jobs(tmp_path / "empty", prompts, (), StylizeConfig(), set())
    (tmp_path / "empty" / "m.obj").write_text("")
    with pytest.raises(ConfigError, match="no prompts in it"):
        folder_jobs(tmp_path / "empty", write(tmp_path, "none.txt", "# only a comment\n"), (), StylizeConfig(), set())


def test_command_line_paths_are_relative_to_where_it_was_typed(tmp_path, monkeypatch):
    (tmp_path / "jobs").mkdir()
    path = write(tmp_path / "jobs", "jobs.jsonl", '{"mesh": "m.obj"}\n')
    monkeypatch.chdir(tmp_path)
    job, = read_jobs(path, StylizeConfig(image="target.png", target_meshes=("cow.ply",)), {"image", "target_meshes"})
    assert job.config.mesh == str(tmp_path / "jobs" / "m.obj")  # a row's: relative to the jobs file
    assert job.config.image == str(tmp_path / "target.png") and job.config.target_meshes == (str(tmp_path / "cow.ply"),)


@pytest.mark.parametrize("cell", ["top=a red sphere; @faces.txt=a blue sphere",
                                  {"top": "a red sphere", "@faces.txt": "a blue sphere"},
                                  [["top", "a red sphere"], ["@faces.txt", "a blue sphere"]]])
def test_a_row_gives_regions_in_each_format_and_index_files_are_relative_to_it(tmp_path, cell):
    path = write(tmp_path, "jobs.jsonl", json.dumps({"mesh": "m.obj", "region": cell, "encoder": "demo"}) + "\n")
    (job,) = read_jobs(path, StylizeConfig(), set())
    assert job.config.regions == (("top", "a red sphere"), (f"@{tmp_path / 'faces.txt'}", "a blue sphere"))
    assert job.target == f"top: a red sphere; @{tmp_path / 'faces.txt'}: a blue sphere"
    assert job.id.startswith("m-a-red-sphere-a-blue-sphere-")


@pytest.mark.parametrize("cell, message", [("top a red sphere", "line 2: regions must be NAME=PROMPT pairs"),
                                           ("top=a wicker basket", "region top .a wicker basket.: the demo encoder knows none of its words")])
def test_a_bad_region_cell_names_the_row(tmp_path, cell, message):
    path = write(tmp_path, "jobs.csv", f"mesh,region,encoder\nm.obj,{cell},demo\n")
    with pytest.raises(ConfigError, match=message):
        read_jobs(path, StylizeConfig(), set())


def test_a_material_column_sets_each_jobs_material_and_its_id(tmp_path):
    path = write(tmp_path, "jobs.csv", "mesh,prompt,material\nm.obj,a gold vase,pbr\nm.obj,a gold vase,\n")
    pbr, default = read_jobs(path, StylizeConfig(), set())
    assert pbr.config.network.material == "pbr" and default.config.network.material == "diffuse"
    assert pbr.id != default.id
    spelt = write(tmp_path, "spelt.csv", "mesh,prompt,material\nm.obj,a gold vase,diffuse\n")
    assert read_jobs(spelt, StylizeConfig(), set())[0].id == default.id  # the default spelt out: the same job
    bad = write(tmp_path, "bad.csv", "mesh,prompt,material\nm.obj,a gold vase,glossy\n")
    with pytest.raises(ConfigError, match=r"line 2.*--material must be one of diffuse, pbr"):
        read_jobs(bad, StylizeConfig(), set())


def test_settings_added_later_keep_the_ids_of_earlier_batches_at_their_defaults(tmp_path):
    """``m-a-red-vase-912acc0492`` is the id this row had before --material, --field and --displacement existed
    (computed by that version): a batch folder made then keeps its finished jobs; a job that changes one of them
    is another job."""
    path = write(tmp_path, "jobs.csv", "mesh,prompt,seed\n/data/m.obj,a red vase,3\n")
    assert read_jobs(path, StylizeConfig(), set())[0].id == "m-a-red-vase-912acc0492"
    others = write(tmp_path, "others.csv", "mesh,prompt,seed,material,field,displacement\n"
                                           "/data/m.obj,a red vase,3,pbr,nsf,normal\n"
                                           "/data/m.obj,a red vase,3,diffuse,xmesh,normal\n"
                                           "/data/m.obj,a red vase,3,diffuse,nsf,free\n")
    ids = {job.id for job in read_jobs(others, StylizeConfig(), set())}
    assert len(ids) == 3 and "m-a-red-vase-912acc0492" not in ids
