"""Exact rasterisation of fronto-parallel planar objects for the built-in scenes.

Camera: a pinhole at the eye looking along +z, x to the right, y up, with a
horizontal field of view ``fov`` over ``W`` pixels. A point ``(x, y, z)`` (m)
lands on the image plane at ``(x / z, y / z)`` ("tan-plane" coordinates) and at
pixel coordinates

    u = W / 2 + f_px x / z,    v = H / 2 - f_px y / z,    f_px = W / (2 tan(fov / 2)),

where pixel ``(row i, col j)`` covers ``[j, j + 1] x [i, i + 1]``. ``1 / f_px``
rad is the pixel pitch of PHYSICS.md (the angle one pixel subtends at the image
centre). A rectangle facing the viewer projects to an axis-aligned rectangle
scaled by ``f_px / z``, so its image is exact and its depth is one number.

Colour is the exact box-filtered (area-averaged) coverage for rectangles and
bitmaps made of rectangular cells (``Ay @ mask @ Ax.T`` with the 1-D overlap
matrices), and a ``ss x ss`` supersampled box average for curved shapes and
smooth fields. Depth is point-sampled at pixel centres: a pixel gets the depth
of the last surface painted over its centre (surfaces are painted far to
near, and a window opening is painted over the wall it is cut into).
Colours are linear light in [0, 1]; compositing is ``c (1 - a) + colour a``.

A canvas made with ``layered=True`` also keeps every distance's plane on its
own (premultiplied colour and coverage): what is painted lands on the plane
of its depth (the ``depth_m`` given, else the rectangle's own distance), and
cuts through the nearer planes painted before it (a window opening through
its wall), while farther planes keep what it hides. Those planes are a
scene with its hidden content, the input of ``render_planes_reference``.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from vrtorch.errors import ArgumentError
from vrtorch.scenes.layered import Plane

__all__ = ["Rect", "SceneObject", "ChartRow", "Scene", "Canvas"]

Color = tuple[float, float, float]
Box = tuple[float, float, float, float]


@dataclass(frozen=True)
class Rect:
    """A rectangle facing the viewer: centre ``(x_m, y_m)`` and size ``w_m x h_m``
    (m) in the plane at distance ``z_m`` (m) in front of the eye."""

    z_m: float
    x_m: float
    y_m: float
    w_m: float
    h_m: float

    @classmethod
    def facing(cls, z_m: float, az_deg: float, el_deg: float, w_m: float, h_m: float) -> "Rect":
        """Centred on the ray through tan-plane point ``(tan az, tan el)``
        (az to the right, el up, degrees)."""
        return cls(z_m, z_m * math.tan(math.radians(az_deg)),
                   z_m * math.tan(math.radians(el_deg)), w_m, h_m)

    @classmethod
    def from_tan(cls, z_m: float, left: float, top: float, right: float, bottom: float) -> "Rect":
        """The rectangle at ``z_m`` whose image spans the tan-plane box
        ``[left, right] x [bottom, top]``."""
        return cls(z_m, z_m * (left + right) / 2, z_m * (top + bottom) / 2,
                   z_m * (right - left), z_m * (top - bottom))

    @property
    def left_m(self) -> float:
        return self.x_m - self.w_m / 2

    @property
    def top_m(self) -> float:
        return self.y_m + self.h_m / 2

    def child(self, left_m: float, top_m: float, w_m: float, h_m: float) -> "Rect":
        """A rectangle in the same plane, placed from this one's top-left corner
        (``left_m`` to the right, ``top_m`` downwards, m)."""
        return Rect(self.z_m, self.left_m + left_m + w_m / 2, self.top_m - top_m - h_m / 2,
                    w_m, h_m)

    def inset(self, d_m: float) -> "Rect":
        """This rectangle shrunk by ``d_m`` (m) on every side."""
        return Rect(self.z_m, self.x_m, self.y_m, self.w_m - 2 * d_m, self.h_m - 2 * d_m)


@dataclass(frozen=True)
class SceneObject:
    """One placed object: its depth (m) and image box ``(left, top, right,
    bottom)`` in pixel coordinates (edges, not clipped to the image)."""

    name: str
    depth_m: float
    box_px: Box
    description: str = ""


@dataclass(frozen=True)
class ChartRow:
    """One drawn row of an acuity chart.

    ``snellen`` ("20/200"), ``logmar``, the letter height in arcmin (5 arcmin is
    20/20) and in pixels, the optotypes (Sloan letters, or for tumbling Es the
    directions of the bars: R, U, L, D) and each optotype's image box
    ``(left, top, right, bottom)`` in pixel coordinates.
    """

    snellen: str
    logmar: float
    letter_arcmin: float
    letter_px: float
    letters: str
    boxes_px: tuple[Box, ...]


@dataclass(frozen=True, eq=False)
class Scene:
    """A rendered scene with exact depth.

    Attributes:
        name: registry name.
        image: ``(1, 3, H, W)`` float32, linear light in [0, 1].
        depth_m: ``(1, 1, H, W)`` float32 planar depth (distance along the
            optical axis; for these fronto-parallel objects, their distance), m;
            ``inf`` for sky and anything at infinity.
        fov_deg: horizontal field of view of the pinhole camera at the eye, degrees.
        description: what is where, with distances and chart acuities.
        objects: the placed objects with their depths and image boxes.
        chart_rows: the drawn acuity-chart rows (empty if the scene has no chart).
        source_bits: bit depth of the image file a scene was read from (None
            for procedural scenes); renderings are written at the same depth.
    """

    name: str
    image: torch.Tensor
    depth_m: torch.Tensor
    fov_deg: float
    description: str
    objects: tuple[SceneObject, ...] = ()
    chart_rows: tuple[ChartRow, ...] = ()
    source_bits: int | None = None

    @property
    def height(self) -> int:
        return int(self.image.shape[-2])

    @property
    def width(self) -> int:
        return int(self.image.shape[-1])

    @property
    def pixel_arcmin(self) -> float:
        """Pixel pitch ``2 tan(fov / 2) / W`` rad, in arcmin."""
        return math.degrees(2 * math.tan(math.radians(self.fov_deg) / 2) / self.width) * 60

    def object(self, name: str) -> SceneObject:
        """The placed object called ``name``."""
        for obj in self.objects:
            if obj.name == name:
                return obj
        raise ArgumentError(f"{self.name}: no object {name!r}; objects: "
                       + ", ".join(o.name for o in self.objects))


def _overlap_matrix(e0: float, e1: float, cells: int, n: int) -> tuple[int, np.ndarray]:
    """Overlap of pixels ``[i, i + 1]`` with the ``cells`` equal cells of ``[e0, e1]``.

    Returns ``(i0, A)`` with ``A`` of shape ``(n_i, cells)``: ``A[k, c]`` is the
    length of pixel ``i0 + k`` inside cell ``c`` (pixels clipped to ``[0, n)``).
    """
    i0 = max(0, math.floor(e0))
    i1 = min(n, math.ceil(e1))
    if i1 <= i0:
        return i0, np.zeros((0, cells))
    edges = np.linspace(e0, e1, cells + 1)
    px = np.arange(i0, i1, dtype=np.float64)[:, None]
    a = np.minimum(px + 1, edges[None, 1:]) - np.maximum(px, edges[None, :-1])
    return i0, np.clip(a, 0.0, 1.0)


class Canvas:
    """An image and depth map being painted, ``(3, H, W)`` and ``(H, W)`` float64.

    Args:
        width, height: image size, pixels.
        fov_deg: horizontal field of view, degrees.
    """

    def __init__(self, width: int, height: int, fov_deg: float, *, layered: bool = False):
        self.width, self.height, self.fov_deg = int(width), int(height), float(fov_deg)
        self.f_px = self.width / (2 * math.tan(math.radians(fov_deg) / 2))
        self.rgb = np.zeros((3, self.height, self.width))
        self.depth = np.full((self.height, self.width), math.inf)
        self.objects: list[SceneObject] = []
        # distance (m) -> [premultiplied colour (3, H, W), coverage (H, W)]
        self.layers: dict[float, list[np.ndarray]] | None = {} if layered else None

    # geometry ---------------------------------------------------------------
    @property
    def pixel_arcmin(self) -> float:
        return math.degrees(1 / self.f_px) * 60

    @property
    def half_tan(self) -> tuple[float, float]:
        """Half-extents of the image in tan-plane units ``(x, y)``."""
        return self.width / (2 * self.f_px), self.height / (2 * self.f_px)

    def box(self, r: Rect) -> Box:
        """Image box ``(left, top, right, bottom)`` of ``r`` in pixel coordinates."""
        s = self.f_px / r.z_m
        return (self.width / 2 + s * (r.x_m - r.w_m / 2), self.height / 2 - s * (r.y_m + r.h_m / 2),
                self.width / 2 + s * (r.x_m + r.w_m / 2), self.height / 2 - s * (r.y_m - r.h_m / 2))

    # painting ---------------------------------------------------------------
    def _composite(self, i0: int, j0: int, alpha: np.ndarray, colour, plane_m: float) -> None:
        if alpha.size == 0:
            return
        # Coverage is an area fraction; clip only its float rounding (~1e-15).
        alpha = np.clip(alpha, 0.0, 1.0)
        h, w = alpha.shape
        box = (slice(i0, i0 + h), slice(j0, j0 + w))
        col = np.asarray(colour, dtype=np.float64)
        if col.ndim == 1:
            col = col[:, None, None]
        region = self.rgb[(slice(None), *box)]
        region *= 1.0 - alpha
        region += alpha * col
        if self.layers is None:
            return
        for z, (premult, cover) in self.layers.items():
            if z < plane_m:  # painted over a nearer plane: cut through it
                premult[(slice(None), *box)] *= 1.0 - alpha
                cover[box] *= 1.0 - alpha
        if plane_m not in self.layers:
            self.layers[plane_m] = [np.zeros_like(self.rgb), np.zeros_like(self.depth)]
        premult, cover = self.layers[plane_m]
        premult[(slice(None), *box)] *= 1.0 - alpha
        premult[(slice(None), *box)] += alpha * col
        cover[box] *= 1.0 - alpha
        cover[box] += alpha

    def _set_depth(self, r: Rect, depth_m: float, inside: Callable | None = None) -> None:
        u0, v0, u1, v1 = self.box(r)
        j0, j1 = max(0, math.ceil(u0 - 0.5)), min(self.width, math.ceil(u1 - 0.5))
        i0, i1 = max(0, math.ceil(v0 - 0.5)), min(self.height, math.ceil(v1 - 0.5))
        if j1 <= j0 or i1 <= i0:
            return
        if inside is None:
            self.depth[i0:i1, j0:j1] = depth_m
            return
        s = (np.arange(j0, j1) + 0.5 - u0) / (u1 - u0)
        t = (np.arange(i0, i1) + 0.5 - v0) / (v1 - v0)
        mask = inside(s[None, :], t[:, None])
        self.depth[i0:i1, j0:j1][np.broadcast_to(mask, (i1 - i0, j1 - j0))] = depth_m

    def rect(self, r: Rect, colour: Color, *, depth_m: float | None = None) -> None:
        """Fill ``r`` with ``colour``; set the depth to ``depth_m`` under it unless None."""
        self._bitmap(r, np.ones((1, 1), dtype=bool), colour, r.z_m if depth_m is None else depth_m)
        if depth_m is not None:
            self._set_depth(r, depth_m)

    def bitmap(self, r: Rect, mask: np.ndarray, colour: Color) -> None:
        """Paint the ``True`` cells of ``mask`` ``(rows, cols)``, stretched over
        ``r``, with exact area coverage. Decoration only: depth is unchanged."""
        self._bitmap(r, mask, colour, r.z_m)

    def _bitmap(self, r: Rect, mask: np.ndarray, colour: Color, plane_m: float) -> None:
        mask = np.asarray(mask, dtype=np.float64)
        if mask.size == 0:
            return
        u0, v0, u1, v1 = self.box(r)
        i0, ay = _overlap_matrix(v0, v1, mask.shape[0], self.height)
        j0, ax = _overlap_matrix(u0, u1, mask.shape[1], self.width)
        self._composite(i0, j0, ay @ mask @ ax.T, colour, plane_m)

    def _subsamples(self, u0, v0, u1, v1, ss):
        j0, j1 = max(0, math.floor(u0)), min(self.width, math.ceil(u1))
        i0, i1 = max(0, math.floor(v0)), min(self.height, math.ceil(v1))
        off = (np.arange(ss) + 0.5) / ss
        u = (np.arange(j0, j1)[:, None] + off[None, :]).ravel()
        v = (np.arange(i0, i1)[:, None] + off[None, :]).ravel()
        return i0, i1, j0, j1, u, v

    def field(self, r: Rect, fn: Callable, *, ss: int = 4, depth_m: float | None = None) -> None:
        """Paint ``r`` with a colour field of tan-plane coordinates (x right, y up),
        box-averaged over ``ss x ss`` samples a pixel and composited with the exact
        coverage of ``r``.

        ``fn(x, y)`` gets ``x`` of shape ``(1, n)`` and ``y`` of shape ``(m, 1)``
        (the sample columns and rows) and returns colours broadcastable to
        ``(3, m, n)``, linear light in [0, 1]."""
        u0, v0, u1, v1 = self.box(r)
        i0, i1, j0, j1, u, v = self._subsamples(u0, v0, u1, v1, ss)
        if i1 <= i0 or j1 <= j0:
            return
        x = (u[None, :] - self.width / 2) / self.f_px
        y = (self.height / 2 - v[:, None]) / self.f_px
        col = np.broadcast_to(np.asarray(fn(x, y), dtype=np.float64), (3, v.size, u.size))
        col = col.reshape(3, i1 - i0, ss, j1 - j0, ss).mean(axis=(2, 4))
        _, ay = _overlap_matrix(v0, v1, 1, self.height)
        _, ax = _overlap_matrix(u0, u1, 1, self.width)
        self._composite(i0, j0, ay @ ax.T, col, r.z_m if depth_m is None else depth_m)
        if depth_m is not None:
            self._set_depth(r, depth_m)

    def shape(self, r: Rect, inside: Callable, colour: Color, *, ss: int = 4,
              depth_m: float | None = None) -> None:
        """Paint the curved shape ``inside(s, t) -> bool`` (``s`` right, ``t`` down,
        both in [0, 1] across ``r``) with ``ss x ss`` supersampled coverage; set
        the depth at pixel centres inside it unless ``depth_m`` is None."""
        u0, v0, u1, v1 = self.box(r)
        i0, i1, j0, j1, u, v = self._subsamples(u0, v0, u1, v1, ss)
        if i1 <= i0 or j1 <= j0:
            return
        s = ((u - u0) / (u1 - u0))[None, :]
        t = ((v - v0) / (v1 - v0))[:, None]
        hit = inside(s, t) & (s >= 0) & (s < 1) & (t >= 0) & (t < 1)
        hit = np.broadcast_to(hit, (v.size, u.size)).astype(np.float64)
        alpha = hit.reshape(i1 - i0, ss, j1 - j0, ss).mean(axis=(1, 3))
        self._composite(i0, j0, alpha, colour, r.z_m if depth_m is None else depth_m)
        if depth_m is not None:
            self._set_depth(r, depth_m, inside)

    def surface(self, name: str, r: Rect, colour: Color | None = None, *,
                inside: Callable | None = None, fn: Callable | None = None, ss: int = 4,
                depth_m: float | None = None, description: str = "") -> Rect:
        """Paint an object (plain ``colour``, a field ``fn``, or a curved outline
        ``inside``), set its depth (``r.z_m`` unless ``depth_m``) and record it."""
        z = r.z_m if depth_m is None else depth_m
        if fn is not None:
            self.field(r, fn, ss=ss, depth_m=z)
        elif inside is not None:
            self.shape(r, inside, colour, ss=ss, depth_m=z)
        else:
            self.rect(r, colour, depth_m=z)
        self.objects.append(SceneObject(name, float(z), self.box(r), description))
        return r

    def text(self, r_line: Rect, text: str, colour: Color, cap_m: float) -> Rect:
        """Write ``text`` in the 5 x 7 font with capital height ``cap_m`` (m),
        starting at the top-left corner of ``r_line``; returns the text's Rect."""
        from vrtorch.scenes.glyphs import FONT_ROWS, text_bitmap

        bm = text_bitmap(text)
        unit = cap_m / FONT_ROWS
        r = r_line.child(0.0, 0.0, bm.shape[1] * unit, cap_m)
        self.bitmap(r, bm, colour)
        return r

    def planes(self) -> tuple[Plane, ...]:
        """The planes of a ``layered`` canvas, far first, as frame-sized
        float32 ``Plane`` (straight colour, coverage)."""
        if self.layers is None:
            raise ArgumentError("Canvas.planes: the canvas was made without layered=True")
        out = []
        for z in sorted(self.layers, reverse=True):
            premult, cover = self.layers[z]
            colour = np.where(cover > 0, premult / np.maximum(cover, 1e-12), 0.0)
            out.append(Plane(z, torch.from_numpy(np.clip(colour, 0.0, 1.0).astype(np.float32)),
                             torch.from_numpy(np.clip(cover, 0.0, 1.0).astype(np.float32)), f"{z:g} m"))
        return tuple(out)

    def to_scene(self, name: str, description: str, chart_rows=()) -> Scene:
        lo, hi = float(self.rgb.min()), float(self.rgb.max())
        if lo < -1e-9 or hi > 1 + 1e-9:  # pragma: no cover - a scene design bug
            raise AssertionError(f"{name}: colours outside [0, 1]: [{lo}, {hi}]")
        image = torch.from_numpy(np.clip(self.rgb, 0.0, 1.0).astype(np.float32))[None]
        depth = torch.from_numpy(self.depth.astype(np.float32))[None, None]
        return Scene(name=name, image=image, depth_m=depth, fov_deg=self.fov_deg,
                     description=description, objects=tuple(self.objects),
                     chart_rows=tuple(chart_rows))
