"""Batched convolution (vrtorch.rendering.convolve) at the edges the mutation run
found untested: crops with fewer rows than channels, FFTs only 4 wide (where the
half spectrum's n2 // 2 + 1 columns are most of the budget), and the FFT size a
coarse-grid job is given (scipy.signal.convolve2d as the truth)."""
import torch
from scipy.signal import convolve2d

from vrtorch.rendering import convolve
from vrtorch.rendering.convolve import ConvJob, convolve_jobs, fft_shape


def kernel(k):
    g = torch.Generator().manual_seed(k)
    out = torch.rand(1, k, k, generator=g, dtype=torch.float64)
    out[:, 0, :] *= 3  # heavier on top: a correlation would put it below
    return out / out.sum()


def spy_chunks(monkeypatch):
    """Record (jobs, n1, n2) of every FFT chunk convolve_jobs makes."""
    calls = []
    chunk = convolve._fft_chunk
    monkeypatch.setattr(convolve, "_fft_chunk",
                        lambda jobs, n1, n2, spectra: calls.append((len(jobs), n1, n2)) or chunk(jobs, n1, n2, spectra))
    return calls


def assert_true_convolution(job, data, k):
    for c in range(data.shape[0]):
        want = convolve2d(data[c].numpy(), k[0].numpy(), mode="same")
        torch.testing.assert_close(job.out[c], torch.from_numpy(want), rtol=0, atol=1e-12)


def test_a_crop_with_fewer_rows_than_channels_is_convolved_channel_by_channel():
    g = torch.Generator().manual_seed(10)
    k = kernel(5)  # float64 takes FFTs from 5 x 5
    strips = [torch.rand(4, 2, 17, generator=g, dtype=torch.float64),
              torch.rand(3, 1, 9, generator=g, dtype=torch.float64)]
    jobs = convolve_jobs([ConvJob(d, k, 0) for d in strips])
    for job, data in zip(jobs, strips):
        assert job.path == "fft" and job.out.shape == data.shape
        assert_true_convolution(job, data, k)


def test_a_4_wide_fft_budgets_its_3_complex_columns(monkeypatch):
    # 2 x 2 crops and a radius of 2: a 4 x 4 FFT, each channel's input, product and output
    # spectra 3 x 4 x 3 complex128. A budget of 3 channels holds one 3-channel job a chunk
    # (counting a single column, it would hold three).
    calls = spy_chunks(monkeypatch)
    g = torch.Generator().manual_seed(11)
    k = kernel(5)
    crops = [torch.rand(3, 2, 2, generator=g, dtype=torch.float64) for _ in range(3)]
    jobs = convolve_jobs([ConvJob(d, k, 0) for d in crops], memory_bytes=3 * 3 * 4 * 3 * 16)
    assert calls == [(1, 4, 4)] * 3
    for job, data in zip(jobs, crops):
        assert_true_convolution(job, data, k)


def test_a_coarse_grid_job_takes_the_coarse_grids_fft(monkeypatch):
    # Radius 20 with lowres_radius 10 goes on a grid 2 times coarser: a 15 x 17 crop there,
    # a kernel of radius 11, a 28 x 28 FFT (at full resolution it would be 56 x 56).
    calls = spy_chunks(monkeypatch)
    g = torch.Generator().manual_seed(12)
    data = torch.rand(1, 30, 34, generator=g, dtype=torch.float64)
    (job,) = convolve_jobs([ConvJob(data, kernel(41), 0)], lowres_radius=10)
    assert job.path == "fft/2" and job.out.shape == data.shape
    assert calls == [(1, 28, 28)] and fft_shape(30, 34, 20, 2) == (28, 28) != fft_shape(30, 34, 20)
