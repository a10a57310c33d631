"""Zernike expansions as x-y polynomials (the ray trace's fast gradient)."""
import math

import pytest
import torch
from torch.autograd import gradcheck

from vrtorch import Wavefront
from vrtorch.errors import OpticsError
from vrtorch.optics.monomials import MAX_ORDER, MonomialGradient, zernike_to_monomials
from vrtorch.optics.zernike import nm_to_ansi, num_terms, zernike_basis, zernike_sum
from vrtorch.psf.rays import PupilProbe


def test_low_orders_in_closed_form():
    """Z2_0 = sqrt3 (2x^2 + 2y^2 - 1), Z1_1 = 2x, Z2_2 = sqrt6 (x^2 - y^2), Z2_-2 = 2 sqrt6 xy;
    columns ordered 1, x, y, x^2, xy, y^2."""
    M = zernike_to_monomials(2)
    s3, s6 = math.sqrt(3), math.sqrt(6)
    assert M[nm_to_ansi(2, 0)].tolist() == pytest.approx([-s3, 0, 0, 2 * s3, 0, 2 * s3])
    assert M[nm_to_ansi(1, 1)].tolist() == pytest.approx([0, 2, 0, 0, 0, 0])
    assert M[nm_to_ansi(2, 2)].tolist() == pytest.approx([0, 0, 0, s6, 0, -s6])
    assert M[nm_to_ansi(2, -2)].tolist() == pytest.approx([0, 0, 0, 0, 2 * s6, 0])


@pytest.mark.parametrize("order", [1, 3, 7, MAX_ORDER])
def test_gradient_equals_the_recursion(order):
    g = torch.Generator().manual_seed(order)
    c = torch.randn(num_terms(order), generator=g, dtype=torch.float64)
    r = torch.rand(5000, generator=g, dtype=torch.float64).sqrt()
    t = torch.rand(5000, generator=g, dtype=torch.float64) * 2 * math.pi
    x, y = r * torch.cos(t), r * torch.sin(t)
    _, gx, gy = zernike_sum(c, x, y, grad=True)
    mx, my = MonomialGradient(c)(x, y)
    scale = float(torch.cat([gx, gy]).abs().max())
    assert float((mx - gx).abs().max()) < 1e-12 * scale and float((my - gy).abs().max()) < 1e-12 * scale


def test_differentiable_in_the_coefficients():
    x = torch.linspace(-0.7, 0.7, 5, dtype=torch.float64)
    c = torch.randn(num_terms(4), dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    assert gradcheck(lambda c: MonomialGradient(c)(x, 0.3 * x), (c.requires_grad_(True),))


def test_probe_slopes_use_it_up_to_max_order_then_the_recursion():
    probe = PupilProbe(n=64)
    eye = Wavefront.from_zernike({(2, 0): 0.5, (3, 1): 0.2, (6, -2): 0.05}, pupil_mm=5.0)
    x, y = probe.x * eye.radius_mm, probe.y * eye.radius_mm  # mm, rim included
    got = probe.slopes(eye)
    for g, want in zip(got, eye.gradient(x, y)):
        assert torch.allclose(g, want, rtol=1e-12, atol=1e-13)
    assert torch.equal(probe.slopes(eye, MonomialGradient(eye.coefficients)), got)
    high = Wavefront.from_zernike({(MAX_ORDER + 1, 1): 0.01}, pupil_mm=5.0)
    assert torch.equal(probe.slopes(high), torch.stack(high.gradient(x, y)))
    assert probe.slopes(high.to(dtype=torch.float32)).dtype == torch.float64  # whatever the eye's dtype
    with pytest.raises(OpticsError, match="MAX_ORDER"):
        MonomialGradient(high.coefficients)


def test_the_probe_holds_its_stratified_points_and_the_rim_every_half_degree():
    probe = PupilProbe()
    assert probe.x.shape == probe.y.shape == (4096 + 720,) and probe.x.dtype == torch.float64
    inner = probe.x[:4096].square() + probe.y[:4096].square()
    assert float(inner.max()) <= 1.0
    angle = torch.rad2deg(torch.atan2(probe.y[4096:], probe.x[4096:])) % 360
    torch.testing.assert_close(angle, torch.arange(720, dtype=torch.float64) / 2, rtol=0, atol=1e-9)
    torch.testing.assert_close(probe.x[4096:].square() + probe.y[4096:].square(),
                               torch.ones(720, dtype=torch.float64), rtol=0, atol=1e-15)


@pytest.mark.parametrize("order", [0, 1, 5, MAX_ORDER, 12])
def test_rows_evaluate_to_the_zernike_polynomials(order):
    """Each row, summed over its monomials at random points, is Z_j from the radial
    recursion (vrtorch.optics.zernike), which shares no code with the conversion."""
    g = torch.Generator().manual_seed(order)
    r = torch.rand(400, generator=g, dtype=torch.float64).sqrt()
    t = torch.rand(400, generator=g, dtype=torch.float64) * 2 * math.pi
    x, y = r * torch.cos(t), r * torch.sin(t)
    M = zernike_to_monomials(order)
    values = torch.stack([x ** a * y ** (d - a) for d in range(order + 1) for a in range(d, -1, -1)])
    want = zernike_basis(order, x, y)
    assert M.shape == (num_terms(order), num_terms(order))
    torch.testing.assert_close(M @ values, want, rtol=0, atol=1e-9 * float(want.abs().max()))


def test_conversion_refuses_orders_int64_cannot_hold():
    assert zernike_to_monomials(20).shape == (num_terms(20),) * 2
    with pytest.raises(OpticsError, match=r"max_order: expected 0\.\.20 .*got 21"):
        zernike_to_monomials(21)
