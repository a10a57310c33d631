"""Pure defocus in closed form: the disk, tent-weighted as rays splat it, is the
limit of the ray histogram, and psf_stack takes it exactly when it applies."""
import math

import pytest
import torch

from vrtorch import ThinLens, Wavefront, psf_stack
from vrtorch.psf.disk import disk_psfs, disk_tent_psf, is_pure_defocus
from vrtorch.psf.rays import ray_psfs


def brute_force(R: float, size: int, sub: int = 240) -> torch.Tensor:
    """The tent-weighted disk by point sampling, sub x sub points per pixel."""
    c = size // 2
    e = (torch.arange((size + 2) * sub, dtype=torch.float64) + 0.5) / sub - (size + 2) / 2
    inside = ((e[None, :] ** 2 + e[:, None] ** 2) <= R * R).double() / sub ** 2
    q = torch.arange(-c, c + 1, dtype=torch.float64)
    tent = (1 - (e[None, :] - q[:, None]).abs()).clamp_min(0)
    return tent @ inside @ tent.T


@pytest.mark.parametrize("R", [0.35, 1.7, 4.5])
def test_tent_weighted_disk_against_point_sampling(R):
    size = 2 * math.ceil(R) + 5
    exact = disk_tent_psf(torch.tensor(R, dtype=torch.float64), size)
    assert float(exact.sum()) == pytest.approx(math.pi * R * R, rel=1e-12)  # the tent has unit area
    # The point sampling's own error: 1.2e-4 at 240 points a side, 2e-5 at 480 (R = 1.7).
    assert float((exact - brute_force(R, size)).abs().max()) < 2e-4
    assert torch.allclose(exact, exact.T, atol=1e-12) and torch.allclose(exact, exact.flip(0), atol=1e-12)


def test_ray_histograms_converge_to_the_closed_form():
    """L1 distance of a 2.5 D disk's ray histogram from the closed form falls
    about as 1/sqrt(rays) (stratified rays do better) and ends below 0.01."""
    eye = Wavefront.from_refraction(-2.5, pupil_mm=4.0)
    defocus = torch.tensor([[0.0]], dtype=torch.float64)
    pitch = 0.3  # mrad: a 10 mrad disk, 33 px across
    exact, _ = disk_psfs(eye, defocus, 41, pitch)
    err = []
    for rays in (10_000, 160_000, 2_560_000):
        hist, _ = ray_psfs(eye, defocus, 41, pitch, rays=rays, generator=torch.Generator().manual_seed(1))
        err.append(float((hist - exact).abs().sum()))
    assert err[0] > err[1] > err[2] and err[2] < 0.01
    assert err[0] / err[2] > 8  # 256x the rays: at least the 16x of 1/sqrt(N), less than 8x is wrong


def test_psf_stack_takes_the_closed_form_for_pure_defocus_only():
    pure = Wavefront.from_refraction(-1.0, pupil_mm=4.0)
    coma = Wavefront.from_zernike({(2, 0): 0.5, (3, 1): 0.05}, pupil_mm=4.0)
    tilt = Wavefront.from_zernike({(1, 1): 0.5, (2, 0): 0.5}, pupil_mm=4.0)
    assert is_pure_defocus(pure) and not is_pure_defocus(coma) and not is_pure_defocus(tilt)
    closed = "closed form: disk (as rays splat it)"
    assert psf_stack(pure, [0.0], 1.0).meta["sampling"] == closed
    assert psf_stack(ThinLens(50, 2.0, 2.0), [1.0], 1.0).meta["sampling"] == closed
    assert psf_stack(coma, [0.0], 1.0, rays=10_000).meta["sampling"] == "stratified"
    assert psf_stack(pure, [0.0], 1.0, rays=10_000, stiles_crawford=True).meta["sampling"] == "stratified"
    grad = Wavefront(pure.coefficients.clone().requires_grad_(True), 4.0)
    assert psf_stack(grad, [0.0], 1.0, rays=10_000).meta["sampling"] == "stratified"
    # No rays are drawn, so none are counted against the memory limit.
    assert psf_stack(pure, [0.0, 1.0], 1.0, rays=10**12, memory_limit_bytes=1e8).meta["rays"] == 0


def test_camera_disk_has_the_circle_of_confusion_of_the_thin_lens():
    """50 mm f/2 focused at 2 m, object at 1 m: the PSF's RMS radius is the
    uniform disk's R / sqrt(2), R the CoC over the image distance in pixels."""
    cam = ThinLens(50.0, 2.0, focus_m=2.0)
    pixel_arcmin = 1.0
    st = psf_stack(cam, [1.0], pixel_arcmin)
    v = 50.0 * 2000 / (2000 - 50)  # image distance, mm
    R_px = cam.coc_mm(1.0) / 2 / v / (pixel_arcmin * math.pi / 180 / 60)
    p = st.psf[0, 0].double()
    c = st.size // 2
    yy, xx = torch.meshgrid(*(torch.arange(st.size, dtype=torch.float64) - c,) * 2, indexing="ij")
    rms = float((p * (xx ** 2 + yy ** 2)).sum().sqrt())
    tent = 1 / 6  # the tent's own variance per axis, added to the disk's R^2 / 4
    assert rms == pytest.approx(math.sqrt(R_px ** 2 / 2 + 2 * tent), rel=1e-3)


def test_piston_does_not_spoil_a_pure_defocus():
    eye = Wavefront.from_zernike({(0, 0): 0.3, (2, 0): 0.5}, pupil_mm=4.0)
    assert is_pure_defocus(eye)
    assert not is_pure_defocus(Wavefront.from_zernike({(0, 0): 0.3, (2, 2): 0.5}, pupil_mm=4.0))


def test_disk_psfs_windows_and_the_energy_they_hold():
    """A 4 mm pupil at 1 D is a disk of 2 mrad radius: 4 px at 0.5 mrad. In a 1 px
    window the centre pixel's tent (its square of +-1 px lies inside the disk)
    holds 1 of the disk's pi R^2 = 16 pi; an 11 px window holds all of it. Each
    slice sums to 1 over its own window and is zero outside it."""
    eye = Wavefront.from_zernike({}, pupil_mm=4.0)
    defocus = torch.tensor([[1.0], [1.0], [1.0]], dtype=torch.float64)
    psf, energy = disk_psfs(eye, defocus, 11, 0.5, windows=[1, 11, 11])
    assert float(energy[0, 0]) == pytest.approx(1 / (16 * math.pi), rel=1e-12)
    assert float(energy[1, 0]) == pytest.approx(1.0, abs=1e-12)  # the whole disk
    assert psf[0, 0].tolist() == torch.nn.functional.pad(torch.ones(1, 1, dtype=torch.float64), (5,) * 4).tolist()
    assert torch.allclose(psf[1], disk_tent_psf(torch.tensor([4.0], dtype=torch.float64), 11) / (16 * math.pi))
    assert torch.equal(psf[1], psf[2])


def test_psf_stack_closed_form_disk_is_the_disk_at_its_pitch():
    """A -1 D eye at 0 and 2 D over 4 mm: disks of 2 mrad radius, 6.875 px of
    1 arcmin (pi / 10800 rad), each depth in its own window: exactly disk_psfs at
    0.2909 mrad pixels, and the ray histogram's limit there (not at 0.1% off)."""
    eye = Wavefront.from_refraction(-1.0, pupil_mm=4.0)
    st = psf_stack(eye, [0.0, 2.0], 1.0)
    assert st.meta["sampling"] == "closed form: disk (as rays splat it)"
    pitch_mrad = math.pi / 10800 * 1e3
    exact, _ = disk_psfs(eye, torch.tensor([[0.0], [2.0]], dtype=torch.float64), st.size, pitch_mrad,
                         windows=st.meta["windows"])
    assert torch.allclose(st.psf, exact, rtol=1e-12, atol=1e-15)
    hist, _ = ray_psfs(eye, torch.tensor([[0.0]], dtype=torch.float64), st.size, pitch_mrad, rays=250_000,
                       generator=torch.Generator().manual_seed(1))
    assert float((hist[0, 0] - st.psf[0, 0]).abs().sum()) < 0.01
