"""PSFStack's own arithmetic on hand-made slices: shapes it accepts, centroid and RMS
radius, energy radii, crop, trim, window, kernel, index, shift, to, save/load and
strehl_ratio, each against numbers worked out by hand."""
import json
import math

import numpy as np
import pytest
import torch

from vrtorch import PSFStack
from vrtorch.errors import ArgumentError, ShapeError
from vrtorch.psf.stack import strehl_ratio


def stack(*slices, pixel_arcmin=1.0, proximities=None, **kwargs):
    """A stack of (h, w) or (C, h, w) slices given as nested lists."""
    psf = torch.stack([torch.tensor(s, dtype=torch.float64).reshape(-1, *torch.tensor(s).shape[-2:])
                       for s in slices])
    prox = proximities if proximities is not None else [float(d) for d in range(len(slices))]
    channels = ("Y",) if psf.shape[1] == 1 else ("R", "G", "B")
    return PSFStack(psf, prox, pixel_arcmin, channels=channels, **kwargs)


def point(size, row, col, value=1.0):
    p = [[0.0] * size for _ in range(size)]
    p[row][col] = value
    return p


@pytest.mark.parametrize("shape,message", [
    ((1, 1, 4, 5), "psf: expected shape (D, C, h, w) with D, C >= 1 and odd h and w, got (1, 1, 4, 5)"),
    ((1, 1, 5, 4), "psf: expected shape (D, C, h, w) with D, C >= 1 and odd h and w, got (1, 1, 5, 4)"),
    ((0, 1, 3, 3), "psf: expected shape (D, C, h, w) with D, C >= 1 and odd h and w, got (0, 1, 3, 3)"),
    ((1, 0, 3, 3), "psf: expected shape (D, C, h, w) with D, C >= 1 and odd h and w, got (1, 0, 3, 3)"),
    ((3, 3), "psf: expected shape (D, C, h, w), got (3, 3)"),
])
def test_stack_refuses_a_bad_psf_shape(shape, message):
    with pytest.raises(ShapeError) as info:
        PSFStack(torch.zeros(shape), torch.zeros(shape[0] if len(shape) == 4 else 1), 1.0)
    assert str(info.value) == message


def test_stack_refuses_proximities_of_another_length_and_keeps_them_as_a_tensor():
    with pytest.raises(ShapeError) as info:
        PSFStack(torch.zeros(2, 1, 3, 3), [0.0, 1.0, 2.0], 1.0)
    assert str(info.value) == "proximities: expected shape (2), got (3,)"
    st = PSFStack(torch.zeros(2, 1, 3, 3, dtype=torch.float64), [0.1, 1.0], 1.0)
    assert isinstance(st.proximities, torch.Tensor) and st.proximities.dtype == torch.float64
    assert st.proximities.tolist() == [0.1, 1.0]  # not rounded through float32


def test_moments_of_two_points_about_their_centroid():
    """1/4 at (x, y) = (+1, +1) px and 3/4 at (-1, 0) px, pitch 0.1 arcmin: centroid
    (-0.05, 0.025) arcmin, RMS radius sqrt(3/16 x 4 + ... ) worked out below."""
    p = [[0.0] * 5 for _ in range(5)]
    p[1][3] = 0.25  # row 1 is y = +1, column 3 is x = +1
    p[2][1] = 0.75
    m = stack(p, pixel_arcmin=0.1).moments()
    cx, cy = 0.25 * 0.1 - 0.75 * 0.1, 0.25 * 0.1
    r2 = 0.25 * ((0.1 - cx) ** 2 + (0.1 - cy) ** 2) + 0.75 * ((-0.1 - cx) ** 2 + cy ** 2)
    assert float(m["x"]) == pytest.approx(cx, rel=1e-12)
    assert float(m["y"]) == pytest.approx(cy, rel=1e-12)
    assert float(m["rms_radius"]) == pytest.approx(math.sqrt(r2), rel=1e-12)


def test_radii_px_counts_chebyshev_rings():
    # 1/2 at the centre, 1/2 on the ring one pixel out (Chebyshev: the corners too).
    half = [[0, 0, 0, 0, 0], [0, 0.125, 0, 0.125, 0], [0, 0.125, 0.5, 0, 0], [0, 0, 0, 0.125, 0],
            [0, 0, 0, 0, 0]]
    st = stack(half)
    assert st.radii_px(0.5).tolist() == [[0]]  # the centre holds exactly half
    assert st.radii_px(0.51).tolist() == [[1]]
    assert st.radii_px(1.0).tolist() == [[1]]
    assert stack([[2 * v for v in row] for row in half]).radii_px(0.51).tolist() == [[1]]  # relative energy
    # Just under half at the centre: 0.5 needs the next ring.
    under = [[0, 0, 0], [0, 0.5 - 5e-10, 0.5 + 5e-10], [0, 0, 0]]
    assert stack(under).radii_px(0.5).tolist() == [[1]]
    # Ten rings of 0.1: the cumulative sum ends at 1 - 1e-16; energy 1 is still 9 rings.
    tenth = [[0.0] * 19 for _ in range(19)]
    for k in range(10):
        tenth[9][9 + k] = 0.1
    assert stack(tenth).radii_px(1.0).tolist() == [[9]]


@pytest.mark.parametrize("energy", [0.0, -0.1, 1.5])
def test_radii_px_refuses_an_energy_outside_0_1(energy):
    with pytest.raises(ArgumentError, match=r"energy: expected a fraction in \(0, 1\]"):
        stack(point(3, 1, 1)).radii_px(energy)


def _spread():
    """7 x 7: 0.5 at the centre, 0.25 one pixel right, 0.25 three pixels up."""
    p = [[0.0] * 7 for _ in range(7)]
    p[3][3], p[3][4], p[0][3] = 0.5, 0.25, 0.25
    return p


def test_crop_to_a_size_renormalises_and_records_the_windows():
    st = stack(_spread(), point(7, 3, 3), meta={"windows": [7, 3]})
    c = st.crop(size=3)
    assert c.size == 3
    assert c.psf[0, 0].tolist() == [[0, 0, 0], [0, 0.5 / 0.75, 0.25 / 0.75], [0, 0, 0]]
    assert c.meta["windows"] == [3, 3] and c.meta["cropped_energy"] == 0.999
    assert st.crop(size=5).meta["windows"] == [5, 3]
    assert stack(_spread()).crop(size=1).psf.tolist() == [[[[1.0]]]]
    assert stack(_spread()).crop(size=9).size == 7  # never larger than the stack
    assert stack(_spread()).crop(size=5).meta["windows"] == [5]  # no windows recorded: the stack's size


def test_crop_to_an_energy_takes_the_smallest_holding_it():
    st = stack(_spread())
    assert st.radii_px().tolist() == [[3]]  # 0.999 by default: the pixel three up is needed
    assert st.trim().meta["windows"] == [7] and st.trim().meta["trimmed_energy"] == 0.999
    assert st.crop(0.75).size == 3  # radius 1 holds 0.75
    assert st.crop(0.8).size == 7  # radius 3
    assert st.crop(0.8).meta["cropped_energy"] == 0.8


@pytest.mark.parametrize("size", [4, 0, -1, -3])
def test_crop_refuses_an_even_or_non_positive_size(size):
    with pytest.raises(ArgumentError) as info:
        stack(_spread()).crop(size=size)
    assert str(info.value) == f"crop size: expected an odd number >= 1, got {size}"
    assert stack(_spread()).crop(size=3).size == 3


def test_trim_gives_each_slice_its_own_window_and_each_channel_unit_sum():
    a = [_spread(), point(7, 3, 3), _spread()]  # R and B spread, G a point
    b = [point(7, 3, 3)] * 3
    t = stack(a, b).trim(0.75)
    assert t.meta["windows"] == [3, 1] and t.meta["trimmed_energy"] == 0.75
    assert t.size == 3
    assert t.psf.sum(dim=(-2, -1)).tolist() == [[1.0, 1.0, 1.0]] * 2
    assert t.psf[0, 0].tolist() == [[0, 0, 0], [0, 0.5 / 0.75, 0.25 / 0.75], [0, 0, 0]]


def test_window_and_kernel():
    st = stack(_spread(), point(7, 3, 4), meta={"windows": [7, 3]})
    assert st.window(1).shape == (1, 3, 3) and float(st.window(1)[0, 1, 2]) == 1.0
    assert stack(_spread()).window(0).shape == (1, 7, 7)  # no windows recorded
    # The kernel keeps the centre: one pixel right of it needs a 3 x 3 kernel.
    k = st.kernel(1)
    assert k.shape == (1, 3, 3) and float(k[0, 1, 2]) == 1.0
    assert st.kernel(0).shape == (1, 7, 7)
    assert stack(point(7, 3, 3)).kernel(0).shape == (1, 1, 1)


def test_index_finds_the_slice_at_a_proximity():
    st = stack(*[point(3, 1, 1)] * 3, proximities=[0.0, 1.0, 2.0])
    assert [st.index(p) for p in (0.0, 1.0, 2.0)] == [0, 1, 2]
    assert st.index(1.0, tol=0.0) == 1
    with pytest.raises(ArgumentError) as info:
        st.index(0.5)
    assert str(info.value) == "proximity 0.5 D: not in this stack (expected one of [0.0, 1.0, 2.0])"


def test_shift_moves_proximities_by_the_change_of_accommodation():
    st = stack(point(3, 1, 1), proximities=[2.0], accommodation=1.0)
    moved = st.shift(1.5)
    assert moved.proximities.tolist() == [2.5] and moved.accommodation == 1.5


def test_to_converts_psf_and_proximities():
    st = stack(point(3, 1, 1), proximities=[0.1]).to(dtype=torch.float32)
    assert st.psf.dtype == st.proximities.dtype == torch.float32


def test_select_without_per_slice_metadata():
    st = stack(point(3, 1, 1), point(3, 0, 0), meta={"method": "rays"})
    assert st.select([1]).psf[0, 0, 0, 0] == 1.0 and st.select([1]).meta == {"method": "rays"}


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_save_writes_a_readable_header(tmp_path, dtype):
    st = stack(point(3, 1, 1), proximities=[0.5], accommodation=1.5, meta={"method": "rays"}).to(dtype=dtype)
    path = st.save(tmp_path / "s.npz")
    with np.load(path) as z:
        header = json.loads(str(z["header"]))
    assert header == {"format": "vrtorch.PSFStack/1", "pixel_arcmin": 1.0, "accommodation": 1.5,
                      "channels": ["Y"], "dtype": str(dtype).removeprefix("torch."), "meta": {"method": "rays"}}
    back = PSFStack.load(path)
    assert back.accommodation == 1.5 and back.psf.dtype == dtype and back.proximities.tolist() == [0.5]


def test_strehl_ratio_undoes_the_window_normalisation():
    """Peak 0.5 of a slice that held 0.9 of its energy, against a reference peak of
    0.8 that held all of it: 0.5 x 0.9 / 0.8."""
    p = [[0, 0.25, 0], [0, 0.5, 0], [0, 0.25, 0]]
    ref = [[0, 0.1, 0], [0, 0.8, 0], [0, 0.1, 0]]
    s = strehl_ratio(stack(p, meta={"window_energy": [0.9]}), stack(ref, meta={"window_energy": [0.95]}))
    assert s.shape == (1, 1) and s.dtype == torch.float64
    assert float(s) == pytest.approx(0.5 * 0.9 / (0.8 * 0.95), rel=1e-14)


def test_strehl_ratio_refuses_another_pitch_or_size():
    st = stack(point(3, 1, 1), meta={"window_energy": [1.0]})
    for ref in (stack(point(3, 1, 1), pixel_arcmin=0.5, meta={"window_energy": [1.0]}),
                stack(point(5, 2, 2), meta={"window_energy": [1.0]})):
        with pytest.raises(ShapeError, match="reference.psf: expected shape same grid as the stack"):
            strehl_ratio(st, ref)
