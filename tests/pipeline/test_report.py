"""report.html: every run, its scores, relative image links, nothing fetched from the network."""

from __future__ import annotations

import html
import json
import re
from pathlib import Path

import numpy as np
from PIL import Image

from text2mesh.pipeline.report import report_rows, write_report


def make_run(folder: Path, prompt: str, colour, mes: float | None = None) -> Path:
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps({"mesh": "/data/vase.obj", "prompt": prompt,
                                                    "final_score": {"mean": 0.31}}))
    Image.fromarray(np.full((32, 32, 3), colour, dtype=np.uint8)).save(folder / "render.png")
    if mes is not None:
        (folder / "metrics.json").write_text(json.dumps({"mes": mes, "its": 40}))
    return folder


def test_every_run_with_its_scores_and_relative_images(tmp_path):
    runs = [make_run(tmp_path / "runs" / "a", "a red vase", (200, 0, 0), mes=25.5),
            make_run(tmp_path / "runs" / "b", "a <b>bold</b> & blue vase", (0, 0, 200))]
    failed = tmp_path / "runs" / "c"
    records = [None, {"status": "done", "similarity": 0.2, "seconds": 12.0, "mesh": "/data/vase.obj",
                      "target": "a <b>bold</b> & blue vase"},
               {"status": "failed", "error": "c.obj: not a mesh <file>", "mesh": "/data/c.obj", "target": "x"}]
    page_path = write_report(tmp_path / "batch", runs + [failed], records)
    page = page_path.read_text(encoding="utf-8")
    assert page.count("<figure") == 3
    images = re.findall(r'<img src="([^"]+)"', page)
    assert images == ["../runs/a/render.png", "../runs/b/render.png"]
    assert all((page_path.parent / src).is_file() for src in images)
    assert "http://" not in page and "https://" not in page and "<link" not in page  # opens offline
    assert html.escape("a <b>bold</b> & blue vase") in page and "<b>bold</b>" not in page
    assert html.escape("c.obj: not a mesh <file>") in page and "no render" in page
    assert "25.50" in page and "mean MES 25.50 over 1" in page and "2 done, 1 failed" in page
    rows = report_rows(page_path.parent, runs + [failed], records)
    assert [r["status"] for r in rows] == ["done", "done", "failed"] and rows[0]["its"] == 40
    assert rows[0]["final_score"] == 0.31 and rows[1]["similarity"] == 0.2


def test_an_unchanged_report_is_not_rewritten(tmp_path):
    runs = [make_run(tmp_path / "a", "a red vase", (200, 0, 0))]
    path = write_report(tmp_path, runs)
    before = path.stat().st_mtime_ns
    write_report(tmp_path, runs)
    assert path.stat().st_mtime_ns == before
    (runs[0] / "metrics.json").write_text(json.dumps({"mes": 20.0, "its": None}))
    write_report(tmp_path, runs)
    assert "20.00" in path.read_text(encoding="utf-8")
