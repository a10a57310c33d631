"""quality='reference': the pinhole image warped through every pupil sample.

No layers and no PSFs: the image is rendered the way ``render_planes_reference``
renders its planes, by accumulating views over pupil samples, except that the
views are made from the pinhole image and its depth map alone:

1. The pupil is sampled as ``render_planes_reference`` samples it (the same
   rays for a seed: ``vrtorch.rendering.pupil``), in independent replicate
   sets and, for an eye's RGB, psf_stack's 16 wavelength groups, each with
   its chromatic defocus.
2. Through each pupil point every pixel moves by its own ray angle
   ``u = grad W(x) - (P - A + R(lambda) - R(lambda_ref)) x`` (P its
   proximity): it is forward-splatted at that sub-pixel position with
   bilinear weights (the transpose of the truth's bilinear sampling, so a
   plane is moved exactly as the truth moves it).
3. Where splats of different depths meet, nearer wins: contributions are
   peeled near to far (a peel is the nearest proximity landing on the pixel
   and everything within ``tolerance_d`` of it, the difference whose blur
   diameters differ by ``JUMP_BLUR_PX`` pixels, so a continuous surface is
   one peel) and composited 'over', each peel's summed splat weight being its
   coverage (capped at 1; the colour is normalised by it where a stretched
   surface sums to more).
4. What no peel covers is content hidden in the pinhole view (disoccluded
   behind a near edge). It is filled from a background image made once per
   image: the far side of every depth jump pushed into the near side, pixel
   by pixel, as far as any content moves relative to any other (each step
   takes the mean of the farthest 3x3 neighbours where they are farther by
   more than the tolerance); the pushed pixels are splatted at their new
   depth and fill the holes (normalised), so a disocclusion shows the
   nearest far content moved as the far content moves.
5. Views are averaged over each replicate's rays, combined by the channel
   weights, and the replicates' spread gives the sampling noise.

The image is extended beyond its edges (reflected, as ``render`` does) by more
than the largest shift, so content moving in from outside the frame is the
reflection. On fronto-parallel binary-alpha planes the result equals the
truth wherever the truth depends only on what the pinhole view shows
(``PlanesReference.determined``); with the truth's own rays it equals it to
rounding there (tests/rendering/test_warp_reference.py).

Cost: every pupil sample splats every pixel, about ``SECONDS_PER_SPLAT`` per
sample and padded pixel (4096 samples at 256 x 192 take a minute or two on
one core, a thousand times quality high; see docs/benchmarks.md).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import torch
import torch.nn.functional as F
from torch import Tensor

from vrtorch.errors import ArgumentError, check_choice, check_range
from vrtorch.optics.camera import ThinLens
from vrtorch.optics.chromatic import default_channels
from vrtorch.psf import PSFStack, as_wavefront
from vrtorch.psf.stack import ARCMIN_RAD
from vrtorch.rendering.cost import Estimate
from vrtorch.rendering.inputs import check_inputs, pixel_arcmin_for, proximity_map, unscale, work_scale
from vrtorch.rendering.pupil import PupilRays, pupil_rays, shift_px
from vrtorch.rendering.report import RenderReport, RenderResult
from vrtorch.rendering.settings import DEFAULT_MEMORY_BYTES, JUMP_BLUR_PX, REFERENCE

__all__ = ["WarpPlan", "WarpReport", "plan_warp", "execute_warp", "render_warp"]

PEELS = 4  # depth peels per pixel and view; the last takes whatever is left
SECONDS_PER_SPLAT = 3e-7  # per pupil sample and padded pixel (2-core x86_64, 1 thread, 2026-12-19)
BYTES_PER_SPLAT = 160  # peak bytes per splatted pixel and sample of one chunk (4 corners)
CHUNK_SPLATS = 1 << 16  # pixels x samples per chunk: larger chunks run slower (caches)


@dataclass(frozen=True)
class WarpPlan:
    """A ``quality='reference'`` render, decided (print it for a summary).

    Attributes:
        shape: (B, C, H, W) of the image; dtype, device: of the image.
        pixel_arcmin: the image's pixel pitch; accommodation: diopters;
        pupil_mm: the rendering pupil; channels: ``"mono"`` or ``"rgb"``;
        chromatic: whether the eye's chromatic aberration applies.
        samples: pupil samples asked for; rays: those traced (each set rounded
            to a square), in ``replicates`` sets of ``groups`` wavelength groups.
        seed: of the pupil sampling.
        max_shift_px: the largest move of any pixel over the pupil;
        margin: the reflected border, pixels (more than the largest move).
        tolerance_d: proximities closer than this are one surface (one peel).
        fill_steps: how far (pixels) the far side of a depth jump is pushed
            into the near side for the hole fill.
        memory_bytes: budget of one chunk of splats.

    ``layers`` (none), ``psf_request`` (None), ``spacing`` and ``anchor``
    (None) answer code written for a layered ``RenderPlan``.
    """

    shape: tuple[int, int, int, int]
    dtype: str
    device: str
    pixel_arcmin: float
    accommodation: float
    pupil_mm: float
    channels: str
    chromatic: bool
    samples: int
    rays: int
    replicates: int
    groups: int
    seed: int
    max_shift_px: float
    margin: int
    tolerance_d: float
    fill_steps: int
    memory_bytes: int

    quality = "reference"
    layers = ()
    psf_request = None
    spacing = None
    anchor = None

    def estimate(self) -> Estimate:
        """Estimated seconds (no PSFs) and peak bytes."""
        B, C, H, W = self.shape
        padded = (H + 2 * self.margin) * (W + 2 * self.margin)
        per = 8 if self.dtype == "float64" else 4
        chunk = max(min(self.memory_bytes, CHUNK_SPLATS * BYTES_PER_SPLAT), padded * BYTES_PER_SPLAT)
        frames = (self.replicates * self.groups + 2) * C * H * W + 4 * (C + 1) * padded
        return Estimate(SECONDS_PER_SPLAT * B * self.rays * padded, 0.0, int(chunk + frames * per))

    def __str__(self) -> str:
        B, C, H, W = self.shape
        n = self.rays // (self.replicates * self.groups)
        return "\n".join([
            f"plan: {B} x {W}x{H} px ({C} channels, {self.dtype}) at {self.pixel_arcmin:.3f} "
            f"arcmin/px, quality reference: no layers or PSFs; the pinhole image warped through "
            f"each pupil sample by its depth, nearer over farther, views averaged",
            f"pupil {self.pupil_mm:g} mm, accommodation {self.accommodation:g} D, {self.channels}"
            f"{' with chromatic aberration' if self.chromatic and self.groups > 1 else ''}: "
            f"{self.rays} samples ({self.replicates} replicates x {self.groups} wavelength groups x "
            f"{n}), seed {self.seed}",
            f"largest move {self.max_shift_px:.1f} px, reflected border {self.margin} px; one "
            f"surface within {self.tolerance_d:.3g} D; holes filled from the far side of depth "
            f"jumps pushed up to {self.fill_steps} px",
            f"estimate: {self.estimate()}"])


@dataclass
class WarpReport(RenderReport):
    """What a ``quality='reference'`` render did: its plan, time, and its
    sampling noise ``noise`` (B, C, H, W), the standard error per pixel (the
    replicate estimates' standard deviation over sqrt(replicates))."""

    noise: Tensor | None = None

    @property
    def noise_rms(self) -> float:
        return float(self.noise.square().mean().sqrt())

    @property
    def noise_max(self) -> float:
        return float(self.noise.max())

    def __str__(self) -> str:
        B, C, H, W = self.plan.shape
        return (f"reference render {B} x {W}x{H} px: {self.plan.rays} pupil samples warped, "
                f"sampling noise rms {self.noise_rms:.3g} (max {self.noise_max:.3g}), "
                f"total {1e3 * self.total_seconds:.0f} ms")


def _rays(plan: WarpPlan, wf) -> PupilRays:
    return pupil_rays(wf, samples=plan.samples, replicates=plan.replicates, channels=plan.channels,
                      chromatic=plan.chromatic, C=plan.shape[1], seed=plan.seed, stiles_crawford=False,
                      dtype=getattr(torch, plan.dtype))


@torch.no_grad()
def plan_warp(image: Tensor, depth_m: Tensor, optics, *, fov_deg: float, accommodation: float = 0.0,
              pupil_mm: float | None = None, channels: str | None = None,
              samples: int = REFERENCE.samples, replicates: int = REFERENCE.replicates, seed: int = 0,
              memory_bytes: int = DEFAULT_MEMORY_BYTES) -> WarpPlan:
    """Decide a reference render (arguments as :func:`render_warp`); nothing is warped."""
    check_inputs(image, depth_m)
    if isinstance(optics, PSFStack):
        raise ArgumentError("optics: quality='reference' traces rays through the pupil and needs "
                            "a Wavefront or ThinLens, got a PSFStack")
    check_range("accommodation", accommodation, 0.0, 30.0, "D", error=ArgumentError)
    for name, v, low in (("samples", samples, 1), ("replicates", replicates, 2)):
        if not (isinstance(v, int) and not isinstance(v, bool) and v >= low):
            raise ArgumentError(f"{name}: expected an integer >= {low}, got {v!r}")
    B, C, H, W = image.shape
    pixel_arcmin = pixel_arcmin_for(fov_deg, W)
    pitch = pixel_arcmin * ARCMIN_RAD * 1e3  # mrad per pixel
    wf = as_wavefront(optics, pupil_mm)
    is_eye = not isinstance(optics, ThinLens)
    if channels is None:
        channels = default_channels(C, chromatic_aberration=is_eye)
    check_choice("channels", channels, ("mono", "rgb"))
    if channels == "rgb" and C != 3:
        raise ArgumentError(f"image: expected 3 channels for channels='rgb', got {C}")
    prox = proximity_map(depth_m.detach().to(torch.float64))
    plan = WarpPlan(shape=(B, C, H, W), dtype=str(image.dtype).removeprefix("torch."),
                    device=str(image.device), pixel_arcmin=pixel_arcmin,
                    accommodation=float(accommodation), pupil_mm=wf.pupil_mm, channels=channels,
                    chromatic=is_eye, samples=samples, rays=0, replicates=replicates, groups=1,
                    seed=seed, max_shift_px=0.0, margin=0,
                    tolerance_d=JUMP_BLUR_PX * pitch / wf.pupil_mm, fill_steps=0,
                    memory_bytes=int(check_range("memory_bytes", memory_bytes, 1, math.inf, "bytes",
                                                 error=ArgumentError)))
    rays = _rays(plan, wf)
    # The move is affine in P, so its extremes are at the scene's nearest and farthest.
    ends = torch.stack([prox.min(), prox.max()]) if B else torch.zeros(2, dtype=torch.float64)
    defocus = (ends - accommodation) + rays.chroma[None, :, None, None]
    sc, sr = shift_px(*(t[..., None] for t in (rays.x, rays.y, rays.gx, rays.gy)), defocus, pitch)
    max_shift = float(torch.maximum(sc.abs(), sr.abs()).max())
    # Relative moves between the nearest and the farthest content bound the holes.
    rel = float(((ends[1] - ends[0]) * rays.x.abs().max().clamp_min(rays.y.abs().max())) / pitch)
    return replace(plan, rays=rays.samples, groups=rays.groups, max_shift_px=max_shift,
                   margin=math.floor(max_shift) + 2, fill_steps=math.ceil(rel) + 1)


def _background(colour: Tensor, prox: Tensor, tol: float, steps: int) -> tuple[Tensor, Tensor, Tensor]:
    """The far side of every depth jump pushed ``steps`` pixels into the near side:
    ``(colour (C, h, w), proximity (h, w), changed (h, w) bool)``."""
    C, h, w = colour.shape
    bg_c, bg_p = colour.clone(), prox.clone()
    for _ in range(steps):
        nb_p = F.unfold(F.pad(bg_p[None, None], (1,) * 4, value=math.inf), 3)[0]  # (9, h w)
        far = nb_p.min(0).values
        change = far < bg_p.reshape(-1) - tol
        if not bool(change.any()):
            break
        pick = (nb_p <= far + tol).to(colour.dtype)  # the farthest neighbours
        nb_c = F.unfold(F.pad(bg_c[None], (1,) * 4), 3)[0].reshape(C, 9, -1)
        mean = (nb_c * pick).sum(1) / pick.sum(0)
        bg_c = torch.where(change, mean, bg_c.reshape(C, -1)).reshape(C, h, w)
        bg_p = torch.where(change, far, bg_p.reshape(-1)).reshape(h, w)
    return bg_c, bg_p, bg_p != prox


def _splats(cols: Tensor, rows: Tensor, src: Tensor, m: int, H: int, W: int, wp: int, dtype):
    """Bilinear forward splats of the padded frame's pixels ``src`` (N,) (flat
    indices, frame width ``wp``, border ``m``) moved by ``(cols, rows)`` (n, N)
    pixels: ``(target, weight, source)`` of every contribution with a weight
    > 0 in ``dtype`` (one that rounds to 0 must not take part in a pixel's
    depth test) that lands in the ``H x W`` frame, target indexing (ray, row,
    column) and source indexing ``src`` (0 for its first pixel)."""
    n, N = cols.shape
    ty = (src // wp - m)[None] + rows
    tx = (src % wp - m)[None] + cols
    y0, x0 = ty.floor(), tx.floor()
    fy, fx = (ty - y0).to(dtype), (tx - x0).to(dtype)
    y0, x0 = y0.long(), x0.long()
    gy, gx = 1 - fy, 1 - fx
    weight = torch.stack([gy * gx, gy * fx, fy * gx, fy * fx])  # corners (0,0) (0,1) (1,0) (1,1)
    in_y = torch.stack([(y0 >= 0) & (y0 < H), (y0 >= -1) & (y0 < H - 1)])
    in_x = torch.stack([(x0 >= 0) & (x0 < W), (x0 >= -1) & (x0 < W - 1)])
    keep = (weight > 0) & in_y[[0, 0, 1, 1]] & in_x[[0, 1, 0, 1]]
    index = torch.nonzero(keep.reshape(-1)).reshape(-1)  # (corner, ray, source) flat
    corner, rest = index // (n * N), index % (n * N)
    ray, source = rest // N, rest % N
    target = ((ray * H + y0.reshape(-1)[rest] + corner // 2) * W + x0.reshape(-1)[rest] + corner % 2)
    return target, weight.reshape(-1)[index], source


def _nearest(target: Tensor, prox: Tensor, size: int, tol: float) -> Tensor:
    """Which contributions belong to the nearest surface landing on their pixel
    (proximity within ``tol`` of the largest there)."""
    front = prox.new_full((size,), -math.inf).scatter_reduce_(0, target, prox, "amax")
    return prox >= front[target] - tol


def _accumulate(target: Tensor, weight: Tensor, colour: Tensor, size: int) -> tuple[Tensor, Tensor]:
    """Summed splat weight (size,) and weighted colour (size, C) per pixel."""
    acc = colour.new_zeros(size, colour.shape[1] + 1).index_add_(
        0, target, torch.cat([weight[:, None], weight[:, None] * colour], 1))
    return acc[:, 0], acc[:, 1:]


def _views(colour: Tensor, prox: Tensor, fill_colour: Tensor, fill_prox: Tensor, fill_src: Tensor,
           move, tol: float, m: int, H: int, W: int, wp: int) -> Tensor:
    """The views through a chunk of rays, (n, H W, C): every pixel of the padded
    frame (``colour`` (N, C), ``prox`` (N,)) splatted where ``move(prox)``
    puts it, peeled near over far; what no peel covers filled from the pushed
    background pixels (``fill_src``, at ``fill_prox`` with ``fill_colour``)."""
    N, C = colour.shape
    src = torch.arange(N, device=colour.device)
    cols, rows = move(prox)
    n = cols.shape[0]
    size = n * H * W
    target, weight, source = _splats(cols, rows, src, m, H, W, wp, colour.dtype)
    p, col = prox[source], colour[source]
    out = colour.new_zeros(size, C)
    transmit = colour.new_ones(size)
    seen = colour.new_zeros(size)  # 1 - transmit, summed so that a float32 sliver is kept
    tiny = torch.finfo(colour.dtype).tiny
    for k in range(PEELS):
        # Most contributions go in the first peel: the peel is a weight mask, the
        # few left over are gathered for the next.
        take = _nearest(target, p, size, tol) if k < PEELS - 1 else torch.ones_like(p, dtype=torch.bool)
        cover, premult = _accumulate(target, weight * take, col, size)
        alpha = cover.clamp(max=1)
        out += (transmit * alpha / cover.clamp_min(tiny))[:, None] * premult
        seen += transmit * alpha
        transmit = transmit * (1 - alpha)
        rest = torch.nonzero(~take).reshape(-1)
        if not rest.numel():
            break
        target, weight, col, p = target[rest], weight[rest], col[rest], p[rest]
    if fill_src.numel():
        cols, rows = move(fill_prox)
        target, weight, source = _splats(cols, rows, fill_src, m, H, W, wp, colour.dtype)
        p = fill_prox[source]
        take = _nearest(target, p, size, tol)
        cover, premult = _accumulate(target[take], weight[take], fill_colour[source[take]], size)
        got = cover > 0
        out += torch.where(got, transmit / cover.clamp_min(tiny), 0.0)[:, None] * premult
        seen += torch.where(got, transmit, 0.0)
    # Left uncovered (nothing landed, nothing to fill): the covered part, renormalised.
    out = out / seen.clamp_min(tiny)[:, None]
    return out.reshape(n, H * W, C)


@torch.no_grad()
def execute_warp(plan: WarpPlan, image: Tensor, depth_m: Tensor, optics, *,
                 pupil_mm: float | None = None, t_start: float | None = None) -> RenderResult:
    """Carry out ``plan`` (from :func:`plan_warp` with the same image, depth,
    optics and pupil). Returns a ``RenderResult`` whose report is a
    :class:`WarpReport` (with the sampling noise)."""
    t_start = time.perf_counter() if t_start is None else t_start
    check_inputs(image, depth_m)
    if tuple(image.shape) != tuple(plan.shape) or str(image.dtype).removeprefix("torch.") != plan.dtype:
        raise ArgumentError(f"image: expected the plan's shape and dtype ({tuple(plan.shape)}, "
                            f"{plan.dtype}), got ({tuple(image.shape)}, {image.dtype})")
    B, C, H, W = image.shape
    dtype, device = image.dtype, image.device
    if B == 0:
        return RenderResult(image.clone(), WarpReport(plan, total_seconds=time.perf_counter() - t_start,
                                                      noise=image.new_zeros(image.shape)))
    wf = as_wavefront(optics, pupil_mm)
    rays = _rays(plan, wf)
    R, L, n = rays.replicates, rays.groups, rays.per_set
    pitch = plan.pixel_arcmin * ARCMIN_RAD * 1e3
    m = plan.margin
    mode = "reflect" if m < min(H, W) else "replicate"
    scale = work_scale(image)
    work = F.pad(image / scale if scale != 1.0 else image, (m,) * 4, mode=mode)
    prox = F.pad(proximity_map(depth_m.detach().to(torch.float64)), (m,) * 4, mode=mode)
    hp, wp = H + 2 * m, W + 2 * m
    # All rays in one list (set = replicate x wavelength group), in chunks that fit
    # the memory budget; each view is added to its own set's sum.
    flat = [t.reshape(-1) for t in (rays.x, rays.y, rays.gx, rays.gy)]
    chroma = rays.chroma[None, :, None].expand(R, L, n).reshape(-1)
    weight = rays.weight.reshape(-1).to(dtype=dtype, device=device)
    set_of = torch.arange(R * L, device=device).repeat_interleave(n)
    chunk = max(1, min(plan.memory_bytes // BYTES_PER_SPLAT, CHUNK_SPLATS) // (hp * wp))
    sums = torch.zeros(B, R * L, H * W, C, dtype=dtype, device=device)
    for b in range(B):
        colour = work[b].reshape(C, -1).T.contiguous()  # (N, C)
        p = prox[b, 0].reshape(-1).to(device)
        bg_c, bg_p, changed = _background(work[b], prox[b, 0].to(device), plan.tolerance_d,
                                          plan.fill_steps)
        fill_src = torch.nonzero(changed.reshape(-1)).reshape(-1)
        fill_colour = bg_c.reshape(C, -1).T[fill_src]
        fill_prox = bg_p.reshape(-1)[fill_src]
        for s0 in range(0, R * L * n, chunk):
            sl = slice(s0, s0 + chunk)
            x, y, gx, gy = (t[sl, None].to(device) for t in flat)
            offset = (chroma[sl, None] - plan.accommodation).to(device)

            def move(q):
                return shift_px(x, y, gx, gy, q[None] + offset, pitch)

            views = _views(colour, p, fill_colour, fill_prox, fill_src, move, plan.tolerance_d,
                           m, H, W, wp)
            sums[b].index_add_(0, set_of[sl], weight[sl, None, None] * views)
    sums = sums.reshape(B, R, L, H * W, C)
    ray_weight = rays.weight.sum(-1).to(dtype=dtype, device=device)  # (R, L)
    means = sums / ray_weight[None, :, :, None, None]
    estimates = torch.einsum("cl,brlpc->brcp", rays.channel_weights.to(device), means)
    estimates = estimates.reshape(B, R, C, H, W)
    image_out = unscale(estimates.mean(1), scale)
    noise = unscale(estimates.std(1) / math.sqrt(R), scale)
    report = WarpReport(plan, total_seconds=time.perf_counter() - t_start, noise=noise)
    return RenderResult(image_out, report)


def render_warp(image: Tensor, depth_m: Tensor, optics, *, fov_deg: float, accommodation: float = 0.0,
                pupil_mm: float | None = None, channels: str | None = None,
                samples: int = REFERENCE.samples, replicates: int = REFERENCE.replicates,
                seed: int = 0, memory_bytes: int = DEFAULT_MEMORY_BYTES) -> RenderResult:
    """Render as ``render(..., quality="reference")`` does, with the sampling
    spelled out (see the module docs).

    Args:
        image, depth_m, optics, fov_deg, accommodation, pupil_mm, channels:
            as :func:`vrtorch.render` (optics a ``Wavefront`` or ``ThinLens``).
        samples: pupil samples in all, split into ``replicates`` stratified
            sets (>= 2) and, for an eye's RGB, 16 wavelength groups (each set
            rounded to a square), exactly as ``render_planes_reference``
            splits them: with the same seed both trace the same rays.
        seed: of the pupil sampling (deterministic for a seed).
        memory_bytes: budget of one chunk of splats.

    Returns:
        ``RenderResult``: ``.image`` (B, C, H, W) in the input's dtype and
        device (the input is never modified); ``.report`` a
        :class:`WarpReport` with the plan and the sampling noise.
    """
    t_start = time.perf_counter()
    plan = plan_warp(image, depth_m, optics, fov_deg=fov_deg, accommodation=accommodation,
                     pupil_mm=pupil_mm, channels=channels, samples=samples, replicates=replicates,
                     seed=seed, memory_bytes=memory_bytes)
    return execute_warp(plan, image, depth_m, optics, pupil_mm=pupil_mm, t_start=t_start)
