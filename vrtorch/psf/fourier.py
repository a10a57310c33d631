"""Wave-optics PSFs by a matrix Fourier transform sampled at the pixel pitch.

Pupil function ``A(x, y) exp(i 2 pi W_eff / lambda)``; the field at angle u is
``E(u) = sum_x P(x) exp(-i 2 pi u.x / lambda)`` (PHYSICS.md), so the PSF's
geometric limit is the ray PSF at ``u = +grad W``. The transform is two
matrix products, ``E = B_v P B_u^T``, evaluated directly on the output grid:

* the output grid is ``oversample`` points per pixel; their intensities are
  summed per pixel, so each pixel holds the energy falling in it (point
  samples alias wherever fringes are finer than a pixel);
* the pupil spacing ``dx`` is chosen so the transform's period ``lambda / dx``
  exceeds both the output field and twice the largest ray angle: nothing
  wraps into the window, and the phase is resolved between samples.
"""
from __future__ import annotations

import math

import torch
from torch import Tensor

from vrtorch.optics.wavefront import Wavefront
from vrtorch.psf.rays import STILES_CRAWFORD_RHO

__all__ = ["wave_psfs", "wave_sampling"]


def wave_sampling(pupil_mm: float, wavelength_nm: float, pitch_rad: float, size: int,
                  max_angle_rad: float, oversample: int | None = None) -> tuple[int, int]:
    """``(oversample, n_pupil)``: output points per pixel (Nyquist for an intensity
    band-limited to ``p / lambda``) and pupil samples across the diameter."""
    lam_mm = wavelength_nm * 1e-6
    if oversample is None:
        oversample = max(1, math.ceil(2 * pupil_mm * pitch_rad / lam_mm))
    period = 1.25 * max(size * pitch_rad, 2 * max_angle_rad + 8 * lam_mm / pupil_mm)
    n_pupil = max(64, math.ceil(pupil_mm * period / lam_mm))
    return oversample, n_pupil


def wave_psfs(wavefront: Wavefront, defocus: Tensor, wavelengths_nm: Tensor, size: int,
              pitch_rad: float, *, max_angle_rad: float, oversample: int | None = None,
              stiles_crawford: bool = False, memory_bytes: int = 1 << 28) -> Tensor:
    """Wave-optics PSFs, one per (defocus, wavelength) pair.

    Args:
        wavefront: the eye at its reference wavelength.
        defocus: (S,) diopters added to M for each slice.
        wavelengths_nm: (S,) wavelength of each slice, nm.
        size: odd output width, pixels; pitch_rad: pixel pitch, rad.
        max_angle_rad: largest geometric ray angle over all slices (sets the
            pupil sampling).

    Returns:
        ``(psf, window_energy)``: (S, size, size) in the wavefront's dtype, each
        slice summing to 1, and (S,) the fraction of each slice's energy that
        the window holds (by Parseval: the whole field carries sum |P|^2 / dx^2).
    """
    dtype, device = wavefront.dtype, wavefront.device
    cdtype = torch.complex64 if dtype == torch.float32 else torch.complex128
    r = wavefront.radius_mm
    s, n = wave_sampling(wavefront.pupil_mm, float(wavelengths_nm.min()), pitch_rad, size,
                         max_angle_rad, oversample)
    dx = wavefront.pupil_mm / n
    coord = (torch.arange(n, dtype=dtype, device=device) + 0.5 - n / 2) * dx  # mm, ascending
    Y, X = torch.meshgrid(coord, coord, indexing="ij")  # rows: y ascending
    rho = torch.hypot(X, Y)
    # Anti-aliased aperture: fraction of each cell inside the rim (linear ramp).
    amp = ((r - rho) / dx + 0.5).clamp(0, 1)
    if stiles_crawford:
        amp = amp * 10 ** (-STILES_CRAWFORD_RHO * rho.square() / 2)
    # Rim cells whose centre lies just outside take W from the rim point beside them.
    to_rim = (r / rho.clamp_min(1e-30)).clamp(max=1.0)
    W = torch.where(amp > 0, wavefront.evaluate(X * to_rim, Y * to_rim), 0.0)
    # Defocus delta adds -delta (x^2 + y^2 - r^2 / 2) / 2 µm (gradient -delta (x, y) mrad).
    defocus_shape = (rho.square() - r * r / 2) / 2

    m = size * s
    u = (torch.arange(m, dtype=dtype, device=device) - (m - 1) / 2) * (pitch_rad / s)  # rad, +x
    out = torch.empty((defocus.numel(), size, size), dtype=dtype, device=device)
    energy = torch.empty(defocus.numel(), dtype=dtype, device=device)
    pupil_energy = float(amp.square().sum()) / dx ** 2
    per_slice = 16 * (2 * n * n + 2 * m * n + m * m)  # complex128 bytes of one slice's temporaries
    chunk = max(1, memory_bytes // per_slice)
    for lam in wavelengths_nm.unique().tolist():
        lam_um = lam / 1000
        # Columns: exp(-i 2 pi u x / lambda) with u along +x. Rows run from +y at
        # the top (v = -u), which makes their matrix the conjugate: built once.
        Bu = torch.exp((-2j * math.pi / (lam_um * 1e-3)) * u[:, None] * coord[None, :]).to(cdtype)
        Bv = Bu.conj()
        cell = (pitch_rad / s / (lam_um * 1e-3)) ** 2  # frequency cell of one output sample
        slices = torch.nonzero(wavelengths_nm == lam).flatten()
        for c0 in range(0, slices.numel(), chunk):
            idx = slices[c0:c0 + chunk].to(device)
            d = defocus.to(device)[idx].to(dtype)
            phase = (2 * math.pi / lam_um) * (W - d[:, None, None] * defocus_shape)
            pupil = torch.polar(amp.expand_as(phase), phase).to(cdtype)
            field = Bv @ pupil @ Bu.T  # (c, m, m)
            inten = (field.real.square() + field.imag.square()).to(dtype)
            binned = inten.reshape(-1, size, s, size, s).sum(dim=(2, 4))
            total = binned.sum(dim=(-2, -1))
            out[idx] = binned / total[:, None, None]
            # Window sum times the frequency cell, over the field's energy (Parseval).
            energy[idx] = total * cell / pupil_energy
    return out, energy
