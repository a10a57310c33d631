"""render_reference, the scattering yardstick: every proximity level is one
masked convolution with the uncropped PSF that psf_stack gives for it, with
the render's defaults (accommodation 0, the eye's pupil, RGB for an eye's
colour image and mono for a camera, a step of 1/16 of a blur-diameter pixel)."""
import math

import pytest
import torch
import torch.nn.functional as F

from vrtorch import ArgumentError, ThinLens, Wavefront, psf_stack
from vrtorch.rendering.inputs import pixel_arcmin_for
from vrtorch.rendering.reference import render_reference
from vrtorch.rendering.settings import QUALITY

EYE = Wavefront.from_zernike({(2, 0): 0.4, (2, 2): 0.15}, pupil_mm=4.0)
FOV, H, W = 3.0, 14, 18


def image(C=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(1, C, H, W, generator=g, dtype=torch.float64)


def scattered(img, masks, psfs):
    """sum over levels of (image * mask) convolved with the level's PSF, borders reflected."""
    r = psfs[0].shape[-1] // 2
    C = img.shape[1]
    mode = "reflect" if r < min(H, W) else "replicate"
    out = 0
    for mask, psf in zip(masks, psfs):
        weight = psf.flip(-1, -2).expand(C, -1, -1)[:, None].to(img.dtype)
        layer = F.pad(img, (r,) * 4, mode=mode) * F.pad(mask, (r,) * 4, mode=mode)
        out = out + F.conv2d(F.pad(layer, (r,) * 4), weight, groups=C)[..., r:r + H, r:r + W]
    return out


def stack(optics, proximities, channels, **kw):
    return psf_stack(optics, proximities, pixel_arcmin_for(FOV, W), rays=QUALITY["draft"].rays, seed=0,
                     channels=channels, **kw)


def test_two_depths_are_two_masked_convolutions_with_the_eyes_rgb_psfs():
    img = image()
    depth = torch.full((1, 1, H, W), 0.5, dtype=torch.float64)
    depth[..., :, 9:] = 2.0
    result = render_reference(img, depth, EYE, fov_deg=FOV, quality="draft", proximity_step=0.5)
    psfs = stack(EYE, [0.5, 2.0], "rgb").psf
    masks = [(depth == 2.0).to(img.dtype), (depth == 0.5).to(img.dtype)]
    torch.testing.assert_close(result.image, scattered(img, masks, psfs), rtol=0, atol=1e-12)
    assert result.report.reference == {"levels": 2, "step_d": 0.5, "psf_size": psfs.shape[-1]}


def test_the_default_step_is_a_sixteenth_of_a_blur_diameter_pixel():
    img = image(C=1)
    pitch_mrad = 2 * math.tan(math.radians(FOV) / 2) / W * 1e3
    step = pitch_mrad / 4.0 / 16
    depth = 1 / (torch.tensor([0.5, 0.5 + 2.2 * step, 0.5 + 3.4 * step], dtype=torch.float64)
                 .repeat_interleave(6)[:W].expand(1, 1, H, W))
    ref = render_reference(img, depth.contiguous(), EYE, fov_deg=FOV, quality="draft").report.reference
    assert ref["step_d"] == pytest.approx(step, rel=1e-12)
    assert ref["levels"] == 3  # round(P / step): three levels, 2 and 3 steps past the first


def test_defaults_are_no_accommodation_and_the_eyes_own_pupil():
    img = image(C=1)
    depth = torch.full((1, 1, H, W), 1.0, dtype=torch.float64)
    got = render_reference(img, depth, EYE, fov_deg=FOV, quality="draft", proximity_step=0.5).image
    want = scattered(img, [torch.ones_like(depth)], stack(EYE, [1.0], "mono").psf)
    torch.testing.assert_close(got, want, rtol=0, atol=1e-12)
    # A smaller pupil and some accommodation are those of psf_stack.
    got = render_reference(img, depth, EYE, fov_deg=FOV, quality="draft", proximity_step=0.5,
                           pupil_mm=3.0, accommodation=0.5).image
    want = scattered(img, [torch.ones_like(depth)],
                     stack(EYE, [1.0], "mono", pupil_mm=3.0, accommodation=0.5).psf)
    torch.testing.assert_close(got, want, rtol=0, atol=1e-12)


def test_a_camera_blurs_every_channel_with_one_achromatic_psf():
    camera = ThinLens(50.0, 2.0, 2.0)
    img = image()
    depth = torch.full((1, 1, H, W), 1.0, dtype=torch.float64)
    got = render_reference(img, depth, camera, fov_deg=FOV, quality="draft", proximity_step=0.25).image
    psf = stack(camera, [1.0], "mono").psf
    assert psf.shape[1] == 1
    torch.testing.assert_close(got, scattered(img, [torch.ones_like(depth)], psf), rtol=0, atol=1e-12)
    # RGB PSFs of a camera differ by diffraction only: no chromatic aberration.
    got = render_reference(img, depth, camera, fov_deg=FOV, quality="draft", proximity_step=0.25,
                           channels="rgb").image
    want = scattered(img, [torch.ones_like(depth)], stack(camera, [1.0], "rgb").psf)
    torch.testing.assert_close(got, want, rtol=0, atol=1e-12)


def test_the_ray_seed_is_drawn_from_the_generator():
    img = image(C=1)
    depth = torch.full((1, 1, H, W), 1.0, dtype=torch.float64)
    seed = int(torch.randint(2 ** 31 - 1, (1,), generator=torch.Generator().manual_seed(5)))
    got = render_reference(img, depth, EYE, fov_deg=FOV, quality="draft", proximity_step=0.5,
                           generator=torch.Generator().manual_seed(5)).image
    want = psf_stack(EYE, [1.0], pixel_arcmin_for(FOV, W), rays=QUALITY["draft"].rays, seed=seed).psf
    torch.testing.assert_close(got, scattered(img, [torch.ones_like(depth)], want), rtol=0, atol=1e-12)


def test_float32_follows_the_input_and_agrees_with_float64():
    depth = torch.full((1, 1, H, W), 0.5, dtype=torch.float64)
    depth[..., 7:, :] = 1.0
    kw = dict(fov_deg=FOV, quality="draft", proximity_step=0.25)
    single = render_reference(image().float(), depth.float(), EYE, **kw).image
    double = render_reference(image(), depth, EYE, **kw).image
    assert single.dtype == torch.float32
    torch.testing.assert_close(single.double(), double, rtol=0, atol=1e-5)


def test_an_empty_batch_and_a_layered_quality_only():
    empty = render_reference(torch.zeros(0, 3, H, W), torch.ones(0, 1, H, W), EYE, fov_deg=FOV)
    assert empty.image.shape == (0, 3, H, W) and empty.report.reference["levels"] == 0
    assert empty.report.plan is None and empty.report.reference["step_d"] > 0
    with pytest.raises(ArgumentError, match="^quality: "):
        render_reference(image(), torch.ones(1, 1, H, W, dtype=torch.float64), EYE, fov_deg=FOV,
                         quality="reference")
