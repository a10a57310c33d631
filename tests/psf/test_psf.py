"""Depth PSFs against closed forms: defocus disks, tilt, Airy, Marechal, rays vs wave."""
import math

import pytest
import torch

from vrtorch import OpticsError, PSFStack, ThinLens, Wavefront, psf_stack
from vrtorch.psf.stack import ARCMIN_RAD, strehl_ratio

MRAD_ARCMIN = 1e-3 / ARCMIN_RAD  # arcmin per mrad


def disk_diameter_arcmin(stack, d=0, c=0):
    """Diameter of a uniform disk with the stack's second moment: <r^2> = R^2 / 2."""
    return 2 * math.sqrt(2) * float(stack.moments()["rms_radius"][d, c])


@pytest.mark.parametrize("method", ["rays", "wave"])
def test_defocus_disk_diameter(method):
    """1 D at 5.7 mm is a disk of p * D = 5.7 mrad = 19.6 arcmin (PHYSICS.md)."""
    eye = Wavefront.from_zernike({}, pupil_mm=5.7)
    st = psf_stack(eye, [1.0, 2.0], 0.5, method=method, rays=250_000)
    for d, diopters in enumerate((1.0, 2.0)):
        want = 5.7 * diopters * MRAD_ARCMIN
        assert disk_diameter_arcmin(st, d) == pytest.approx(want, rel=0.02)


def test_defocus_disk_is_uniform_and_bounded():
    eye = Wavefront.from_zernike({}, pupil_mm=4.0)
    st = psf_stack(eye, [3.0], 1.0, rays=1_000_000)
    p = st.psf[0, 0]
    h = st.size // 2
    yy, xx = torch.meshgrid(torch.arange(st.size) - h, torch.arange(st.size) - h, indexing="ij")
    r = torch.hypot(xx.double(), yy.double())
    radius_px = 4.0 * 3.0 * MRAD_ARCMIN / 2
    assert float(p[r > radius_px + 1.5].sum()) == 0.0  # no ray outside the geometric disk
    core = p[r < radius_px - 1.5]
    assert float(core.std() / core.mean()) < 0.05  # uniform interior (stratified sampling)


@pytest.mark.parametrize("method", ["rays", "wave"])
def test_tilt_moves_psf_plus_x(method):
    """c_1^1 of c µm moves the PSF by +2c/r mrad along +x; c_1^-1 along +y (up)."""
    c, r = 1.0, 2.5
    for term, axis in (((1, 1), "x"), ((1, -1), "y")):
        eye = Wavefront.from_zernike({term: c}, pupil_mm=2 * r)
        st = psf_stack(eye, [0.0], 0.5, method=method, rays=10_000, size=None if method == "rays" else 101)
        m = st.moments()
        want = 2 * c / r * MRAD_ARCMIN
        assert float(m[axis][0, 0]) == pytest.approx(want, rel=0.01)
        other = "y" if axis == "x" else "x"
        assert abs(float(m[other][0, 0])) < 1e-6
    # The image row of the peak is above the centre for +y: rows grow downward.
    st = psf_stack(Wavefront.from_zernike({(1, -1): 1.0}, pupil_mm=5.0), [0.0], 0.5, rays=1000)
    row = int(st.psf[0, 0].sum(-1).argmax())
    assert row < st.size // 2


def test_airy_first_zero():
    """Aberration-free 3 mm pupil at 555 nm: first zero at 1.22 lambda / p = 0.776 arcmin."""
    eye = Wavefront.from_zernike({}, pupil_mm=3.0)
    pitch = 0.02
    st = psf_stack(eye, [0.0], pitch, method="wave")
    c = st.size // 2
    profile = st.psf[0, 0, c, c:c + 60]
    first_min = int(torch.argmin(profile[:55]))
    want = 1.22 * 555e-6 / 3.0 / ARCMIN_RAD
    assert first_min * pitch == pytest.approx(want, rel=0.02)
    assert float(profile[first_min] / profile[0]) < 0.01


@pytest.mark.parametrize("term", [(4, 0), (2, 2), (3, 1)])
def test_marechal_small_rms(term):
    """Strehl ~ exp(-(2 pi sigma / lambda)^2) for sigma = lambda / 20."""
    sigma = 0.555 / 20
    kw = dict(pixel_arcmin=0.03, method="wave", size=61)
    perfect = psf_stack(Wavefront.from_zernike({}, pupil_mm=4.0), [0.0], **kw)
    aberrated = psf_stack(Wavefront.from_zernike({term: sigma}, pupil_mm=4.0), [0.0], **kw)
    strehl = float(strehl_ratio(aberrated, perfect)[0, 0])
    assert strehl == pytest.approx(math.exp(-(2 * math.pi * sigma / 0.555) ** 2), abs=0.015)


def test_rays_and_wave_agree_on_aberrated_eye_orientation_included():
    """Keratoconus-like eye (coma, trefoil): geometric and wave PSFs coincide at a
    pixel pitch well above the diffraction scale, and their mirror images do not."""
    eye = Wavefront.from_zernike({(2, 0): 0.5, (3, -1): -0.601, (3, -3): 0.497, (4, 0): 0.114,
                                  (3, 1): 0.3}, pupil_mm=5.0)
    rays = psf_stack(eye, [0.0, 0.5], 1.0, method="rays")
    wave = psf_stack(eye, [0.0, 0.5], 1.0, method="wave", size=rays.size + 20).crop(size=rays.size)
    tv = 0.5 * (rays.psf - wave.psf).abs().sum((-2, -1))
    assert float(tv.max()) < 0.15
    mr, mw = rays.moments(), wave.moments()
    for k in ("x", "y"):
        assert torch.allclose(mr[k], mw[k], atol=0.1)  # arcmin; centroids are ~1-2.5 arcmin off centre
    assert torch.allclose(mr["rms_radius"], mw["rms_radius"], rtol=0.03)
    for flip in ((-1,), (-2,)):
        tv_mirror = 0.5 * (rays.psf - wave.psf.flip(flip)).abs().sum((-2, -1))
        assert float(tv_mirror.min()) > 2 * float(tv.max())


def test_window_energy_is_reported():
    """Slices are normalised in their window; the energy the window held is kept in meta
    (Parseval for wave PSFs), so a small window cannot fake a high Strehl."""
    eye = Wavefront.from_zernike({(4, 0): 0.1}, pupil_mm=4.0)
    small = psf_stack(eye, [0.0], 0.03, method="wave", size=61)
    large = psf_stack(eye, [0.0], 0.03, method="wave", size=401)
    e_small, e_large = small.meta["window_energy"][0], large.meta["window_energy"][0]
    assert 0.5 < e_small < e_large <= 1.0 + 1e-6 and e_large > 0.97
    o = (401 - 61) // 2
    inner = float(large.psf[0, 0, o:o + 61, o:o + 61].sum())
    assert e_small == pytest.approx(inner * e_large, rel=2e-3)


@pytest.mark.parametrize("method", ["rays", "wave"])
@pytest.mark.parametrize("channels", ["mono", "rgb"])
def test_every_slice_sums_to_one(method, channels):
    eye = Wavefront.from_refraction(-1.0, -0.5, 30, pupil_mm=4.0)
    st = psf_stack(eye, torch.linspace(0, 2, 5), 1.0, method=method, channels=channels,
                   rays=40_000, wavelengths_nm=None if channels == "mono" else [450, 550, 650])
    assert st.psf.shape[:2] == (5, 1 if channels == "mono" else 3)
    assert torch.allclose(st.psf.sum((-2, -1)), torch.ones(st.psf.shape[:2], dtype=torch.float64))
    assert float(st.psf.min()) >= 0.0


@pytest.mark.parametrize("method", ["rays", "wave"])
def test_float32_close_to_float64(method):
    eye = Wavefront.from_zernike({(2, 0): 0.8, (3, 1): 0.2, (4, 0): 0.1}, pupil_mm=5.0)
    a = psf_stack(eye, [0.0, 1.0], 1.0, method=method, rays=90_000)
    b = psf_stack(eye.to(torch.float32), [0.0, 1.0], 1.0, method=method, rays=90_000)
    assert b.psf.dtype == torch.float32 and b.proximities.dtype == torch.float32
    assert (a.psf - b.psf.double()).abs().max() < 1e-4 * a.psf.max()


def test_deterministic_for_a_seed():
    eye = Wavefront.from_zernike({(2, 0): 0.8, (3, 1): 0.2}, pupil_mm=5.0)
    a, b = (psf_stack(eye, [0.0], 1.0, rays=10_000, seed=4) for _ in range(2))
    c = psf_stack(eye, [0.0], 1.0, rays=10_000, seed=5)
    assert torch.equal(a.psf, b.psf) and not torch.equal(a.psf, c.psf)


def test_an_integral_float_or_numpy_seed_is_that_seed(tmp_path):
    """The seed check takes 4.0 and numpy integers as the integer 4 (as_integer); the
    rays, the record and the saved file are those of seed=4, alone or batched."""
    import numpy as np

    from vrtorch.psf import psf_stacks

    eye = Wavefront.from_zernike({(2, 0): 0.8, (3, 1): 0.2}, pupil_mm=5.0)
    want = psf_stack(eye, [0.0], 1.0, rays=10_000, seed=4)
    for seed in (4.0, np.int64(4)):
        st = psf_stack(eye, [0.0], 1.0, rays=10_000, seed=seed)
        (batched,) = psf_stacks([eye], [0.0], 1.0, rays=10_000, seed=seed)
        for got in (st, batched):
            assert torch.equal(got.psf, want.psf) and type(got.meta["seed"]) is int and got.meta == want.meta
        assert PSFStack.load(st.save(tmp_path / "stack.npz")).meta["seed"] == 4


def test_stratified_beats_random_sampling():
    eye = Wavefront.from_zernike({(2, 0): 0.8, (3, 1): 0.2, (4, 0): 0.1}, pupil_mm=5.0)
    ref = psf_stack(eye, [0.0], 1.0, rays=4_000_000, seed=99)
    err = {}
    for sampling in ("stratified", "random"):
        st = psf_stack(eye, [0.0], 1.0, rays=40_000, sampling=sampling, size=ref.size)
        err[sampling] = float((st.psf - ref.psf).abs().sum())
    assert err["stratified"] < 0.5 * err["random"]


def test_shift_refocuses_without_recomputing():
    eye = Wavefront.from_refraction(-0.5, pupil_mm=4.0)
    base = psf_stack(eye, [0.0, 0.5, 1.0, 1.5, 2.0], 1.0, rays=20_000)
    moved = base.shift(1.0)
    direct = psf_stack(eye, [1.0, 1.5, 2.0, 2.5, 3.0], 1.0, accommodation=1.0, rays=20_000)
    assert torch.allclose(moved.proximities, direct.proximities)
    assert torch.allclose(moved.psf, direct.psf, atol=1e-12) and moved.accommodation == 1.0


def test_size_none_holds_every_depth():
    eye = Wavefront.from_zernike({(3, -1): 0.5, (3, 3): 0.3}, pupil_mm=6.0)
    st = psf_stack(eye, [0.0, 3.0], 1.0, rays=10_000)
    assert min(st.meta["window_energy"]) > 1 - 1e-9
    assert st.size % 2 == 1
    small = psf_stack(eye, [0.0, 3.0], 1.0, rays=10_000, size=11)
    assert min(small.meta["window_energy"]) < 0.9  # reported, not hidden


def test_crop_keeps_requested_energy_and_centre():
    eye = Wavefront.from_zernike({(2, 0): 0.5, (3, 1): 0.3}, pupil_mm=5.0)
    st = psf_stack(eye, [0.0, 1.0], 1.0, method="wave")
    c = st.crop(0.99)
    assert c.size <= st.size and c.size % 2 == 1
    o = (st.size - c.size) // 2
    kept = st.psf[..., o:o + c.size, o:o + c.size].sum((-2, -1))
    assert float(kept.min()) >= 0.99
    assert torch.allclose(c.psf.sum((-2, -1)), torch.ones(2, 1, dtype=torch.float64))


def test_chromatic_blue_focuses_nearer():
    """LCA: with 555 nm as reference, 450 nm is 0.83 D myopic: sharpest near P = 0.83 D."""
    eye = Wavefront.from_zernike({}, pupil_mm=4.0)
    prox = torch.arange(0, 1.7, 0.083)
    st = psf_stack(eye, prox, 1.0, wavelengths_nm=[450.0], rays=20_000)
    best = float(prox[int(st.moments()["rms_radius"][:, 0].argmin())])
    assert best == pytest.approx(1.00 - 0.17, abs=0.05)
    rgb = psf_stack(eye, [0.0], 1.0, channels="rgb", rays=160_000)
    r = rgb.moments()["rms_radius"][0]
    assert float(r[1]) < float(r[0]) and float(r[1]) < float(r[2])  # green sharpest at infinity


def test_reference_wavelength_is_settable():
    """An aberrometer measuring at 840 nm: at 555 nm the eye is more myopic by R(840) - R(555)."""
    from vrtorch import lca_diopters
    eye = Wavefront.from_zernike({}, pupil_mm=4.0, wavelength_nm=840.0)
    shift = lca_diopters(840.0) - lca_diopters(555.0)
    st = psf_stack(eye, [0.0], 1.0, wavelengths_nm=[555.0], rays=100_000)
    want = 4.0 * shift * MRAD_ARCMIN
    assert disk_diameter_arcmin(st) == pytest.approx(want, rel=0.03)


def test_stiles_crawford_narrows_defocus_blur():
    """Weighting 10^(-0.041 r^2) shrinks <r^2> of a defocus disk to the weighted pupil moment."""
    eye = Wavefront.from_zernike({}, pupil_mm=6.0)
    st = psf_stack(eye, [2.0], 1.0, rays=250_000, stiles_crawford=True)
    r = torch.linspace(0, 3, 30001, dtype=torch.float64)
    w = 10 ** (-0.041 * r * r) * r
    mean_r2 = float((w * r * r).sum() / w.sum())  # pupil radius moment, mm^2
    want = math.sqrt(mean_r2) * 2.0 * MRAD_ARCMIN  # u = -D x
    assert float(st.moments()["rms_radius"][0, 0]) == pytest.approx(want, rel=0.02)


def test_thin_lens_blur_matches_circle_of_confusion():
    """Object-space blur a |P - P_f|; on the sensor, at v = f S / (S - f), it is the
    textbook circle of confusion a f |S2 - S1| / (S2 (S1 - f))."""
    cam = ThinLens(100.0, 2.8, 5.0, 36.0)
    st = psf_stack(cam, [0.5], 1.0, rays=250_000)
    want = cam.aperture_mm * abs(0.5 - 0.2) * MRAD_ARCMIN
    assert disk_diameter_arcmin(st) == pytest.approx(want, rel=0.02)
    v = 100.0 * 5000.0 / (5000.0 - 100.0)
    assert cam.coc_mm(2.0) == pytest.approx(v * want * ARCMIN_RAD, rel=1e-9)
    s1, s2 = 5000.0, 2000.0
    assert cam.coc_mm(2.0) == pytest.approx(cam.aperture_mm * 100.0 * abs(s2 - s1) / (s2 * (s1 - 100.0)),
                                            rel=1e-12)


def test_save_load_round_trip(tmp_path):
    eye = Wavefront.from_refraction(-1.0, pupil_mm=4.0)
    st = psf_stack(eye, [0.0, 1.0], 1.0, channels="rgb", wavelengths_nm=[460, 550, 620], rays=9_000)
    path = st.save(tmp_path / "stack.npz")
    back = PSFStack.load(path)
    assert torch.equal(back.psf, st.psf) and torch.equal(back.proximities, st.proximities)
    assert back.channels == ("R", "G", "B") and back.meta == st.meta
    assert back.pixel_arcmin == st.pixel_arcmin
    assert [p.name for p in tmp_path.iterdir()] == ["stack.npz"]  # no temporary left


@pytest.mark.parametrize("kwargs,match", [
    (dict(proximities=[0.0, float("nan")]), "proximities: expected finite"),
    (dict(proximities=[]), "at least one proximity"),
    (dict(pixel_arcmin=0.0), "pixel_arcmin: expected a value in"),
    (dict(method="magic"), "method: expected 'rays' or 'wave'"),
    (dict(channels="cmyk"), "channels: expected one of 'mono', 'rgb'"),
    (dict(rays=0), "rays: expected a positive integer"),
    (dict(size=10), "size: expected an odd PSF width"),
    (dict(proximities=[40.0], pixel_arcmin=0.01), "use a coarser pixel_arcmin"),
    (dict(pupil_mm=8.0), "cannot extrapolate"),
    (dict(accommodation=-1.0), "accommodation: expected a value in"),
])
def test_bad_arguments_are_clear_errors(kwargs, match):
    args = dict(optics=Wavefront.from_refraction(-1.0, pupil_mm=5.0), proximities=[0.0], pixel_arcmin=1.0)
    args.update(kwargs)
    with pytest.raises(OpticsError, match=match):
        psf_stack(**args)


def test_window_margins_rays_one_pixel_waves_ten_lambda_over_p_at_least_two():
    """A focused flat eye has no geometric extent: rays keep 1 px each side (3 px);
    waves keep 10 lambda / p = 3.18 arcmin at 6 mm, 2 px at 2 arcmin pixels (5 px),
    4 px at 1 arcmin (9 px)."""
    from vrtorch.psf.build import slice_windows

    flat = Wavefront.from_zernike({}, pupil_mm=6.0)
    assert slice_windows(flat, [0.0], 2.0) == [3]
    assert slice_windows(flat, [0.0], 2.0, method="wave") == [5]
    assert slice_windows(flat, [0.0], 1.0, method="wave") == [9]
    assert psf_stack(flat, [0.0], 2.0, method="wave").meta["windows"] == [5]


@pytest.mark.parametrize("depths", [60, 5000])  # one trace of all depths, or (over TRACE_ALL_MAX) each alone
def test_defocus_windows_are_the_disk_radius_plus_one_pixel_each_side(depths):
    """A flat eye's defocus disk at Delta D has radius p Delta D / 2 mrad; with
    rays each window is 2 ceil(r + 1) + 1 px. Depths chosen at r = n + 1/2 px
    (n = 0..49) give 2 n + 5 exactly, however many depths a request holds."""
    from vrtorch.psf.build import TRACE_ALL_MAX, slice_windows

    assert 60 < TRACE_ALL_MAX < 5000
    flat = Wavefront.from_zernike({}, pupil_mm=4.0)
    k = torch.arange(depths)
    r = 0.5 + (k % 50).double()
    prox = 2 * r * (1.0 * ARCMIN_RAD * 1e3) / 4.0  # 1 arcmin pixels
    assert slice_windows(flat, prox.tolist(), 1.0) == (2 * (k % 50) + 5).tolist()


def test_proximities_are_taken_in_the_eyes_precision():
    """0.1 D over a 4 mm pupil is a disk of 0.2 mrad radius: one pixel of 0.2 mrad,
    whose window is 2 ceil(1 + 1) + 1 = 5 px. Rounded to float32 (0.1000000015 D) it
    would be a hair over one pixel, and 7 px. The stack keeps the proximities given."""
    from vrtorch.psf.build import slice_windows

    flat = Wavefront.from_zernike({}, pupil_mm=4.0)
    pitch_arcmin = 0.2e-3 / ARCMIN_RAD
    assert slice_windows(flat, [0.1], pitch_arcmin) == [5]
    st = psf_stack(flat, [0.1, 0.3], pitch_arcmin)
    assert st.meta["windows"][0] == 5
    assert torch.equal(st.proximities, torch.tensor([0.1, 0.3], dtype=torch.float64))


def test_wavelengths_are_taken_in_the_eyes_precision():
    """At 500.1 nm (not a float32 number) the eye's LCA adds R(500.1) - R(555) =
    -0.357 D: 1 D is a disk of 0.643 D x 2 mm radius, one pixel at that pitch, whose
    window is 5 px, as psf_stack's. At float32's 500.1000061 nm it is a hair wider (7 px)."""
    import numpy as np

    from vrtorch.optics.chromatic import lca_diopters
    from vrtorch.psf.build import slice_windows

    flat = Wavefront.from_zernike({}, pupil_mm=4.0)
    shift = float(lca_diopters(np.array([500.1]))[0] - lca_diopters(555.0))
    pitch_arcmin = (1.0 + shift) * 2 * 1e-3 / ARCMIN_RAD
    assert slice_windows(flat, [1.0], pitch_arcmin, wavelengths_nm=[500.1]) == [5]
    assert psf_stack(flat, [1.0], pitch_arcmin, wavelengths_nm=[500.1]).meta["windows"] == [5]


def test_slice_windows_infers_chromatic_aberration_and_takes_a_size():
    """An eye's LCA widens its RGB windows (a camera's does not); a given size is
    every window, however wide the PSF would be, from 1 to 2047 px."""
    from vrtorch.psf.build import slice_windows

    eye = Wavefront.from_zernike({(2, 0): 0.3, (3, 1): 0.1}, pupil_mm=6.0)
    got = slice_windows(eye, [0.0, 1.0], 1.0, wavelengths_nm=[450.0, 650.0])
    assert got == psf_stack(eye, [0.0, 1.0], 1.0, wavelengths_nm=[450.0, 650.0], rays=1000).meta["windows"]
    assert got != slice_windows(eye, [0.0, 1.0], 1.0, wavelengths_nm=[450.0, 650.0], chromatic_aberration=False)
    wide = Wavefront.from_zernike({(2, 0): 50.0}, pupil_mm=6.0)
    for size in (1, 101, 2047):
        assert slice_windows(wide, [0.0, 1.0], 1.0, size=size) == [size, size]
    with pytest.raises(OpticsError, match=r"size: expected an odd PSF width in 1..2047 pixels, got -1"):
        slice_windows(eye, [0.0], 1.0, size=-1)


def test_a_psf_of_exactly_2047_px_fits():
    """1 D over 6 mm: a disk of 3 mrad radius; at 3 / 1021.5 mrad pixels that is
    1021.5 px, plus the rays' pixel of margin: 2 x 1023 + 1 = 2047 px, the largest."""
    from vrtorch.psf.build import slice_windows

    pitch_arcmin = 3 / 1021.5 * 1e-3 / ARCMIN_RAD
    assert slice_windows(Wavefront.from_zernike({}, pupil_mm=6.0), [1.0], pitch_arcmin) == [2047]


def test_a_small_window_is_the_crop_of_the_full_histogram():
    """Rays that leave a 5 px window are dropped, not wrapped: the window holds the
    full stack's central 5 x 5 pixels, renormalised (same rays, same seed)."""
    eye = Wavefront.from_zernike({(2, 0): -0.4, (3, 1): 0.02}, pupil_mm=4.0)  # M = +0.69 D
    full = psf_stack(eye, [2.0], 1.0, rays=10_000)
    small = psf_stack(eye, [2.0], 1.0, rays=10_000, size=5)
    c = full.size // 2
    want = full.psf[0, 0, c - 2:c + 3, c - 2:c + 3]
    assert torch.allclose(small.psf[0, 0], want / want.sum(), rtol=1e-12, atol=1e-15)


def test_eyes_beyond_the_monomial_order_trace_the_same_defocus_disk():
    """Order 12 (traced by the recursion): a tiny c_12^0 on 1 D of defocus still gives
    the disk of p D = 5 mrad: RMS radius R / sqrt 2 in x and y alike."""
    eye = Wavefront.from_zernike({(2, 0): 6.25 / (4 * math.sqrt(3)), (12, 0): 1e-4},
                                 pupil_mm=5.0)  # c_2^0 = -M r^2 / (4 sqrt 3), M = -1 D
    st = psf_stack(eye, [0.0], 1.0, rays=40_000)
    m = st.moments()
    assert float(m["rms_radius"][0, 0]) == pytest.approx(2.5 / math.sqrt(2) * MRAD_ARCMIN, rel=0.02)
    p = st.psf[0, 0]
    h = st.size // 2
    x = torch.arange(st.size, dtype=torch.float64) - h
    var_x, var_y = float((p.sum(0) * x**2).sum()), float((p.sum(1) * x**2).sum())
    assert var_x == pytest.approx(var_y, rel=0.02)


def _ray_psfs(eye, defocus, size, pitch_mrad, rays, **kw):
    from vrtorch.psf.rays import ray_psfs

    return ray_psfs(eye, torch.as_tensor(defocus, dtype=eye.dtype), size, pitch_mrad, rays=rays,
                    generator=torch.Generator().manual_seed(3), **kw)


@pytest.mark.parametrize("eye, delta, rays, pitch_mrad, stiles_crawford", [
    # Stiles-Crawford weights times the mask of the rays that leave the window.
    (Wavefront.from_zernike({(2, 0): 0.3, (3, 1): 0.2}, pupil_mm=4.0), 1.0, 4096, 0.1, True),
    # A -1 D eye's rays leave at +(x, y) mrad and delta adds -delta (x, y): at -1 D they
    # reach 2 r = 4 mrad (40 px) from the centre; they would meet there at +1 D.
    (Wavefront.from_refraction(-1.0, pupil_mm=4.0), -1.0, 4096, 0.1, False),
    # Four rays 50 to 200 px out (0.01 mrad pixels): all of them leave the window.
    (Wavefront.from_zernike({}, pupil_mm=4.0), 1.0, 4, 0.01, False),
])
def test_ray_psf_in_a_small_window_is_the_full_histogram_cropped(eye, delta, rays, pitch_mrad, stiles_crawford):
    """ray_psfs at 7 px is the full histogram's central 7 x 7 renormalised, with the
    window energy the full one times that crop's share (same rays, same seed): rays
    outside are dropped, whatever their apodisation, however far they land (four
    rays 50 to 200 px out leave the window empty)."""
    from vrtorch.psf.rays import ray_extents_px

    full_size = 2 * math.ceil(float(ray_extents_px(eye, [delta], pitch_mrad)[0]) + 1) + 1
    assert full_size > 40
    full, e_full = _ray_psfs(eye, [[delta]], full_size, pitch_mrad, rays, stiles_crawford=stiles_crawford)
    small, e_small = _ray_psfs(eye, [[delta]], 7, pitch_mrad, rays, stiles_crawford=stiles_crawford)
    c = full_size // 2
    crop = full[0, 0, c - 3:c + 4, c - 3:c + 4]
    share = float(crop.sum())
    assert share < 0.9
    # Nothing left inside: an empty window (all zero), not a wrapped or NaN one.
    assert torch.allclose(small[0, 0], crop / share if share > 0 else crop, rtol=1e-12, atol=1e-15)
    assert float(e_small[0, 0]) == pytest.approx(float(e_full[0, 0] * crop.sum()), rel=1e-12)
    assert float(e_full[0, 0]) == pytest.approx(1.0, rel=1e-12)


def test_two_wavelength_groups_are_each_their_own_defocus_disk():
    """A flat eye at (1 D, 2 D) for the two groups of one depth: each group's
    histogram is its own disk (the closed form, p delta / 2 = 2 and 4 mrad radius),
    to the rays' noise."""
    from vrtorch.psf.disk import disk_psfs

    flat = Wavefront.from_zernike({}, pupil_mm=4.0)
    defocus = torch.tensor([[1.0, 2.0], [2.0, 1.0]], dtype=torch.float64)
    hist, energy = _ray_psfs(flat, defocus, 41, 0.25, 40_000)
    exact, _ = disk_psfs(flat, defocus, 41, 0.25)
    err = (hist - exact).abs().sum(dim=(-2, -1))
    assert float(err.max()) < 0.03, err
    assert torch.allclose(energy, torch.ones_like(energy), rtol=1e-12)


def test_a_float32_ray_stack_past_2_24_histogram_bins_puts_every_ray_in_its_pixel():
    """600 depths x 2 wavelength groups of 128^2 padded bins is 1.17 x 2^24 bins, past
    the integers float32 holds exactly (odd indices there would round to their even
    neighbours: a column off). Each slice is that depth traced alone (a few bins)."""
    eye = Wavefront.from_zernike({(2, 0): 0.3, (3, 1): 0.05}, pupil_mm=4.0, dtype=torch.float32)
    defocus = torch.linspace(-1.0, 1.0, 600)[:, None] + torch.tensor([0.0, 0.2])
    full, _ = _ray_psfs(eye, defocus, 127, 0.05, 256)
    for d in (0, 300, 599):
        alone, _ = _ray_psfs(eye, defocus[d:d + 1], 127, 0.05, 256)
        assert torch.allclose(full[d], alone[0], rtol=1e-6, atol=1e-8), d


def test_random_sampling_stack_is_the_random_ray_histogram():
    """sampling="random": psf_stack draws 4,000 plain uniform rays (not a 63 x 63 grid)
    from its seed, the histogram ray_psfs makes of them."""
    from vrtorch.psf.rays import ray_psfs

    eye = Wavefront.from_zernike({(2, 0): 0.3, (3, 1): 0.1}, pupil_mm=4.0)
    st = psf_stack(eye, [1.0], 1.0, rays=4000, sampling="random", seed=5)
    assert st.meta["rays"] == 4000 and st.meta["sampling"] == "random"
    hist, _ = ray_psfs(eye, torch.tensor([[1.0]], dtype=torch.float64), st.size, ARCMIN_RAD * 1e3, rays=4000,
                       generator=torch.Generator().manual_seed(5), sampling="random", windows=st.meta["windows"])
    assert torch.allclose(st.psf[0, 0], hist[0, 0], rtol=1e-12, atol=1e-15)


def test_a_channel_sums_to_one_when_some_wavelengths_miss_its_window():
    """16 rays for 16 wavelengths (one each) in a 3 px window at 2 D: most of the
    wavelengths' rays land outside it (1.7% of the weight is inside), yet each
    channel, weighted over the wavelengths that are there, sums to 1."""
    eye = Wavefront.from_zernike({(2, 0): 0.5, (3, 1): 0.2}, pupil_mm=6.0)
    st = psf_stack(eye, [0.0, 2.0], 1.0, rays=16, channels="rgb", size=3)
    assert st.meta["window_energy"][1] < 0.05
    assert torch.allclose(st.psf.sum(dim=(-2, -1)), torch.ones(2, 3, dtype=torch.float64), rtol=1e-12)


@pytest.mark.parametrize("depths", [60, 5000])  # one trace of all depths, or (over TRACE_ALL_MAX) the extremes
def test_support_and_windows_are_sized_at_the_pixels_pitch(depths):
    """A flat 4 mm eye's disk at Delta D has radius 2 Delta mrad; the deepest depth's at
    r = 40.01 px of 1 arcmin takes 2 ceil(r + 1) + 1 = 85 px (a pitch off by 0.1%
    would make it 39.97 px and 83). The stack's width, its support and its widest
    window all hold it, whether every depth is traced or only the extreme ones."""
    from vrtorch.psf.build import TRACE_ALL_MAX, _prepare

    assert 60 < TRACE_ALL_MAX < 5000
    flat = Wavefront.from_zernike({}, pupil_mm=4.0)
    prox = torch.linspace(0.0, 40.01 * ARCMIN_RAD * 1e3 / 2, depths, dtype=torch.float64)
    job = _prepare(flat, prox, 1.0)
    assert (job.size, job.meta["support_px"], max(job.own), job.own[0]) == (85, 85, 85, 3)


@pytest.mark.parametrize("method", ["rays", "wave"])
def test_windows_past_trace_all_max_pairs_are_each_depths_own(method):
    """4,097 depths: more depth-wavelength pairs than one trace holds, so each
    depth's window is traced on its own; they are what slice_windows says, and the
    stack is sized to hold the widest."""
    from vrtorch.psf.build import TRACE_ALL_MAX, _prepare, slice_windows

    eye = Wavefront.from_zernike({(2, 0): 0.3, (3, 1): 0.1}, pupil_mm=4.0)
    prox = torch.linspace(0.0, 2.0, TRACE_ALL_MAX + 1, dtype=torch.float64)
    job = _prepare(eye, prox, 1.0, method=method, rays=1000)
    want = slice_windows(eye, prox, 1.0, method=method)
    assert job.own == want and job.size == max(want) and len(set(want)) > 10


def test_meta_records_the_request():
    """The stack's record holds the eye's coefficients, the support, and a display only
    where one was used (RGB)."""
    eye = Wavefront.from_zernike({(2, 0): 0.3, (3, 1): 0.1}, pupil_mm=4.0)
    st = psf_stack(eye, [0.0, 1.0], 1.0, rays=1000)
    assert st.meta["coefficients_um"] == eye.coefficients.tolist()
    assert st.meta["support_px"] == st.size == max(st.meta["windows"])
    assert st.meta["display"] is None and st.meta["channels"] == "mono"
    rgb = psf_stack(eye, [0.0], 1.0, rays=1600, channels="rgb", display="Apple Studio Display")
    assert rgb.meta["display"] == "Apple Studio Display"


def test_rgb_channels_weight_each_wavelengths_psf_by_the_displays_primaries():
    """A pure defocus (closed form, no ray noise) at three wavelengths: channel c of the
    RGB stack is sum_l w_cl psf_l, w the given display's weights (each row sums to 1),
    psf_l the mono stack at wavelength l alone, all in one 41 px window."""
    from vrtorch.optics.chromatic import channel_weights

    eye = Wavefront.from_zernike({(2, 0): 0.4}, pupil_mm=4.0)
    lam = [450.0, 550.0, 610.0]
    display = "Apple Studio Display"
    rgb = psf_stack(eye, [0.5], 1.0, channels="rgb", wavelengths_nm=lam, display=display, size=41)
    mono = torch.stack([psf_stack(eye, [0.5], 1.0, wavelengths_nm=[w], size=41).psf[0, 0] for w in lam])
    w = torch.as_tensor(channel_weights("rgb", lam, display))
    assert torch.allclose(rgb.psf[0], torch.einsum("cl,lhw->chw", w, mono), rtol=1e-12, atol=1e-15)
    assert not torch.allclose(w, torch.as_tensor(channel_weights("rgb", lam)), rtol=1e-3)


def test_rays_at_px_floor_counts_every_wavelength_groups_rays():
    """Two wavelength groups of 8,192 random rays: a narrow slice halves down to 2,048 a
    group, 4,096 in all, MIN_SLICE_RAYS (one group alone would stop at 4,096)."""
    from vrtorch.psf.build import MIN_SLICE_RAYS, slice_ray_counts

    eye = Wavefront.from_zernike({(2, 0): 0.3, (3, 1): 0.1}, pupil_mm=4.0)
    st = psf_stack(eye, [-0.5, 3.0], 1.0, rays=16_384, wavelengths_nm=[500.0, 600.0], sampling="random",
                   rays_at_px=63)
    assert MIN_SLICE_RAYS == 4096 and st.meta["rays"] == 8192
    assert st.meta["slice_rays"] == slice_ray_counts(8192, st.meta["windows"], 63, "random", groups=2)
    assert min(st.meta["slice_rays"]) == 2048
