"""Pupil rays of the accumulation renderers (``render_planes_reference`` and the
``reference`` quality's depth-map warp): one set of stratified pupil samples,
their wavefront gradients and weights, and the pixel shift of content at any
proximity through each, so that both renderers trace exactly the same rays
for a seed.

A ray through pupil point ``x = (x, y)`` mm leaves at angle ``u = grad
W_eff(x)`` mrad (PHYSICS.md), ``W_eff`` the eye's wavefront plus the defocus
``d = P - A + R(lambda) - R(lambda_ref)`` of content at proximity P, whose
gradient is ``-d x``. Content at angle ``theta`` is seen at ``theta + u``:
``u_x / pitch`` columns to the right and ``u_y / pitch`` rows down (rows grow
downwards, y up).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from vrtorch.optics.chromatic import (DEFAULT_WAVELENGTHS_NM, MONO_WAVELENGTH_NM, channel_weights,
                                      lca_diopters)
from vrtorch.psf.rays import STILES_CRAWFORD_RHO, sample_pupil

__all__ = ["PupilRays", "pupil_rays", "shift_px"]


def spectral_groups(wf, channels: str, chromatic: bool, C: int, dtype) -> tuple[Tensor, Tensor]:
    """``(weights (C, L), chroma (L,) D)`` of the wavelength groups, as psf_stack
    uses them: mono at 555 nm (every channel alike), rgb over 400..700 nm with
    display x V(lambda) weights, each with the eye's chromatic shift
    ``R(lambda) - R(lambda_ref)``. Without chromatic aberration every
    wavelength blurs alike: one group of weight 1."""
    if not chromatic:
        return torch.ones(C, 1, dtype=dtype), torch.zeros(1, dtype=torch.float64)
    if channels == "mono":
        lam, weights = (MONO_WAVELENGTH_NM,), torch.ones(C, 1, dtype=dtype)
    else:
        lam = DEFAULT_WAVELENGTHS_NM
        weights = torch.as_tensor(channel_weights(channels, lam), dtype=dtype)
    chroma = torch.as_tensor(lca_diopters(lam) - lca_diopters(wf.wavelength_nm), dtype=torch.float64)
    return weights, chroma.reshape(-1)


@dataclass(frozen=True, eq=False)
class PupilRays:
    """Pupil samples in ``R`` independent stratified sets (replicates) of ``L``
    wavelength groups with ``n`` rays each; float64 on the CPU.

    Attributes:
        x, y: (R, L, n) pupil points, mm.
        gx, gy: (R, L, n) the gradient of the eye's own wavefront there, mrad.
        weight: (R, L, n) ray weights (1, or the Stiles-Crawford factor).
        chroma: (L,) each group's chromatic defocus, D.
        channel_weights: (C, L) how the groups make the output channels.
    """

    x: Tensor
    y: Tensor
    gx: Tensor
    gy: Tensor
    weight: Tensor
    chroma: Tensor
    channel_weights: Tensor

    @property
    def replicates(self) -> int:
        return self.x.shape[0]

    @property
    def groups(self) -> int:
        return self.x.shape[1]

    @property
    def per_set(self) -> int:
        return self.x.shape[2]

    @property
    def samples(self) -> int:
        return self.x.numel()


def pupil_rays(wf, *, samples: int, replicates: int, channels: str, chromatic: bool, C: int,
               seed: int, stiles_crawford: bool, dtype) -> PupilRays:
    """``samples`` rays in all, split evenly into ``replicates`` stratified sets
    and the wavelength groups of ``channels`` (each set rounded to the nearest
    square); deterministic for ``seed``. ``C`` and ``dtype`` are those of the
    channel weights."""
    weights, chroma = spectral_groups(wf, channels, chromatic, C, dtype)
    L = chroma.numel()
    per_set = max(1, samples // (replicates * L))
    g = torch.Generator(device="cpu").manual_seed(seed)
    wf64 = wf.to(dtype=torch.float64, device="cpu")
    xs, ys = [], []
    for _ in range(replicates * L):
        x, y = sample_pupil(per_set, wf.radius_mm, g)
        xs.append(x)
        ys.append(y)
    x = torch.stack(xs).reshape(replicates, L, -1)
    y = torch.stack(ys).reshape(replicates, L, -1)
    gx, gy = wf64.gradient(x, y)
    weight = 10 ** (-STILES_CRAWFORD_RHO * (x * x + y * y)) if stiles_crawford else torch.ones_like(x)
    return PupilRays(x, y, gx, gy, weight, chroma, weights)


def shift_px(x: Tensor, y: Tensor, gx: Tensor, gy: Tensor, defocus_d: Tensor,
             pitch_mrad: float) -> tuple[Tensor, Tensor]:
    """``(columns right, rows down)`` that content with defocus ``defocus_d``
    (``P - A`` plus the chromatic shift, D; broadcast against the rays) moves
    through the pupil points ``(x, y)`` whose wavefront gradient is ``(gx, gy)``."""
    ux = gx - defocus_d * x
    uy = gy - defocus_d * y
    return ux / pitch_mrad, -uy / pitch_mrad
