"""Batched convolution (vrtorch.rendering.convolve) against closed forms: a true
convolution (not a correlation) on every path, energy kept, FFT sizes that are
the smallest 7-smooth numbers, kernels shrunk with their sums and centres kept."""
import itertools
from types import SimpleNamespace

import pytest
import torch
from scipy.signal import convolve2d

from vrtorch.rendering import convolve
from vrtorch.rendering.convolve import (ConvJob, conv_path, convolve_jobs, fast_size, fft_shape,
                                        is_delta, lowres_factor, shrink_kernel)


def smooth_numbers(limit):
    """Every 2^a 3^b 5^c 7^d up to ``limit``, ascending."""
    out = set()
    for a, b, c, d in itertools.product(range(11), range(7), range(5), range(4)):
        v = 2 ** a * 3 ** b * 5 ** c * 7 ** d
        if v <= limit:
            out.add(v)
    return sorted(out)


def test_fast_size_is_the_smallest_7_smooth_multiple_of_4_at_least_n():
    fast = [m for m in smooth_numbers(1000) if m % 4 == 0]
    for n in range(0, 900):
        assert fast_size(n) == next(m for m in fast if m >= max(1, n)), n
    # 525 = 3 x 5^2 x 7 and 98 = 2 x 7^2 are 7-smooth, but odd or twice odd.
    assert fast_size(97) == 100 and fast_size(524) == 540 and fast_size(513) == 540
    assert fast_size(512) == 512 and fast_size(11) == 12 and fast_size(13) == 16 and fast_size(0) == 4


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_an_fft_job_is_bitwise_the_same_alone_and_batched_with_others(dtype):
    """What lets a render be bitwise the same alone and batched: MKL's batched
    FFTs vectorise across the batch (and products by position), so each channel
    is convolved alone. Checked for every size fast_size gives up to 1,100 as
    the last (real) dimension, and first dimensions up to 300: with one batched
    FFT per chunk, 42 of these 115 shapes differed (2 threads). A one-thread
    DataLoader worker gives the same bits: tests/data/test_dataset.py."""
    g = torch.Generator().manual_seed(0)
    sizes = sorted({fast_size(n) for n in range(1, 1101)})
    kernel = asymmetric_kernel(9).to(dtype)  # radius 4: a crop of n - 4 takes an FFT of n
    for h, w in [(12, n - 4) for n in sizes if n > 4] + [(n - 4, 12) for n in sizes if 4 < n <= 300]:
        data = torch.rand(5, h, w, generator=g, dtype=dtype)
        (alone,) = convolve_jobs([ConvJob(data[:1], kernel, 0)])
        together = convolve_jobs([ConvJob(data[1:3], kernel, 0), ConvJob(data[:1], kernel, 0),
                                  ConvJob(data[3:], kernel, 0)])
        assert together[1].path == "fft" and torch.equal(together[1].out, alone.out), (h, w)


def test_fft_shape_leaves_room_for_the_spread_of_the_kernel():
    assert fft_shape(40, 50, 7) == (fast_size(47), fast_size(57)) == (48, 60)
    # On a grid 4 times coarser: ceil(h / 4) + ceil(r / 4) + 1 (the shrunk kernel's radius).
    assert fft_shape(41, 50, 9, 4) == (fast_size(11 + 4), fast_size(13 + 4)) == (16, 20)
    assert fft_shape(41, 50, 9, 1) == (56, 60)


@pytest.mark.parametrize("radius,lowres,factor", [(10, None, 1), (95, 48, 1), (96, 48, 2),
                                                  (191, 48, 2), (192, 48, 4), (40, 16, 2),
                                                  (64, 16, 4), (63, 16, 2), (200, 16, 8)])
def test_lowres_factor_keeps_the_coarse_radius_at_least_lowres_radius(radius, lowres, factor):
    assert lowres_factor(radius, lowres) == factor


def test_conv_path_copies_deltas_goes_direct_up_to_7px_then_fft():
    assert conv_path(31, True, None) == "copy"
    assert conv_path(7, False, 48) == "direct"
    assert conv_path(9, False, 48) == "fft"
    # float64 has no fast direct kernels: only 3x3 goes direct there.
    assert conv_path(3, False, 48, torch.float64) == "direct"
    assert conv_path(5, False, 48, torch.float64) == "fft"
    assert conv_path(7, False, 48, torch.float32) == "direct"
    assert conv_path(2 * 96 + 1, False, 48) == "fft/2"
    assert conv_path(2 * 192 + 1, False, 48) == "fft/4"
    assert conv_path(2 * 192 + 1, False, None) == "fft"


def test_is_delta_allows_1e_7_of_the_energy_off_centre():
    k = torch.zeros(2, 5, 5, dtype=torch.float64)
    k[:, 2, 2] = 1.0
    assert is_delta(k)
    k[1, 2, 2] = 1 - 0.5e-7
    k[1, 0, 0] = 0.5e-7
    assert is_delta(k)
    k[1, 0, 0] = 0.0
    k[1, 2, 2] = 1 - 1e-7  # exactly at the tolerance
    assert is_delta(k)
    k[1, 2, 2] = 1 - 2e-7  # one channel short of the tolerance is enough
    assert not is_delta(k)
    off = torch.zeros(1, 5, 5, dtype=torch.float64)
    off[0, 2, 3] = 1.0
    assert not is_delta(off)


def test_shrunk_kernel_keeps_its_sum_and_its_centre():
    g = torch.Generator().manual_seed(0)
    kernel = torch.rand(2, 17, 17, generator=g, dtype=torch.float64)
    for f in (2, 4):
        small = shrink_kernel(kernel, f)
        r_low = -(-8 // f) + 1
        assert small.shape == (2, 2 * r_low + 1, 2 * r_low + 1)
        torch.testing.assert_close(small.sum((-2, -1)), kernel.sum((-2, -1)), rtol=1e-12, atol=0)
    # A delta at the centre stays there; one 4 px right and 2 px down of it, shrunk by 2,
    # lands 2 px right and 1 px down; one 1 px right splits half and half (by 3: 2/3, 1/3).
    for f, dy, dx, expect in ((2, 0, 0, {(0, 0): 1.0}), (2, 2, 4, {(1, 2): 1.0}),
                              (2, 0, 1, {(0, 0): 0.5, (0, 1): 0.5}),
                              (3, 0, 1, {(0, 0): 2 / 3, (0, 1): 1 / 3})):
        delta = torch.zeros(1, 9, 9, dtype=torch.float64)
        delta[0, 4 + dy, 4 + dx] = 1.0
        small = shrink_kernel(delta, f)[0]
        c = small.shape[-1] // 2
        want = torch.zeros_like(small)
        for (oy, ox), v in expect.items():
            want[c + oy, c + ox] = v
        torch.testing.assert_close(small, want, rtol=0, atol=1e-15)


def asymmetric_kernel(k, ch=1):
    g = torch.Generator().manual_seed(k)
    kernel = torch.rand(ch, k, k, generator=g, dtype=torch.float64)
    kernel[:, 0, :] *= 3  # heavier on top: a correlation would put it below
    return kernel / kernel.sum((-2, -1), keepdim=True)


@pytest.mark.parametrize("k,dtype,path", [(3, torch.float64, "direct"), (5, torch.float64, "fft"),
                                          (15, torch.float64, "fft"), (5, torch.float32, "direct"),
                                          (7, torch.float32, "direct"), (9, torch.float32, "fft")])
def test_every_path_is_the_true_convolution_over_the_window(k, dtype, path):
    g = torch.Generator().manual_seed(1)
    data = torch.rand(2, 20, 26, generator=g, dtype=torch.float64)
    kernel = asymmetric_kernel(k)
    (job,) = convolve_jobs([ConvJob(data.to(dtype), kernel.to(dtype), kernel_id="a")])
    assert job.path == path and job.out.dtype == dtype
    tol = 1e-12 if dtype == torch.float64 else 1e-6
    for c in range(2):
        want = convolve2d(data[c].numpy(), kernel[0].numpy(), mode="same")
        torch.testing.assert_close(job.out[c].double(), torch.from_numpy(want), rtol=0, atol=tol)


@pytest.mark.parametrize("k,dtype,path", [(1, torch.float64, "copy"), (3, torch.float64, "direct"),
                                          (9, torch.float64, "fft"), (7, torch.float32, "direct"),
                                          (9, torch.float32, "fft"), (71, torch.float64, "fft/2")])
def test_a_fanned_out_channel_is_the_same_as_its_copies_one_per_kernel_channel(k, dtype, path):
    # Colour in 2 channels and a weight that each of the 2 kernel channels blurs: the
    # weight is transformed once, and its 2 outputs are what 2 copies of it give.
    g = torch.Generator().manual_seed(4)
    data = torch.rand(3, 30, 34, generator=g, dtype=torch.float64).to(dtype)
    kernel = asymmetric_kernel(k, ch=2).to(dtype)
    if k == 1:
        kernel = torch.ones(2, 1, 1, dtype=dtype)
    fanned, copied = convolve_jobs([ConvJob(data, kernel, 0, fanout=2),
                                    ConvJob(data[[0, 1, 2, 2]], kernel, 0)], lowres_radius=16)
    assert fanned.path == copied.path == path and fanned.sources() == [0, 1, 2, 2]
    assert fanned.out.shape == (4, 30, 34) and torch.equal(fanned.out, copied.out)
    want = convolve2d(data[2].double().numpy(), kernel[1].double().numpy(), mode="same")
    if path != "fft/2":  # the coarse grid's low-pass is tested on its own below
        torch.testing.assert_close(fanned.out[3].double(), torch.from_numpy(want), rtol=0,
                                   atol=1e-12 if dtype == torch.float64 else 1e-6)


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-14), (torch.float32, 1e-6)])
def test_the_batched_path_a_gpu_takes_gives_the_per_channel_results(dtype, tol):
    # What a CUDA device runs (one rfft2 and one irfft2 for the chunk), here on the
    # CPU: a fanned-out weight and a colour channel, one kernel spectrum per output.
    g = torch.Generator().manual_seed(5)
    batch = torch.rand(2, 24, 28, generator=g, dtype=torch.float64).to(dtype)
    k = [convolve._kernel_spectrum(asymmetric_kernel(5, ch=2)[c:c + 1].to(dtype), 24, 28)[0] for c in range(2)]
    kernels = [[k[0]], [k[0], k[1]]]
    want = convolve._convolve_spectra(batch, kernels, 24, 28)
    got = convolve._convolve_batched(batch, kernels, 24, 28)
    assert got.shape == want.shape == (3, 24, 28)
    torch.testing.assert_close(got, want, rtol=0, atol=tol)


def test_a_point_keeps_its_energy_and_lands_where_the_kernel_puts_it():
    data = torch.zeros(1, 40, 40, dtype=torch.float64)
    data[0, 20, 18] = 2.0
    kernel = asymmetric_kernel(11)
    (job,) = convolve_jobs([ConvJob(data, kernel, kernel_id=0)])
    assert float(job.out.sum()) == pytest.approx(2.0, rel=1e-12)
    torch.testing.assert_close(job.out[0, 15:26, 13:24], 2 * kernel[0], rtol=0, atol=1e-12)


def test_delta_kernels_are_copies_and_shared_kernels_one_spectrum():
    g = torch.Generator().manual_seed(2)
    data = torch.rand(3, 12, 14, generator=g, dtype=torch.float64)
    delta = torch.zeros(1, 9, 9, dtype=torch.float64)
    delta[0, 4, 4] = 1.0
    kernel = asymmetric_kernel(9)
    jobs = convolve_jobs([ConvJob(data, delta, 0), ConvJob(data, kernel, 1),
                          ConvJob(data[:1], kernel, 1), ConvJob(data * 2, kernel, 1)])
    assert [j.path for j in jobs] == ["copy", "fft", "fft", "fft"]
    assert torch.equal(jobs[0].out, data) and jobs[0].out.data_ptr() != data.data_ptr()
    torch.testing.assert_close(jobs[2].out, jobs[1].out[:1], rtol=0, atol=1e-13)
    torch.testing.assert_close(jobs[3].out, 2 * jobs[1].out, rtol=0, atol=1e-13)


@pytest.mark.parametrize("channels_per_chunk,chunks", [(None, 1), (4, 1), (3, 2), (1, 2)])
def test_ffts_are_chunked_by_the_memory_budget_without_changing_pixels(monkeypatch, channels_per_chunk,
                                                                       chunks):
    g = torch.Generator().manual_seed(3)
    kernel = asymmetric_kernel(9)
    small = torch.rand(1, 10, 10, generator=g, dtype=torch.float64)
    big = torch.rand(3, 10, 10, generator=g, dtype=torch.float64)
    whole = convolve_jobs([ConvJob(small, kernel, 0), ConvJob(big, kernel, 0)])
    assert whole[1].seconds == pytest.approx(3 * whole[0].seconds, rel=1e-9)  # one chunk: by area
    calls = []
    chunk = convolve._fft_chunk
    monkeypatch.setattr(convolve, "_fft_chunk", lambda jobs, *a: calls.append(len(jobs)) or chunk(jobs, *a))
    # A 16 x 16 FFT: each channel's input, product and output spectra are 3 x 16 x 9 complex128.
    budget = {} if channels_per_chunk is None else dict(memory_bytes=channels_per_chunk * 3 * 16 * 9 * 16)
    split = convolve_jobs([ConvJob(small, kernel, 0), ConvJob(big, kernel, 0)], **budget)
    assert len(calls) == chunks and sum(calls) == 2
    for a, b in zip(whole, split):
        torch.testing.assert_close(a.out, b.out, rtol=0, atol=1e-14)
        assert b.path == "fft"


def test_coarse_grid_path_is_a_low_pass_of_the_full_resolution_convolution():
    g = torch.Generator().manual_seed(4)
    data = torch.rand(1, 30, 34, generator=g, dtype=torch.float64)
    r = 20
    kernel = torch.ones(1, 2 * r + 1, 2 * r + 1, dtype=torch.float64) / (2 * r + 1) ** 2
    (job,) = convolve_jobs([ConvJob(data, kernel, 0)], lowres_radius=10)
    assert job.path == "fft/2" and job.out.shape == data.shape
    full = torch.from_numpy(convolve2d(data[0].numpy(), kernel[0].numpy(), mode="same"))
    assert float((job.out[0] - full).abs().max()) < 0.01
    assert float(job.out.sum()) == pytest.approx(float(full.sum()), rel=2e-3)
    # Far from the window's edges a flat image stays flat.
    flat = torch.full((1, 64, 64), 0.7, dtype=torch.float64)
    (job,) = convolve_jobs([ConvJob(flat, kernel, 0)], lowres_radius=10)
    torch.testing.assert_close(job.out[0, 28:36, 28:36], flat[0, 28:36, 28:36], rtol=1e-12, atol=0)


def test_coarse_grids_keep_the_window_and_each_kernel_its_own_spectrum():
    g = torch.Generator().manual_seed(6)
    data = torch.rand(1, 85, 87, generator=g, dtype=torch.float64)  # not multiples of 4
    box = torch.ones(1, 81, 81, dtype=torch.float64) / 81 ** 2
    upper = torch.zeros(1, 81, 81, dtype=torch.float64)
    upper[:, :41] = 1 / (41 * 81)  # the top half of the box: the same width, another kernel
    jobs = convolve_jobs([ConvJob(data, box, "box"), ConvJob(data, upper, "upper")], lowres_radius=10)
    for job, kernel in zip(jobs, (box, upper)):
        assert job.path == "fft/4" and job.out.shape == data.shape
        full = torch.from_numpy(convolve2d(data[0].numpy(), kernel[0].numpy(), mode="same"))
        assert float((job.out[0] - full).abs().max()) < 0.03
    assert float((jobs[0].out - jobs[1].out).abs().max()) > 0.05


def test_a_chunks_time_is_shared_by_area_and_every_path_reports_its_own(monkeypatch):
    ticks = iter(range(10, 1000))
    monkeypatch.setattr(convolve, "time", SimpleNamespace(perf_counter=lambda: float(next(ticks))))
    g = torch.Generator().manual_seed(7)
    kernel = asymmetric_kernel(9)  # radius 4: both crops below take a 16 x 20 FFT
    a = torch.rand(1, 10, 13, generator=g, dtype=torch.float64)
    b = torch.rand(3, 9, 14, generator=g, dtype=torch.float64)
    jobs = convolve_jobs([ConvJob(a, kernel, 0), ConvJob(a, asymmetric_kernel(3), 1), ConvJob(b, kernel, 0)])
    assert [j.path for j in jobs] == ["fft", "direct", "fft"]
    assert jobs[1].seconds == 1.0  # one tick of its own
    # One chunk, one tick: 130 and 378 of its 508 channel-pixels.
    assert jobs[0].seconds == pytest.approx(130 / 508, rel=1e-12)
    assert jobs[2].seconds == pytest.approx(378 / 508, rel=1e-12)
    # On a coarser grid: its chunk's tick, and one more to resize the result back.
    wide = torch.ones(1, 81, 81, dtype=torch.float64) / 81 ** 2
    (job,) = convolve_jobs([ConvJob(torch.rand(1, 90, 90, generator=g, dtype=torch.float64), wide, 2)],
                           lowres_radius=10)
    assert job.path == "fft/4" and job.seconds == 2.0


def test_the_budget_counts_the_half_spectrum_of_the_fft_width(monkeypatch):
    calls = []
    chunk = convolve._fft_chunk
    monkeypatch.setattr(convolve, "_fft_chunk", lambda jobs, *a: calls.append(len(jobs)) or chunk(jobs, *a))
    g = torch.Generator().manual_seed(8)
    kernel = asymmetric_kernel(9)
    jobs = [ConvJob(torch.rand(1, 10, 11, generator=g, dtype=torch.float64), kernel, 0),
            ConvJob(torch.rand(3, 10, 11, generator=g, dtype=torch.float64), kernel, 0)]
    # A 16 x 16 FFT (10 + 4 and 11 + 4 rounded up): 16 // 2 + 1 = 9 complex columns, so 4 channels
    # fit 4 x 3 x 16 x 9 x 16 bytes (counting all 16 columns, only 2 would).
    convolve_jobs(jobs, memory_bytes=4 * 3 * 16 * 9 * 16)
    assert calls == [2]


@pytest.mark.parametrize("fit,chunks", [(2, [2, 2]), (3, [3, 1]), (0, [1, 1, 1, 1])])
def test_float32_chunks_count_every_channel_and_complex64_spectra(monkeypatch, fit, chunks):
    """Four one-channel float32 jobs on a 16 x 16 FFT: a channel's input, product
    and output spectra are 3 x 16 x 9 complex64 (8 bytes), so a budget of ``fit``
    channels' worth cuts chunks after every ``fit`` jobs; a budget below one
    channel still convolves one job at a time."""
    calls = []
    chunk = convolve._fft_chunk
    monkeypatch.setattr(convolve, "_fft_chunk", lambda jobs, *a: calls.append(len(jobs)) or chunk(jobs, *a))
    g = torch.Generator().manual_seed(9)
    jobs = [ConvJob(torch.rand(1, 10, 10, generator=g), asymmetric_kernel(9).float(), 0) for _ in range(4)]
    convolve_jobs(jobs, memory_bytes=max(1, fit * 3 * 16 * 9 * 8))
    assert calls == chunks
