"""A cost model of rendering: time and peak memory of a RenderPlan before it runs.

Each stage's time is a coefficient times a count the plan knows exactly
(FFT work ``ch n1 n2 log2(n1 n2)``, direct multiply-adds, pixels layered
and composited, rays scattered). The coefficients are fitted by
``scripts/bench_cost.py`` on the machine that runs it (it prints a
``CostModel(...)`` to paste here or to pass to ``RenderPlan.estimate``);
``DEFAULT_COST`` records where its numbers were measured.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from vrtorch.psf.build import slice_ray_counts

__all__ = ["CostModel", "Estimate", "DEFAULT_COST", "plan_counts"]


@dataclass(frozen=True)
class Estimate:
    """Estimated seconds by stage and peak memory of a render."""

    seconds: float  # all stages, PSFs built
    psf_seconds: float  # of which building the PSFs (0 when a cache holds them)
    peak_bytes: int

    def __str__(self) -> str:
        return (f"{self.seconds:.3g} s ({self.psf_seconds:.3g} s of it PSFs, "
                f"{self.seconds - self.psf_seconds:.3g} s with PSFs cached), "
                f"peak memory {self.peak_bytes / 2 ** 20:.0f} MiB")


def plan_counts(plan) -> dict[str, float]:
    """The work a plan implies, in the units of the CostModel coefficients."""
    B, C, H, W = plan.shape
    m = plan.margin
    pc = plan.psf_channels
    ch = C + pc  # premultiplied colour and coverage
    counts = dict.fromkeys(("fft", "direct", "copy", "layering", "compositing", "rays", "wave"), 0.0)
    jobs = plan.jobs()
    radius = {layer.index: layer.radius for layer in plan.layers}
    for job in jobs:
        y0, y1, x0, x1 = job.box
        area = (y1 - y0) * (x1 - x0)
        if job.fft_shape:
            n1, n2 = job.fft_shape
            counts["fft"] += ch * n1 * n2 * math.log2(max(2, n1 * n2))
        elif job.path == "direct":
            counts["direct"] += ch * area * (2 * radius[job.layer] + 1) ** 2
        else:
            counts["copy"] += ch * area
        counts["compositing"] += ch * area
        counts["layering"] += area
    request = plan.psf_request
    if request is not None:
        if request.method == "rays":
            windows = [2 * layer.radius + 1 for layer in plan.layers]  # before cropping: the windows
            counts["rays"] += sum(slice_ray_counts(request.rays, windows, request.rays_at_px, request.sampling))
        else:
            lam = 1 if request.channels == "mono" else 16
            counts["wave"] += lam * sum((2 * layer.radius + 1) ** 3 for layer in plan.layers)
    counts["frames"] = B * (H + 2 * m) * (W + 2 * m)
    return counts


@dataclass(frozen=True)
class CostModel:
    """Seconds per unit of work for each stage (see :func:`plan_counts`)."""

    fft: float  # per channel * n1 * n2 * log2(n1 n2)
    direct: float  # per channel * pixel * kernel pixel
    copy: float  # per channel * pixel
    layering: float  # per pixel of a layer's crop (weights, fill, boxes)
    compositing: float  # per channel * pixel of a layer's crop
    frames: float  # per padded pixel of the batch (padding, zones, normalising)
    rays: float  # per ray per slice
    wave: float  # per wavelength * (PSF width)^3
    fixed: float  # per render
    source: str = ""

    def estimate(self, plan) -> Estimate:
        counts = plan_counts(plan)
        psf = self.rays * counts["rays"] + self.wave * counts["wave"]
        rest = sum(getattr(self, k) * counts[k]
                   for k in ("fft", "direct", "copy", "layering", "compositing", "frames")) + self.fixed
        return Estimate(psf + rest, psf, peak_bytes(plan))


def peak_bytes(plan) -> int:
    """Largest memory held at once: the padded frames (image, output,
    coverage, layer coordinates), every layer crop's data and result (kept
    until compositing), one FFT chunk, and the kernels."""
    B, C, H, W = plan.shape
    per = 8 if plan.dtype == "float64" else 4
    m = plan.margin
    pc = plan.psf_channels
    frame = B * (H + 2 * m) * (W + 2 * m)
    frames = frame * (2 * C + pc + 1)
    crops = 0
    fft = 0
    for job in plan.jobs():
        y0, y1, x0, x1 = job.box
        crops += 2 * (C + pc) * (y1 - y0) * (x1 - x0)
        if job.fft_shape:
            n1, n2 = job.fft_shape
            fft += (C + pc) * n1 * (n2 // 2 + 1) * 2 * 3  # input, product, output spectra (complex)
    fft = min(fft, plan.memory_bytes // per)
    kernels = sum(pc * layer.psf_size ** 2 for layer in plan.layers)
    return int((frames + crops + fft + kernels) * per)


# Fitted by scripts/bench_cost.py (see its docstring) on this project's 2-core machine,
# quiet (load 0.5), 2026-12-19: whole-render estimates 0.85-1.23x the measured times,
# except a scene without depth jumps (2.1x: no fill work); PSF estimates 0.3-1.6x.
DEFAULT_COST = CostModel(fft=2.17e-10, direct=8.75e-11, copy=0.0, layering=6.28e-8, compositing=1.06e-9,
                         frames=0.0, rays=2.58e-8, wave=3.65e-7, fixed=0.0208,
                         source="scripts/bench_cost.py on x86_64, 2 threads, 2026-12-19")
