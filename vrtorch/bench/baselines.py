"""The seed's layered method written plainly, as the baseline of the occlusion benchmarks.

Hard layers (every pixel to its nearest layer), layers at ``anchor + k dP``
with the anchor on the far point (as ``render``, so in-focus content falls on
a layer), premultiplied colour and coverage of each layer convolved with its
full (uncropped) PSF, composited far to near with 'over',
``C = C_k + (1 - alpha_k) C``, over black, with reflected borders and no
normalisation. Optionally the seed's fill: behind nearer layers, each layer is
extended by a normalised Gaussian blur of itself (sigma half its PSF radius),
wherever that blur has weight (> 1e-3), so that blur can spread from behind
occluders. ``splat="nearest"`` builds the PSFs as the seed did (plain random
pupil samples, each ray counted in its nearest histogram cell:
:func:`seed_psfs`) instead of vrtorch's stratified rays with bilinear splats.
"""
from __future__ import annotations

import math
import time

import kornia
import torch
import torch.nn.functional as F
from torch import Tensor

from vrtorch.errors import check_choice, check_range
from vrtorch.optics.camera import ThinLens
from vrtorch.psf import PSFStack, as_wavefront, psf_stack
from vrtorch.psf.rays import ray_extent_px, sample_pupil
from vrtorch.psf.stack import ARCMIN_RAD
from vrtorch.rendering.convolve import ConvJob, convolve_jobs
from vrtorch.rendering.inputs import pixel_arcmin_for, proximity_map

__all__ = ["seed_layers", "seed_psfs"]


def seed_layers(image: Tensor, depth_m: Tensor, optics, *, fov_deg: float, layer_spacing: float,
                accommodation: float = 0.0, pupil_mm: float | None = None, fill: bool = False,
                channels: str | None = None, rays: int = 1_000_000, seed: int = 0,
                splat: str = "bilinear", timings: dict | None = None) -> Tensor:
    """Seed-style layered blur of one image.

    Args:
        image: (1, C, H, W) linear light; depth_m: (1, 1, H, W) metres.
        optics: ``Wavefront`` or ``ThinLens``.
        layer_spacing: diopters between layers (pass ``render``'s report
            spacing to compare compositing alone).
        fill: the seed's Gaussian occlusion fill.
        channels: ``"mono"`` or ``"rgb"`` PSFs; default as ``render``.
        rays, seed: PSF ray count and seed.
        splat: ``"bilinear"`` (vrtorch's ``psf_stack``) or ``"nearest"``
            (the seed's histograms, :func:`seed_psfs`; mono only).
        timings: if given, ``timings["psf"]`` is set to the seconds spent building PSFs.

    Returns:
        (1, C, H, W).
    """
    check_range("layer_spacing", layer_spacing, 1e-4, 10.0, "D")
    check_choice("splat", splat, ("bilinear", "nearest"))
    _, C, H, W = image.shape
    wf = as_wavefront(optics, pupil_mm).to(dtype=image.dtype)
    is_eye = not isinstance(optics, ThinLens)
    if channels is None:
        channels = "rgb" if (C == 3 and is_eye) else "mono"
    pixel_arcmin = pixel_arcmin_for(fov_deg, W)
    anchor = accommodation - wf.refraction().M
    k_of = torch.round((proximity_map(depth_m.to(image.dtype)) - anchor) / layer_spacing)[0, 0]
    ks = [int(k) for k in torch.unique(k_of).tolist()]  # ascending: far first
    proximities = [anchor + k * layer_spacing for k in ks]
    t0 = time.perf_counter()
    if splat == "nearest":
        check_choice("channels", channels, ("mono",))
        stack = seed_psfs(wf, proximities, pixel_arcmin, accommodation=accommodation, rays=rays,
                          seed=seed, chromatic_aberration=is_eye)
    else:
        stack = psf_stack(wf, proximities, pixel_arcmin, accommodation=accommodation, rays=rays,
                          channels=channels, seed=seed, chromatic_aberration=is_eye)
    if timings is not None:
        timings["psf"] = time.perf_counter() - t0
    r = stack.size // 2
    mode = "reflect" if r < min(H, W) else "replicate"
    padded = F.pad(image, (r,) * 4, mode=mode)[0] if r else image[0]
    k_pad = F.pad(k_of[None, None], (r,) * 4, mode=mode)[0, 0] if r else k_of
    jobs = []
    for i, k in enumerate(ks):
        mask = (k_pad == k).to(image.dtype)
        colour, alpha = padded * mask, mask
        if fill:
            colour, alpha = _gaussian_fill(padded, mask, (k_pad > k).to(image.dtype),
                                           stack.crop(0.999).size // 2)
        psf = stack.psf[i]  # (1 or C, k, k); RGB coverage is blurred per channel
        alphas = alpha.expand(psf.shape[0], -1, -1)
        kernel = psf if psf.shape[0] == 1 else torch.cat([psf, psf])
        jobs.append(ConvJob(torch.cat([colour, alphas]), kernel, i))
    convolve_jobs(jobs)
    out = torch.zeros_like(padded)
    for job in jobs:  # far to near
        out = job.out[:C] + (1 - job.out[C:].clamp(0, 1)) * out
    return out[None, :, r:r + H, r:r + W] if r else out[None]


def _gaussian_fill(colour: Tensor, mask: Tensor, hidden: Tensor, radius: int) -> tuple[Tensor, Tensor]:
    """The seed's fill: ``mask`` extended into ``hidden`` with the normalised
    Gaussian blur of the layer (sigma = radius / 2, at least 1 pixel)."""
    sigma = max(1.0, radius / 2)
    half = int(3 * sigma + 0.5)
    blur = kornia.filters.gaussian_blur2d(torch.cat([colour * mask, mask[None]])[None],
                                          (2 * half + 1,) * 2, (sigma, sigma),
                                          border_type="replicate")[0]
    reach = hidden * (blur[-1] > 1e-3).to(mask.dtype)
    fill = blur[:-1] / blur[-1:].clamp_min(1e-3)
    return colour * mask + reach * fill, mask + reach


def seed_psfs(wf, proximities, pixel_arcmin: float, *, accommodation: float = 0.0,
              rays: int = 1_000_000, seed: int = 0, chromatic_aberration: bool = True) -> PSFStack:
    """The seed's DPSFs: ``rays`` plain random pupil samples, each ray's angle
    ``u = grad W_eff`` (PHYSICS.md) counted in its nearest cell of a grid at the
    pixel pitch, mono at 555 nm; one odd size holding every ray of every depth.
    Returns a ``PSFStack`` of shape (D, 1, n, n), each slice summing to 1."""
    dtype = wf.dtype
    prox = torch.as_tensor(proximities, dtype=dtype).reshape(-1)
    shift = wf.chromatic_shift("mono") if chromatic_aberration else 0.0
    defocus = prox - accommodation + shift  # diopters added to M
    pitch = pixel_arcmin * ARCMIN_RAD * 1e3  # mrad
    c = math.ceil(ray_extent_px(wf, defocus, pitch) + 0.5)
    n = 2 * c + 1
    x, y = sample_pupil(rays, wf.radius_mm, torch.Generator().manual_seed(seed), sampling="random",
                        dtype=dtype)
    gx, gy = wf.gradient(x, y)
    psf = torch.zeros((len(prox), n * n), dtype=dtype)
    for i, d in enumerate(defocus.tolist()):
        col = torch.round((gx - d * x) / pitch).long() + c  # columns grow with +x, rows with -y
        row = torch.round(-(gy - d * y) / pitch).long() + c
        ok = (col >= 0) & (col < n) & (row >= 0) & (row < n)
        psf[i].index_add_(0, (row * n + col)[ok], torch.ones(int(ok.sum()), dtype=dtype))
    psf = psf / psf.sum(1, keepdim=True)
    return PSFStack(psf.reshape(len(prox), 1, n, n), prox, pixel_arcmin)
