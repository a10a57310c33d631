"""ray_extents_px, the support psf_stack sizes its windows by, against its closed form:
for defocus and tilt the ray offsets are linear in the pupil point, so the largest
|offset| along either axis lies on the rim, where it is traced exactly."""
import math

import pytest
import torch

from vrtorch import Wavefront
from vrtorch.psf.rays import ray_extents_px

PITCH_MRAD = 0.25


def test_extent_of_defocus_and_a_vertical_tilt_is_the_rims():
    """c_2^0 = 0.5 µm over 4 mm: M = -4 sqrt3 c / r^2 = -0.866 D; c_1^-1 = 0.3 µm tilts
    rays by 2c/r = 0.3 mrad (+y). At defocus delta the rows reach (|M + delta| r + 0.3)
    mrad from the centre, the columns |M + delta| r: the rows are the larger."""
    eye = Wavefront.from_zernike({(2, 0): 0.5, (1, -1): 0.3}, pupil_mm=4.0)
    M = -4 * math.sqrt(3) * 0.5 / 4
    deltas = [0.37, -2.0, -M]
    got = ray_extents_px(eye, deltas, PITCH_MRAD)  # a list of Python floats, not rounded to float32
    want = [(abs(M + d) * 2.0 + 0.3) / PITCH_MRAD for d in deltas]
    assert got.dtype == torch.float64
    assert torch.allclose(got, torch.tensor(want, dtype=torch.float64), rtol=1e-12, atol=1e-12)


def test_extent_of_nothing_is_empty():
    eye = Wavefront.from_zernike({(2, 0): 0.5}, pupil_mm=4.0)
    assert ray_extents_px(eye, torch.zeros(0, dtype=torch.float64), PITCH_MRAD).shape == (0,)


def test_extent_does_not_depend_on_the_global_random_state():
    """Coma and spherical aberration put the extreme ray inside the pupil, where it is
    sampled: the samples are the extent's own (seeded), whatever torch's state."""
    eye = Wavefront.from_zernike({(2, 0): 0.2, (3, 1): 0.3, (4, 0): 0.2}, pupil_mm=6.0)
    d = torch.tensor([0.0, 1.5], dtype=torch.float64)
    torch.manual_seed(0)
    a = ray_extents_px(eye, d, PITCH_MRAD)
    torch.manual_seed(12345)
    torch.rand(100)
    assert torch.equal(a, ray_extents_px(eye, d, PITCH_MRAD))


def test_extent_of_balanced_spherical_aberration_is_its_interior_maximum():
    """c_4^0 = 0.5 µm over 6 mm at delta = 12 sqrt5 c / r^2 D, which zeroes the rim's
    slope: rays leave at sqrt5 c (24 rho^3 - 24 rho) / r mrad, largest at rho = 1/sqrt3,
    16 sqrt5 c / (sqrt3 r) = 3.443 mrad, inside the pupil. The sampled extent is within
    0.1% of it (a 64 x 64 stratified grid samples rho every 1/64: 3e-4 of the peak at
    most), never above, and the same whatever torch's global random state."""
    c, r = 0.5, 3.0
    eye = Wavefront.from_zernike({(4, 0): c}, pupil_mm=2 * r)
    d = torch.tensor([12 * math.sqrt(5) * c / r ** 2], dtype=torch.float64)
    want = 16 * math.sqrt(5) * c / (math.sqrt(3) * r) / PITCH_MRAD
    got = []
    for seed in (0, 1):
        torch.manual_seed(seed)
        got.append(ray_extents_px(eye, d, PITCH_MRAD))
    assert torch.equal(got[0], got[1])
    assert want * (1 - 1e-3) < float(got[0][0]) <= want * (1 + 1e-12)


def test_extent_of_an_oblique_astigmatism_is_traced_every_half_degree_of_the_rim():
    """W = x^2 / 2 + tan(0.5 deg) x y (µm, mm over a 4 mm pupil): rays leave at
    (x + t y, t x) mrad, whose column is largest, r sqrt(1 + t^2), at the rim point
    0.5 deg round. The rim is traced every 0.5 deg, so the extent is exactly that,
    along whichever axis the Zernike sign conventions turn it to."""
    r, t = 2.0, math.tan(math.radians(0.5))
    s3, s6 = math.sqrt(3), math.sqrt(6)
    eye = Wavefront.from_zernike({(2, 0): r * r / (8 * s3), (2, 2): r * r / (4 * s6), (2, -2): t * r * r / (2 * s6)},
                                 pupil_mm=2 * r)
    one, zero = torch.ones(1, dtype=torch.float64), torch.zeros(1, dtype=torch.float64)
    (a11, a21), (a12, a22) = (torch.cat(eye.gradient(u, v)) for u, v in ((one, zero), (zero, one)))
    rows = [math.hypot(a11, a12), math.hypot(a21, a22)]  # the slope map is linear: W is quadratic
    assert max(rows) == pytest.approx(math.hypot(1, t), rel=1e-12) and min(rows) == pytest.approx(t, rel=1e-12)
    got = ray_extents_px(eye, torch.zeros(1, dtype=torch.float64), PITCH_MRAD)
    assert float(got[0]) == pytest.approx(r * max(rows) / PITCH_MRAD, rel=1e-12)


def test_extent_of_a_float32_eye_is_traced_in_float32():
    """A float32 eye's extents are float32, its own samples' (not the float64 eye's
    rays promoted), within float32 rounding of the float64 eye's on the rim."""
    eye = Wavefront.from_zernike({(2, 0): 0.5, (1, -1): 0.3}, pupil_mm=4.0)
    d = torch.tensor([0.37, -2.0])
    got = ray_extents_px(eye.to(dtype=torch.float32), d, PITCH_MRAD)
    assert got.dtype == torch.float32
    assert torch.allclose(got.double(), ray_extents_px(eye, d.double(), PITCH_MRAD), rtol=1e-6)
