"""Depth layers at constant dioptric spacing, pixel assignment and occlusion fill.

Layer k sits at proximity ``anchor + k * spacing``; the anchor is the eye's far
point under its accommodation, so in-focus content falls exactly on a layer.
A pixel at proximity P has layer coordinate ``t = (P - anchor) / spacing``:
soft assignment gives layers floor(t) and floor(t) + 1 linear weights (no
banding), hard assignment gives round(t) weight 1 (the seed's method).

The two layers a pixel is split between are "twins": two parts of one
surface, blurred with the two PSFs that bracket its depth. For occlusion they
are one occluder, so the unit of fill and compositing is the slab (all pixels
with ``floor(t) = s``), whose lower twin goes to layer s and upper twin to
layer s + 1 (``slab_coordinate``).
"""
from __future__ import annotations

import kornia
import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = ["layer_coordinate", "layer_weight", "layer_census", "slab_coordinate", "occlusion_fill",
           "bounding_box", "occlusion_zone"]


# Occlusion fill (push-pull): normalised averages at scales 4, 8, 16, ... px up to the
# band radius; a scale is trusted fully where the layer's own pixels make up at
# least FILL_SUPPORT of its window. Measured on the layered truth scenes
# (scripts/bench_occlusion.py): 0.5-1 dB better near edges than one average of
# the band's width, and better than the seed's Gaussian fill.
FILL_SCALES_PX = (4, 2)  # finest scale, ratio between scales
FILL_SUPPORT = 0.3


def layer_coordinate(proximity: Tensor, anchor: float, spacing: float) -> Tensor:
    """``t = (P - anchor) / spacing``, same shape as ``proximity``."""
    return (proximity - anchor) / spacing


def layer_census(t: Tensor, soft: bool, *, pixels: bool = True) -> tuple[list[int], Tensor | None, Tensor]:
    """Which layers receive weight, how much, and where, in one pass.

    Args:
        t: (B, 1, H, W) layer coordinates.

    Returns:
        ``(ks, pixels, boxes)``: the used layer indices, ascending; (B, n)
        the summed weight of each in each image; (B, n, 4) the box
        ``(y0, y1, x0, x1)`` of its weighted pixels (``-1`` where it has none).
        ``pixels=False`` leaves the sums out (None): boxes only.
        Soft layer k receives ``1 - (t - k)`` from pixels with floor(t) = k and
        ``t - (k - 1)`` from those with floor(t) = k - 1 (only where t > k - 1).
    """
    B, _, H, W = t.shape
    base = torch.floor(t) if soft else torch.round(t)
    k0, k1 = (int(v) for v in torch.aminmax(base))
    if k0 == k1 and not (soft and bool((t > base).any())):
        # Every pixel wholly on layer k0 (a plane on a layer, as a training pair's):
        # what the general count below gives, without its passes over the pixels.
        sums = torch.full((B, 1), float(H * W), dtype=t.dtype, device=t.device) if pixels else None
        return [k0], sums, torch.tensor([0, H, 0, W], device=t.device).expand(B, 1, 4)
    n = k1 - k0 + 2  # layers k0 .. k1 + 1 (the upper twin of the top floor)
    frac = t - base
    # One pass per layer over the pixels: layer k holds the pixels whose floor is k,
    # and for soft layers the upper twins of those whose floor is k - 1. A max over a
    # uint8 view reduces rows 8x faster than ``any``. For a tilted 512 x 512 plane on 8
    # layers (2 threads) this takes 2.1 ms, scatters into (layer, row) and (layer,
    # column) bins 5 ms.
    idx = (base - k0).to(torch.uint8 if n < 256 else torch.int32)
    up = frac > 0 if soft else None
    sums, in_row, in_col = [], [], []
    below, lifted = None, None  # the floors of layer k - 1, and their fractions' sum
    for j in range(n):
        floor = idx == j
        here = floor if below is None or up is None else floor | (below & up)
        if pixels:
            count = floor.sum((1, 2, 3)).to(t.dtype)
            if soft:  # 1 - frac from its floors, frac from those below
                own = (frac * floor).sum((1, 2, 3))
                sums.append(count - own + (0 if lifted is None else lifted))
                lifted = own
            else:
                sums.append(count)
        rows_cols = here.view(torch.uint8)[:, 0]
        in_row.append(rows_cols.amax(-1))  # (B, H)
        in_col.append(rows_cols.amax(-2))  # (B, W)
        below = floor
    in_row, in_col = torch.stack(in_row, 1) > 0, torch.stack(in_col, 1) > 0  # (B, n, H), (B, n, W)
    # First and last row (column) holding the layer: argmax gives the first maximum.
    boxes = torch.stack([in_row.int().argmax(-1), H - in_row.flip(-1).int().argmax(-1),
                         in_col.int().argmax(-1), W - in_col.flip(-1).int().argmax(-1)], dim=-1)
    present = in_row.any(-1)  # (B, n)
    used = torch.nonzero(present.any(0)).flatten()
    boxes = torch.where(present[:, used, None], boxes[:, used], -1)
    return [k0 + int(i) for i in used.tolist()], torch.stack(sums, 1)[:, used] if pixels else None, boxes


def layer_weight(t: Tensor, k: int, soft: bool) -> Tensor:
    """Weight of layer k at every pixel: ``max(0, 1 - |t - k|)`` (soft) or
    ``round(t) == k`` (hard). Weights of all layers sum to 1 at every pixel."""
    if soft:
        return (1 - (t - k).abs()).clamp_min(0)
    return (torch.round(t) == k).to(t.dtype)


def slab_coordinate(t: Tensor, soft: bool) -> tuple[Tensor, Tensor]:
    """``(slab, fraction)`` of every pixel: soft, ``floor(t)`` and ``t - floor(t)``
    (weight ``1 - fraction`` on layer ``slab``, ``fraction`` on ``slab + 1``,
    as ``layer_weight``); hard, ``round(t)`` and 0."""
    if soft:
        slab = torch.floor(t)
        return slab, t - slab
    return torch.round(t), torch.zeros_like(t)


def bounding_box(mask: Tensor, margin: int) -> tuple[int, int, int, int] | None:
    """``(y0, y1, x0, x1)`` of the non-zero pixels of a (H, W) mask grown by
    ``margin`` and clipped to the mask; None if the mask is empty."""
    rows = torch.nonzero(mask.any(dim=1)).flatten()
    if rows.numel() == 0:
        return None
    cols = torch.nonzero(mask.any(dim=0)).flatten()
    H, W = mask.shape
    return (max(0, int(rows[0]) - margin), min(H, int(rows[-1]) + 1 + margin),
            max(0, int(cols[0]) - margin), min(W, int(cols[-1]) + 1 + margin))


def _dilate(mask: Tensor, radius: int) -> Tensor:
    """Square dilation of a (H, W) float mask by at least ``radius`` pixels.

    Wide radii are dilated on a grid coarser by ``f ~ radius / 8`` (max-pooled
    down, dilated, expanded back), which can only grow the result by under
    ``2 f`` pixels: the band it marks needs no finer edge."""
    if radius <= 0:
        return mask
    H, W = mask.shape
    f = max(1, radius // 8)
    m = F.max_pool2d(mask[None, None], f, stride=f, ceil_mode=True) if f > 1 else mask[None, None]
    r = -(-radius // f)  # ceil: never dilate less than asked
    k = 2 * r + 1
    m = F.max_pool2d(m, (1, k), stride=1, padding=(0, r))
    m = F.max_pool2d(m, (k, 1), stride=1, padding=(r, 0))
    if f > 1:
        m = m.repeat_interleave(f, dim=-2).repeat_interleave(f, dim=-1)[..., :H, :W]
    return m[0, 0]


def _smooth(x: Tensor, radius: int) -> Tensor:
    """Wide, cheap Gaussian low-pass of (ch, H, W), sigma ~ radius / 2: box-averaged
    down by ~radius / 4, Gaussian-blurred there (kornia), resized back. Only used
    for fill colours hidden behind nearer layers, which need no detail."""
    H, W = x.shape[-2:]
    f = max(1, min(radius // 4, H // 4, W // 4))
    small = F.avg_pool2d(x[None], f, ceil_mode=True) if f > 1 else x[None]
    small = kornia.filters.gaussian_blur2d(small, (7, 7), (2.0, 2.0), border_type="replicate")
    return kornia.geometry.transform.resize(small, (H, W), interpolation="bilinear")[0]


def occlusion_zone(t: Tensor, jump: float, radius: int) -> tuple[Tensor, Tensor]:
    """Where occlusion matters, near depth jumps (two neighbouring pixels whose
    layer coordinates differ by more than ``jump``). Elsewhere the scene is a
    continuous surface, whose layers must add rather than hide one another
    (each thin layer's blurred coverage would otherwise occlude its neighbours).

    Returns ``(fill, hide)``, each (H, W) in [0, 1]: ``fill`` (how much layers
    are extended behind occluders) is 1 within ``radius`` of a jump and falls
    smoothly to 0 by about ``2 radius``; ``hide`` (the weight of 'over' in
    compositing) is 1 wherever there is any fill, so filled content is always
    fully hidden, and falls smoothly to 0 by about ``4 radius``. Soft edges keep
    both switches from drawing seams.
    """
    edge = torch.zeros_like(t, dtype=torch.bool)
    dx = (t[:, 1:] - t[:, :-1]).abs() > jump
    dy = (t[1:, :] - t[:-1, :]).abs() > jump
    edge[:, 1:] |= dx
    edge[:, :-1] |= dx
    edge[1:, :] |= dy
    edge[:-1, :] |= dy
    if not bool(edge.any()):
        return torch.zeros_like(t), torch.zeros_like(t)
    edge = edge.to(t.dtype)
    fill = _smooth(_dilate(edge, 2 * radius)[None], radius)[0].clamp(0, 1)
    fill = torch.where(fill > 1e-3, fill, 0.0)
    hide = torch.maximum((fill > 0).to(t.dtype),
                         _smooth(_dilate(edge, 4 * radius)[None], radius)[0].clamp(0, 1))
    return fill, hide


def occlusion_fill(colour: Tensor, weight: Tensor, hidden: Tensor, radius: int,
                   visible: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """Extend a layer behind nearer layers so that blur can spread from behind occluders.

    Args:
        colour: (C, H, W) image colour (not premultiplied).
        weight: (H, W) this layer's weight w.
        hidden: (H, W) total weight of nearer layers at each pixel (<= 1 - w)
            where it is to be filled (zero where no fill is wanted).
        radius: how far (pixels) the layer is extended beyond its own pixels:
            its own blur radius plus the nearer layers' (the band through which
            anything behind a blurred edge can be seen).
        visible: (H, W) weight of this layer and the farther ones at each
            pixel (one less the nearer layers' weight, wherever it is filled
            or not); default ``1 - hidden``.

    Returns:
        ``(premultiplied (C, H, W), coverage (H, W))``: ``w * colour`` plus, in
        the hidden part of a band of ``radius`` around the layer, its own
        colour (where it has some weight) or the normalised local average of it
        at the finest scale that reaches (push-pull): the content just behind
        an edge is best guessed from the visible content nearest to it, the
        farther band from ever wider averages (``FILL_SCALES_PX``). The band's
        coverage is the layer's share of the visible content there, averaged
        the same way: behind an occluder that straddles this layer and a
        farther one, each goes on behind it from its own side (a table under
        a page, the wall above it), instead of the nearer one hiding all.
    """
    own = weight > 0
    band = _dilate(own.to(weight.dtype), radius) * hidden
    premult = weight * colour
    if not bool((band > 0).any()):
        return premult, weight
    if visible is None:
        visible = 1 - hidden
    # Nothing farther is visible (the farthest layer): its share is 1 everywhere.
    alone = not bool((visible > weight).any())
    # Where even the widest average saw none of the layer, its mean colour and share stand in.
    fill = (premult.sum((-2, -1), keepdim=True) / weight.sum()).expand_as(colour)
    share = weight.sum() / visible.sum().clamp_min(weight.sum())
    scales = [FILL_SCALES_PX[0]]
    while scales[-1] < radius:
        scales.append(FILL_SCALES_PX[1] * scales[-1])
    data = torch.cat([premult, weight[None]] + ([] if alone else [visible[None]]))
    C = colour.shape[0]  # channels of data: colour, then weight, then visible
    for scale in reversed(scales):  # coarse to fine: finer averages take over where they see enough
        avg = _smooth(data, scale)
        w_avg = avg[C:C + 1]
        trust = (w_avg / FILL_SUPPORT).clamp(0, 1)
        fill = trust * (avg[:C] / w_avg.clamp_min(1e-6)) + (1 - trust) * fill
        if not alone:
            v_avg = avg[C + 1]
            trust_v = (v_avg / FILL_SUPPORT).clamp(0, 1)
            share = trust_v * (w_avg[0] / v_avg.clamp_min(1e-6)).clamp(0, 1) + (1 - trust_v) * share
    fill = torch.where(own, colour, fill)
    if not alone:
        band = band * torch.where(own, 1.0, share)
    return premult + band * fill, weight + band
