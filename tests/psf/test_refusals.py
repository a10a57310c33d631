"""What psf_stack says when it refuses: the whole message a user reads, for each
cause (the eye's coefficients, the defocus range up, down or both ways, too many
rays, too many depths, one depth too large), with the numbers worked out by hand."""
import math
import re

import pytest
import torch

from vrtorch import Wavefront, psf_stack
from vrtorch.errors import ArgumentError, OpticsError, VrtorchError
from vrtorch.psf.build import PSFTooWideError, _round3
from vrtorch.psf.stack import ARCMIN_RAD
from vrtorch.psf.memory import default_memory_limit, format_bytes

SPHERICAL = Wavefront.from_zernike({(4, 0): 0.1}, pupil_mm=6.0)
# A pure defocus is a closed-form disk; coma makes psf_stack trace rays.
COMA = Wavefront.from_zernike({(2, 0): 0.6, (3, 1): 0.1}, pupil_mm=4.0)
HEAD = "PSF too wide: it needs {} px across (at most 2047) at pixel_arcmin={}: "


def too_wide(eye, proximities, **kwargs):
    with pytest.raises(PSFTooWideError) as info:
        psf_stack(eye, proximities, rays=1000, **kwargs)
    return str(info.value), info.value.min_pixel_arcmin


@pytest.mark.parametrize("eye,method,message,finest", [
    # 999 µm of defocus over 6 mm: rays 8045 arcmin out; 8045 / (1023 - 1) px -> 7.88.
    (Wavefront.from_zernike({(2, 0): 999.0, (3, 1): 5.0}, pupil_mm=6.0), "rays",
     HEAD.format(16093, 1) + "the eye's coefficients alone spread rays 8045 arcmin from the centre "
     "(largest: Z2_0 = 999 µm over the 6 mm pupil); use a coarser pixel_arcmin (at least 7.88 fits)", 7.88),
    # Waves keep 10 lambda / p = 3.2 arcmin more, but 5608 / (1023 - 2) is larger still.
    (Wavefront.from_zernike({(2, -2): -999.0}, pupil_mm=6.0), "wave",
     HEAD.format(11225, 1) + "the eye's coefficients alone spread rays 5608 arcmin from the centre "
     "(largest: Z2_-2 = -999 µm over the 6 mm pupil); use a coarser pixel_arcmin (at least 5.5 fits)", 5.5),
])
def test_too_wide_blames_the_largest_coefficient(eye, method, message, finest):
    assert too_wide(eye, [0.0], pixel_arcmin=1.0, method=method) == (message, finest)


@pytest.mark.parametrize("proximities,accommodation,cause,finest", [
    # 20 D over 6 mm: a disk of radius 60 mrad = 206 arcmin (spherical aberration pulls
    # it to 203); 1023 px of 0.1 arcmin hold 10.2 D; 203.2 / 1022 -> 0.199.
    ([0.0, 20.0], 0.0, "proximities 0..20 D (objects at 0.05 m) at accommodation 0 D defocus rays up to "
     "203.2 arcmin from the centre; at this pitch proximities up to 10.2 D (objects beyond 0.098 m) fit",
     0.199),
    ([0.0, 40.0], 20.0, "proximities 0..40 D (objects at 0.025 m) at accommodation 20 D defocus rays up to "
     "209.3 arcmin from the centre; at this pitch proximities 10.4..30.2 D fit", 0.205),
    ([0.0, 1.0], 20.0, "proximities 0..1 D (objects at 1 m) at accommodation 20 D defocus rays up to "
     "209.3 arcmin from the centre; at this pitch proximities down to 10.4 D fit", 0.205),
    ([-20.0, 0.0], 0.0, "proximities -20..0 D at accommodation 0 D defocus rays up to "
     "209.3 arcmin from the centre; at this pitch proximities down to -9.61 D fit", 0.205),
], ids=["up", "both-ways", "down", "beyond-infinity"])
def test_too_wide_blames_the_defocus_range_with_what_fits(proximities, accommodation, cause, finest):
    width = 4067 if proximities[1] == 20.0 else 4191
    message = (HEAD.format(width, 0.1) + cause +
               f"; use a coarser pixel_arcmin (at least {finest:g} fits)")
    assert too_wide(SPHERICAL, proximities, pixel_arcmin=0.1, accommodation=accommodation) == (message, finest)


def test_too_wide_wave_pitch_adds_the_diffraction_margin():
    """3 mm pupil: 10 lambda / p = 1.85 mrad = 6.36 arcmin of margin; (96.98 + 6.36) / 1023
    = 0.101 arcmin rounds up to 0.102 (the rays' 96.98 / 1022 would say 0.0949)."""
    eye = Wavefront.from_zernike({(4, 0): 0.1}, pupil_mm=3.0)
    message, finest = too_wide(eye, [0.0, 20.0], pixel_arcmin=0.1, method="wave")
    assert message == (HEAD.format(2069, 0.1) + "proximities 0..20 D (objects at 0.05 m) at accommodation "
                       "0 D defocus rays up to 96.98 arcmin from the centre; at this pitch proximities up "
                       "to 19.7 D (objects beyond 0.0508 m) fit; use a coarser pixel_arcmin (at least 0.102 fits)")
    assert finest == 0.102


@pytest.mark.parametrize("value,up,want", [
    (0.10102, True, 0.102), (0.10102, False, 0.101), (-0.10102, True, -0.101), (-0.10102, False, -0.102),
    (123456.0, True, 124000.0), (0.0015, True, 0.0015), (0.0, True, 0.0), (float("inf"), False, float("inf")),
])
def test_round3_rounds_to_three_figures_in_the_asked_direction(value, up, want):
    assert _round3(value, up=up) == want


def refusal(**kwargs):
    with pytest.raises(ArgumentError) as info:
        psf_stack(COMA, **kwargs)
    return str(info.value)


MEMORY_HEAD = "psf_stack: expected to need {} of memory, more than the limit of {} (memory_limit_bytes): "


def test_memory_refusal_names_the_rays_that_fit():
    """Drawing rays holds 96 bytes each (16 of samples, 80 while drawn): 10^9 rays
    (31,622^2 as stratified) need 96 GB; 10^9 / 96 = 10,416,666 fit in 1 GB."""
    assert refusal(proximities=[0.0, 1.0], pixel_arcmin=1.0, rays=10**9, memory_limit_bytes=1e9) == (
        MEMORY_HEAD.format("96 GB", "1 GB") + "rays: 1,000,000,000 requested; at most 10,416,666 fit")


def test_memory_refusal_splits_rays_among_wavelengths():
    """Two wavelengths: 5 10^8 rays each (22,361^2 stratified), drawn at 16 + 40 bytes
    a ray: 56 GB. What fits is set by the splat: 80 bytes a ray, a scatter step of
    2^20 x 320 bytes and four 32^2-pixel histograms a slice: 2 x 8,304,057 rays."""
    assert refusal(proximities=[0.0, 1.0], pixel_arcmin=1.0, rays=10**9, wavelengths_nm=[500.0, 600.0],
                   memory_limit_bytes=1e9) == (
        MEMORY_HEAD.format("56 GB", "1 GB") + "rays: 1,000,000,000 requested (500,014,321 per wavelength "
        "x 2); at most 16,608,114 fit")


def test_memory_refusal_names_the_depths_that_fit():
    """25 x 25 px slices of 961 rays: four 26^2 histograms, three more slices' worth
    of sums and three of output, float64: 8 (7 x 676 + 3 x 625) = 52,856 bytes a
    depth; 10^5 depths need 5.29 GB, 18,919 fit in 1 GB."""
    assert refusal(proximities=[0.0] * 100_000, pixel_arcmin=1.0, rays=1000, memory_limit_bytes=1e9) == (
        MEMORY_HEAD.format("5.29 GB", "1 GB") + "proximities: 100,000 depths x 1 wavelength(s) of 25 x 25 px; "
        "at most 18,919 depths fit")


@pytest.mark.parametrize("method,needs,one,grid", [
    # 1029 px: 8 (7 x 1030^2 + 3 x 1029^2) = 84.8 MB a depth.
    ("rays", "170 MB", "84.8 MB", "1029 x 1029 px"),
    ("wave", "91.6 MB", "77.6 MB", "a 295 x 295 pupil grid"),
])
def test_memory_refusal_when_one_depth_does_not_fit(method, needs, one, grid):
    assert refusal(proximities=[0.0, 8.0], pixel_arcmin=0.1, rays=1000, method=method,
                   memory_limit_bytes=1e7) == (
        MEMORY_HEAD.format(needs, "10 MB") + f"one depth alone needs {one} ({grid} at pixel_arcmin=0.1); "
        "use a coarser pixel_arcmin, a smaller pupil or less defocus")


def test_memory_refusal_at_the_default_limit_says_how_to_change_it():
    limit = default_memory_limit()
    message = refusal(proximities=[0.0, 1.0], pixel_arcmin=1.0, rays=10**13)
    assert message == (
        f"psf_stack: expected to need 960 TB of memory, more than the limit of {format_bytes(limit)} (the "
        "default, half the physical memory; memory_limit_bytes or --memory-gb changes it): rays: "
        f"10,000,000,000,000 requested; at most {int(limit // 96):,} fit")
    assert re.search(r"at most [\d,]+ fit$", message)


@pytest.mark.parametrize("coefficients,pupil_mm,pixel_arcmin,method,message", [
    # Piston is never to blame; the largest other term is (here a 900 µm tilt).
    ({(0, 0): 999.0, (1, 1): 900.0, (2, 0): 5.0}, 6.0, 1.0, "rays",
     HEAD.format(4209, 1) + "the eye's coefficients alone spread rays 2102 arcmin from the centre (largest: "
     "Z1_1 = 900 µm over the 6 mm pupil); use a coarser pixel_arcmin (at least 2.06 fits)"),
    # A 1 µm coefficient is blamed too; the spread is in arcmin at any pitch (57.85 px x 0.001).
    ({(2, 0): 1.0, (3, 1): 0.5}, 2.0, 0.001, "rays",
     HEAD.format(115703, 0.001) + "the eye's coefficients alone spread rays 57.85 arcmin from the centre "
     "(largest: Z2_0 = 1 µm over the 2 mm pupil); use a coarser pixel_arcmin (at least 0.0567 fits)"),
    # Waves: 5575 / (1023 - 2) = 5.460 rounds up to 5.46 (5575 / 1020 would give 5.47).
    ({(2, -2): -993.0}, 6.0, 1.0, "wave",
     HEAD.format(11157, 1) + "the eye's coefficients alone spread rays 5575 arcmin from the centre "
     "(largest: Z2_-2 = -993 µm over the 6 mm pupil); use a coarser pixel_arcmin (at least 5.46 fits)"),
], ids=["not-piston", "one-micron", "wave-finest"])
def test_too_wide_names_the_culprit_term(coefficients, pupil_mm, pixel_arcmin, method, message):
    eye = Wavefront.from_zernike(coefficients, pupil_mm=pupil_mm)
    assert too_wide(eye, [0.0], pixel_arcmin=pixel_arcmin, method=method)[0] == message


@pytest.mark.parametrize("proximities,accommodation,pixel_arcmin,width,cause,finest", [
    # At 0.005 arcmin only |P| <= 0.697 D fits: below 1 D, so no "objects beyond".
    ([0.0, 0.9], 0.0, 0.005, 2701, "proximities 0..0.9 D (objects at 1.11 m) at accommodation 0 D defocus rays "
     "up to 6.742 arcmin from the centre; at this pitch proximities up to 0.697 D (objects beyond 1.43 m) fit",
     "0.0066"),
    # Both proximities beyond what fits, on the same side: only the upper edge is named.
    ([0.9, 1.0], 0.0, 0.005, 3045, "proximities 0.9..1 D (objects at 1 m) at accommodation 0 D defocus rays "
     "up to 7.603 arcmin from the centre; at this pitch proximities up to 0.697 D (objects beyond 1.43 m) fit",
     "0.00744"),
    # A flat eye at 0.0001 arcmin: only |P - A| <= 0.0099 D fits, so proximities down to 20 D.
    ([0.0, 1.0], 20.0, 0.0001, 4125301, "proximities 0..1 D (objects at 1 m) at accommodation 20 D defocus rays "
     "up to 206.3 arcmin from the centre; at this pitch proximities down to 20 D fit", "0.202"),
], ids=["under-one-diopter", "both-beyond", "narrow-band"])
def test_too_wide_edges_of_the_range_that_fits(proximities, accommodation, pixel_arcmin, width, cause, finest):
    eye = SPHERICAL if pixel_arcmin == 0.005 else Wavefront.from_zernike({}, pupil_mm=6.0)
    message = (HEAD.format(width, pixel_arcmin) + cause +
               f"; use a coarser pixel_arcmin (at least {finest} fits)")
    assert too_wide(eye, proximities, pixel_arcmin=pixel_arcmin, accommodation=accommodation)[0] == message


def test_too_wide_counts_the_chromatic_defocus_of_every_wavelength():
    """450-650 nm: the blue end adds about 1 D to the near side (207.4 against 203.2
    arcmin at 555 nm alone), so less fits (9.8 against 10.2 D)."""
    message, finest = too_wide(SPHERICAL, [0.0, 20.0], pixel_arcmin=0.1, wavelengths_nm=[450.0, 555.0, 650.0])
    assert message == (HEAD.format(4151, 0.1) + "proximities 0..20 D (objects at 0.05 m) at accommodation 0 D "
                       "defocus rays up to 207.4 arcmin from the centre; at this pitch proximities up to 9.8 D "
                       "(objects beyond 0.102 m) fit; use a coarser pixel_arcmin (at least 0.203 fits)")
    assert finest == 0.203


def test_memory_refusal_at_exactly_the_limit():
    """Drawing takes 96 bytes a ray: a limit of exactly 96 x 10^7 bytes holds exactly
    10^7 rays (the limit itself still fits)."""
    assert refusal(proximities=[0.0, 1.0], pixel_arcmin=1.0, rays=10**9, memory_limit_bytes=96 * 10**7).endswith(
        "rays: 1,000,000,000 requested; at most 10,000,000 fit")


def test_memory_refusal_when_a_single_ray_or_depth_just_fits():
    """A limit of exactly what one ray (or one depth) needs: that one fits."""
    from vrtorch.psf.memory import psf_stack_bytes

    # Order 8: tracing one ray holds 48 + 270 x 8 = 2208 bytes, two 4416, more than the
    # 2616 of a 5 x 5 stack's histograms and output, which one ray needs.
    eye = Wavefront.from_zernike({(2, 0): 0.01, (8, 0): 1e-4}, pupil_mm=1.0)
    size = psf_stack(eye, [0.0], 5.0, rays=1000).size
    kw = dict(method="rays", depths=1, wavelengths=1, channels=1, size=size, max_order=8)
    assert (size, psf_stack_bytes(rays=1, **kw), psf_stack_bytes(rays=2, **kw)) == (5, 2616, 4416)
    with pytest.raises(ArgumentError, match=r"rays: 1,000 requested; at most 1 fit$"):
        psf_stack(eye, [0.0], 5.0, rays=1000, memory_limit_bytes=2616)
    # 1029 x 1029 px: one depth needs 84,822,584 bytes (8 (7 x 1030^2 + 3 x 1029^2)).
    assert refusal(proximities=[0.0, 8.0], pixel_arcmin=0.1, rays=1000, memory_limit_bytes=84_822_584).endswith(
        "proximities: 2 depths x 1 wavelength(s) of 1029 x 1029 px; at most 1 depths fit")


def test_memory_refusal_on_a_gpu_names_its_default():
    import torch

    from vrtorch.psf.build import _too_much_memory

    def need(depths=3, rays_=None):
        return 10**9 * depths

    err = _too_much_memory(need, 2.5e9, True, torch.device("cuda"), "wave", 3, 1, 101, 0, 256, 0.5)
    assert str(err) == ("psf_stack: expected to need 3 GB of memory, more than the limit of 2.5 GB (the default, "
                        "90% of the GPU; memory_limit_bytes or --memory-gb changes it): proximities: 3 depths x 1 "
                        "wavelength(s) of 101 x 101 px; at most 2 depths fit")


def test_wave_margin_is_two_pixels_where_the_diffraction_tail_is_narrower():
    """8 mm pupil at 555 nm: 10 lambda / p = 0.694 mrad is 1.77 px of 1.3475 arcmin
    (0.39197 mrad), under the wave margin's 2 px floor. A flat eye spreads
    4 mm x P mrad = 10.2048 px per D: 0 and 1 D take 2 ceil(0 + 2) + 1 = 5 and
    2 ceil(10.20 + 2) + 1 = 27 px; 100 D, 2 ceil(1020.48 + 2) + 1 = 2047 px, the
    widest that fits; 120 D does not, and the message says what does:
    (1023 - 2) / 10.2048 = 100.05 D, quoted as 100."""
    from vrtorch.psf.build import slice_windows

    flat = Wavefront.from_zernike({}, pupil_mm=8.0)
    assert slice_windows(flat, [0.0, 1.0, 100.0], 1.3475, method="wave") == [5, 27, 2047]
    with pytest.raises(PSFTooWideError, match=r"at this pitch proximities up to 100 D \(objects beyond "
                       r"0\.01 m\) fit; "):
        slice_windows(flat, [0.0, 120.0], 1.3475, method="wave")


@pytest.mark.parametrize("excess", [1e-9, 1e-7])
def test_the_quoted_pitch_fits_a_request_just_past_a_round_pitch(excess):
    """A flat 4 mm eye at P D spreads rays 2 P mrad; at 0.01 arcmin a ray PSF fits
    up to 2 P mrad = 1022 px. A hair more defocus needs 2049 px there, so the
    finest pitch that fits is a hair above 0.01 arcmin: the message must quote
    0.0101 (the next 3-figure pitch up), which fits, not 0.01, which does not."""
    from vrtorch.psf.build import slice_windows

    flat = Wavefront.from_zernike({}, pupil_mm=4.0)
    P = 0.01 * 1022 * ARCMIN_RAD * 1e3 / 2 * (1 + excess)
    with pytest.raises(PSFTooWideError) as info:
        slice_windows(flat, [P], 0.01)
    assert info.value.min_pixel_arcmin == 0.0101
    assert slice_windows(flat, [P], info.value.min_pixel_arcmin) == [2 * math.ceil(1022 / 1.01 + 1) + 1]


def test_a_window_no_ray_reaches_is_refused_not_nan():
    """16 rays of a 2 D, 6 mm defocus disk (about 80 px across at 1 arcmin) into a
    1 px window: no ray lands there, so there is nothing to normalise."""
    eye = Wavefront.from_zernike({(2, 0): 0.5, (3, 1): 0.2}, pupil_mm=6.0)
    with pytest.raises(OpticsError) as info:
        psf_stack(eye, [2.0], 1.0, rays=16, size=1)
    assert str(info.value) == ("the PSF at 2 D has no light in its 1 px window (16 rays): "
                               "use more rays or a larger size")
    assert float(psf_stack(eye, [2.0], 1.0, rays=4096, size=1).psf.sum()) == 1.0  # rays that land: normalised


@pytest.mark.parametrize("kwargs,error,message", [
    (dict(pixel_arcmin=10800.5), OpticsError, "pixel_arcmin: expected a value in (0, 10800] arcmin, got 10800.5"),
    (dict(pixel_arcmin=0.0), OpticsError, "pixel_arcmin: expected a value in (0, 10800] arcmin, got 0.0"),
    (dict(accommodation=30.5), OpticsError, "accommodation: expected a value in [0, 30] D, got 30.5"),
    (dict(rays=0), OpticsError, "rays: expected a positive integer, got 0"),
    (dict(rays_at_px=2048), OpticsError, "rays_at_px: expected None or a width in 1..2047 pixels, got 2048"),
    (dict(rays_at_px=0), OpticsError, "rays_at_px: expected None or a width in 1..2047 pixels, got 0"),
    (dict(seed=-1), ArgumentError, "seed: expected an integer in [0, 2^63 - 1], got -1"),
    (dict(seed=2**63), ArgumentError, "seed: expected an integer in [0, 2^63 - 1], got 9223372036854775808"),
    (dict(seed=1.5), ArgumentError, "seed: expected an integer in [0, 2^63 - 1], got 1.5"),
    (dict(memory_limit_bytes=0), ArgumentError, "memory_limit_bytes: expected a value in (0, inf] bytes, got 0"),
    (dict(memory_limit_bytes=-5.0), ArgumentError,
     "memory_limit_bytes: expected a value in (0, inf] bytes, got -5.0"),
], ids=["pitch-over", "pitch-zero", "accommodation-over", "no-rays", "rays-at-px-over", "rays-at-px-zero",
        "seed-negative", "seed-over", "seed-fraction", "no-memory", "negative-memory"])
def test_each_argument_is_refused_just_past_its_range_with_the_whole_message(kwargs, error, message):
    """Just outside each range: the error's own type and the whole line, which names the
    field, its valid range with its unit, and the value given."""
    args = {**dict(proximities=[0.0], pixel_arcmin=1.0, rays=1000), **kwargs}
    with pytest.raises(VrtorchError) as info:
        psf_stack(COMA, **args)
    assert type(info.value) is error and str(info.value) == message


@pytest.mark.parametrize("kwargs,meta", [
    (dict(pixel_arcmin=10800.0), dict(rays=1024)),  # a 180 deg pixel: the widest pitch allowed
    (dict(proximities=[30.0], accommodation=30.0), dict(rays=1024)),  # the most accommodation, focused
    (dict(rays=1), dict(rays=1)),  # one ray: a 1 x 1 stratified grid
    (dict(rays=1, sampling="random"), dict(rays=1)),  # one random ray, not rounded up
    # Every slice is at least 1 px wide: all 10^4 rays; a slice far narrower than 2047 px
    # takes the fewest halving level of 100^2 at or above MIN_SLICE_RAYS, 71^2.
    (dict(rays=10_000, rays_at_px=1), dict(rays_at_px=1, slice_rays=[10_000])),
    (dict(rays=10_000, rays_at_px=2047), dict(rays_at_px=2047, slice_rays=[5041])),
    (dict(seed=2**63 - 1), dict(seed=2**63 - 1)),
    (dict(seed=0), dict(seed=0)),
], ids=["pitch-max", "accommodation-max", "one-ray", "one-random-ray", "rays-at-px-1", "rays-at-px-max",
        "seed-max", "seed-zero"])
def test_each_argument_is_accepted_at_the_ends_of_its_range(kwargs, meta):
    args = {**dict(proximities=[0.0], pixel_arcmin=1.0, rays=1000), **kwargs}
    st = psf_stack(COMA, **args)
    assert {k: st.meta[k] for k in meta} == meta
    assert torch.allclose(st.psf.sum(dim=(-2, -1)), torch.ones(1, 1, dtype=torch.float64), atol=1e-12)


def _exactly_at_the_limit(eye, proximities, pixel_arcmin, **kwargs):
    """psf_stack at a memory limit of exactly its estimate fits; a byte less is refused."""
    from vrtorch.psf.memory import psf_stack_bytes

    st = psf_stack(eye, proximities, pixel_arcmin, **kwargs)
    C, L = st.psf.shape[1], len(st.meta["wavelengths_nm"])
    need = dict(method="rays", depths=len(proximities), wavelengths=L, channels=C, size=st.size,
                dtype=eye.dtype, max_order=eye.max_order, rays=st.meta["rays"],
                stiles_crawford=kwargs.get("stiles_crawford", False))
    limit = psf_stack_bytes(**need)
    assert torch.equal(psf_stack(eye, proximities, pixel_arcmin, memory_limit_bytes=limit, **kwargs).psf, st.psf)
    with pytest.raises(ArgumentError, match=r"^psf_stack: expected to need .* \(memory_limit_bytes\): "):
        psf_stack(eye, proximities, pixel_arcmin, memory_limit_bytes=limit - 1, **kwargs)
    return psf_stack_bytes, need


def test_memory_estimate_at_exactly_the_limit_counts_dtype_and_apodisation():
    """A float32 Stiles-Crawford stack of ten depths, 1,024 rays: the scatter step
    (40 numbers a ray-depth pair) is its peak, and the apodisation weight (4 bytes a
    ray) and float32 itself are in it: the exact estimate fits, a byte less does not."""
    eye = Wavefront.from_zernike({(2, 0): 0.6, (3, 1): 0.1}, pupil_mm=4.0, dtype=torch.float32)
    bytes_of, need = _exactly_at_the_limit(eye, [0.1 * k for k in range(10)], 1.0, rays=1024,
                                           stiles_crawford=True)
    assert bytes_of(**need) == bytes_of(**{**need, "stiles_crawford": False}) + 4 * 1024
    assert bytes_of(**need) < bytes_of(**{**need, "dtype": torch.float64})


def test_memory_estimate_at_exactly_the_limit_counts_colour_channels():
    """RGB over 16 wavelengths of 16 rays each (47 x 47 px): the histograms and the
    three-channel output are the peak (16 channels would be more): the exact estimate
    fits, a byte less does not."""
    bytes_of, need = _exactly_at_the_limit(COMA, [0.0], 1.0, rays=16 * 16, channels="rgb")
    assert (need["channels"], need["wavelengths"]) == (3, 16)
    assert bytes_of(**need) < bytes_of(**{**need, "channels": 16})


def test_a_closed_form_stack_needs_no_memory_for_rays():
    """A pure defocus is a disk, drawn without rays: a 1 x 1 px stack needs its
    histograms and output alone, 248 bytes (one ray's trace would hold 768)."""
    eye = Wavefront.from_zernike({(2, 0): 0.5}, pupil_mm=4.0)
    bytes_of, need = _exactly_at_the_limit(eye, [0.0], 1.0, size=1)
    assert need["rays"] == 0 and bytes_of(**need) == 248 and bytes_of(**{**need, "rays": 1}) == 768
