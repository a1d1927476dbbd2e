"""The one chunking both rasterizers expand their candidates with (text2mesh.pipeline.render._chunks)."""

import pytest
import torch

from tests.common import procedural
from text2mesh.io import mesh_from_arrays
from text2mesh.io.uv import unwrap
from text2mesh.pipeline.render import _chunks, rasterizer, uv_rasterizer
from text2mesh.pipeline.render.cameras import look_at_cameras


def test_every_candidate_comes_once_in_order_and_runs_fit_the_budget():
    counts = torch.tensor([3, 0, 5, 1, 0, 0, 7, 2, 0, 4])
    runs = list(_chunks.candidate_chunks(counts, 4))
    owner = torch.cat([run[0] for run in runs])
    local = torch.cat([run[1] for run in runs])
    items = torch.arange(len(counts))
    assert torch.equal(owner, torch.repeat_interleave(items, counts))
    assert torch.equal(local, torch.cat([torch.arange(int(count)) for count in counts]))
    for run_owner, _ in runs:
        # within the budget, or one item alone that alone exceeds it (5 and 7 here)
        assert len(run_owner) <= 4 or int(run_owner.unique().numel()) == 1
    assert [len(run[0]) for run in runs] == [3, 5, 1, 7, 2, 4]
    assert list(_chunks.candidate_chunks(torch.zeros(5, dtype=torch.int64), 4)) == []  # nothing to expand
    assert list(_chunks.candidate_chunks(torch.zeros(0, dtype=torch.int64), 4)) == []


def _spy(monkeypatch, module):
    """Record the runs each call of ``module``'s ``candidate_chunks`` yields, and check it is the shared one."""
    assert module.candidate_chunks is _chunks.candidate_chunks
    runs = []

    def recorded(counts, budget):
        for run in _chunks.candidate_chunks(counts, budget):
            runs.append(len(run[0]))
            yield run

    monkeypatch.setattr(module, "candidate_chunks", recorded)
    return runs


def test_both_rasterizers_chunk_through_the_shared_routine_with_identical_results(monkeypatch):
    """A budget of 16 candidates (many runs) and one no mesh reaches (one run) give the same bits, in both."""
    vertices, faces = (torch.tensor(array) for array in procedural.torus(rings=16, segments=10))
    vertices = vertices.float()
    cameras = look_at_cameras([0.0, 1.5], [0.5, -0.2])
    mesh = mesh_from_arrays(*procedural.icosphere(2), frame="sphere")
    layout = unwrap(mesh.vertices, mesh.faces, 128)
    uvs, uv_faces = torch.from_numpy(layout.uvs), torch.from_numpy(layout.faces)
    results = {}
    for budget in (16, 1 << 40):
        view_runs, uv_runs = _spy(monkeypatch, rasterizer), _spy(monkeypatch, uv_rasterizer)
        monkeypatch.setattr(rasterizer, "CANDIDATE_BUDGET", budget)
        monkeypatch.setattr(uv_rasterizer, "_TEXEL_BUDGET", budget)
        fragments = rasterizer.rasterize(vertices, faces, cameras, 64)
        face_ids, bary = uv_rasterizer.uv_rasterize(uvs, uv_faces, 128)
        results[budget] = (fragments.face_ids, fragments.depth, fragments.bary, face_ids, bary, view_runs, uv_runs)
        monkeypatch.undo()
    small, huge = results[16], results[1 << 40]
    for chunked, whole in zip(small[:5], huge[:5]):
        assert torch.equal(chunked, whole)
    assert (small[3] >= 0).sum() > 1000 and small[0].ge(0).sum() > 400  # there was something to chunk
    # one run per pass (both views of this small mesh are set up in one), one for the map
    assert len(huge[5]) == 1 and len(huge[6]) == 1
    assert len(small[5]) > 20 and len(small[6]) > 20
    assert sum(small[5]) == sum(huge[5]) and sum(small[6]) == sum(huge[6])


@pytest.mark.parametrize("budget", [1, 3])
def test_a_budget_below_every_item_still_moves_one_item_a_run(budget):
    counts = torch.tensor([4, 6, 5])
    assert [len(owner) for owner, _ in _chunks.candidate_chunks(counts, budget)] == [4, 6, 5]
