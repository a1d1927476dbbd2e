import math

import numpy as np
import pytest
import torch

from tests.common import DEVICES, procedural
from tests.pipeline.render.reference_rasterizer import reference_raycast
from text2mesh.errors import ConfigError, MeshError
from text2mesh.pipeline.render import rasterizer
from text2mesh.pipeline.render.cameras import look_at_cameras
from text2mesh.pipeline.render.rasterizer import Fragments, interpolate, rasterize


def mesh(name, device="cpu", dtype=torch.float32, **kwargs):
    vertices, faces = getattr(procedural, name)(**kwargs)
    return torch.tensor(vertices, dtype=dtype, device=device), torch.tensor(faces, device=device)


def quad(dtype=torch.float64):
    """Two triangles in the plane x = 0.1, facing +x (the azimuth-0 camera)."""
    vertices = torch.tensor([[0.1, -0.43, 0.41], [0.1, -0.38, -0.47], [0.1, 0.45, -0.36], [0.1, 0.39, 0.44]],
                            dtype=dtype)
    return vertices, torch.tensor([[0, 1, 2], [0, 2, 3]])


def pyramid(dtype=torch.float64):
    """Six triangles: a square base and four slanted sides, apex towards the camera on +x."""
    vertices = torch.tensor([[-0.1, -0.42, 0.44], [-0.1, -0.45, -0.39], [-0.1, 0.41, -0.43], [-0.1, 0.38, 0.46],
                             [0.37, 0.03, -0.02]], dtype=dtype)
    faces = torch.tensor([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4], [0, 2, 1], [0, 3, 2]])
    return vertices, faces


@pytest.mark.parametrize("device", DEVICES)
def test_smoke_shapes_dtypes(device):
    vertices, faces = mesh("uv_sphere", device)
    cameras = look_at_cameras([0.0, 1.0, 2.0], [0.0, 0.3, -0.4], device=device)
    fragments = rasterize(vertices, faces, cameras, 32)
    assert isinstance(fragments, Fragments)
    assert fragments.face_ids.shape == (3, 32, 32) and fragments.face_ids.dtype == torch.int64
    assert fragments.depth.shape == (3, 32, 32) and fragments.mask.dtype == torch.bool
    assert fragments.bary.shape == (3, 32, 32, 3)
    assert fragments.face_ids.device.type == device
    assert torch.equal(fragments.mask, fragments.face_ids >= 0)
    assert 0.05 < fragments.mask.float().mean() < 0.5
    assert (fragments.depth[~fragments.mask] == 0).all() and (fragments.bary[~fragments.mask] == 0).all()


@pytest.mark.parametrize("name", ["uv_sphere", "torus", "cube", "nonmanifold_fan", "vase"])
def test_matches_reference_raycaster(name):
    kwargs = {"uv_sphere": dict(rings=8, segments=12), "torus": dict(rings=12, segments=8),
              "vase": dict(rows=8, segments=12)}.get(name, {})
    vertices, faces = mesh(name, **kwargs)
    cameras = look_at_cameras([0.3, 2.0, 4.1], [0.2, -0.6, 1.1])
    fragments = rasterize(vertices, faces, cameras, 40)
    ids, depth, bary = reference_raycast(vertices.numpy(), faces.numpy(), cameras, 40)
    agree = (fragments.face_ids.numpy() == ids).mean()
    assert agree >= 0.998, f"face ids agree on {agree:.4f} of pixels"
    both = fragments.mask.numpy() & (ids >= 0) & (fragments.face_ids.numpy() == ids)
    np.testing.assert_allclose(fragments.depth.numpy()[both], depth[both], atol=2e-5, rtol=0)
    np.testing.assert_allclose(fragments.bary.numpy()[both], bary[both], atol=2e-4, rtol=0)


def test_barycentrics_reconstruct_the_hit_point():
    vertices, faces = mesh("torus", dtype=torch.float64)
    cameras = look_at_cameras([0.5, 2.5], [0.4, -0.2])
    fragments = rasterize(vertices, faces, cameras, 48)
    bary = fragments.bary[fragments.mask]
    torch.testing.assert_close(bary.sum(-1), torch.ones(len(bary), dtype=torch.float64))
    assert bary.min() > -1e-5
    # Interpolated world positions lie on the pixel rays at the reported depth.
    points = interpolate(vertices, faces, fragments)
    rays = torch.einsum("bhwi,bij->bhwj", cameras.pixel_rays(48).double(), cameras.world_to_view[:, :3, :3].double())
    expected = cameras.eye.double()[:, None, None] + fragments.depth[..., None] * rays
    torch.testing.assert_close(points[fragments.mask], expected[fragments.mask], atol=1e-6, rtol=0)


def test_front_most_face_wins_and_culling():
    # Two parallel triangles facing the azimuth-0 camera; the nearer (x = 0.3) hides the other.
    vertices = torch.tensor([[0.3, -0.4, 0.4], [0.3, -0.4, -0.4], [0.3, 0.4, 0.0],
                             [-0.2, -0.8, 0.8], [-0.2, -0.8, -0.8], [-0.2, 0.8, 0.0]])
    faces = torch.tensor([[3, 4, 5], [0, 1, 2]])
    cameras = look_at_cameras(0.0, 0.0)
    fragments = rasterize(vertices, faces, cameras, 32)
    centre = fragments.face_ids[0, 16, 16].item()
    assert centre == 1
    assert fragments.depth[0, 16, 16].item() == pytest.approx(1.7, abs=1e-5)
    assert set(fragments.face_ids.unique().tolist()) == {-1, 0, 1}
    # Reversed winding faces away from the camera: drawn normally, dropped with culling.
    flipped = faces[:, [0, 2, 1]]
    assert torch.equal(rasterize(vertices, flipped, cameras, 32).face_ids, fragments.face_ids)
    assert (rasterize(vertices, flipped, cameras, 32, cull_backfaces=True).face_ids == -1).all()
    assert torch.equal(rasterize(vertices, faces, cameras, 32, cull_backfaces=True).face_ids, fragments.face_ids)


def test_closed_mesh_culling_changes_nothing():
    vertices, faces = mesh("icosphere", subdivisions=2)
    cameras = look_at_cameras([0.0, 2.0], [0.3, -0.3])
    plain = rasterize(vertices, faces, cameras, 64)
    culled = rasterize(vertices, faces, cameras, 64, cull_backfaces=True)
    assert (plain.face_ids == culled.face_ids).float().mean() > 0.999


def test_no_cracks_on_a_closed_mesh():
    # Every pixel inside the silhouette of a closed cube is covered: shared edges leave no holes.
    vertices, faces = mesh("cube")
    cameras = look_at_cameras([0.0, math.pi / 4, 0.0], [0.0, 0.0, math.pi / 2])
    fragments = rasterize(vertices, faces, cameras, 65)
    ids, _, _ = reference_raycast(vertices.numpy(), faces.numpy(), cameras, 65)
    assert np.array_equal(fragments.mask.numpy(), ids >= 0)


def test_faces_crossing_the_near_plane_are_dropped_like_the_reference():
    # The camera (at x = 2) sits inside this sphere: faces with a corner behind it are not drawn.
    vertices, faces = mesh("icosphere", subdivisions=2)
    vertices = vertices * 3 + torch.tensor([1.2, 0.0, 0.0])
    cameras = look_at_cameras(0.0, 0.0)
    fragments = rasterize(vertices, faces, cameras, 32)
    ids, depth, _ = reference_raycast(vertices.numpy(), faces.numpy(), cameras, 32)
    behind = (vertices[:, 0] > 2.0 - 1e-3)[faces].any(1)
    assert behind.any() and fragments.mask.any()
    assert not behind[fragments.face_ids[fragments.mask]].any()
    assert (fragments.face_ids.numpy() == ids).mean() > 0.99
    same = fragments.face_ids.numpy() == ids
    np.testing.assert_allclose(fragments.depth.numpy()[same], depth[same], atol=1e-4, rtol=0)


@pytest.mark.parametrize("name", ["torus", "cube"])  # the cube's faces each exceed the budget
def test_chunking_gives_identical_results(monkeypatch, name):
    vertices, faces = mesh(name, **({"rings": 16, "segments": 10} if name == "torus" else {}))
    cameras = look_at_cameras([0.0, 1.5], [0.5, -0.2])
    whole = rasterize(vertices, faces, cameras, 40)
    monkeypatch.setattr(rasterizer, "CANDIDATE_BUDGET", 64)
    monkeypatch.setattr(rasterizer, "FACE_BUDGET", 50)
    chunked = rasterize(vertices, faces, cameras, 40)
    assert torch.equal(whole.face_ids, chunked.face_ids)
    assert torch.equal(whole.depth, chunked.depth)


@pytest.mark.parametrize("cull", [False, True])
@pytest.mark.parametrize("group", [2, 3])  # views 0-1 then 2-3; views 0-2 then 3 alone
def test_views_set_up_together_give_identical_results(monkeypatch, cull, group):
    # Grouped views (one pass over (view, face) pairs) against a pass per view, with per-view
    # vertices and a view whose near plane clips the mesh.
    vertices, faces = mesh("torus", rings=16, segments=10)
    moved = torch.stack([vertices, vertices + torch.tensor([0.0, 0.2, 0.0]), vertices * 7, vertices * 0.8])
    cameras = look_at_cameras([0.0, 1.5, 3.0, 4.0], [0.5, -0.2, 0.1, 0.9])
    assert (cameras.world_to_view_points(moved)[2, :, 2] > -rasterizer.NEAR_PLANE).any()  # clipped
    monkeypatch.setattr(rasterizer, "VIEW_GROUP_BUDGET", group * len(faces))
    together = rasterize(moved, faces, cameras, 40, cull)
    monkeypatch.setattr(rasterizer, "VIEW_GROUP_BUDGET", 1)
    alone = rasterize(moved, faces, cameras, 40, cull)
    assert together.mask.flatten(1).any(1).all()
    for name in ("face_ids", "depth", "bary"):
        assert torch.equal(getattr(together, name), getattr(alone, name)), name


def test_batched_vertices_match_shared():
    vertices, faces = mesh("torus", rings=12, segments=8)
    cameras = look_at_cameras([0.0, 1.0], [0.3, 0.3])
    shared = rasterize(vertices, faces, cameras, 32)
    moved = torch.stack([vertices, vertices + torch.tensor([0.0, 0.2, 0.0])])
    batched = rasterize(moved, faces, cameras, 32)
    assert torch.equal(batched.face_ids[0], shared.face_ids[0])
    assert not torch.equal(batched.face_ids[1], shared.face_ids[1])
    single = rasterize(moved[1], faces, look_at_cameras(1.0, 0.3), 32)
    assert torch.equal(batched.face_ids[1], single.face_ids[0])


def test_empty_views():
    vertices, faces = mesh("cube")
    cameras = look_at_cameras(0.0, 0.0)
    behind = rasterize(vertices + torch.tensor([3.0, 0, 0]), faces, cameras, 16)  # mesh behind the camera
    assert (behind.face_ids == -1).all() and behind.foreground_bary.shape == (0, 3)
    aside = rasterize(vertices + torch.tensor([0.0, 5.0, 0]), faces, cameras, 16)
    assert (aside.face_ids == -1).all()
    none = rasterize(vertices, faces[:0], cameras, 16)
    assert (none.face_ids == -1).all()
    assert interpolate(vertices, faces, none).shape == (1, 16, 16, 3)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("build", [quad, pyramid])
def test_gradcheck_barycentrics_and_depth(device, build):
    vertices, faces = build()
    vertices, faces = vertices.to(device).requires_grad_(), faces.to(device)
    cameras = look_at_cameras([0.0, 0.35], [0.0, 0.25], device=device)
    assert rasterize(vertices, faces, cameras, 12).mask.sum() > 25

    def barycentrics_and_depth(v):
        fragments = rasterize(v, faces, cameras, 12)
        return fragments.bary, fragments.depth

    assert torch.autograd.gradcheck(barycentrics_and_depth, (vertices,), eps=1e-6, atol=1e-5)


@pytest.mark.parametrize("device", DEVICES)
def test_gradcheck_interpolate(device):
    vertices, faces = pyramid()
    vertices, faces = vertices.to(device).requires_grad_(), faces.to(device)
    attributes = torch.rand(5, 2, dtype=torch.float64, device=device, requires_grad=True)
    cameras = look_at_cameras([0.0, 0.3], [0.1, -0.2], device=device)

    def interpolated(v, a):
        return interpolate(a, faces, rasterize(v, faces, cameras, 12))

    assert torch.autograd.gradcheck(interpolated, (vertices, attributes), eps=1e-6, atol=1e-5)


def test_interpolate_batched_attributes():
    vertices, faces = quad(torch.float32)
    cameras = look_at_cameras([0.0, 0.2], [0.0, 0.1])
    fragments = rasterize(vertices, faces, cameras, 16)
    attributes = torch.stack([torch.zeros(4, 1), torch.ones(4, 1)])
    out = interpolate(attributes, faces, fragments)
    assert out.shape == (2, 16, 16, 1)
    assert (out[0] == 0).all()
    torch.testing.assert_close(out[1][fragments.mask[1]], torch.ones(int(fragments.mask[1].sum()), 1))
    assert (out[1][~fragments.mask[1]] == 0).all()


def test_invalid_inputs_raise():
    vertices, faces = mesh("cube")
    cameras = look_at_cameras(0.0, 0.0)
    with pytest.raises(MeshError):
        rasterize(vertices[:, :2], faces, cameras, 8)
    with pytest.raises(MeshError):
        rasterize(vertices, faces.int(), cameras, 8)
    with pytest.raises(MeshError):
        rasterize(vertices, faces + 100, cameras, 8)
    with pytest.raises(MeshError):
        rasterize(torch.stack([vertices] * 2), faces, cameras, 8)
    with pytest.raises(MeshError):
        rasterize(torch.full_like(vertices, float("nan")), faces, cameras, 8)
    with pytest.raises(MeshError):
        rasterize(vertices.numpy(), faces, cameras, 8)
    for size in (0, 8.0, True, 10**5):
        with pytest.raises(ConfigError):
            rasterize(vertices, faces, cameras, size)
    with pytest.raises(ConfigError):
        rasterize(vertices, faces, "front", 8)
    fragments = rasterize(vertices, faces, cameras, 8)
    with pytest.raises(MeshError):
        interpolate(torch.zeros(3, 2), faces, fragments)
    with pytest.raises(MeshError):
        interpolate(torch.zeros(2, 8, 2), faces, fragments)
    with pytest.raises(MeshError):
        interpolate(torch.zeros(8, 2, dtype=torch.int64), faces, fragments)


def _covered_by_every_pixel_test(coefficients, box, size):
    """(kept face, row, col) of every pixel centre of every box that passes the three edge tests."""
    found = set()
    centre = 0.5 - size / 2
    for face in range(box.shape[0]):
        col0, row0, ncols, nrows = box[face].tolist()
        if ncols <= 0:
            continue
        for row in range(row0, row0 + nrows):
            py = torch.tensor(float(row) + centre)
            for col in range(col0, col0 + ncols):
                px = torch.tensor(float(col) + centre)
                # The row's part first, (C + B py) + A px, as the spans evaluate it.
                inside = all(bool(torch.addcmul(torch.addcmul(coefficients[6 + i, face:face + 1],
                                                                coefficients[3 + i, face:face + 1], py),
                                                  coefficients[i, face:face + 1], px) >= 0) for i in range(3))
                if inside:
                    found.add((face, row, col))
    return found


@pytest.mark.parametrize("kind", ["random", "near_horizontal"])
def test_row_spans_cover_exactly_the_pixels_the_edge_test_accepts(monkeypatch, kind):
    # The span search (estimate, check, bisect) against testing every pixel of every box.
    searches = []
    bisect = rasterizer._bisect
    monkeypatch.setattr(rasterizer, "_bisect", lambda lo, hi, flips, steps: (searches.append(steps),
                                                                              bisect(lo, hi, flips, steps)))
    generator = torch.Generator().manual_seed(3)
    size, count = 24, 60
    screen = (torch.rand(3, 3 * count, generator=generator) - 0.5) * torch.tensor([[30.0], [30.0], [0.0]])
    if kind == "near_horizontal":  # edges within a hair of a pixel row, where the estimate is unreliable
        screen[1, 0::3] = screen[1, 0::3].round() + 0.5
        screen[1, 1::3] = screen[1, 0::3] + torch.randn(count, generator=generator) * 1e-6
    screen[2] = 0.5
    x, y = screen[0], screen[1]
    half = size / 2 - 0.5
    spans = torch.stack([torch.ceil(x + half - 1e-3), torch.ceil(y + half - 1e-3),
                         torch.ceil(-x - half - 1e-3), torch.ceil(-y - half - 1e-3)], -1)
    spans = torch.stack([spans[:, 0].clamp(0, size), spans[:, 1].clamp(0, size), spans[:, 2].clamp(1 - size, 1),
                         spans[:, 3].clamp(1 - size, 1)], -1).to(torch.int16)
    corners = torch.arange(3 * count).view(count, 3).T.contiguous()
    kept, coefficients, box = rasterizer._setup_faces(screen, spans, None, corners, False)
    face, row, first, counts = rasterizer._row_spans(coefficients, box, size)
    found = {(f, r, c) for f, r, c0, n in zip(face.tolist(), row.tolist(), first.long().tolist(), counts.tolist())
             for c in range(c0, c0 + n)}
    expected = _covered_by_every_pixel_test(coefficients, box, size)
    assert len(expected) > 200
    assert found == expected
    # Rows whose estimate missed were searched over the whole row (the path under test).
    assert (len(searches) > 1) == (kind == "near_horizontal")
