"""Longitudinal chromatic aberration and spectral weights of colour channels.

LCA: Thibos et al. 1992 "chromatic eye", ``R(lambda) = 1.68524 -
0.63346 / (lambda_um - 0.21410)`` diopters. Rendering at wavelength lambda
adds ``R(lambda) - R(lambda_ref)`` to the eye's refraction M.

Channel weights (Watson 2015): ``w_c(lambda) = S_c(lambda) V(lambda)``, with
``S_c`` a display's primary spectra and ``V`` the CIE 1924 photopic luminous
efficiency, both from colour-science.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from vrtorch._colour import import_colour
from vrtorch.errors import OpticsError

__all__ = ["lca_diopters", "channel_weights", "DEFAULT_DISPLAY", "DEFAULT_WAVELENGTHS_NM"]

DEFAULT_DISPLAY = "Typical CRT Brainard 1997"
# 400..700 nm every 20 nm: the visible band where V(lambda) and the primaries matter.
DEFAULT_WAVELENGTHS_NM = tuple(range(400, 701, 20))


def lca_diopters(wavelength_nm) -> np.ndarray | float:
    """Chromatic difference of refraction R(lambda) in diopters (0 at 589 nm,
    negative, i.e. more myopic, for short wavelengths)."""
    lam = np.asarray(wavelength_nm, dtype=np.float64) / 1000.0
    out = 1.68524 - 0.63346 / (lam - 0.21410)
    return float(out) if out.ndim == 0 else out


@lru_cache(maxsize=8)
def _spectra(display: str):
    colour = import_colour()
    SDS_LEFS_PHOTOPIC = colour.colorimetry.SDS_LEFS_PHOTOPIC
    try:
        primaries = colour.MSDS_DISPLAY_PRIMARIES[display]
    except KeyError:
        raise OpticsError(f"display: expected one of {sorted(colour.MSDS_DISPLAY_PRIMARIES)}, "
                          f"got {display!r}") from None
    return primaries, SDS_LEFS_PHOTOPIC["CIE 1924 Photopic Standard Observer"]


def _sample(sd, wavelengths_nm: np.ndarray) -> np.ndarray:
    """Linear interpolation of a colour-science (multi-)spectral distribution, 0 outside."""
    wl = np.asarray(sd.wavelengths, dtype=np.float64)
    values = np.asarray(sd.values, dtype=np.float64).reshape(len(wl), -1)
    return np.stack([np.interp(wavelengths_nm, wl, values[:, k], left=0.0, right=0.0)
                     for k in range(values.shape[1])], axis=-1)


def channel_weights(channels: str, wavelengths_nm, display: str = DEFAULT_DISPLAY) -> np.ndarray:
    """Weights ``(C, L)`` that turn L spectral PSFs into C channel PSFs; each row sums to 1.

    ``channels="mono"``: luminance, ``w(lambda) = V(lambda)`` (a single
    wavelength gets weight 1). ``channels="rgb"``: ``S_c(lambda) V(lambda)``.
    """
    lam = np.asarray(wavelengths_nm, dtype=np.float64).reshape(-1)
    if channels not in ("mono", "rgb"):
        raise OpticsError(f"channels: expected 'mono' or 'rgb', got {channels!r}")
    if channels == "mono" and lam.size == 1:
        return np.ones((1, 1))  # monochromatic: no spectra needed (and no colour import)
    primaries, V = _spectra(display)
    w = _sample(V, lam).T if channels == "mono" else (_sample(primaries, lam) * _sample(V, lam)).T
    sums = w.sum(axis=1, keepdims=True)
    if np.any(sums <= 0):
        raise OpticsError(f"wavelengths_nm: the {channels} channels get no weight at "
                          f"{lam.tolist()} nm (expected wavelengths within 380-780 nm)")
    return w / sums
