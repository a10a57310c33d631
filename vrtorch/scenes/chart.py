"""Acuity charts: ETDRS-style layout of Sloan letters or tumbling Es, and the
``tumbling-e`` scene.

Sizes are physical: a 20/20 optotype subtends 5 arcmin, a 20/x one ``5 x / 20``
arcmin (logMAR ``log10(x / 20)``); at distance z its height is
``2 z tan(angle / 2)``. Rows follow the ETDRS layout: 5 optotypes a row, one
optotype width between optotypes, and the gap below a row equal to the height
of the next (smaller) row. Rows whose optotypes would be smaller than
``MIN_LETTER_PX`` pixels (a stroke under ~0.9 px) cannot be drawn as letters
and are left blank; the chart keeps its physical size at every resolution.
"""
from __future__ import annotations

import math

import numpy as np

from vrtorch.scenes.canvas import Canvas, ChartRow, Rect, Scene
from vrtorch.scenes.glyphs import TUMBLING_E_ORIENTATIONS, sloan_letter, tumbling_e

__all__ = [
    "MIN_LETTER_PX",
    "CHART_PAPER",
    "CHART_INK",
    "ACUITY_LOGMAR",
    "SLOAN_ROWS",
    "letter_arcmin",
    "snellen",
    "draw_chart",
    "describe_rows",
    "tumbling_e_scene",
    "TUMBLING_E_FOV_DEG",
]

TUMBLING_E_FOV_DEG = 16.0
"""Default horizontal field of the tumbling-E scene, degrees."""

MIN_LETTER_PX = 4.5
"""Smallest optotype height drawn, pixels (stroke >= 0.9 px)."""

ACUITY_LOGMAR: tuple[float, ...] = tuple(round(1.0 - 0.1 * k, 1) for k in range(11))
"""Chart rows: logMAR 1.0 (20/200) down to 0.0 (20/20) in 0.1 steps."""

SLOAN_ROWS: tuple[str, ...] = (
    "NCKZO", "RHSDK", "DOVHR", "CZRHS", "ONHRC", "DKSNV",
    "ZSOKN", "CKDNR", "SRZKD", "HZOVC", "NVDOK",
)
"""Letters of each row (no letter twice in a row), top row first."""

_SNELLEN_DENOM = {1.0: "200", 0.9: "160", 0.8: "125", 0.7: "100", 0.6: "80", 0.5: "63",
                  0.4: "50", 0.3: "40", 0.2: "32", 0.1: "25", 0.0: "20", -0.1: "16"}

CHART_PAPER = (0.86, 0.86, 0.84)
"""Linear RGB of the chart board."""
CHART_INK = (0.025, 0.025, 0.03)
"""Linear RGB of the optotypes."""


def letter_arcmin(logmar: float) -> float:
    """Optotype height for a logMAR acuity, arcmin (5 arcmin at logMAR 0 = 20/20)."""
    return 5.0 * 10.0 ** logmar


def snellen(logmar: float) -> str:
    """Snellen fraction (feet) of a chart row, e.g. ``"20/200"`` for logMAR 1.0."""
    key = round(logmar, 1)
    denom = _SNELLEN_DENOM.get(key, f"{20 * 10 ** logmar:.0f}")
    return f"20/{denom}"


def draw_chart(cv: Canvas, z_m: float, cx_m: float, cy_m: float, optotypes: str = "sloan",
               name: str = "chart") -> tuple[Rect, list[ChartRow]]:
    """Paint an acuity chart board centred at ``(cx_m, cy_m)`` in the plane at ``z_m`` (m).

    Args:
        cv: the canvas.
        z_m: viewing distance of the chart, m.
        cx_m, cy_m: centre of the board, m (x right, y up).
        optotypes: ``"sloan"`` (rows ``SLOAN_ROWS``) or ``"tumbling-e"``.
        name: object name of the board.

    Returns:
        The board's Rect and the drawn rows (largest first).
    """
    heights = [2 * z_m * math.tan(math.radians(letter_arcmin(lm) / 60) / 2) for lm in ACUITY_LOGMAR]
    h_max = heights[0]
    margin = 0.6 * h_max
    board_w = 9 * h_max + 2 * margin
    board_h = sum(heights) + sum(heights[1:]) + 2 * margin
    board = Rect(z_m, cx_m, cy_m, board_w, board_h)
    frame = Rect(z_m, cx_m, cy_m, board_w + 0.2 * h_max, board_h + 0.2 * h_max)
    cv.rect(frame, (0.10, 0.09, 0.08), depth_m=z_m)
    cv.surface(name, board, CHART_PAPER, description=f"acuity chart board at {z_m:g} m")

    if optotypes == "sloan":
        row_letters = SLOAN_ROWS
    else:
        # A fixed sequence (seeded) of directions; no direction twice in a row.
        rng = np.random.default_rng(20)
        row_letters = []
        for _ in ACUITY_LOGMAR:
            seq = [int(rng.integers(4))]
            while len(seq) < 5:
                k = int(rng.integers(4))
                if k != seq[-1]:
                    seq.append(k)
            row_letters.append("".join("RULD"[k] for k in seq))

    rows: list[ChartRow] = []
    top = margin
    for k, (lm, h) in enumerate(zip(ACUITY_LOGMAR, heights)):
        h_px = h * cv.f_px / z_m
        if h_px >= MIN_LETTER_PX:
            left = (board_w - 9 * h) / 2
            boxes = []
            for n, ch in enumerate(row_letters[k]):
                cell = board.child(left + 2 * n * h, top, h, h)
                if optotypes == "sloan":
                    mask = sloan_letter(ch)
                else:
                    mask = tumbling_e(TUMBLING_E_ORIENTATIONS["RULD".index(ch)])
                cv.bitmap(cell, mask, CHART_INK)
                boxes.append(cv.box(cell))
            rows.append(ChartRow(snellen(lm), lm, letter_arcmin(lm), h_px,
                                 row_letters[k], tuple(boxes)))
        top += h + (heights[k + 1] if k + 1 < len(heights) else 0.0)
    return board, rows


def describe_rows(rows: list[ChartRow]) -> str:
    if not rows:
        return "no row large enough to draw at this resolution"
    return "; ".join(f"{r.snellen} (logMAR {r.logmar:.1f}, {r.letter_arcmin:.2f} arcmin, "
                     f"{r.letter_px:.1f} px) {r.letters}" for r in rows)


def tumbling_e_scene(width: int, height: int, fov_deg: float = TUMBLING_E_FOV_DEG) -> Scene:
    """A tumbling-E chart at 6 m on a grey wall, seen through a ``fov_deg``
    horizontal field (default 16 degrees).

    At the default 960 x 720 and 16 degrees the pixel pitch is about 1 arcmin,
    so every row down to 20/20 (5 px) is drawn.
    """
    cv = Canvas(width, height, fov_deg)
    z = 6.0
    hx, hy = cv.half_tan
    wall = Rect.from_tan(z, -hx * 1.1, hy * 1.1, hx * 1.1, -hy * 1.1)

    def wall_fn(x, y):
        shade = 0.42 + 0.03 * np.tanh(4 * y) - 0.04 * (x ** 2 + y ** 2) * 10
        return np.stack([shade * 1.0, shade * 0.97, shade * 0.92])

    cv.surface("wall", wall, fn=wall_fn, ss=1, description="grey wall at 6 m")
    board, rows = draw_chart(cv, z, 0.0, 0.0, optotypes="tumbling-e")
    desc = (f"Tumbling-E chart at {z:g} m (board {board.w_m * 100:.0f} x {board.h_m * 100:.0f} cm, "
            f"depth {z:g} m) on a grey wall at {z:g} m; horizontal fov {fov_deg:g} deg, pixel pitch "
            f"{cv.pixel_arcmin:.3f} arcmin. Rows (bars point R/U/L/D): {describe_rows(rows)}.")
    return cv.to_scene("tumbling-e", desc, rows)
