"""render(): an image with a depth map, seen through an eye or a camera.

The seed's method (PHYSICS.md "Layered depth blur") as three steps that
can also be called one by one: :func:`~vrtorch.rendering.plan.plan_render`
decides (layers, PSFs to request, convolution paths, what is skipped), the
PSFs come from the caller's :class:`~vrtorch.psf.PSFCache` or are built,
and :func:`~vrtorch.rendering.execute.execute` blurs and composites.
"""
from __future__ import annotations

import time

import torch
from torch import Tensor

from vrtorch.psf import PSFCache, PSFStack, as_wavefront
from vrtorch.rendering.execute import execute
from vrtorch.rendering.plan import RenderPlan, plan_render, stack_kernels
from vrtorch.rendering.report import RenderResult
from vrtorch.rendering.settings import DEFAULT_MEMORY_BYTES
from vrtorch.rendering.warp import WarpPlan, execute_warp

__all__ = ["render", "render_plan", "plan_psfs"]


def render(image: Tensor, depth_m: Tensor, optics, *, fov_deg: float, accommodation: float = 0.0,
           pupil_mm: float | None = None, layer_spacing: float | None = None,
           method: str | None = None, channels: str | None = None, quality: str = "default",
           assignment: str = "soft", generator: torch.Generator | None = None,
           memory_bytes: int = DEFAULT_MEMORY_BYTES, psf_cache: PSFCache | None = None) -> RenderResult:
    """Render what ``optics`` sees of a scene.

    Args:
        image: (B, C, H, W) linear light, float32 or float64, finite.
        depth_m: (B, 1, H, W) distance in metres, ``inf`` for sky; > 0.
        optics: ``Wavefront`` (an eye), ``ThinLens`` (a camera) or a prepared
            ``PSFStack`` whose proximities (equally spaced) are the layers
            (then ``pupil_mm``, ``layer_spacing``, ``method``, ``channels``
            and ``generator`` must be left out: the stack fixes them).
        fov_deg: horizontal field of view of the image, degrees.
        accommodation: diopters (>= 0) the eye focuses on top of its refraction.
        pupil_mm: render pupil (<= the measured one); default the measured one.
        layer_spacing: diopters between layers; default the spacing at which
            the blur-diameter step is 2 pixels (quality "default"), widened so
            that the scene's proximity range holds at most 16 layers.
        method: PSF method, ``"rays"`` (default) or ``"wave"``.
        channels: ``"mono"`` or ``"rgb"`` PSFs; default ``"rgb"`` (the eye's
            chromatic aberration) for a 3-channel image seen by an eye, else mono.
        quality: ``"draft"``, ``"default"`` or ``"high"``: layer spacing, rays,
            PSF crop energy, and how wide a PSF must be to be applied on a
            coarser grid (radius >= 32 px draft, >= 96 px default, never high);
            see ``QUALITY``. ``"reference"``: no layers or PSFs; the image is
            warped by its depth through each of ``REFERENCE.samples`` pupil
            samples, nearer over farther, and the views averaged
            (``vrtorch.rendering.warp``): the truth wherever it depends only
            on what the image shows, at a thousand times the others' cost;
            the report carries its sampling noise.
            ``layer_spacing``, ``method="wave"``, ``assignment="hard"`` and a
            ``PSFStack`` do not apply to it; ``psf_cache`` is not used.
        assignment: ``"soft"`` (two nearest layers, linear weights) or
            ``"hard"`` (nearest layer, the seed's method).
        generator: seeds the ray sampling; rendering itself is deterministic.
        memory_bytes: budget for one chunk of FFT spectra, bytes (>= 1; a tiny budget
            splits the FFTs into more chunks without changing a pixel).
        psf_cache: a :class:`~vrtorch.psf.PSFCache` to take PSF slices from and
            keep them in (across calls, scenes and focus settings); None builds
            them for this call only. Not used when gradients are tracked.

    Returns:
        ``RenderResult`` with ``.image`` (B, C, H, W), dtype and device of the
        input (which is never modified), and ``.report`` (the executed plan,
        with timings; ``print`` it).

    Differentiable with respect to ``image`` and to the eye's coefficients
    (planning is not: its choices are discrete; nor is quality "reference").
    """
    t_start = time.perf_counter()
    plan = plan_render(image, depth_m, optics, fov_deg=fov_deg, accommodation=accommodation,
                       pupil_mm=pupil_mm, layer_spacing=layer_spacing, method=method,
                       channels=channels, quality=quality, assignment=assignment,
                       generator=generator, memory_bytes=memory_bytes)
    return render_plan(plan, image, depth_m, optics, pupil_mm=pupil_mm, psf_cache=psf_cache,
                       t_start=t_start)


def render_plan(plan: RenderPlan, image: Tensor, depth_m: Tensor, optics, *,
                pupil_mm: float | None = None, psf_cache: PSFCache | None = None,
                t_start: float | None = None) -> RenderResult:
    """What :func:`render` does after planning: ``plan`` (from :func:`plan_render`
    with the same image, depth, optics and pupil) is carried out with PSFs from
    ``psf_cache`` or built. For callers that planned already (a batch job plans
    a focus sweep to build its shared PSFs first). ``t_start``: when the caller
    started, for the report's total time."""
    t_start = time.perf_counter() if t_start is None else t_start
    if isinstance(plan, WarpPlan):  # quality="reference": no PSFs, nothing cached
        return execute_warp(plan, image, depth_m, optics, pupil_mm=pupil_mm, t_start=t_start)
    t0 = time.perf_counter()
    psfs, from_cache = plan_psfs(plan, optics, pupil_mm, psf_cache)
    psf_seconds = time.perf_counter() - t0
    result = execute(plan, image, depth_m, psfs)
    report = result.report
    report.psf_seconds = psf_seconds
    report.psf_slices = (from_cache, len(plan.layers) - from_cache) if plan.psf_request else (0, 0)
    report.psf_cached = bool(plan.layers) and from_cache == len(plan.layers)
    report.total_seconds = time.perf_counter() - t_start
    return result


def plan_psfs(plan: RenderPlan, optics, pupil_mm: float | None = None,
              psf_cache: PSFCache | None = None):
    """The PSFs ``plan`` needs, as ``execute`` takes them, and how many slices
    came from ``psf_cache``.

    A prepared stack gives its own slices (cropped per slice); otherwise the
    plan's request is built, from the cache where one is given, or from the
    live optics when the coefficients require grad (no cache then).
    """
    if not plan.layers:
        return {}, 0
    if isinstance(optics, PSFStack):
        return stack_kernels(plan, optics), 0
    request = plan.psf_request
    wf = as_wavefront(optics, pupil_mm)
    if torch.is_grad_enabled() and wf.coefficients.requires_grad:
        return request.build(wf.to(dtype=getattr(torch, plan.dtype), device=plan.device)), 0
    if psf_cache is None:
        return request.build(), 0
    hits = psf_cache.hits
    stack = psf_cache.get(request)
    return stack, psf_cache.hits - hits
