"""Wave PSFs hold the intensity integrated over each pixel: against the
pixel-integrated Airy pattern, computed here from the OTF without vrtorch."""
import math

import pytest
import torch

from vrtorch import Wavefront, psf_stack
from vrtorch.psf.fourier import (PIXEL_TOLERANCE, RIM_CONSTANT, RIM_TOLERANCE, pixel_error_bound,
                                 pixel_taps, wave_sampling)
from vrtorch.psf.stack import ARCMIN_RAD

PUPIL_MM, WAVELENGTH_NM = 3.0, 555.0


def airy_pixels(pupil_mm: float, wavelength_nm: float, pitch_rad: float, size: int,
                periods: int = 8) -> torch.Tensor:
    """(size, size) fraction of an aberration-free circular pupil's energy in
    each pixel of a square window: the inverse Fourier transform of the OTF
    ``(2/pi)(acos v - v sqrt(1 - v^2))`` times the pixel's transfer function
    ``sinc(fx a) sinc(fy a)``, at the pixel centres.

    A Riemann sum over ``[-fc, fc]^2`` (fc = p / lambda, where the OTF ends) on a
    grid of step ``fc / N`` is the exact pattern wrapped with period ``N / fc``;
    N makes that ``periods`` windows, where the Airy intensity is below 1e-8 of
    the peak. Accuracy: doubling N changes the window by less than 4e-6 (L1) at
    0.25-2 arcmin, 3 mm, 555 nm; test_airy_truth_is_the_airy_pattern checks the
    formula against ``(2 J1(z) / z)^2``."""
    fc = pupil_mm / (wavelength_nm * 1e-6)  # cycles per radian
    N = math.ceil(periods * size * pitch_rad * fc)
    f = torch.arange(-N, N + 1, dtype=torch.float64) * (fc / N)
    v = (torch.hypot(f[:, None], f[None, :]) / fc).clamp(max=1.0)
    otf = (2 / math.pi) * (torch.acos(v) - v * torch.sqrt(1 - v * v))
    x = (torch.arange(size, dtype=torch.float64) - size // 2) * pitch_rad
    # The OTF and the sincs are even in fx and fy: only cosines survive.
    C = torch.cos(2 * math.pi * x[:, None] * f[None, :]) * torch.sinc(f * pitch_rad)
    return pitch_rad ** 2 * (fc / N) ** 2 * (C @ otf @ C.T)


def test_airy_truth_is_the_airy_pattern():
    """The truth's formula (OTF, normalisation, pixel sinc): at a pitch far below
    lambda / p each pixel is ``a^2 I0 (2 J1(z) / z)^2``, ``I0 = pi p^2 / (4 lambda^2)``
    per steradian for unit energy, ``z = pi p theta / lambda``, to the pixel's
    own smoothing (relative (pi a p / lambda)^2 / 12 at the peak, 8e-4 here)."""
    pitch = 0.02 * ARCMIN_RAD
    g = airy_pixels(PUPIL_MM, WAVELENGTH_NM, pitch, 41)
    lam_mm = WAVELENGTH_NM * 1e-6
    theta = torch.arange(21, dtype=torch.float64) * pitch
    z = (math.pi * PUPIL_MM / lam_mm * theta).clamp_min(1e-12)
    airy = (2 * torch.special.bessel_j1(z) / z) ** 2
    point = pitch ** 2 * math.pi * PUPIL_MM ** 2 / (4 * lam_mm ** 2) * airy
    assert torch.allclose(g[20, 20:], point, rtol=0, atol=1e-3 * float(point[0]))


@pytest.mark.parametrize("pixel_arcmin, size", [(0.25, 81), (0.5, 61), (1.0, 41), (2.0, 31)])
def test_wave_pixels_integrate_the_airy_pattern(pixel_arcmin, size):
    """3 mm, 555 nm, windows of 30-100 lambda/p: L1 against the truth under 0.005
    (measured 0.0022-0.0024; summed point samples, the old rule, gave 0.077 / 0.055 /
    0.043 / 0.0065), and
    the window's energy (Parseval) short of the truth's by the wings the rim's
    blur dims: at most RIM_TOLERANCE by the rule for n, whose constant is good
    to 30 % (vrtorch.psf.fourier), so within 1.3 RIM_TOLERANCE."""
    truth = airy_pixels(PUPIL_MM, WAVELENGTH_NM, pixel_arcmin * ARCMIN_RAD, size)
    st = psf_stack(Wavefront.from_zernike({}, pupil_mm=PUPIL_MM), [0.0], pixel_arcmin,
                   method="wave", size=size)
    l1 = float((st.psf[0, 0] - truth / truth.sum()).abs().sum())
    assert l1 < 0.005
    deficit = float(truth.sum()) - st.meta["window_energy"][0]
    assert 0 < deficit < 1.3 * RIM_TOLERANCE
    assert st.meta["pixel_error"] <= PIXEL_TOLERANCE


def test_more_samples_per_pixel_change_nothing():
    """The audit's case: 0.3 arcmin, 81 px. Each pixel already holds its integral,
    so 32 samples per pixel agree with the default (1, the Nyquist rate here)
    to the filter's bound; summing samples per pixel made them differ by L1 0.099."""
    eye = Wavefront.from_zernike({}, pupil_mm=PUPIL_MM)
    a = psf_stack(eye, [0.0], 0.3, method="wave", size=81)
    b = psf_stack(eye, [0.0], 0.3, method="wave", size=81, oversample=32)
    assert a.meta["oversample"] == 1 and b.meta["oversample"] == 32
    assert float((a.psf - b.psf).abs().sum()) < 1e-3


@pytest.mark.parametrize("band_px", [0.1, 0.4, 0.5, 1.0, 2.2, 6.0])
def test_pixel_filter_averages_cosines_over_the_pixel(band_px):
    """The filter on samples of cos(2 pi f t) gives the pixel's average
    sinc(f) (closed form) over the band; the bound it reports is met, and
    summing the samples per pixel (the midpoint rule) is 3-8 % off once pixels
    reach a fifth of lambda / p."""
    grid = wave_sampling(PUPIL_MM, WAVELENGTH_NM, band_px * WAVELENGTH_NM * 1e-6 / PUPIL_MM, 31, 0.0)
    s, margin = grid.oversample, grid.margin
    assert s == max(1, math.ceil(2 * band_px))
    taps = pixel_taps(band_px, s, margin)
    assert taps.numel() == s * (1 + 2 * margin) and torch.allclose(taps, taps.flip(0))
    assert float(taps.sum()) == pytest.approx(1.0, abs=1e-3)  # a constant keeps its value
    J = taps.numel()
    t = (torch.arange(J, dtype=torch.float64) - (J - 1) / 2) / s  # offsets, pixels
    f = torch.linspace(0, band_px, 201, dtype=torch.float64)
    filtered = torch.cos(2 * math.pi * f[:, None] * t[None, :]) @ taps
    err = (filtered - torch.sinc(f)).abs()
    assert float(err[f <= 0.6 * band_px].max()) < 5 * PIXEL_TOLERANCE
    assert pixel_error_bound(band_px, s, taps) == pytest.approx(grid.pixel_error, rel=1e-9)
    assert grid.pixel_error <= PIXEL_TOLERANCE
    box = torch.full((s,), 1.0 / s, dtype=torch.float64)
    assert pixel_error_bound(band_px, s, box) > (0.003 if band_px < 0.2 else 0.03)


def test_pupil_samples_bound_the_rim_blur():
    """n grows with the window W so that RIM_CONSTANT W p / (lambda n^2) <= RIM_TOLERANCE."""
    pitch = 0.5 * ARCMIN_RAD
    for size in (31, 61, 121, 241):
        n = wave_sampling(PUPIL_MM, WAVELENGTH_NM, pitch, size, 0.0).pupil_samples
        w = size * pitch * PUPIL_MM / (WAVELENGTH_NM * 1e-6)  # window in lambda / p
        assert RIM_CONSTANT * w / (n * n) <= RIM_TOLERANCE and n >= 64


@pytest.mark.parametrize("stiles_crawford", [False, True])
def test_window_energy_counts_the_apodised_pupil(stiles_crawford):
    """A window of 32 lambda/p round a 6 mm Airy pattern holds all but the wings
    beyond it (about 2 / (pi z) = 1.3 % at its edge, z = pi p theta / lambda;
    less with Stiles-Crawford, which dims the rim that makes them). The field's
    energy is the pupil's integral of A^2: with Stiles-Crawford 0.674 of the
    disk's area at 6 mm, so a normalisation by the area would read 0.67."""
    st = psf_stack(Wavefront.from_zernike({}, pupil_mm=6.0), [0.0], 0.1, method="wave",
                   size=101, stiles_crawford=stiles_crawford)
    assert 0.98 < st.meta["window_energy"][0] <= 1.0


@pytest.mark.parametrize("pixel_arcmin, size", [(0.25, 81), (0.5, 61), (1.0, 41)])
def test_wave_peak_pixel_holds_the_airy_peak_energy(pixel_arcmin, size):
    """The centre pixel's share of the pupil's energy (its value times the window's
    energy) against the truth's, to 1e-3: the filter's bound (2e-4) and the rim's
    blur (measured 0.8-3.6e-4). The peak scales as (pitch / lambda)^2: a 0.1 %
    error in the wavelength moves it by 2e-3."""
    truth = airy_pixels(PUPIL_MM, WAVELENGTH_NM, pixel_arcmin * ARCMIN_RAD, size)
    st = psf_stack(Wavefront.from_zernike({}, pupil_mm=PUPIL_MM), [0.0], pixel_arcmin,
                   method="wave", size=size)
    c = size // 2
    peak = float(st.psf[0, 0, c, c]) * st.meta["window_energy"][0]
    assert peak == pytest.approx(float(truth[c, c]), rel=1e-3)


def test_wave_tilt_of_a_small_pupil_moves_the_psf_by_its_slope():
    """1.5 mm pupil (radius under 1 mm): c_1^1 = 0.2 µm tilts rays by 2c/r = 0.533 mrad
    along +x; the wave PSF's centroid follows to 1 %."""
    c, r = 0.2, 0.75
    st = psf_stack(Wavefront.from_zernike({(1, 1): c}, pupil_mm=2 * r), [0.0], 0.5, method="wave", size=61)
    m = st.moments()
    assert float(m["x"][0, 0]) == pytest.approx(2 * c / r * 1e-3 / ARCMIN_RAD, rel=0.01)
    assert abs(float(m["y"][0, 0])) < 1e-6


def test_wave_psfs_defaults_and_chunks():
    """No apodisation unless asked; slices computed one at a time (a memory budget
    of one byte) are the ones computed together."""
    from vrtorch.psf.fourier import wave_psfs

    eye = Wavefront.from_zernike({(3, 1): 0.1}, pupil_mm=PUPIL_MM)
    pitch = 1.0 * ARCMIN_RAD
    grid = wave_sampling(PUPIL_MM, WAVELENGTH_NM, pitch, 21, 0.01)
    defocus = torch.tensor([0.0, 0.5, 1.0], dtype=torch.float64)
    lam = torch.full((3,), WAVELENGTH_NM, dtype=torch.float64)
    psf, energy = wave_psfs(eye, defocus, lam, 21, pitch, grid)
    plain, plain_energy = wave_psfs(eye, defocus, lam, 21, pitch, grid, stiles_crawford=False)
    assert torch.equal(psf, plain) and torch.equal(energy, plain_energy)
    apodised, _ = wave_psfs(eye, defocus, lam, 21, pitch, grid, stiles_crawford=True)
    assert not torch.allclose(psf, apodised, atol=1e-4)
    one, one_energy = wave_psfs(eye, defocus, lam, 21, pitch, grid, memory_bytes=1)
    assert torch.allclose(one, psf, rtol=0, atol=1e-14) and torch.allclose(one_energy, energy, rtol=1e-13)


# 3 mm, 555 nm (lambda / p = 1.85e-4 rad), 1 arcmin pixels (2.909e-4 rad): band
# p pitch / lambda = 1.572, Nyquist oversampling ceil(3.14) = 4. Pupil cells: the
# largest of 64, p period / lambda with period 1.25 max(size pitch, 2 angle + 8 lambda / p),
# and the rim's sqrt(RIM_CONSTANT size pitch p / (lambda RIM_TOLERANCE)).
@pytest.mark.parametrize("size,angle,n", [
    (3, 0.0, 64),  # period 10 cells, rim 34.3: the floor
    (41, 0.0, 127),  # period 80.6 cells, rim 126.8
    (41, 0.02, 281),  # period 1.25 (0.04 + 0.00148) p / lambda = 280.3 cells
])
def test_wave_sampling_pupil_cells_by_hand(size, angle, n):
    grid = wave_sampling(PUPIL_MM, WAVELENGTH_NM, ARCMIN_RAD, size, angle)
    assert (grid.oversample, grid.pupil_samples) == (4, n)


@pytest.mark.parametrize("band_px", [0.01, 0.4, 1.0, 2.2])
def test_wave_sampling_takes_the_smallest_margin_that_meets_the_tolerance(band_px):
    """At least one pixel of margin; one fewer would miss PIXEL_TOLERANCE. A band of
    0.01 (pixels far below lambda / p) needs only the one."""
    from vrtorch.psf.fourier import _band, _bound, _fit

    pitch = band_px * WAVELENGTH_NM * 1e-6 / PUPIL_MM
    grid = wave_sampling(PUPIL_MM, WAVELENGTH_NM, pitch, 31, 0.0)
    f, mtf, weight = _band(band_px)
    assert grid.margin >= 1 and grid.pixel_error <= PIXEL_TOLERANCE
    if band_px == 0.01:
        assert grid.margin == 1
    else:
        fewer = _bound(f, mtf, grid.oversample, _fit(f, weight, grid.oversample, grid.margin - 1))
        assert grid.margin == 1 or fewer > PIXEL_TOLERANCE


def test_float64_wave_psf_of_a_mirror_symmetric_eye_is_symmetric_to_rounding():
    """Defocus, spherical aberration and vertical coma are even in x: the PSF is its own
    mirror image. Computed in complex128 the two halves agree to 1e-12 of the peak
    (measured 8e-17; single precision leaves 2e-8)."""
    eye = Wavefront.from_zernike({(2, 0): 0.2, (4, 0): 0.1, (3, -1): 0.1}, pupil_mm=PUPIL_MM)
    p = psf_stack(eye, [0.0, 1.0], 0.5, method="wave", size=41).psf
    assert p.dtype == torch.float64
    assert float((p - p.flip(-1)).abs().max()) < 1e-12 * float(p.max())


def test_wave_stack_records_its_sampling():
    """A focused flat eye (no ray leaves the centre) in a 41 px window: the stack's
    meta is the wave_sampling of that window."""
    st = psf_stack(Wavefront.from_zernike({}, pupil_mm=PUPIL_MM), [0.0], 1.0, method="wave", size=41)
    grid = wave_sampling(PUPIL_MM, WAVELENGTH_NM, ARCMIN_RAD, 41, 0.0)
    assert (st.meta["oversample"], st.meta["pixel_margin"], st.meta["pupil_samples"], st.meta["pixel_error"]) == (
        grid.oversample, grid.margin, grid.pupil_samples, grid.pixel_error)


def test_wave_psfs_of_a_float32_eye_take_float64_defocus():
    """The defocus is taken in the eye's precision, whatever its own: a float32 eye
    at float64 diopters gives the float32 PSFs of float32 diopters."""
    from vrtorch.psf.fourier import wave_psfs

    eye = Wavefront.from_zernike({(3, 1): 0.1}, pupil_mm=PUPIL_MM, dtype=torch.float32)
    pitch = 1.0 * ARCMIN_RAD
    grid = wave_sampling(PUPIL_MM, WAVELENGTH_NM, pitch, 15, 0.01)
    lam = torch.full((2,), WAVELENGTH_NM, dtype=torch.float64)
    wide, wide_energy = wave_psfs(eye, torch.tensor([0.0, 0.5], dtype=torch.float64), lam, 15, pitch, grid)
    narrow, narrow_energy = wave_psfs(eye, torch.tensor([0.0, 0.5], dtype=torch.float32), lam, 15, pitch, grid)
    assert wide.dtype == torch.float32 and torch.equal(wide, narrow) and torch.equal(wide_energy, narrow_energy)
