"""psf_summary (the CLI's summary.json) and encircled_radius: every key a user reads,
each value against its closed form or the stack's own moments."""
import math

import pytest
import torch

from vrtorch import PSFStack, Wavefront, psf_stack
from vrtorch.psf.stack import strehl_ratio
from vrtorch.psf.summary import diffraction_limited, encircled_radius, psf_summary, strehl_marechal

# Tilt in x and y, defocus, astigmatism, coma, spherical: every RMS and refraction
# number below differs from the others.
COEFFS = {(1, 1): 0.2, (1, -1): 0.1, (2, 0): 0.3, (2, 2): 0.1, (3, 1): 0.05, (4, 0): 0.02}
DEPTH_KEYS = {"proximity_d", "distance_m", "rms_radius_arcmin", "ee50_radius_arcmin",
              "centroid_arcmin", "strehl_marechal"}
REFRACTION_KEYS = {"sphere_d", "cylinder_d", "axis_deg", "M", "J0", "J45", "method"}


@pytest.fixture(scope="module")
def eye():
    return Wavefront.from_zernike(COEFFS, pupil_mm=4.0)


def test_summary_of_a_ray_stack_gives_the_eyes_closed_form_numbers(eye):
    st = psf_stack(eye, [0.0, 2.0], 1.0, accommodation=0.5, rays=10_000)
    s = psf_summary(st, eye)
    assert set(s) == {"pupil_mm", "reference_wavelength_nm", "wavelengths_nm", "rms_um", "refraction",
                      "refraction_higher_order", "pixel_arcmin", "accommodation_d", "channels",
                      "psf_size_px", "method", "depths"}
    assert (s["pupil_mm"], s["reference_wavelength_nm"], s["wavelengths_nm"]) == (4.0, 555.0, [555.0])
    assert (s["pixel_arcmin"], s["accommodation_d"], s["channels"], s["method"]) == (1.0, 0.5, ["Y"], "rays")
    assert s["psf_size_px"] == st.size
    # RMS of OSA-normalised terms: the root sum of squares of the coefficients kept.
    rms = s["rms_um"]
    assert set(rms) == {"total", "without_tilt", "higher_order", "by_order"}
    assert rms["total"] == pytest.approx(math.sqrt(0.04 + 0.01 + 0.09 + 0.01 + 0.0025 + 0.0004))
    assert rms["without_tilt"] == pytest.approx(math.sqrt(0.09 + 0.01 + 0.0025 + 0.0004))
    assert rms["higher_order"] == pytest.approx(math.sqrt(0.0025 + 0.0004))
    assert rms["by_order"] == pytest.approx({"0": 0.0, "1": math.sqrt(0.05), "2": math.sqrt(0.1),
                                             "3": 0.05, "4": 0.02})
    # M = -4 sqrt3 c20 / r^2, J0 = -2 sqrt6 c22 / r^2 (r = 2 mm); the higher-order
    # refraction adds 12 sqrt5 c40 / r^2 to M.
    M, J0 = -4 * math.sqrt(3) * 0.3 / 4, -2 * math.sqrt(6) * 0.1 / 4
    for key, m, method in (("refraction", M, "paraxial"),
                           ("refraction_higher_order", M + 12 * math.sqrt(5) * 0.02 / 4, "higher_order")):
        r = s[key]
        assert set(r) == REFRACTION_KEYS
        assert r["method"] == method
        assert (r["M"], r["J0"], r["J45"]) == pytest.approx((m, J0, 0.0))
        assert (r["sphere_d"], r["cylinder_d"], r["axis_deg"]) == pytest.approx((m - J0, 2 * J0, 90.0))
    m = st.moments()
    ee50 = encircled_radius(st, 0.5)
    marechal = strehl_marechal(st, eye)
    assert [d["proximity_d"] for d in s["depths"]] == [0.0, 2.0]
    assert [d["distance_m"] for d in s["depths"]] == [None, 0.5]
    for d, entry in enumerate(s["depths"]):
        assert set(entry) == DEPTH_KEYS  # no "strehl": rays have no diffraction-limited reference
        assert entry["rms_radius_arcmin"] == m["rms_radius"][d].tolist()
        assert entry["ee50_radius_arcmin"] == ee50[d].tolist()
        assert entry["centroid_arcmin"] == [[m["x"][d, 0].item(), m["y"][d, 0].item()]]
        assert entry["strehl_marechal"] == marechal[d].tolist()
        x, y = entry["centroid_arcmin"][0]
        assert x > 0 and y > 0 and x != pytest.approx(y, rel=0.2)  # tilts of 0.2 and 0.1 µm


def test_summary_of_a_wave_stack_adds_the_strehl_ratio(eye):
    st = psf_stack(eye, [1.0], 1.0, accommodation=1.0, method="wave")
    s = psf_summary(st, eye)
    assert s["method"] == "wave"
    (entry,) = s["depths"]
    assert set(entry) == DEPTH_KEYS | {"strehl"}
    assert entry["distance_m"] == 1.0
    assert entry["strehl"] == strehl_ratio(st, diffraction_limited(st))[0].tolist()


def _stack(psf_5x5, pixel_arcmin=0.1):  # 0.1: not a float32 number
    return PSFStack(torch.tensor(psf_5x5, dtype=torch.float64)[None, None], torch.zeros(1), pixel_arcmin)


# Dyadic weights (sums exact): 1/2 at the centre, 1/16 on each of the four nearest
# pixels (1 px away) and on each of the four diagonal ones (sqrt 2 px).
CROSS = [[0, 0, 0, 0, 0],
         [0, 1 / 16, 1 / 16, 1 / 16, 0],
         [0, 1 / 16, 1 / 2, 1 / 16, 0],
         [0, 1 / 16, 1 / 16, 1 / 16, 0],
         [0, 0, 0, 0, 0]]


@pytest.mark.parametrize("energy,radius_px", [
    (0.5, 0.0),  # the centre alone holds exactly half
    (0.51, 1.0), (0.75, 1.0),  # 1/2 + 4/16
    (0.76, math.sqrt(2)), (1.0, math.sqrt(2)),  # everything
    (1.5, 2 * math.sqrt(2)),  # more than there is: the farthest pixel
])
def test_encircled_radius_of_a_hand_made_psf(energy, radius_px):
    r = encircled_radius(_stack(CROSS), energy)
    assert r.shape == (1, 1)
    assert float(r) == pytest.approx(0.1 * radius_px, rel=1e-15, abs=1e-15)


def test_encircled_radius_is_about_the_centroid_in_x_and_y():
    """The pattern moved one pixel right (+x) and one up (+y, row index down): the
    same radii about its centroid; a point source one pixel off centre has radius 0."""
    moved = torch.zeros(7, 7, dtype=torch.float64)
    moved[0:5, 2:7] = torch.tensor(CROSS, dtype=torch.float64)  # its centre at row 3 - 1, column 3 + 1
    st = PSFStack(moved[None, None], torch.zeros(1), 0.5)
    assert float(st.moments()["x"][0, 0]) == pytest.approx(0.5)
    assert float(st.moments()["y"][0, 0]) == pytest.approx(0.5)
    assert float(encircled_radius(st, 0.75)) == pytest.approx(0.5, abs=1e-12)
    assert float(encircled_radius(st, 0.76)) == pytest.approx(0.5 * math.sqrt(2), abs=1e-12)
    # More than there is: the farthest pixel from the centroid, the corner (-3, -3) px
    # from the centre, (-4, -4) from the centroid.
    assert float(encircled_radius(st, 1.5)) == pytest.approx(0.5 * 4 * math.sqrt(2), abs=1e-12)
    point = torch.zeros(5, 5, dtype=torch.float64)
    point[1, 3] = 1.0
    assert float(encircled_radius(_stack(point.tolist()), 0.9)) == pytest.approx(0.0, abs=1e-12)


def test_encircled_radius_per_channel():
    """(D, C): an RGB slice whose channels hold the same pattern at different spreads."""
    point = [[0.0] * 5 for _ in range(5)]
    point[2][2] = 1.0
    psf = torch.tensor([CROSS, point, CROSS], dtype=torch.float64)[None]
    st = PSFStack(psf, torch.zeros(1), 0.1, channels=("R", "G", "B"))
    r = encircled_radius(st, 0.75)
    assert r.shape == (1, 3)
    assert r[0].tolist() == pytest.approx([0.1, 0.0, 0.1], abs=1e-15)


def test_summary_needs_the_metadata_psf_stack_records(eye):
    from vrtorch.errors import ArgumentError

    bare = PSFStack(torch.ones(1, 1, 1, 1, dtype=torch.float64), torch.zeros(1), 1.0, meta={"method": "rays"})
    with pytest.raises(ArgumentError) as info:
        strehl_marechal(bare, eye)
    assert str(info.value) == ("stack.meta: expected the metadata psf_stack records, missing ['channels', "
                               "'wavelengths_nm', 'reference_nm', 'pupil_mm', 'stiles_crawford', "
                               "'chromatic_aberration', 'display']")


def test_encircled_radius_holds_half_by_default():
    assert float(encircled_radius(_stack(CROSS))) == 0.0  # the centre holds exactly half
