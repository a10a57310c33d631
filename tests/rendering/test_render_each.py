"""render with one eye per image: each image as it renders alone."""
import math

import pytest
import torch

from vrtorch import ArgumentError, PSFCache, ThinLens, Wavefront, psf_stack, random_eye, render


def _scene(B=3, H=40, W=48, dtype=torch.float64):
    g = torch.Generator().manual_seed(0)
    image = torch.rand(B, 3, H, W, generator=g, dtype=dtype)
    depth = torch.full((B, 1, H, W), 2.0, dtype=dtype)
    depth[:, :, :, W // 2:] = 0.4  # a depth jump: occlusion work
    depth[1] = math.inf
    return image, depth


def _optics(dtype=torch.float64):
    return [random_eye(torch.Generator().manual_seed(1), pupil_mm=5.0, dtype=dtype),
            Wavefront.from_refraction(-1.0, pupil_mm=3.0).to(dtype=dtype),
            ThinLens(50.0, 2.8, focus_m=1.0)]


@pytest.mark.parametrize("dtype,pupil_mm", [(torch.float64, None), (torch.float32, None), (torch.float64, 3.0)])
def test_one_eye_per_image_equals_rendering_each_alone(dtype, pupil_mm):
    image, depth = _scene(dtype=dtype)
    before = image.clone()
    optics = _optics(dtype)
    kw = dict(fov_deg=6.0, quality="draft", accommodation=0.5, pupil_mm=pupil_mm)
    got = render(image, depth, optics, **kw)
    assert torch.equal(image, before)
    assert isinstance(got.report, list) and len(got.report) == 3
    for b, o in enumerate(optics):
        alone = render(image[b:b + 1], depth[b:b + 1], o, **kw)
        assert torch.equal(got.image[b:b + 1], alone.image)
        assert str(got.report[b].plan) == str(alone.report.plan)


def test_one_eye_per_image_through_a_cache_and_with_prepared_stacks():
    image, depth = _scene()
    optics = _optics()
    kw = dict(fov_deg=6.0, quality="draft")
    cache = PSFCache()
    first = render(image, depth, optics, psf_cache=cache, **kw)
    second = render(image, depth, optics, psf_cache=cache, **kw)
    assert torch.equal(first.image, second.image)
    assert all(r.psf_cached for r in second.report) and not any(r.psf_cached for r in first.report)
    # Prepared stacks, one per image, mixed with an eye.
    pitch = first.report[0].plan.pixel_arcmin
    stack = psf_stack(optics[1], [0.0, 0.5, 1.0, 1.5, 2.0, 2.5], pitch, rays=20_000)
    mixed = render(image[:2], depth[:2], [optics[0], stack], fov_deg=6.0, quality="draft")
    assert torch.equal(mixed.image[1:], render(image[1:2], depth[1:2], stack, fov_deg=6.0,
                                               quality="draft").image)


def test_one_eye_per_image_needs_one_optics_per_image():
    image, depth = _scene()
    with pytest.raises(ArgumentError, match=r"one optics per image \(3\), got 2"):
        render(image, depth, _optics()[:2], fov_deg=6.0)


def test_one_eye_per_image_with_its_own_focus_and_one_ray_seed():
    image, depth = _scene()
    optics = _optics()[:2]
    g = torch.Generator().manual_seed(4)
    got = render(image[:2], depth[:2], optics, fov_deg=6.0, quality="draft", accommodation=[0.0, 1.5],
                 generator=g)
    seeds = {r.plan.psf_request.seed for r in got.report}
    assert len(seeds) == 1 and seeds != {0}
    for b, acc in enumerate((0.0, 1.5)):
        assert got.report[b].plan.accommodation == acc
    with pytest.raises(ArgumentError, match="one per image"):
        render(image[:2], depth[:2], optics, fov_deg=6.0, accommodation=[0.0])


def test_an_empty_batch_with_no_optics_is_an_empty_image():
    image, depth = _scene()
    got = render(image[:0], depth[:0], [], fov_deg=6.0)
    assert got.image.shape == (0, 3, 40, 48) and got.report == []


def test_eyes_with_gradients_take_the_pupil_asked_for():
    """Coefficients that require gradients are built live, per eye, at ``pupil_mm``:
    the same pixels as each eye alone, and not those of the measured pupil."""
    image, depth = _scene(B=2)
    leaves = [torch.tensor([0.0, 0.0, 0.0, 0.0, 0.6, 0.1], dtype=torch.float64, requires_grad=True),
              torch.tensor([0.0, 0.0, 0.0, 0.1, -0.4, 0.0], dtype=torch.float64, requires_grad=True)]
    eyes = [Wavefront(leaves[0], 6.0), Wavefront(leaves[1], 5.0)]
    kw = dict(fov_deg=6.0, quality="draft", pupil_mm=3.0)
    got = render(image, depth, eyes, **kw).image
    for b, eye in enumerate(eyes):
        alone = render(image[b:b + 1], depth[b:b + 1], eye, **kw).image
        torch.testing.assert_close(got[b:b + 1], alone, rtol=0, atol=1e-12)
        full = render(image[b:b + 1], depth[b:b + 1], eye, fov_deg=6.0, quality="draft").image
        assert float((full - alone).detach().abs().max()) > 1e-3
    got.sum().backward()
    assert all(c.grad is not None and bool(c.grad.abs().sum() > 0) for c in leaves)
