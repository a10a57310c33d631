"""Numbers that describe an eye and its PSF stack (the CLI's summary.json)."""
from __future__ import annotations

import math

import torch

from vrtorch.optics.wavefront import Wavefront
from vrtorch.psf.stack import PSFStack, strehl_ratio

__all__ = ["encircled_radius", "psf_summary"]


def encircled_radius(stack: PSFStack, energy: float = 0.5) -> torch.Tensor:
    """(D, C) radius in arcmin of the smallest circle about each slice's centroid
    that holds ``energy`` of it (pixel centres; resolution one pixel)."""
    m = stack.moments()
    h, w = stack.psf.shape[-2:]
    x = (torch.arange(w, dtype=stack.dtype, device=stack.device) - w // 2) * stack.pixel_arcmin
    y = (h // 2 - torch.arange(h, dtype=stack.dtype, device=stack.device)) * stack.pixel_arcmin
    r = torch.hypot(x[None, None, None, :] - m["x"][..., None, None],
                    y[None, None, :, None] - m["y"][..., None, None]).flatten(-2)
    order = r.argsort(dim=-1)
    cum = stack.psf.flatten(-2).gather(-1, order).cumsum(-1)
    k = (cum < energy).sum(-1, keepdim=True).clamp(max=r.shape[-1] - 1)
    return r.gather(-1, order).gather(-1, k).squeeze(-1)


def psf_summary(stack: PSFStack, wavefront: Wavefront, reference: PSFStack | None = None) -> dict:
    """JSON-ready summary: RMS by order (µm), equivalent refraction (both
    formulas, the paraxial one first), and per depth the PSF widths (arcmin),
    centroid and Strehl ratio (from ``reference``, an aberration-free wave stack
    on the same grid, when given; else the Marechal estimate from the RMS of
    the effective wavefront at that depth, labelled as such)."""
    rx = wavefront.refraction()
    rh = wavefront.refraction(higher_order=True)
    m = stack.moments()
    ee50 = encircled_radius(stack, 0.5)
    strehl = strehl_ratio(stack, reference) if reference is not None else None
    lam_um = wavefront.wavelength_nm / 1000
    depths = []
    for d, p in enumerate(stack.proximities.tolist()):
        eff = wavefront.with_defocus(p - stack.accommodation)
        marechal = math.exp(-(2 * math.pi * eff.rms(2) / lam_um) ** 2)
        entry = {"proximity_d": p, "distance_m": (1 / p) if p > 0 else None,
                 "rms_radius_arcmin": m["rms_radius"][d].tolist(),
                 "ee50_radius_arcmin": ee50[d].tolist(),
                 "centroid_arcmin": [[x, y] for x, y in zip(m["x"][d].tolist(), m["y"][d].tolist())],
                 "strehl_marechal": marechal}
        if strehl is not None:
            entry["strehl"] = strehl[d].tolist()
        depths.append(entry)

    def refraction(r):
        return {"sphere_d": r.sphere, "cylinder_d": r.cylinder, "axis_deg": r.axis,
                "M": r.M, "J0": r.J0, "J45": r.J45, "method": r.method}

    return {
        "pupil_mm": wavefront.pupil_mm,
        "reference_wavelength_nm": wavefront.wavelength_nm,
        "rms_um": {"total": wavefront.rms(1), "without_tilt": wavefront.rms(2),
                   "higher_order": wavefront.rms(3),
                   "by_order": {str(n): v for n, v in wavefront.rms_by_order().items()}},
        "refraction": refraction(rx),
        "refraction_higher_order": refraction(rh),
        "pixel_arcmin": stack.pixel_arcmin,
        "accommodation_d": stack.accommodation,
        "channels": list(stack.channels),
        "psf_size_px": stack.size,
        "method": stack.meta.get("method"),
        "depths": depths,
    }
