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

import pytest
import torch

from vrtorch.errors import OpticsError
from vrtorch.optics.shack_hartmann import (
    LensletGeometry,
    SensorNoise,
    find_centroids,
    fit_slopes,
    fit_spot_image,
    mean_slopes,
    simulate_sensor,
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
