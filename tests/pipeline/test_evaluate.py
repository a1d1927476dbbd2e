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
from text2mesh.pipeline.evaluate import evaluate_run, iterations_to_success, write_metrics_table
from text2mesh.pipeline.render.cameras import look_at_cameras
from text2mesh.pipeline.render.shading import render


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


def _oracle_cosines(mesh, encoder, prompt, distance=2.0, background=(1.0, 1.0, 1.0)) -> list[float]:
    """Each of the 24 views rendered on its own, embedded and compared with the prompt."""
    text = torch.nn.functional.normalize(encoder.encode_text([prompt]), dim=-1)[0]
    cosines = []
    for elevation in (-30.0, 0.0, 30.0):
        for azimuth in (0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0):
            camera = look_at_cameras([math.radians(azimuth)], [math.radians(elevation)], distance)
            with torch.no_grad():
                image = render(torch.tensor(mesh.vertices), torch.tensor(mesh.faces), camera, encoder.image_size,
                               torch.tensor(mesh.colors), background).image.permute(0, 3, 1, 2)
                embedding = torch.nn.functional.normalize(encoder.encode_image(image), dim=-1)[0]
            cosines.append(float(embedding @ text))
    return cosines


def test_mes_is_the_mean_cosine_over_the_24_views_times_100(tmp_path, demo):
    run = _fake_run(tmp_path)
    metrics = evaluate_run(run, demo)
    cosines = _oracle_cosines(load_mesh(run / "mesh.ply", frame="sphere"), demo, "a red sphere")
    assert len(metrics.per_view) == 24
    np.testing.assert_allclose(metrics.per_view, cosines, atol=1e-5)
    assert metrics.mes == pytest.approx(100 * np.mean(cosines), abs=1e-3)
    saved = json.loads((run / "metrics.json").read_text())
    assert saved["mes"] == pytest.approx(metrics.mes) and saved["its"] is None and saved["encoder"] == demo.identity


def test_a_run_is_scored_as_it_was_seen_its_background_distance_frame_and_up(tmp_path, demo):
    """A run on a dark blue background, from 2.6 away, box-framed, Z-up: the renders evaluate makes are those."""
    run = _fake_run(tmp_path)
    settings = json.loads((run / "config.json").read_text())
    background = (0.1, 0.15, 0.6)
    settings.update(frame="box", up="+z")
    settings["views"] = {"camera_distance": 2.6, "background": list(background)}
    (run / "config.json").write_text(json.dumps(settings))
    metrics = evaluate_run(run, demo)
    mesh = load_mesh(run / "mesh.ply", frame="box", up="+z")
    cosines = _oracle_cosines(mesh, demo, "a red sphere", 2.6, background)
    np.testing.assert_allclose(metrics.per_view, cosines, atol=1e-5)
    # and the settings matter: the default ones score these views otherwise
    default = _oracle_cosines(load_mesh(run / "mesh.ply", frame="sphere"), demo, "a red sphere")
    assert np.abs(np.array(cosines) - default).max() > 1e-3


def test_iterations_to_success_from_a_log():
    log = [{"iteration": i} for i in range(1, 41)]
    for record, similarity in zip(log[9::10], (0.10, 0.21, 0.25, 0.30)):
        record["eval_similarity"] = similarity
    assert iterations_to_success(log, 0.22, 40) == 30
    assert iterations_to_success(log, 0.20, 40) == 20
    assert iterations_to_success(log, 0.5, 40) == 40  # never: the budget
    assert iterations_to_success([{"iteration": 1}], 0.22, 40) is None  # nothing logged
    # success is exceeding the threshold: a similarity equal to it is not yet success
    assert iterations_to_success(log, 0.25, 50) == 40 and iterations_to_success(log, 0.30, 50) == 50
    assert iterations_to_success(log, 0.2499, 50) == 30
    # without a budget, a run that never succeeds counts its last logged iteration
    assert iterations_to_success(log[:35], 0.5) == 35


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
    assert float(rows[-2]["mes"]) == pytest.approx((runs[0].mes + runs[1].mes) / 2, abs=1e-3)  # the mesh's mean
    assert rows[-2]["prompt"] == "2 runs" and rows[0]["its"] == "10"


def test_the_table_means_each_mesh_over_its_own_runs(tmp_path, demo):
    runs = []
    for name, prompt, mesh in (("a", "a red sphere", "one.obj"), ("b", "a blue sphere", "one.obj"),
                               ("c", "a red sphere", "two.obj")):
        folder = tmp_path / name
        folder.mkdir()
        _fake_run(folder, prompt)
        settings = json.loads((folder / "config.json").read_text())
        (folder / "config.json").write_text(json.dumps({**settings, "mesh": mesh}))
        runs.append(evaluate_run(folder, demo))
    rows = list(csv.DictReader(write_metrics_table(tmp_path / "metrics.csv", runs).open()))
    means = {row["mesh"]: (float(row["mes"]), row["prompt"]) for row in rows if row["run"] == "mean"}
    assert means["one.obj"] == (pytest.approx((runs[0].mes + runs[1].mes) / 2, abs=1e-3), "2 runs")
    assert means["two.obj"] == (pytest.approx(runs[2].mes, abs=1e-3), "1 runs")
    assert means["all"] == (pytest.approx(sum(m.mes for m in runs) / 3, abs=1e-3), "3 runs")
    assert rows[0]["its"] == ""  # no eval_similarity logged: no ITS, an empty cell


def test_runs_that_cannot_be_scored_are_one_error(tmp_path, demo):
    with pytest.raises(ConfigError, match="not a finished stylize run"):
        evaluate_run(tmp_path, demo)
    run = _fake_run(tmp_path, prompt=None)
    with pytest.raises(ConfigError, match="no text prompt"):
        evaluate_run(run, demo)


def test_the_scores_say_the_precision_they_were_computed_at(tmp_path, demo):
    exact = evaluate_run(_fake_run(tmp_path), demo)
    reduced = evaluate_run(tmp_path, demo.at_precision("bf16"))
    assert exact.precision == "fp32" and reduced.precision == "bf16"
    assert json.loads((tmp_path / "metrics.json").read_text())["precision"] == "bf16"
    # bf16 moves the cosines in their third decimal, not more (measured: at most 0.002)
    np.testing.assert_allclose(reduced.per_view, exact.per_view, atol=0.01)


def test_a_run_that_never_succeeds_counts_its_whole_budget(tmp_path, demo):
    run = _fake_run(tmp_path, log=[{"iteration": 10, "eval_similarity": 0.1}])  # the budget is 40 iterations
    assert evaluate_run(run, demo).its == 40
