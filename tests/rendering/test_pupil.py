"""Pupil rays of the accumulation renderers against closed forms: the defocus
slope 4 sqrt(3) c x / R^2, the Stiles-Crawford weight 10^(-0.041 r^2), the
spectral groups of psf_stack, and a ray's pixel shift."""
import math

import pytest
import torch

from vrtorch import Wavefront
from vrtorch.optics.chromatic import DEFAULT_WAVELENGTHS_NM, channel_weights, lca_diopters
from vrtorch.rendering.pupil import pupil_rays, shift_px, spectral_groups


def test_without_chromatic_aberration_one_group_of_weight_one():
    eye = Wavefront.from_zernike({(2, 0): 0.5}, pupil_mm=4.0, wavelength_nm=600.0)
    weights, chroma = spectral_groups(eye, "rgb", False, 3, torch.float32)
    assert torch.equal(weights, torch.ones(3, 1)) and torch.equal(chroma, torch.zeros(1, dtype=torch.float64))
    weights, chroma = spectral_groups(eye, "rgb", False, 3, torch.float64)
    assert weights.dtype == torch.float64 and chroma.dtype == torch.float64  # the weights in the given dtype


def test_mono_is_555nm_and_rgb_the_16_display_groups_each_with_its_chromatic_shift():
    eye = Wavefront.from_zernike({(2, 0): 0.5}, pupil_mm=4.0, wavelength_nm=600.0)
    weights, chroma = spectral_groups(eye, "mono", True, 2, torch.float64)
    assert torch.equal(weights, torch.ones(2, 1, dtype=torch.float64)) and weights.dtype == torch.float64
    assert chroma.shape == (1,) and float(chroma[0]) == pytest.approx(lca_diopters(555.0) - lca_diopters(600.0))
    assert float(chroma[0]) < 0  # shorter than the reference wavelength: more myopic
    weights, chroma = spectral_groups(eye, "rgb", True, 3, torch.float32)
    assert weights.dtype == torch.float32 and weights.shape == (3, 16)
    torch.testing.assert_close(weights, torch.as_tensor(channel_weights("rgb", DEFAULT_WAVELENGTHS_NM),
                                                        dtype=torch.float32))
    want = lca_diopters(list(DEFAULT_WAVELENGTHS_NM)) - lca_diopters(600.0)
    torch.testing.assert_close(chroma, torch.as_tensor(want, dtype=torch.float64), rtol=1e-12, atol=0)


def test_rays_carry_the_defocus_slope_and_the_stiles_crawford_weight():
    c, R = 0.5, 2.0
    eye = Wavefront.from_zernike({(2, 0): c}, pupil_mm=2 * R)
    rays = pupil_rays(eye, samples=400, replicates=2, channels="mono", chromatic=False, C=1, seed=3,
                      stiles_crawford=True, dtype=torch.float64)
    assert (rays.replicates, rays.groups, rays.per_set, rays.samples) == (2, 1, 196, 392)  # 200 -> 14^2
    r2 = rays.x ** 2 + rays.y ** 2
    assert float(r2.max()) <= R * R and float(r2.max()) > 0.9 * R * R
    # W = c sqrt(3) (2 r^2 / R^2 - 1) um, so dW/dx = 4 sqrt(3) c x / R^2 mrad.
    torch.testing.assert_close(rays.gx, 4 * math.sqrt(3) * c * rays.x / R ** 2, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(rays.gy, 4 * math.sqrt(3) * c * rays.y / R ** 2, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(rays.weight, 10 ** (-0.041 * r2), rtol=1e-12, atol=0)
    plain = pupil_rays(eye, samples=400, replicates=2, channels="mono", chromatic=False, C=1, seed=3,
                       stiles_crawford=False, dtype=torch.float64)
    assert torch.equal(plain.x, rays.x) and torch.equal(plain.weight, torch.ones_like(rays.x))
    other = pupil_rays(eye, samples=400, replicates=2, channels="mono", chromatic=False, C=1, seed=4,
                       stiles_crawford=False, dtype=torch.float64)
    assert not torch.equal(other.x, rays.x)
    # The two replicates are independent sets, not one set twice.
    assert not torch.equal(rays.x[0], rays.x[1])


def test_a_float32_eyes_rays_are_traced_in_float64():
    # Rays are float64 on the CPU whatever the eye's dtype: its (float32) coefficient,
    # exactly, in the closed-form slope 4 sqrt(3) c x / R^2.
    c, R = 0.3, 2.0
    eye = Wavefront.from_zernike({(2, 0): c}, pupil_mm=2 * R).to(dtype=torch.float32)
    rays = pupil_rays(eye, samples=400, replicates=2, channels="mono", chromatic=False, C=1, seed=3,
                      stiles_crawford=False, dtype=torch.float32)
    c32 = float(torch.tensor(c, dtype=torch.float32))
    assert rays.gx.dtype == torch.float64 and rays.gy.dtype == torch.float64
    torch.testing.assert_close(rays.gx, 4 * math.sqrt(3) * c32 * rays.x / R ** 2, rtol=1e-12, atol=1e-15)
    torch.testing.assert_close(rays.gy, 4 * math.sqrt(3) * c32 * rays.y / R ** 2, rtol=1e-12, atol=1e-15)


def test_samples_split_into_whole_sets_before_rounding_to_a_square():
    # 13 rays in 2 sets: 6 each (not 6.5), whose nearest square is 4 (6.5's is 9).
    eye = Wavefront.from_zernike({(2, 0): 0.5}, pupil_mm=4.0)
    rays = pupil_rays(eye, samples=13, replicates=2, channels="mono", chromatic=False, C=1, seed=0,
                      stiles_crawford=False, dtype=torch.float64)
    assert (rays.replicates, rays.per_set) == (2, 4)


def test_rgb_rays_split_into_16_groups_and_the_eyes_own_pupil():
    eye = Wavefront.from_zernike({(2, 0): 0.5}, pupil_mm=5.0)
    rays = pupil_rays(eye, samples=2 * 16 * 100, replicates=2, channels="rgb", chromatic=True, C=3, seed=0,
                      stiles_crawford=False, dtype=torch.float32)
    assert (rays.replicates, rays.groups, rays.per_set) == (2, 16, 100)
    assert rays.channel_weights.shape == (3, 16) and rays.channel_weights.dtype == torch.float32
    assert rays.x.dtype == torch.float64 and float(rays.x.abs().max()) > 2.25  # a 2.5 mm radius
    assert not torch.equal(rays.x[0, 0], rays.x[0, 1])  # each group its own set
    few = pupil_rays(eye, samples=10, replicates=4, channels="rgb", chromatic=True, C=3, seed=0,
                     stiles_crawford=False, dtype=torch.float32)
    assert few.per_set == 1  # at least one ray per set


def test_a_ray_shifts_content_by_its_angle_over_the_pitch_rows_growing_down():
    x, y = torch.tensor([1.0]), torch.tensor([2.0])
    gx, gy = torch.tensor([0.5]), torch.tensor([-0.5])
    cols, rows = shift_px(x, y, gx, gy, torch.tensor([0.25]), 0.5)
    # u = grad W - d x = (0.5 - 0.25, -0.5 - 0.5) mrad: 0.5 px right, 2 px down.
    assert cols.tolist() == [0.5] and rows.tolist() == [2.0]
