import numpy as np
import pytest
import torch

from text2mesh.errors import ConfigError
from text2mesh.pipeline.train.losses import draw_matched_similarity, stylize_loss, view_averaged_similarity


def _cos(a, b):
    return float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))


def test_view_average_before_cosine_by_hand():
    views = torch.tensor([[1.0, 0.0], [0.0, 3.0]])
    target = torch.tensor([[1.0, 1.0]])
    # mean of the raw embeddings is (0.5, 1.5); the cosine with (1, 1) is 2 / (sqrt(2.5) sqrt(2))
    expected = 2.0 / (np.sqrt(2.5) * np.sqrt(2.0))
    assert view_averaged_similarity(views, target).item() == pytest.approx(expected, rel=1e-6)
    # which differs from averaging the per-view cosines: the order matters
    per_view = np.mean([_cos([1, 0], [1, 1]), _cos([0, 3], [1, 1])])
    assert abs(expected - per_view) > 0.05


def test_loss_equals_hand_computation():
    rng = np.random.default_rng(0)
    draws, views, dim = 2, 3, 6
    full, local, displ = (rng.normal(size=(draws, views, dim)) for _ in range(3))
    targets = rng.normal(size=(2, dim))  # a text and an image target
    expected = 0.0
    sims = {"full": [], "local": [], "displ": []}
    for a in range(draws):
        for t in targets:
            for name, term in (("full", full), ("local", local), ("displ", displ)):
                s = _cos(term[a].mean(axis=0), t)
                sims[name].append(s)
                expected -= s
    out = stylize_loss(*(torch.tensor(x, dtype=torch.float64) for x in (full, local, displ, targets)))
    assert out.loss.item() == pytest.approx(expected, rel=1e-12)
    assert out.full == pytest.approx(np.mean(sims["full"]))
    assert out.local == pytest.approx(np.mean(sims["local"]))
    assert out.displ == pytest.approx(np.mean(sims["displ"]))
    assert out.mean == pytest.approx(np.mean([np.mean(v) for v in sims.values()]))


def test_loss_without_displacement_term():
    rng = np.random.default_rng(1)
    full, local = (torch.tensor(rng.normal(size=(1, 4, 5))) for _ in range(2))
    target = torch.tensor(rng.normal(size=(1, 5)))
    out = stylize_loss(full, local, None, target)
    expected = -(_cos(full[0].mean(0).numpy(), target[0].numpy()) + _cos(local[0].mean(0).numpy(), target[0].numpy()))
    assert out.loss.item() == pytest.approx(expected, rel=1e-12)
    assert out.displ is None and out.mean == pytest.approx((out.full + out.local) / 2)


def test_scale_invariance_and_gradient():
    full = torch.randn(1, 5, 8, dtype=torch.float64, requires_grad=True)
    local = torch.randn(1, 5, 8, dtype=torch.float64)
    target = torch.randn(1, 8, dtype=torch.float64)
    a = stylize_loss(full, local, None, target).loss
    b = stylize_loss(full * 7.0, local, None, target * 0.1).loss
    assert a.item() == pytest.approx(b.item(), rel=1e-12)
    assert torch.autograd.gradcheck(lambda x: stylize_loss(x, local, None, target).loss, (full,))


def test_perfect_match_gives_minus_three_per_draw():
    target = torch.randn(1, 4)
    term = target.expand(2, 3, 4)  # 2 draws of 3 views, all equal to the target
    out = stylize_loss(term, term, term, target)
    assert out.loss.item() == pytest.approx(-6.0, rel=1e-6)


def test_shape_errors():
    good = torch.randn(1, 2, 4)
    with pytest.raises(ConfigError):
        stylize_loss(good, torch.randn(1, 3, 4), None, torch.randn(1, 4))
    with pytest.raises(ConfigError):
        view_averaged_similarity(torch.randn(2, 4), torch.randn(1, 5))


def test_reference_draw_counts_and_geometry_targets_by_hand():
    # the reference's demos: 1 full draw, 4 local and 4 displacement draws; the local and
    # displacement terms compare with the geometry prompt (and the image), the full term with the prompt
    rng = np.random.default_rng(3)
    views, dim = 5, 8
    full, local, displ = (rng.normal(size=(n, views, dim)) for n in (1, 4, 4))
    text, image, geometry_text = (rng.normal(size=dim) for _ in range(3))
    expected = -sum(_cos(full[0].mean(axis=0), t) for t in (text, image))
    expected -= sum(_cos(term[d].mean(axis=0), t) for term in (local, displ) for d in range(4)
                    for t in (geometry_text, image))
    as_tensor = lambda x: torch.tensor(np.asarray(x), dtype=torch.float64)  # noqa: E731
    out = stylize_loss(as_tensor(full), as_tensor(local), as_tensor(displ), as_tensor([text, image]),
                       as_tensor([geometry_text, image]))
    assert out.loss.item() == pytest.approx(expected, rel=1e-12)
    # the crop terms carry 8 of the 9 draws: with every embedding equal to its target the loss is -9 per target
    same = torch.tensor([[1.0, 0.0]], dtype=torch.float64)
    perfect = stylize_loss(same.expand(1, 5, 2), same.expand(4, 5, 2), same.expand(4, 5, 2), same)
    assert perfect.loss.item() == pytest.approx(-9.0)


def test_local_term_off():
    full, displ = torch.randn(1, 3, 4), torch.randn(2, 3, 4)
    targets = torch.randn(1, 4)
    out = stylize_loss(full, None, displ, targets)
    expected = -(view_averaged_similarity(full, targets).sum() + view_averaged_similarity(displ, targets).sum())
    assert out.local is None and out.loss.item() == pytest.approx(expected.item(), rel=1e-6)


def test_text_and_mesh_targets_both_enter_the_loss_by_hand():
    rng = np.random.default_rng(3)
    draws, views, dim = 3, 2, 5
    full, local = rng.normal(size=(draws, views, dim)), rng.normal(size=(4, views, dim))
    text = rng.normal(size=(1, dim))
    mesh_full, mesh_local = rng.normal(size=(draws, 2, dim)), rng.normal(size=(4, 2, dim))  # two target meshes
    expected, per_target = 0.0, np.zeros(3)
    for term, meshes in ((full, mesh_full), (local, mesh_local)):
        for a in range(len(term)):
            mean = term[a].mean(axis=0)
            sims = [_cos(mean, text[0])] + [_cos(mean, meshes[a, m]) for m in range(2)]  # each draw its own target
            expected -= sum(sims)
            if term is full:
                per_target += np.array(sims) / draws
    as_tensor = lambda x: torch.tensor(x, dtype=torch.float64)  # noqa: E731
    out = stylize_loss(as_tensor(full), as_tensor(local), None, as_tensor(text),
                       mesh_targets={"full": as_tensor(mesh_full), "local": as_tensor(mesh_local)})
    assert out.loss.item() == pytest.approx(expected, rel=1e-12)
    assert out.per_target == pytest.approx(tuple(per_target), rel=1e-12)
    text_only = stylize_loss(as_tensor(full), as_tensor(local), None, as_tensor(text))
    assert abs(text_only.loss.item() - out.loss.item()) > 0.1


def test_mesh_targets_alone_and_their_errors():
    full = torch.randn(2, 3, 4)
    empty = torch.zeros(0, 4)
    out = stylize_loss(full, None, None, empty, mesh_targets={"full": full.mean(dim=1, keepdim=True) * 2})
    assert out.loss.item() == pytest.approx(-2.0, abs=1e-6)  # every draw matches its own target
    with pytest.raises(ConfigError, match="no target"):
        stylize_loss(full, None, None, empty)
    with pytest.raises(ConfigError, match=r"\[A, M, D\]"):
        draw_matched_similarity(full, torch.randn(3, 1, 4))
