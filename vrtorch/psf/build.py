"""psf_stack: from an optics model to depth PSFs (rays or wave optics, mono or RGB)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from vrtorch.errors import ArgumentError, OpticsError, as_integer, check_finite, check_range
from vrtorch.optics.camera import ThinLens
from vrtorch.optics.chromatic import (DEFAULT_DISPLAY, channel_weights, lca_diopters,
                                      rendered_wavelengths_nm)
from vrtorch.optics.monomials import MAX_ORDER, MonomialGradient
from vrtorch.optics.wavefront import Wavefront
from vrtorch.optics.zernike import ansi_to_nm
from vrtorch.psf.disk import disk_psfs, is_pure_defocus
from vrtorch.psf.fourier import wave_psfs, wave_sampling
from vrtorch.psf.memory import default_memory_limit, format_bytes, psf_stack_bytes
from vrtorch.psf.rays import PupilProbe, ray_extent_px, ray_extents_px, ray_psfs_many
from vrtorch.psf.stack import ARCMIN_RAD, PSFStack

__all__ = ["psf_stack", "psf_stacks", "as_wavefront", "slice_windows", "slice_ray_counts", "MAX_PSF_SIZE",
           "MAX_SEED", "MIN_SLICE_RAYS", "PSFTooWideError"]

MAX_PSF_SIZE = 2047  # pixels; beyond this a stack is a units mistake or needs a coarser pitch
MAX_SEED = 2**63 - 1
DEFAULT_RAYS = 1_000_000
TRACE_ALL_MAX = 4096  # depth-wavelength pairs traced at once for the support and the windows


class PSFTooWideError(OpticsError):
    """The PSF needs more than ``MAX_PSF_SIZE`` pixels at the requested pitch. The
    message says what makes it wide (the eye's coefficients or the defocus range)
    and what fits; ``min_pixel_arcmin`` is the finest pitch at which it fits."""

    def __init__(self, message: str, min_pixel_arcmin: float):
        super().__init__(message)
        self.min_pixel_arcmin = min_pixel_arcmin


def as_wavefront(optics, pupil_mm: float | None = None) -> Wavefront:
    """The Wavefront of an optics model (a Wavefront, or a ThinLens's equivalent
    eye), rescaled to ``pupil_mm`` if given."""
    if isinstance(optics, ThinLens):
        wf = optics.wavefront()
    elif isinstance(optics, Wavefront):
        wf = optics
    else:
        raise OpticsError(f"optics: expected a Wavefront or ThinLens, got {type(optics).__name__}")
    return wf if pupil_mm is None else wf.rescale(pupil_mm)


def slice_windows(optics, proximities, pixel_arcmin: float, *, accommodation: float = 0.0,
                  method: str = "rays", channels: str = "mono", wavelengths_nm=None,
                  size: int | None = None, chromatic_aberration: bool | None = None) -> list[int]:
    """The odd window width (pixels) that :func:`psf_stack` gives each depth,
    without computing a PSF: an upper bound of each slice's cropped kernel."""
    wf = as_wavefront(optics)
    prox = torch.as_tensor(proximities, dtype=wf.dtype, device=wf.device).reshape(-1)
    lam = torch.as_tensor(rendered_wavelengths_nm(channels, wavelengths_nm), dtype=wf.dtype)
    if chromatic_aberration is None:
        chromatic_aberration = not isinstance(optics, ThinLens)
    chroma = _chroma(wf, lam, chromatic_aberration)
    pitch = pixel_arcmin * ARCMIN_RAD
    defocus, _, _, extents = _support(wf, prox, accommodation, chroma, pixel_arcmin, method,
                                      float(lam.min()), size)
    return _own_windows(wf, defocus, pitch, _margin(wf, method, pitch, float(lam.min())), size, extents)[0]


def _chroma(wf: Wavefront, lam: torch.Tensor, chromatic_aberration: bool) -> torch.Tensor:
    """(L,) diopters the eye's LCA adds to M at each wavelength, ``R(lambda) -
    R(lambda_ref)`` (zero for an achromatic lens)."""
    shift = lca_diopters(lam.cpu().numpy()) - lca_diopters(wf.wavelength_nm)
    return torch.as_tensor(shift, dtype=wf.dtype, device=wf.device).reshape(-1) * float(chromatic_aberration)


def _margin(wf: Wavefront, method: str, pitch_rad: float, min_wavelength_nm: float) -> float:
    """Pixels kept beyond the geometric extent: one for the bilinear splat of
    rays; 10 lambda / p of diffraction tail for waves (about 2% of an Airy
    pattern's energy lies further out)."""
    return 1.0 if method == "rays" else max(2.0, 10 * min_wavelength_nm * 1e-6 / wf.pupil_mm / pitch_rad)


def _support(wf: Wavefront, prox: torch.Tensor, accommodation: float, chroma: torch.Tensor,
             pixel_arcmin: float, method: str, min_wavelength_nm: float, size, *,
             probe: PupilProbe | None = None, gradient: MonomialGradient | None = None):
    """``(defocus, size, support, extents)``: (D, L) diopters added to M for
    each depth and wavelength (``P - A + R(lambda) - R(lambda_ref)``), the
    stack's width (``size`` checked, or the support), the width that holds
    every depth, and (D, L) the geometric extent of each in pixels, or None
    for more than ``TRACE_ALL_MAX`` of them. ``probe`` and ``gradient``: as
    :func:`~vrtorch.psf.rays.ray_extents_px`."""
    pitch = pixel_arcmin * ARCMIN_RAD
    defocus = (prox - accommodation)[:, None] + chroma[None, :]
    margin = _margin(wf, method, pitch, min_wavelength_nm)
    flat = defocus.reshape(-1)
    if flat.numel() <= TRACE_ALL_MAX:  # one trace gives the support and every window
        extents = ray_extents_px(wf, flat, pitch * 1e3, probe=probe, gradient=gradient).reshape(defocus.shape)
        reach = float(extents.max())
    else:
        # Sized from the extreme depths (offsets are linear in defocus), so that a
        # huge request meets the memory check before every depth is traced.
        extents, reach = None, ray_extent_px(wf, flat, pitch * 1e3)
    support = 2 * math.ceil(reach + margin) + 1
    if size is None:
        if support > MAX_PSF_SIZE:
            raise _too_wide(wf, prox, accommodation, chroma, pixel_arcmin, support, method,
                            min_wavelength_nm * 1e-6)
        return defocus, support, support, extents
    if as_integer(size) is None or size < 1 or size % 2 == 0 or size > MAX_PSF_SIZE:
        raise OpticsError(f"size: expected an odd PSF width in 1..{MAX_PSF_SIZE} pixels, got {size!r} "
                          f"(the PSF needs {support})")
    return defocus, as_integer(size), support, extents


def _own_windows(wf: Wavefront, defocus: torch.Tensor, pitch_rad: float, margin: float, size: int | None,
                 extents: torch.Tensor | None = None) -> tuple[list[int], list[float]]:
    """Each depth's odd window width (all ``size`` when one is given) and its
    geometric extent in pixels. Left to us, each depth gets its own window
    (its support plus the margin), so a slice's numbers do not depend on which
    depths are computed with it: a cache or a batch returns what a single call
    would."""
    if extents is None:
        extents = ray_extents_px(wf, defocus.reshape(-1), pitch_rad * 1e3).reshape(defocus.shape)
    extents = extents.amax(dim=1).tolist()  # (D, L): a depth holds all its wavelengths
    if size is not None:
        return [size] * len(extents), extents
    return [2 * math.ceil(e + margin) + 1 for e in extents], extents


def psf_stack(optics, proximities, pixel_arcmin: float, *, accommodation: float = 0.0,
              method: str = "rays", rays: int = DEFAULT_RAYS, channels: str = "mono",
              wavelengths_nm=None, size: int | None = None, seed: int = 0,
              pupil_mm: float | None = None, stiles_crawford: bool = False,
              sampling: str = "stratified", display: str = DEFAULT_DISPLAY,
              oversample: int | None = None, chromatic_aberration: bool | None = None,
              memory_limit_bytes: int | None = None, rays_at_px: int | None = None) -> PSFStack:
    """Depth PSFs of an eye or camera.

    Args:
        optics: ``Wavefront`` or ``ThinLens``; its dtype and device are used.
        proximities: (D,) object proximities, diopters (1 / metres; 0 is infinity).
        pixel_arcmin: angular pitch of the PSF grid (the image's pixel pitch), arcmin.
        accommodation: diopters (>= 0) the eye focuses on top of its refraction.
        method: ``"rays"`` (histogram of wavefront-normal rays; for pure
            defocus its exact limit in closed form, ``vrtorch.psf.disk``) or
            ``"wave"`` (Fourier optics, diffraction included).
        rays: pupil samples per wavelength group for ``"rays"`` (stratified:
            rounded to a square; for several wavelengths split evenly among them).
        rays_at_px: None gives every slice ``rays``. A width W (pixels) makes
            ``rays`` the count of a W px slice and keeps that density over each
            slice's own window: a slice w px wide gets the fewest of ``rays``,
            ``rays / 2``, ``rays / 4``, ... (each a square for stratified
            sampling) that is at least ``rays (w / W)^2``, and never fewer
            than ``MIN_SLICE_RAYS`` (its histogram's noise per pixel, and its L1
            error, stay those of the W px slice). A slice's count depends on its
            own window only, so its numbers do not depend on the other slices.
        channels: ``"mono"`` (luminance) or ``"rgb"`` (display primaries x V(lambda)).
        wavelengths_nm: wavelengths to integrate; default 555 nm for mono,
            400..700 nm every 20 nm for rgb. The eye's refraction at each is
            shifted by the LCA from the coefficients' reference wavelength.
        size: odd PSF width in pixels; ``None`` picks the smallest holding every
            depth's support.
        seed: seed of the ray sampling (results are deterministic for a seed).
        pupil_mm: render with a smaller pupil than the measured one (exact rescale).
        stiles_crawford: apodise the pupil with 10^(-0.041 r^2).
        chromatic_aberration: apply the eye's longitudinal chromatic aberration;
            default True for an eye (Wavefront), False for a ThinLens (cameras
            are achromatised), whose colour channels then differ by diffraction only.
        memory_limit_bytes: refuse (``ArgumentError``) a stack whose estimated
            peak memory (``vrtorch.psf.memory.psf_stack_bytes``) exceeds this;
            default ``vrtorch.psf.memory.default_memory_limit(device)``: half
            the physical memory, 90% of a GPU's.

    Returns:
        ``PSFStack`` with ``psf`` of shape (D, C, size, size), each slice summing to 1.
        ``meta["support_px"]`` is the width that holds every depth (what
        ``size=None`` picks); a smaller ``size`` is a window, and
        ``meta["window_energy"]`` says how much of each slice it held.

    Raises:
        PSFTooWideError: ``size=None`` and the PSF needs more than
            ``MAX_PSF_SIZE`` pixels (the message names the coefficient or the
            defocus range responsible and the pitch that fits).
        ArgumentError: the estimated memory exceeds the limit (the message
            gives both and the most rays or depths that fit), or a bad seed.

    >>> eye = Wavefront.from_refraction(-1.0, pupil_mm=4.0)
    >>> stack = psf_stack(eye, [0.0, 1.0], pixel_arcmin=1.0, rays=10_000)
    >>> tuple(stack.psf.shape)
    (2, 1, 17, 17)
    """
    job = _prepare(optics, proximities, pixel_arcmin, accommodation=accommodation, method=method,
                   rays=rays, channels=channels, wavelengths_nm=wavelengths_nm, size=size, seed=seed,
                   pupil_mm=pupil_mm, stiles_crawford=stiles_crawford, sampling=sampling,
                   display=display, oversample=oversample, chromatic_aberration=chromatic_aberration,
                   memory_limit_bytes=memory_limit_bytes, rays_at_px=rays_at_px)
    if job.mode == "rays":
        return _finish(job, *_trace([job], job.meta["seed"], stiles_crawford, sampling)[0])
    return _finish(job, *_compute(job, oversample))


def _trace(jobs: list, seed: int, stiles_crawford: bool, sampling: str) -> list[tuple]:
    """Ray PSFs ``(spectral (D, L, size, size), window energy (D, L))`` of ray
    jobs of one dtype and device. The slices that get the same number of rays
    are traced together, for every eye at once (``ray_psfs_many``), from a
    generator seeded afresh with ``seed``: a slice's numbers depend on its own
    ray count, never on which other slices or eyes are computed with it."""
    out: list = [None] * len(jobs)
    for n in sorted({n for job in jobs for n in job.slice_rays}, reverse=True):
        picks = [(e, [d for d, m in enumerate(job.slice_rays) if m == n]) for e, job in enumerate(jobs)]
        picks = [(e, idx) for e, idx in picks if idx]
        g = torch.Generator(device=jobs[0].wf.device).manual_seed(seed)
        results = ray_psfs_many([jobs[e].wf for e, _ in picks], [jobs[e].defocus[idx] for e, idx in picks],
                                [jobs[e].size for e, _ in picks], jobs[0].pitch * 1e3, rays=n, generator=g,
                                stiles_crawford=stiles_crawford, sampling=sampling,
                                windows=[[jobs[e].own[d] for d in idx] for e, idx in picks],
                                gradients=[jobs[e].gradient for e, _ in picks])
        for (e, idx), (spectral, energy) in zip(picks, results):
            if len(idx) == len(jobs[e].slice_rays):  # every slice at one count: as traced
                out[e] = (spectral, energy)
                continue
            if out[e] is None:
                out[e] = (spectral.new_zeros((len(jobs[e].slice_rays),) + spectral.shape[1:]),
                          energy.new_zeros((len(jobs[e].slice_rays),) + energy.shape[1:]))
            out[e][0][idx], out[e][1][idx] = spectral, energy
    return out


MIN_SLICE_RAYS = 4096  # the fewest rays (all wavelength groups together) rays_at_px gives a slice


def slice_ray_counts(sampled: int, windows: list[int], at_px: int | None, sampling: str,
                groups: int = 1) -> list[int]:
    """Rays per wavelength group of each slice (see ``psf_stack``'s ``rays_at_px``):
    ``sampled`` for all, or the fewest of the halving levels of ``sampled``
    that keeps its density over an ``at_px`` slice (``groups`` wavelength
    groups of them at least ``MIN_SLICE_RAYS``)."""
    if at_px is None:
        return [sampled] * len(windows)
    levels = [sampled]
    while True:
        n = levels[-1] // 2
        n = round(math.sqrt(n)) ** 2 if sampling == "stratified" else n
        if n * groups < MIN_SLICE_RAYS or n >= levels[-1]:
            break
        levels.append(n)
    return [min((n for n in levels if n >= sampled * (w / at_px) ** 2), default=sampled) for w in windows]


def psf_stacks(optics, proximities, pixel_arcmin: float, **kwargs) -> list[PSFStack]:
    """:func:`psf_stack` for many eyes or cameras in one call: stack ``e`` is
    ``psf_stack(optics[e], proximities[e], pixel_arcmin, **kwargs)`` (to
    rounding), with ``proximities`` one (D,) list for all or one list per eye.

    Ray stacks share their work: every eye of a call draws the same rays
    (the seed's), so the pupil is sampled once and the slopes of all eyes come
    from one evaluation of the Zernike monomials and one matrix product
    (``vrtorch.psf.rays.ray_psfs_many``); what is left per eye is its
    histogram. Wave and closed-form stacks are computed one by one. Stacks of
    different eyes have their own sizes (each holds its own support); a
    common ``size`` in ``kwargs`` gives them one shape, ``(E, D, C, h, w)``
    with ``torch.stack``.

    >>> eyes = [Wavefront.from_zernike({(2, 0): c, (4, 0): 0.1}, pupil_mm=5.0) for c in (0.5, 1.0)]
    >>> [tuple(s.psf.shape) for s in psf_stacks(eyes, [0.0], pixel_arcmin=1.0, rays=10_000, size=41)]
    [(1, 1, 41, 41), (1, 1, 41, 41)]
    """
    optics = list(optics)
    if not optics:
        raise ArgumentError("optics: expected at least one Wavefront or ThinLens, got none")
    per_eye = _per_eye_proximities(proximities, len(optics))
    probe = PupilProbe()  # one set of sizing points (and their powers) for every eye
    jobs = [_prepare(o, p, pixel_arcmin, **kwargs, probe=probe) for o, p in zip(optics, per_eye)]
    out: list[PSFStack | None] = [None] * len(jobs)
    groups: dict[tuple, list[int]] = {}
    for e, job in enumerate(jobs):
        if job.mode == "rays":
            groups.setdefault((job.wf.dtype, str(job.wf.device)), []).append(e)
        else:
            out[e] = _finish(job, *_compute(job, kwargs.get("oversample")))
    for members in groups.values():
        for chunk in _ray_chunks(members, jobs):
            results = _trace([jobs[e] for e in chunk], jobs[chunk[0]].meta["seed"],
                             kwargs.get("stiles_crawford", False), kwargs.get("sampling", "stratified"))
            for e, (spectral, energy) in zip(chunk, results):
                out[e] = _finish(jobs[e], spectral, energy)
    return out


RAY_BATCH_BYTES = 256 << 20  # slopes held at once by a batch of eyes (16 bytes a ray each)


def _ray_chunks(members: list[int], jobs) -> list[list[int]]:
    """Eyes in runs whose traced slopes fit ``RAY_BATCH_BYTES``."""
    per_eye = 16 * jobs[members[0]].sampled
    step = max(1, RAY_BATCH_BYTES // max(per_eye, 1))
    return [members[i:i + step] for i in range(0, len(members), step)]


def _per_eye_proximities(proximities, E: int) -> list:
    """One proximity list per eye: the same (D,) for all, or E lists."""
    if isinstance(proximities, torch.Tensor):
        if proximities.ndim <= 1:
            return [proximities] * E
        rows = list(proximities)
    else:
        items = list(proximities)
        if not items or not isinstance(items[0], (list, tuple, torch.Tensor)):
            return [items] * E
        rows = items
    if len(rows) != E:
        raise ArgumentError(f"proximities: expected one list for all eyes or one per eye ({E}), "
                            f"got {len(rows)} lists")
    return rows


@dataclass(frozen=True)
class _Job:
    """One stack, checked and sized, before any PSF is computed."""

    wf: Wavefront
    prox: torch.Tensor
    lam: torch.Tensor
    weights: torch.Tensor  # (C, L)
    defocus: torch.Tensor  # (D, L)
    size: int
    pitch: float  # rad
    mode: str  # "rays", "disk" or "wave"
    sampled: int
    own: list
    extents: list
    accommodation: float
    pixel_arcmin: float
    channels: str
    meta: dict
    slice_rays: list  # rays per wavelength group of each slice ("rays" mode)
    gradient: MonomialGradient | None  # grad W as polynomials (order <= MAX_ORDER)


def _prepare(optics, proximities, pixel_arcmin: float, *, accommodation: float = 0.0,
             method: str = "rays", rays: int = DEFAULT_RAYS, channels: str = "mono",
             wavelengths_nm=None, size: int | None = None, seed: int = 0,
             pupil_mm: float | None = None, stiles_crawford: bool = False,
             sampling: str = "stratified", display: str = DEFAULT_DISPLAY,
             oversample: int | None = None, chromatic_aberration: bool | None = None,
             memory_limit_bytes: int | None = None, rays_at_px: int | None = None,
             probe: PupilProbe | None = None) -> _Job:
    """Check a psf_stack call, size its slices and its memory (refusing what
    does not fit), and say how it is computed. ``probe``: the pupil points
    that size the slices, shared by the eyes of a ``psf_stacks`` call."""
    wf = as_wavefront(optics, pupil_mm)
    dtype, device = wf.dtype, wf.device
    prox = torch.as_tensor(proximities, dtype=dtype, device=device).reshape(-1)
    if prox.numel() == 0:
        raise OpticsError("proximities: expected at least one proximity (diopters), got none")
    check_finite("proximities", prox)
    pitch = check_range("pixel_arcmin", pixel_arcmin, 0.0, 10800.0, "arcmin", low_open=True) * ARCMIN_RAD
    check_range("accommodation", accommodation, 0.0, 30.0, "D")
    if method not in ("rays", "wave"):
        raise OpticsError(f"method: expected 'rays' or 'wave', got {method!r}")
    if as_integer(rays) is None or rays < 1:
        raise OpticsError(f"rays: expected a positive integer, got {rays!r}")
    if rays_at_px is not None and (as_integer(rays_at_px) is None or not 1 <= rays_at_px <= MAX_PSF_SIZE):
        raise OpticsError(f"rays_at_px: expected None or a width in 1..{MAX_PSF_SIZE} pixels, "
                          f"got {rays_at_px!r}")
    if as_integer(seed) is None or not 0 <= seed <= MAX_SEED:
        raise ArgumentError(f"seed: expected an integer in [0, 2^63 - 1], got {seed!r}")
    seed = as_integer(seed)  # 31.0 or a numpy integer: the int the generator and the record take
    lam = torch.as_tensor(rendered_wavelengths_nm(channels, wavelengths_nm), dtype=dtype)
    weights = torch.as_tensor(channel_weights(channels, lam.numpy(), display), dtype=dtype,
                              device=device)  # (C, L)
    if chromatic_aberration is None:
        chromatic_aberration = not isinstance(optics, ThinLens)
    chroma = _chroma(wf, lam, chromatic_aberration)
    given = size
    # The eye's gradient polynomials, made once: they size its slices and trace its rays.
    gradient = MonomialGradient(wf.coefficients) if wf.max_order <= MAX_ORDER else None
    defocus, size, support, traced = _support(wf, prox, accommodation, chroma, pixel_arcmin, method,
                                              float(lam.min()), size, probe=probe, gradient=gradient)
    D, L = defocus.shape
    rays = as_integer(rays)
    pitch_margin = _margin(wf, method, pitch, float(lam.min()))
    sampled, own = 0, None
    # Pure defocus is a disk: exact without rays (no apodisation, no gradient wanted).
    closed_form = (method == "rays" and not stiles_crawford and is_pure_defocus(wf)
                   and not wf.coefficients.requires_grad)
    if method == "rays":
        per_group = max(1, rays // L)
        sampled = 0 if closed_form else round(math.sqrt(per_group)) ** 2 if sampling == "stratified" else per_group
    else:
        # Wave depths cost far more than tracing them: their own windows are known
        # before the estimate, which holds each slice at its width. The widest
        # window's sampling bounds the transform's temporaries.
        own, extents = _own_windows(wf, defocus, pitch, pitch_margin, None if given is None else size, traced)
        widest = wave_sampling(wf.pupil_mm, float(lam.min()), pitch, size, max(extents) * pitch, oversample)

    def need(depths=D, rays_=None):
        return psf_stack_bytes(method=method, depths=depths, wavelengths=L, channels=weights.shape[0],
                               size=size, dtype=dtype, max_order=wf.max_order,
                               rays=sampled if rays_ is None else rays_, stiles_crawford=stiles_crawford,
                               **({} if method == "rays" else dict(pupil_samples=widest.pupil_samples,
                                                                   oversample=widest.oversample,
                                                                   windows=own)))

    limit = default_memory_limit(device) if memory_limit_bytes is None else check_range(
        "memory_limit_bytes", memory_limit_bytes, 0, math.inf, "bytes", error=ArgumentError, low_open=True)
    if need() > limit:
        raise _too_much_memory(need, limit, memory_limit_bytes is None, torch.device(device), method,
                               D, L, size, rays, sampled if method == "rays" else widest.pupil_samples,
                               pixel_arcmin)
    if own is None:
        own, extents = _own_windows(wf, defocus, pitch, pitch_margin, None if given is None else size, traced)

    meta = {"method": method, "channels": channels, "wavelengths_nm": lam.tolist(),
            "reference_nm": wf.wavelength_nm, "pupil_mm": wf.pupil_mm,
            "coefficients_um": wf.coefficients.detach().tolist(), "stiles_crawford": stiles_crawford,
            "chromatic_aberration": bool(chromatic_aberration),
            "seed": seed, "display": display if channels == "rgb" else None, "support_px": support}
    if closed_form:
        meta.update(rays=0, sampling="closed form: disk (as rays splat it)")
    elif method == "rays":
        meta.update(rays=sampled, sampling=sampling)
    mode = "disk" if closed_form else method
    slice_rays = slice_ray_counts(sampled, own, rays_at_px, sampling, L) if mode == "rays" else []
    if rays_at_px is not None and mode == "rays":
        meta.update(rays_at_px=int(rays_at_px), slice_rays=slice_rays)
    return _Job(wf, prox, lam, weights, defocus, size, pitch, mode, sampled, own, extents,
                float(accommodation), float(pixel_arcmin), channels, meta, slice_rays, gradient)


def _compute(job: _Job, oversample: int | None) -> tuple[torch.Tensor, torch.Tensor]:
    """(spectral PSFs (D, L, size, size), window energy (D, L)) of a closed-form
    or wave job (ray jobs are traced by the callers, alone or in batches)."""
    wf, size, D, L = job.wf, job.size, *job.defocus.shape
    if job.mode == "disk":
        return disk_psfs(wf, job.defocus, size, job.pitch * 1e3, windows=job.own)
    spectral = torch.zeros((D, L, size, size), dtype=wf.dtype, device=wf.device)
    energy = torch.empty((D, L), dtype=wf.dtype, device=wf.device)
    grids = []
    for w in sorted(set(job.own)):  # one transform per window size
        idx = [d for d in range(D) if job.own[d] == w]
        grid = wave_sampling(wf.pupil_mm, float(job.lam.min()), job.pitch, w,
                             max(job.extents[d] for d in idx) * job.pitch, oversample)
        psf_w, energy_w = wave_psfs(wf, job.defocus[idx].reshape(-1), job.lam.repeat(len(idx)), w,
                                    job.pitch, grid, stiles_crawford=job.meta["stiles_crawford"])
        o = (size - w) // 2
        spectral[idx, :, o:o + w, o:o + w] = psf_w.reshape(len(idx), L, w, w)
        energy[idx] = energy_w.reshape(len(idx), L)
        grids.append(grid)
        del psf_w
    job.meta.update(oversample=grids[-1].oversample, pixel_margin=max(g.margin for g in grids),
                    pupil_samples=max(g.pupil_samples for g in grids),
                    pixel_error=max(g.pixel_error for g in grids))
    return spectral, energy


def _finish(job: _Job, spectral: torch.Tensor, energy: torch.Tensor) -> PSFStack:
    """The stack from spectral PSFs: channel weighting, each depth normalised
    over its own window."""
    weights, own, size = job.weights, job.own, job.size
    D = job.defocus.shape[0]
    meta = dict(job.meta)
    # Fraction of each depth's (spectrally weighted) energy inside the window.
    meta["window_energy"] = (energy @ weights.T).min(dim=1).values.tolist()
    meta["windows"] = own  # each depth's own odd width (zero outside it)
    c = size // 2
    psf = torch.zeros((D, weights.shape[0], size, size), dtype=job.wf.dtype, device=job.wf.device)
    for d in range(D):  # per depth, over its own window (see `own` above)
        r = own[d] // 2
        p = torch.einsum("cl,lhw->chw", weights, spectral[d, :, c - r:c + r + 1, c - r:c + r + 1])
        total = p.sum(dim=(-2, -1), keepdim=True)
        if not bool((total > 0).all()):
            # A window far smaller than the PSF that no ray reached: nothing to normalise.
            raise OpticsError(f"the PSF at {float(job.prox[d]):.4g} D has no light in its {own[d]} px window "
                              f"({meta.get('rays')} rays): use more rays or a larger size")
        psf[d, :, c - r:c + r + 1, c - r:c + r + 1] = p / total
    names = ("Y",) if job.channels == "mono" else ("R", "G", "B")
    return PSFStack(psf, job.prox, job.pixel_arcmin, job.accommodation, names, meta)


def _round3(value: float, *, up: bool) -> float:
    """``value`` to 3 significant figures, rounded up or down (so that a bound
    quoted in a message still holds)."""
    if value == 0 or not math.isfinite(value):
        return value
    step = 10.0 ** (math.floor(math.log10(abs(value))) - 2)
    return float(f"{(math.ceil if up else math.floor)(value / step) * step:.3g}")


def _fits(extent_px: float, margin_px: float) -> bool:
    return 2 * math.ceil(extent_px + margin_px) + 1 <= MAX_PSF_SIZE


def _too_wide(wf: Wavefront, prox, accommodation: float, chroma, pixel_arcmin: float, support: int,
              method: str, lam_mm: float) -> PSFTooWideError:
    """Say why the PSF needs ``support`` pixels: the eye's own coefficients or the
    defocus range, what would fit, and the finest pitch at which it does."""
    pitch = pixel_arcmin * ARCMIN_RAD
    pitch_mrad = pitch * 1e3
    diffraction = 10 * lam_mm / wf.pupil_mm  # rad: the wave margin of psf_stack
    margin = 1.0 if method == "rays" else max(2.0, diffraction / pitch)
    half = (MAX_PSF_SIZE - 1) // 2

    def extent_px(relative):  # relative proximities P - A, each seen at every wavelength
        d = torch.as_tensor(relative, dtype=wf.dtype, device=wf.device).reshape(-1, 1) + chroma
        return ray_extent_px(wf, d.reshape(-1), pitch_mrad)

    rel = prox - accommodation
    reach = extent_px([float(rel.min()), float(rel.max())]) * pitch  # rad
    own = extent_px([0.0])
    if method == "rays":
        finest = reach / (half - 1)
    else:
        finest = max(reach / (half - 2), (reach + diffraction) / half)
    finest_arcmin = _round3(finest / ARCMIN_RAD * (1 + 1e-6), up=True)  # a pitch that does fit
    head = (f"PSF too wide: it needs {support} px across (at most {MAX_PSF_SIZE}) at pixel_arcmin="
            f"{pixel_arcmin:g}: ")
    if not _fits(own, margin):
        terms = [(abs(v), n, m, v) for j, v in enumerate(wf.coefficients.tolist())
                 for n, m in [ansi_to_nm(j)] if n > 0 and v != 0]
        _, n, m, v = max(terms)
        cause = (f"the eye's coefficients alone spread rays {own * pixel_arcmin:.4g} arcmin from the "
                 f"centre (largest: Z{n}_{m} = {v:g} µm over the {wf.pupil_mm:g} mm pupil)")
    else:
        def fits(r):
            return _fits(extent_px([r]), margin)

        def edge(inside: float, outside: float) -> float:  # bisection: the extent is convex in r
            for _ in range(60):
                mid = 0.5 * (inside + outside)
                inside, outside = (mid, outside) if fits(mid) else (inside, mid)
            return inside

        # The extent is convex in r and fits at r = 0 (the coefficients alone), so what
        # fits is an interval around 0; only the sides the request overshoots are searched.
        lo, hi = float(rel.min()), float(rel.max())
        up = _round3(edge(0.0, hi) + accommodation, up=False) if hi > 0 and not fits(hi) else None
        down = _round3(edge(0.0, lo) + accommodation, up=True) if lo < 0 and not fits(lo) else None
        if up is not None and down is not None:
            fit = f"proximities {down:g}..{up:g} D fit"
        elif up is not None:
            fit = f"proximities up to {up:g} D (objects beyond {1 / up:.3g} m) fit" if up > 0 else \
                f"proximities up to {up:g} D fit"
        else:
            fit = f"proximities down to {down:g} D fit"
        near = float(prox.max())
        nearest = f" (objects at {1 / near:.3g} m)" if near > 0 else ""
        cause = (f"proximities {float(prox.min()):g}..{near:g} D{nearest} at accommodation "
                 f"{accommodation:g} D defocus rays up to {reach / ARCMIN_RAD:.4g} arcmin from the "
                 f"centre; at this pitch {fit}")
    return PSFTooWideError(f"{head}{cause}; use a coarser pixel_arcmin (at least "
                           f"{finest_arcmin:g} fits)", finest_arcmin)


def _too_much_memory(need, limit: float, default: bool, device: torch.device, method: str, D: int,
                     L: int, size: int, rays: int, samples: int, pixel_arcmin: float) -> ArgumentError:
    """Say how much memory the stack needs, the limit, and the largest request that fits."""

    def largest(f, high: int) -> int:  # largest k in [0, high] with f(k) <= limit (f increasing)
        low = 0
        while low < high:
            mid = (low + high + 1) // 2
            low, high = (mid, high) if f(mid) <= limit else (low, mid - 1)
        return low

    total = need()
    where = (f"the default, {'90% of the GPU' if device.type == 'cuda' else 'half the physical memory'}"
             f"; memory_limit_bytes or --memory-gb changes it" if default else "memory_limit_bytes")
    head = (f"psf_stack: expected to need {format_bytes(total)} of memory, more than the limit of "
            f"{format_bytes(limit)} ({where})")
    if method == "rays" and need(rays_=1) <= limit:
        fit = largest(lambda k: need(rays_=k), samples)
        per = f" ({samples:,} per wavelength x {L})" if L > 1 else ""
        return ArgumentError(f"{head}: rays: {rays:,} requested{per}; at most {fit * L:,} fit")
    if need(depths=1) <= limit:
        fit = largest(lambda k: need(depths=k), D)
        return ArgumentError(f"{head}: proximities: {D:,} depths x {L} wavelength(s) of {size} x "
                             f"{size} px; at most {fit:,} depths fit")
    grid = f"a {samples} x {samples} pupil grid" if method == "wave" else f"{size} x {size} px"
    return ArgumentError(f"{head}: one depth alone needs {format_bytes(need(depths=1))} ({grid} at "
                         f"pixel_arcmin={pixel_arcmin:g}); use a coarser pixel_arcmin, a smaller "
                         f"pupil or less defocus")
