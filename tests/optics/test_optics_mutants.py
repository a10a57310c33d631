"""Pins for vrtorch/optics behaviour that mutation testing found unguarded (issue 12).

- ``slope_basis``: closed-form x/y derivatives of low-order unit-RMS Zernike
  terms at chosen lenslet centres, with and without a sub-aperture average
  (Gauss-Legendre is exact for the polynomial derivatives of low order), the
  default 4-node rule, output dtype, and the exact argument-error messages.
- ``LensletGeometry``: grid bounds at both ends, malformed grids, lenslet
  centres and pupil-to-pixel conversion worked out by hand (any batch shape),
  the reference dtype, and no warnings from building the lenslet grid.
- ``Wavefront.rescale``: the wavelength label survives; at MAX_ORDER the result
  is the float64 monomial solve correctly rounded to float32.
"""
from __future__ import annotations

import math
import subprocess
import sys
import warnings

import pytest
import torch

from vrtorch.errors import OpticsError, ShapeError
from vrtorch.optics.monomials import MAX_ORDER
from vrtorch.optics.shack_hartmann import LensletGeometry, slope_basis
from vrtorch.optics.wavefront import Wavefront
from vrtorch.optics.zernike import num_terms

S3, S6, S8 = math.sqrt(3.0), math.sqrt(6.0), math.sqrt(8.0)


def _closed_form(x: float, y: float, r: float) -> tuple[list[float], list[float]]:
    """(dZ_j/dx, dZ_j/dy) in mrad per µm for j = 0..5 (order <= 2) at (x, y) mm,
    unit disk of radius r mm; OSA order Z1 = 2y, Z2 = 2x, Z3 = sqrt6 2xy,
    Z4 = sqrt3 (2 rho^2 - 1), Z5 = sqrt6 (x^2 - y^2) in unit coordinates."""
    u, v = x / r, y / r
    gx = [0.0, 0.0, 2.0, 2 * S6 * v, 4 * S3 * u, 2 * S6 * u]
    gy = [0.0, 2.0, 0.0, 2 * S6 * u, 4 * S3 * v, -2 * S6 * v]
    return [g / r for g in gx], [g / r for g in gy]


POINTS = [(0.0, 0.0), (0.9, -0.3), (-1.2, 0.6)]


def test_slope_basis_matches_closed_form_derivatives_at_lenslet_centres():
    b = slope_basis(POINTS, pupil_mm=5.0, max_order=2)
    assert b.shape == (3, 2, num_terms(2)) and b.dtype == torch.float64
    for k, (x, y) in enumerate(POINTS):
        gx, gy = _closed_form(x, y, 2.5)
        torch.testing.assert_close(b[k, 0], torch.tensor(gx, dtype=torch.float64),
                                   rtol=1e-12, atol=1e-14)
        torch.testing.assert_close(b[k, 1], torch.tensor(gy, dtype=torch.float64),
                                   rtol=1e-12, atol=1e-14)
    assert torch.all(b[:, :, 0] == 0)  # piston is unobservable


def test_sub_aperture_average_of_order_2_and_3_derivatives():
    # Order <= 2: derivatives are linear, their mean over a full square is the
    # value at its centre. Order 3 (vertical coma Z7 = sqrt8 (3 rho^2 - 2) y):
    # dZ7/dx = sqrt8 6uv, dZ7/dy = sqrt8 (3u^2 + 9v^2 - 2); the mean of u^2 over
    # a square of side s (in unit coordinates) around u0 is u0^2 + s^2 / 12.
    r, side = 3.0, 0.4
    b = slope_basis(POINTS, pupil_mm=2 * r, max_order=3, subaperture_mm=side)
    centre = slope_basis(POINTS, pupil_mm=2 * r, max_order=3)
    torch.testing.assert_close(b[:, :, :6], centre[:, :, :6], rtol=1e-12, atol=1e-14)
    s2 = (side / r) ** 2 / 12
    for k, (x, y) in enumerate(POINTS):
        u, v = x / r, y / r
        gx = S8 * 6 * u * v / r
        gy = S8 * (3 * (u * u + s2) + 9 * (v * v + s2) - 2) / r
        assert b[k, 0, 7].item() == pytest.approx(gx, rel=1e-12, abs=1e-14)
        assert b[k, 1, 7].item() == pytest.approx(gy, rel=1e-12, abs=1e-14)
        # the centre value lacks the s^2 / 12 terms
        assert abs(centre[k, 1, 7].item() - gy) > 1e-3


def test_default_rule_is_four_nodes_per_side():
    # At order 10 (derivatives of degree 9 > 2 * 4 - 1) 4 and 5 nodes differ.
    kw = dict(pupil_mm=6.0, max_order=10, subaperture_mm=0.5)
    four = slope_basis([(0.7, 0.2)], samples=4, **kw)
    assert not torch.allclose(four, slope_basis([(0.7, 0.2)], samples=5, **kw), rtol=0, atol=1e-12)
    assert torch.equal(slope_basis([(0.7, 0.2)], **kw), four)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_slope_basis_output_dtype_follows_the_argument(dtype):
    for pos in ([(0.5, 0.25)], torch.tensor([[0.5, 0.25]], dtype=torch.float32),
                torch.tensor([[0.5, 0.25]], dtype=torch.float64)):
        assert slope_basis(pos, pupil_mm=4.0, max_order=2, dtype=dtype).dtype == dtype
    assert slope_basis([(0.5, 0.25)], pupil_mm=4.0, max_order=2).dtype == torch.float64


def test_slope_basis_shape_error_message():
    with pytest.raises(ShapeError) as info:
        slope_basis([(0.0, 0.0, 1.0)], pupil_mm=4.0, max_order=2)
    assert str(info.value) == "positions_mm: expected shape (N, 2), got (1, 3)"


@pytest.mark.parametrize("pupil", [0.0, -1.0, 1001.0])
def test_slope_basis_pupil_error_message(pupil):
    with pytest.raises(OpticsError) as info:
        slope_basis([(0.0, 0.0)], pupil_mm=pupil, max_order=2)
    assert str(info.value) == f"pupil_mm: expected a value in (0, 1000] mm, got {pupil!r}"


# ------------------------------------------------------------ LensletGeometry

@pytest.mark.parametrize("grid", [(1, 1000), (1000, 1), (1, 1)])
def test_grid_bounds_are_inclusive(grid):
    g = LensletGeometry(0.1, 5.0, 10.0, grid, 0.1)
    assert g.grid == grid and g.n_lenslets == grid[0] * grid[1]


@pytest.mark.parametrize("grid", [None, 3, (1, 2, 3), ("a", 2), (0, 2), (2, 1001), (1.5, 2)])
def test_bad_grids_raise_the_range_message(grid):
    with pytest.raises(OpticsError) as info:
        LensletGeometry(0.1, 5.0, 10.0, grid, 0.1)
    assert str(info.value) == f"grid (rows, cols): expected two integers in [1, 1000], got {grid!r}"


def _geometry(**kw) -> LensletGeometry:
    # 2 rows x 3 cols, pitch 0.4 mm = 40 px (10 µm pixels): image 80 x 120, axis (59.5, 39.5)
    return LensletGeometry(0.4, 5.0, 10.0, (2, 3), 0.8, **kw)


def test_lenslet_centres_by_hand_and_without_warnings():
    g = _geometry()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        p = g.lenslet_mm()
    want = [[-0.4, 0.2], [0.0, 0.2], [0.4, 0.2], [-0.4, -0.2], [0.0, -0.2], [0.4, -0.2]]
    torch.testing.assert_close(p, torch.tensor(want, dtype=torch.float64), rtol=0, atol=1e-15)
    assert g.lenslet_mm(torch.float32).dtype == torch.float32


def test_pupil_to_px_keeps_any_batch_shape():
    g = _geometry()
    xy = torch.tensor([[[0.0, 0.0], [0.1, 0.2], [-0.3, 0.0]],
                       [[0.0, -0.1], [0.5, 0.5], [-0.2, -0.4]]], dtype=torch.float64)
    px = g.pupil_to_px(xy)  # col = 59.5 + 100 x, row = 39.5 - 100 y
    want = [[[59.5, 39.5], [69.5, 19.5], [29.5, 39.5]],
            [[59.5, 49.5], [109.5, -10.5], [39.5, 79.5]]]
    torch.testing.assert_close(px, torch.tensor(want, dtype=torch.float64), rtol=0, atol=1e-12)
    one = g.pupil_to_px(torch.tensor([0.1, -0.1], dtype=torch.float64))
    torch.testing.assert_close(one, torch.tensor([69.5, 49.5], dtype=torch.float64),
                               rtol=0, atol=1e-12)


def test_reference_dtype_with_measured_reference():
    ref = _geometry().reference() + 0.25
    g = _geometry(reference_px=ref)
    assert g.reference(torch.float32).dtype == torch.float32
    torch.testing.assert_close(g.reference(torch.float32), ref.float(), rtol=0, atol=0)


# ------------------------------------------------------------ Wavefront.rescale

def test_rescale_keeps_the_wavelength():
    c = torch.zeros(num_terms(4), dtype=torch.float64)
    c[4], c[12] = 1.0, 0.2
    w = Wavefront(c, 6.0, 840.0).rescale(4.0)
    assert w.wavelength_nm == 840.0 and w.pupil_mm == 4.0
    e = 4.0 / 6.0  # c40' = e^4 c40, c20' = e^2 (c20 + sqrt15 c40 (e^2 - 1))
    assert w.coefficients[12].item() == pytest.approx(0.2 * e ** 4, rel=1e-12)
    assert w.coefficients[4].item() == pytest.approx(
        e * e * (1.0 + math.sqrt(15.0) * 0.2 * (e * e - 1)), rel=1e-12)


def test_rescale_at_max_order_is_the_float64_solve_rounded():
    # Up to MAX_ORDER float32 coefficients are rescaled in float64 and rounded.
    J = num_terms(MAX_ORDER)
    c32 = (torch.linspace(-1, 1, J, dtype=torch.float64) * torch.arange(J).remainder(5)).float()
    got = Wavefront(c32, 6.0).rescale(4.5).coefficients
    want = Wavefront(c32.double(), 6.0).rescale(4.5).coefficients.float()
    assert got.dtype == torch.float32 and torch.equal(got, want)


def test_building_the_lenslet_grid_warns_nothing():
    # torch warns once per process about meshgrid without ``indexing``: check a fresh one.
    code = ("from vrtorch.optics.shack_hartmann import LensletGeometry\n"
            "LensletGeometry(0.4, 5.0, 10.0, (2, 3), 0.8).lenslet_mm()\n")
    run = subprocess.run([sys.executable, "-W", "error", "-c", code], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
