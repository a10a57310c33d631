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

from vrtorch.errors import ArgumentError
from vrtorch.psf import PSFCache, PSFStack, as_wavefront, build_requests
from vrtorch.psf.build import PSFTooWideError
from vrtorch.rendering.execute import execute, execute_layers
from vrtorch.rendering.inputs import check_inputs, check_settings, proximity_map
from vrtorch.rendering.plan import RenderPlan, plan_layers, plan_render, stack_kernels, with_fov
from vrtorch.rendering.report import RenderResult
from vrtorch.rendering.settings import DEFAULT_MEMORY_BYTES
from vrtorch.rendering.warp import WarpPlan, execute_warp

__all__ = ["render", "render_plan", "plan_psfs", "plan_psfs_many"]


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
            and ``generator`` must be left out: the stack fixes them); or a
            sequence of B of them, one per image: each image is planned
            and rendered as it would be alone, and the PSFs of all its
            eyes are built in one batched call (``build_requests``).
        fov_deg: horizontal field of view of the image, degrees.
        accommodation: diopters (>= 0) the eye focuses on top of its refraction
            (with one optics per image, also one number per image).
        pupil_mm: render pupil (<= the measured one); default the measured one.
        layer_spacing: diopters between layers; default the spacing at which
            the blur-diameter step is 2 pixels (quality "default"), widened so
            that the scene's proximity range holds at most 16 layers.
        method: PSF method, ``"rays"`` (default) or ``"wave"``.
        channels: ``"mono"`` or ``"rgb"`` PSFs; default ``"rgb"`` (the eye's
            chromatic aberration) for a 3-channel image seen by an eye, else mono.
        quality: ``"draft"``, ``"default"`` or ``"high"``: layer spacing, rays
            (25k, 100k, 400k for a 127 px PSF slice; a narrower slice keeps
            that density over its own window, ``RAYS_AT_PX``), PSF crop
            energy, and how wide a PSF must be to be applied on a coarser grid
            (radius >= 32 px draft, >= 96 px default, never high); see
            ``QUALITY``. ``"reference"``: no layers or PSFs; the image is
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
        with timings; ``print`` it), a list of one per image when ``optics``
        is a sequence.

    Differentiable with respect to ``image`` and to the eye's coefficients
    (planning is not: its choices are discrete; nor is quality "reference").
    """
    t_start = time.perf_counter()
    settings = dict(fov_deg=fov_deg, accommodation=accommodation, pupil_mm=pupil_mm,
                    layer_spacing=layer_spacing, method=method, channels=channels, quality=quality,
                    assignment=assignment, generator=generator, memory_bytes=memory_bytes)
    if isinstance(optics, (list, tuple)):
        return _render_each(image, depth_m, list(optics), settings, psf_cache, t_start)
    plan = plan_render(image, depth_m, optics, **settings, psf_bounds=False)
    return render_plan(plan, image, depth_m, optics, pupil_mm=pupil_mm, psf_cache=psf_cache,
                       t_start=t_start)


def _render_each(image: Tensor, depth_m: Tensor, optics: list, settings: dict,
                 psf_cache: PSFCache | None, t_start: float) -> RenderResult:
    """One eye per image: each image planned and executed alone, the PSFs of
    all of them built together."""
    check_inputs(image, depth_m)
    B = image.shape[0]
    if len(optics) != B:
        raise ArgumentError(f"optics: expected one optics per image ({B}), got {len(optics)}")
    if B == 0:
        return RenderResult(image.clone(), [])
    focus = settings.pop("accommodation")
    focus = list(focus) if isinstance(focus, (list, tuple)) else [focus] * B
    if len(focus) != B:
        raise ArgumentError(f"accommodation: expected one number for all images or one per image "
                            f"({B}), got {len(focus)}")
    generator = settings.pop("generator")
    # One ray seed for the batch, as a render through one optics draws.
    draw = None if generator is None else int(torch.randint(2 ** 62, (1,), generator=generator))

    def seeded():
        return None if draw is None else torch.Generator().manual_seed(draw)

    if settings["quality"] == "reference":  # no PSFs to share: each image warped alone
        done = [execute_warp(plan_render(image[b:b + 1], depth_m[b:b + 1], optics[b], accommodation=focus[b],
                                         generator=seeded(), **settings),
                             image[b:b + 1], depth_m[b:b + 1], optics[b], pupil_mm=settings["pupil_mm"],
                             t_start=t_start)
                for b in range(B)]
        return RenderResult(torch.cat([r.image for r in done]), [r.report for r in done])
    # The batch's inputs are checked once (above) and their proximities taken once.
    for b in range(B):
        check_settings(settings["quality"], settings["assignment"], focus[b])
    prox = proximity_map(depth_m.detach().to(image.dtype))
    plans = [plan_layers(image[b:b + 1], prox[b:b + 1], optics[b], accommodation=focus[b], generator=seeded(),
                         **settings, psf_bounds=False)
             for b in range(B)]
    t0 = time.perf_counter()
    built = plan_psfs_many(plans, optics, settings["pupil_mm"], psf_cache)
    psf_seconds = (time.perf_counter() - t0) / B
    images, reports = [], []
    for b, (plan, (psfs, from_cache)) in enumerate(zip(plans, built)):
        result = execute_layers(plan, image[b:b + 1], prox[b:b + 1], psfs)
        _account(result.report, plan, psf_seconds, from_cache, t_start)
        images.append(result.image)
        reports.append(result.report)
    return RenderResult(torch.cat(images), reports)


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
    _account(result.report, plan, psf_seconds, from_cache, t_start)
    return result


def _account(report, plan: RenderPlan, psf_seconds: float, from_cache: int, t_start: float) -> None:
    """The PSF phase's share of an executed render's report."""
    report.psf_seconds = psf_seconds
    report.psf_slices = (from_cache, len(plan.layers) - from_cache) if plan.psf_request else (0, 0)
    report.psf_cached = bool(plan.layers) and from_cache == len(plan.layers)
    report.total_seconds = time.perf_counter() - t_start


def plan_psfs(plan: RenderPlan, optics, pupil_mm: float | None = None,
              psf_cache: PSFCache | None = None):
    """The PSFs ``plan`` needs, as ``execute`` takes them, and how many slices
    came from ``psf_cache``.

    A prepared stack gives its own slices (cropped per slice); otherwise the
    plan's request is built, from the cache where one is given, or from the
    live optics when the coefficients require grad (no cache then).
    """
    return plan_psfs_many([plan], [optics], pupil_mm, psf_cache)[0]


def plan_psfs_many(plans, optics, pupil_mm: float | None = None,
                   psf_cache: PSFCache | None = None) -> list:
    """:func:`plan_psfs` for several plans, each with its own optics: the
    requests to build (or take from ``psf_cache``) go together, so many eyes
    share their ray sampling and slope evaluation."""
    out: list = [None] * len(plans)
    pending = []
    for i, (plan, o) in enumerate(zip(plans, optics)):
        if not plan.layers:
            out[i] = ({}, 0)
        elif isinstance(o, PSFStack):
            out[i] = (stack_kernels(plan, o), 0)
        else:
            wf = as_wavefront(o, pupil_mm)
            if torch.is_grad_enabled() and wf.coefficients.requires_grad:
                live = wf.to(dtype=getattr(torch, plan.dtype), device=plan.device)
                out[i] = (plan.psf_request.build(live), 0)
            else:
                pending.append(i)
    requests = [plans[i].psf_request for i in pending]
    try:
        found = build_requests(requests) if psf_cache is None else psf_cache.lookup_many(requests)
    except PSFTooWideError as e:  # plans made without their PSFs' bounds meet it here
        _, _, _, W = plans[pending[0]].shape
        raise with_fov(e, W, plans[pending[0]].pixel_arcmin) from None
    for i, f in zip(pending, found):
        out[i] = (f, 0) if psf_cache is None else f
    return out
