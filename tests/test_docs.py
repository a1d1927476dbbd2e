"""The README and the docs site: it builds without a warning, and what its pages show is real.

Every picture exists, every link between pages (and to a heading) resolves, every command of a
``console`` block parses with the CLI's own parser, the example jobs files read as a batch reads
them, and the README's quick start runs (the Python API page's example runs in test_api.py).
"""

import contextlib
import io
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

import cli
from text2mesh.cli_flags import leaf_values
from text2mesh.pipeline.batch.jobs import read_jobs
from text2mesh.pipeline.settings.stylize import StylizeConfig
from tools.docs.examples import (ROOT, code_blocks, commands, example_files, heading_anchors, images, links,
                                 pages)

README = ROOT / "README.md"
MAX_README_LINES = 200


def _offline_env(tmp_path: Path) -> dict[str, str]:
    return {"PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "TEXT2MESH_CACHE": str(tmp_path / "cache"),
            "PATH": os.environ["PATH"], "HOME": str(tmp_path)}


@pytest.mark.slow
def test_the_site_builds_with_no_warning(tmp_path):
    """As ``make docs`` builds it: -W makes a missing image, a broken reference or a bad directive an error."""
    done = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                           "-d", str(tmp_path / "doctrees"), str(ROOT / "docs"), str(tmp_path / "html")],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stderr.strip() == ""
    batch = (tmp_path / "html" / "tutorials" / "batch.html").read_text()
    assert 'id="the-jobs-file"' in batch  # the README's one-click link to the CSV format
    api = (tmp_path / "html" / "reference" / "python.html").read_text()
    assert "Raises" in api and "load_mesh" in api  # the API page is the code's docstrings
    stylize = (tmp_path / "html" / "reference" / "cli" / "stylize.html").read_text()
    assert "--image and/or --target-mesh" in stylize  # flags in prose stay pasteable: no dash for "--"


def test_the_readme_is_short_and_opens_with_pictures():
    text = README.read_text()
    assert len(text.splitlines()) < MAX_README_LINES
    first_section = text.split("\n## ", 1)[0]
    assert len(images(README)) >= 5 and all(shown in first_section for shown, _ in images(README))
    assert "demo encoder" in first_section  # nobody takes the pictures for CLIP's


def test_every_picture_the_pages_show_exists():
    missing = [f"{page.relative_to(ROOT)}: {shown}" for page in pages() for shown, path in images(page)
               if not path.is_file()]
    assert missing == []
    assert sum(len(images(page)) for page in pages()) > 10


def test_every_link_between_pages_resolves():
    broken = []
    for page in pages():
        for shown, path, anchor in links(page):
            if not path.exists():
                broken.append(f"{page.relative_to(ROOT)}: {shown}")
            elif anchor and path.suffix == ".md" and anchor not in heading_anchors(path):
                broken.append(f"{page.relative_to(ROOT)}: {shown} (no such heading)")
    assert broken == []


def test_the_batch_csv_format_is_one_click_from_the_readme():
    assert "(docs/tutorials/batch.md#the-jobs-file)" in README.read_text()
    batch = ROOT / "docs" / "tutorials" / "batch.md"
    assert "the-jobs-file" in heading_anchors(batch)
    assert {"jobs.csv", "jobs.yaml"} <= set(example_files(batch))


def test_every_command_in_a_console_block_parses():
    parser = cli.build_parser()
    refused, parsed = [], 0
    for page in pages():
        for block in code_blocks(page, "console"):
            for argv in commands(block):
                said = io.StringIO()
                try:
                    with contextlib.redirect_stderr(said), contextlib.redirect_stdout(io.StringIO()):
                        parser.parse_args(argv)
                    parsed += 1
                except SystemExit:
                    refused.append(f"{block.where}: {shlex.join(argv)}: {said.getvalue().strip()}")
    assert refused == []
    assert parsed > 20


def test_a_mistyped_flag_in_a_console_block_would_be_caught(tmp_path):
    """The check above is not vacuous: the same reading of a block refuses a flag that does not exist."""
    page = tmp_path / "page.md"
    page.write_text("```console\npython cli.py stylize m.obj \"a vase\" --iteration 20  # typo\n```\n")
    (block,) = code_blocks(page, "console")
    assert commands(block) == [["stylize", "m.obj", "a vase", "--iteration", "20"]]
    with pytest.raises(SystemExit), contextlib.redirect_stderr(io.StringIO()):
        cli.build_parser().parse_args(commands(block)[0])


def test_the_example_jobs_files_read_as_a_batch_reads_them(tmp_path):
    (tmp_path / "examples").mkdir()
    (tmp_path / "examples" / "vase.obj").write_bytes((ROOT / "examples" / "vase.obj").read_bytes())
    read = {}
    for name, text in example_files(ROOT / "docs" / "tutorials" / "batch.md").items():
        (tmp_path / name).write_text(text)
        read[name] = read_jobs(tmp_path / name, StylizeConfig(), set())
    assert [job.config.optimizer.iterations for job in read["jobs.csv"]] == [300, 300, 1500]  # empty: the default
    assert [job.config.optimizer.seed for job in read["jobs.csv"]] == [0, 1, 0]
    assert [leaf_values(job.config)["material"][1] for job in read["jobs.csv"]] == ["diffuse", "diffuse", "pbr"]
    assert read["jobs.yaml"][1].config.views.anchor == (90.0, 15.0)
    assert len({job.id for jobs in read.values() for job in jobs}) == 4  # the csv's first row is the yaml's first


@pytest.mark.slow
def test_the_readme_quick_start_runs(tmp_path):
    """The quick start as written, but 2 iterations instead of 300, a screenshot instead of a window, and
    the last command (CLIP ViT-B-32, whose weights are not obtainable offline) only parsed."""
    quick = README.read_text().split("## Quick start", 1)[1].split("\n## ", 1)[0]
    block = next(block for block in code_blocks(README, "console") if block.text in quick)
    steps = commands(block)
    assert [argv[0] for argv in steps] == ["info", "stylize", "view", "evaluate", "stylize"]
    *offline, with_clip = steps
    assert "--encoder" not in with_clip
    cli.build_parser().parse_args(with_clip)
    for argv in offline:
        argv = [re.sub(r"^outputs/", f"{tmp_path}/", word) for word in argv]
        if argv[0] == "stylize":
            argv[argv.index("--iterations") + 1] = "2"
        if argv[0] == "view":
            argv += ["--screenshot", str(tmp_path / "view.png")]
        done = subprocess.run([sys.executable, "cli.py", *argv], cwd=ROOT, capture_output=True, text=True,
                              timeout=300, env=_offline_env(tmp_path))
        assert done.returncode == 0, (argv, done.stderr[-2000:])
    assert (tmp_path / "vase" / "mesh.glb").is_file() and (tmp_path / "view.png").is_file()
    assert (tmp_path / "vase" / "metrics.json").is_file()
