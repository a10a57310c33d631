"""Layered test scenes: fronto-parallel RGBA planes at known distances.

A ``Plane`` is a texture with an alpha mask at one distance, on the image's
pixel grid (tan-plane coordinates of the pinhole camera at the pupil centre,
as in ``vrtorch.scenes.canvas``), larger than the frame by a margin of ``m``
pixels on every side so that content shifted into the frame by parallax or
aberration is real, not padding: a frame of ``W x H`` pixels takes textures
of ``(C, H + 2m, W + 2m)``, the frame being the central ``H x W`` pixels.

Such a scene is its own ground truth (``vrtorch.render_planes_reference``
renders it by accumulating views over the pupil); its pinhole view and
depth map (``pinhole_view``) are what ``vrtorch.render`` gets. The built-in
scenes (``layered_scene``) are the occlusion cases of issue 9:

* ``three-planes``: textured planes at 0.3, 0.8 and 4 m (a post and a leaf
  near, cards in the middle, a textured wall far);
* ``window``: a window frame at 0.5 m against a bright sky at infinity
  (10 times the frame's mean luminance);
* ``white-over-black``: a white square at 0.4 m over a black plane at 0.8 m.

Textures are procedural (``vrtorch.scenes.textures``) and deterministic for
the scene's seed.

>>> scene = layered_scene("three-planes", width=128, height=96, margin_px=16)
>>> [p.distance_m for p in scene.planes], tuple(scene.planes[0].colour.shape)
([4.0, 0.8, 0.3], (3, 128, 160))
>>> image, depth = scene.pinhole_view()
>>> tuple(image.shape), sorted(set(depth.flatten().tolist()))
((1, 3, 96, 128), [0.3, 0.8, 4.0])
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from vrtorch.errors import ArgumentError, ShapeError, check_choice
from vrtorch.scenes.textures import disk_mask, text_mask, tinted_texture

__all__ = ["Plane", "LayeredScene", "pinhole_view", "planes_of_view", "with_margin", "near_to_far", "plane_margin",
           "layered_scene", "LAYERED_SCENES"]


@dataclass(frozen=True, eq=False)
class Plane:
    """A fronto-parallel plane.

    Attributes:
        distance_m: distance from the pupil, m (``inf`` allowed), > 0.
        colour: (C, h, w) linear light, straight (not premultiplied) colour.
        alpha: (h, w) coverage in [0, 1] (binary or soft); ``None`` for opaque.
        name: a label for reports.
    """

    distance_m: float
    colour: Tensor
    alpha: Tensor | None = None
    name: str = ""

    def __post_init__(self):
        d = float(self.distance_m)
        if not d > 0:  # also catches NaN
            raise ArgumentError(f"plane {self.name!r}: distance_m: expected a distance > 0 m "
                                f"(inf for infinity), got {self.distance_m!r}")
        if not isinstance(self.colour, Tensor) or not self.colour.is_floating_point():
            raise ArgumentError(f"plane {self.name!r}: colour: expected a float tensor (C, h, w)")
        dims = _check_shape(f"plane {self.name!r} colour", self.colour, 3)
        alpha = self.alpha
        if alpha is None:
            alpha = self.colour.new_ones(self.colour.shape[-2:])
        alpha = torch.as_tensor(alpha, dtype=self.colour.dtype, device=self.colour.device)
        if tuple(alpha.shape) != dims[-2:]:
            raise ShapeError(f"plane {self.name!r} alpha", f"({dims[1]}, {dims[2]})", alpha.shape)
        if not bool(torch.isfinite(self.colour).all()):
            raise ArgumentError(f"plane {self.name!r}: colour: expected finite values")
        if not bool(((alpha >= 0) & (alpha <= 1)).all()):
            raise ArgumentError(f"plane {self.name!r}: alpha: expected values in [0, 1], got "
                                f"[{float(alpha.min()):g}, {float(alpha.max()):g}]")
        object.__setattr__(self, "distance_m", d)
        object.__setattr__(self, "alpha", alpha)

    @property
    def proximity(self) -> float:
        """Diopters ``1 / distance_m`` (0 at infinity)."""
        return 1.0 / self.distance_m


def _check_shape(name: str, t: Tensor, ndim: int) -> tuple[int, ...]:
    if t.ndim != ndim:
        raise ShapeError(name, "(C, h, w)" if ndim == 3 else "(h, w)", t.shape)
    return tuple(t.shape)


def plane_margin(planes, width: int, height: int) -> int:
    """The common margin ``m`` of the planes' textures around a ``width x height``
    frame; an error names the plane whose texture does not fit."""
    planes = list(planes)
    if not planes:
        raise ArgumentError("planes: expected at least one Plane, got none")
    for i, p in enumerate(planes):
        if not isinstance(p, Plane):
            raise ArgumentError(f"planes[{i}]: expected a vrtorch Plane, got {type(p).__name__}")
    C, h, w = planes[0].colour.shape
    m = (w - width) // 2
    for i, p in enumerate(planes):
        shape = tuple(p.colour.shape)
        if shape != (C, height + 2 * m, width + 2 * m) or m < 0:
            raise ShapeError(f"planes[{i}].colour",
                             f"(C, height + 2m, width + 2m) = ({C}, {height + 2 * max(m, 0)}, "
                             f"{width + 2 * max(m, 0)}) like planes[0] (one margin m >= 0 for all)",
                             shape)
        if p.colour.dtype != planes[0].colour.dtype:
            raise ArgumentError(f"planes[{i}].colour: expected dtype {planes[0].colour.dtype} "
                                f"like planes[0], got {p.colour.dtype}")
    return m


def near_to_far(planes) -> list[int]:
    """Indices of ``planes`` from nearest to farthest; planes at equal distance
    keep their order (the earlier one is in front)."""
    return sorted(range(len(planes)), key=lambda i: -planes[i].proximity)


def pinhole_view(planes, width: int, height: int) -> tuple[Tensor, Tensor]:
    """The scene through a pinhole at the pupil centre: every plane unshifted,
    composited near over far with its alpha (over black where nothing covers).

    Returns ``(image (1, C, H, W), depth_m (1, 1, H, W))``. A pixel's depth is
    that of the plane contributing most to it (largest visible weight
    ``alpha_k prod_{nearer j} (1 - alpha_j)``; ties go to the nearer plane),
    so with binary alpha it is the nearest opaque plane; ``inf`` where no
    plane covers the pixel at all.
    """
    planes = list(planes)
    m = plane_margin(planes, width, height)
    frame = (slice(m, m + height), slice(m, m + width))
    ref = planes[0].colour
    image = ref.new_zeros((ref.shape[0], height, width))
    depth = ref.new_full((height, width), math.inf)
    best = ref.new_zeros((height, width))
    transmit = ref.new_ones((height, width))
    for i in near_to_far(planes):
        a = planes[i].alpha[frame]
        visible = transmit * a
        image += visible * planes[i].colour[(slice(None), *frame)]
        more = visible > best  # strictly: ties stay with the nearer plane
        depth = torch.where(more, planes[i].distance_m, depth)
        best = torch.maximum(best, visible)
        transmit = transmit * (1 - a)
    return image[None], depth[None, None]


def planes_of_view(image: Tensor, depth_m: Tensor, margin_px: int) -> tuple[Plane, ...]:
    """A view whose depth map takes a few distinct values (a scene of
    fronto-parallel planes seen through a pinhole, such as the built-in
    ``room``) as planes, one per distance, far first: each plane's colour is
    the image and its alpha the pixels at its distance, both extended
    ``margin_px`` beyond the frame by reflection (``render``'s own borders).

    Content hidden behind nearer planes is absent (alpha 0), so the truth of
    these planes is that of any scene with this pinhole view on exactly the
    pixels it marks ``determined`` (``room_planes`` draws the room's planes
    with what they hide). ``pinhole_view`` of the result gives back ``image``
    and ``depth_m``.

    Args:
        image: (1, C, H, W) linear light; depth_m: (1, 1, H, W) metres (> 0, ``inf`` allowed).
        margin_px: texture margin, pixels (>= 0).
    """
    if image.ndim != 4 or image.shape[0] != 1:
        raise ShapeError("image", "(1, C, H, W)", image.shape)
    if tuple(depth_m.shape) != (1, 1, *image.shape[-2:]):
        raise ShapeError("depth_m", f"(1, 1, {image.shape[-2]}, {image.shape[-1]})", depth_m.shape)
    distances = sorted(set(depth_m.flatten().tolist()), reverse=True)
    return with_margin([Plane(d, image[0], (depth_m[0, 0] == d).to(image.dtype), f"{d:g} m")
                        for d in distances], margin_px)


def with_margin(planes, margin_px: int) -> tuple[Plane, ...]:
    """``planes`` (frame-sized textures) with colour and alpha extended
    ``margin_px`` beyond the frame on every side by reflection (``render``'s
    own borders; replication where the margin exceeds the frame)."""
    if not (isinstance(margin_px, int) and 0 <= margin_px <= 4096):
        raise ArgumentError(f"margin_px: expected an integer in [0, 4096] pixels, got {margin_px!r}")
    if not margin_px:
        return tuple(planes)

    def grow(t: Tensor) -> Tensor:  # (C, h, w)
        mode = "reflect" if margin_px < min(t.shape[-2:]) else "replicate"
        return F.pad(t[None], (margin_px,) * 4, mode=mode)[0]

    return tuple(Plane(p.distance_m, grow(p.colour), grow(p.alpha[None])[0], p.name) for p in planes)


@dataclass(frozen=True, eq=False)
class LayeredScene:
    """A built-in layered scene: its planes (the truth's input) and camera.

    Attributes:
        name: registry name.
        planes: the planes, each with textures of ``(3, height + 2 margin_px,
            width + 2 margin_px)``.
        fov_deg: horizontal field of view of the frame, degrees.
        width, height: frame size, pixels.
        margin_px: texture margin around the frame on every side, pixels.
        description: what is where.
    """

    name: str
    planes: tuple[Plane, ...]
    fov_deg: float
    width: int
    height: int
    margin_px: int
    description: str

    def pinhole_view(self) -> tuple[Tensor, Tensor]:
        """``(image (1, 3, H, W), depth_m (1, 1, H, W))``: the input of ``vrtorch.render``."""
        return pinhole_view(self.planes, self.width, self.height)


# ------------------------------------------------------------------ built-in scenes
# Builders get the texture size (h, w) = frame + 2 margin, the margin m and a
# generator; coordinates below are fractions of the frame, offset by m.

def _frac(m: int, size: int, f: float) -> int:
    return m + round(f * size)


def _three_planes(W: int, H: int, m: int, g: torch.Generator) -> tuple[Plane, ...]:
    h, w = H + 2 * m, W + 2 * m
    # Far: a mottled wall with a few lines of dark lettering, opaque everywhere.
    wall = tinted_texture(h, w, g, (0.45, 0.38, 0.30), contrast=0.45)
    cell = max(1, round(W / 110))
    ink = text_mask(h, w, ["FAR WALL 4 M", "ROUGH STONE", "1/F TEXTURE"], cell_px=cell,
                    top_px=_frac(m, H, 0.06), left_px=_frac(m, W, 0.55))
    wall = wall * (1 - 0.8 * ink)
    far = Plane(4.0, wall, None, "wall")
    # Middle: two paper cards with print and a dark border, binary alpha.
    paper = tinted_texture(h, w, g, (0.80, 0.78, 0.72), contrast=0.12, chroma=0.03)
    alpha = torch.zeros(h, w, dtype=torch.float64)
    cards = ((0.30, 0.18, 0.78, 0.80), (0.84, 0.05, 1.10, 0.55))  # (left, top, right, bottom)
    for left, top, right, bottom in cards:
        y0, y1 = _frac(m, H, top), _frac(m, H, bottom)
        x0, x1 = _frac(m, W, left), min(w, _frac(m, W, right))
        alpha[y0:y1, x0:x1] = 1.0
        b = max(1, round(0.012 * W))
        paper[:, y0:y1, x0:x1][:, :b] *= 0.15
        paper[:, y0:y1, x0:x1][:, -b:] *= 0.15
        paper[:, y0:y1, x0:x1][:, :, :b] *= 0.15
        paper[:, y0:y1, x0:x1][:, :, -b:] *= 0.15
    cell = max(1, round(W / 160))
    ink = text_mask(h, w, ["READING CARD", "AT 80 CM IN FOCUS", "EDGES AND TEXT", "0123456789"],
                    cell_px=cell, top_px=_frac(m, H, 0.25), left_px=_frac(m, W, 0.34))
    checks = torch.zeros(h, w, dtype=torch.float64)
    y0, x0, s = _frac(m, H, 0.55), _frac(m, W, 0.36), max(2, round(W / 64))
    for i in range(4):
        for j in range(8):
            if (i + j) % 2 == 0:
                checks[y0 + i * s:y0 + (i + 1) * s, x0 + j * s:x0 + (j + 1) * s] = 1.0
    paper = paper * (1 - 0.9 * torch.maximum(ink, checks))
    mid = Plane(0.8, paper, alpha, "cards")
    # Near: a bark-textured post across the whole height and a round leaf (soft rim).
    bark = tinted_texture(h, w, g, (0.20, 0.13, 0.08), contrast=0.6, stretch=(0.15, 1.0))
    leaf = tinted_texture(h, w, g, (0.10, 0.30, 0.06), contrast=0.35)
    alpha = torch.zeros(h, w, dtype=torch.float64)
    alpha[:, _frac(m, W, 0.12):_frac(m, W, 0.24)] = 1.0
    disk = disk_mask(h, w, (m + 0.30 * H, m + 0.72 * W), 0.16 * H)
    colour = torch.where(disk > 0, leaf, bark)
    near = Plane(0.3, colour, torch.maximum(alpha, disk), "post and leaf")
    return far, mid, near


def _window(W: int, H: int, m: int, g: torch.Generator) -> tuple[Plane, ...]:
    h, w = H + 2 * m, W + 2 * m
    # Sky at infinity: blue-white with 1/f clouds, mean luminance 10x the frame's.
    sky = tinted_texture(h, w, g, (0.85, 0.95, 1.20), contrast=0.25, chroma=0.05, beta=1.3)
    wood = tinted_texture(h, w, g, (0.11, 0.09, 0.075), contrast=0.3, stretch=(0.2, 1.0))
    wood = wood * (0.1 / float(_luminance(wood).mean()))
    sky = sky * (1.0 / float(_luminance(sky).mean()))
    # The frame's plane is opaque except for four panes (wall, sill and bars are one plane).
    alpha = torch.ones(h, w, dtype=torch.float64)
    bar = max(2, round(0.035 * W))
    x0, x1 = _frac(m, W, 0.12), _frac(m, W, 0.88)
    y0, y1 = _frac(m, H, 0.10), _frac(m, H, 0.90)
    xm, ym = (x0 + x1) // 2, (y0 + y1) // 2
    alpha[y0:y1, x0:x1] = 0.0
    alpha[y0:y1, xm - bar // 2:xm - bar // 2 + bar] = 1.0
    alpha[ym - bar // 2:ym - bar // 2 + bar, x0:x1] = 1.0
    return (Plane(math.inf, sky, None, "sky"), Plane(0.5, wood, alpha, "window frame"))


def _white_over_black(W: int, H: int, m: int, g: torch.Generator) -> tuple[Plane, ...]:
    h, w = H + 2 * m, W + 2 * m
    black = Plane(0.8, torch.zeros(3, h, w, dtype=torch.float64), None, "black")
    alpha = torch.zeros(h, w, dtype=torch.float64)
    alpha[_frac(m, H, 0.25):_frac(m, H, 0.75), _frac(m, W, 0.3):_frac(m, W, 0.7)] = 1.0
    white = Plane(0.4, torch.ones(3, h, w, dtype=torch.float64), alpha, "white square")
    return black, white


def _luminance(rgb: Tensor) -> Tensor:
    return 0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2]


# name -> (builder, fov_deg, default (width, height), seed, description)
_REGISTRY: dict[str, tuple[Callable, float, tuple[int, int], int, str]] = {
    "three-planes": (_three_planes, 6.0, (256, 192), 1,
                     "A wall at 4 m (mottled 1/f texture, lettering), two printed cards at "
                     "0.8 m (text, checks, dark borders), a post and a round leaf at 0.3 m."),
    "window": (_window, 6.0, (256, 192), 2,
               "A window frame (wood, four panes) at 0.5 m against a cloudy sky at infinity "
               "whose mean luminance is 10x the frame's."),
    "white-over-black": (_white_over_black, 6.0, (192, 144), 3,
                         "A white square (half the frame's height) at 0.4 m over a black "
                         "plane at 0.8 m."),
}
LAYERED_SCENES: tuple[str, ...] = tuple(_REGISTRY)
"""Names of the built-in layered scenes."""


def layered_scene(name: str, *, width: int | None = None, height: int | None = None,
                  margin_px: int | None = None, dtype: torch.dtype = torch.float64) -> LayeredScene:
    """Build the layered scene ``name`` (one of ``LAYERED_SCENES``).

    Args:
        width, height: frame size in pixels (16..4096); left out, the scene's
            default; one alone keeps the default aspect ratio. The field of view
            is fixed by the scene.
        margin_px: texture margin around the frame, pixels (default
            ``width // 6``); it must exceed the largest shift of any plane
            over the pupil, which ``render_planes_reference`` checks.
        dtype: float32 or float64 textures.
    """
    check_choice("name", name, LAYERED_SCENES)
    builder, fov, (w0, h0), seed, desc = _REGISTRY[name]
    if width is None and height is None:
        width, height = w0, h0
    elif height is None:
        height = max(16, round(width * h0 / w0))
    elif width is None:
        width = max(16, round(height * w0 / h0))
    for key, v in (("width", width), ("height", height)):
        if not (isinstance(v, int) and not isinstance(v, bool) and 16 <= v <= 4096):
            raise ArgumentError(f"{key}: expected an integer in [16, 4096] pixels, got {v!r}")
    margin = width // 6 if margin_px is None else margin_px
    if not (isinstance(margin, int) and 0 <= margin <= 4096):
        raise ArgumentError(f"margin_px: expected an integer in [0, 4096] pixels, got {margin!r}")
    check_choice("dtype", dtype, (torch.float32, torch.float64))
    g = torch.Generator().manual_seed(seed)
    planes = tuple(Plane(p.distance_m, p.colour.to(dtype), p.alpha.to(dtype), p.name)
                   for p in builder(width, height, margin, g))
    return LayeredScene(name, planes, fov, width, height, margin, desc)
