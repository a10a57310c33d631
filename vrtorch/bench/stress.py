"""Numerical stress cases (issue 9, item 6): each measures one figure of the
library at the edge of its numbers and compares it with a stated bound.

A case is a function ``case(quick) -> list[Check]``; ``CASES`` lists them in
the order ``scripts/stress_numerics.py`` prints them. Every bound says why it
is the bound (``Check.why``): an exact identity (0), the rounding of a stated
number of operations, or an accuracy documented and tested elsewhere. Cases
are small (seconds each on one CPU core); ``quick`` shrinks the two that grow
(a million distinct depths become 65,536; the Zernike grid is the smallest
exact one instead of one 20 nodes finer).
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from unittest import mock

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from vrtorch.errors import ArgumentError
from vrtorch.optics.wavefront import Wavefront
from vrtorch.optics.zernike import ansi_to_nm, num_terms, zernike_basis
from vrtorch.psf.build import PSFTooWideError, psf_stack
from vrtorch.psf.cache import PSFCache
from vrtorch.psf.stack import ARCMIN_RAD
from vrtorch.rendering import convolve
from vrtorch.rendering.inputs import fov_for_pitch
from vrtorch.rendering.pipeline import plan_psfs, render
from vrtorch.rendering.plan import plan_render, request_kernels
from vrtorch.rendering.planes import render_planes_reference
from vrtorch.rendering.reference import render_reference
from vrtorch.scenes.layered import Plane

__all__ = ["Check", "CASES", "run", "texture", "blocks", "fov_for_pitch", "airy_pixels", "defocus_pixels",
           "first_minimum", "one_depth_oracle", "disk_quadrature", "rounding_bound"]

EPS32 = torch.finfo(torch.float32).eps
FMAX32 = torch.finfo(torch.float32).max
FLAT_WHY = ("exact in exact arithmetic (colour and coverage go through the same linear steps and are "
            "divided); FFT rounding eps max(16, 2 log2 N), N the largest FFT's points")


@dataclass(frozen=True)
class Check:
    """One measured figure against its bound (passes when ``value <= bound``;
    NaN never passes)."""

    case: str
    figure: str
    value: float
    bound: float
    why: str
    group: str = ""  # the CASES entry that measured it (set by run)
    seconds: float = 0.0  # that entry's time, all its checks together (set by run)

    @property
    def passed(self) -> bool:
        return bool(self.value <= self.bound)


# ----------------------------------------------------------------- scenes and oracles
def texture(B: int = 1, C: int = 3, H: int = 48, W: int = 64, seed: int = 0,
            dtype=torch.float32) -> Tensor:
    """(B, C, H, W) smooth random texture in (0, 1), deterministic for ``seed``."""
    g = torch.Generator().manual_seed(seed)
    img = torch.rand(B, C, H + 2, W + 2, generator=g, dtype=torch.float64)
    return F.avg_pool2d(img, 3, 1)[..., :H, :W].to(dtype)


def blocks(B: int = 1, H: int = 48, W: int = 64, seed: int = 1, dtype=torch.float32) -> Tensor:
    """(B, 1, H, W) depth map: sky with rectangles at 0.3-5.3 m (depth jumps everywhere)."""
    g = torch.Generator().manual_seed(seed)
    d = torch.full((B, 1, H, W), math.inf, dtype=torch.float64)
    for b in range(B):
        for _ in range(8):
            y0, x0 = (int(v) for v in torch.randint(0, max(1, min(H, W) - 8), (2,), generator=g))
            h, w = (int(v) for v in torch.randint(6, 24, (2,), generator=g))
            d[b, 0, y0:y0 + h, x0:x0 + w] = 0.3 + 5 * float(torch.rand(1, generator=g))
    return d.to(dtype)


def disk_quadrature(max_order: int, extra: int = 0, dtype=torch.float64):
    """``(x, y, w)`` on the unit disk: Gauss-Legendre in rho (``max_order + 2 +
    extra`` nodes) times uniform theta (``2 max_order + 4 + 2 extra``), weights
    normalised to the disk's area. Exact for polynomials of degree <= 2 max_order."""
    nodes, weights = np.polynomial.legendre.leggauss(max_order + 2 + extra)
    rho = torch.tensor((nodes + 1) / 2, dtype=torch.float64)
    w = torch.tensor(weights / 2, dtype=torch.float64) * rho
    nt = 2 * max_order + 4 + 2 * extra
    theta = torch.arange(nt, dtype=torch.float64) * 2 * math.pi / nt
    R, T = torch.meshgrid(rho, theta, indexing="ij")
    weight = (w[:, None] * (2 * math.pi / nt) / math.pi).expand_as(R)
    return (R * torch.cos(T)).to(dtype), (R * torch.sin(T)).to(dtype), weight.to(dtype)


def airy_pixels(pupil_mm: float, wavelength_nm: float, pixel_arcmin: float, size: int,
                sub: int = 8) -> Tensor:
    """(size, size) fraction of an aberration-free circular pupil's energy in
    each pixel, centred: ``I0 (2 J1(z) / z)^2`` (``z = pi p theta / lambda``,
    ``I0 = pi p^2 / (4 lambda^2)`` per steradian) averaged over ``sub x sub``
    points per pixel. float64."""
    lam = wavelength_nm * 1e-6
    pitch = pixel_arcmin * ARCMIN_RAD
    u = (torch.arange(size * sub, dtype=torch.float64) - (size * sub - 1) / 2) / sub * pitch
    z = (math.pi * pupil_mm / lam * torch.hypot(u[:, None], u[None, :])).clamp_min(1e-12)
    intensity = (2 * torch.special.bessel_j1(z) / z) ** 2 * math.pi * pupil_mm ** 2 / (4 * lam ** 2)
    return intensity.reshape(size, sub, size, sub).mean((1, 3)) * pitch ** 2


def first_minimum(profile: Tensor) -> float:
    """Position (samples, sub-sample by a parabola) of the first local minimum of a
    radial profile starting at the centre."""
    p = profile.tolist()
    i = next(k for k in range(1, len(p) - 1) if p[k] < p[k - 1] and p[k] <= p[k + 1])
    a, b, c = p[i - 1], p[i], p[i + 1]
    return i + 0.5 * (a - c) / (a - 2 * b + c)


def one_depth_oracle(image: Tensor, distance_m: float, optics, **kw):
    """``(RenderResult, oracle)`` of a (B, C, H, W) image (float64, mono PSFs) at one
    depth: the oracle is one plain convolution with the two bracketing layers'
    kernels blended by the pixels' soft weights (PHYSICS.md: a scene at one depth
    reduces to one convolution), the image extended beyond its edges as the
    plan says (reflected, or replicated when the margin is as wide as the image)."""
    depth = torch.full_like(image[:, :1], distance_m)
    plan = plan_render(image, depth, optics, **kw)
    kernels = request_kernels(plan, plan_psfs(plan, optics)[0])
    t = ((1 / distance_m) - plan.anchor) / plan.spacing
    k0 = math.floor(t)
    size = max(v.shape[-1] for v in kernels.values())
    blend = torch.zeros((1, size, size), dtype=image.dtype)
    for k, w in ((k0, 1 - (t - k0)), (k0 + 1, t - k0)):
        if w > 0:
            kern = kernels[k][:1]
            o = (size - kern.shape[-1]) // 2
            blend[:, o:o + kern.shape[-1], o:o + kern.shape[-1]] += w * kern
    r = size // 2
    weight = blend.flip(-1, -2).expand(image.shape[1], size, size)[:, None]  # flipped: convolution
    oracle = F.conv2d(F.pad(image, (r,) * 4, mode=plan.border), weight, groups=image.shape[1])
    return render(image, depth, optics, **kw), oracle


def rounding_bound(report, dtype=torch.float32) -> float:
    """The rounding a render's flat colour may show, relative: ``eps max(16, 2
    log2 N)`` with N the points of its largest FFT (a forward and an inverse FFT
    each round by about eps log2 N, Higham 2002, sec. 24.1; direct paths and
    compositing by a few eps per layer)."""
    points = [a * b for layer in report.layers for a, b in layer.fft_shapes]
    return torch.finfo(dtype).eps * max(16.0, 2 * math.log2(max(points, default=1)))


def _differing(a: Tensor, b: Tensor) -> float:
    """Number of elements that differ (0 for bitwise equal tensors)."""
    return float((a != b).sum()) if a.shape == b.shape else math.inf


# ----------------------------------------------------------------- cases
def zernike_high_order(quick: bool) -> list[Check]:
    N = 40
    case = "Zernike n <= 40"
    x, y, w = disk_quadrature(N, extra=0 if quick else 20)
    J = num_terms(N)
    Z = zernike_basis(N, x, y).reshape(J, -1)
    gram = (Z * w.reshape(-1)) @ Z.T
    eye = torch.eye(J, dtype=torch.float64)
    checks = [
        Check(case, f"max |RMS^2 - 1| over {J} terms ({x.numel()} pt polar grid)",
              float((gram.diagonal() - 1).abs().max()), 1e-12,
              "the grid integrates every product of two terms exactly: float64 rounding of the sum only"),
        Check(case, "max |<Z_i, Z_j>|, i != j", float((gram - eye).abs().max()), 1e-12,
              "as above"),
    ]
    norms = torch.tensor([math.sqrt(2 * (n + 1) / (1 + (m == 0))) for n, m in map(ansi_to_nm, range(J))],
                         dtype=torch.float64)
    orders = torch.tensor([ansi_to_nm(j)[0] for j in range(J)], dtype=torch.float64)
    # The grid plus the rim (rho = 1, where |R| = 1 is largest and every term peaks).
    rim = torch.arange(4 * N, dtype=torch.float64) * (2 * math.pi / (4 * N))
    x32 = torch.cat([x.reshape(-1), torch.cos(rim)]).float()
    y32 = torch.cat([y.reshape(-1), torch.sin(rim)]).float()
    Z32, gx32, gy32 = zernike_basis(N, x32, y32, grad=True)
    Z32 = Z32.reshape(J, -1)
    finite = bool(torch.isfinite(Z32).all() and torch.isfinite(gx32).all() and torch.isfinite(gy32).all())
    checks.append(Check(case, "float32 values and gradients (grid and rim) not finite", float(not finite), 0,
                        "exact: no overflow or NaN is acceptable"))
    checks.append(Check(case, "float32, grid and rim: max_j max |Z_j| / N_j - 1",
                        float((Z32.abs().amax(1).double() / norms).max()) - 1, 4 * EPS32,
                        "|R_n^m(rho)| <= 1 on [0, 1] (its maximum, 1, is at rho = 1): rounding only"))
    # Against float64 at the same (rounded) points: the recurrence's own rounding.
    why = ("Markov: |dR/drho| <= 2 n^2 on [0, 1] (likewise for dR/drho, degree n - 1), and the recurrence's "
           "rounding acts like moving rho by ~eps/2 per order; +1 for the angular factor")
    Z64, gx64, gy64 = zernike_basis(N, x32.double(), y32.double(), grad=True)
    scale = norms * (orders + 1) ** 2 * EPS32
    err = (Z32.double() - Z64.reshape(J, -1)).abs().amax(1)
    checks.append(Check(case, "float32 vs float64 values: max_j |dZ_j| / (N_j (n + 1)^2 eps32)",
                        float((err / scale).max()), 1.0, why))
    grad64 = torch.hypot(gx64, gy64).reshape(J, -1).amax(1)
    gerr = torch.hypot(gx32.double() - gx64, gy32.double() - gy64).reshape(J, -1).amax(1)
    checks.append(Check(case, "float32 vs float64 gradients: max_j |d grad Z_j| / (max |grad Z_j| (n + 1)^2 eps32)",
                        float((gerr / (grad64.clamp_min(1e-300) * (orders + 1) ** 2 * EPS32))[1:].max()), 1.0,
                        why))
    # A wavefront through n = 40 gives a finite ray PSF summing to 1.
    g = torch.Generator().manual_seed(0)
    coeffs = 0.002 * torch.randn(J, generator=g, dtype=torch.float64)
    coeffs[4] = 1.0
    st = psf_stack(Wavefront(coeffs, pupil_mm=4.0), [0.0], 1.0, rays=40_000)
    checks.append(Check(case, "ray PSF of an eye to n = 40: |sum - 1| (non-finite -> inf)",
                        abs(float(st.psf.sum()) - 1) if bool(torch.isfinite(st.psf).all()) else math.inf,
                        1e-12, "normalised to 1 in float64"))
    return checks


def wide_psf(quick: bool) -> list[Check]:
    case = "PSF wider than the image"
    eye = Wavefront.from_refraction(-4.0, pupil_mm=6.0)  # 24 mrad = 82.5 arcmin of blur at infinity
    H, W = 20, 28
    img = texture(H=H, W=W, dtype=torch.float64)
    fov = fov_for_pitch(1.0, W)  # 1 arcmin pixels: an 85 px PSF over a 28 px image
    res, oracle = one_depth_oracle(img, math.inf, eye, fov_deg=fov, quality="high", channels="mono")
    psf_px = max(layer.psf_size for layer in res.report.layers)
    checks = [Check(case, f"one depth, {psf_px} px PSF on {W}x{H}: max |render - convolution|",
                    float((res.image - oracle).abs().max()), 1e-12,
                    "the same sums in another order (FFT vs direct): float64 rounding")]
    flat = torch.full((1, 3, H, W), 0.4)
    depth = torch.full((1, 1, H, W), math.inf)
    depth[..., :, : W // 2] = 0.5
    for quality in ("draft", "high"):  # draft puts these PSFs on 2x-4x coarser grids
        res = render(flat, depth, eye, fov_deg=fov, quality=quality, channels="mono")
        paths = "/".join(sorted({layer.path for layer in res.report.layers}))
        checks.append(Check(case, f"flat 0.4 with a depth jump, {quality} ({paths}): max |out - 0.4| / 0.4",
                            float((res.image - 0.4).abs().max()) / 0.4, rounding_bound(res.report), FLAT_WHY))
    return checks


def tiny_pupils(quick: bool) -> list[Check]:
    checks = []
    # A point through an aberration-free pupil of 1 mm (0.25 arcmin pixels: the first
    # dark ring 9.3 px out) and 0.5 mm (1 arcmin pixels: 4.7 px out, coarsely sampled).
    for pupil, pitch in ((1.0, 0.25), (0.5, 1.0)):
        case = f"{pupil:g} mm pupil, wave"
        eye = Wavefront.from_zernike({}, pupil_mm=pupil)
        size = 161
        c = size // 2
        img = torch.zeros((1, 1, size, size), dtype=torch.float64)
        img[..., c, c] = 1.0
        depth = torch.full_like(img, math.inf)
        res = render(img, depth, eye, fov_deg=fov_for_pitch(pitch, size), method="wave", channels="mono",
                     quality="high")
        out = res.image[0, 0]
        r = res.report.layers[0].psf_size // 2
        truth = airy_pixels(pupil, 555.0, pitch, 2 * r + 1)
        window = out[c - r:c + r + 1, c - r:c + r + 1]
        checks.append(Check(case, f"L1 against the pixel-integrated Airy pattern ({2 * r + 1} px window)",
                            float((window - truth / truth.sum()).abs().sum()), 0.005,
                            "the wave PSF's pixel filter accuracy (tests/psf/test_fourier.py: 0.005, "
                            "measured 0.0022)"))
        want = 1.22 * 555e-6 / pupil / ARCMIN_RAD
        zero, zero_truth = first_minimum(out[c, c:]) * pitch, first_minimum(truth[r, r:]) * pitch
        checks.append(Check(case, f"first dark ring {zero:.3f} arcmin (1.22 lambda/p = {want:.3f}; pixel-integrated "
                            f"truth {zero_truth:.3f}): |render - truth| px", abs(zero - zero_truth) / pitch, 0.05,
                            "the L1 bound allows the profile to move by a few hundredths of a pixel"))
    return checks


def defocus_pixels(pupil_mm: float, diopters: float, wavelength_nm: float, pixel_arcmin: float,
                   size: int, fft: int = 2048, sub: int = 33) -> Tensor:
    """(size, size) energy per pixel of a circular pupil with ``diopters`` of pure
    defocus, by a plain FFT of the sampled pupil function (``sub`` samples per pixel,
    pupil sampled at ``lambda sub / (fft pitch)``), binned into pixels. float64."""
    lam = wavelength_nm * 1e-6
    dx = lam * sub / (fft * pixel_arcmin * ARCMIN_RAD)  # mm
    n = math.ceil(pupil_mm / dx) + 2
    x = (torch.arange(n, dtype=torch.float64) - (n - 1) / 2) * dx
    r2 = (x[None, :] ** 2 + x[:, None] ** 2) / (pupil_mm / 2) ** 2
    w_mm = diopters * (pupil_mm / 2) ** 2 * r2 / 2 * 1e-3  # W = D r^2 / 2 (D in 1/m, r in mm: um)
    field = torch.zeros((fft, fft), dtype=torch.complex128)
    field[:n, :n] = (r2 <= 1) * torch.exp(2j * math.pi * w_mm / lam)
    intensity = torch.fft.fftshift(torch.fft.fft2(field)).abs() ** 2
    intensity = intensity / intensity.sum()
    c, h = fft // 2, size // 2
    window = intensity[c - sub * h - sub // 2:c + sub * h + sub // 2 + 1,
                       c - sub * h - sub // 2:c + sub * h + sub // 2 + 1]
    return window.reshape(size, sub, size, sub).sum((1, 3))


def large_pupil(quick: bool) -> list[Check]:
    case = "8 mm pupil, 1 D defocus"
    eye = Wavefront.from_refraction(-1.0, pupil_mm=8.0)  # infinity 1 D out of focus: a 8 mrad disk
    pitch = 1.0
    a = 4.0e-3 / ARCMIN_RAD  # disk radius, arcmin (p D / 2 mrad)
    size = 41
    c = size // 2
    img = torch.zeros((1, 1, size, size), dtype=torch.float64)
    img[..., c, c] = 1.0
    depth = torch.full_like(img, math.inf)
    yy, xx = torch.meshgrid(torch.arange(size) - c, torch.arange(size) - c, indexing="ij")
    rr = torch.hypot(xx.double(), yy.double()) * pitch
    # Layers every 0.25 D from the far point (1 D): infinity lies on a layer, so the
    # rendered point is that depth's PSF (not a blend of two neighbours').
    kw = dict(fov_deg=fov_for_pitch(pitch, size), channels="mono", quality="default", layer_spacing=0.25)
    rays = render(img, depth, eye, method="rays", **kw).image[0, 0]
    rms = float((rays * rr.square()).sum().sqrt())
    want = math.sqrt(a * a / 2 + pitch ** 2 / 3)  # disk: <r^2> = a^2 / 2; bilinear splat: 1/6 px^2 per axis
    checks = [
        Check(case, f"rays: RMS radius {rms:.3f} vs uniform disk {want:.3f} arcmin: rel. error",
              abs(rms / want - 1), 0.01, "pixel quantisation of the disk's rim"),
        Check(case, "rays: energy beyond the disk + 1.5 px", 1 - float(rays[rr <= a + 1.5 * pitch].sum()), 1e-6,
              "geometric: the bilinear splat reaches one pixel beyond the rim, no further"),
    ]
    wave = render(img, depth, eye, method="wave", **kw).image[0, 0]
    truth = defocus_pixels(8.0, -1.0, 555.0, pitch, size)
    checks.append(Check(case, "wave: L1 against a 2048^2 FFT of the sampled pupil, binned to pixels",
                        float((wave - truth / truth.sum()).abs().sum()), 0.01,
                        "the FFT truth's staircase pupil edge (260 samples across; halving the step moves "
                        "the L1 from 0.0071 to 0.0052) plus the wave PSF's pixel filter (0.005)"))
    return checks


def depth_edges(quick: bool) -> list[Check]:
    checks = []
    eye = Wavefront.from_refraction(-1.0, -0.5, 20, pupil_mm=4.0)
    img = texture(H=32, W=40, dtype=torch.float64)
    kw = dict(fov_deg=4.0, quality="default", channels="mono")
    for case, dist in (("one depth (1.7 m)", 1.7), ("sky only (inf)", math.inf)):
        res, oracle = one_depth_oracle(img, dist, eye, **kw)
        checks.append(Check(case, "max |render - one blended convolution|", float((res.image - oracle).abs().max()),
                            1e-12, "the same sums in another order: float64 rounding"))
    # An in-focus eye and sky only: the render is a copy of the input.
    emmetrope = Wavefront.from_zernike({}, pupil_mm=4.0)
    sky = torch.full_like(img[:, :1], math.inf)
    copy = render(img, sky, emmetrope, **kw).image
    checks.append(Check("sky only (inf)", "emmetrope: pixels differing from the input", _differing(copy, img), 0,
                        "exact: a delta PSF is a copy"))
    # A million distinct depths (every pixel its own, every pixel a depth jump).
    side = 256 if quick else 1024
    g = torch.Generator().manual_seed(2)
    order = torch.randperm(side * side, generator=g).to(torch.float64) / (side * side)
    depth = (1 / (0.1 + 3.2 * order)).float().reshape(1, 1, side, side)  # 0.3-10 m, all distinct
    n = int(torch.unique(depth).numel())
    flat = torch.full((1, 1, side, side), 0.4)
    res = render(flat, depth, eye, fov_deg=10.0, quality="draft", channels="mono")
    case = f"{n:,} distinct depths"
    checks.append(Check(case, f"flat 0.4, {len(res.report.layers)} layers: max |out - 0.4| / 0.4",
                        float((res.image - 0.4).abs().max()) / 0.4, rounding_bound(res.report), FLAT_WHY))
    # Depth 1 mm (1000 D): renders where the pitch holds the PSF, else a clear error.
    case = "depth 1 mm"
    near = torch.full((1, 1, 24, 32), 1e-3)
    near[..., :, 16:] = math.inf
    flat = torch.full((1, 1, 24, 32), 0.4)
    res = render(flat, near, eye, fov_deg=10.0, quality="draft", channels="mono")
    checks.append(Check(case, f"1 mm beside sky at 10 deg ({max(l.psf_size for l in res.report.layers)} px PSF "
                        "over 32 px): "
                        "max |out - 0.4| / 0.4", float((res.image - 0.4).abs().max()) / 0.4,
                        rounding_bound(res.report), FLAT_WHY))
    try:
        render(flat, near, eye, fov_deg=2.0, quality="draft", channels="mono")
        clear = 1.0
    except PSFTooWideError as e:
        clear = 0.0 if "fov_deg >=" in str(e) else 1.0
    checks.append(Check(case, "at 2 deg (over 2047 px): PSFTooWideError naming the fov that fits (0 = yes)", clear, 0,
                        "exact"))
    near[..., 0, 0] = 1e-40  # 1 / z overflows float32
    try:
        render(flat, near, eye, fov_deg=10.0, quality="draft", channels="mono")
        clear = 1.0
    except ArgumentError as e:
        clear = 0.0 if "row 0, column 0" in str(e) else 1.0
    checks.append(Check("depth 1e-40 m", "1/z overflows float32: ArgumentError naming the pixel (0 = yes)", clear, 0,
                        "exact"))
    return checks


def hdr(quick: bool) -> list[Check]:
    case = "HDR"
    eye = Wavefront.from_refraction(-3.0, -0.5, 20, pupil_mm=5.0)
    img, depth = texture(H=32, W=40), blocks(H=32, W=40)
    kw = dict(fov_deg=4.0, quality="draft", channels="mono")
    base = render(img, depth, eye, **kw).image
    peak = float(base.max())
    checks = []
    for e in (20, 100, 126, -100, -120):
        k = 2.0 ** e
        out = render(img * k, depth, eye, **kw).image
        checks.append(Check(case, f"gain 2^{e}: pixels differing from 2^{e} render(img)",
                            _differing(out / k, base), 0,
                            "exact: a power of two scales every operation exactly (the guard that rescales "
                            "peaks above 2^60 or below 2^-60 too; below, products would go subnormal)"))
    res = render(img * 1e6, depth, eye, **kw)
    checks.append(Check(case, "gain 1e6: max |render(k img)/k - render(img)| / peak",
                        float((res.image / 1e6 - base).abs().max()) / peak, rounding_bound(res.report),
                        "the same sums rounded differently: FFT rounding eps max(16, 2 log2 N)"))
    unit = img / img.max()
    base = render(unit, depth, eye, **kw).image
    res = render(unit * FMAX32, depth, eye, **kw)
    finite = bool(torch.isfinite(res.image).all())
    checks.append(Check(case, "peak = float32 max: max |out/max - render(img/peak)| (NaN/inf -> inf)",
                        float((res.image / FMAX32 - base).abs().max()) if finite else math.inf,
                        rounding_bound(res.report), "as for the gain of 1e6"))
    ref_kw = dict(fov_deg=4.0, channels="mono")
    ref = render_reference(unit, depth, eye, **ref_kw).image
    out = render_reference(unit * (FMAX32 / 4), depth, eye, **ref_kw).image
    checks.append(Check(case, "render_reference, peak = max/4: max |out/(max/4) - reference(img/peak)| "
                        "(NaN/inf -> inf)",
                        float((out / (FMAX32 / 4) - ref).abs().max()) if bool(torch.isfinite(out).all())
                        else math.inf, 32 * EPS32,
                        "one rounding of the gain, then FFT rounding (a direct sum of scattered pixels)"))
    g = torch.Generator().manual_seed(0)
    colour = torch.rand(1, 40, 40, generator=g)
    colour = colour / colour.max()
    alpha = (torch.arange(40) < 20).float().expand(40, 40).contiguous()

    def planes_truth(k):
        return render_planes_reference([Plane(0.5, colour * k, alpha), Plane(2.0, colour.flip(-1) * k)], eye,
                                       fov_deg=4.0, width=24, height=24, samples=256, channels="mono").image

    truth, out = planes_truth(1.0), planes_truth(FMAX32 / 2)
    checks.append(Check(case, "render_planes_reference, peak = max/2: max |out/(max/2) - truth(img/peak)| "
                        "(NaN/inf -> inf)",
                        float((out / (FMAX32 / 2) - truth).abs().max()) if bool(torch.isfinite(out).all())
                        else math.inf, 32 * EPS32, "one rounding of the gain, then sums over 256 rays"))
    flat = torch.full((1, 1, 24, 24), FMAX32)
    out = render(flat, torch.full((1, 1, 24, 24), 0.5), eye, **kw).image
    checks.append(Check(case, "flat image at float32 max: non-finite pixels", float((~torch.isfinite(out)).sum()),
                        0, "exact: no overflow"))
    return checks


def float32_vs_float64(quick: bool) -> list[Check]:
    case = "float32 vs float64"
    eye = Wavefront.from_refraction(-1.0, -0.5, 10, pupil_mm=4.0)
    img, depth = texture(H=48, W=64, dtype=torch.float64), blocks(H=48, W=64, dtype=torch.float64)
    checks = []
    for method in ("rays", "wave"):
        kw = dict(fov_deg=4.0, quality="draft", method=method)
        a = render(img, depth, eye, **kw).image
        b = render(img.float(), depth.float(), eye, **kw).image
        checks.append(Check(case, f"{method}, rgb, occlusion: max |r32 - r64| / (peak eps32)",
                            float((a - b.double()).abs().max()) / float(a.max()) / EPS32, 64,
                            "in ulps: float32 PSFs accumulate ~1e3 rays per pixel (random-walk rounding "
                            "~ sqrt(1e3) = 32 eps), then the render's own few"))
    # FFT rounding is relative to the largest value in a transform: a sun of 1e6 in a
    # scene of ~0.5 leaves float32 errors far larger than the scene's own ulps.
    img = img.clone()
    img[..., 10, 10] = 1e6
    kw = dict(fov_deg=4.0, quality="draft", channels="mono")
    a = render(img, depth, eye, **kw).image
    res = render(img.float(), depth.float(), eye, **kw)
    far = torch.ones_like(a, dtype=torch.bool)
    far[..., :32, :32] = False
    err = float((a - res.image.double())[far].abs().max())
    checks.append(Check(case, f"sun of 1e6 in a 0-1 scene, away from it: max |r32 - r64| = {err:.2g} "
                        "(/ peak)", err / 1e6, rounding_bound(res.report),
                        "FFT rounding, relative to the largest value in the transform"))
    return checks


def negative_lobes(quick: bool) -> list[Check]:
    case = "negative lobes"
    eye = Wavefront.from_refraction(-3.0, -0.5, 20, pupil_mm=5.0)
    kw = dict(fov_deg=4.0, quality="draft", channels="mono")
    flat = torch.full((1, 1, 32, 32), 0.5)
    rep = render(flat, torch.full_like(flat, math.inf), eye, **kw).report
    checks = [Check(case, "flat grey (no negative value anywhere): reported lobe", rep.negative_lobe, 0.0,
                    "exact: the most negative value is 0 when there is none")]
    img = torch.zeros(1, 1, 40, 40)
    img[..., 20, 20] = 1e6
    res = render(img, torch.full_like(img, math.inf), eye, **kw)  # 3 D of defocus: FFT
    checks.append(Check(case, "point of 1e6 on black (FFT): |lobe| / peak",
                        -res.report.negative_lobe / 1e6, rounding_bound(res.report),
                        "FFT rounding, relative to the largest value: eps max(16, 2 log2 N)"))
    checks.append(Check(case, "same: measured lobe (must be < 0)", float(res.report.negative_lobe >= 0), 0,
                        "a real FFT of a point on black rounds below zero somewhere"))
    checks.append(Check(case, "same: most negative output pixel", max(0.0, -float(res.image.min())), 0,
                        "non-negative input gives non-negative output (clamped on purpose, measured above)"))
    return checks


def determinism(quick: bool) -> list[Check]:
    case = "determinism"
    eye = Wavefront.from_refraction(-1.0, -0.5, 20, pupil_mm=4.0)
    img, depth = texture(), blocks()
    checks = []

    def go(seed=None, **kw):
        g = None if seed is None else torch.Generator().manual_seed(seed)
        return render(img, depth, eye, fov_deg=4.0, quality="draft", generator=g, **kw).image

    for label, kw in (("rays, seed 5", dict(seed=5)), ("rays, no generator", {}),
                      ("wave", dict(method="wave"))):
        checks.append(Check(case, f"{label}: pixels differing between two renders",
                            _differing(go(**kw), go(**kw)), 0, "exact: the same seed gives the same rays"))
    checks.append(Check(case, "seeds 5 and 6: identical (1) or not (0)", float(torch.equal(go(5), go(6))), 0,
                        "the seed reaches the ray sampling"))
    cache = PSFCache()
    fresh = go(5)
    go(5, psf_cache=cache)
    checks.append(Check(case, "seed 5 from a warm PSFCache vs built fresh: pixels differing",
                        _differing(go(5, psf_cache=cache), fresh), 0,
                        "exact: a slice does not depend on the request it was built in"))
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = render(img, depth, eye, fov_deg=4.0, quality="default")
        torch.set_num_threads(4)
        four = render(img, depth, eye, fov_deg=4.0, quality="default").image
    finally:
        torch.set_num_threads(threads)
    checks.append(Check(case, "1 vs 4 threads: max |diff| / peak (bitwise holds at a fixed thread count)",
                        float((one.image - four).abs().max() / one.image.max()), rounding_bound(one.report),
                        "float32 reductions split per thread add in another order: rounding only"))
    return checks


def memory_budget(quick: bool) -> list[Check]:
    case = "memory budget"
    eye = Wavefront.from_refraction(-2.0, pupil_mm=5.0)
    B = 4
    img, depth = texture(B=B), blocks(B=B)
    kw = dict(fov_deg=4.0, quality="draft")
    with mock.patch.object(convolve, "_fft_chunk", wraps=convolve._fft_chunk) as chunks:
        whole = render(img, depth, eye, **kw).image
        default_chunks = chunks.call_count
        chunks.reset_mock()
        tight = render(img, depth, eye, memory_bytes=1, **kw).image
        tight_chunks = chunks.call_count
    ones = torch.cat([render(img[b:b + 1], depth[b:b + 1], eye, **kw).image for b in range(B)])
    return [
        Check(case, f"memory_bytes=1: FFT chunks {tight_chunks} (default budget {default_chunks}); "
              "more (0 = yes)", float(tight_chunks <= default_chunks), 0, "exact: a tiny budget must split"),
        Check(case, "memory_bytes=1 vs one image at a time: pixels differing", _differing(tight, ones), 0,
              "exact: each crop's FFT size depends on the crop only; chunks batch the same transforms"),
        Check(case, "default budget, batched vs one at a time: pixels differing", _differing(whole, ones), 0,
              "as above"),
    ]


CASES: list[tuple[str, Callable[[bool], list[Check]]]] = [
    ("zernike", zernike_high_order),
    ("wide-psf", wide_psf),
    ("tiny-pupils", tiny_pupils),
    ("large-pupil", large_pupil),
    ("depth-edges", depth_edges),
    ("hdr", hdr),
    ("float32", float32_vs_float64),
    ("negative-lobes", negative_lobes),
    ("determinism", determinism),
    ("memory-budget", memory_budget),
]


def run(quick: bool = False, only: list[str] | None = None, on_check=None) -> list[Check]:
    """Run the cases (all, or those named in ``only``), calling ``on_check`` with
    each Check as it is measured; an exception in a case is a failed Check."""
    results = []
    for name, fn in CASES:
        if only and name not in only:
            continue
        t0 = time.perf_counter()
        try:
            checks = fn(quick)
        except Exception as e:  # noqa: BLE001 - a crash is a failed case, reported as such
            checks = [Check(name, f"raised {type(e).__name__}: {str(e)[:120]}", math.inf, 0, "must not raise")]
        elapsed = time.perf_counter() - t0
        for check in checks:
            check = replace(check, group=name, seconds=elapsed)
            results.append(check)
            if on_check is not None:
                on_check(check)
    return results
