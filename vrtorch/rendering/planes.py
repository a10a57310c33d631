"""render_planes_reference(): the ground truth for occlusion, by accumulating views.

A scene of fronto-parallel RGBA planes (``vrtorch.scenes.layered.Plane``) is
shift-invariant per plane, so its image through an eye or camera is exact in
geometric optics without layers, fill or any approximation of occlusion:

1. Sample the pupil with uniform density over the disk (stratified: a jittered
   grid mapped area-preservingly to the disk), optionally weighted by the
   Stiles-Crawford factor.
2. A ray through pupil point ``x = (x, y)`` mm leaves at angle
   ``u = grad W_eff(x)`` mrad (PHYSICS.md), with ``W_eff`` the eye's full
   wavefront plus the defocus ``P - A`` of the plane's proximity P (plus the
   chromatic shift at the ray's wavelength), whose gradient is
   ``-(P - A + R(lambda) - R(lambda_ref)) x``. The view through that pupil
   point shows every plane moved by its own ``u`` (a point source at
   direction ``theta`` lands at ``theta + u``, exactly as the ray PSF is the
   histogram of ``u``): pixel ``theta`` sees plane content at ``theta - u``,
   i.e. ``u_x / pitch`` columns to the left and ``u_y / pitch`` rows down
   (rows grow downwards, y up). Planes are sampled bilinearly there, in
   premultiplied colour and alpha.
3. The view is composited near over far with the planes' alphas (the 'over'
   operator at every pupil point is exact for planes: nothing is filled or
   guessed), and views are averaged over the pupil.

Bilinear sampling at ``theta - u`` equals convolving with a PSF whose ray at
``u`` is splatted bilinearly, so one plane reduces exactly to a convolution
with vrtorch's ray PSF of the same rays; independent rays agree within the
reported noise (tests/render/test_planes.py).

The pixel grid has constant angular pitch (the pitch at the image centre,
PHYSICS.md), like the PSFs: the truth is shift-invariant, as ``render`` is.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from vrtorch.errors import ArgumentError, ShapeError, check_choice, check_range
from vrtorch.optics.camera import ThinLens
from vrtorch.psf import as_wavefront
from vrtorch.psf.stack import ARCMIN_RAD
from vrtorch.rendering.inputs import unscale, work_scale
from vrtorch.rendering.pupil import pupil_rays, shift_px
from vrtorch.scenes.layered import near_to_far, pinhole_view, plane_margin

__all__ = ["render_planes_reference", "PlanesReference"]

# A weight (transmittance, coverage) at or below this is treated as zero in the
# masks; float rounding of products of (1 - alpha) stays far below it.
MASK_EPS = 1e-6


@dataclass(frozen=True, eq=False)
class PlanesReference:
    """The truth of a plane scene and what a single-view method gets from it.

    Attributes:
        image: (1, C, H, W) the blurred image (mean of ``replicates``
            independent stratified estimates).
        noise: (1, C, H, W) its standard error per pixel: the standard
            deviation of the replicate estimates over ``sqrt(replicates)``.
        pinhole: (1, C, H, W) the view through the pupil centre with every
            plane unshifted (the input image of ``render``).
        depth_m: (1, 1, H, W) its depth map (the plane contributing most to
            each pixel, ``inf`` where none does).
        determined: (1, 1, H, W) bool, pixels whose truth depends only on
            content visible in the pinhole view: for every pupil sample and
            every plane still visible at the pixel through the nearer ones
            (transmittance > ``MASK_EPS``), the plane's texels sampled there
            are inside the frame and not covered (alpha > ``MASK_EPS``) by any
            nearer plane in the pinhole view. Elsewhere the truth depends on
            content a single view cannot know: behind occluders or outside
            the frame.
        in_frame: (1, 1, H, W) bool, pixels whose truth depends on no content
            outside the frame (the same rule for texels outside the frame only).
        coverage: (1, K, H, W) pupil-averaged visible weight of each plane
            (in the order given), summing to the total alpha at each pixel;
            over all wavelengths alike. With a white plane over black it is
            the image itself.
        mixed: (1, 1, H, W) bool, pixels that see more than one plane over
            the pupil (coverage > ``MASK_EPS`` for two or more): the
            neighbourhood of depth edges where occlusion acts.
        samples: pupil samples (rays) in all, over every replicate and wavelength.
        replicates: independent stratified sample sets.
        pixel_arcmin: pixel pitch, arcmin.
        max_shift_px: largest shift of any plane over the pupil, pixels.
    """

    image: Tensor
    noise: Tensor
    pinhole: Tensor
    depth_m: Tensor
    determined: Tensor
    in_frame: Tensor
    coverage: Tensor
    mixed: Tensor
    samples: int
    replicates: int
    pixel_arcmin: float
    max_shift_px: float

    @property
    def noise_rms(self) -> float:
        """RMS over pixels and channels of the standard error."""
        return float(self.noise.square().mean().sqrt())

    @property
    def noise_max(self) -> float:
        return float(self.noise.max())


def _sample(stack: Tensor, rows: Tensor, cols: Tensor, H: int, W: int) -> Tensor:
    """Bilinear samples of ``stack`` (ch, h, w) on shifted frames: output pixel
    (i, j) of ray n is ``stack`` at texture position (rows_n + i, cols_n + j)
    (pixel centres at integers); returns (ch, n, H, W)."""
    ch, h, w = stack.shape
    n = rows.numel()
    r = rows[:, None] + torch.arange(H, dtype=rows.dtype, device=rows.device)  # (n, H)
    c = cols[:, None] + torch.arange(W, dtype=cols.dtype, device=cols.device)  # (n, W)
    # grid_sample's align_corners=True puts -1 and +1 on the centres of the end pixels.
    grid = torch.stack([(c * (2 / (w - 1)) - 1)[:, None, :].expand(n, H, W),
                        (r * (2 / (h - 1)) - 1)[:, :, None].expand(n, H, W)], dim=-1)
    out = F.grid_sample(stack[None].expand(n, -1, -1, -1), grid.to(stack.dtype), mode="bilinear",
                        align_corners=True)
    return out.transpose(0, 1)


def render_planes_reference(planes, optics, *, fov_deg: float, width: int, height: int,
                            accommodation: float = 0.0, pupil_mm: float | None = None,
                            samples: int = 4096, replicates: int = 4, seed: int = 0,
                            channels: str | None = None, stiles_crawford: bool = False,
                            chunk_elements: int = 1 << 24) -> PlanesReference:
    """Exact (geometric-optics) image of fronto-parallel planes through an eye or camera.

    Args:
        planes: ``Plane`` s (``vrtorch.scenes.layered``), any order; each
            texture ``(C, height + 2m, width + 2m)`` with one margin m for all.
        optics: ``Wavefront`` (an eye, its full wavefront) or ``ThinLens``.
        fov_deg: horizontal field of view of the frame, degrees.
        width, height: frame size, pixels.
        accommodation: diopters (>= 0) the eye focuses on top of its refraction.
        pupil_mm: render pupil (<= the measured one); default the measured one.
        samples: pupil samples in all; split evenly into ``replicates``
            stratified sets and, for chromatic RGB, 16 wavelength groups each
            (every set rounded to the nearest square).
        replicates: independent sample sets (>= 2), for the noise estimate.
        seed: seed of the pupil sampling (results are deterministic for a seed).
        channels: ``"mono"`` (every channel blurred at 555 nm) or ``"rgb"``
            (per-wavelength chromatic defocus, psf_stack's channel weights;
            needs C = 3); default ``"rgb"`` for a 3-channel scene seen by an
            eye, else mono, as ``vrtorch.render``.
        stiles_crawford: weight rays by ``10^(-0.041 r^2)``.
        chunk_elements: rays are processed in chunks of about this many
            sampled values.

    Returns:
        ``PlanesReference`` (dtype and device of the planes' textures).

    Raises:
        ArgumentError: bad arguments, or a texture margin smaller than the
            largest shift (the message gives the margin needed).
    """
    planes = list(planes)
    m = plane_margin(planes, width, height)
    ref = planes[0].colour
    dtype, device = ref.dtype, ref.device
    C = ref.shape[0]
    wf = as_wavefront(optics, pupil_mm)
    is_eye = not isinstance(optics, ThinLens)
    check_range("accommodation", accommodation, 0.0, 30.0, "D", error=ArgumentError)
    check_range("fov_deg", fov_deg, 0.0, 179.0, "degrees", error=ArgumentError, low_open=True)
    if channels is None:
        channels = "rgb" if (C == 3 and is_eye) else "mono"
    check_choice("channels", channels, ("mono", "rgb"))
    if channels == "rgb" and C != 3:
        raise ShapeError("planes[0].colour", "(3, h, w) for channels='rgb'", ref.shape)
    for name, v, low in (("samples", samples, 1), ("replicates", replicates, 2)):
        if not (isinstance(v, int) and v >= low):
            raise ArgumentError(f"{name}: expected an integer >= {low}, got {v!r}")
    pitch = 2 * math.tan(math.radians(fov_deg) / 2) / width * 1e3  # mrad per pixel

    rays = pupil_rays(wf, samples=samples, replicates=replicates, channels=channels,
                      chromatic=is_eye, C=C, seed=seed, stiles_crawford=stiles_crawford, dtype=dtype)
    L = rays.groups
    order = near_to_far(planes)
    prox = torch.tensor([planes[i].proximity for i in order], dtype=torch.float64)
    # Pixel shifts of every plane through every ray: (R, L, n, K), columns right, rows down.
    defocus = (prox - accommodation) + rays.chroma[None, :, None, None]
    shift_c, shift_r = shift_px(rays.x[..., None], rays.y[..., None], rays.gx[..., None],
                                rays.gy[..., None], defocus, pitch)
    n = rays.per_set
    max_shift = float(torch.maximum(shift_c.abs(), shift_r.abs()).max())
    if max_shift >= m:
        raise ArgumentError(f"planes: the texture margin is {m} px but planes shift by up to "
                            f"{max_shift:.2f} px over the pupil; expected a margin of at least "
                            f"{math.floor(max_shift) + 1} px")

    # Per plane, near to far, on the texture grid: premultiplied colour, alpha, and
    # two indicators of content a single view lacks: covered by a nearer plane in
    # the pinhole view, and outside the frame.
    # Colours at a power-of-two scale (exact), as render does: sums of many rays'
    # colours overflow near the dtype's maximum and go subnormal below 2^-60.
    scale = work_scale(torch.stack([p.colour.detach().abs().amax() for p in planes]))
    h, w = ref.shape[-2:]
    outside = torch.ones(h, w, dtype=dtype, device=device)
    outside[m:m + height, m:m + width] = 0.0
    transmit = torch.ones(h, w, dtype=dtype, device=device)
    stacks = []
    for i in order:
        a = planes[i].alpha
        covered = (transmit < 1 - MASK_EPS).to(dtype)
        colour = planes[i].colour / scale if scale != 1.0 else planes[i].colour
        stacks.append(torch.cat([colour * a, a[None], covered[None], outside[None]]))
        transmit = transmit * (1 - a)

    K = len(planes)
    sums = torch.zeros(replicates, L, C, height, width, dtype=dtype, device=device)
    cover = torch.zeros(K, height, width, dtype=dtype, device=device)
    needs_hidden = torch.zeros(height, width, dtype=torch.bool, device=device)
    needs_outside = torch.zeros(height, width, dtype=torch.bool, device=device)
    ray_weight = torch.zeros(replicates, L, dtype=dtype, device=device)
    chunk = max(1, chunk_elements // ((C + 3) * height * width))
    for idx in range(replicates * L):
        rep, l = divmod(idx, L)
        sc, sr = shift_c[rep, l], shift_r[rep, l]
        wr = rays.weight[rep, l].to(dtype=dtype, device=device)
        ray_weight[rep, l] = wr.sum()
        for s0 in range(0, n, chunk):
            sl = slice(s0, s0 + chunk)
            T = None  # transmittance of the nearer planes, per ray and pixel
            for k, stack in enumerate(stacks):
                # Pixel theta sees the plane at theta - shift: texture index m + i - shift.
                v = _sample(stack, (m - sr[sl, k]).to(device), (m - sc[sl, k]).to(device),
                            height, width)  # (C + 3, n, H, W)
                seen = v[C] if T is None else T * v[C]  # the plane's visible weight
                colour = v[:C] if T is None else v[:C] * T
                sums[rep, l] += torch.einsum("n,cnhw->chw", wr[sl], colour)
                cover[order[k]] += torch.einsum("n,nhw->hw", wr[sl], seen)
                visible = torch.ones_like(v[C], dtype=torch.bool) if T is None else T > MASK_EPS
                needs_hidden |= (visible & (v[C + 1] > MASK_EPS)).any(0)
                needs_outside |= (visible & (v[C + 2] > MASK_EPS)).any(0)
                T = 1 - v[C] if T is None else T * (1 - v[C])
    # Each replicate: weighted ray mean per group, combined by the channel weights.
    means = sums / ray_weight[:, :, None, None, None]  # (R, L, C, H, W)
    estimates = torch.einsum("cl,rlchw->rchw", rays.channel_weights.to(device), means)
    image = unscale(estimates.mean(0), scale)
    noise = unscale(estimates.std(0) / math.sqrt(replicates), scale)
    cover = cover / ray_weight.sum()
    pinhole, depth = pinhole_view(planes, width, height)
    return PlanesReference(
        image=image[None], noise=noise[None], pinhole=pinhole, depth_m=depth,
        determined=~(needs_hidden | needs_outside)[None, None], in_frame=~needs_outside[None, None],
        coverage=cover[None], mixed=((cover > MASK_EPS).sum(0) >= 2)[None, None],
        samples=n * replicates * L, replicates=replicates,
        pixel_arcmin=pitch / 1e3 / ARCMIN_RAD, max_shift_px=max_shift)
