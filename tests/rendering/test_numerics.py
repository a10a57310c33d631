"""render() at the edges of its numbers: HDR and the float32 limit, float32 against
float64, negative lobes after FFT convolution, determinism, memory-budget chunks,
PSFs wider than the image, depths at the edges, tiny and large pupils.

The same cases, larger, are rows of ``scripts/stress_numerics.py``
(vrtorch.bench.stress); the bounds and their reasons are stated there.
"""
import math
from unittest import mock

import pytest
import torch

from vrtorch import ArgumentError, Plane, Wavefront, render, render_planes_reference, render_reference
from vrtorch.bench import stress
from vrtorch.psf.build import PSFTooWideError
from vrtorch.psf.stack import ARCMIN_RAD
from vrtorch.rendering import convolve

EPS32 = torch.finfo(torch.float32).eps
FMAX32 = torch.finfo(torch.float32).max
EYE = Wavefront.from_refraction(-3.0, -0.5, 20, pupil_mm=5.0)
KW = dict(fov_deg=4.0, quality="draft", channels="mono")  # 4-18 px PSFs, FFT paths


def test_image_at_the_float32_maximum_renders_finite():
    """The HDR guard scaled by 2^floor(log2(peak)) computed in float32, which rounds
    up to 2^128 near the maximum: the image was divided by inf and came back NaN.
    Now the output is finite and equals the unit-peak render scaled up, within the
    rounding of one multiplication."""
    img, depth = stress.texture(H=32, W=40), stress.blocks(H=32, W=40)
    unit = img / img.max()
    base = render(unit, depth, EYE, **KW).image
    out = render(unit * FMAX32, depth, EYE, **KW).image
    assert bool(torch.isfinite(out).all())
    assert float((out / FMAX32 - base).abs().max()) <= 2 * EPS32


def test_uniform_image_at_the_float32_maximum_stays_finite():
    """Blurring a flat image at the largest float32 can round a pixel a hair above
    it; the result is held at the largest finite value, never inf."""
    img = torch.full((1, 1, 24, 24), FMAX32)
    depth = torch.full((1, 1, 24, 24), 0.5)
    out = render(img, depth, EYE, **KW).image
    assert bool(torch.isfinite(out).all())
    assert float(out.min()) >= FMAX32 * (1 - 4 * EPS32)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_uniform_rgb_image_at_plus_or_minus_the_float32_maximum_stays_finite(sign):
    """With a PSF per colour channel a flat image at +-max rounds a pixel a hair
    past it (measured with this eye): held at +-max, never +-inf."""
    img = torch.full((1, 3, 24, 24), sign * FMAX32)
    depth = torch.full((1, 1, 24, 24), 0.5)
    out = render(img, depth, Wavefront.from_refraction(-1.0, pupil_mm=3.0), fov_deg=4.0,
                 quality="draft").image
    assert bool(torch.isfinite(out).all())
    assert float(out.abs().min()) >= FMAX32 * (1 - 4 * EPS32)


@pytest.mark.parametrize("scale", [2.0 ** 100, FMAX32 / 4, 2.0 ** -120])
def test_reference_render_has_the_same_guard(scale):
    """render_reference (the slow truth) overflowed in its FFT sums near the float32
    maximum (inf and NaN at a peak of max / 4) and rounded subnormals below
    2^-120; it now works at a power-of-two scale too. (Its output is not a mean
    of the input: overlapping scatters can exceed the input's peak, so at the
    maximum itself a true overflow is inf.)"""
    img, depth = stress.texture(H=24, W=32), stress.blocks(H=24, W=32)
    unit = img / img.max()
    kw = dict(fov_deg=4.0, channels="mono")
    base = render_reference(unit, depth, EYE, **kw).image
    out = render_reference(unit * scale, depth, EYE, **kw).image
    assert bool(torch.isfinite(out).all())
    if math.frexp(scale)[0] == 0.5:  # powers of two: bitwise
        assert torch.equal(out / scale, base)
    else:
        assert float((out / scale - base).abs().max()) <= 32 * EPS32


@pytest.mark.parametrize("scale", [2.0 ** 100, FMAX32 / 2, 2.0 ** -120])
def test_layered_truth_has_the_same_guard(scale):
    """render_planes_reference summed a ray-weighted colour per sample, which
    overflowed to inf for textures near the float32 maximum (and went subnormal
    below 2^-120); it now works at a power-of-two scale like render."""
    g = torch.Generator().manual_seed(0)
    colour = torch.rand(1, 40, 40, generator=g)
    colour = colour / colour.max()
    alpha = torch.zeros(40, 40)
    alpha[:, :20] = 1.0
    eye = Wavefront.from_refraction(-1.0, pupil_mm=4.0)
    kw = dict(fov_deg=4.0, width=24, height=24, samples=256, channels="mono")

    def truth(k):
        return render_planes_reference([Plane(0.5, colour * k, alpha), Plane(2.0, colour.flip(-1) * k)],
                                       eye, **kw)

    base, out = truth(1.0), truth(scale)
    assert bool(torch.isfinite(out.image).all() and torch.isfinite(out.noise).all())
    if math.frexp(scale)[0] == 0.5:  # powers of two: bitwise (the noise, ~1e-3 of the image,
        assert torch.equal(out.image / scale, base.image)  # is itself subnormal at 2^-120)
        assert scale < 1 or torch.equal(out.noise / scale, base.noise)
    else:
        assert float((out.image / scale - base.image).abs().max()) <= 32 * EPS32


@pytest.mark.slow  # a render per gain
@pytest.mark.parametrize("exponent", [20, 60, 100, 126, -60, -100, -120])
def test_power_of_two_gain_is_exact(exponent):
    """render(2^e img) == 2^e render(img) bit for bit: scaling by a power of two is
    exact in every operation of the pipeline, with and without the guard (which
    engages above 2^60 and below 2^-60). Without the guard below, products of a
    2^-120 image with PSF weights fell into float32's subnormal range and lost
    bits (7 ulps at 2^-126)."""
    img, depth = stress.texture(H=32, W=40), stress.blocks(H=32, W=40)
    base = render(img, depth, EYE, **KW).image
    k = 2.0 ** exponent
    assert torch.equal(render(img * k, depth, EYE, **KW).image / k, base)


def test_hdr_gain_is_linear_within_rounding():
    """A gain of 1e6 (not a power of two) rounds differently, within a few ulps of
    the peak per FFT and composite step (measured 3.4 eps): 16 eps."""
    img, depth = stress.texture(H=32, W=40), stress.blocks(H=32, W=40)
    base = render(img, depth, EYE, **KW).image
    out = render(img * 1e6, depth, EYE, **KW).image
    assert float((out / 1e6 - base).abs().max()) <= 16 * EPS32 * float(base.max())


def test_negative_lobe_is_never_positive():
    """A flat grey scene has no negative value anywhere: the report said 0.06 (the
    smallest convolved value), now 0."""
    img = torch.full((1, 1, 32, 32), 0.5)
    depth = torch.full((1, 1, 32, 32), math.inf)
    report = render(img, depth, EYE, **KW).report
    assert "fft" in [layer.path for layer in report.layers]
    assert report.negative_lobe == 0.0


def test_negative_lobes_are_measured_and_clamped():
    """A point of 1e6 on black through FFT paths: rounding leaves negative values
    of order eps times the peak (measured, in image units), and the output, for
    non-negative input, is >= 0 everywhere."""
    img = torch.zeros(1, 1, 40, 40)
    img[..., 20, 20] = 1e6
    depth = torch.full_like(img, math.inf)  # 3 D of defocus: a 9 px PSF, FFT path
    result = render(img, depth, EYE, **KW)
    assert result.report.layers[0].path == "fft"
    lobe = result.report.negative_lobe
    assert -64 * EPS32 * 1e6 <= lobe < 0
    assert float(result.image.min()) == 0.0
    assert float(result.image.sum()) == pytest.approx(1e6, rel=1e-5)


@pytest.mark.parametrize("gain", [2.0 ** 100, 2.0 ** -100])
def test_negative_lobe_scales_with_a_power_of_two_gain(gain):
    """The lobe is reported in image units: rendered at a power-of-two scale (the
    guard), the image's lobe is exactly the gain times the unscaled one."""
    img = torch.zeros(1, 1, 40, 40)
    img[..., 20, 20] = 1.5  # peak in [1, 2): rendered unscaled, the same work image
    img[..., 5:10, 5:30] = 1.0
    depth = torch.full_like(img, math.inf)
    lobe = render(img, depth, EYE, **KW).report.negative_lobe
    assert lobe < 0 and render(img * gain, depth, EYE, **KW).report.negative_lobe == gain * lobe


def test_negative_input_is_not_clamped():
    """Only non-negative input is clamped at 0: a signed image keeps its sign."""
    img = stress.texture(H=24, W=24) - 0.5
    depth = torch.full((1, 1, 24, 24), 0.5)
    out = render(img, depth, EYE, **KW).image
    assert float(out.min()) < -0.1


# ---------------------------------------------------------------- PSFs wider than the image
WIDE_EYE = Wavefront.from_refraction(-4.0, pupil_mm=6.0)  # 24 mrad (82.5 arcmin) of blur at infinity


def test_psf_wider_than_the_image_is_one_convolution():
    """An 85 px PSF on a 28 x 20 image (1 arcmin pixels): the margin exceeds the
    image, the border replicates its edge pixels, and one depth is one plain
    convolution of the replicated image, to float64 rounding (measured 3e-15)."""
    img = stress.texture(H=20, W=28, dtype=torch.float64)
    res, oracle = stress.one_depth_oracle(img, math.inf, WIDE_EYE, fov_deg=stress.fov_for_pitch(1.0, 28),
                                          channels="mono")
    assert [layer.path for layer in res.report.layers] == ["fft", "fft"]  # full resolution
    assert min(layer.psf_size for layer in res.report.layers) > 2 * 28
    assert res.report.plan.border == "replicate"
    assert float((res.image - oracle).abs().max()) < 1e-12


@pytest.mark.parametrize("quality", ["draft", "default"])
def test_flat_colour_survives_psfs_wider_than_the_image(quality):
    """Flat grey with a depth jump, PSFs 45-85 px on 28 x 20 (draft puts them on
    coarser grids): no dark or bright borders, flat to FFT rounding."""
    flat = torch.full((1, 3, 20, 28), 0.4)
    depth = torch.full((1, 1, 20, 28), math.inf)
    depth[..., :, :14] = 0.5
    res = render(flat, depth, WIDE_EYE, fov_deg=stress.fov_for_pitch(1.0, 28), quality=quality,
                 channels="mono")
    assert max(layer.psf_size for layer in res.report.layers) > 28
    assert float((res.image - 0.4).abs().max()) / 0.4 <= stress.rounding_bound(res.report)


# ---------------------------------------------------------------- depths at the edges
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_a_depth_whose_proximity_overflows_is_a_clear_error(dtype):
    """A positive depth below 1 / max of the dtype (1e-40 m in float32) has an
    infinite proximity: it used to end in 'cannot convert float NaN to integer';
    now the depth check names it, its place and the smallest depth that works."""
    tiny = 1e-40 if dtype == torch.float32 else 1e-310
    img = stress.texture(H=16, W=16, dtype=dtype)
    depth = torch.full((1, 1, 16, 16), 2.0, dtype=dtype)
    depth[0, 0, 3, 4] = tiny
    with pytest.raises(ArgumentError, match=r"1 pixels .* below [0-9.e+-]+ m .*row 3, column 4"):
        render(img, depth, EYE, **KW)


@pytest.mark.parametrize("distance_m", [1.7, math.inf])
def test_one_depth_is_one_blended_convolution(distance_m):
    """A single depth between two layers (1.7 m) or sky only: one plain convolution
    with the two bracketing kernels blended by the soft weights (float64 rounding)."""
    eye = Wavefront.from_refraction(-1.0, -0.5, 20, pupil_mm=4.0)
    img = stress.texture(H=32, W=40, dtype=torch.float64)
    res, oracle = stress.one_depth_oracle(img, distance_m, eye, fov_deg=4.0, channels="mono")
    assert len(res.report.layers) == 2  # really split between two layers
    assert float((res.image - oracle).abs().max()) < 1e-12


def test_sky_through_an_in_focus_eye_is_a_copy():
    img = stress.texture(H=32, W=40)
    sky = torch.full((1, 1, 32, 40), math.inf)
    res = render(img, sky, Wavefront.from_zernike({}, pupil_mm=4.0), fov_deg=4.0, channels="mono")
    assert [layer.path for layer in res.report.layers] == ["copy"]
    assert torch.equal(res.image, img)


def distinct_depths(side: int, seed: int = 2) -> torch.Tensor:
    """(1, 1, side, side) depths 0.3-10 m, every pixel its own (a permutation of
    evenly spaced proximities), so every pixel is a depth jump."""
    g = torch.Generator().manual_seed(seed)
    order = torch.randperm(side * side, generator=g).to(torch.float64) / (side * side)
    return (1 / (0.1 + 3.2 * order)).float().reshape(1, 1, side, side)


@pytest.mark.parametrize("side", [256, pytest.param(1024, marks=pytest.mark.slow)])
def test_every_pixel_its_own_depth_keeps_flat_colour(side):
    """65,536 (slow: 1,048,576) distinct depths, occlusion work at every pixel:
    flat grey stays flat to FFT rounding."""
    depth = distinct_depths(side)
    assert int(torch.unique(depth).numel()) == side * side
    flat = torch.full((1, 1, side, side), 0.4)
    res = render(flat, depth, Wavefront.from_refraction(-1.0, -0.5, 20, pupil_mm=4.0), fov_deg=10.0,
                 quality="draft", channels="mono")
    assert all(res.report.plan.occlusion)
    assert float((res.image - 0.4).abs().max()) / 0.4 <= stress.rounding_bound(res.report)


def test_depth_of_1mm_renders_where_it_fits_and_says_which_fov_does_not():
    """1000 D beside sky: at 10 degrees over 32 px the PSF is 721 px (coarse-grid
    FFTs) and flat grey stays flat; at 2 degrees it would need over 2047 px, and
    the error names the field of view that fits."""
    eye = Wavefront.from_refraction(-1.0, -0.5, 20, pupil_mm=4.0)
    near = torch.full((1, 1, 24, 32), 1e-3)
    near[..., :, 16:] = math.inf
    flat = torch.full((1, 1, 24, 32), 0.4)
    res = render(flat, near, eye, fov_deg=10.0, quality="draft", channels="mono")
    assert max(layer.psf_size for layer in res.report.layers) == 721
    assert float((res.image - 0.4).abs().max()) / 0.4 <= stress.rounding_bound(res.report)
    with pytest.raises(PSFTooWideError, match=r"fov_deg >= [0-9.]+ over 32 px \(got 2\)"):
        render(flat, near, eye, fov_deg=2.0, quality="draft", channels="mono")


# ---------------------------------------------------------------- pupils
def point(size: int) -> torch.Tensor:
    img = torch.zeros((1, 1, size, size), dtype=torch.float64)
    img[..., size // 2, size // 2] = 1.0
    return img


@pytest.mark.parametrize("pupil_mm, pixel_arcmin", [(1.0, 0.25), (0.5, 1.0)])
def test_tiny_pupil_renders_the_airy_pattern(pupil_mm, pixel_arcmin):
    """Diffraction-dominated pupils (wave optics): a rendered point is the
    pixel-integrated Airy pattern within the wave PSF's pixel-filter accuracy
    (L1 0.005, tests/psf/test_fourier.py; measured 0.0021-0.0023), and its first
    dark ring sits where the truth's does (1.22 lambda / p before pixel
    averaging: 2.33 arcmin at 1 mm, 4.66 at 0.5 mm)."""
    size, c = 161, 80
    img = point(size)
    res = render(img, torch.full_like(img, math.inf), Wavefront.from_zernike({}, pupil_mm=pupil_mm),
                 fov_deg=stress.fov_for_pitch(pixel_arcmin, size), method="wave", channels="mono",
                 quality="high")
    out = res.image[0, 0]
    r = res.report.layers[0].psf_size // 2
    truth = stress.airy_pixels(pupil_mm, 555.0, pixel_arcmin, 2 * r + 1)
    window = out[c - r:c + r + 1, c - r:c + r + 1]
    assert float((window - truth / truth.sum()).abs().sum()) < 0.005
    ring = stress.first_minimum(out[c, c:])
    assert ring == pytest.approx(stress.first_minimum(truth[r, r:]), abs=0.05)
    assert ring * pixel_arcmin == pytest.approx(1.22 * 555e-6 / pupil_mm / ARCMIN_RAD, rel=0.1)


def test_8mm_pupil_rays_give_the_defocus_disk_and_waves_the_fft_truth():
    """1 D of defocus over 8 mm (a disk of radius 13.75 arcmin, infinity on a layer):
    rays give its RMS radius a / sqrt(2) (with the splat's 1/3 px^2) to 1% and
    nothing beyond the rim's pixel; waves match a plain 2048^2 FFT of the sampled
    pupil within 0.01 L1 (the FFT's staircase edge and the pixel filter; measured
    0.0071)."""
    size, c = 41, 20
    img = point(size)
    depth = torch.full_like(img, math.inf)
    eye = Wavefront.from_refraction(-1.0, pupil_mm=8.0)
    kw = dict(fov_deg=stress.fov_for_pitch(1.0, size), channels="mono", layer_spacing=0.25)
    yy, xx = torch.meshgrid(torch.arange(size) - c, torch.arange(size) - c, indexing="ij")
    rr = torch.hypot(xx.double(), yy.double())
    a = 4e-3 / ARCMIN_RAD
    rays = render(img, depth, eye, method="rays", **kw).image[0, 0]
    assert float((rays * rr.square()).sum().sqrt()) == pytest.approx(math.sqrt(a * a / 2 + 1 / 3), rel=0.01)
    assert float(rays[rr > a + 1.5].sum()) < 1e-6
    wave = render(img, depth, eye, method="wave", **kw).image[0, 0]
    truth = stress.defocus_pixels(8.0, -1.0, 555.0, 1.0, size)
    assert float((wave - truth / truth.sum()).abs().sum()) < 0.01
    assert float((rays - truth / truth.sum()).abs().sum()) > 0.05  # rays miss the diffraction


# ---------------------------------------------------------------- precision, determinism, memory
@pytest.mark.parametrize("method", ["rays", "wave"])
def test_float32_within_64_ulps_of_float64(method):
    """A scene with occlusion: float32 renders within 64 ulps of the peak of
    float64 (PSF accumulation, ~1e3 rays per pixel, rounds as sqrt(1e3) eps; the
    render adds a few); measured 3-4 ulps."""
    eye = Wavefront.from_refraction(-1.0, -0.5, 10, pupil_mm=4.0)
    img = stress.texture(H=32, W=40, dtype=torch.float64)
    depth = stress.blocks(H=32, W=40, dtype=torch.float64)
    kw = dict(fov_deg=4.0, quality="draft", method=method, channels="mono")
    a = render(img, depth, eye, **kw).image
    b = render(img.float(), depth.float(), eye, **kw).image
    assert b.dtype == torch.float32
    assert float((a - b.double()).abs().max()) <= 64 * EPS32 * float(a.max())


@pytest.mark.slow  # two full renders per method
@pytest.mark.parametrize("method", ["rays", "wave"])
def test_bitwise_deterministic_for_a_seed(method):
    eye = Wavefront.from_refraction(-1.0, -0.5, 20, pupil_mm=4.0)
    img, depth = stress.texture(), stress.blocks()

    def go(seed):
        return render(img, depth, eye, fov_deg=4.0, quality="draft", method=method, channels="mono",
                      generator=torch.Generator().manual_seed(seed)).image

    assert torch.equal(go(5), go(5))
    if method == "rays":  # the seed reaches the rays (waves have none)
        assert not torch.equal(go(5), go(6))


@pytest.mark.slow  # renders under several budgets
def test_tight_memory_budget_splits_ffts_without_changing_a_pixel():
    """memory_bytes=1 puts every job in its own FFT chunk (more chunks than the
    default budget's); batched and one image at a time are bitwise equal, since a
    crop's FFT size depends on the crop only."""
    eye = Wavefront.from_refraction(-2.0, pupil_mm=5.0)
    B = 3
    img, depth = stress.texture(B=B, H=32, W=40), stress.blocks(B=B, H=32, W=40)
    kw = dict(fov_deg=4.0, quality="draft", channels="mono")
    with mock.patch.object(convolve, "_fft_chunk", wraps=convolve._fft_chunk) as chunks:
        whole = render(img, depth, eye, **kw).image
        default_chunks, chunks.call_count = chunks.call_count, 0
        tight = render(img, depth, eye, memory_bytes=1, **kw).image
        assert chunks.call_count > default_chunks
    ones = torch.cat([render(img[b:b + 1], depth[b:b + 1], eye, **kw).image for b in range(B)])
    assert torch.equal(tight, ones) and torch.equal(whole, ones)


@pytest.mark.parametrize("memory_bytes", [0, -5, 0.5, math.nan])
def test_a_budget_below_one_byte_is_an_error(memory_bytes):
    """It was taken as 'one job per chunk' without a word (0, -5, 0.5 all became 0)."""
    img, depth = stress.texture(H=16, W=16), stress.blocks(H=16, W=16)
    with pytest.raises(ArgumentError, match=r"memory_bytes: expected a value in \[1, inf\] bytes"):
        render(img, depth, EYE, memory_bytes=memory_bytes, **KW)
