"""`cli.py morph` of two ``--material pbr`` runs: the material blends like the colours and shades the frames."""

import dataclasses

import numpy as np
import pytest

from tests.common import make_tiny_encoder, procedural
from tests.pipeline.test_stylize_run import run_config
from text2mesh.errors import ConfigError
from text2mesh.io import load_mesh, mesh_from_arrays, save_mesh
from text2mesh.io.files import load_vertex_material
from text2mesh.pipeline.morph import morph_runs
from text2mesh.pipeline.settings.stylize import OptimConfig
from text2mesh.pipeline.stylize import stylize


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two pbr runs on one mesh (different prompts and seeds) and a diffuse one."""
    root = tmp_path_factory.mktemp("morph_pbr")
    encoder = make_tiny_encoder()
    mesh_file = root / "sphere.ply"
    save_mesh(mesh_from_arrays(*procedural.icosphere(2)), mesh_file)
    made = {}
    for name, prompt, seed, material in (("a", "a golden sphere", 0, "pbr"), ("b", "a rubber sphere", 1, "pbr"),
                                         ("diffuse", "a red sphere", 0, "diffuse")):
        config = run_config(mesh_file, root / name, 3, seed=seed, prompt=prompt,
                            optimizer=OptimConfig(iterations=3, seed=seed, lr=0.05))
        config = dataclasses.replace(config, network=dataclasses.replace(config.network, material=material))
        made[name] = stylize(config, encoder=encoder).out_dir
    return made


def _material(path):
    return load_vertex_material(path, load_mesh(path, frame=None))


def test_the_material_blends_like_the_colours_and_the_ends_are_the_runs_files(tmp_path, runs):
    result = morph_runs(runs["a"], runs["b"], tmp_path / "morph", steps=2, frame_size=48)
    first, middle, last = (_material(path) for path in result.frames)
    a, b = _material(runs["a"] / "mesh.ply"), _material(runs["b"] / "mesh.ply")
    assert not np.array_equal(a[0], b[0])  # the two runs' roughness moved apart
    assert (result.out_dir / "morph_000.ply").read_bytes() == (runs["a"] / "mesh.ply").read_bytes()
    for blended, x, y in zip(middle, a, b):
        np.testing.assert_allclose(blended, (x.astype(np.float64) + y) / 2, atol=1e-7)
    for end, run in ((first, a), (last, b)):
        for ours, theirs in zip(end, run):
            np.testing.assert_array_equal(ours, theirs)


def test_a_pbr_run_and_a_diffuse_one_are_refused_in_one_line(tmp_path, runs):
    for pair in (("a", "diffuse"), ("diffuse", "b")):
        with pytest.raises(ConfigError, match="learnt a material .* and .* did not"):
            morph_runs(runs[pair[0]], runs[pair[1]], tmp_path / "-".join(pair), steps=2, frame_size=48)
        assert not (tmp_path / "-".join(pair)).exists()
