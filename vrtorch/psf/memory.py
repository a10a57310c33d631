"""How much memory a PSF stack needs, estimated before anything is allocated.

``psf_stack`` refuses a request whose estimate exceeds a limit (by default
half the physical memory, or 90% of a GPU's), with an ``ArgumentError``
giving the estimate, the limit and the largest request that fits, instead of
a ``RuntimeError`` from deep inside torch or the kernel's OOM killer.

The estimate counts the tensors the two methods hold at their peak
(``vrtorch.psf.rays.ray_psfs``, ``vrtorch.psf.fourier.wave_psfs``) plus the
stack itself, phase by phase, and returns the largest phase. Against the
peak resident memory of fresh processes on CPU it came out 0.97-1.17x for
rays, float32, RGB histograms, many wave slices and large wave pupils
(``tests/psf/test_memory.py`` allows 0.8-2.5x: the allocator's slack varies
from run to run). On a GPU it counts the same tensors; it is not checked there.
"""
from __future__ import annotations

import os
from collections import Counter

import torch

from vrtorch.psf.fourier import EVALUATE_CHUNK
from vrtorch.psf.rays import SCATTER_CHUNK, TRACE_CHUNK

__all__ = ["psf_stack_bytes", "default_memory_limit", "format_bytes"]

FALLBACK_LIMIT_BYTES = 8 * 10**9  # where the platform does not report its memory
CPU_FRACTION = 0.5  # of physical memory: leaves room for the image, the renderer and the system
GPU_FRACTION = 0.9  # of the device's memory
WAVE_CHUNK_BYTES = 1 << 28  # wave_psfs' default chunk budget (its ``memory_bytes``)


def psf_stack_bytes(*, method: str, depths: int, wavelengths: int, channels: int, size: int,
                    dtype: torch.dtype = torch.float64, max_order: int = 4, rays: int = 0,
                    pupil_samples: int = 0, oversample: int = 1,
                    stiles_crawford: bool = False, windows: list[int] | None = None) -> int:
    """Peak bytes ``psf_stack`` allocates for an already resolved request.

    Args:
        method: ``"rays"`` or ``"wave"``.
        depths: D proximities; wavelengths: L wavelengths per depth;
            channels: C output channels.
        size: PSF width, pixels (odd).
        dtype: the wavefront's dtype (float32 or float64).
        max_order: highest radial order of the wavefront's Zernike terms
            (the trace's and the wavefront evaluation's temporaries grow with it).
        rays: rays per wavelength group, as sampled (``"rays"`` only).
        pupil_samples, oversample: the wave sampling (``wave_sampling``;
            ``"wave"`` only).
        stiles_crawford: apodisation adds one weight per ray.
        windows: (D,) each depth's own window width, when psf_stack gives
            depths their own windows (``"wave"`` only; default all ``size``):
            slices are computed and held at their own widths, the transform's
            temporaries at the widest (``size``, ``pupil_samples``).

    Returns:
        The estimate in bytes: the largest of the computation's phases, each
        the tensors it holds at once.

    >>> bytes_ = psf_stack_bytes(method="rays", depths=17, wavelengths=1, channels=1, size=63,
    ...                          rays=10**10)
    >>> f"{bytes_ / 1e9:.0f} GB"  # ten billion rays: 96 bytes each while they are drawn
    '960 GB'
    """
    it = torch.empty((), dtype=dtype).element_size()
    D, L, C, size = int(depths), int(wavelengths), int(channels), int(size)
    S = D * L  # slices computed, before the spectral weighting
    stack = 3 * D * C * size * size * it  # weighted sum, normalisation, result
    if method == "rays":
        n = int(rays)
        N = n * L
        side2 = (size + 1) ** 2
        hist = 4 * S * side2 * it  # four bilinear histograms
        # Drawing a group holds ~80 bytes a sample besides the float64 samples (16 a
        # ray); concatenating them holds three copies.
        sampling = max(16 * N + 80 * n, 48 * N)
        # Tracing: positions, start and slope in x and y; one chunk's Zernike
        # gradient holds ~30 + 30 per radial order numbers a ray.
        trace = 6 * it * N + (30 + 30 * int(max_order)) * it * min(N, TRACE_CHUNK)
        # Splatting: start and slope, wavelength group (int64), apodisation weight,
        # histograms, and ~40 numbers per ray-depth pair of one scatter step.
        scatter = ((4 + stiles_crawford) * it + 8) * N + hist + 40 * 8 * min(N * D, SCATTER_CHUNK)
        # Summing the histograms into slices, normalising, weighting into channels.
        output = hist + 3 * S * side2 * it + stack
        return max(sampling, trace, scatter, output)
    if method == "wave":
        n, m = int(pupil_samples), size * int(oversample)
        # Pupil grids (coordinates, radius, aperture, W, defocus shape, ...), and while
        # W is evaluated (EVALUATE_CHUNK samples at a time) its Zernike temporaries,
        # ~20 + 12 per radial order numbers a sample.
        grids = 10 * n * n * it
        evaluate = grids + (20 + 12 * int(max_order)) * min(n * n, EVALUATE_CHUNK) * it
        # One chunk of slices: phase and pupil function (n^2), the half transform (m n),
        # field and intensity (m^2); wave_psfs sizes chunks to a budget counted in
        # complex128, at least one slice, one wavelength at a time. The two transform
        # matrices are complex m x n.
        per_slice = (5 * n * n + 2 * m * n + 5 * m * m) * it
        # A chunk holds slices of one wavelength and one window width: with own
        # windows, at most the most depths that share a width.
        together = max(Counter(windows[:D]).values()) if windows else D
        chunk = min(together, max(1, WAVE_CHUNK_BYTES // (16 * (2 * n * n + 2 * m * n + m * m))))
        area = L * sum(w * w for w in windows[:D]) if windows else S * size * size  # the slices' pixels
        transform = grids + 4 * m * n * it + chunk * per_slice + area * it
        output = (area + S * size * size) * it + stack
        return max(evaluate, transform, output)
    raise ValueError(f"method: expected 'rays' or 'wave', got {method!r}")


def default_memory_limit(device=None) -> int:
    """The default ceiling for one PSF computation, bytes: ``CPU_FRACTION`` (half)
    of the physical memory on CPU, ``GPU_FRACTION`` (90%) of a CUDA device's
    memory; ``FALLBACK_LIMIT_BYTES`` (8 GB) where the platform does not say."""
    device = torch.device(device) if device is not None else torch.device("cpu")
    if device.type == "cuda":
        return int(GPU_FRACTION * torch.cuda.get_device_properties(device).total_memory)
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):  # not POSIX, or not reported
        return FALLBACK_LIMIT_BYTES
    return int(CPU_FRACTION * total) if total > 0 else FALLBACK_LIMIT_BYTES


def format_bytes(n: float) -> str:
    """``1.2 GB``, ``340 MB``: decimal units, three significant figures."""
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        # Compared after rounding to three figures, so 999,999 B is "1 MB", not "1e+03 kB".
        if float(f"{n:.3g}") >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} B"
