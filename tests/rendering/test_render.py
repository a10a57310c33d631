"""render(): layered depth blur against single convolutions, the reference and closed forms."""
import math

import pytest
import torch
import torch.nn.functional as F

from vrtorch import ArgumentError, PSFCache, ShapeError, ThinLens, Wavefront, psf_stack
from vrtorch.rendering import render
from vrtorch.rendering.inputs import pixel_arcmin_for
from vrtorch.rendering.settings import QUALITY
from vrtorch.rendering.reference import render_reference
from vrtorch.psf.stack import ARCMIN_RAD

FOV = 10.0


def textured(B=1, C=3, H=64, W=80, seed=0, dtype=torch.float32):
    g = torch.Generator().manual_seed(seed)
    img = torch.rand(B, C, H, W, generator=g, dtype=torch.float64)
    return F.avg_pool2d(img, 3, 1, 1).to(dtype)


def blocky_depth(B=1, H=64, W=80, seed=1, near=0.3, far=8.0):
    """Random rectangles of depth, occlusions everywhere, sky in places."""
    g = torch.Generator().manual_seed(seed)
    d = torch.full((B, 1, H, W), float("inf"))
    for b in range(B):
        for _ in range(12):
            y0, x0 = (int(v) for v in torch.randint(0, min(H, W) - 8, (2,), generator=g))
            h, w = (int(v) for v in torch.randint(6, 30, (2,), generator=g))
            z = near + (far - near) * float(torch.rand(1, generator=g))
            d[b, 0, y0:y0 + h, x0:x0 + w] = z
    return d


def convolve_reflect(image, psf):
    """Plain convolution (flipped kernel) with reflected borders, one PSF per channel or shared."""
    k = psf.shape[-1]
    C = image.shape[1]
    weight = psf.flip(-1, -2).expand(C, k, k)[:, None].to(image.dtype)
    return F.conv2d(F.pad(image, (k // 2,) * 4, mode="reflect"), weight, groups=C)


def test_single_depth_is_one_convolution():
    eye = Wavefront.from_refraction(-1.0, -0.5, 20, pupil_mm=5.0)
    img = textured(dtype=torch.float64)
    stack = psf_stack(eye, [0.25], pixel_arcmin_for(FOV, img.shape[-1]), rays=40_000)
    depth = torch.full((1, 1, 64, 80), 4.0, dtype=torch.float64)  # 0.25 D
    out = render(img, depth, stack, fov_deg=FOV).image
    want = convolve_reflect(img, stack.crop(QUALITY["default"].crop_energy).psf[0, 0])
    assert torch.allclose(out, want, atol=1e-10)


@pytest.mark.parametrize("assignment", ["soft", "hard"])
@pytest.mark.parametrize("channels", ["mono", "rgb"])
def test_uniform_scene_stays_uniform_for_any_depth_map(assignment, channels):
    eye = Wavefront.from_zernike({(2, 0): 1.0, (3, 1): 0.3}, pupil_mm=5.0)
    img = torch.full((1, 3, 64, 80), 0.37)
    depth = blocky_depth()
    out = render(img, depth, eye, fov_deg=FOV, assignment=assignment, channels=channels,
                 quality="draft").image
    assert float((out - 0.37).abs().max()) < 1e-4  # no halos, bands or dark borders


def test_myope_sees_near_sharp_and_far_blurred():
    """-3 D myope, no accommodation: 33 cm is sharp, 6 m is blurred (PHYSICS.md)."""
    eye = Wavefront.from_refraction(-3.0, pupil_mm=5.0)
    img = textured(H=64, W=96)
    depth = torch.full((1, 1, 64, 96), 6.0)
    depth[..., :, :48] = 1 / 3
    out = render(img, depth, eye, fov_deg=FOV, channels="mono").image
    near_err = float((out - img)[..., 8:-8, 8:40].abs().mean())
    far_err = float((out - img)[..., 8:-8, 56:-8].abs().mean())
    assert near_err < 0.005 < 0.05 < far_err


@pytest.mark.slow  # a render_reference at 1/16-layer steps
def test_fast_path_matches_reference_on_occlusion_free_scene():
    """Stated error of render() against render_reference on a smooth depth ramp:
    mean |error| < 0.004 and max < 0.04 at default quality; 'high' is better."""
    img = textured(H=64, W=96)
    depth = (1.0 / torch.linspace(0.2, 2.5, 96)).expand(1, 1, 64, 96).contiguous()
    eye = Wavefront.from_refraction(-0.5, -0.5, 30, pupil_mm=5.0)
    ref = render_reference(img, depth, eye, fov_deg=FOV).image
    err = {q: (render(img, depth, eye, fov_deg=FOV, quality=q).image - ref).abs() for q in ("default", "high")}
    assert float(err["default"].mean()) < 0.004 and float(err["default"].max()) < 0.04
    assert float(err["high"].mean()) < float(err["default"].mean())


def test_soft_assignment_removes_banding():
    img = textured(H=48, W=96)
    depth = (1.0 / torch.linspace(0.2, 2.5, 96)).expand(1, 1, 48, 96).contiguous()
    eye = Wavefront.from_refraction(-0.5, pupil_mm=5.0)
    ref = render_reference(img, depth, eye, fov_deg=FOV, channels="mono").image
    err = {a: float((render(img, depth, eye, fov_deg=FOV, assignment=a, channels="mono",
                            layer_spacing=0.5).image - ref).abs().mean()) for a in ("soft", "hard")}
    assert err["soft"] < 0.7 * err["hard"]


def test_mean_is_conserved():
    img = textured(H=64, W=96)
    depth = (1.0 / torch.linspace(0.2, 2.5, 96)).expand(1, 1, 64, 96).contiguous()
    eye = Wavefront.from_zernike({(2, 0): 1.0, (3, -1): 0.2}, pupil_mm=5.0)
    out = render(img, depth, eye, fov_deg=FOV).image
    assert float(out.mean()) == pytest.approx(float(img.mean()), rel=5e-3)
    assert torch.allclose(out.mean((-2, -1)), img.mean((-2, -1)), rtol=1e-2)


def test_batched_equals_one_by_one():
    eye = Wavefront.from_refraction(-1.0, pupil_mm=4.0)
    img = textured(B=3)
    depth = blocky_depth(B=3)
    both = render(img, depth, eye, fov_deg=FOV, quality="draft").image
    for b in range(3):
        one = render(img[b:b + 1], depth[b:b + 1], eye, fov_deg=FOV, quality="draft").image
        assert torch.allclose(both[b:b + 1], one, atol=1e-6)


@pytest.mark.parametrize("assignment", ["soft", "hard"])
def test_a_batch_of_every_kind_of_depth_equals_each_image_alone(assignment):
    """One eye for a batch whose images take each path of execute: a plane (with
    hard layers on one layer: its colour convolved alone), a tilted plane (layers
    that add), a depth jump (slabs, fill and 'over'), then another plane: each as
    it renders alone."""
    eye = Wavefront.from_refraction(-1.0, pupil_mm=4.0)
    img = textured(B=4, H=48, W=64)
    depth = torch.empty(4, 1, 48, 64)
    depth[0] = math.inf
    depth[1] = 1.0 / torch.linspace(0.2, 1.6, 64)  # continuous: no jump
    depth[2] = blocky_depth(H=48, W=64)[0]
    depth[3] = 0.5
    kw = dict(fov_deg=FOV, quality="draft", assignment=assignment)
    both = render(img, depth, eye, **kw)
    for b in range(4):
        one = render(img[b:b + 1], depth[b:b + 1], eye, **kw)
        torch.testing.assert_close(both.image[b:b + 1], one.image, rtol=0, atol=1e-6)
    assert [bool(x) for x in both.report.plan.occlusion] == [False, False, True, False]
    planes = [sum(b in layer.images for layer in both.report.plan.layers) for b in (0, 3)]
    assert planes == ([1, 1] if assignment == "hard" else [2, 2])


def test_float32_close_to_float64_and_dtype_follows_input():
    eye = Wavefront.from_refraction(-1.0, -0.5, 10, pupil_mm=4.0)
    img = textured(dtype=torch.float64)
    depth = blocky_depth().double()
    a = render(img, depth, eye, fov_deg=FOV, quality="draft").image
    b = render(img.float(), depth.float(), eye, fov_deg=FOV, quality="draft").image
    assert a.dtype == torch.float64 and b.dtype == torch.float32
    assert float((a - b.double()).abs().max()) < 1e-4


def test_input_is_never_modified():
    img, depth = textured(), blocky_depth()
    img0, depth0 = img.clone(), depth.clone()
    render(img, depth, Wavefront.from_refraction(-2.0, pupil_mm=5.0), fov_deg=FOV, quality="draft")
    assert torch.equal(img, img0) and torch.equal(depth, depth0)


@pytest.mark.parametrize("distance_m", [0.4, 0.25])
def test_thin_lens_point_matches_circle_of_confusion(distance_m):
    """50 mm f/2 focused at 0.3 m (sensor at v = 60 mm, 1.2 f) on a 129-pixel sensor
    of 0.04 mm pixels, rendered at the camera's own field: a point at 0.4 m (0.25 m)
    blurs to the textbook a f |S2 - S1| / (S2 (S1 - f)) = 1.25 mm (1.00 mm), i.e.
    31.25 (25) pixels; an f-based sensor would give 1.042 mm (0.833 mm)."""
    W = H = 129
    pixel_mm = 0.04
    cam = ThinLens(50.0, 2.0, focus_m=0.3, sensor_width_mm=W * pixel_mm)
    s1, s2 = 300.0, distance_m * 1e3
    want_mm = cam.aperture_mm * 50.0 * abs(s2 - s1) / (s2 * (s1 - 50.0))
    assert cam.coc_mm(distance_m) == pytest.approx(want_mm, rel=1e-12)
    img = torch.zeros(1, 1, H, W, dtype=torch.float64)
    img[..., H // 2, W // 2] = 1.0
    depth = torch.full((1, 1, H, W), distance_m, dtype=torch.float64)
    out = render(img, depth, cam, fov_deg=cam.fov_deg, quality="high").image[0, 0]
    yy, xx = torch.meshgrid(torch.arange(H) - H // 2, torch.arange(W) - W // 2, indexing="ij")
    r2 = float((out * (xx.double() ** 2 + yy.double() ** 2)).sum() / out.sum())
    diameter_px = 2 * math.sqrt(2 * r2)  # uniform disk: <r^2> = R^2 / 2
    assert diameter_px == pytest.approx(want_mm / pixel_mm, rel=0.01)


def test_in_focus_layers_are_copies_and_report_is_readable():
    eye = Wavefront.from_refraction(-2.0, pupil_mm=4.0)  # far point 0.5 m: an exact layer
    img = textured()
    depth = torch.full((1, 1, 64, 80), 0.5)
    depth[..., :, 40:] = 3.0
    res = render(img, depth, eye, fov_deg=FOV, channels="mono")
    paths = {round(layer.proximity, 6): layer.path for layer in res.report.layers}
    assert paths[2.0] == "copy"
    assert torch.allclose(res.image[..., 8:-8, 4:30], img[..., 8:-8, 4:30], atol=1e-6)
    assert res.report.count("fft") + res.report.count("direct") >= 1
    text = str(res.report)
    assert "proximity D" in text and "copy" in text and "total" in text


def test_psfs_are_reused_across_calls_and_refocus():
    eye = Wavefront.from_zernike({(2, 0): 0.3, (3, 1): 0.1}, pupil_mm=4.0)
    img, depth = textured(), blocky_depth(near=0.5, far=4.0)
    cache = PSFCache()
    first = render(img, depth, eye, fov_deg=FOV, quality="draft", psf_cache=cache)
    again = render(img, depth, eye, fov_deg=FOV, quality="draft", psf_cache=cache)
    assert not first.report.psf_cached and first.report.psf_slices[0] == 0
    assert again.report.psf_cached and torch.equal(first.image, again.image)
    # Refocusing moves the layer grid with the far point: every layer's PSF is one
    # the cache holds (its defocus from the far point is k * spacing), none is built.
    near = render(img, depth, eye, fov_deg=FOV, quality="draft", accommodation=1.0, psf_cache=cache)
    hits, built = near.report.psf_slices
    assert built < hits, near.report.psf_slices
    # ... and the warm result equals a cold one exactly (slices do not depend on their batch).
    cold = render(img, depth, eye, fov_deg=FOV, quality="draft", accommodation=1.0)
    assert torch.equal(near.image, cold.image)


def test_empty_layers_are_not_built():
    eye = Wavefront.from_refraction(-1.0, pupil_mm=4.0)
    depth = torch.full((1, 1, 64, 80), 0.25)
    depth[..., :, 40:] = 4.0  # 4 D and 0.25 D: nothing in between
    res = render(textured(), depth, eye, fov_deg=FOV, channels="mono", assignment="hard")
    assert len(res.report.layers) == 2
    assert all(layer.pixels > 0 for layer in res.report.layers)


@pytest.mark.parametrize("value,match", [(0.0, "1 pixels that are zero"), (-1.0, "negative"),
                                         (float("nan"), "row 5, column 7")])
def test_bad_depth_says_how_many_and_where(value, match):
    depth = torch.full((1, 1, 64, 80), 2.0)
    depth[0, 0, 5, 7] = value
    with pytest.raises(ArgumentError, match=match):
        render(textured(), depth, Wavefront.from_refraction(-1.0, pupil_mm=4.0), fov_deg=FOV)


def test_bad_inputs_are_clear_errors():
    eye = Wavefront.from_refraction(-1.0, pupil_mm=4.0)
    img, depth = textured(), blocky_depth()
    with pytest.raises(ShapeError, match=r"depth_m: expected shape \(1, 1, 64, 80\)"):
        render(img, depth[..., :10], eye, fov_deg=FOV)
    with pytest.raises(ShapeError, match=r"image: expected shape \(B, C, H, W\)"):
        render(img[0], depth, eye, fov_deg=FOV)
    with pytest.raises(ArgumentError, match="expected float32 or float64"):
        render((img * 255).to(torch.uint8), depth, eye, fov_deg=FOV)
    with pytest.raises(ArgumentError, match="quality: expected one of"):
        render(img, depth, eye, fov_deg=FOV, quality="ultra")
    with pytest.raises(ArgumentError, match="fov_deg: expected a value in"):
        render(img, depth, eye, fov_deg=0.0)
    stack = psf_stack(eye, [0.0, 0.5], 1.0, rays=1000)
    with pytest.raises(ArgumentError, match="sampled at 1 arcmin/px"):
        render(img, depth, stack, fov_deg=FOV)
    stack = psf_stack(eye, [0.0, 0.5], pixel_arcmin_for(FOV, 80), rays=1000)
    with pytest.raises(ArgumentError, match="covers proximities 0..0.5 D"):
        render(img, depth, stack, fov_deg=FOV)


def test_wide_psfs_on_a_coarser_grid_stay_close_to_full_resolution():
    """Kernels of radius >= 2 lowres_radius go through a 2^l coarser grid; the
    error against full resolution falls as the coarse kernel keeps more pixels."""
    from vrtorch.rendering.convolve import ConvJob, convolve_jobs, shrink_kernel

    eye = Wavefront.from_zernike({(3, 1): 0.2}, pupil_mm=5.0)
    psf = psf_stack(eye, [4.0], 1.0, rays=250_000).psf[0]  # radius 41 px
    g = torch.Generator().manual_seed(0)
    data = F.avg_pool2d(torch.rand(1, 2, 160, 200, generator=g, dtype=torch.float64), 5, 1, 2)[0]
    full = convolve_jobs([ConvJob(data, psf, 0)])[0]
    inner = (slice(None), slice(40, -40), slice(40, -40))
    peak = float(full.out[inner].max())
    errors = {}
    for lowres, path in ((8, "fft/4"), (16, "fft/2")):
        job = convolve_jobs([ConvJob(data, psf, 0)], lowres_radius=lowres)[0]
        assert full.path == "fft" and job.path == path
        errors[lowres] = float((job.out - full.out)[inner].abs().max()) / peak
    assert errors[16] < 0.003 and errors[8] < 0.01 and errors[16] < errors[8]
    small = shrink_kernel(psf, 4)
    assert small.shape[-1] % 2 == 1 and torch.allclose(small.sum((-2, -1)), psf.sum((-2, -1)))

    def centroid_x(k):  # the chief ray stays on the centre pixel: centroids scale by 1/f
        x = torch.arange(k.shape[-1], dtype=k.dtype) - k.shape[-1] // 2
        return float((k.sum(-2) * x).sum(-1) / k.sum((-2, -1)))
    assert centroid_x(small[0]) == pytest.approx(centroid_x(psf[0]) / 4, abs=1e-9)


@pytest.mark.slow  # several renders against a fine reference
def test_thinner_layers_converge_on_continuous_surfaces():
    """A slanted plane has no depth jump: its layers add instead of hiding one
    another, so the error against the exact scatter falls as the layers get
    thinner; the default keeps at most 16 layers over the scene."""
    H, W = 64, 128
    img = textured(H=H, W=W)
    depth = (1 / torch.linspace(0.2, 3.2, W)).expand(1, 1, H, W).contiguous()
    eye = Wavefront.from_zernike({(3, 1): 0.05}, pupil_mm=5.7)
    ref = render_reference(img, depth, eye, fov_deg=6.0, channels="mono").image
    err, layers = {}, {}
    for name, spacing in (("coarse", 0.8), ("default", None), ("fine", 3.0 / 64)):
        r = render(img, depth, eye, fov_deg=6.0, channels="mono", layer_spacing=spacing)
        err[name] = float((r.image - ref).abs()[..., 16:-16, 16:-16].mean())
        layers[name] = len(r.report.layers)
    assert layers["default"] <= 17 < layers["fine"]
    assert err["fine"] <= err["default"] < err["coarse"]
    assert err["default"] < 2e-3


def test_empty_batch_and_tiny_images():
    eye = Wavefront.from_refraction(-1.0, pupil_mm=4.0)
    empty = render(torch.zeros(0, 3, 32, 32), torch.ones(0, 1, 32, 32), eye, fov_deg=FOV)
    assert empty.image.shape == (0, 3, 32, 32) and empty.report.batch == 0
    for H, W in ((2, 3), (1, 1)):  # huge pixels: one layer, a copy or a tiny kernel
        img = torch.rand(1, 1, H, W, generator=torch.Generator().manual_seed(H))
        out = render(img, torch.full((1, 1, H, W), 0.5), eye, fov_deg=FOV, quality="draft").image
        assert out.shape == img.shape and torch.isfinite(out).all()
        assert float(out.mean()) == pytest.approx(float(img.mean()), rel=0.05)
    with pytest.raises(ArgumentError, match="layer_spacing: expected a value in"):
        render(textured(), blocky_depth(), eye, fov_deg=FOV, layer_spacing=50.0)
