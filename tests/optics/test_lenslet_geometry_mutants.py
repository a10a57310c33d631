"""LensletGeometry's argument checks and normalised fields (issue 12: mutation testing).

Pins, for every argument of ``LensletGeometry``: the value at each end of its
documented range is accepted and one just past it is refused with the whole
one-line message (field, range, unit, value); given values come back
normalised (floats, int tuples, a float64 reference tensor); the pupil may
reach the array's side up to the stated 1e-9 tolerance; ``center_px`` and
the reference spots may sit on the image's border pixels but not past them.
Mostly single-lenslet geometries, so each test takes milliseconds.
"""
from __future__ import annotations

import re

import pytest
import torch

from vrtorch.errors import OpticsError
from vrtorch.optics.shack_hartmann import LensletGeometry


def msg(text: str) -> str:
    return "^" + re.escape(text) + "$"


def one(**kw) -> LensletGeometry:
    """One lenslet, 0.1 mm pitch, 10 µm pixels: a 10 x 10 image, axis at (4.5, 4.5)."""
    args = dict(pitch_mm=0.1, focal_mm=5.0, pixel_um=10.0, grid=(1, 1), pupil_mm=0.1)
    args.update(kw)
    return LensletGeometry(**args)


# ------------------------------------------------------------------ range ends

@pytest.mark.parametrize("kw", [
    {"pitch_mm": 10.0, "pupil_mm": 10.0},          # pitch top end (1000 px)
    {"pixel_um": 0.5},                              # pixel just above 0 (200 px)
    {"pitch_mm": 4.0, "pupil_mm": 4.0, "pixel_um": 1000.0},  # pixel top end, 4 px
    {"grid": (1, 1000), "pitch_mm": 0.04, "pupil_mm": 0.04},  # grid ends, 4 px
    {"wavelength_nm": 300.0},
    {"wavelength_nm": 300.5},
    {"wavelength_nm": 1100.0},
    {"image_shape": (1, 10), "center_px": (4.5, 0.0)},
    {"image_shape": (1, 100_000), "center_px": (4.5, 0.0)},
])
def test_range_ends_are_accepted(kw):
    g = one(**kw)
    for k, v in kw.items():
        assert getattr(g, k) == v


@pytest.mark.parametrize("kw, text", [
    ({"pitch_mm": 0}, "pitch_mm: expected a value in (0, 10] mm, got 0"),
    ({"pitch_mm": 10.5, "pupil_mm": 10.0},
     "pitch_mm: expected a value in (0, 10] mm, got 10.5"),
    ({"pixel_um": 0}, "pixel_um: expected a value in (0, 1000] µm, got 0"),
    ({"pixel_um": 1000.5}, "pixel_um: expected a value in (0, 1000] µm, got 1000.5"),
    ({"grid": (1, 1001)}, "grid (rows, cols): expected two integers in [1, 1000], got (1, 1001)"),
    ({"grid": (0, 1)}, "grid (rows, cols): expected two integers in [1, 1000], got (0, 1)"),
    ({"pupil_mm": 0}, "pupil_mm: expected a value in (0, 1000] mm, got 0"),
    ({"wavelength_nm": 299.5}, "wavelength_nm: expected a value in [300, 1100] nm, got 299.5"),
    ({"wavelength_nm": 1100.5},
     "wavelength_nm: expected a value in [300, 1100] nm, got 1100.5"),
    ({"image_shape": (0, 10)},
     "image_shape (H, W): expected two integers in [1, 100000], got (0, 10)"),
    ({"image_shape": (1, 100_001), "center_px": (4.5, 0.0)},
     "image_shape (H, W): expected two integers in [1, 100000], got (1, 100001)"),
])
def test_past_the_ends_is_refused_naming_field_range_and_unit(kw, text):
    with pytest.raises(OpticsError, match=msg(text)):
        one(**kw)


def test_pupil_may_exceed_the_array_side_by_the_stated_tolerance_only():
    side = 3 * 0.1
    g = one(grid=(3, 3), pupil_mm=side * (1 + 1e-9))
    assert g.pupil_mm == side * (1 + 1e-9)


# ------------------------------------------------------------------ normalised fields

def test_given_values_come_back_normalised():
    """Ints and lists in, floats, int tuples and a float64 tensor out."""
    g = LensletGeometry(1, 5, 10, [3.0, 3.0], 3, image_shape=[300.0, 300.0],
                        center_px=[150, 149], reference_px=[[50, 50]] * 9, wavelength_nm=840)
    for name, value in [("pitch_mm", 1.0), ("focal_mm", 5.0), ("pixel_um", 10.0),
                        ("pupil_mm", 3.0), ("wavelength_nm", 840.0)]:
        assert type(getattr(g, name)) is float and getattr(g, name) == value, name
    for name, value in [("grid", (3, 3)), ("image_shape", (300, 300))]:
        got = getattr(g, name)
        assert type(got) is tuple and got == value and all(type(v) is int for v in got), name
    assert type(g.center_px) is tuple and g.center_px == (150.0, 149.0)
    assert all(type(v) is float for v in g.center_px)
    assert isinstance(g.reference_px, torch.Tensor) and g.reference_px.dtype == torch.float64
    assert torch.equal(g.reference_px, torch.full((9, 2), 50.0, dtype=torch.float64))


def test_non_finite_reference_is_refused_naming_it():
    with pytest.raises(OpticsError, match=msg(
            "reference_px: expected finite values, got 1 non-finite (first at index (0, 1))")):
        one(reference_px=[[4.0, float("nan")]])


# ------------------------------------------------------------------ optical axis on the image

@pytest.mark.parametrize("c, r", [(0.0, 0.0), (9.0, 9.0), (0.0, 9.0), (9.0, 0.0)])
def test_center_on_the_border_pixels_is_accepted(c, r):
    g = one(center_px=(c, r))
    assert g.center_px == (c, r)
    assert g.reference().tolist() == [[c, r]]


@pytest.mark.parametrize("c, r", [(-0.5, 4.0), (9.5, 4.0), (4.0, -0.5), (4.0, 9.5)])
def test_center_past_the_border_is_refused(c, r):
    with pytest.raises(OpticsError, match=msg(
            f"center_px (col, row): expected a point inside the 10 x 10 image, got ({c:g}, {r:g})")):
        one(center_px=(c, r))


# ------------------------------------------------------------------ reference spots on the image

@pytest.mark.parametrize("c, r", [(0.0, 0.0), (9.0, 9.0), (0.0, 9.0), (9.0, 0.0), (0.5, 0.5)])
def test_reference_on_the_border_pixels_is_accepted(c, r):
    g = one(reference_px=[[c, r]])
    assert g.reference().tolist() == [[c, r]]


@pytest.mark.parametrize("c, r", [(-0.5, 4.0), (9.5, 4.0), (4.0, -0.5), (4.0, 9.5)])
def test_reference_past_the_border_is_refused(c, r):
    with pytest.raises(OpticsError, match=msg(
            f"reference spots: expected all inside the 10 x 10 image, got 1 outside (first: "
            f"lenslet 0 at col {c:.1f}, row {r:.1f}); check image_shape, center_px, pitch_mm "
            "and pixel_um")):
        one(reference_px=[[c, r]])


def test_first_outside_reference_spot_is_named():
    """Lenslets 1 and 2 of three outside: the message names lenslet 1."""
    ref = [[5.0, 5.0], [-1.0, 5.0], [5.0, 12.0]]
    with pytest.raises(OpticsError, match=msg(
            "reference spots: expected all inside the 30 x 10 image, got 2 outside (first: "
            "lenslet 1 at col -1.0, row 5.0); check image_shape, center_px, pitch_mm "
            "and pixel_um")):
        one(grid=(1, 3), image_shape=(10, 30), reference_px=ref)
