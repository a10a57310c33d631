"""Render inputs: proximity 1/z with the sky at 0, the power-of-two work scale
outside the safe range (exact, and finite), and the ranges of the settings."""
import math

import pytest
import torch

from vrtorch import ArgumentError, ShapeError
from vrtorch.rendering.inputs import (check_inputs, check_settings, pixel_arcmin_for, proximity_map,
                                      unscale, work_scale)


def test_proximity_is_one_over_the_distance_and_the_sky_is_zero():
    depth = torch.tensor([[[[math.inf, 2.0, 0.5, 4.0]]]], dtype=torch.float64)
    assert proximity_map(depth).tolist() == [[[[0.0, 0.5, 2.0, 0.25]]]]


@pytest.mark.parametrize("dtype,tiny", [(torch.float32, 1e-39), (torch.float64, 1e-309)])
def test_a_depth_whose_proximity_overflows_is_counted_and_located(dtype, tiny):
    depth = torch.ones(2, 1, 3, 4, dtype=dtype)
    depth[1, 0, 2, 1] = tiny
    depth[1, 0, 2, 3] = 0.0
    with pytest.raises(ArgumentError, match=r"got 2 pixels .* first at image 1, row 2, column 1"):
        proximity_map(depth)
    depth = torch.ones(1, 1, 2, 2, dtype=dtype)
    depth[0, 0, 1, 0] = -math.inf
    with pytest.raises(ArgumentError, match="got 1 pixels"):
        proximity_map(depth)


@pytest.mark.parametrize("dtype,smallest", [(torch.float32, "2.94e-39"), (torch.float64, "5.56e-309")])
def test_a_negative_zero_depth_is_refused_and_the_message_names_the_smallest_depth(dtype, smallest):
    # -0.0 is not > 0 (its 1/z is -inf), even among finite proximities elsewhere.
    depth = torch.ones(1, 1, 2, 3, dtype=dtype)
    depth[0, 0, 1, 2] = -0.0
    with pytest.raises(ArgumentError, match=rf"^depth_m: expected depths > 0 m \(inf for sky\), got 1 pixels "
                                            rf"that are zero, negative, NaN or below {smallest} m "
                                            rf"\(where 1/z overflows {str(dtype)[6:]}; first at image 0, row 1, "
                                            rf"column 2: -0\)$"):
        proximity_map(depth)


@pytest.mark.parametrize("dtype,high", [(torch.float32, 60), (torch.float64, 900)])
def test_work_scale_is_a_power_of_two_outside_the_safe_range_only(dtype, high):
    def scale(peak):
        return work_scale(torch.tensor([[0.5, -peak]], dtype=dtype))

    assert scale(2.0 ** high) == 1.0 and scale(0.0) == 1.0
    assert work_scale(torch.full((1, 1), 2.0 ** -high, dtype=dtype)) == 1.0
    # 1.5 x 2^(high + 10) = 0.75 x 2^(high + 11): the work image then peaks at 1.5, in [1, 2).
    assert scale(1.5 * 2.0 ** (high + 10)) == 2.0 ** (high + 10)
    assert scale(2.0 ** (high + 1)) == 2.0 ** (high + 1)
    assert work_scale(torch.tensor([[0.5, 2.0 ** -(high + 2)]], dtype=dtype)) == 1.0  # the peak is 0.5
    assert work_scale(torch.full((1, 1), 2.0 ** -(high + 2), dtype=dtype)) == 2.0 ** -(high + 2)
    assert work_scale(torch.zeros(0, 3, dtype=dtype)) == 1.0
    x = torch.tensor([3.0], dtype=dtype)
    assert unscale(x, 1.0) is x and unscale(x, 0.25).tolist() == [0.75]


def test_settings_ranges():
    check_settings("draft", "hard", 30.0)
    check_settings("reference", "soft", 0.0)
    for bad, word in ((("ultra", "soft", 0.0), "quality"), (("draft", "nearest", 0.0), "assignment"),
                      (("draft", "soft", 30.5), "accommodation"), (("draft", "soft", -0.1), "accommodation")):
        with pytest.raises(ArgumentError, match=f"^{word}: "):
            check_settings(*bad)
    with pytest.raises(ArgumentError, match=r"^accommodation: expected a value in \[0, 30\] D, got 30\.5$"):
        check_settings("draft", "soft", 30.5)


def test_the_field_of_view_is_refused_outside_0_to_179_degrees():
    assert pixel_arcmin_for(179.0, 100) > 0
    for bad in (0.0, 179.5):
        with pytest.raises(ArgumentError, match=rf"^fov_deg: expected a value in \(0, 179\] degrees, got {bad}$"):
            pixel_arcmin_for(bad, 100)


def test_inputs_are_checked_for_shape_dtype_device_and_finite_values():
    image, depth = torch.zeros(2, 3, 4, 5), torch.ones(2, 1, 4, 5)
    check_inputs(image, depth)
    check_inputs(image.double(), depth)  # each float32 or float64
    with pytest.raises(ArgumentError, match="^image: expected a torch tensor, got list"):
        check_inputs([0.0], depth)
    with pytest.raises(ArgumentError, match="^depth_m: expected a torch tensor, got ndarray"):
        check_inputs(image, depth.numpy())
    with pytest.raises(ShapeError, match="depth_m"):
        check_inputs(image, torch.ones(2, 2, 4, 5))
    for shape in ((2, 3, 0, 5), (2, 0, 4, 5), (2, 3, 4, 0)):  # no rows, no channels, no columns
        with pytest.raises(ShapeError, match="C, H, W >= 1"):
            check_inputs(torch.zeros(shape), torch.ones(2, 1, *shape[2:]))
    with pytest.raises(ArgumentError, match="^depth_m: expected float32 or float64"):
        check_inputs(image, depth.half())
    with pytest.raises(ArgumentError, match=r"^image: expected float32 or float64 .*, got torch\.uint8$"):
        check_inputs(image.to(torch.uint8), depth)
    bad = image.clone()
    bad[1, 2, 3, 4] = math.nan
    bad[1, 2, 3, 3] = math.inf
    with pytest.raises(ArgumentError, match=r"got 2 NaN or infinite \(first at image 1, channel 2, row 3, "
                                            r"column 3: inf\)"):
        check_inputs(bad, depth)
    check_inputs(torch.zeros(0, 3, 4, 5), torch.ones(0, 1, 4, 5))  # an empty batch is fine
