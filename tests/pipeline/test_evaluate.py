"""The evaluation protocol: MES against an oracle written out here, ITS from logs, the table."""

import csv
import json
import math

import numpy as np
import pytest
import torch

from tests.common import procedural
from text2mesh.encoders import load_encoder
from text2mesh.errors import ConfigError
from text2mesh.io import load_mesh, mesh_from_arrays, save_mesh
from text2mesh.pipeline.cameras import look_at_cameras
from text2mesh.pipeline.evaluate import evaluate_run, iterations_to_success, write_metrics_table
from text2mesh.pipeline.shading import render


@pytest.fixture(scope="module")
def demo():
    return load_encoder("demo")


def _fake_run(folder, prompt="a red sphere", log=()):
    """A finished run's files as evaluate reads them: mesh.ply, config.json, log.jsonl."""
    vertices, faces = procedural.icosphere(3)
    colors = np.clip(np.column_stack([0.8 + 0.2 * vertices[:, 0], 0.2 + 0.3 * vertices[:, 1], 0.1 + 0 * vertices[:, 2]]),
                     0, 1).astype(np.float32)
    save_mesh(mesh_from_arrays(vertices * 3 + 1, faces), folder / "mesh.ply", colors)
    settings = {"mesh": "sphere.obj", "prompt": prompt, "frame": "sphere", "optimizer": {"iterations": 40},
                "views": {"camera_distance": 2.0, "background": [1.0, 1.0, 1.0]},
                "final_score": {"targets": {f"text: {prompt}": 0.3}}}  # written with the finished outputs
    (folder / "config.json").write_text(json.dumps(settings))
    (folder / "log.jsonl").write_text("".join(json.dumps(record) + "\n" for record in log))
    return folder


def test_mes_is_the_mean_cosine_over_the_24_views_times_100(tmp_path, demo):
    run = _fake_run(tmp_path)
    metrics = evaluate_run(run, demo)
    # The oracle: each of the 24 views rendered on its own, embedded, compared, averaged.
    mesh = load_mesh(run / "mesh.ply", frame="sphere")
    text = torch.nn.functional.normalize(demo.encode_text(["a red sphere"]), dim=-1)[0]
    cosines = []
    for elevation in (-30.0, 0.0, 30.0):
        for azimuth in (0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0):
            camera = look_at_cameras([math.radians(azimuth)], [math.radians(elevation)], 2.0)
            with torch.no_grad():
                image = render(torch.tensor(mesh.vertices), torch.tensor(mesh.faces), camera, demo.image_size,
                               torch.tensor(mesh.colors)).image.permute(0, 3, 1, 2)
                embedding = torch.nn.functional.normalize(demo.encode_image(image), dim=-1)[0]
            cosines.append(float(embedding @ text))
    assert len(metrics.per_view) == 24
    np.testing.assert_allclose(metrics.per_view, cosines, atol=1e-5)
    assert metrics.mes == pytest.approx(100 * np.mean(cosines), abs=1e-3)
    saved = json.loads((run / "metrics.json").read_text())
    assert saved["mes"] == pytest.approx(metrics.mes) and saved["its"] is None and saved["encoder"] == demo.identity


def test_iterations_to_success_from_a_log():
    log = [{"iteration": i} for i in range(1, 41)]
    for record, similarity in zip(log[9::10], (0.10, 0.21, 0.25, 0.30)):
        record["eval_similarity"] = similarity
    assert iterations_to_success(log, 0.22, 40) == 30
    assert iterations_to_success(log, 0.20, 40) == 20
    assert iterations_to_success(log, 0.5, 40) == 40  # never: the budget
    assert iterations_to_success([{"iteration": 1}], 0.22, 40) is None  # nothing logged


def test_metrics_table_has_every_run_and_the_means(tmp_path, demo):
    runs = []
    for name, prompt in (("a", "a red sphere"), ("b", "a blue sphere")):
        folder = tmp_path / name
        folder.mkdir()
        log = [{"iteration": 10, "eval_similarity": 0.3}]
        runs.append(evaluate_run(_fake_run(folder, prompt, log), demo))
    assert [m.its for m in runs] == [10, 10]
    rows = list(csv.DictReader((write_metrics_table(tmp_path / "out" / "metrics.csv", runs)).open()))
    assert [row["run"] for row in rows] == [str(tmp_path / "a"), str(tmp_path / "b"), "mean", "mean"]
    assert float(rows[-1]["mes"]) == pytest.approx((runs[0].mes + runs[1].mes) / 2, abs=1e-3)
    assert rows[-1]["mesh"] == "all" and rows[-2]["mesh"] == "sphere.obj"


def test_runs_that_cannot_be_scored_are_one_error(tmp_path, demo):
    with pytest.raises(ConfigError, match="not a finished stylize run"):
        evaluate_run(tmp_path, demo)
    run = _fake_run(tmp_path, prompt=None)
    with pytest.raises(ConfigError, match="no text prompt"):
        evaluate_run(run, demo)
