import pytest
import torch

from tests.common import DEVICES
from text2mesh.errors import ConfigError
from text2mesh.pipeline.train.augment import (
    CROP_AREA,
    PERSPECTIVE_PROBABILITY,
    augment_views,
    crop_boxes,
    global_augment,
    local_augment,
    perspective_endpoints,
)

AUGMENTS = [global_augment, local_augment]


def _gen(seed=0, device="cpu"):
    return torch.Generator(device=device).manual_seed(seed)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("augment", AUGMENTS)
def test_smoke_shape_dtype_device(augment, device):
    images = torch.rand(3, 3, 40, 48, device=device)
    out = augment(images, _gen())
    assert out.shape == images.shape and out.dtype == images.dtype and out.device == images.device
    assert out.min() >= -1e-5 and out.max() <= 1 + 1e-5


@pytest.mark.parametrize("augment", AUGMENTS)
def test_seeded_and_per_image(augment):
    images = torch.rand(1, 3, 32, 32).repeat(4, 1, 1, 1)
    a = augment(images, _gen(1))
    b = augment(images, _gen(1))
    c = augment(images, _gen(2))
    assert torch.equal(a, b)
    assert not torch.equal(a, c)
    # identical inputs in one batch get different draws
    assert not torch.allclose(a[0], a[1])


def test_zero_distortion_is_identity():
    images = torch.rand(2, 3, 24, 30)
    out = global_augment(images, _gen(), distortion=0.0)
    torch.testing.assert_close(out, images, atol=1e-5, rtol=0)


def test_perspective_fills_uncovered_area_white():
    black = torch.zeros(8, 3, 64, 64)
    out = global_augment(black, _gen(3))
    # each corner moves inward by up to a quarter of the side: the image shrinks to a quad that
    # covers at least a quarter of the frame, and the uncovered border turns white
    white = (out > 0.99).all(dim=1).float().mean(dim=(1, 2))
    black = (out < 0.01).all(dim=1).float().mean(dim=(1, 2))
    assert (white > 0.01).all() and (white < 0.76).all()
    assert (black > 0.2).all()


def test_local_crop_keeps_a_tenth_of_the_area():
    size = 120
    ramp = torch.linspace(0, 1, size)
    x_ramp = ramp.view(1, 1, 1, size).expand(1, 3, size, size)
    y_ramp = ramp.view(1, 1, size, 1).expand(1, 3, size, size)
    for seed in range(5):
        # same seed -> same crop box for both ramps; no warp, so the output is an affine zoom
        crop_x = local_augment(x_ramp.clone(), _gen(seed), distortion=0.0)[0, 0]
        crop_y = local_augment(y_ramp.clone(), _gen(seed), distortion=0.0)[0, 0]
        inner = slice(10, -10)  # away from the resize's edge effects
        width_fraction = (crop_x[:, inner].diff(dim=1).mean() * (size - 1)).item()
        height_fraction = (crop_y[inner, :].diff(dim=0).mean() * (size - 1)).item()
        assert width_fraction * height_fraction == pytest.approx(CROP_AREA, rel=0.06)
        assert 0.75 - 0.05 < width_fraction / height_fraction < 4 / 3 + 0.05


def test_no_crop_is_a_perspective_only():
    images = torch.rand(2, 3, 32, 32)
    out = local_augment(images, _gen(), distortion=0.0, crop=False)
    torch.testing.assert_close(out, images, atol=1e-5, rtol=0)


@pytest.mark.parametrize("augment", AUGMENTS)
def test_gradient_reaches_images(augment):
    images = torch.rand(2, 3, 32, 32, requires_grad=True)
    augment(images, _gen()).sum().backward()
    assert images.grad is not None and images.grad.abs().sum() > 0


@pytest.mark.parametrize("augment", AUGMENTS)
def test_gradcheck(augment):
    images = torch.rand(1, 3, 10, 10, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: augment(x, _gen(5)), (images,), eps=1e-6, atol=1e-5)


@pytest.mark.parametrize("augment", AUGMENTS)
@pytest.mark.parametrize("bad", [torch.rand(3, 8, 8), torch.rand(1, 4, 8, 8), torch.zeros(1, 3, 8, 8, dtype=torch.uint8)])
def test_bad_images_raise(augment, bad):
    with pytest.raises(ConfigError):
        augment(bad, _gen())


def test_bad_generator_raises():
    with pytest.raises(ConfigError):
        global_augment(torch.rand(1, 3, 8, 8), 0)


def _torchvision_global(images, endpoints):
    """The oracle: torchvision's own perspective kernel, one image at a time.

    White fill as a zero-padded warp of (image - 1), then + 1: uncovered area becomes exactly
    white and a partly covered border pixel blends once (torchvision's fill path weights the
    image by its coverage twice).
    """
    from torchvision.transforms.v2 import functional as TF

    height, width = images.shape[-2:]
    start = [[0, 0], [width - 1, 0], [width - 1, height - 1], [0, height - 1]]
    return torch.stack([TF.perspective(image - 1, start, e.long().tolist()) + 1 for image, e in zip(images, endpoints)])


@pytest.mark.parametrize("augment", AUGMENTS)
def test_white_stays_white(augment):
    white = torch.ones(3, 3, 30, 30)
    torch.testing.assert_close(augment(white, _gen(2)), white, atol=1e-6, rtol=0)


def test_perspective_matches_torchvision():
    images = torch.rand(4, 3, 37, 45)
    generator = _gen(11)
    endpoints = perspective_endpoints(4, 37, 45, 0.5, _gen(11))
    out = global_augment(images, generator)
    torch.testing.assert_close(out, _torchvision_global(images, endpoints), atol=2e-4, rtol=0)


def test_local_crop_and_warp_match_torchvision():
    from torchvision.transforms.v2 import functional as TF

    images = torch.rand(3, 3, 40, 40)
    reference = _gen(12)
    boxes = crop_boxes(3, 40, 40, reference)
    endpoints = perspective_endpoints(3, 40, 40, 0.5, reference)
    crops = torch.stack([TF.resized_crop(image, *box.tolist(), [40, 40], antialias=False)
                         for image, box in zip(images, boxes)])
    expected = _torchvision_global(crops, endpoints)
    torch.testing.assert_close(local_augment(images, _gen(12)), expected, atol=2e-4, rtol=0)


def test_parameter_distributions():
    endpoints = perspective_endpoints(4000, 64, 80, 0.5, _gen(13))
    inward_x = torch.stack([endpoints[:, 0, 0], 79 - endpoints[:, 1, 0], 79 - endpoints[:, 2, 0], endpoints[:, 3, 0]])
    inward_y = torch.stack([endpoints[:, 0, 1], endpoints[:, 1, 1], 63 - endpoints[:, 2, 1], 63 - endpoints[:, 3, 1]])
    assert set(inward_x.unique().tolist()) == set(range(21)) and set(inward_y.unique().tolist()) == set(range(17))
    boxes = crop_boxes(4000, 64, 80, _gen(14))
    top, left, h, w = boxes.T
    area = (h * w).double() / (64 * 80)
    assert area.mean().item() == pytest.approx(CROP_AREA, rel=0.03)
    assert (top >= 0).all() and (left >= 0).all() and (top + h <= 64).all() and (left + w <= 80).all()
    ratio = w.double() / h.double()
    assert ratio.min() > 0.7 and ratio.max() < 1.4 and top.max() > 40 and left.max() > 50


# --- augment_views: one draw shared by every view (the stylize loop's) ----------------------------

@pytest.mark.parametrize("crop_scale", [1.0, 0.4, 0.1])
def test_one_draw_is_shared_by_all_views(crop_scale):
    view = torch.rand(1, 3, 48, 48)
    batch = torch.cat([view, view, view])
    for seed in range(6):
        out, draw = augment_views(batch, _gen(seed), crop_scale)
        assert torch.equal(out[0], out[1]) and torch.equal(out[1], out[2])
        # the same draw on a single view gives the same image: nothing depends on the batch
        single, again = augment_views(view, _gen(seed), crop_scale)
        assert again.crop == draw.crop and again.warped == draw.warped and torch.equal(again.endpoints, draw.endpoints)
        torch.testing.assert_close(single[0], out[0], atol=1e-6, rtol=0)


def test_shared_draw_matches_torchvision_view_by_view():
    from torchvision.transforms.v2 import functional as TF

    images = torch.rand(5, 3, 40, 40)
    for seed in range(8):
        out, draw = augment_views(images, _gen(seed), 0.1)
        top, left, height, width = draw.crop
        crops = torch.stack([TF.resized_crop(image, top, left, height, width, [40, 40], antialias=False)
                             for image in images])
        expected = _torchvision_global(crops, draw.endpoints.expand(5, 4, 2)) if draw.warped else crops
        torch.testing.assert_close(out, expected, atol=2e-4, rtol=0)


def test_whole_image_draw_is_an_identity_crop_and_warps_with_probability_point_eight():
    images = torch.rand(2, 3, 32, 32)
    generator = _gen(21)
    warped = 0
    for _ in range(1000):
        out, draw = augment_views(images, generator, 1.0)
        assert draw.crop == (0, 0, 32, 32)  # scale 1 keeps the whole image, as RandomResizedCrop(scale=(1, 1))
        if not draw.warped:
            assert torch.equal(out, images)
        warped += draw.warped
    assert PERSPECTIVE_PROBABILITY == 0.8
    assert 0.77 < warped / 1000 < 0.83  # binomial(1000, 0.8): sd 0.0126


@pytest.mark.parametrize("crop_scale", [0.1, 0.4, 0.9])
def test_crop_keeps_the_asked_fraction_of_the_area(crop_scale):
    generator = _gen(22)
    areas, ratios = [], []
    for _ in range(400):
        _, draw = augment_views(torch.rand(1, 3, 64, 64), generator, crop_scale)
        top, left, height, width = draw.crop
        assert top >= 0 and left >= 0 and top + height <= 64 and left + width <= 64
        areas.append(height * width / 64**2)
        ratios.append(width / height)
    if crop_scale <= 0.75:  # every aspect ratio in [3/4, 4/3] fits: the area is exact up to rounding
        assert max(abs(a - crop_scale) for a in areas) < 0.02
    else:  # some ratios do not fit and are redrawn; after ten misses the whole image is used
        assert all(a == pytest.approx(crop_scale, abs=0.02) or a == 1.0 for a in areas)
    assert min(ratios) > 0.7 and max(ratios) < 1.4


def test_shared_draw_gradcheck_and_errors():
    images = torch.rand(2, 3, 8, 8, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: augment_views(x, _gen(3), 0.5)[0], (images,))
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(ConfigError, match="fraction"):
            augment_views(torch.rand(1, 3, 8, 8), _gen(), bad)
    with pytest.raises(ConfigError):
        augment_views(torch.rand(3, 8, 8), _gen(), 0.5)


@pytest.mark.parametrize("height, width", [(10, 200), (200, 10), (64, 64)])
def test_a_crop_that_fits_no_drawn_ratio_falls_back_as_torchvision_does(height, width):
    """Whole-image crops of a very wide or tall image fit none of the 10 drawn ratios; the fallback is
    the central crop of the nearest ratio in range (torchvision's RandomResizedCrop.get_params)."""
    from torchvision.transforms import RandomResizedCrop

    from text2mesh.pipeline.train.augment import _shared_crop_box

    torch.manual_seed(0)
    expected = RandomResizedCrop.get_params(torch.zeros(3, height, width), scale=(1.0, 1.0), ratio=(3 / 4, 4 / 3))
    assert _shared_crop_box(height, width, 1.0, _gen()) == list(expected)
    top, left, h, w = _shared_crop_box(height, width, 1.0, _gen())
    assert 0 <= top and top + h <= height and 0 <= left and left + w <= width  # inside the image
