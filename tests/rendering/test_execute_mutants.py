"""execute() on planes (images wholly on one layer, hard assignment), pinned
where the mutation run of vrtorch/rendering/execute.py found it unpinned: a
plane's coverage is its kernel's sums clamped to [0, 1] (a kernel of gain
1.5 brightens 1.5 times, a delta of 1.5 is a copy, one of negative sum
covers 0), its negative_lobe is its colour's (the coverage is not
convolved), its report box is the padded frame, planes on different layers
each take their own kernel, a plan's memory budget reaches the FFT chunking,
an overflowing kernel is not clamped at scale 1, and total_seconds counts
execute's own checks (a fake clock)."""
import importlib
from types import SimpleNamespace

import pytest
import torch
import torch.nn.functional as F

from vrtorch import Wavefront, execute, plan_render
from vrtorch.rendering.convolve import fft_shape

execute_module = importlib.import_module("vrtorch.rendering.execute")  # the package exports the function
convolve_module = importlib.import_module("vrtorch.rendering.convolve")

EYE = Wavefront.from_zernike({(2, 0): 0.3}, pupil_mm=4.0)
FOV = 10.0


def planes(distances_m, H=6, W=9, dtype=torch.float64, **options):
    """Image b a random plane at distances_m[b], its hard-assigned plan (one layer each)."""
    g = torch.Generator().manual_seed(1)
    img = (0.5 + torch.rand(len(distances_m), 3, H, W, generator=g, dtype=torch.float64)).to(dtype)
    depth = torch.tensor(distances_m, dtype=dtype)[:, None, None, None].expand(-1, 1, H, W).contiguous()
    plan = plan_render(img, depth, EYE, fov_deg=FOV, quality="draft", assignment="hard", **options)
    assert plan.occlusion == (False,) * len(distances_m)
    assert all(sum(b in layer.images for layer in plan.layers) == 1 for b in range(len(distances_m)))
    return img, depth, plan


def only_layer(plan):
    (layer,) = plan.layers
    return layer.index


def test_a_planes_coverage_is_its_kernels_sum_clamped_to_0_1():
    img, depth, plan = planes([0.5])
    flat = torch.full_like(img, 0.01)
    # Centre 0.9, ring 0.075: gain 1.5, convolved directly; its coverage saturates at 1.
    gain = torch.full((3, 3, 3), 0.075, dtype=torch.float64)
    gain[:, 1, 1] = 0.9
    result = execute(plan, flat, depth, {only_layer(plan): gain})
    torch.testing.assert_close(result.image, 1.5 * flat, rtol=1e-12, atol=0)
    assert result.report.min_coverage == 1.0 and result.report.notes == []
    # A delta of 1.5 is a copy (the light as it is), covered once.
    gain = torch.zeros(3, 3, 3, dtype=torch.float64)
    gain[:, 1, 1] = 1.5
    assert torch.equal(execute(plan, img, depth, {only_layer(plan): gain}).image, img)
    # Centre 0.2, ring -0.1: sum -0.6, every partial sum negative. On a flat 0.01
    # the colour's most negative value is 0.01 * -0.6; the coverage (not convolved) is 0.
    ring = torch.full((3, 3, 3), -0.1, dtype=torch.float64)
    ring[:, 1, 1] = 0.2
    report = execute(plan, flat, depth, {only_layer(plan): ring}).report
    assert report.min_coverage == 0.0 and "coverage fell to 0.000" in report.notes[0]
    assert report.negative_lobe == pytest.approx(0.01 * -0.6, rel=1e-12)


def test_a_plane_is_one_convolution_of_the_padded_frame_divided_by_the_kernel_sum():
    img, depth, plan = planes([0.5], H=6, W=9)
    g = torch.Generator().manual_seed(2)
    kernel = torch.rand(3, 5, 5, generator=g, dtype=torch.float64)  # FFT (float64 beyond 3 x 3)
    sums = torch.tensor([0.6, 0.7, 0.8], dtype=torch.float64)[:, None, None]
    kernel = kernel / kernel.sum((-2, -1), keepdim=True) * sums  # each channel's coverage
    result = execute(plan, img, depth, {only_layer(plan): kernel})
    padded = F.pad(img, (2,) * 4, mode="reflect")
    expected = F.conv2d(padded, kernel.flip(-1, -2)[:, None], groups=3) / sums
    torch.testing.assert_close(result.image, expected, rtol=1e-12, atol=0)
    (lr,) = result.report.layers
    assert lr.path == "fft" and lr.boxes == [(0, 10, 0, 13)] and lr.fft_shapes == [fft_shape(10, 13, 2)]


def shift_kernel(dy, dx):
    """5 x 5, all its light moved by (dy, dx) px: not a delta, so an FFT."""
    k = torch.zeros(1, 5, 5, dtype=torch.float64)
    k[0, 2 + dy, 2 + dx] = 1.0
    return k


def test_planes_on_two_layers_take_their_own_kernels_in_the_chunks_the_plans_budget_allows(monkeypatch):
    img, depth, plan = planes([0.5, 3.0], layer_spacing=0.5)
    (near,), (far,) = ([layer.index for layer in plan.layers if b in layer.images] for b in (0, 1))
    kernels = {near: shift_kernel(0, 1), far: shift_kernel(1, 0)}
    out = execute(plan, img, depth, kernels).image
    # A delta moved by (dy, dx) moves the image by (dy, dx) (a convolution).
    torch.testing.assert_close(out[0, :, :, 1:], img[0, :, :, :-1], rtol=1e-12, atol=1e-15)
    torch.testing.assert_close(out[1, :, 1:, :], img[1, :, :-1, :], rtol=1e-12, atol=1e-15)
    calls = []
    real = convolve_module._fft_chunk

    def counted(chunk, *args):  # the FFT jobs of each chunk
        calls.append(len(chunk))
        return real(chunk, *args)

    monkeypatch.setattr(convolve_module, "_fft_chunk", counted)
    _, _, tight = planes([0.5, 3.0], layer_spacing=0.5, memory_bytes=1)  # one job per chunk
    assert torch.equal(execute(tight, img, depth, kernels).image, out) and calls == [1, 1]
    calls.clear()
    assert torch.equal(execute(plan, img, depth, kernels).image, out) and calls == [2]


def test_an_overflowing_kernel_is_not_clamped_at_scale_1():
    img, depth, plan = planes([0.5], dtype=torch.float32)
    kernel = torch.zeros(1, 3, 3)
    kernel[0, 1, 1], kernel[0, 0, 0] = 0.5, 3e38  # a direct convolution past float32's largest value
    out = execute(plan, img, depth, {only_layer(plan): kernel}).image
    assert bool(torch.isinf(out).any())


def test_total_seconds_counts_executes_own_checks(monkeypatch):
    clock = SimpleNamespace(now=0.0)

    def perf_counter():
        clock.now += 1.0
        return clock.now

    def slow_checks(*args):
        clock.now += 100.0  # the checks take 100 s of the fake clock
        return check_inputs(*args)

    check_inputs = execute_module.check_inputs
    monkeypatch.setattr(execute_module, "time", SimpleNamespace(perf_counter=perf_counter))
    monkeypatch.setattr(execute_module, "check_inputs", slow_checks)
    img, depth, plan = planes([0.5])
    report = execute(plan, img, depth, {only_layer(plan): shift_kernel(0, 0)}).report
    assert report.total_seconds >= 100.0
