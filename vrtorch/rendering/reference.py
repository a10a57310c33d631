"""render_reference(): slow and exact scattering, the yardstick of render().

Every pixel is scattered with the PSF at its own proximity (quantised to a
step far finer than render's layers, default 1/16 of a blur-diameter pixel),
with uncropped PSFs, no layers, no assignment weights, no fill and no
normalisation: ``out = sum_x I(x) PSF_{P(x)}(. - x)``. It models no
occlusion, so it is the truth for occlusion-free scenes only.
"""
from __future__ import annotations

import time

import torch
import torch.nn.functional as F
from torch import Tensor

from vrtorch.errors import ArgumentError, check_choice
from vrtorch.optics.camera import ThinLens
from vrtorch.optics.chromatic import default_channels
from vrtorch.psf import PSFStack, as_wavefront, psf_stack
from vrtorch.psf.stack import ARCMIN_RAD
from vrtorch.rendering.convolve import ConvJob, convolve_jobs
from vrtorch.rendering.inputs import (check_inputs, check_settings, pixel_arcmin_for, proximity_map,
                                     unscale, work_scale)
from vrtorch.rendering.report import RenderReport, RenderResult
from vrtorch.rendering.settings import DEFAULT_MEMORY_BYTES, QUALITY

__all__ = ["render_reference"]


def render_reference(image: Tensor, depth_m: Tensor, optics, *, fov_deg: float,
                     accommodation: float = 0.0, pupil_mm: float | None = None,
                     proximity_step: float | None = None, method: str = "rays",
                     channels: str | None = None, quality: str = "default",
                     generator: torch.Generator | None = None,
                     memory_bytes: int = DEFAULT_MEMORY_BYTES) -> RenderResult:
    """Reference rendering, same arguments and checks as :func:`vrtorch.render`
    (a PSFStack is not accepted: the reference needs a PSF at every pixel's
    proximity).

    ``proximity_step`` (diopters) quantises proximities; default 1/16 of the
    step whose blur-diameter change is one pixel. Proximity levels are
    convolved in groups whose masked frames fit ``memory_bytes``.

    Returns:
        ``RenderResult``: ``.image`` (B, C, H, W); ``.report`` with
        ``plan=None`` and ``reference`` (levels, step, PSF size).
    """
    t_start = time.perf_counter()
    check_inputs(image, depth_m)
    check_settings(quality, "soft", accommodation)
    check_choice("quality", quality, tuple(QUALITY))  # its rays: a layered quality's
    if isinstance(optics, PSFStack):
        raise ArgumentError("optics: render_reference needs a Wavefront or ThinLens (a PSF at "
                            "every pixel's own proximity), got a PSFStack")
    B, C, H, W = image.shape
    dtype = image.dtype
    pixel_arcmin = pixel_arcmin_for(fov_deg, W)
    prox = proximity_map(depth_m.to(dtype))
    wf = as_wavefront(optics, pupil_mm).to(dtype=dtype, device=image.device)
    is_eye = not isinstance(optics, ThinLens)
    if channels is None:
        channels = default_channels(C, chromatic_aberration=is_eye)
    step = proximity_step or pixel_arcmin * ARCMIN_RAD * 1e3 / wf.pupil_mm / 16
    q = torch.round(prox / step)
    levels = q.unique()
    if B == 0:
        return RenderResult(image.clone(), RenderReport(None, reference={"levels": 0, "step_d": step}))
    seed = 0 if generator is None else int(torch.randint(2 ** 31 - 1, (1,), generator=generator))
    stack = psf_stack(wf, (levels * step).tolist(), pixel_arcmin, accommodation=accommodation,
                      method=method, rays=QUALITY[quality].rays, channels=channels, seed=seed,
                      chromatic_aberration=is_eye)
    r = stack.size // 2
    mode = "reflect" if r < min(H, W) else "replicate"
    scale = work_scale(image)
    padded = F.pad(image / scale if scale != 1.0 else image, (r,) * 4, mode=mode)
    q_pad = F.pad(q, (r,) * 4, mode=mode)
    out = torch.zeros_like(padded)
    frame_bytes = padded[0].numel() * padded.element_size() * 4  # masked frame, its spectrum, result
    group = max(1, memory_bytes // frame_bytes)
    for b in range(B):
        present = [i for i, level in enumerate(levels.tolist()) if bool((q_pad[b] == level).any())]
        for g0 in range(0, len(present), group):
            jobs = []
            for i in present[g0:g0 + group]:
                mask = (q_pad[b] == levels[i]).to(dtype)
                kernel = stack.psf[i] if stack.psf.shape[1] == C else stack.psf[i].expand(C, -1, -1)
                jobs.append(ConvJob(padded[b] * mask, kernel, kernel_id=i))
            for job in convolve_jobs(jobs, memory_bytes=memory_bytes):
                out[b] += job.out
    report = RenderReport(None, total_seconds=time.perf_counter() - t_start,
                          reference={"levels": len(levels), "step_d": step, "psf_size": stack.size})
    return RenderResult(unscale(out[..., r:r + H, r:r + W], scale), report)
