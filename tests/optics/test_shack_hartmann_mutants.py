"""Shack-Hartmann sensing on small hand-made spot images (issue 12: mutation testing).

A 3 x 3 array of 10-pixel lenslets on a 30 x 30 image: lenslet (i, j) owns the
window rows 10 i .. 10 i + 9, cols 10 j .. 10 j + 9. Spots are written pixel by
pixel, so each centroid, flag and noise figure has a closed form: the
thresholded centre of mass of find_centroids' docstring. Fast (milliseconds a
test), so the mutation runs select them.
"""
from __future__ import annotations

import math
import re
from dataclasses import replace

import pytest
import torch

from vrtorch.errors import OpticsError, ShapeError
from vrtorch.optics.shack_hartmann import (
    LensletGeometry,
    SensorNoise,
    find_centroids,
    fit_slopes,
    fit_spot_image,
    mean_slopes,
    simulate_sensor,
    slope_basis,
)
from vrtorch.optics.wavefront import Wavefront


def small(pupil_mm: float = 0.3, **kw) -> LensletGeometry:
    """3 x 3 lenslets, 0.1 mm pitch, 10 µm pixels: 10 px a lenslet, 30 x 30 image."""
    return LensletGeometry(0.1, 5.0, 10.0, (3, 3), pupil_mm, **kw)


def window(img: torch.Tensor, k: int) -> torch.Tensor:
    """The 10 x 10 window of lenslet k (a view: writes go to the image)."""
    i, j = divmod(k, 3)
    return img[10 * i:10 * i + 10, 10 * j:10 * j + 10]


def plateau(img: torch.Tensor, k: int, row: int, col: int, value: float = 1.0, size=(3, 3)):
    """A flat size[0] x size[1] spot with its top-left pixel at window (row, col)."""
    window(img, k)[row:row + size[0], col:col + size[1]] = value


def centred_spots(value: float = 0.5) -> torch.Tensor:
    """Noise-free 3 x 3 plateaus centred on window pixel (4, 4) of every lenslet."""
    img = torch.zeros(30, 30, dtype=torch.float64)
    for k in range(9):
        plateau(img, k, 3, 3, value)
    return img


def msg(text: str) -> str:
    return "^" + re.escape(text) + "$"


# ------------------------------------------------------------------ argument checks

@pytest.mark.parametrize("kw, text", [
    ({"full_well_e": 0}, "full_well_e: expected a value in (0, 1e+09] electrons, got 0"),
    ({"full_well_e": 1e9 + 0.5}, "full_well_e: expected a value in (0, 1e+09] electrons, got 1000000000.5"),
    ({"read_noise_e": -0.5}, "read_noise_e: expected a value in [0, 1e+06] electrons, got -0.5"),
    ({"read_noise_e": 1e6 + 0.5}, "read_noise_e: expected a value in [0, 1e+06] electrons, got 1000000.5"),
    ({"background": -0.5}, "background: expected a value in [0, 1], got -0.5"),
    ({"background": 1.5}, "background: expected a value in [0, 1], got 1.5"),
])
def test_sensor_noise_errors_name_field_range_and_unit(kw, text):
    with pytest.raises(OpticsError, match=msg(text)):
        SensorNoise(**kw)


def test_sensor_noise_limits_are_valid():
    for kw in ({"full_well_e": 0.5}, {"full_well_e": 1e9}, {"read_noise_e": 0.0},
               {"read_noise_e": 1e6}, {"background": 0.0}, {"background": 1.0}):
        noise = SensorNoise(**kw)
        assert getattr(noise, next(iter(kw))) == next(iter(kw.values()))


def test_lenslet_index_bounds():
    g = LensletGeometry(0.1, 5.0, 10.0, (2, 3), 0.2)
    assert g.index(1, 2) == 5 and g.index(0, 0) == 0
    for row, col in ((2, 0), (0, 3), (2, 3), (-1, 0)):
        with pytest.raises(OpticsError, match=msg(
                f"lenslet (row, col): expected 0 <= row < 2, 0 <= col < 3, got ({row}, {col})")):
            g.index(row, col)


@pytest.mark.parametrize("kw, text", [
    ({"threshold": 1.0}, "threshold: expected a value in [0, 1], got 1.0"),
    ({"threshold": 1.5}, "threshold: expected a value in [0, 1], got 1.5"),
    ({"min_snr": -1.0}, "min_snr: expected a value in [0, 1e+06], got -1.0"),
    ({"min_snr": 1e6 + 0.5}, "min_snr: expected a value in [0, 1e+06], got 1000000.5"),
    ({"min_peak_fraction": 1.5}, "min_peak_fraction: expected a value in [0, 1], got 1.5"),
    ({"edge_fraction": 1.5}, "edge_fraction: expected a value in [0, 1], got 1.5"),
    ({"saturation": 0}, "saturation: expected a value in (0, inf], got 0"),
])
def test_find_centroids_errors_name_field_and_range(kw, text):
    with pytest.raises(OpticsError, match=msg(text)):
        find_centroids(centred_spots(), small(), **kw)


def test_find_centroids_limits_are_valid():
    """threshold 0, min_snr 0 and min_peak_fraction 1 are allowed, and do what they say."""
    img = centred_spots()
    cen = find_centroids(img, small(), threshold=0.0, min_snr=0.0, min_peak_fraction=1.0,
                         edge_fraction=1.0)
    # equal spots: each is exactly the 90th percentile of the box sums, so none is missing
    assert not bool(cen.missing.any())
    # each plateau's centre is window pixel (4, 4), half a pixel before the lenslet centre (4.5, 4.5)
    assert torch.equal(cen.positions_px, small().reference() - 0.5)


# ------------------------------------------------------------------ image layouts

def test_colour_channels_are_averaged_and_alpha_dropped():
    """(H, W), grey + alpha, RGB and RGBA give the same spots; the image kept by
    the fit is the float64 channel mean (computed in float64, not float32)."""
    g = small()
    grey = centred_spots()
    # float32 channels whose float32 mean differs from their float64 mean
    rgb = torch.stack([grey, grey * 1e-8, grey * 1e-8]).to(torch.float32)
    alpha = torch.full((1, 30, 30), 0.25, dtype=torch.float32)
    want = rgb.to(torch.float64).mean(0)
    for image in (rgb, torch.cat([rgb, alpha])):
        fit = fit_spot_image(image, g, max_order=1)
        assert fit.image.dtype == torch.float64 and torch.equal(fit.image, want)
    two = torch.stack([grey, torch.full_like(grey, 0.25)]).to(torch.float32)  # grey + alpha
    assert torch.equal(fit_spot_image(two, g, max_order=1).image, grey)
    one = fit_spot_image(grey.to(torch.float32), g, max_order=1).image  # (H, W) float32
    assert one.dtype == torch.float64 and torch.equal(one, grey)
    for image in (two, rgb, torch.cat([rgb, alpha])):
        pos = find_centroids(image, g).positions_px
        assert torch.allclose(pos, g.reference() - 0.5, rtol=0, atol=1e-12)


def test_non_finite_pixels_are_named():
    img = centred_spots()
    img[7, 12] = math.nan
    with pytest.raises(OpticsError, match=msg("image: expected finite values, got 1 non-finite "
                                              "(first at index (7, 12))")):
        find_centroids(img, small())


# ------------------------------------------------------------------ fit_spot_image

def _small_eye_image():
    g = LensletGeometry(0.1, 5.0, 10.0, (6, 6), 0.6, wavelength_nm=840.0)
    eye = Wavefront.from_zernike({(2, 0): 0.05, (3, 1): 0.03, (3, -3): 0.02}, pupil_mm=0.6,
                                 wavelength_nm=840.0)
    # 1 px spots: the unthresholded centre of mass of pixel-integrated Gaussians is exact
    return g, eye, simulate_sensor(eye, g, spot_sigma_um=10.0, dtype=torch.float64)


def test_fit_spot_image_result_and_options():
    g, eye, img = _small_eye_image()
    fit = fit_spot_image(img, g, max_order=3, threshold=0.0)
    assert float((fit.wavefront.coefficients - eye.coefficients)[1:].abs().max()) < 2e-4  # ~4e-5
    assert fit.wavefront.wavelength_nm == 840.0 and fit.pupil_mm == 0.6
    assert fit.geometry is g and torch.equal(fit.image, img[0])
    assert torch.allclose(fit.centroids.positions_px, find_centroids(img, g, threshold=0.0).positions_px,
                          rtol=0, atol=0, equal_nan=True)
    f32 = fit_spot_image(img, g, max_order=3, threshold=0.0, dtype=torch.float32)
    assert f32.wavefront.coefficients.dtype == torch.float32
    # samples=1 models each lenslet by the slope at its centre, not its mean: biased for coma
    centre = fit_spot_image(img, g, max_order=3, threshold=0.0, samples=1)
    assert float((centre.wavefront.coefficients - eye.coefficients)[1:].abs().max()) > 1e-3  # ~3e-3
    # the fit pupil may be the lit pupil itself (to rounding) ...
    edge = fit_spot_image(img, g, max_order=3, threshold=0.0, pupil_mm=0.6 * (1 + 1e-12))
    assert edge.n_used == fit.n_used


def test_fit_spot_image_smaller_pupil_clips_sub_apertures_to_the_lit_pupil():
    """Fitting over 0.5 of a 0.6 mm lit pupil: the corner sub-apertures of the
    16 lenslets used reach beyond 0.5 mm but are lit in full, as modelled."""
    g, eye, img = _small_eye_image()
    fit = fit_spot_image(img, g, max_order=3, threshold=0.0, pupil_mm=0.5)
    assert fit.n_used == 16 and fit.pupil_mm == 0.5
    err = (fit.wavefront.coefficients - eye.rescale(0.5).coefficients)[1:]
    assert float(err.abs().max()) < 2e-4  # ~3e-5; clipped to 0.5 mm: ~1e-3


@pytest.mark.parametrize("pupil_mm, text", [
    (0, "pupil_mm: expected a value in (0, 1000] mm, got 0"),
    (-1.0, "pupil_mm: expected a value in (0, 1000] mm, got -1.0"),
    (0.7, "pupil_mm: expected at most the sensor's lit pupil 0.6 mm (no extrapolation), got 0.7 mm"),
])
def test_fit_spot_image_pupil_errors(pupil_mm, text):
    g, _, img = _small_eye_image()
    with pytest.raises(OpticsError, match=msg(text)):
        fit_spot_image(img, g, max_order=3, pupil_mm=pupil_mm)


# ------------------------------------------------------------------ fit hints

def _too_few(pos, max_order, pupil_mm=6.0) -> str:
    with pytest.raises(OpticsError, match="too few lenslets") as e:
        fit_slopes(torch.as_tensor(pos, dtype=torch.float64), torch.zeros(len(pos), 2),
                   pupil_mm=pupil_mm, max_order=max_order)
    return str(e.value)


def test_hint_for_a_single_lenslet_is_order_1():
    """One lenslet measures two numbers: the two tilts (condition number 1),
    whatever order was asked and however weak the tilt slopes (2 / 3 mrad per µm)."""
    for order in (2, 3, 5):
        assert _too_few([[0.0, 0.0]], order).endswith(
            "; expected max_order <= 1 (the highest these lenslets fit with condition number <= 100)")


def test_hint_when_no_lenslet_is_usable():
    assert _too_few([[5.0, 0.0]], 1).endswith(
        "got 0 of 1 (excluded: 1 outside_pupil); these lenslets support no Zernike fit")


# ------------------------------------------------------------------ find_centroids: noise

A = 0.01  # noise amplitude: pixels L - A, L, L + A in the ratio 2 : 1 : 2
L = 0.1  # dark level
SIGMA = 1.4826 * A  # the MAD of that noise is A


def noisy() -> torch.Tensor:
    """A 30 x 30 image at level L with three-level noise (median L, MAD A), and
    spots written over it, in units of SIGMA above L:

    - lenslet 0: a 3 x 3 block of 5 sigma whose right column is 3.5 sigma;
    - lenslet 4: one pixel of 10 sigma in a ring of 1.1875 sigma (3 x 3 box sum
      19.5 sigma: SNR 6.5);
    - lenslet 8: a 3 x 3 block of 2.5 sigma (box sum 22.5 sigma, SNR 7.5, but
      under the 3 sigma threshold everywhere);
    - the others: noise only (box sums <= 9 A = 6 sigma, SNR <= 2).
    """
    gen = torch.Generator().manual_seed(5)
    levels = torch.tensor([-A] * 360 + [0.0] * 180 + [A] * 360, dtype=torch.float64)
    img = L + levels[torch.randperm(900, generator=gen)].reshape(30, 30)
    plateau(img, 0, 3, 3, L + 5 * SIGMA)
    plateau(img, 0, 3, 5, L + 3.5 * SIGMA, size=(3, 1))
    plateau(img, 4, 3, 3, L + 1.1875 * SIGMA)
    plateau(img, 4, 4, 4, L + 10 * SIGMA, size=(1, 1))
    plateau(img, 8, 3, 3, L + 2.5 * SIGMA)
    return img


def _box_snr(img: torch.Tensor, k: int, background: float, sigma: float) -> float:
    w = window(img, k) - background
    return max(float(w[r:r + 3, c:c + 3].sum()) for r in range(8) for c in range(8)) / (3 * sigma)


def test_noise_sigma_snr_and_threshold_follow_their_definitions():
    img = noisy()
    g = small()
    cen = find_centroids(img, g, background=L)
    assert cen.noise_sigma == pytest.approx(SIGMA, rel=1e-12)  # 1.4826 x the MAD
    assert cen.background.dtype == torch.float64 and bool((cen.background == L).all())
    for k in range(9):  # the largest 3 x 3 box sum over 3 sigma
        assert float(cen.snr[k]) == pytest.approx(_box_snr(img, k, L, cen.noise_sigma), rel=1e-12)
    assert 6 < float(cen.snr[4]) < 7
    assert cen.missing.tolist() == [False, True, True, True, False, True, True, True, True]
    # lenslet 0: weights max(I - t, 0), t = max(0.2 peak, 3 sigma) = 3 sigma
    block = window(img, 0)[3:6, 3:6] - L
    w = (block - max(0.2 * float(block.max()), 3 * cen.noise_sigma)).clamp(min=0)
    col = float((w.sum(0) * torch.arange(3, 6)).sum() / w.sum())
    assert cen.positions_px[0].tolist() == pytest.approx([col, 4.0], abs=1e-12)
    assert float(cen.flux[0]) == pytest.approx(float(w.sum()), rel=1e-12)
    assert float(cen.peak[0]) == pytest.approx(5 * SIGMA, rel=1e-12)
    assert col == pytest.approx((3 * 2 + 4 * 2 + 5 * 0.5) / 4.5, abs=1e-9)
    # lenslet 4: only the central pixel clears 3 sigma
    assert cen.positions_px[4].tolist() == pytest.approx([14.0, 14.0], abs=1e-12)
    # lenslet 8 clears min_snr, but no pixel clears the threshold: no weight, no spot
    assert bool(cen.missing[8]) and bool(cen.positions_px[8].isnan().all())
    # a spot exactly at min_snr is kept
    at = find_centroids(img, g, background=L, min_snr=float(cen.snr[4]))
    assert not bool(at.missing[4])


def test_global_and_numeric_backgrounds():
    img = noisy()
    g = small()
    local = find_centroids(img, g, background=L)
    glob = find_centroids(img, g, background="global")  # the image median, L
    assert glob.background.shape == (9,) and bool((glob.background == L).all())
    assert torch.allclose(glob.positions_px, local.positions_px, rtol=0, atol=1e-12, equal_nan=True)
    assert torch.equal(glob.missing, local.missing)


# ------------------------------------------------------------------ find_centroids: noise-free

def test_noise_free_snr_is_infinite_for_a_spot_and_zero_for_a_blank():
    img = centred_spots(0.05)  # dim: 3 x 3 box sums of 0.45
    window(img, 8)[:] = 0.0
    cen = find_centroids(img, small())
    assert cen.noise_sigma == 0.0
    assert cen.snr[:8].tolist() == [math.inf] * 8 and float(cen.snr[8]) == 0.0
    assert cen.missing.tolist() == [False] * 8 + [True]


def test_spots_touching_each_side_of_their_window_are_clipped():
    """A 3-pixel streak along the top row, left column, right column and bottom
    row of lenslets 1, 3, 5, 7 and a 3 x 3 block in the top rows of lenslet 0;
    centred blocks elsewhere. Border pixels count when two of their neighbours
    are above the threshold too: the streak's middle pixel."""
    img = centred_spots()
    for k in (0, 1, 3, 5, 7):
        window(img, k)[:] = 0.0
    plateau(img, 0, 0, 3)  # a third of its weight on the top row
    plateau(img, 1, 0, 3, size=(1, 3))
    plateau(img, 3, 3, 0, size=(3, 1))
    plateau(img, 5, 3, 9, size=(3, 1))
    plateau(img, 7, 9, 3, size=(1, 3))
    g = small()
    cen = find_centroids(img, g)
    assert not bool(cen.missing.any())
    assert torch.nonzero(cen.clipped).flatten().tolist() == [0, 1, 3, 5, 7]
    want = g.reference() - 0.5
    want[0, 1], want[1, 1], want[3, 0], want[5, 0], want[7, 1] = 1.0, 0.0, 0.0, 29.0, 29.0
    assert torch.allclose(cen.positions_px, want, rtol=0, atol=1e-12)
    # edge_fraction: a third of the weight on the border clips at 0.3, not at 0.5
    assert torch.nonzero(find_centroids(img, g, edge_fraction=0.3).clipped).flatten().tolist() == \
        [0, 1, 3, 5, 7]
    assert not bool(find_centroids(img, g, edge_fraction=0.5).clipped.any())
    # edge_fraction 0: any weight on the border clips; the centred blocks have none
    assert torch.nonzero(find_centroids(img, g, edge_fraction=0.0).clipped).flatten().tolist() == \
        [0, 1, 3, 5, 7]


def test_lone_pixels_are_dropped_unless_they_hold_half_the_weight():
    img = centred_spots()
    w = window(img, 4)
    for r, c in [(0, 0), (0, 2), (0, 4), (0, 6), (0, 8), (9, 0), (9, 2), (9, 4), (9, 6)]:
        w[r, c] = 0.5  # nine lone pixels: exactly the block's weight
    window(img, 2)[:] = 0.0
    window(img, 2)[6, 7] = 0.5  # an undersampled, one-pixel spot
    g = small()
    cen = find_centroids(img, g, threshold=0.0)
    assert not bool(cen.missing.any()) and not bool(cen.clipped.any())
    want = g.reference() - 0.5
    want[2] = torch.tensor([27.0, 6.0], dtype=torch.float64)
    assert torch.allclose(cen.positions_px, want, rtol=0, atol=1e-12)


def test_saturation_level():
    img = centred_spots()
    window(img, 0)[4, 4] = 1.0
    window(img, 1)[4, 4] = 1.0 * (1 - 1e-6)  # within _SAT_TOL of full scale
    window(img, 2)[4, 4] = 1.0 * (1 - 2e-6)
    g = small()
    assert torch.nonzero(find_centroids(img, g).saturated).flatten().tolist() == [0, 1]
    assert torch.nonzero(find_centroids(img * 2, g, saturation=2.0).saturated).flatten().tolist() == [0, 1]
    off = find_centroids(img, g, saturation=None).saturated
    assert off.dtype == torch.bool and off.shape == (9,) and not bool(off.any())
    assert torch.equal(find_centroids(img, g, saturation=None).positions_px,
                       find_centroids(img, g).positions_px)


def test_windows_overhanging_the_image_ignore_the_outside():
    """A 28 x 28 image: the edge lenslets' 10-pixel windows reach one pixel past it."""
    g = small(image_shape=(28, 28))
    img = torch.zeros(28, 28, dtype=torch.float64)
    for r in (3, 13, 23):
        for c in (3, 13, 23):
            img[r - 1:r + 2, c - 1:c + 2] = 0.5
    cen = find_centroids(img, g)
    want = torch.tensor([[c, r] for r in (3.0, 13.0, 23.0) for c in (3.0, 13.0, 23.0)],
                        dtype=torch.float64)
    assert torch.allclose(cen.positions_px, want, rtol=0, atol=1e-12)
    assert float(cen.peak.max()) == 0.5
    assert not bool(cen.missing.any() | cen.clipped.any())


def test_min_peak_fraction_is_relative_to_the_spots_in_the_pupil():
    """Pupil 0.25 mm: the centre and edge lenslets are inside, the corners out
    (and dark). Dim edge spots (box 0.45) against a bright centre (4.5): the 90th
    percentile inside the pupil is 2.88, so at 0.25 of it they are missing; the
    dark corners must not pull that percentile down."""
    g = small(0.25)
    assert g.in_pupil().tolist() == [False, True, False, True, True, True, False, True, False]
    img = centred_spots(0.05)
    for k in (0, 2, 6, 8):
        window(img, k)[:] = 0.0
    plateau(img, 4, 3, 3, 0.5)
    assert torch.nonzero(~find_centroids(img, g, min_peak_fraction=0.25).missing).flatten().tolist() == [4]
    assert torch.nonzero(~find_centroids(img, g, min_peak_fraction=0.1).missing).flatten().tolist() == \
        [1, 3, 4, 5, 7]


def test_no_lenslet_in_the_pupil():
    """2 x 2 lenslets under a 0.1 mm pupil: no lenslet centre inside; spots are still found."""
    g = LensletGeometry(0.1, 5.0, 10.0, (2, 2), 0.1)
    assert not bool(g.in_pupil().any())
    img = torch.zeros(20, 20, dtype=torch.float64)
    for r in (4, 14):
        for c in (4, 14):
            img[r - 1:r + 2, c - 1:c + 2] = 0.5
    cen = find_centroids(img, g)
    assert torch.allclose(cen.positions_px, g.reference() - 0.5, rtol=0, atol=1e-12)


# Scattered lenslets (mm, 6 mm pupil) too few for max_order: the hint names the
# highest order whose fit has condition number <= 100. Layouts where orders are
# skipped on the way down (the order two below fits too), where the next order
# down would be underdetermined, or where the condition number of a higher order
# is just over 100, or its two largest / smallest singular values differ widely.
HINT_LAYOUTS = {
    "order_below_fits": ([[0.958, -0.187], [1.939, 0.668], [1.342, -1.481], [-0.686, 0.375],
                          [-0.976, -0.217], [-1.49, -0.667], [0.562, -0.084], [-0.273, -0.427],
                          [-1.358, 0.761], [1.313, -1.335], [0.815, -1.799]], 6),
    "three_lenslets": ([[0.188, -1.476], [-0.347, 1.746], [0.998, -1.587]], 4),
    "one_weak_direction": ([[0.594, 0.796], [0.067, 0.242], [0.666, 0.724], [0.181, -0.487],
                            [-0.008, 0.713]], 5),
    "one_strong_direction": ([[-2.101, -1.618], [2.345, 0.435], [-2.163, -0.133], [1.452, -1.819],
                              [1.483, -1.362], [-0.562, -1.438], [-2.153, 1.429]], 5),
    "condition_just_over_100": ([[0.315, 0.009], [0.458, -0.007], [-0.011, 0.026], [-0.035, 0.05]], 3),
}


@pytest.mark.parametrize("name", list(HINT_LAYOUTS))
def test_hint_is_the_highest_well_conditioned_order(name):
    pos, max_order = HINT_LAYOUTS[name]
    text = _too_few(pos, max_order)
    k = int(re.search(r"expected max_order <= (\d+) \(the highest these lenslets fit", text).group(1))
    p = torch.tensor(pos, dtype=torch.float64)

    def condition(order):
        try:
            return fit_slopes(p, torch.zeros_like(p), pupil_mm=6.0, max_order=order).condition_number
        except OpticsError as e:
            assert re.search("too few lenslets|ill-conditioned", str(e))
            return math.inf

    assert condition(k) <= 100
    assert all(condition(order) > 100 for order in range(k + 1, max_order))


def test_fit_summary_lines():
    eye = Wavefront.from_zernike({(2, 0): 1.0, (3, 1): 0.2}, pupil_mm=6.0)
    g = LensletGeometry(0.5, 5.0, 10.0, (12, 12), 6.0)
    s, _ = mean_slopes(eye, g)
    s[5] = math.nan
    fit = fit_slopes(g.lenslet_mm(), s, pupil_mm=6.0, max_order=4, subaperture_mm=0.5)
    wf = fit.wavefront
    assert fit.summary().split("\n") == [
        "Shack-Hartmann fit: orders 1..4 over a 6 mm pupil at 555 nm",
        "  lenslets used 111 of 144 (excluded: 32 outside pupil, 1 no slope)",
        f"  residual {fit.residual_rms_mrad:.4g} mrad RMS, condition number 5.73",
        f"  refraction {wf.refraction()}, RMS (n>=2) 1.02 µm, HOA RMS (n>=3) 0.2 µm",
    ]
    assert wf.rms(2) == pytest.approx(math.hypot(1.0, 0.2), abs=1e-9)
    inside = g.in_pupil()
    clean = fit_slopes(g.lenslet_mm()[inside], s[inside].nan_to_num(), pupil_mm=6.0, max_order=2)
    lines = replace(clean, source="eye.csv").summary().split("\n")
    assert lines[0] == "Shack-Hartmann fit of eye.csv: orders 1..2 over a 6 mm pupil at 555 nm"
    assert lines[1] == "  lenslets used 112 of 112 (excluded: none)"


# ------------------------------------------------------------------ fit_slopes arguments

def test_fit_slopes_argument_errors():
    pos = torch.zeros(4, 2, dtype=torch.float64)
    slopes = torch.zeros(4, 2)
    with pytest.raises(ShapeError, match=r"^positions_mm: expected shape "):
        fit_slopes(torch.zeros(4, 3), slopes, pupil_mm=3.0, max_order=1)
    bad = pos.clone()
    bad[2, 1] = math.inf
    with pytest.raises(OpticsError, match=msg("positions_mm: expected finite values, got 1 non-finite "
                                              "(first at index (2, 1))")):
        fit_slopes(bad, slopes, pupil_mm=3.0, max_order=1)
    with pytest.raises(OpticsError, match=msg("pupil_mm: expected a value in (0, 1000] mm, got 0")):
        fit_slopes(pos, slopes, pupil_mm=0, max_order=1)
    for order in (0, 21, 2.5, True):
        with pytest.raises(OpticsError, match=msg(f"max_order: expected an integer in [1, 20], "
                                                  f"got {order!r}")):
            fit_slopes(pos, slopes, pupil_mm=3.0, max_order=order)
    # 1 and 20 are valid orders (one lenslet is too few for 20)
    assert fit_slopes(pos, slopes, pupil_mm=3.0, max_order=1).max_order == 1
    with pytest.raises(OpticsError, match=r"^fit_slopes: too few lenslets for max_order=20: "):
        fit_slopes(pos[:1], slopes[:1], pupil_mm=3.0, max_order=20)


def test_fit_slopes_pupil_rim_and_dtypes():
    """A lenslet on the rim of the fit pupil (to 1e-12 of r^2) is used; float32
    positions and slopes are promoted to the fit's dtype."""
    rim = 1.50000000000075  # rim^2 == 1.5^2 (1 + 1e-12) exactly
    assert rim * rim == 1.5 * 1.5 * (1 + 1e-12)
    pos = torch.tensor([[1.5, 0.0], [0.0, -rim], [0.0, 0.0]], dtype=torch.float64)
    fit = fit_slopes(pos.float(), torch.ones(3, 2, dtype=torch.float32), pupil_mm=3.0, max_order=1)
    assert fit.positions_mm.dtype == torch.float64 and fit.slopes_mrad.dtype == torch.float64
    edge = fit_slopes(pos, torch.ones(3, 2), pupil_mm=3.0, max_order=1)
    assert edge.n_used == 3 and edge.excluded["outside_pupil"] == 0
    # unit slopes in x and y are the tilts c = r / 2 = 0.75 µm
    assert edge.wavefront.coefficients[1:3].tolist() == pytest.approx([0.75, 0.75], abs=1e-12)


@pytest.mark.parametrize("layouts, order", [(("one_strong_direction", "order_below_fits"), 3),
                                             (("three_lenslets",), 2)])  # 2N - p = 27, 1
def test_fit_statistics_against_numpy_least_squares(layouts, order):
    """Condition number, fitted slopes, residual RMS and coefficient standard
    errors s^2 (A^T A)^-1 (s^2 = RSS / (2N - p)) from numpy on the design matrix
    of slope_basis, for noisy slopes on irregular layouts."""
    import numpy as np

    from vrtorch.optics.shack_hartmann import slope_basis

    pos = torch.tensor(sum((HINT_LAYOUTS[k][0] for k in layouts), []), dtype=torch.float64)
    gen = torch.Generator().manual_seed(2)
    slopes = torch.randn(pos.shape[0], 2, generator=gen, dtype=torch.float64)
    fit = fit_slopes(pos, slopes, pupil_mm=6.0, max_order=order)
    assert torch.equal(fit.positions_mm, pos) and torch.equal(fit.slopes_mrad, slopes)
    assert fit.max_order == order and bool(fit.used.all())
    p = (order + 1) * (order + 2) // 2 - 1
    A = slope_basis(pos, pupil_mm=6.0, max_order=order)[..., 1:].reshape(-1, p).numpy()
    b = slopes.reshape(-1).numpy()
    c, rss, _, sv = np.linalg.lstsq(A, b, rcond=None)
    dof = b.size - p
    assert fit.condition_number == pytest.approx(sv[0] / sv[-1], rel=1e-9)
    assert fit.condition_number == pytest.approx(np.linalg.cond(A), rel=1e-9)
    assert fit.wavefront.coefficients[1:].numpy() == pytest.approx(c, abs=1e-10)
    assert fit.fitted_slopes_mrad.reshape(-1).numpy() == pytest.approx(A @ c, abs=1e-10)
    assert fit.residual_rms_mrad == pytest.approx(math.sqrt(float(rss[0]) / pos.shape[0]), rel=1e-9)
    sigma = np.sqrt(np.diag(np.linalg.inv(A.T @ A)) * float(rss[0]) / dof)
    assert float(fit.coefficient_sigma_um[0]) == 0.0
    assert fit.coefficient_sigma_um[1:].numpy() == pytest.approx(sigma, rel=1e-9)


def test_exactly_determined_fit():
    """One lenslet, two tilts: 2N = p is enough; no spare degree of freedom, so
    the standard errors are NaN. Tilt slopes of 2/3 mrad per µm (6 mm pupil) are
    well conditioned."""
    one = torch.tensor([[0.1, 0.2]], dtype=torch.float64)
    fit = fit_slopes(one, torch.tensor([[0.3, -0.7]]), pupil_mm=3.7, max_order=1)
    assert fit.n_used == 1 and fit.condition_number == pytest.approx(1.0, abs=1e-12)
    assert float(fit.coefficient_sigma_um[0]) == 0.0 and bool(fit.coefficient_sigma_um[1:].isnan().all())
    # dW/dx = 2 c / r for c_1^1, dW/dy = 2 c / r for c_1^-1
    assert fit.wavefront.coefficients[1:].tolist() == pytest.approx([-0.7 * 1.85 / 2, 0.3 * 1.85 / 2])
    wide = fit_slopes(one, torch.tensor([[0.3, -0.7]]), pupil_mm=6.0, max_order=1)
    assert wide.condition_number == pytest.approx(1.0, abs=1e-12)


def test_too_few_message_lists_the_exclusions():
    assert _too_few([[0.0, 0.0]], 2) == (
        "fit_slopes: too few lenslets for max_order=2: 5 unknowns (Zernike j = 1..5) need at least 3 "
        "lenslets with slopes inside the 6 mm pupil, got 1 of 1 (excluded: none); expected max_order "
        "<= 1 (the highest these lenslets fit with condition number <= 100)")
    pos = torch.tensor([[0.0, 0.0], [5.0, 0.0], [1.0, 1.0]], dtype=torch.float64)
    slopes = torch.tensor([[0.0, 0.0], [0.0, 0.0], [math.nan, 0.0]])
    with pytest.raises(OpticsError, match=re.escape("got 1 of 3 (excluded: 1 outside_pupil, 1 no_slope);")):
        fit_slopes(pos, slopes, pupil_mm=6.0, max_order=2)


def test_blocked_lenslets_as_indices_sets_and_masks():
    g = small()
    eye = Wavefront.from_zernike({(2, 0): 0.01}, pupil_mm=0.3)
    for blocked in ({0, 4}, [0, 4], torch.tensor([0, 4])):
        cen = find_centroids(simulate_sensor(eye, g, blocked=blocked), g)
        assert torch.nonzero(cen.missing).flatten().tolist() == [0, 4]
    for bad in ([9], [-1], [3, 12]):
        wrong = [i for i in bad if not 0 <= i < 9]
        for name in ("blocked", "saturated"):
            with pytest.raises(OpticsError, match=msg(f"{name}: expected lenslet indices in [0, 8], "
                                                      f"got {wrong}")):
                simulate_sensor(eye, g, **{name: bad})
    with pytest.raises(ShapeError, match=msg("saturated: expected shape (9,) or (3, 3) bool, or lenslet "
                                             "indices, got (4,)")):
        simulate_sensor(eye, g, saturated=torch.zeros(4, dtype=torch.bool))


@pytest.mark.parametrize("kw, text", [
    ({"peak": 0}, "peak: expected a value in (0, 1e+06], got 0"),
    ({"peak": 1e6 + 0.5}, "peak: expected a value in (0, 1e+06], got 1000000.5"),
    ({"saturation_gain": 0}, "saturation_gain: expected a value in (0, 1e+06], got 0"),
    ({"saturation_gain": 1e6 + 0.5}, "saturation_gain: expected a value in (0, 1e+06], got 1000000.5"),
    ({"spot_sigma_um": 0}, "spot_sigma_um: expected a value in (0, 10000] µm, got 0"),
    ({"spot_sigma_um": 1e4 + 0.5}, "spot_sigma_um: expected a value in (0, 10000] µm, got 10000.5"),
])
def test_simulate_sensor_argument_errors(kw, text):
    with pytest.raises(OpticsError, match=msg(text)):
        simulate_sensor(Wavefront.from_zernike({(2, 0): 0.01}, pupil_mm=0.3), small(), **kw)


def test_simulated_spot_energy_and_saturation_gain():
    """A flat wavefront's spot is a pixel-integrated Gaussian centred between
    four pixels: its energy is peak / erf(1 / (2 sqrt(2) sigma))^2 (sigma in px),
    so that a spot centred on a pixel would peak at `peak`; `saturated` spots are
    saturation_gain (default 4) times brighter."""
    g = small()
    flat = Wavefront.from_zernike({(2, 0): 0.0}, pupil_mm=0.3)
    for sigma_um in (15.0, None):
        img = simulate_sensor(flat, g, peak=0.05, spot_sigma_um=sigma_um, dtype=torch.float64)[0]
        sig = (15.0 if sigma_um else 0.376 * 0.555 * 5.0 / 0.1) / 10.0
        energy = 0.05 / math.erf(1 / (2 * math.sqrt(2) * sig)) ** 2
        assert float(window(img, 4).sum()) == pytest.approx(energy, rel=1e-3)
    base = simulate_sensor(flat, g, peak=0.05, dtype=torch.float64)[0]
    for gain in (None, 0.5):
        kw = {} if gain is None else {"saturation_gain": gain}
        img = simulate_sensor(flat, g, peak=0.05, saturated=[4], dtype=torch.float64, **kw)[0]
        assert float(window(img, 4).max()) == pytest.approx((gain or 4.0) * float(window(base, 4).max()),
                                                             rel=1e-12)


def test_simulate_sensor_samples_and_tiny_spots():
    """samples=1 puts each spot at the slope of the lenslet's centre, not the
    mean over its sub-aperture (0.03 mrad apart here for coma)."""
    g, eye, _ = _small_eye_image()
    img = simulate_sensor(eye, g, spot_sigma_um=10.0, samples=1, dtype=torch.float64)
    cen = find_centroids(img, g, threshold=0.0)
    pos = g.lenslet_mm()
    full = pos.abs().max(1).values < 0.2  # the 16 fully lit sub-apertures
    gx, gy = eye.gradient(pos[:, 0], pos[:, 1])
    err = (cen.slopes_mrad - torch.stack([gx, gy], 1))[full]
    assert int(full.sum()) == 16 and float(err.abs().max()) < 5e-3  # ~6e-4 (the 3 sigma threshold)
    # a spot far under a pixel (sigma 0.5 µm = 0.05 px) holds `peak` in all (here over 4 pixels)
    tiny = simulate_sensor(Wavefront.from_zernike({(2, 0): 0.0}, pupil_mm=0.3), small(), peak=0.5,
                           spot_sigma_um=0.5, dtype=torch.float64)[0]
    assert float(window(tiny, 4).sum()) == pytest.approx(0.5, rel=1e-9)


def test_light_falling_off_the_sensor_is_lost():
    """Broad spots (sigma 3 px) in the corner lenslets 0 and 8: the image holds
    each spot's energy (times its lit fraction) times the Gaussian mass over the
    sensor's extent [-0.5, 29.5] in each axis (about 95 %); nothing else is lost
    or added."""
    g = small()
    flat = Wavefront.from_zernike({(2, 0): 0.0}, pupil_mm=0.3)
    img = simulate_sensor(flat, g, peak=0.05, spot_sigma_um=30.0, blocked=[1, 2, 3, 4, 5, 6, 7],
                          dtype=torch.float64)[0]
    sig = 3.0
    phi = lambda x: 0.5 * (1 + math.erf(x / math.sqrt(2)))  # noqa: E731
    energy = 0.05 / math.erf(1 / (2 * math.sqrt(2) * sig)) ** 2
    on_sensor = (phi((29.5 - 4.5) / sig) - phi((-0.5 - 4.5) / sig)) ** 2  # the same for (24.5, 24.5)
    fill = mean_slopes(flat, g)[1]
    assert float(img.sum()) == pytest.approx(float(fill[0] + fill[8]) * energy * on_sensor, rel=1e-9)
    assert float(img[0, 0]) > 0 and float(img[29, 29]) > 0


ALL = list(range(9))  # every lenslet blocked: a dark frame


def test_dark_frame_noise_statistics():
    """Dark frames (every lenslet blocked), 900 pixels: photon noise on the
    background, mean b and variance (b fw + r^2) / fw^2; read noise alone
    (b = 0, r = 1 e-) is a Gaussian clipped at 0: half the pixels 0, mean
    phi(0) / fw = 0.3989 / fw. Bounds are 4 standard errors."""
    g, flat = small(), Wavefront.from_zernike({(2, 0): 0.0}, pupil_mm=0.3)
    fw, b, r = 400.0, 0.25, 3.0
    img = simulate_sensor(flat, g, blocked=ALL, dtype=torch.float64,
                          noise=SensorNoise(full_well_e=fw, read_noise_e=r, background=b))[0]
    var = (b * fw + r * r) / fw ** 2
    assert float(img.mean()) == pytest.approx(b, abs=4 * math.sqrt(var / 900))
    assert float(img.var()) == pytest.approx(var, rel=4 * math.sqrt(2 / 899))
    read = simulate_sensor(flat, g, blocked=ALL, dtype=torch.float64,
                           noise=SensorNoise(full_well_e=fw, read_noise_e=1.0, background=0.0))[0]
    assert float((read > 0).double().mean()) == pytest.approx(0.5, abs=4 * 0.5 / 30)
    assert float(read.mean()) * fw == pytest.approx(1 / math.sqrt(2 * math.pi), abs=4 * 0.584 / 30)


def test_noise_is_reproducible_from_its_generator():
    g, eye = small(), Wavefront.from_zernike({(2, 0): 0.01}, pupil_mm=0.3)
    noise = SensorNoise(full_well_e=1000.0, read_noise_e=5.0, background=0.1)
    run = lambda seed=None: simulate_sensor(  # noqa: E731
        eye, g, noise=noise, generator=None if seed is None else torch.Generator().manual_seed(seed))
    assert torch.equal(run(), run()) and torch.equal(run(), run(0))  # default: seed 0
    assert torch.equal(run(1), run(1)) and not torch.equal(run(1), run(2))
    with torch.random.fork_rng():  # the global generator plays no part
        torch.manual_seed(123)
        a = run(1)
        torch.manual_seed(456)
        assert torch.equal(a, run(1)) and torch.equal(run(), run(0))


def test_lenslets_on_the_pupil_rim_are_inside():
    rim = 1.50000000000075  # rim^2 == 1.5^2 (1 + 1e-12) exactly
    for pitch in (1.5, rim):  # edge lenslet centres at exactly r, and at r to 1e-12 of r^2
        g = LensletGeometry(pitch, 5.0, pitch * 250.0, (3, 3), 3.0)
        assert g.in_pupil().tolist() == [False, True, False, True, True, True, False, True, False]


def test_mean_slopes_of_a_smaller_lit_pupil():
    """6 x 6 lenslets lit over 0.5 of a 0.6 mm wavefront pupil: slopes are the
    mean gradient over the lit part of each sub-aperture (a dense midpoint
    average), 0 where none is lit; fill is the lit fraction on a 16 x 16
    midpoint grid."""
    g = LensletGeometry(0.1, 5.0, 10.0, (6, 6), 0.5)
    eye = Wavefront.from_zernike({(2, 0): 0.05, (2, 2): 0.03, (1, 1): 0.01}, pupil_mm=0.6)
    slopes, fill = mean_slopes(eye, g)
    pos = g.lenslet_mm()
    u = (torch.arange(16, dtype=torch.float64) + 0.5) / 16 - 0.5
    dense = (torch.arange(200, dtype=torch.float64) + 0.5) / 200 - 0.5
    for k in range(36):
        U, V = torch.meshgrid(u * 0.1 + pos[k, 0], u * 0.1 + pos[k, 1], indexing="ij")
        assert float(fill[k]) == float((U.square() + V.square() <= 0.25 ** 2).double().mean())
        X, Y = torch.meshgrid(dense * 0.1 + pos[k, 0], dense * 0.1 + pos[k, 1], indexing="ij")
        lit = X.square() + Y.square() <= 0.25 ** 2
        if not bool(lit.any()):
            assert slopes[k].tolist() == [0.0, 0.0] and float(fill[k]) == 0.0
            continue
        gx, gy = eye.gradient(X[lit], Y[lit])
        mean = torch.stack([gx.mean(), gy.mean()])
        if bool(lit.all()):  # the gradient is linear (order 2): 4 x 4 nodes give its mean exactly
            assert torch.allclose(slopes[k], mean, rtol=0, atol=1e-9)
        else:  # 4 x 4 nodes clipped to the lit disk: nearer the lit part's mean than the square's
            cx, cy = eye.gradient(pos[k, :1], pos[k, 1:])
            square = torch.cat([cx, cy])
            assert float((slopes[k] - mean).norm()) < float((slopes[k] - square).norm())
    assert int((fill == 0).sum()) == 4
    f32, _ = mean_slopes(eye, g, dtype=torch.float32)
    assert f32.dtype == torch.float32 and torch.allclose(f32.double(), slopes, atol=1e-6)


def test_mean_slopes_pupil_limit():
    g = LensletGeometry(0.1, 5.0, 10.0, (3, 3), 0.29 * (1 + 1e-12))
    assert mean_slopes(Wavefront.from_zernike({(2, 0): 0.1}, pupil_mm=0.29), g)[0].shape == (9, 2)
    with pytest.raises(OpticsError, match=msg("geometry pupil_mm 0.3 mm: expected at most the wavefront's "
                                              "measured pupil 0.29 mm (no extrapolation)")):
        mean_slopes(Wavefront.from_zernike({(2, 0): 0.1}, pupil_mm=0.29), small())


def test_simulated_image_range_and_dtype():
    g, flat = small(), Wavefront.from_zernike({(2, 0): 0.0}, pupil_mm=0.3)
    img = simulate_sensor(flat, g, peak=0.5, saturated=[4])  # 4 x 0.5 saturates
    assert img.shape == (1, 30, 30) and img.dtype == torch.float32
    assert float(img.max()) == 1.0 and float(window(img[0], 0).max()) < 0.5


def test_two_nodes_average_a_quadratic_gradient_exactly():
    """Coma has a quadratic gradient: a 2 x 2 Gauss-Legendre rule gives its mean
    over a full sub-aperture exactly, which is not the gradient at the centre."""
    g = LensletGeometry(0.1, 5.0, 10.0, (6, 6), 0.6)
    eye = Wavefront.from_zernike({(3, 1): 0.05}, pupil_mm=0.6)
    slopes, _ = mean_slopes(eye, g, samples=2)
    k = g.index(1, 1)  # centre (-0.15, 0.15): fully lit
    x0, y0 = (float(v) for v in g.lenslet_mm()[k])
    dense = (torch.arange(400, dtype=torch.float64) + 0.5) / 400 - 0.5
    X, Y = torch.meshgrid(dense * 0.1 + x0, dense * 0.1 + y0, indexing="ij")
    gx, gy = eye.gradient(X.flatten(), Y.flatten())
    assert slopes[k].tolist() == pytest.approx([float(gx.mean()), float(gy.mean())], abs=1e-6)
    cx, cy = eye.gradient(torch.tensor([x0]), torch.tensor([y0]))
    assert abs(float(slopes[k, 0] - cx)) > 1e-3


# ------------------------------------------------------------------ the pupil's rim


def test_a_grid_point_exactly_on_the_rim_is_lit():
    # A 1 mm lenslet centred at (23/32, 31/32) mm: its 16 x 16 midpoints are dyadic, so
    # every distance below is exact in float64. Two of them, (3/4, 1) and (1, 3/4), lie
    # exactly on the rim of a 2.5 mm pupil (radius^2 = 25/16) and count as lit.
    from fractions import Fraction

    from vrtorch.optics.shack_hartmann import _fill_fraction

    x0, y0 = Fraction(23, 32), Fraction(31, 32)
    u = [Fraction(2 * i + 1, 32) - Fraction(1, 2) for i in range(16)]
    d2 = [(x0 + a) ** 2 + (y0 + b) ** 2 for a in u for b in u]
    assert sum(d == Fraction(25, 16) for d in d2) == 2
    lit = sum(d <= Fraction(25, 16) for d in d2)
    pos = torch.tensor([[23 / 32, 31 / 32]], dtype=torch.float64)
    assert _fill_fraction(pos, 1.0, 2.5).tolist() == [lit / 256]


def test_a_quadrature_node_on_the_rim_counts_as_inside():
    # The aperture drawn through one Gauss node of a rim lenslet (to rounding): the node
    # is inside, as with a slightly larger aperture, not as with a slightly smaller one.
    import numpy as np

    pos = torch.tensor([[2.2, 0.9]], dtype=torch.float64)
    u = np.polynomial.legendre.leggauss(4)[0]
    node = pos[0] + torch.tensor([u[3], u[0]], dtype=torch.float64) * 0.25  # outermost in x
    rim = 2 * float(node.square().sum().sqrt())
    kw = dict(pupil_mm=6.0, max_order=4, subaperture_mm=0.5, samples=4)
    on = slope_basis(pos, aperture_mm=rim, **kw)
    assert torch.equal(on, slope_basis(pos, aperture_mm=rim * (1 + 1e-10), **kw))
    assert not torch.allclose(on, slope_basis(pos, aperture_mm=rim * (1 - 1e-10), **kw), rtol=1e-6)


def test_a_lenslet_lit_between_its_nodes_takes_the_slope_at_its_centre():
    # A 0.5 mm lenslet on the diagonal whose corner reaches 16 µm into a 6 mm pupil:
    # every Gauss node is dark, so the lenslet falls back to its centre (weight 1).
    c = 2.36
    pos = torch.tensor([[c, c]], dtype=torch.float64)
    assert math.hypot(c - 0.25, c - 0.25) < 3.0 < math.hypot(c - 0.25 * 0.8611363, c - 0.25 * 0.8611363)
    kw = dict(pupil_mm=6.0, max_order=4, aperture_mm=6.0)
    fallback = slope_basis(pos, subaperture_mm=0.5, samples=4, **kw)
    assert torch.isfinite(fallback).all()
    torch.testing.assert_close(fallback, slope_basis(pos, subaperture_mm=None, **kw), rtol=1e-13, atol=1e-15)
