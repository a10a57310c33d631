"""The ``dof`` scene: four target cards at 1, 2, 4 and 8 m in front of a brick
wall at 16 m and the sky at infinity, for depth-of-field tests of cameras.

The field of view is that of a 50 mm lens on a 36 mm wide sensor
(``2 atan(18 / 50)`` = 39.6 deg) and the default frame is 3:2. Each card is
scaled with its distance so that all four subtend the same angle (7.4 deg
wide) and show the same targets at the same angular size: an 8 x 8
checkerboard, a 16-spoke Siemens star and a label with the distance.
"""
from __future__ import annotations

import math

import numpy as np

from vrtorch.scenes.canvas import Canvas, Rect, Scene

__all__ = ["dof_scene", "CARD_DISTANCES_M", "FOV_DEG"]

FOV_DEG = math.degrees(2 * math.atan(18.0 / 50.0))
CARD_DISTANCES_M: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0)
Z_WALL = 16.0

_CARD_TAN_W, _CARD_TAN_H = 0.13, 0.17
_CARD_CX = (-0.1875, -0.0625, 0.0625, 0.1875)
_CARD_CY = (-0.04, -0.015, 0.01, 0.035)
_WALL_TOP_TAN = 0.135
_EDGE = ((0.55, 0.12, 0.08), (0.10, 0.40, 0.16), (0.08, 0.22, 0.55), (0.70, 0.45, 0.05))
_WHITE, _BLACK = (0.82, 0.82, 0.80), (0.025, 0.025, 0.025)


def _sky(x, y):
    k = np.clip(y / 0.25, 0, 1)  # (m, 1): the sky varies with elevation only
    return np.stack([0.55 - 0.25 * k, 0.68 - 0.2 * k, 0.85 - 0.05 * k])


def _star(n_spokes: int):
    def inside(s, t):
        dx, dy = s - 0.5, t - 0.5
        ang = np.arctan2(dy, dx)
        sector = np.floor((ang + math.pi) / (2 * math.pi) * 2 * n_spokes).astype(int)
        return (dx ** 2 + dy ** 2 <= 0.25) & (sector % 2 == 0)
    return inside


def _bricks(rows: int, cols: int) -> np.ndarray:
    """Mortar mask for a running-bond brick wall: ``(rows * 8, cols * 16)`` cells."""
    m = np.zeros((rows * 8, cols * 16), dtype=bool)
    m[::8, :] = True
    for r in range(rows):
        off = 0 if r % 2 == 0 else 8
        m[r * 8:(r + 1) * 8, off::16] = True
    return m


def _card(cv: Canvas, k: int, z: float) -> None:
    cx, cy = _CARD_CX[k], _CARD_CY[k]
    card = Rect.from_tan(z, cx - _CARD_TAN_W / 2, cy + _CARD_TAN_H / 2,
                         cx + _CARD_TAN_W / 2, cy - _CARD_TAN_H / 2)
    cv.surface(f"card{k}", card, _EDGE[k], description=f"target card at {z:g} m")
    u = card.w_m  # card layout in units of its width
    inner = card.inset(0.035 * u)
    cv.rect(inner, _WHITE)
    n = 8
    chk = inner.child(0.065 * u, 0.05 * u, 0.80 * u, 0.80 * u)
    ii, jj = np.indices((n, n))
    cv.bitmap(chk, (ii + jj) % 2 == 0, _BLACK)
    star = inner.child(0.065 * u, 0.89 * u, 0.30 * u, 0.30 * u)
    cv.shape(star, _star(16), _BLACK, ss=8)
    label = f"{z:g} M"
    cap = 0.12 * u
    cv.text(inner.child(0.45 * u, 0.89 * u + (0.30 * u - cap) / 2, u, cap), label, _BLACK, cap)


def dof_scene(width: int, height: int, fov_deg: float = FOV_DEG) -> Scene:
    """Render the depth-of-field scene at ``width x height`` pixels through a
    ``fov_deg`` horizontal field (default: a 50 mm lens on a 36 mm sensor)."""
    cv = Canvas(width, height, fov_deg)
    hx, hy = cv.half_tan
    sky = Rect.from_tan(Z_WALL, -hx * 1.2, hy * 1.2, hx * 1.2, -hy * 1.2)
    cv.surface("sky", sky, fn=_sky, ss=1, depth_m=math.inf, description="sky at infinity")
    wall = Rect.from_tan(Z_WALL, -hx * 1.2, _WALL_TOP_TAN, hx * 1.2, -hy * 1.2)
    cv.surface("wall", wall, (0.34, 0.16, 0.10), description=f"brick wall at {Z_WALL:g} m")
    brick_h, brick_w = 0.075, 0.23
    rows = math.ceil(wall.h_m / brick_h)
    cols = math.ceil(wall.w_m / brick_w) + 1
    bricks = wall.child(0, 0, cols * brick_w, rows * brick_h)
    cv.bitmap(bricks, _bricks(rows, cols), (0.50, 0.47, 0.42))
    cv.rect(wall.child(0, 0, wall.w_m, 0.10), (0.42, 0.40, 0.37))  # coping
    for k in reversed(range(len(CARD_DISTANCES_M))):  # far to near: nearer cards overlap
        _card(cv, k, CARD_DISTANCES_M[k])
    desc = (f"Depth-of-field targets: cards at {', '.join(f'{z:g}' for z in CARD_DISTANCES_M)} m "
            f"(left to right, each {math.degrees(2 * math.atan(_CARD_TAN_W / 2)):.1f} deg wide: "
            f"8 x 8 checkerboard, 16-spoke Siemens star, distance label), a brick wall at "
            f"{Z_WALL:g} m, sky at infinity above it. Horizontal fov {fov_deg:.2f} deg, "
            f"pixel pitch {cv.pixel_arcmin:.3f} arcmin.")
    return cv.to_scene("dof", desc)
