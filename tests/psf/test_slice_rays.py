"""Rays where they reduce error (psf_stack's rays_at_px): a slice narrower than
the reference width keeps the reference's rays per pixel of its window, so
its histogram error stays that of the wide slice, for far fewer rays, and a
slice's numbers still depend on nothing but its own request."""
import math

import pytest
import torch

from vrtorch import Wavefront, psf_stack, psf_stacks
from vrtorch.psf.build import MIN_SLICE_RAYS, slice_ray_counts
from vrtorch.psf.disk import disk_psfs
from vrtorch.psf.rays import ray_psfs


def coma_eye(pupil_mm=5.0):
    return Wavefront.from_zernike({(2, 0): 0.3, (3, 1): 0.15, (4, 0): 0.05}, pupil_mm=pupil_mm)


def test_each_slice_gets_the_fewest_halvings_that_keep_the_density():
    rays, at = 250_000, 127
    stack = psf_stack(coma_eye(), torch.linspace(0.0, 3.0, 13), 1.0, rays=rays, rays_at_px=at)
    windows, counts = stack.meta["windows"], stack.meta["slice_rays"]
    assert len(set(counts)) > 2 and min(counts) < rays / 16
    for w, n in zip(windows, counts):
        need = max(rays * (w / at) ** 2, MIN_SLICE_RAYS)
        assert n == round(math.sqrt(n)) ** 2  # stratified: a k x k grid
        assert n >= min(need, rays)
        lower = round(math.sqrt(n // 2)) ** 2  # the next halving would be too few
        assert n == rays or lower < need, (w, n)
    assert stack.meta["rays"] == rays and stack.meta["rays_at_px"] == at


def test_without_rays_at_px_every_slice_gets_all_rays_and_wide_slices_are_unchanged():
    prox = torch.linspace(0.0, 3.0, 7)
    uniform = psf_stack(coma_eye(), prox, 1.0, rays=40_000)
    adaptive = psf_stack(coma_eye(), prox, 1.0, rays=40_000, rays_at_px=31)
    assert "slice_rays" not in uniform.meta
    for d, n in enumerate(adaptive.meta["slice_rays"]):
        same = torch.equal(uniform.psf[d], adaptive.psf[d])
        assert same == (n == 40_000), (d, n)  # the full count draws the same rays


def test_a_slice_is_the_same_alone_in_a_stack_and_in_a_batch():
    prox = torch.linspace(0.0, 3.0, 9)
    kw = dict(rays=160_000, rays_at_px=63, channels="rgb")  # 16 groups of 10,000
    stack = psf_stack(coma_eye(), prox, 1.0, **kw)
    assert len(set(stack.meta["slice_rays"])) > 1
    S = stack.psf.shape[-1]
    for d in (0, 4, 8):
        alone = psf_stack(coma_eye(), prox[d:d + 1], 1.0, **kw)
        o = (S - alone.psf.shape[-1]) // 2
        assert torch.equal(alone.psf[0], stack.psf[d, :, o:S - o, o:S - o]), d
    both = psf_stacks([coma_eye(), coma_eye(4.0)], prox, 1.0, **kw)
    assert torch.equal(both[0].psf, stack.psf)
    assert torch.equal(both[1].psf, psf_stack(coma_eye(4.0), prox, 1.0, **kw).psf)


@pytest.mark.parametrize("rays", [100_000, 250_000])
def test_every_width_gets_about_the_error_of_the_reference_width(rays):
    """L1 error of the ray histogram against its exact limit (the closed-form
    disk) at the count each width gets: at most 2x the 127 px slice's error
    (below it where MIN_SLICE_RAYS gives a narrow slice more than its share),
    though the 31 px slice traces an eighth to a sixteenth of the rays."""
    eye = Wavefront.from_zernike({}, pupil_mm=4.0)
    pitch = 0.29  # mrad, about 1 arcmin
    errors, counts = {}, {}
    for width in (31, 63, 127):
        defocus = torch.tensor([[(width - 4) * pitch / 4.0]], dtype=torch.float64)  # disk ~ width - 4 px
        exact, _ = disk_psfs(eye, defocus, width, pitch, windows=[width])
        counts[width] = slice_ray_counts(rays, [width], 127, "stratified")[0]
        got, _ = ray_psfs(eye, defocus, width, pitch, rays=counts[width],
                          generator=torch.Generator().manual_seed(0), windows=[width])
        errors[width] = float((got - exact).abs().sum())
    assert counts[127] == rays and counts[31] <= rays / 8
    for width, e in errors.items():
        assert e < 2 * errors[127], (errors, counts)


def test_rays_at_px_must_be_a_width():
    from vrtorch.errors import OpticsError
    for bad in (0, -3, 2.5, 5000):
        with pytest.raises(OpticsError, match="rays_at_px: expected None or a width in 1..2047"):
            psf_stack(coma_eye(), [0.0], 1.0, rays=10_000, rays_at_px=bad)


def test_random_sampling_halves_exactly_down_to_the_fewest_rays():
    """Random rays are not rounded to squares: 100,001 halves (integer division) to
    50,000, 25,000, 12,500, 6,250; 3,125 would be under MIN_SLICE_RAYS = 4,096. A
    slice w px wide takes the fewest at least 100,001 (w / 63)^2."""
    assert MIN_SLICE_RAYS == 4096
    got = slice_ray_counts(100_001, [63, 44, 31, 22, 15, 3], 63, "random")
    assert got == [100_001, 50_000, 25_000, 12_500, 6_250, 6_250]
    assert all(type(n) is int for n in got)


def test_the_fewest_rays_are_min_slice_rays_over_all_groups_and_the_density_is_inclusive():
    """Two groups of 2,048 random rays are MIN_SLICE_RAYS together: allowed (1,024 would
    not be). A 4 px slice at 8 px wants 16,384 / 4 = 4,096 rays exactly: it gets 4,096."""
    assert slice_ray_counts(8192, [63, 1], 63, "random", groups=2) == [8192, 2048]
    assert slice_ray_counts(16_384, [8, 4], 8, "random") == [16_384, 4096]
    assert slice_ray_counts(16_384, [8, 4], 8, "stratified") == [16_384, 4096]  # 128^2, 64^2
