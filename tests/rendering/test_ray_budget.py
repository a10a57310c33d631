"""Rays where they reduce error: a narrow PSF gets the ray density of the
preset's widest (127 px), and so about the same error, for far fewer rays."""
import pytest
import torch

from vrtorch import Wavefront
from vrtorch.psf.disk import disk_psfs
from vrtorch.psf.rays import ray_psfs
from vrtorch.rendering.settings import MIN_RAYS, QUALITY, RAYS_WIDTH_PX, rays_for


def test_rays_follow_the_area_within_bounds():
    q = QUALITY["default"]
    assert rays_for(q, RAYS_WIDTH_PX) == q.rays
    assert rays_for(q, 2 * RAYS_WIDTH_PX) == q.rays  # never more than the preset's
    assert rays_for(q, 63) == pytest.approx(q.rays * (63 / 127) ** 2, rel=1e-4)
    assert rays_for(q, 1) == MIN_RAYS


@pytest.mark.parametrize("quality", ["draft", "default"])
def test_every_width_gets_about_the_error_of_the_widest(quality):
    """L1 error of the ray histogram against its exact limit (the closed-form
    disk) at each width's ray budget: within 2x of the 127 px error, never
    far above it, though narrow PSFs get 4-70x fewer rays."""
    eye = Wavefront.from_zernike({}, pupil_mm=4.0)
    pitch = 0.29  # mrad, about 1 arcmin
    errors = {}
    for width in (31, 63, 127):
        defocus = torch.tensor([[(width - 4) * pitch / 4.0]], dtype=torch.float64)  # disk ~ width - 4 px
        exact, _ = disk_psfs(eye, defocus, width, pitch, windows=[width])
        rays = rays_for(QUALITY[quality], width)
        got, _ = ray_psfs(eye, defocus, width, pitch, rays=rays, generator=torch.Generator().manual_seed(0),
                          windows=[width])
        errors[width] = float((got - exact).abs().sum())
    widest = errors[127]
    for width, e in errors.items():
        assert widest / 2 < e < 2 * widest, errors
