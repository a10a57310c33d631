"""Wavefront: refraction test vectors and round trips, pupil rescale, defocus, RMS, errors."""
import math

import pytest
import torch

from vrtorch import OpticsError, Wavefront
from vrtorch.optics.monomials import MAX_ORDER, zernike_to_monomials
from vrtorch.optics.wavefront import _projected_rescale
from vrtorch.optics.zernike import num_terms


def test_refraction_test_vectors():
    """PHYSICS.md: -3 D at 5 mm gives c_2^0 = +2.706 µm; S-6/C-3x102 gives (6.766, 1.748, 0.778)."""
    assert Wavefront.from_refraction(-3.0, pupil_mm=5.0).coefficient(2, 0) == pytest.approx(2.706, abs=5e-4)
    w = Wavefront.from_refraction(-6.0, -3.0, 102.0, pupil_mm=5.0)
    assert w.coefficient(2, 0) == pytest.approx(6.766, abs=5e-4)
    assert w.coefficient(2, 2) == pytest.approx(1.748, abs=5e-4)
    assert w.coefficient(2, -2) == pytest.approx(0.778, abs=5e-4)


@pytest.mark.parametrize("s,c,a", [(-3, 0, 0), (-6, -3, 102), (1.5, -0.75, 0), (0.25, -2, 179), (-1, -1, 45)])
def test_refraction_round_trip(s, c, a):
    r = Wavefront.from_refraction(s, c, a, pupil_mm=6.0).refraction()
    assert (r.sphere, r.cylinder) == pytest.approx((s, c), abs=1e-9)
    if c:
        assert r.axis == pytest.approx(a % 180, abs=1e-7)
    assert r.M == pytest.approx(s + c / 2) and r.method == "paraxial"


def test_higher_order_refraction_uses_spherical_aberration():
    w = Wavefront.from_zernike({(2, 0): 0.0, (4, 0): 0.1}, pupil_mm=6.0)
    assert w.refraction().M == 0.0
    assert w.refraction(higher_order=True).M == pytest.approx(12 * math.sqrt(5) * 0.1 / 9)


def test_rescale_matches_closed_form():
    """PHYSICS.md, truncated at 4th order: c_4^0' = e^4 c_4^0, c_2^0' = e^2 (c_2^0 - sqrt15 (1-e^2) c_4^0)."""
    w = Wavefront.from_zernike({(2, 0): 0.5, (4, 0): 0.2, (3, 1): 0.1, (2, 2): -0.3}, pupil_mm=6.0)
    for new in (6.0, 4.5, 3.0):
        e = new / 6.0
        r = w.rescale(new)
        assert r.pupil_mm == new
        assert r.coefficient(4, 0) == pytest.approx(e ** 4 * 0.2, abs=1e-12)
        assert r.coefficient(2, 0) == pytest.approx(e ** 2 * (0.5 - math.sqrt(15) * (1 - e * e) * 0.2), abs=1e-12)


def test_rescale_preserves_wavefront_values():
    w = Wavefront.from_osa([0, 0.1, -0.2, 0.3, 1.0, -0.4, 0.05, 0.1, -0.2, 0.07, 0.02, 0, 0.1, 0, -0.03], pupil_mm=6.0)
    r = w.rescale(4.0)
    x = torch.tensor([0.0, 1.0, -1.5, 0.3], dtype=torch.float64)
    y = torch.tensor([0.0, -0.5, 1.2, 1.9], dtype=torch.float64)
    assert torch.allclose(r.evaluate(x, y), w.evaluate(x, y), atol=1e-12)


@pytest.mark.parametrize("order", [1, 2, 4, 7, MAX_ORDER])
def test_rescale_by_monomials_equals_the_projection_on_a_quadrature(order):
    """Two exact methods, sharing no code: the monomials' scaling (used up to
    MAX_ORDER) and the projection of W(e x, e y) on a quadrature (used above).
    They differ by rounding, amplified by the monomial matrix's condition number
    (1.2e3 at order 7, 3.3e4 at 10): the bound is cond x 4 eps x max |c|."""
    g = torch.Generator().manual_seed(order)
    c = torch.randn(num_terms(order), generator=g, dtype=torch.float64)
    w = Wavefront(c, 6.0)
    bound = float(torch.linalg.cond(zernike_to_monomials(order))) * 4 * 2.2e-16 * float(c.abs().max())
    for new in (6.0, 5.1, 3.0, 0.5):
        e = new / 6.0
        got = w.rescale(new).coefficients
        torch.testing.assert_close(got, _projected_rescale(c, order, e), rtol=0, atol=bound)


def test_rescale_keeps_the_dtype_and_is_differentiable():
    c = torch.tensor([0.0, 0.1, -0.2, 0.3, 1.0, -0.4, 0.05, 0.1, -0.2, 0.07], dtype=torch.float64)
    f32 = Wavefront(c.float(), 6.0).rescale(4.0).coefficients
    assert f32.dtype == torch.float32
    torch.testing.assert_close(f32.double(), Wavefront(c, 6.0).rescale(4.0).coefficients, rtol=0, atol=1e-6)
    assert torch.autograd.gradcheck(lambda v: Wavefront(v, 6.0).rescale(4.0).coefficients,
                                    (c.clone().requires_grad_(True),))


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_rescale_above_max_order_projects_and_matches_the_closed_form(dtype):
    """Order 12 (above MAX_ORDER): c_4^0' = e^4 c_4^0 and c_2^0' as in PHYSICS.md,
    in the eye's own dtype."""
    w = Wavefront.from_zernike({(2, 0): 0.5, (4, 0): 0.2, (12, 0): 0.0}, pupil_mm=6.0, dtype=dtype)
    assert w.max_order == 12 > MAX_ORDER
    r = w.rescale(4.5)
    e = 4.5 / 6.0
    tol = 1e-12 if dtype == torch.float64 else 1e-6
    assert r.dtype == dtype
    assert r.coefficient(4, 0) == pytest.approx(e ** 4 * 0.2, abs=tol)
    assert r.coefficient(2, 0) == pytest.approx(e ** 2 * (0.5 - math.sqrt(15) * (1 - e * e) * 0.2), abs=tol)


def test_rescale_of_a_piston_only_eye_keeps_its_piston():
    """Order 0 (one coefficient): W is a constant, the same over any pupil."""
    r = Wavefront(torch.tensor([0.3], dtype=torch.float64), 6.0).rescale(2.0)
    assert r.coefficients.tolist() == pytest.approx([0.3], abs=1e-15) and r.pupil_mm == 2.0


def test_rescale_up_is_an_error_naming_both_sizes():
    w = Wavefront.from_refraction(-1, pupil_mm=5.0)
    with pytest.raises(OpticsError, match=r"5 mm pupil.*7 mm"):
        w.rescale(7.0)


def test_with_defocus_adds_to_spherical_equivalent():
    w = Wavefront.from_refraction(-3.0, -1.0, 90, pupil_mm=5.0)
    assert w.with_defocus(3.5).refraction().M == pytest.approx(-3.5 + 3.5)
    # A -3 D myope looking at 33 cm (P = 3 D) with A = 0 has no defocus left.
    m = Wavefront.from_refraction(-3.0, pupil_mm=5.0)
    assert m.with_defocus(3.0).coefficient(2, 0) == pytest.approx(0.0, abs=1e-12)


def test_rms_is_root_mean_square_over_pupil():
    w = Wavefront.from_zernike({(0, 0): 0.3, (1, 1): 0.2, (2, 0): 0.4, (3, -1): 0.1, (4, 0): 0.2}, pupil_mm=6.0)
    g = torch.Generator().manual_seed(0)
    r = torch.rand(400_000, generator=g, dtype=torch.float64).sqrt() * 3
    t = torch.rand(400_000, generator=g, dtype=torch.float64) * 2 * math.pi
    W = w.evaluate(r * torch.cos(t), r * torch.sin(t))
    assert w.rms() == pytest.approx(float(W.square().mean().sqrt()), rel=5e-3)
    assert w.rms(3) == pytest.approx(math.hypot(0.1, 0.2))
    assert w.rms_by_order()[2] == pytest.approx(0.4)


def test_gradient_is_ray_angle_in_mrad():
    """Defocus of D diopters deviates the ray at (x, y) mm by -D (x, y) mrad (PHYSICS.md)."""
    w = Wavefront.from_zernike({}, pupil_mm=6.0).with_defocus(2.0)
    gx, gy = w.gradient(torch.tensor([1.5, 0.0]), torch.tensor([0.0, -2.0]))
    assert torch.allclose(gx, torch.tensor([-3.0, 0.0], dtype=torch.float64), atol=1e-12)
    assert torch.allclose(gy, torch.tensor([0.0, 4.0], dtype=torch.float64), atol=1e-12)
    assert torch.isnan(w.evaluate(torch.tensor(3.5), torch.tensor(0.0)))


def test_constructors_agree():
    a = Wavefront.from_zernike({(2, 0): 1.0, (3, -1): 0.2, (3, 1): -0.1}, pupil_mm=5.0)
    b = Wavefront.from_osa([0, 0, 0, 0, 1.0, 0, 0, 0.2, -0.1], pupil_mm=5.0)
    c = Wavefront.from_noll([0, 0, 0, 1.0, 0, 0, 0.2, -0.1], pupil_mm=5.0)
    assert torch.equal(a.coefficients, b.coefficients) and torch.equal(a.coefficients, c.coefficients)


def test_immutable_and_inputs_not_aliased():
    src = torch.tensor([0.0, 0.0, 0.0, 0.0, 1.0], dtype=torch.float64)
    w = Wavefront(src, 5.0)
    src[4] = 99.0
    assert w.coefficient(2, 0) == 1.0
    with pytest.raises(AttributeError):
        w.pupil_mm = 3.0


@pytest.mark.parametrize("pupil", [0.0, -2.0, float("nan"), 5000.0])
def test_bad_pupil_is_an_error(pupil):
    with pytest.raises(OpticsError, match="pupil_mm: expected a value in"):
        Wavefront.from_refraction(-1.0, pupil_mm=pupil)


def test_nan_coefficients_are_an_error():
    with pytest.raises(OpticsError, match="non-finite"):
        Wavefront.from_osa([0.0, float("nan"), 0.1], pupil_mm=5.0)
    with pytest.raises(OpticsError, match="millimetres given as micrometres"):
        Wavefront.from_osa([0.0, 0.0, 0.0, 0.0, 5000.0], pupil_mm=5.0)


def test_float32_wavefront_stays_float32():
    w = Wavefront.from_refraction(-2, -1, 30, pupil_mm=5.0, dtype=torch.float32)
    assert w.dtype == torch.float32
    assert w.evaluate(torch.tensor(1.0), torch.tensor(0.5)).dtype == torch.float32
    assert w.rescale(4.0).coefficients.dtype == torch.float32


def thibos_lca(lam_nm):
    """Thibos 1992 chromatic eye, written out here (PHYSICS.md), diopters."""
    return 1.68524 - 0.63346 / (lam_nm / 1000 - 0.21410)


def test_accommodation_for_focuses_at_the_rendered_wavelength():
    """Issue 7.1: an eye referenced at 840 nm, rendered at 555 nm, focusing at 0.5 m needs
    1 / d + M + R(555) - R(840) = 1.154 D, not the 2.0 D of its reference wavelength."""
    eye = Wavefront.from_zernike({}, pupil_mm=5.0, wavelength_nm=840)
    want = 2.0 + thibos_lca(555) - thibos_lca(840)
    assert want == pytest.approx(1.154, abs=5e-4)
    assert eye.accommodation_for(0.5) == (pytest.approx(want, abs=1e-12), "")
    # What is rendered is the caller's to say: one wavelength, or RGB's best focus.
    for lam in (450.0, 700.0):
        assert eye.accommodation_for(0.5, wavelengths_nm=[lam])[0] == pytest.approx(
            2.0 + thibos_lca(lam) - thibos_lca(840), abs=1e-12)
    assert Wavefront.from_zernike({}, pupil_mm=5.0, wavelength_nm=700).accommodation_for(
        0.5, wavelengths_nm=[700.0])[0] == pytest.approx(2.0, abs=1e-12)
    rgb = eye.accommodation_for(0.5, channels="rgb")[0]
    assert rgb == pytest.approx(2.0 - 0.218 - thibos_lca(840), abs=5e-4)  # docs/physics.md: -0.218 D
    # A myope's refraction (at its reference wavelength) adds as before.
    myope = Wavefront.from_refraction(-1.5, pupil_mm=5.0, wavelength_nm=840)
    assert myope.accommodation_for(0.25)[0] == pytest.approx(want + 2.0 - 1.5, abs=1e-12)


def test_accommodation_for_limits_and_notes():
    eye = Wavefront.from_refraction(-3.0, pupil_mm=5.0)  # far point 33 cm at 555 nm
    assert eye.accommodation_for(0.25) == (pytest.approx(1.0), "")
    acc, note = eye.accommodation_for(1.0)
    assert acc == 0.0 and "beyond the far point" in note
    acc, note = eye.accommodation_for(0.1, amplitude_d=2.0)
    assert acc == 2.0 and "needs 7.00 D, amplitude 2.00 D" in note
