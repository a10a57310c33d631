"""execute(): carry out a RenderPlan on an image with its PSFs.

In an image without depth jumps each layer is one crop of its weights times
the colour, and the blurred layers add. In an image with depth jumps the
occluders are slabs (the pixels between two layers, split between them as
twins), built near to far so each knows what nearer slabs hide: its
occlusion fill (within reach of the jumps), then its two twins' premultiplied
colour and coverage, each cropped to where it has any. All crops are
convolved in one batched call (``convolve_jobs``) and composited far to
near: a slab's twins add, and the slab goes 'over' what is behind it near
depth jumps and adds on continuous surfaces; colour and coverage accumulate
alike and the colour is divided by the coverage, so flat colour stays flat.
"""
from __future__ import annotations

import time

import torch
import torch.nn.functional as F
from torch import Tensor

from vrtorch.errors import ArgumentError, ShapeError
from vrtorch.psf.stack import PSFStack
from vrtorch.rendering.convolve import ConvJob, convolve_jobs, fft_shape, lowres_factor
from vrtorch.rendering.inputs import check_inputs, proximity_map, unscale, work_scale
from vrtorch.rendering.layers import (bounding_box, layer_census, layer_coordinate, layer_weight,
                                      occlusion_fill, occlusion_zone, slab_coordinate)
from vrtorch.rendering.plan import RenderPlan, request_kernels
from vrtorch.rendering.report import LayerReport, RenderReport, RenderResult

__all__ = ["execute", "execute_layers"]

def execute(plan: RenderPlan, image: Tensor, depth_m: Tensor, psfs) -> RenderResult:
    """Render ``image`` as ``plan`` decided.

    Args:
        plan: from :func:`~vrtorch.rendering.plan.plan_render` for this image
            and depth map (same shape, dtype and device).
        image: (B, C, H, W) linear light; depth_m: (B, 1, H, W) metres.
        psfs: the ``PSFStack`` that ``plan.psf_request`` gives (slice i is
            ``plan.layers[i]``), or ``{layer index: (C or 1, k, k) kernel}``.

    Returns:
        ``RenderResult``: image (B, C, H, W) in the input's dtype and device
        (the input is never modified) and the report of what was done.
    """
    t_start = time.perf_counter()
    check_inputs(image, depth_m)
    if tuple(image.shape) != tuple(plan.shape):
        raise ShapeError("image", f"{tuple(plan.shape)} (the plan's)", image.shape)
    if str(image.dtype).removeprefix("torch.") != plan.dtype or str(image.device) != plan.device:
        raise ArgumentError(f"image: expected the plan's dtype and device ({plan.dtype}, "
                            f"{plan.device}), got ({image.dtype}, {image.device})")
    return execute_layers(plan, image, proximity_map(depth_m.detach().to(image.dtype)), psfs, t_start)


def execute_layers(plan: RenderPlan, image: Tensor, prox: Tensor, psfs,
                   t_start: float | None = None) -> RenderResult:
    """:func:`execute` after its checks: ``prox`` is ``proximity_map`` of the
    depths, the image checked against the plan (``render`` checks a batch
    once, then executes each image). ``t_start``: when the caller started."""
    t_start = time.perf_counter() if t_start is None else t_start
    B, C, H, W = image.shape
    if B == 0:
        return RenderResult(image.clone(), RenderReport(plan, total_seconds=time.perf_counter() - t_start))
    kernels = request_kernels(plan, psfs) if isinstance(psfs, PSFStack) else dict(psfs)
    if set(kernels) != {layer.index for layer in plan.layers}:
        raise ArgumentError(f"psfs: expected kernels for layers {[l.index for l in plan.layers]}, "
                            f"got {sorted(kernels)}")
    kernels = {k: v.to(dtype=image.dtype, device=image.device) for k, v in kernels.items()}
    plan = plan.with_kernels(kernels)

    scale = work_scale(image)
    work = image / scale if scale != 1.0 else image

    t0 = time.perf_counter()
    soft = plan.assignment == "soft"
    margin, mode = plan.margin, plan.border
    padded = F.pad(work, (margin,) * 4, mode=mode) if margin else work
    present = [[layer.index for layer in plan.layers if b in layer.images] for b in range(B)]
    # Images wholly on one layer (planes) need no layer coordinates.
    whole = [not plan.occlusion[b] and len(present[b]) == 1 for b in range(B)]
    t_pad = None if all(whole) else layer_coordinate(prox, plan.anchor, plan.spacing)
    if t_pad is not None and margin:
        t_pad = F.pad(t_pad, (margin,) * 4, mode=mode)
    radius = {layer.index: layer.radius for layer in plan.layers}
    pc = plan.psf_channels
    hide_zones: list[Tensor | None] = []  # per image: weight of 'over' (None: layers add)
    jobs: list[ConvJob] = []
    where: list[tuple[int, int, int, tuple[int, int, int, int]]] = []  # (image, slab, layer, box)

    def add_job(b, s, k, premult, cover, origin, box=None):
        """Queue the convolution of one layer's share of (premultiplied colour,
        coverage) in ``box`` (default: where the coverage is, grown by the PSF)."""
        y0, y1, x0, x1 = box or bounding_box(cover > 0, radius[k])
        data = torch.cat([premult[:, y0:y1, x0:x1], cover[None, y0:y1, x0:x1]])
        # Colour channel c takes the kernel's channel c mod pc; the coverage, each channel's.
        jobs.append(ConvJob(data, kernels[k], kernel_id=k, fanout=pc))
        where.append((b, s, k, (origin[0] + y0, origin[0] + y1, origin[1] + x0, origin[1] + x1)))

    for b in range(B):
        if whole[b]:
            # The whole image on one layer (a plane on it): weight 1 everywhere, so
            # its coverage blurs to the kernel's sum wherever the image is, and only
            # the colour needs a convolution (_composite knows it by its channels).
            hide_zones.append(None)
            k = present[b][0]
            jobs.append(ConvJob(padded[b], kernels[k], kernel_id=k))
            where.append((b, k, k, (0, padded.shape[-2], 0, padded.shape[-1])))
            continue
        if not plan.occlusion[b]:
            # A continuous surface: its layers add, so each is one job with its weights.
            hide_zones.append(None)
            # A layer's weight is computed in its box only (grown by its PSF): where
            # it is in the image (the plan's census), and in the padded margins.
            Hp, Wp = t_pad.shape[-2:]
            boxes = _padded_boxes(plan, b, t_pad[b:b + 1], margin, soft)
            for k in present[b]:
                y0, y1, x0, x1 = boxes[k]
                r = radius[k]
                y0, y1, x0, x1 = max(0, y0 - r), min(Hp, y1 + r), max(0, x0 - r), min(Wp, x1 + r)
                w_r = layer_weight(t_pad[b, 0, y0:y1, x0:x1], k, soft)
                add_job(b, k, k, w_r * padded[b, :, y0:y1, x0:x1], w_r, (y0, x0), (0, y1 - y0, 0, x1 - x0))
            continue
        fill_zone, hide_zone = occlusion_zone(t_pad[b, 0], plan.jump_layers, 2 * margin + 1)
        hide_zones.append(hide_zone)
        hidden = torch.zeros_like(t_pad[b, 0])
        nearest_radius = 0
        slab, frac = slab_coordinate(t_pad[b, 0], soft)
        inner = slab[margin:margin + H, margin:margin + W]
        for s in reversed(torch.unique(inner).tolist()):  # near to far
            # The occluder is the slab (pixels with floor(t) = s), not the layer: a
            # surface split between layers s and s + 1 must neither hide nor be
            # filled behind its own twin (that made blurred occluders too opaque by
            # w a (1 - a), issue 9). 'hidden' accumulates nearer slabs.
            s = int(s)
            own = (slab == s).to(image.dtype)
            twins = [s] + ([s + 1] if bool((frac * own > 0).any()) else [])  # its layers
            r_s = max(radius[k] for k in twins)
            fill = r_s + nearest_radius
            # Everything happens in the slab's box, grown by its fill band and its
            # PSF: nothing outside can receive any of its light.
            ry0, ry1, rx0, rx1 = bounding_box(own > 0, fill + r_s)
            region = (slice(ry0, ry1), slice(rx0, rx1))
            own_r = own[region]
            # The share of layer s + 1 rides along as a colour channel, so the fill
            # behind nearer slabs carries the local depth fraction too.
            data = torch.cat([padded[b][(slice(None), *region)], frac[region][None]])
            premult, cover = occlusion_fill(data, own_r, hidden[region] * fill_zone[region], fill,
                                            1 - hidden[region])
            hidden[region] += own_r
            nearest_radius = max(nearest_radius, r_s)
            upper = premult[C] / cover.clamp_min(torch.finfo(image.dtype).tiny)
            for k in twins:
                share = upper if k == s + 1 else 1 - upper
                add_job(b, s, k, premult[:C] * share, cover * share, (ry0, rx0))
    layer_seconds = time.perf_counter() - t0

    t0 = time.perf_counter()
    convolve_jobs(jobs, memory_bytes=plan.memory_bytes, lowres_radius=plan.lowres_radius)
    convolve_seconds = time.perf_counter() - t0

    t0 = time.perf_counter()
    images, covers = [], []
    for colour, cover in _composite(jobs, where, hide_zones, padded, pc, C, margin):
        # Accumulated coverage is 1 for opaque content; short of it (PSF crops, thin
        # fill bands) would darken, above it (layers added on smooth surfaces) would
        # brighten. Dividing by it removes both; its minimum is reported.
        images.append(colour / cover.clamp_min(1e-6))
        covers.append(cover.detach().amin())
    lobe = _negative_lobe(jobs, C, scale)
    min_cover = float(torch.stack(covers).min())
    out = torch.stack(images)
    if float(image.detach().min()) >= 0:
        # Light is not negative: FFT rounding's tiny negative lobes (measured
        # and reported as negative_lobe) are clamped away.
        out = out.clamp_min(0)
    if scale > 1.0:
        # The output is a weighted mean of input values, but rounding can carry one an
        # ulp past the input's range; at the dtype's largest value that ulp would be
        # inf, so it is held at the largest finite value.
        top = torch.finfo(image.dtype).max / scale
        out = out.clamp(-top, top)
    out = unscale(out, scale)
    composite_seconds = time.perf_counter() - t0

    report = RenderReport(plan, layers=_layer_reports(plan, jobs, where),
                          layer_seconds=layer_seconds, convolve_seconds=convolve_seconds,
                          composite_seconds=composite_seconds,
                          total_seconds=time.perf_counter() - t_start, min_coverage=min_cover,
                          negative_lobe=lobe)
    if min_cover < 0.98:
        report.notes.append(f"coverage fell to {min_cover:.3f} somewhere and was normalised")
    return RenderResult(out, report)


def _padded_boxes(plan: RenderPlan, b: int, t_pad: Tensor, margin: int, soft: bool) -> dict:
    """``{layer: (y0, y1, x0, x1)}`` of image b's layers in the padded frame
    (1, 1, Hp, Wp): the plan's boxes (the image's census) shifted by the
    margin, joined with a census of the four margin strips, which hold
    mirrored or repeated pixels of the image: what a census of the whole
    padded frame gives, over a fraction of its pixels."""
    boxes = {}
    for layer in plan.layers:
        if b in layer.images:
            y0, y1, x0, x1 = layer.boxes[layer.images.index(b)]
            boxes[layer.index] = (y0 + margin, y1 + margin, x0 + margin, x1 + margin)
    if margin == 0:
        return boxes
    Hp, Wp = t_pad.shape[-2:]
    strips = ((0, 0, t_pad[..., :margin, :]), (Hp - margin, 0, t_pad[..., Hp - margin:, :]),
              (0, 0, t_pad[..., :, :margin]), (0, Wp - margin, t_pad[..., :, Wp - margin:]))
    for oy, ox, strip in strips:
        ks, _, found = layer_census(strip, soft, pixels=False)
        for k, (y0, y1, x0, x1) in zip(ks, found[0].tolist()):
            if y0 >= 0:
                a0, a1, c0, c1 = boxes.get(k, (Hp, 0, Wp, 0))
                boxes[k] = (min(a0, y0 + oy), max(a1, y1 + oy), min(c0, x0 + ox), max(c1, x1 + ox))
    return boxes


def _composite(jobs, where, hide_zones, padded, pc: int, C: int,
               margin: int) -> list[tuple[Tensor, Tensor]]:
    """Far-to-near compositing of the convolved crops: per image, (colour,
    coverage) in the image's window (the padded frame less ``margin``).

    In images without depth jumps every crop adds. Elsewhere a slab's twins
    (its shares of two layers) add on the union of their boxes, and the slab
    goes 'over' what is behind it, weighted by the hide zone (1 near depth
    jumps, falling to 0 on continuous surfaces, where it adds). An image on one
    layer is its one job's colour (only C channels convolved), and its coverage
    the kernel's sums, (pc, 1, 1)."""
    H, W = padded.shape[-2] - 2 * margin, padded.shape[-1] - 2 * margin
    window = (slice(None), slice(margin, margin + H), slice(margin, margin + W))
    per_image: dict[int, dict[int, list]] = {}
    for job, (b, s, _, box) in zip(jobs, where):
        per_image.setdefault(b, {}).setdefault(s, []).append((job, box))
    done = []
    for b in range(padded.shape[0]):
        slabs = per_image.get(b, {})
        parts = next(iter(slabs.values()), [])
        if len(slabs) == 1 and len(parts) == 1 and parts[0][0].out.shape[0] == C:
            job = parts[0][0]
            done.append((job.out[window], job.kernel.sum(dim=(-2, -1)).clamp(0, 1)[:, None, None]))
            continue
        out = padded.new_zeros(padded.shape[1:])
        cover_all = padded.new_zeros((pc,) + padded.shape[-2:])
        for _, parts in sorted(slabs.items()):  # far (small s) first
            if hide_zones[b] is None:  # continuous surfaces: layers add
                for job, (y0, y1, x0, x1) in parts:
                    box = (slice(None), slice(y0, y1), slice(x0, x1))
                    out[box] = out[box] + job.out[:C]
                    cover_all[box] = cover_all[box] + job.out[C:].clamp(0, 1)
                continue
            y0, x0 = min(box[0] for _, box in parts), min(box[2] for _, box in parts)
            y1, x1 = max(box[1] for _, box in parts), max(box[3] for _, box in parts)
            colour = out.new_zeros((C, y1 - y0, x1 - x0))
            alpha = out.new_zeros((pc, y1 - y0, x1 - x0))
            for job, (py0, py1, px0, px1) in parts:
                sub = (slice(None), slice(py0 - y0, py1 - y0), slice(px0 - x0, px1 - x0))
                colour[sub] = colour[sub] + job.out[:C]
                alpha[sub] = alpha[sub] + job.out[C:].clamp(0, 1)
            # Twins blurred differently can sum above 1 on a continuous surface (the
            # normalisation handles that); as an occluder a slab hides at most all.
            keep = 1 - alpha.clamp(max=1) * hide_zones[b][y0:y1, x0:x1]
            box = (slice(None), slice(y0, y1), slice(x0, x1))
            out[box] = colour + keep * out[box].clone()
            cover_all[box] = alpha + keep * cover_all[box].clone()
        done.append((out[window], cover_all[window]))
    return done


def _negative_lobe(jobs, C: int, scale: float) -> float:
    """The most negative convolved value, 0 if there is none: colour in the image's
    units (the work image is the image / ``scale``), coverage as a fraction.
    Convolution with a non-negative PSF has none; FFT rounding leaves some of
    order eps times the largest value, which compositing clamps (coverage) and
    the output clamps (colour, for non-negative input)."""
    if not jobs:
        return 0.0
    # A whole-image job convolves colour only (its coverage is its kernel's exact sums).
    mins = torch.stack([job.out[:C].detach().amin() * scale for job in jobs]
                       + [job.out[C:].detach().amin() for job in jobs if job.out.shape[0] > C])
    return min(0.0, float(mins.min()))


def _layer_reports(plan: RenderPlan, jobs, where) -> list[LayerReport]:
    """Per layer, near first: what it cost and which crops it convolved."""
    by_layer = {layer.index: LayerReport(layer.index, layer.proximity, layer.pixels, layer.psf_size,
                                         layer.path, 0.0) for layer in plan.layers}
    for job, (b, _, k, box) in zip(jobs, where):
        entry = by_layer[k]
        entry.seconds += job.seconds
        entry.path = job.path
        entry.images.append(b)
        entry.boxes.append(box)
        if job.path.startswith("fft"):
            r = entry.psf_size // 2
            entry.fft_shapes.append(fft_shape(box[1] - box[0], box[3] - box[2], r,
                                              lowres_factor(r, plan.lowres_radius)))
    return [by_layer[layer.index] for layer in reversed(plan.layers)]
