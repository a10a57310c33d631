"""Batched convolution of many (crop, PSF) jobs: FFT, direct or copy.

A job is a stack of channels ``(ch, h, w)`` and a PSF ``(ch or 1, k, k)`` (k
odd, centred). Output is the true convolution (not correlation) over the same
``(h, w)`` window, zero outside. FFT jobs are grouped by their FFT size (a
product of small primes) and each group goes through one ``rfft2`` and one
``irfft2`` call per memory chunk; kernels are transformed once per group and
shared by every job (every image) that uses them.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = ["ConvJob", "convolve_jobs", "conv_path", "direct_max_kernel", "fast_size", "fft_shape",
           "is_delta", "lowres_factor", "shrink_kernel"]

DELTA_TOL = 1e-7  # a PSF with this much energy off-centre or less is a copy


def direct_max_kernel(dtype: torch.dtype) -> int:
    """Widest kernel applied directly rather than by FFT. float32 depthwise
    convolutions run in oneDNN (channels-last): 3.6 ms for a 7x7 kernel over
    3 x 512x512, about what its FFTs cost. float64 falls back to a generic
    path: 3.5 ms at 3x3 but 73 ms at 5x5 (1 thread), so only 3x3 goes direct."""
    return 3 if dtype == torch.float64 else 7


def fast_size(n: int) -> int:
    """Smallest m >= n that is a multiple of 4 with no prime factor above 7.
    Real FFTs of odd lengths or twice odd ones cost up to twice as much (525
    = 3 x 5^2 x 7 against 540): summed over sizes 40..1100, multiples of 4
    take 13% less time than plain 7-smooth sizes, and none is 10% slower
    (torch's MKL FFT, 1 thread)."""
    m = max(4, n + -n % 4)
    while True:
        k = m
        for p in (2, 3, 5, 7):
            while k % p == 0:
                k //= p
        if k == 1:
            return m
        m += 4


def shrink_kernel(kernel: Tensor, f: int) -> Tensor:
    """A (ch, k, k) kernel resampled to a grid ``f`` times coarser, its centre kept
    on the centre pixel: each fine pixel at offset u is splatted bilinearly at
    u / f. Sums are preserved (each slice still sums to its total)."""
    ch, k, _ = kernel.shape
    r = k // 2
    r_low = -(-r // f) + 1
    side = 2 * r_low + 1
    pos = (torch.arange(k, dtype=kernel.dtype, device=kernel.device) - r) / f + r_low
    i0 = pos.floor().long()
    t = pos - i0
    # Separable tent weights: fine index j -> coarse i0[j] (1 - t) and i0[j] + 1 (t).
    M = kernel.new_zeros((side, k))
    M[i0, torch.arange(k)] += 1 - t
    M[(i0 + 1).clamp(max=side - 1), torch.arange(k)] += t
    return M @ kernel @ M.T


@dataclass
class ConvJob:
    """One layer crop of one image to convolve. ``kernel_id`` names the PSF so
    jobs sharing it share its transform; results land in ``out``.

    Output channel o takes kernel channel ``o mod kc``. Each data channel gives
    one output channel, except the last, which gives ``fanout``: a layer's
    weight blurred by each channel's PSF (its coverage) is transformed once,
    not once per channel."""

    data: Tensor  # (ch, h, w)
    kernel: Tensor  # (kc, k, k); the ch - 1 + fanout output channels a multiple of kc
    kernel_id: object
    fanout: int = 1
    path: str = ""  # set by convolve_jobs: "fft", "fft/2", "fft/4", ..., "direct" or "copy"
    seconds: float = 0.0
    out: Tensor | None = field(default=None, repr=False)

    def sources(self) -> list[int]:
        """The data channel of each output channel."""
        ch = self.data.shape[0]
        return list(range(ch - 1)) + [ch - 1] * self.fanout


def lowres_factor(radius: int, lowres_radius: int | None) -> int:
    """Grid coarsening ``f = 2^l`` for a kernel of ``radius`` px: 1 below
    ``2 * lowres_radius`` (or when None), else the largest power of two that
    keeps the coarse kernel's radius >= lowres_radius."""
    if lowres_radius is None or radius < 2 * lowres_radius:
        return 1
    return 2 ** int(math.log2(radius / lowres_radius))


def conv_path(size: int, delta: bool, lowres_radius: int | None,
              dtype: torch.dtype = torch.float32) -> str:
    """How a (size x size) kernel is applied: ``"copy"`` (a delta), ``"direct"``
    (up to ``direct_max_kernel(dtype)``), ``"fft"``, or ``"fft/f"`` on an
    f-times coarser grid."""
    if delta:
        return "copy"
    if size <= direct_max_kernel(dtype):
        return "direct"
    f = lowres_factor(size // 2, lowres_radius)
    return "fft" if f == 1 else f"fft/{f}"


def is_delta(kernel: Tensor) -> bool:
    """True if the kernel holds all but DELTA_TOL of its energy in its centre pixel."""
    c = kernel.shape[-1] // 2
    return float(kernel[..., c, c].detach().min()) >= 1 - DELTA_TOL


def fft_shape(h: int, w: int, radius: int, factor: int = 1) -> tuple[int, int]:
    """FFT size for an (h, w) crop and a kernel of ``radius`` applied on a grid
    ``factor`` times coarser: content spreads ``radius`` beyond the crop, so
    ``h + radius`` keeps wrap-around out of the window."""
    if factor > 1:
        h, w, radius = -(-h // factor), -(-w // factor), -(-radius // factor) + 1
    return fast_size(h + radius), fast_size(w + radius)


def _direct(job: ConvJob) -> Tensor:
    data = job.data if job.fanout == 1 else job.data[job.sources()]
    ch = data.shape[0]
    k = job.kernel.shape[-1]
    # conv2d correlates; flipping the kernel makes it a convolution.
    weight = _tiled(job.kernel.flip(-1, -2), ch)[:, None]
    data = data[None]
    if data.dtype == torch.float32:  # oneDNN's fast depthwise kernels want channels-last
        data = data.contiguous(memory_format=torch.channels_last)
    return F.conv2d(data, weight, padding=k // 2, groups=ch)[0].contiguous()


def _shrink(job: ConvJob, f: int) -> ConvJob:
    """The job on a grid coarser by ``f``: box-averaged data, centre-kept
    resampled kernel."""
    ch, h, w = job.data.shape
    data = F.pad(job.data, (0, -w % f, 0, -h % f))
    small = F.avg_pool2d(data[None], f)[0]
    return ConvJob(small, shrink_kernel(job.kernel, f), (job.kernel_id, f), fanout=job.fanout)


def convolve_jobs(jobs: list[ConvJob], *, memory_bytes: int = 1 << 30,
                  lowres_radius: int | None = None) -> list[ConvJob]:
    """Convolve every job in place (``job.out``, ``job.path``, ``job.seconds``).

    FFT work is chunked so that one chunk's complex spectra stay under
    ``memory_bytes``; a job's time is its share (by area) of its chunk's time.
    With ``lowres_radius``, kernels of radius >= 2 lowres_radius are applied on
    a grid coarser by a power of two (path ``"fft/f"``) and the result is
    resized back bilinearly: a low-pass at the scale ``f`` that a blur that
    wide hides.
    """
    fft_groups: dict[tuple[int, int], list[ConvJob]] = {}
    shrunk: list[tuple[ConvJob, ConvJob, int]] = []
    for job in jobs:
        job.path = conv_path(job.kernel.shape[-1], is_delta(job.kernel), lowres_radius, job.data.dtype)
        t0 = time.perf_counter()
        if job.path == "copy":
            job.out = job.data.clone() if job.fanout == 1 else job.data[job.sources()]
        elif job.path == "direct":
            job.out = _direct(job)
        else:
            f = lowres_factor(job.kernel.shape[-1] // 2, lowres_radius)
            work = job if f == 1 else _shrink(job, f)
            if f > 1:
                shrunk.append((job, work, f))
            shape = fft_shape(*job.data.shape[-2:], job.kernel.shape[-1] // 2, f)
            fft_groups.setdefault(shape, []).append(work)
            continue
        job.seconds = time.perf_counter() - t0

    for (n1, n2), group in fft_groups.items():
        spectra: dict[object, Tensor] = {}
        per_channel = 8 * n1 * (n2 // 2 + 1) * (2 if group[0].data.dtype == torch.float64 else 1)
        budget = max(1, memory_bytes // (3 * per_channel))  # input, product and output spectra
        chunk: list[ConvJob] = []
        channels = 0
        for job in group:
            outputs = len(job.sources())
            if chunk and channels + outputs > budget:
                _fft_chunk(chunk, n1, n2, spectra)
                chunk, channels = [], 0
            chunk.append(job)
            channels += outputs
        _fft_chunk(chunk, n1, n2, spectra)
    for job, work, f in shrunk:
        t0 = time.perf_counter()
        h, w = job.data.shape[-2:]
        up = F.interpolate(work.out[None], scale_factor=f, mode="bilinear", align_corners=False)
        job.out = up[0, :, :h, :w]
        job.path = f"fft/{f}"
        job.seconds = work.seconds + time.perf_counter() - t0
    return jobs


def _tiled(t: Tensor, ch: int) -> Tensor:
    """(kc, ...) per-channel kernels (or spectra) repeated to ``ch`` channels."""
    if t.shape[0] == ch:
        return t
    return t.expand(ch, *t.shape[1:]) if t.shape[0] == 1 else t.repeat(ch // t.shape[0], *[1] * (t.ndim - 1))


def _convolve_spectra(batch: Tensor, kernels: list[list[Tensor]], n1: int, n2: int) -> Tensor:
    """``irfft2(rfft2(batch[i]) * k)`` for (N, n1, n2) channels and, for each
    channel i, the (n1, n2 // 2 + 1) kernel spectra ``k`` in ``kernels[i]``
    (one output channel each), in order.
    On the CPU one channel at a time: MKL's batched FFTs vectorise across the
    batch, and a product vectorises by position, so a channel's result would
    change in its last bits with what shares its chunk, and a render would
    differ alone and batched (tests/rendering/test_convolve.py). One at a time
    costs the same for large FFTs; every channel starts 64-byte aligned (n1
    and n2 are multiples of 4). (Not written in place with ``out=``: that
    does not support autograd.)"""
    if batch.device.type != "cpu":
        return _convolve_batched(batch, kernels, n1, n2)
    out = []
    for x, ks in zip(batch.split(1), kernels):
        spectrum = torch.fft.rfft2(x)
        out.extend(torch.fft.irfft2(spectrum * k, s=(n1, n2)) for k in ks)
    return torch.cat(out)


def _convolve_batched(batch: Tensor, kernels: list[list[Tensor]], n1: int, n2: int) -> Tensor:
    """:func:`_convolve_spectra` in one rfft2 and one irfft2 call (on a GPU,
    where batches are fast and a channel's bits do not depend on its batch)."""
    rows = torch.tensor([i for i, ks in enumerate(kernels) for _ in ks], device=batch.device)
    flat = torch.stack([k for ks in kernels for k in ks])
    return torch.fft.irfft2(torch.fft.rfft2(batch)[rows] * flat, s=(n1, n2))


def _kernel_spectrum(kernel: Tensor, n1: int, n2: int) -> Tensor:
    """rfft2 of the kernel placed with its centre at index (0, 0) (circular shift)."""
    k = kernel.shape[-1]
    offsets = torch.arange(k, device=kernel.device) - k // 2
    padded = kernel.new_zeros(kernel.shape[:-2] + (n1, n2))
    # Written straight to its wrapped place: the values a roll of the whole padded
    # array would give, without moving its zeros.
    padded[..., (offsets % n1)[:, None], offsets % n2] = kernel
    return torch.fft.rfft2(padded)


def _fft_chunk(chunk: list[ConvJob], n1: int, n2: int, spectra: dict) -> None:
    t0 = time.perf_counter()
    sizes = [j.data.shape for j in chunk]
    ch_total = sum(s[0] for s in sizes)
    batch = chunk[0].data.new_zeros((ch_total, n1, n2))
    kernels = []
    row = 0
    for job in chunk:
        ch, h, w = job.data.shape
        batch[row:row + ch, :h, :w] = job.data
        if job.kernel_id not in spectra:
            spectra[job.kernel_id] = _kernel_spectrum(job.kernel, n1, n2)
        spectrum = spectra[job.kernel_id]  # views, not copies tiled to the channels
        per_row = [[] for _ in range(ch)]
        for o, c in enumerate(job.sources()):
            per_row[c].append(spectrum[o % spectrum.shape[0]])
        kernels.extend(per_row)
        row += ch
    out = _convolve_spectra(batch, kernels, n1, n2)
    elapsed = time.perf_counter() - t0
    area = sum(s[0] * s[1] * s[2] for s in sizes)
    row = 0
    for job in chunk:
        ch, h, w = job.data.shape
        outputs = len(job.sources())
        job.out = out[row:row + outputs, :h, :w]
        job.seconds = elapsed * (ch * h * w) / area
        job.path = "fft"
        row += outputs
