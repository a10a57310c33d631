"""Checks and conversions of render's inputs, shared by render, plan_render,
execute and render_reference."""
from __future__ import annotations

import math

import torch
from torch import Tensor

from vrtorch.errors import ArgumentError, ShapeError, all_finite, check_choice, check_range, check_shape
from vrtorch.psf.stack import ARCMIN_RAD
from vrtorch.rendering.settings import QUALITIES
from vrtorch.scenes import MAX_FOV_DEG

__all__ = ["check_inputs", "check_settings", "pixel_arcmin_for", "fov_for_pitch", "proximity_map", "work_scale",
           "unscale"]

# Outside this range of peak magnitudes the image is rendered at a power-of-two
# scale (exact) and the output scaled back: above it, sums in the FFTs could
# overflow; below it, products with small PSF weights would fall into the
# subnormal range and lose bits.
SAFE_RANGE = {torch.float32: (2.0 ** -60, 2.0 ** 60), torch.float64: (2.0 ** -900, 2.0 ** 900)}


def pixel_arcmin_for(fov_deg: float, width_px: int) -> float:
    """Angular pitch at the image centre, ``2 tan(fov / 2) / W`` rad, in arcmin (PHYSICS.md)."""
    fov = check_range("fov_deg", fov_deg, 0.0, MAX_FOV_DEG, "degrees", error=ArgumentError, low_open=True)
    return 2 * math.tan(math.radians(fov) / 2) / width_px / ARCMIN_RAD


def fov_for_pitch(pixel_arcmin: float, width_px: int) -> float:
    """The horizontal field (degrees) at which ``width_px`` pixels have ``pixel_arcmin`` pitch
    (the inverse of :func:`pixel_arcmin_for`)."""
    return math.degrees(2 * math.atan(width_px * pixel_arcmin * ARCMIN_RAD / 2))


def proximity_map(depth_m: Tensor) -> Tensor:
    """Diopters ``1 / z`` (``inf`` -> 0) after checking that every depth is > 0, not
    NaN, and not so small that ``1 / z`` overflows the dtype (below ``1 / max``)."""
    prox = 1.0 / depth_m
    if depth_m.numel() == 0 or (bool(depth_m.amin() > 0) and bool(torch.isfinite(prox.amax()))):
        return prox  # two reductions (NaN fails both) instead of three masks
    bad = torch.isnan(depth_m) | (depth_m <= 0) | torch.isinf(prox)
    if bool(bad.any()):
        b, _, y, x = (int(v) for v in torch.nonzero(bad)[0])
        smallest = 1 / torch.finfo(depth_m.dtype).max
        raise ArgumentError(f"depth_m: expected depths > 0 m (inf for sky), got {int(bad.sum())} "
                            f"pixels that are zero, negative, NaN or below {smallest:.3g} m (where 1/z "
                            f"overflows {str(depth_m.dtype).removeprefix('torch.')}; first at image {b}, "
                            f"row {y}, column {x}: {float(depth_m[b, 0, y, x]):g})")
    return prox


def check_inputs(image: Tensor, depth_m: Tensor) -> None:
    """image (B, C, H, W) and depth_m (B, 1, H, W), float32 or float64, with
    C, H, W >= 1 and a finite image; ``ShapeError`` or ``ArgumentError`` otherwise."""
    for name, t in (("image", image), ("depth_m", depth_m)):
        if not isinstance(t, Tensor):
            raise ArgumentError(f"{name}: expected a torch tensor, got {type(t).__name__}")
    dims = check_shape("image", image, "B C H W")
    check_shape("depth_m", depth_m, f"{dims['B']} 1 {dims['H']} {dims['W']}")
    if min(dims["C"], dims["H"], dims["W"]) < 1:
        raise ShapeError("image", "(B, C, H, W) with C, H, W >= 1", image.shape)
    for name, t in (("image", image), ("depth_m", depth_m)):
        if t.dtype not in (torch.float32, torch.float64):
            raise ArgumentError(f"{name}: expected float32 or float64 (linear light; convert integer "
                                f"images with vrtorch.io.read_image or .float() / 255), got {t.dtype}")
    if image.device != depth_m.device:
        raise ArgumentError(f"depth_m: expected the image's device {image.device}, got {depth_m.device}")
    if all_finite(image):
        return
    bad = ~torch.isfinite(image.detach())
    if bool(bad.any()):
        b, c, y, x = (int(v) for v in torch.nonzero(bad)[0])
        raise ArgumentError(f"image: expected finite values (linear light), got {int(bad.sum())} "
                            f"NaN or infinite (first at image {b}, channel {c}, row {y}, column {x}: "
                            f"{float(image[b, c, y, x])})")


def check_settings(quality: str, assignment: str, accommodation: float) -> None:
    check_choice("quality", quality, QUALITIES)
    check_choice("assignment", assignment, ("soft", "hard"))
    check_range("accommodation", accommodation, 0.0, 30.0, "D", error=ArgumentError)


def work_scale(image: Tensor) -> float:
    """The power of two ``s`` to render ``image / s`` at (exactly): 1 within
    ``SAFE_RANGE``, else ``2^(e - 1)`` for a peak ``m 2^e`` (``math.frexp``,
    exact), so the work image peaks in [1, 2); ``2^(e - 1)`` is finite in the
    image's dtype where ``2^e`` may not be (float32's largest value is just
    under 2^128)."""
    peak = max(abs(float(v)) for v in torch.aminmax(image.detach())) if image.numel() else 0.0
    low, high = SAFE_RANGE[image.dtype]
    return 2.0 ** (math.frexp(peak)[1] - 1) if peak > high or 0 < peak < low else 1.0


def unscale(out: Tensor, scale: float) -> Tensor:
    """``out`` back in the image's units (``out * scale``, exact unless it overflows
    or goes subnormal)."""
    return out * scale if scale != 1.0 else out
