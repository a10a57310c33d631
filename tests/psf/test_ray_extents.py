"""ray_extents_px, the support psf_stack sizes its windows by, against its closed form:
for defocus and tilt the ray offsets are linear in the pupil point, so the largest
|offset| along either axis lies on the rim, where it is traced exactly."""
import math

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
