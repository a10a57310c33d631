"""Focus and Strehl at the rendered wavelength (issue 7, items 1 and 2).

Truths: brute-force through-focus scans (RMS spot size of a white point, peak
Strehl), an aberration-free pupil built here, the Marechal closed form, and
the Thibos LCA formula written out.
"""
import math
import warnings

import numpy as np
import pytest
import torch

from vrtorch import PSFStack, Wavefront, load_patient, patient_names, psf_stack, random_eye
from vrtorch.psf.stack import strehl_ratio
from vrtorch.psf.summary import diffraction_limited, psf_summary, strehl_marechal

# The reference shares the stack's grid, size and oversampling; its pupil grid can
# differ (it follows the largest ray angle), so equal PSFs may differ by rounding.
# Measured: 0 (the aberration-free eye in focus), and every other Strehl below 0.993.
STREHL_TOL = 1e-6


def thibos_lca(lam_nm):
    return 1.68524 - 0.63346 / (lam_nm / 1000 - 0.21410)


def display_luminances(wavelengths_nm):
    """Luminance of each display primary at unit drive, sum_l S_c(l) V(l), read here
    straight from colour-science's tables (Brainard's CRT, CIE 1924 V)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import colour
    primaries = colour.MSDS_DISPLAY_PRIMARIES["Typical CRT Brainard 1997"]
    V = colour.colorimetry.SDS_LEFS_PHOTOPIC["CIE 1924 Photopic Standard Observer"]
    return np.array([sum(primaries[lam][c] * V[lam] for lam in wavelengths_nm) for c in range(3)])


def test_diffraction_limited_reference_is_the_focused_aberration_free_pupil():
    """The reference of an 840 nm-referenced aberrated eye is the same pupil with no
    aberrations and no chromatic shift, at the stack's wavelengths and channels."""
    eye = Wavefront.from_zernike({(2, 0): 0.3, (3, 1): 0.05}, pupil_mm=3.0, wavelength_nm=840)
    for channels in ("mono", "rgb"):
        st = psf_stack(eye, [0.0, 1.0], 0.5, method="wave", channels=channels,
                       wavelengths_nm=None if channels == "mono" else [450.0, 550.0, 610.0])
        ref = diffraction_limited(st)
        assert ref.psf.shape == (2, len(st.channels), st.size, st.size)
        for d, w in enumerate(st.meta["windows"]):  # each slice sampled as the stack's slice d
            truth = psf_stack(Wavefront.from_zernike({}, pupil_mm=3.0), [0.0], 0.5, method="wave",
                              channels=channels, wavelengths_nm=st.meta["wavelengths_nm"], size=w,
                              chromatic_aberration=False)
            assert torch.allclose(ref.window(d), truth.psf[0], atol=1e-6)
            assert ref.meta["wavelengths_nm"] == st.meta["wavelengths_nm"] == truth.meta["wavelengths_nm"]


def test_infrared_referenced_eye_is_diffraction_limited_at_its_rendered_focus():
    """Issue 7.1/7.2: an aberration-free eye referenced at 840 nm, focused on 0.5 m, has
    its through-focus Strehl (mono, 555 nm) peak at 2 D with Strehl 1, against a
    reference built here (not the eye's 840 nm label, not its chromatic shift)."""
    eye = Wavefront.from_zernike({}, pupil_mm=3.0, wavelength_nm=840)
    acc, note = eye.accommodation_for(0.5)
    assert note == "" and acc == pytest.approx(2.0 + thibos_lca(555) - thibos_lca(840), abs=1e-12)
    prox = 2.0 + torch.linspace(-0.2, 0.2, 9, dtype=torch.float64)
    st = psf_stack(eye, prox, 0.25, accommodation=acc, method="wave")
    # The reference is sampled as each slice is: the same window, so the same pupil grid.
    perfect = Wavefront.from_zernike({}, pupil_mm=3.0)
    strehl = []
    for d, w in enumerate(st.meta["windows"]):
        ref = psf_stack(perfect, [0.0], 0.25, method="wave", size=w)
        strehl.append(float(st.window(d).amax()) * st.meta["window_energy"][d]
                      / (float(ref.psf.amax()) * ref.meta["window_energy"][0]))
    strehl = torch.tensor(strehl, dtype=torch.float64)
    assert int(strehl.argmax()) == 4
    assert float(strehl[4]) == pytest.approx(1.0, abs=STREHL_TOL)
    assert float(strehl[0]) < 0.7 and float(strehl[-1]) < 0.7
    assert torch.allclose(strehl, strehl_ratio(st, diffraction_limited(st))[:, 0], atol=1e-9)


def test_rgb_focus_minimises_the_rms_spot_of_white():
    """Best polychromatic focus: for a white point (the display's primaries at unit
    drive, weighted by their luminance) the RMS spot of the luminance PSF, scanned
    through focus, is smallest at the distance the eye was focused on. The scan is
    geometric (rays), where the mean squared spot radius is exactly quadratic in focus."""
    eye = Wavefront.from_refraction(-1.0, pupil_mm=6.0, wavelength_nm=840)
    acc, _ = eye.accommodation_for(0.5, channels="rgb")
    dp = torch.linspace(-0.2, 0.2, 9, dtype=torch.float64)
    st = psf_stack(eye, 2.0 + dp, 0.5, accommodation=acc, channels="rgb", rays=400_000)
    y = torch.as_tensor(display_luminances(st.meta["wavelengths_nm"]))
    lum = (y[None, :, None, None] * st.psf).sum(1) / y.sum()
    c = torch.arange(st.size, dtype=torch.float64) - st.size // 2
    x, yy = c[None, :], c[:, None]
    m2 = [float((p * ((x - (p * x).sum()) ** 2 + (yy - (p * yy).sum()) ** 2)).sum()) for p in lum]
    a2, a1, _ = np.polyfit(dp.numpy(), m2, 2)
    # 555 nm focus would put the minimum 0.045 D away; a Rec. 709 luminance mix 0.005 D.
    assert -a1 / (2 * a2) == pytest.approx(0.0, abs=0.002)


@pytest.mark.slow
def test_rgb_focus_is_near_the_peak_of_polychromatic_strehl():
    """Wave optics, 3 mm: the luminance Strehl of a white point peaks within 0.03 D of
    the focus (measured: 0.022 D), and the focus loses under 0.5% of the peak."""
    eye = Wavefront.from_zernike({}, pupil_mm=3.0, wavelength_nm=840)
    acc, _ = eye.accommodation_for(0.5, channels="rgb")
    dp = torch.linspace(-0.1, 0.1, 5, dtype=torch.float64)
    st = psf_stack(eye, 2.0 + dp, 0.25, accommodation=acc, channels="rgb", method="wave")
    ref = diffraction_limited(st)
    y = torch.as_tensor(display_luminances(st.meta["wavelengths_nm"]))

    def peak(s):
        e = torch.as_tensor(s.meta["window_energy"], dtype=torch.float64)
        return ((y[None, :, None, None] * s.psf).sum(1) * e[:, None, None]).amax((-2, -1))

    strehl = (peak(st) / peak(ref)).numpy()
    a2, a1, a0 = np.polyfit(dp.numpy(), strehl, 2)
    best = -a1 / (2 * a2)
    assert best == pytest.approx(0.0, abs=0.03)
    assert strehl[2] >= 0.995 * (a0 - a1 ** 2 / (4 * a2))


def _eyes():
    eyes = [(name, load_patient(f"builtin:{name}").wavefront.rescale(3.0)) for name in patient_names()]
    eyes += [(f"random_eye({s})", random_eye(s, pupil_mm=3.0)) for s in range(3)]
    eyes += [("aberration-free at 840 nm", Wavefront.from_zernike({}, pupil_mm=3.0, wavelength_nm=840)),
             ("nearly perfect", Wavefront.from_zernike({(3, 1): 0.004, (4, 0): 0.006, (2, 2): 0.003},
                                                        pupil_mm=3.0, wavelength_nm=840))]
    return eyes


@pytest.mark.parametrize("channels", ["mono", pytest.param("rgb", marks=pytest.mark.slow)])
def test_strehl_never_exceeds_one(channels):
    """Every built-in preset, three random eyes and two near-perfect ones, at and
    around the far point at the rendered wavelength: Strehl <= 1."""
    for name, eye in _eyes():
        far = -(eye.refraction().M + eye.chromatic_shift(channels))
        st = psf_stack(eye, [far - 0.25, far, far + 0.25, far + 1.0], 0.5, method="wave", channels=channels)
        strehl = strehl_ratio(st, diffraction_limited(st))
        assert float(strehl.max()) <= 1 + STREHL_TOL, name
        assert float(strehl.min()) > 0, name
        if name == "aberration-free at 840 nm" and channels == "mono":  # rgb keeps its LCA
            assert float(strehl[1, 0]) == pytest.approx(1.0, abs=STREHL_TOL)


def test_marechal_uses_the_rendered_wavelength_and_its_chromatic_shift():
    """An 840 nm-referenced eye with lambda/20 (at 555 nm) of spherical aberration,
    focused at 0.5 m: the summary's Marechal estimate is exp(-(2 pi sigma / 0.555)^2)
    at 2 D and agrees with the wave Strehl."""
    sigma = 0.555 / 20
    eye = Wavefront.from_zernike({(4, 0): sigma}, pupil_mm=4.0, wavelength_nm=840)
    acc, _ = eye.accommodation_for(0.5)
    st = psf_stack(eye, [2.0, 2.1], 0.03, accommodation=acc, method="wave", size=61)
    depths = psf_summary(st, eye)["depths"]
    assert depths[0]["strehl_marechal"][0] == pytest.approx(math.exp(-(2 * math.pi * sigma / 0.555) ** 2),
                                                            rel=1e-9)
    for d in depths:
        assert d["strehl_marechal"][0] == pytest.approx(d["strehl"][0], abs=0.015)


def test_marechal_per_channel_matches_wave_strehl_in_rgb():
    """Small pupil (1.5 mm), RGB: each channel's Marechal mix of its wavelengths
    (chromatic defocus included, peaks weighted by 1 / lambda^2) matches its wave Strehl."""
    eye = Wavefront.from_zernike({(3, 1): 0.01}, pupil_mm=1.5, wavelength_nm=840)
    acc, _ = eye.accommodation_for(1.0, channels="rgb")
    st = psf_stack(eye, [1.0, 1.3], 0.25, accommodation=acc, channels="rgb", method="wave")
    wave = strehl_ratio(st, diffraction_limited(st))
    assert torch.allclose(strehl_marechal(st, eye), wave, atol=0.015)
    assert float(wave[0, 2]) < float(wave[0, 1]) - 0.1  # blue is out of focus at the focus


def test_marechal_closed_form_at_an_unrounded_wavelength_without_chromatic_shift():
    """One wavelength (500.1 nm, not a float32 number), chromatic aberration off: at
    the accommodated depth S = exp(-(2 pi sigma / lambda)^2), sigma the RMS of the
    eye's own coma and spherical aberration; returned in the stack's dtype."""
    eye = Wavefront.from_zernike({(3, 1): 0.03, (4, 0): 0.02}, pupil_mm=4.0)
    kw = dict(accommodation=1.0, wavelengths_nm=[500.1], chromatic_aberration=False, rays=1000)
    st = psf_stack(eye, [1.0], 1.0, **kw)
    sigma = math.sqrt(0.03**2 + 0.02**2)
    assert float(strehl_marechal(st, eye)) == pytest.approx(math.exp(-(2 * math.pi * sigma / 0.5001) ** 2),
                                                            rel=1e-12)
    st32 = psf_stack(Wavefront.from_zernike({(3, 1): 0.03, (4, 0): 0.02}, pupil_mm=4.0, dtype=torch.float32),
                     [1.0], 1.0, **kw)
    assert strehl_marechal(st32, eye).dtype == torch.float32


def test_marechal_mixes_wavelengths_with_the_stacks_display():
    """S_c = sum_l w_cl S_l / l^2 / sum_l w_cl / l^2, w the channel weights of the
    display the stack was rendered for (not the default one)."""
    from vrtorch.optics.chromatic import channel_weights

    display = "Apple Studio Display"
    eye = Wavefront.from_zernike({(4, 0): 0.03}, pupil_mm=3.0)
    lam = [450.0, 550.0, 610.0]
    st = psf_stack(eye, [0.0], 1.0, channels="rgb", wavelengths_nm=lam, display=display,
                   chromatic_aberration=False, rays=1000)
    s_l = np.exp(-(2 * math.pi * 0.03 / np.array(lam) * 1000) ** 2)  # no chromatic shift
    w = channel_weights("rgb", lam, display) / np.square(lam)
    want = (w * s_l).sum(axis=1) / w.sum(axis=1)
    assert strehl_marechal(st, eye)[0].tolist() == pytest.approx(want.tolist(), rel=1e-12)
    assert not np.allclose(want, (channel_weights("rgb", lam) / np.square(lam) * s_l).sum(axis=1)
                           / (channel_weights("rgb", lam) / np.square(lam)).sum(axis=1), rtol=1e-6)


@pytest.mark.parametrize("options", [dict(stiles_crawford=True), dict(oversample=3),
                                     dict(channels="rgb", wavelengths_nm=[450.0, 610.0],
                                          display="Apple Studio Display")],
                         ids=["stiles-crawford", "oversample", "display"])
def test_diffraction_limited_reference_keeps_the_stacks_pupil_sampling_and_display(options):
    """The reference is the aberration-free pupil computed as the stack was: with its
    apodisation, its oversampling and its display's weights, in its dtype."""
    eye = Wavefront.from_zernike({(3, 1): 0.05}, pupil_mm=3.0, dtype=torch.float32)
    st = psf_stack(eye, [0.0], 1.0, method="wave", **options)
    ref = diffraction_limited(st)
    truth = psf_stack(Wavefront.from_zernike({}, pupil_mm=3.0, dtype=torch.float32), [0.0], 1.0,
                      method="wave", size=st.meta["windows"][0], chromatic_aberration=False, **options)
    assert ref.psf.dtype == torch.float32
    assert torch.allclose(ref.psf, truth.psf, atol=1e-7)
    assert ref.meta["oversample"] == truth.meta["oversample"]
    assert ref.meta["window_energy"] == truth.meta["window_energy"]


def test_diffraction_limited_reference_of_a_stack_without_window_metadata():
    """A stack from elsewhere (no meta["windows"]) is referenced at its full width."""
    eye = Wavefront.from_zernike({(3, 1): 0.05}, pupil_mm=3.0)
    st = psf_stack(eye, [0.0, 0.5], 1.0, method="wave", size=31)
    meta = {k: v for k, v in st.meta.items() if k != "windows"}
    ref = diffraction_limited(PSFStack(st.psf, st.proximities, st.pixel_arcmin, meta=meta))
    assert ref.meta["windows"] == [31, 31]
    truth = psf_stack(Wavefront.from_zernike({}, pupil_mm=3.0), [0.0], 1.0, method="wave", size=31,
                      chromatic_aberration=False)
    assert torch.allclose(ref.psf, truth.psf.expand(2, -1, -1, -1), atol=1e-12)
