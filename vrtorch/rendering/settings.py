"""Rendering settings: the named qualities and the constants of the method."""
from __future__ import annotations

from typing import NamedTuple

__all__ = ["Quality", "QUALITY", "RAYS_AT_PX", "Reference", "REFERENCE", "QUALITIES", "MAX_LAYERS", "JUMP_BLUR_PX",
           "DEFAULT_MEMORY_BYTES"]


class Quality(NamedTuple):
    step_px: float  # blur-diameter step between layers, pixels
    max_layers: int  # most layers over the scene's proximity range (default spacing)
    rays: int  # rays of a RAYS_AT_PX wide PSF slice; narrower slices keep its density
    crop_energy: float  # PSFs are cropped to this fraction of their energy
    lowres_radius: int | None  # PSFs of radius >= 2x this go on a coarser grid


# The layer cap bounds the cost on scenes with a wide range of depth; accuracy
# keeps improving with thinner layers (docs/benchmarks.md, "Error against
# layer spacing").
# Rays: the time-error front (docs/benchmarks.md, "Quality presets",
# scripts/bench_time_vs_error.py) found the image error the same to 0.1 dB
# from 10k to 4M rays on every scene (the blur averages the ray noise out), so
# the presets spend what keeps the PSF itself accurate: at default a 127 px
# slice within an L1 error of about 0.015 of its limit ("PSF stacks", part 2),
# high about 0.004, draft about 0.06.
# Rays where they reduce error: a slice narrower than RAYS_AT_PX gets the same
# rays per pixel of its window (psf_stack's rays_at_px), so its histogram noise
# and L1 error stay those of the wide slice, at a fraction of the rays.
RAYS_AT_PX = 127
QUALITY = {"draft": Quality(4.0, 8, 25_000, 0.995, 16),
           "default": Quality(2.0, 16, 100_000, 0.999, 48),
           "high": Quality(1.0, 32, 400_000, 0.9999, None)}


class Reference(NamedTuple):
    samples: int  # pupil samples (views) in all, over replicates and wavelength groups
    replicates: int  # independent sample sets, for the noise estimate


# quality="reference" is no layering but the pinhole image warped through every
# pupil sample (vrtorch/rendering/warp.py); docs/benchmarks.md, "quality='reference'".
REFERENCE = Reference(samples=4096, replicates=4)
QUALITIES = (*QUALITY, "reference")
MAX_LAYERS = 96
# Neighbouring pixels whose blur diameters (p |dP|) differ by more than this
# many pixels meet at a depth jump, where occlusion acts; across a continuous
# surface the blur changes far less from one pixel to the next.
JUMP_BLUR_PX = 1.0
DEFAULT_MEMORY_BYTES = 1 << 30  # budget for one chunk of FFT spectra
