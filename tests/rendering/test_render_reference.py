"""render_reference, the scattering yardstick: every proximity level is one
masked convolution with the uncropped PSF that psf_stack gives for it, with
the render's defaults (accommodation 0, the eye's pupil, RGB for an eye's
colour image and mono for a camera, a step of 1/16 of a blur-diameter pixel)."""
import importlib
import math
from types import SimpleNamespace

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


def scattered(img, masks, psfs, h=H, w=W):
    """sum over levels of (image * mask) convolved with the level's PSF, borders
    reflected (replicated for PSFs as wide as the image)."""
    r = psfs[0].shape[-1] // 2
    C = img.shape[1]
    mode = "reflect" if r < min(h, w) else "replicate"
    out = 0
    for mask, psf in zip(masks, psfs):
        weight = psf.flip(-1, -2).expand(C, -1, -1)[:, None].to(img.dtype)
        layer = F.pad(img, (r,) * 4, mode=mode) * F.pad(mask, (r,) * 4, mode=mode)
        out = out + F.conv2d(F.pad(layer, (r,) * 4), weight, groups=C)[..., r:r + h, r:r + w]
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


reference_module = importlib.import_module("vrtorch.rendering.reference")


def test_levels_are_convolved_in_groups_that_fit_the_budget(monkeypatch):
    """Three levels, FFT-sized PSFs (a 1 arcmin pitch): each level its own kernel,
    and as many masked frames per call as fit memory_bytes (4 frames' worth each)."""
    fov, w = 0.5, 30
    img = torch.rand(1, 1, 24, w, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    depth = torch.full((1, 1, 24, w), 1.0, dtype=torch.float64)
    depth[..., 8:16, :] = 0.5
    depth[..., 16:, :] = 1 / 3
    calls = []
    convolve = reference_module.convolve_jobs
    monkeypatch.setattr(reference_module, "convolve_jobs",
                        lambda jobs, **kw: calls.append((len(jobs), kw)) or convolve(jobs, **kw))
    kw = dict(fov_deg=fov, quality="draft", proximity_step=1.0, channels="mono")
    one = render_reference(img, depth, EYE, **kw)
    r = one.report.reference["psf_size"] // 2
    assert r > 3  # FFT path
    frame = (24 + 2 * r) * (w + 2 * r) * 8 * 4  # masked frame, spectrum, result: 4 frames of float64
    assert calls == [(3, dict(memory_bytes=1 << 30))]
    calls.clear()
    split = render_reference(img, depth, EYE, memory_bytes=2 * frame, **kw)
    assert calls == [(2, dict(memory_bytes=2 * frame)), (1, dict(memory_bytes=2 * frame))]
    calls.clear()
    render_reference(img, depth, EYE, memory_bytes=1, **kw)
    assert [n for n, _ in calls] == [1, 1, 1]
    torch.testing.assert_close(split.image, one.image, rtol=0, atol=1e-12)
    pitch = pixel_arcmin_for(fov, w)
    psfs = psf_stack(EYE, [1.0, 2.0, 3.0], pitch, rays=QUALITY["draft"].rays, seed=0).psf
    masks = [(depth == d).to(img.dtype) for d in (1.0, 0.5, 1 / 3)]
    torch.testing.assert_close(one.image, scattered(img, masks, psfs, 24, w), rtol=0, atol=1e-12)


def test_psfs_as_wide_as_the_image_extend_it_by_replication():
    fov, h, w = 1.5, 20, 60
    img = torch.rand(1, 1, h, w, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    depth = torch.full((1, 1, h, w), 0.15, dtype=torch.float64)  # 6.7 D: a PSF taller than the image
    got = render_reference(img, depth, EYE, fov_deg=fov, quality="draft", proximity_step=0.5)
    r = got.report.reference["psf_size"] // 2
    assert h <= r < w
    psf = psf_stack(EYE, [float(torch.round(1 / depth[0, 0, 0, 0] / 0.5)) * 0.5], pixel_arcmin_for(fov, w),
                    rays=QUALITY["draft"].rays, seed=0).psf
    torch.testing.assert_close(got.image, scattered(img, [torch.ones_like(depth)], psf, h, w), rtol=0, atol=1e-12)
    # An image exactly as tall as the radius (the PSF depends on the width only) cannot be
    # reflected either.
    img = torch.rand(1, 1, r, w, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    depth = torch.full((1, 1, r, w), 0.15, dtype=torch.float64)
    got = render_reference(img, depth, EYE, fov_deg=fov, quality="draft", proximity_step=0.5)
    assert got.report.reference["psf_size"] == 2 * r + 1
    want = scattered(img, [torch.ones_like(depth)], psf, r, w)
    torch.testing.assert_close(got.image, want, rtol=0, atol=1e-12)


def test_the_report_gives_the_whole_time(monkeypatch):
    ticks = iter(range(10, 100))
    monkeypatch.setattr(reference_module, "time", SimpleNamespace(perf_counter=lambda: float(next(ticks))))
    depth = torch.full((1, 1, H, W), 1.0, dtype=torch.float64)
    report = render_reference(image(C=1), depth, EYE, fov_deg=FOV, quality="draft").report
    assert report.total_seconds == 1.0  # clock read at the start and at the end


def test_the_wave_method_is_psf_stacks():
    img = image(C=1)[..., :8, :10]
    depth = torch.full((1, 1, 8, 10), 1.0, dtype=torch.float64)
    got = render_reference(img, depth, EYE, fov_deg=FOV, quality="draft", proximity_step=0.5,
                           method="wave").image
    want = psf_stack(EYE, [1.0], pixel_arcmin_for(FOV, 10), method="wave").psf
    torch.testing.assert_close(got, scattered(img, [torch.ones_like(depth)], want, 8, 10), rtol=0, atol=1e-12)


def test_a_float64_depth_map_is_read_in_the_images_dtype():
    """1 / z = 0.75 - 1e-9 D is level 1 of 0.5 D steps in float64 but 0.75, a tie rounded to
    level 2, in float32: a float32 image renders as with the float32 copy of its depth map."""
    img = image(C=1).float()
    depth = torch.full((1, 1, H, W), 1 / (0.75 - 1e-9), dtype=torch.float64)
    kw = dict(fov_deg=FOV, quality="draft", proximity_step=0.5)
    assert torch.equal(render_reference(img, depth, EYE, **kw).image,
                       render_reference(img, depth.float(), EYE, **kw).image)
    assert not torch.equal(render_reference(img, depth.float(), EYE, **kw).image,
                           render_reference(img.double(), depth, EYE, **kw).image.float())
