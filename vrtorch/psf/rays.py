"""Geometric-optics PSFs: histograms of wavefront-normal rays (the seed's method).

A ray through pupil point (x, y) mm leaves at angle ``u = grad W_eff`` mrad.
Defocus ``delta`` (diopters added to M) adds ``-delta (x, y)``, so every depth
and wavelength of a stack is the same rays moved along straight lines:
``pos = a - delta * b`` in pixel units. All slices are splatted bilinearly in
one scatter-add.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor

from vrtorch.errors import OpticsError
from vrtorch.optics.monomials import MAX_ORDER, MonomialGradient, powers
from vrtorch.optics.wavefront import Wavefront

__all__ = ["sample_pupil", "ray_psfs", "ray_psfs_many", "ray_extent_px", "ray_extents_px", "PupilProbe",
           "STILES_CRAWFORD_RHO"]

STILES_CRAWFORD_RHO = 0.041  # mm^-2 at 550 nm (intensity 10^(-rho r^2))


def sample_pupil(n: int, radius_mm: float, generator: torch.Generator, *,
                 sampling: str = "stratified", dtype=torch.float64, device=None) -> tuple[Tensor, Tensor]:
    """Points with uniform density over a disk of radius ``radius_mm``.

    ``"stratified"``: a jittered k x k grid on the square (k = round(sqrt(n))),
    mapped to the disk by Shirley & Chiu's area-preserving concentric map,
    so each ray owns an equal-area cell. ``"random"``: plain uniform samples.
    Returns ``(x_mm, y_mm)``, each (n',) with n' = k^2 for stratified.
    """
    if sampling == "stratified":
        k = max(1, round(math.sqrt(n)))
        grid = (torch.arange(k, dtype=dtype, device=device) + 0.0)
        jit = torch.rand((2, k, k), generator=generator, dtype=dtype, device=device)
        su = (grid[None, :] + jit[0]) / k * 2 - 1  # columns
        sv = (grid[:, None] + jit[1]) / k * 2 - 1  # rows
        su, sv = su.reshape(-1), sv.reshape(-1)
        # Concentric map: squares of side 2r map onto rings of radius r.
        use_u = su.abs() > sv.abs()
        r = torch.where(use_u, su, sv)
        phi = torch.where(use_u, (math.pi / 4) * sv / torch.where(su == 0, 1.0, su),
                          (math.pi / 2) - (math.pi / 4) * su / torch.where(sv == 0, 1.0, sv))
        x, y = r * torch.cos(phi), r * torch.sin(phi)
    elif sampling == "random":
        r = torch.rand(n, generator=generator, dtype=dtype, device=device).sqrt()
        phi = torch.rand(n, generator=generator, dtype=dtype, device=device) * (2 * math.pi)
        x, y = r * torch.cos(phi), r * torch.sin(phi)
    else:
        raise OpticsError(f"sampling: expected one of 'stratified', 'random', got {sampling!r}")
    return x * radius_mm, y * radius_mm


class PupilProbe:
    """The pupil points that size PSF slices (:func:`ray_extents_px`): ``n``
    stratified points on the unit disk (seed 1) and 720 on its rim, where the
    extreme slopes of low-order terms sit, with their powers of x and y made
    on first use. One probe serves every eye of a ``psf_stacks`` call (each
    scales the points to its pupil)."""

    def __init__(self, n: int = 4096):
        g = torch.Generator(device="cpu").manual_seed(1)
        x, y = sample_pupil(n, 1.0, g, dtype=torch.float64)
        t = torch.linspace(0, 2 * math.pi, 721, dtype=torch.float64)[:-1]
        self.x, self.y = torch.cat([x, torch.cos(t)]), torch.cat([y, torch.sin(t)])
        self._tables: dict = {}

    def slopes(self, wavefront: Wavefront, gradient: MonomialGradient | None = None) -> Tensor:
        """(2, N) float64 ``grad W`` in mrad at the points scaled to the eye's
        pupil: from ``gradient`` (the eye's, built if not given) up to
        ``MAX_ORDER``, else the recursion."""
        device = wavefront.device
        if wavefront.max_order > MAX_ORDER:
            r = wavefront.radius_mm
            x, y = self.x.to(device), self.y.to(device)
            return torch.stack(wavefront.gradient(x * r, y * r)).to(torch.float64)
        gradient = gradient or MonomialGradient(wavefront.coefficients)
        key = (str(device), gradient.order - 1)
        if key not in self._tables:
            self._tables[key] = powers(self.x.to(device), self.y.to(device), gradient.order - 1)
        return gradient.from_powers(self._tables[key]) / wavefront.radius_mm


def ray_extents_px(wavefront: Wavefront, defocus: Tensor, pitch_mrad: float, *,
                   probe: PupilProbe | None = None, gradient: MonomialGradient | None = None) -> Tensor:
    """(N,) largest |offset| from the PSF centre, in pixels, of any ray at each
    of the N defocus values (diopters added to M): the geometric support of
    each slice, traced once at the points of ``probe`` (default: a new
    ``PupilProbe()``), in float64 whatever the eye's dtype. ``gradient``: the
    eye's ``MonomialGradient``, if made already."""
    with torch.no_grad():  # a size, not a value to differentiate
        probe = probe or PupilProbe()
        slopes = probe.slopes(wavefront, gradient)
        x, y = probe.x.to(slopes.device), probe.y.to(slopes.device)
        r = wavefront.radius_mm
        # Columns grow with +x; rows grow downward, i.e. with -y.
        a = torch.stack([slopes[0], -slopes[1]]) / pitch_mrad
        b = torch.stack([x, -y]) * (r / pitch_mrad)
        d = torch.as_tensor(defocus, dtype=torch.float64, device=a.device).reshape(-1)
        chunk = max(1, (1 << 22) // a[0].numel())
        out = [(a[:, None, :] - d[i:i + chunk, None] * b[:, None, :]).abs().amax(dim=(0, 2))
               for i in range(0, d.numel(), chunk)]
        return (torch.cat(out) if out else d.new_zeros(0)).to(wavefront.dtype)


def ray_extent_px(wavefront: Wavefront, defocus: Tensor, pitch_mrad: float) -> float:
    """Largest |offset| from the PSF centre, in pixels, of any ray at any of the
    given defocus values (see :func:`ray_extents_px`; offsets are linear in
    defocus, so the extremes suffice)."""
    d = torch.as_tensor(defocus).reshape(-1)
    return float(ray_extents_px(wavefront, torch.stack([d.min(), d.max()]), pitch_mrad).max())


TRACE_CHUNK = 1 << 16  # rays per gradient evaluation (its temporaries grow with the Zernike order)
SCATTER_CHUNK = 1 << 20  # ray-depth pairs per scatter step


def ray_psfs(wavefront: Wavefront, defocus: Tensor, size: int, pitch_mrad: float, *,
             rays: int, generator: torch.Generator, stiles_crawford: bool = False,
             sampling: str = "stratified", windows: list[int] | None = None,
             chunk_elements: int = SCATTER_CHUNK) -> tuple[Tensor, Tensor]:
    """Ray-histogram PSFs for depths x wavelength groups.

    Args:
        wavefront: the eye (its own refraction included).
        defocus: (D, L) diopters added to M for each depth and wavelength
            (proximity minus accommodation plus chromatic shift).
        size: odd output width h = w, pixels.
        pitch_mrad: angular size of one pixel, mrad.
        rays: pupil samples per wavelength group; each group has its own
            stratified set, and all depths share a group's rays.
        windows: (D,) odd widths <= size: depth d keeps only the rays in its
            own centred window (zero outside), normalised there, so that its
            numbers do not depend on ``size``; default: all use ``size``.
        chunk_elements: ray-depth pairs splatted per step; with the trace done
            ``TRACE_CHUNK`` rays at a time, it bounds the temporaries, so
            memory grows with the number of rays only by a few numbers per
            ray (``vrtorch.psf.memory.psf_stack_bytes`` counts them).

    Returns:
        ``(psf, window_energy)``: psf (D, L, size, size) summing to 1 per slice
        (in the wavefront's dtype), and (D, L) the fraction of ray weight inside
        the window.
    """
    return ray_psfs_many([wavefront], [defocus], [size], pitch_mrad, rays=rays, generator=generator,
                         stiles_crawford=stiles_crawford, sampling=sampling, windows=[windows],
                         chunk_elements=chunk_elements)[0]


def ray_psfs_many(wavefronts, defocus, sizes, pitch_mrad: float, *, rays: int,
                  generator: torch.Generator, stiles_crawford: bool = False,
                  sampling: str = "stratified", windows=None,
                  chunk_elements: int = SCATTER_CHUNK, gradients=None) -> list[tuple[Tensor, Tensor]]:
    """:func:`ray_psfs` for E eyes at once, each exactly what it gives alone
    from the same generator state: one pupil sampling on the unit disk serves
    every eye (scaled by its radius), and the slopes of all eyes up to
    ``MAX_ORDER`` come from one evaluation of the monomials and one matrix
    product; only the splat is per eye. ``defocus``, ``sizes`` and
    ``windows``: one entry per eye (each eye its own depths); every eye has
    the same number of wavelength groups, dtype and device. ``gradients``:
    each eye's ``MonomialGradient`` or None (made here)."""
    E = len(wavefronts)
    windows = [None] * E if windows is None else list(windows)
    dtype, device = wavefronts[0].dtype, wavefronts[0].device
    L = defocus[0].shape[1]
    # Sampled in float64 whatever the dtype, so float32 and float64 stacks see the same rays.
    samples = [sample_pupil(rays, 1.0, generator, sampling=sampling, dtype=torch.float64, device=device)
               for _ in range(L)]
    n = samples[0][0].numel()
    ux = torch.cat([s[0] for s in samples])
    uy = torch.cat([s[1] for s in samples])
    del samples
    slopes = _unit_slopes(wavefronts, ux, uy, gradients)  # per eye (2, N) mrad, float64
    group = torch.arange(L, device=device).repeat_interleave(n)  # wavelength group of each ray
    out = []
    for e, wf in enumerate(wavefronts):
        r = wf.radius_mm
        # Columns grow with +x; rows grow downward, i.e. with -y.
        a = (slopes[e] * torch.tensor([1.0, -1.0], dtype=torch.float64, device=device)[:, None]
             / pitch_mrad).to(dtype)
        b = (torch.stack([ux, -uy]) * (r / pitch_mrad)).to(dtype)
        weight = 10 ** (-STILES_CRAWFORD_RHO * (r * r) * (ux * ux + uy * uy)).to(dtype) \
            if stiles_crawford else None
        out.append(_splat(a, b, group, weight, n, defocus[e].to(dtype=dtype, device=device), sizes[e],
                          windows[e], chunk_elements))
    return out


def _unit_slopes(wavefronts, ux: Tensor, uy: Tensor, gradients=None) -> list[Tensor]:
    """``grad W`` (2, N) mrad of each eye at unit-disk points scaled to its pupil.
    Eyes up to ``MAX_ORDER`` share one table of powers of x and y (evaluated
    ``TRACE_CHUNK`` points at a time: its temporaries grow with the order);
    higher orders use the recursion. ``gradients``: each eye's
    ``MonomialGradient`` (or None), if made already."""
    low = [e for e, wf in enumerate(wavefronts) if wf.max_order <= MAX_ORDER]
    out: list = [None] * len(wavefronts)
    for e, wf in enumerate(wavefronts):
        if e not in low:
            out[e] = torch.stack(wf.gradient(ux * wf.radius_mm, uy * wf.radius_mm)).to(torch.float64)
    if low:
        polys = {e: (gradients[e] if gradients is not None and gradients[e] is not None
                     else MonomialGradient(wavefronts[e].coefficients)) for e in low}
        degree = max(p.order for p in polys.values()) - 1
        parts = {e: [] for e in low}
        for s0 in range(0, ux.numel(), TRACE_CHUNK):
            table = powers(ux[s0:s0 + TRACE_CHUNK], uy[s0:s0 + TRACE_CHUNK], degree)
            for e in low:
                parts[e].append(polys[e].from_powers(table) / wavefronts[e].radius_mm)
        for e in low:
            out[e] = torch.cat(parts[e], dim=1)
    return out


def _splat(a: Tensor, b: Tensor, group: Tensor, weight: Tensor | None, n: int, defocus: Tensor,
           size: int, windows: list[int] | None, chunk_elements: int) -> tuple[Tensor, Tensor]:
    """The histogram of rays ``pos = a - delta b`` (pixels from the centre) at
    every (depth, wavelength group): bilinear, cut to each depth's window and
    normalised there; ``(psf (D, L, size, size), window energy (D, L))``."""
    dtype, device = a.dtype, a.device
    D, L = defocus.shape
    N = a.shape[1]
    centre = (size - 1) // 2
    side = size + 1  # padded so the lower/left neighbour of column/row -1 is kept
    hist = torch.zeros(4, D * L * side * side, dtype=dtype, device=device)
    # Rays can leave the grid only if it is smaller than their extent (linear in
    # defocus: the extreme depths bound it); skip the mask otherwise.
    extent = max(float((a - d * b).detach().abs().max()) for d in (float(defocus.min()), float(defocus.max())))
    masked = extent > centre - 1e-3
    # Pixel indices are built in floating point (exact below 2^mantissa), one cast to int64.
    idx_dtype = dtype if D * L * side * side < 1 / torch.finfo(dtype).eps else torch.float64
    per_step = min(N, chunk_elements)
    for s0 in range(0, N, per_step):
        rs = slice(s0, s0 + per_step)
        a_s, b_s, g_s = a[:, rs], b[:, rs], group[rs]
        slice_of_ray = g_s.to(idx_dtype)
        chunk = max(1, chunk_elements // g_s.numel())
        for d0 in range(0, D, chunk):
            # Each ray's defocus at each depth: (s, 1) broadcast for one wavelength, else (s, N).
            d = defocus[d0:d0 + chunk] if L == 1 else defocus[d0:d0 + chunk][:, g_s]
            col = a_s[0] - d * b_s[0]
            row = a_s[1] - d * b_s[1]
            c0, r0 = col.floor(), row.floor()
            fc, fr = col.sub_(c0), row.sub_(r0)
            c0, r0 = c0.add_(centre), r0.add_(centre)
            depth = torch.arange(d0, d0 + d.shape[0], device=device, dtype=idx_dtype)[:, None]
            first = depth * L + slice_of_ray if L > 1 else depth  # slice index
            idx = (r0.to(idx_dtype) * side + c0.to(idx_dtype)).add_((first * side + 1) * side + 1)
            # Bilinear weights for (r0, c0), (r0 + 1, c0), (r0, c0 + 1), (r0 + 1, c0 + 1),
            # each added to its own histogram (no stacked copy of the four).
            both = fc * fr
            scale = None
            if masked:
                ok = ((c0 >= -1) & (c0 <= size - 1) & (r0 >= -1) & (r0 <= size - 1))
                scale = ok.to(dtype)
                idx = torch.where(ok, idx, 0)
            if weight is not None:
                scale = weight[rs] if scale is None else scale * weight[rs]
            idx = idx.reshape(-1).long()
            for k, w in enumerate((1 - fc - fr + both, fr - both, fc - both, both)):
                hist[k].index_add_(0, idx, (w if scale is None else w * scale).reshape(-1))
    h = hist.reshape(4, D * L, side, side)
    # Histogram index (r0 + 1, c0 + 1) holds the ray; its four bilinear targets
    # are (r0, c0), (r0 + 1, c0), (r0, c0 + 1), (r0 + 1, c0 + 1) in image pixels.
    out = h[0].clone()
    out[:, 1:, :] += h[1][:, :-1, :]
    out[:, :, 1:] += h[2][:, :, :-1]
    out[:, 1:, 1:] += h[3][:, :-1, :-1]
    psf = out[:, 1:, 1:]
    # Each slice is cut to its own window and normalised on its own, so its
    # numbers do not depend on `size` or on the other slices.
    c, tiny = size // 2, torch.finfo(dtype).tiny
    slices, totals = [], []
    for i in range(D * L):
        r = (size if windows is None else windows[i // L]) // 2
        own = psf[i, c - r:c + r + 1, c - r:c + r + 1]
        total = own.sum()
        slices.append(F.pad(own / total.clamp_min(tiny), (c - r,) * 4))
        totals.append(total)
    if weight is None:
        sent = torch.full((D * L,), float(n), dtype=dtype, device=device)
    else:
        sent = weight.reshape(L, n).sum(1).repeat(D)
    energy = torch.stack(totals) / sent
    return torch.stack(slices).reshape(D, L, size, size), energy.reshape(D, L)
