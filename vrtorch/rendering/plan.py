"""RenderPlan: what a render will do, decided before any pixel is blurred.

``plan_render`` reads the depth map (never the colours) and the optics and
decides everything the renderer does or skips: the layer grid (spacing, and
the anchor on the eye's far point so in-focus content falls on a layer),
which layers receive weight and where, the PSFs to request, each layer's
convolution path (copy, direct, FFT, FFT on a coarser grid) and FFT sizes,
the margin and border mode, and where occlusion work is needed (near depth
jumps only). Before PSFs exist their sizes are upper bounds (each slice's
geometric window); ``with_kernels`` makes them exact. The plan prints as a
table, estimates its time and peak memory (``estimate``), and is what
``execute`` carries out.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import torch
from torch import Tensor

from vrtorch.errors import ArgumentError, check_finite, check_range
from vrtorch.optics.camera import ThinLens
from vrtorch.optics.chromatic import default_channels
from vrtorch.psf import PSFStack, as_wavefront
from vrtorch.psf.build import PSFTooWideError
from vrtorch.psf.request import PSFRequest
from vrtorch.psf.stack import ARCMIN_RAD
from vrtorch.rendering.convolve import conv_path, fft_shape, is_delta, lowres_factor
from vrtorch.rendering.inputs import (check_inputs, check_settings, fov_for_pitch, pixel_arcmin_for,
                                      proximity_map)
from vrtorch.rendering.layers import layer_census, layer_coordinate
from vrtorch.rendering.settings import DEFAULT_MEMORY_BYTES, JUMP_BLUR_PX, MAX_LAYERS, QUALITY, RAYS_AT_PX
from vrtorch.rendering.warp import WarpPlan, plan_warp

__all__ = ["LayerPlan", "JobPlan", "RenderPlan", "plan_render", "plan_layers", "psf_settings",
           "has_depth_jumps", "check_stack", "stack_kernels", "request_kernels", "with_fov"]

Box = tuple[int, int, int, int]  # (y0, y1, x0, x1), end exclusive


@dataclass(frozen=True)
class LayerPlan:
    """One depth layer: proximity ``anchor + index * spacing``.

    Attributes:
        index: layer index k.
        proximity: diopters.
        pixels: summed weight over the batch (soft-assigned pixels count fractionally).
        images: the images of the batch in which the layer has weight.
        boxes: for each of ``images``, the box of its weighted pixels, image coordinates.
        radius: PSF half-width, pixels (an upper bound until the PSFs are known).
        path: ``"copy"``, ``"direct"``, ``"fft"`` or ``"fft/f"`` (f times coarser grid).
    """

    index: int
    proximity: float
    pixels: float
    images: tuple[int, ...]
    boxes: tuple[Box, ...]
    radius: int
    path: str

    @property
    def psf_size(self) -> int:
        return 2 * self.radius + 1

    @property
    def why(self) -> str:
        """The reason for the path, in a few words."""
        if self.path == "copy":
            return "in focus: delta PSF, copied"
        if self.path == "direct":
            return f"{self.psf_size} px kernel: direct convolution"
        if self.path == "fft":
            return "batched FFT"
        return f"radius {self.radius} px: FFT on a {self.path[4:]}x coarser grid"


@dataclass(frozen=True)
class JobPlan:
    """One convolution: a layer's crop of one image (padded coordinates)."""

    image: int
    layer: int
    box: Box
    path: str
    fft_shape: tuple[int, int] | None


@dataclass(frozen=True)
class RenderPlan:
    """A render, decided (see the module docs). Print it for a table.

    Attributes:
        shape: (B, C, H, W) of the image; dtype, device: of the image.
        pixel_arcmin: the image's pixel pitch; spacing: diopters between
            layers; anchor: proximity of layer 0 (the far point under the
            accommodation); accommodation: diopters.
        quality, assignment: the settings; crop_energy, lowres_radius,
            memory_bytes: what they imply.
        pupil_mm: the rendering pupil (None for a prepared stack without one).
        psf_channels: 1 (one PSF for all colour channels) or C.
        jump_layers: occlusion acts where neighbouring pixels' layer
            coordinates differ by more than this (a blur-diameter jump of
            JUMP_BLUR_PX pixels).
        occlusion: per image, whether it has any depth jump (fill and 'over'
            there); without one its layers simply add.
        layers: the used layers, far to near (ascending index).
        empty: layer indices within the used range that no pixel uses (never built).
        psf_request: what to compute (None when a prepared PSFStack is given);
            its slice i is ``layers[i]``.
        psf_exact: whether radii and paths come from the PSFs themselves.
    """

    shape: tuple[int, int, int, int]
    dtype: str
    device: str
    pixel_arcmin: float
    spacing: float
    anchor: float
    accommodation: float
    quality: str
    assignment: str
    crop_energy: float
    lowres_radius: int | None
    memory_bytes: int
    pupil_mm: float | None
    psf_channels: int
    jump_layers: float
    occlusion: tuple[bool, ...]
    layers: tuple[LayerPlan, ...]
    empty: tuple[int, ...] = ()
    psf_request: PSFRequest | None = field(default=None, repr=False)
    psf_exact: bool = False

    # ---------------------------------------------------------------- derived
    @property
    def margin(self) -> int:
        """Padding on every side: the widest PSF's radius."""
        return max((layer.radius for layer in self.layers), default=0)

    @property
    def border(self) -> str:
        """How the image is extended beyond its edges (no dark or bright borders)."""
        H, W = self.shape[-2:]
        return "reflect" if self.margin < min(H, W) else "replicate"

    def jobs(self) -> list[JobPlan]:
        """Every (image, layer) convolution, with a crop in padded coordinates
        that bounds what execution convolves: in an image without depth jumps
        the layer's pixels grown by its PSF radius (exact); with jumps, the
        pixels of the two slabs that share the layer (layers k - 1 and k)
        grown by the fill band through which they can show behind nearer
        blurred slabs plus the PSF radius (execution crops to the filled
        pixels, and convolves each slab's share as its own job)."""
        H, W = self.shape[-2:]
        m = self.margin
        out = []
        for b in range(self.shape[0]):
            present = [layer for layer in self.layers if b in layer.images]
            box_of = {layer.index: layer.boxes[layer.images.index(b)] for layer in present}
            r_of = {layer.index: layer.radius for layer in present}
            for i, layer in enumerate(present):
                k, r = layer.index, layer.radius
                y0, y1, x0, x1 = box_of[k]
                grow = r
                if self.occlusion[b]:
                    if k - 1 in box_of:
                        p0, p1, q0, q1 = box_of[k - 1]
                        y0, y1, x0, x1 = min(y0, p0), max(y1, p1), min(x0, q0), max(x1, q1)
                    slab_r = max(r_of.get(j, 0) for j in (k - 1, k, k + 1))
                    nearer = max(lp.radius for lp in present[i:])
                    grow = r + slab_r + nearer
                box = (max(0, y0 + m - grow), min(H + 2 * m, y1 + m + grow),
                       max(0, x0 + m - grow), min(W + 2 * m, x1 + m + grow))
                f = lowres_factor(r, self.lowres_radius)
                shape = fft_shape(box[1] - box[0], box[3] - box[2], r, f) \
                    if layer.path.startswith("fft") else None
                out.append(JobPlan(b, k, box, layer.path, shape))
        return out

    def estimate(self, model=None):
        """Estimated seconds and peak bytes (:class:`~vrtorch.rendering.cost.Estimate`)
        from ``model`` (default: the calibrated :data:`~vrtorch.rendering.cost.DEFAULT_COST`)."""
        from vrtorch.rendering.cost import DEFAULT_COST

        return (model or DEFAULT_COST).estimate(self)

    def with_kernels(self, kernels: dict[int, Tensor]) -> RenderPlan:
        """The plan with exact radii and paths from the cropped kernels
        ``{layer index: (C, k, k)}``."""
        layers = []
        for layer in self.layers:
            kernel = kernels[layer.index]
            size = kernel.shape[-1]
            layers.append(replace(layer, radius=size // 2,
                                  path=conv_path(size, is_delta(kernel), self.lowres_radius,
                                                getattr(torch, self.dtype))))
        return replace(self, layers=tuple(layers), psf_exact=True,
                       psf_channels=next(iter(kernels.values())).shape[0] if kernels else self.psf_channels)

    # ---------------------------------------------------------------- printing
    def __str__(self) -> str:
        B, C, H, W = self.shape
        bound = "" if self.psf_exact else " (PSF sizes are upper bounds until the PSFs exist)"
        lines = [f"plan: {B} x {W}x{H} px ({C} channels, {self.dtype}) at {self.pixel_arcmin:.3f} "
                 f"arcmin/px, quality {self.quality}, {self.assignment} layers every "
                 f"{self.spacing:.4g} D, accommodation {self.accommodation:g} D{bound}",
                 f"{'proximity D':>12} {'distance m':>11} {'pixels':>10} {'PSF':>5} {'path':>7}  why"]
        for layer in reversed(self.layers):  # near first, as read
            dist = f"{1 / layer.proximity:.3g}" if layer.proximity > 1e-9 else "inf"
            lines.append(f"{layer.proximity:12.4f} {dist:>11} {layer.pixels:10.0f} "
                         f"{layer.psf_size:5d} {layer.path:>7}  {layer.why}")
        jobs = self.jobs()
        ffts = sorted({j.fft_shape for j in jobs if j.fft_shape})
        lines.append(f"{len(self.layers)} layers, {len(jobs)} convolutions; FFT sizes "
                     + (", ".join(f"{a}x{b}" for a, b in ffts) or "none")
                     + f"; margin {self.margin} px ({self.border} borders); "
                     + f"{'mono PSFs shared by all channels' if self.psf_channels == 1 else 'one PSF per channel'}")
        skipped = []
        if self.empty:
            skipped.append(f"{len(self.empty)} empty layers never built")
        calm = [b for b, jumps in enumerate(self.occlusion) if not jumps]
        if calm:
            skipped.append(f"no occlusion work in {len(calm)} of {B} images (no depth jumps: layers add)")
        if skipped:
            lines.append("skipped: " + "; ".join(skipped))
        if self.psf_request is not None:
            r = self.psf_request
            lines.append(f"PSFs: {len(r.proximities)} slices, {r.method}, {r.channels}, "
                         f"{r.rays} rays{f' at {r.rays_at_px} px' if r.rays_at_px else ''}, "
                         f"crop {r.crop_energy}, key {r.key()[:12]}")
        est = self.estimate()
        lines.append(f"estimate: {est}")
        return "\n".join(lines)


def has_depth_jumps(t: Tensor, jump: float) -> Tensor:
    """(B,) whether any two neighbouring pixels of (B, 1, H, W) layer
    coordinates differ by more than ``jump`` (where occlusion acts)."""
    out = []
    for image in t:  # whole-tensor reductions: along a dim they were 25x slower (CPU, B = 1)
        lo, hi = torch.aminmax(image)
        # No two pixels differ by more than the spread (a plane, a gentle slope); compared
        # in t's dtype, as the differences below are.
        if bool(hi - lo <= jump):
            out.append(False)
            continue
        dx = bool(((image[..., :, 1:] - image[..., :, :-1]).abs() > jump).any())
        out.append(dx or bool(((image[..., 1:, :] - image[..., :-1, :]).abs() > jump).any()))
    return torch.tensor(out, dtype=torch.bool, device=t.device)


def _stack_grid(stack: PSFStack, pixel_arcmin: float) -> tuple[float, float]:
    """(anchor, spacing) of a prepared stack; its slices must be equally spaced and
    sampled at the image's pixel pitch."""
    if abs(stack.pixel_arcmin - pixel_arcmin) > 0.01 * pixel_arcmin:
        raise ArgumentError(f"optics: the PSF stack is sampled at {stack.pixel_arcmin:g} arcmin/px "
                            f"but the image's pixel pitch is {pixel_arcmin:.4g} arcmin (fov_deg and width)")
    p = stack.proximities.double()
    if len(stack) == 1:
        return float(p[0]), 1.0
    steps = p[1:] - p[:-1]
    if bool((steps <= 0).any()) or float(steps.max() - steps.min()) > 1e-6 * float(steps.abs().max()):
        raise ArgumentError("optics: expected a PSF stack with equally spaced ascending proximities, "
                            f"got {[round(v, 4) for v in p.tolist()]}")
    return float(p[0]), float(steps.mean())


def check_stack(stack: PSFStack) -> None:
    """A prepared stack's PSFs must be finite, non-negative enough to be PSFs,
    and carry energy."""
    check_finite("optics (PSF stack)", stack.psf, ArgumentError)
    sums = stack.psf.detach().sum(dim=(-2, -1))
    if bool((sums <= 0).any()):
        d, c = (int(v) for v in torch.nonzero(sums <= 0)[0])
        raise ArgumentError(f"optics (PSF stack): expected PSFs with positive sums, got "
                            f"{float(sums[d, c]):g} at slice {d}, channel {c}")


@torch.no_grad()
def plan_render(image: Tensor, depth_m: Tensor, optics, *, fov_deg: float,
                accommodation: float = 0.0, pupil_mm: float | None = None,
                layer_spacing: float | None = None, method: str | None = None,
                channels: str | None = None, quality: str = "default",
                assignment: str = "soft", generator: torch.Generator | None = None,
                memory_bytes: int = DEFAULT_MEMORY_BYTES, psf_bounds: bool = True) -> RenderPlan | WarpPlan:
    """Decide a render (arguments as :func:`vrtorch.render`); nothing is blurred.

    With ``quality="reference"`` the plan is a
    :class:`~vrtorch.rendering.warp.WarpPlan` (no layers: the pinhole image
    warped through each pupil sample).

    Only the depth map and the image's shape, dtype and device are read. With
    a ``Wavefront`` or ``ThinLens``, PSF sizes are upper bounds (each slice's
    geometric window) until :meth:`RenderPlan.with_kernels`; with a prepared
    ``PSFStack`` they are exact. ``psf_bounds=False`` leaves them out (radius
    0 until ``with_kernels``): ``render`` builds or crops the PSFs next, whose
    own sizes are exact, so finding sizes first would be work thrown away.

    >>> import vrtorch
    >>> scene = vrtorch.load_scene("builtin:room", width=160)
    >>> plan = plan_render(scene.image, scene.depth_m, vrtorch.Wavefront.from_refraction(
    ...     -1.0, pupil_mm=4.0), fov_deg=scene.fov_deg, quality="draft")
    >>> print(plan)  # doctest: +ELLIPSIS
    plan: 1 x 160x90 px (3 channels, float32) at 24.810 arcmin/px, quality draft, ...
    ...
    estimate: ... s (... s of it PSFs, ... s with PSFs cached), peak memory ... MiB
    """
    check_inputs(image, depth_m)
    check_settings(quality, assignment, accommodation)
    if quality == "reference":
        return _reference_plan(image, depth_m, optics, fov_deg=fov_deg, accommodation=accommodation,
                               pupil_mm=pupil_mm, layer_spacing=layer_spacing, method=method,
                               channels=channels, assignment=assignment, generator=generator,
                               memory_bytes=memory_bytes)
    return plan_layers(image, proximity_map(depth_m.detach().to(image.dtype)), optics, fov_deg=fov_deg,
                       accommodation=accommodation, pupil_mm=pupil_mm, layer_spacing=layer_spacing,
                       method=method, channels=channels, quality=quality, assignment=assignment,
                       generator=generator, memory_bytes=memory_bytes, psf_bounds=psf_bounds)


@torch.no_grad()
def plan_layers(image: Tensor, prox: Tensor, optics, *, fov_deg: float, accommodation: float,
                pupil_mm: float | None, layer_spacing: float | None, method: str | None,
                channels: str | None, quality: str, assignment: str,
                generator: torch.Generator | None, memory_bytes: int, psf_bounds: bool) -> RenderPlan:
    """:func:`plan_render` after its checks, for layers (not ``"reference"``):
    ``prox`` is ``proximity_map`` of the depths, the image and the settings
    checked (``render`` checks a batch once, then plans each image)."""
    settings = QUALITY[quality]
    soft = assignment == "soft"
    B, C, H, W = image.shape
    pixel_arcmin = pixel_arcmin_for(fov_deg, W)
    pitch_mrad = pixel_arcmin * ARCMIN_RAD * 1e3
    common = dict(shape=(B, C, H, W), dtype=str(image.dtype).removeprefix("torch."),
                  device=str(image.device), pixel_arcmin=pixel_arcmin, accommodation=accommodation,
                  quality=quality, assignment=assignment, crop_energy=settings.crop_energy,
                  lowres_radius=settings.lowres_radius,
                  memory_bytes=int(check_range("memory_bytes", memory_bytes, 1, math.inf, "bytes",
                                               error=ArgumentError)))

    request = None
    if isinstance(optics, PSFStack):
        given = {k: v for k, v in dict(pupil_mm=pupil_mm, method=method, channels=channels,
                                       layer_spacing=layer_spacing, generator=generator).items()
                 if v is not None}
        if given:
            raise ArgumentError(f"{', '.join(given)}: not used with a prepared PSFStack (its PSFs "
                                "fix the pupil, method, channels, layers and rays); leave "
                                f"{'it' if len(given) == 1 else 'them'} out")
        check_stack(optics)
        stack = optics.shift(accommodation)
        anchor, spacing = _stack_grid(stack, pixel_arcmin)
        pupil = stack.meta.get("pupil_mm")
        psf_channels = stack.psf.shape[1]
    else:
        wf = as_wavefront(optics, pupil_mm)
        pupil = wf.pupil_mm
        is_eye = not isinstance(optics, ThinLens)
        psf = psf_settings(optics, C, quality=quality, method=method, channels=channels,
                           generator=generator)
        channels = psf["channels"]
        psf_channels = 1 if channels == "mono" else 3
        if layer_spacing is not None:
            check_range("layer_spacing", layer_spacing, 1e-4, 10.0, "D", error=ArgumentError)
        spread = float(prox.max() - prox.min()) if B else 0.0
        spacing = layer_spacing or max(settings.step_px * pitch_mrad / wf.pupil_mm,
                                       spread / settings.max_layers)
        # The far point at the rendered wavelength of best focus (an eye's LCA
        # moves it from the coefficients' reference wavelength): in-focus
        # content then falls exactly on a layer.
        far_point = -wf.refraction().M - (wf.chromatic_shift(channels) if is_eye else 0.0)
        anchor = accommodation + far_point
    if psf_channels not in (1, C):
        raise ArgumentError(f"image: expected 1 or {psf_channels} channels to match the "
                            f"{psf_channels}-channel PSFs, got {C}")
    jump = JUMP_BLUR_PX * pitch_mrad / (pupil * spacing) if pupil else 0.5
    if B == 0:
        return RenderPlan(**common, spacing=spacing, anchor=anchor, pupil_mm=pupil,
                          psf_channels=psf_channels, jump_layers=jump, occlusion=(), layers=(),
                          psf_exact=True)

    t = layer_coordinate(prox, anchor, spacing)
    ks, pixels, boxes = layer_census(t, soft)
    if isinstance(optics, PSFStack) and (ks[0] < 0 or ks[-1] >= len(stack)):
        lo, hi = float(stack.proximities[0]), float(stack.proximities[-1])
        raise ArgumentError(f"depth_m: the PSF stack covers proximities {lo:g}..{hi:g} D, but the "
                            f"scene spans {float(prox.min()):g}..{float(prox.max()):g} D")
    if len(ks) > MAX_LAYERS:
        raise ArgumentError(f"layer_spacing: {spacing:.4g} D gives {len(ks)} layers (expected at most "
                            f"{MAX_LAYERS}); pass a larger layer_spacing or quality='draft'")
    if isinstance(optics, PSFStack):
        sizes = [None] * len(ks)
    else:
        # Layer k's PSF depends on k * spacing only (its defocus from the far
        # point), so the request is the same for every accommodation.
        request = PSFRequest.of(wf, [far_point + k * spacing for k in ks], pixel_arcmin, **psf,
                                crop_energy=settings.crop_energy, dtype=image.dtype,
                                device=image.device)
        try:
            sizes = request.windows() if psf_bounds else [None] * len(ks)
        except PSFTooWideError as e:
            raise with_fov(e, W, pixel_arcmin) from None
    layers = []
    for i, k in enumerate(ks):
        present = tuple(b for b in range(B) if boxes[b, i, 0] >= 0)
        layers.append(LayerPlan(
            index=k, proximity=anchor + k * spacing, pixels=float(pixels[:, i].sum()),
            images=present, boxes=tuple(tuple(int(v) for v in boxes[b, i]) for b in present),
            radius=(sizes[i] // 2) if sizes[i] else 0, path=""))
    used = set(ks)
    plan = RenderPlan(**common, spacing=spacing, anchor=anchor, pupil_mm=pupil,
                      psf_channels=psf_channels, jump_layers=jump,
                      occlusion=tuple(bool(v) for v in has_depth_jumps(t, jump)),
                      layers=tuple(layers),
                      empty=tuple(k for k in range(ks[0], ks[-1] + 1) if k not in used),
                      psf_request=request)
    if not psf_bounds:
        return plan  # sizes and paths come with the kernels
    if isinstance(optics, PSFStack):
        return plan.with_kernels(stack_kernels(plan, stack))
    return replace(plan, layers=tuple(
        replace(layer, path=conv_path(layer.psf_size, False, plan.lowres_radius, image.dtype))
        for layer in layers))


def with_fov(error: PSFTooWideError, width: int, pixel_arcmin: float) -> PSFTooWideError:
    """``error`` with the field of view it asks for: a render's caller gives a
    field of view over ``width`` pixels, not a pitch."""
    return PSFTooWideError(f"{error}, i.e. fov_deg >= {fov_for_pitch(error.min_pixel_arcmin, width):.3g} over "
                           f"{width} px (got {fov_for_pitch(pixel_arcmin, width):g})", error.min_pixel_arcmin)


def _reference_plan(image, depth_m, optics, *, layer_spacing, method, assignment, generator,
                    **kw) -> WarpPlan:
    """quality='reference': no layers (``vrtorch.rendering.warp``); the layer and
    PSF settings do not apply."""
    unused = {k: v for k, v in dict(layer_spacing=layer_spacing, method=method).items()
              if v is not None and not (k == "method" and v == "rays")}
    if assignment != "soft":
        unused["assignment"] = assignment
    if unused:
        raise ArgumentError(f"{', '.join(unused)}: not used with quality='reference' (no layers or "
                            "PSFs: the image is warped through each pupil ray); leave "
                            f"{'it' if len(unused) == 1 else 'them'} out")
    seed = 0 if generator is None else int(torch.randint(2 ** 31 - 1, (1,), generator=generator))
    return plan_warp(image, depth_m, optics, seed=seed, **kw)


def psf_settings(optics, image_channels: int, *, quality: str = "default", method: str | None = None,
                 channels: str | None = None, generator: torch.Generator | None = None) -> dict:
    """The ``PSFRequest.of`` settings a render of an ``image_channels``-channel
    image through ``optics`` asks for (arguments as :func:`vrtorch.render`):
    method, channels (RGB for an eye's chromatic aberration on a colour
    image), the quality's rays, the seed drawn from ``generator``, and whether
    the optics have the eye's chromatic aberration. The crop is the caller's."""
    is_eye = not isinstance(optics, ThinLens)
    seed = 0 if generator is None else int(torch.randint(2 ** 31 - 1, (1,), generator=generator))
    return dict(method=method or "rays",
                channels=channels or default_channels(image_channels, chromatic_aberration=is_eye),
                rays=QUALITY[quality].rays, rays_at_px=RAYS_AT_PX, seed=seed,
                chromatic_aberration=is_eye)


def stack_kernels(plan: RenderPlan, stack: PSFStack) -> dict[int, Tensor]:
    """The plan's layer kernels from a prepared stack whose slice k is layer k:
    each used slice cropped to the plan's energy on its own, in the image's
    dtype and device."""
    ks = [layer.index for layer in plan.layers]
    used = stack.select(ks).to(dtype=getattr(torch, plan.dtype), device=plan.device).trim(plan.crop_energy)
    return {k: used.kernel(i) for i, k in enumerate(ks)}


def request_kernels(plan: RenderPlan, stack: PSFStack) -> dict[int, Tensor]:
    """The plan's layer kernels from the stack its ``psf_request`` gave."""
    if len(stack) != len(plan.layers):
        raise ArgumentError(f"psfs: expected {len(plan.layers)} slices (the plan's layers), "
                            f"got {len(stack)}")
    return {layer.index: stack.kernel(i) for i, layer in enumerate(plan.layers)}

