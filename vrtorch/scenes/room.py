"""The ``room`` scene: a wall with an eye chart at 6 m, a window onto the
landscape at infinity, a sideboard at 3 m, a table at 1.2 m, a page of text at
40 cm and a phone at 30 cm, all seen by a pinhole eye with a 60 degree field
by default (the seed's room was seen through 46 degrees).

Every object is a rectangle facing the viewer at its own distance (a curved
outline at most, such as the phone's rounded corners), so its depth is exact.
Objects stand at fixed directions and sizes; a narrower field sees less of the
room at a finer pixel pitch (the wall and table always fill the frame).
"""
from __future__ import annotations

import math

import numpy as np

from vrtorch.scenes.canvas import Canvas, Rect, Scene
from vrtorch.scenes.chart import describe_rows, draw_chart
from vrtorch.scenes.layered import Plane

__all__ = ["room_scene", "room_layers", "FOV_DEG", "PAGE_LINES", "PHONE_LINES"]

FOV_DEG = 60.0  # default horizontal field, degrees
Z_WALL, Z_SIDEBOARD, Z_TABLE, Z_PAGE, Z_PHONE = 6.0, 3.0, 1.2, 0.4, 0.3

# (text, capital height in mm) of the page, top to bottom.
PAGE_LINES: tuple[tuple[str, float], ...] = (
    ("READING AT 40 CM", 5.0),
    ("", 2.0),
    ("THE QUICK BROWN FOX JUMPS OVER THE", 3.0),
    ("LAZY DOG. PACK MY BOX WITH FIVE", 3.0),
    ("DOZEN LIQUOR JUGS. HOW VEXINGLY", 3.0),
    ("QUICK DAFT ZEBRAS JUMP!", 3.0),
    ("", 1.0),
    ("MOST PRINT HAS CAPITALS 2 TO 3 MM TALL,", 2.5),
    ("17 TO 26 ARCMIN AT A 40 CM READING DISTANCE.", 2.5),
    ("", 1.0),
    ("SPHINX OF BLACK QUARTZ, JUDGE MY VOW. THE FIVE", 2.0),
    ("BOXING WIZARDS JUMP QUICKLY. 0123456789", 2.0),
    ("", 1.0),
    ("FINE PRINT: 1.5 MM CAPITALS SUBTEND 13 ARCMIN AT 40 CM.", 1.5),
)

PHONE_LINES: tuple[tuple[str, float], ...] = (
    ("NOTES", 2.6),
    ("", 1.0),
    ("BUY MILK, EGGS", 1.8),
    ("CALL OPTICIAN 10:30", 1.8),
    ("NEW GLASSES -2.25 D", 1.8),
    ("READ PAGE 42", 1.8),
)

# Linear-light colours (sRGB primaries), chosen soft: no pure primaries.
WALL = (0.60, 0.53, 0.43)
FRAME = (0.78, 0.77, 0.74)
WOOD = (0.26, 0.13, 0.055)
SIDEBOARD = (0.11, 0.17, 0.20)
PAPER = (0.80, 0.78, 0.71)
INK = (0.03, 0.03, 0.035)
PHONE_BODY = (0.025, 0.025, 0.03)
SCREEN = (0.86, 0.88, 0.90)


def _rounded(radius_s: float, aspect: float):
    """``inside(s, t)`` of a rounded rectangle with corner radius ``radius_s``
    (fraction of the width); ``aspect`` = height / width."""
    def inside(s, t):
        x = np.abs(s - 0.5) * 1.0
        y = np.abs(t - 0.5) * aspect
        cx, cy = 0.5 - radius_s, 0.5 * aspect - radius_s
        dx, dy = np.maximum(x - cx, 0), np.maximum(y - cy, 0)
        return dx ** 2 + dy ** 2 <= radius_s ** 2
    return inside


def _ellipse(s, t):
    return (s - 0.5) ** 2 + (t - 0.5) ** 2 <= 0.25


def _landscape(x, y):
    """Colour of the world at infinity towards tan-plane ``x`` ``(1, n)``, ``y``
    ``(m, 1)``; ``(3, m, n)``. Directions are taken as ``(atan x, atan y)``, so
    the horizon is the row ``y = 0`` and every term separates in rows and columns."""
    a = np.degrees(np.arctan(x))[0]   # (n,) azimuth, degrees
    e = np.degrees(np.arctan(y))[:, 0]  # (m,) elevation, degrees
    # Sky: deeper blue upwards, hazy at the horizon, a few soft clouds.
    k = np.clip(e / 20.0, 0.0, 1.0)
    sky = np.stack([0.52 - 0.32 * k, 0.66 - 0.28 * k, 0.86 - 0.12 * k])[:, :, None]
    clouds = np.zeros((e.size, a.size))
    for ca, ce, sa, se in ((-22.0, 10.0, 3.5, 0.9), (-15.5, 12.3, 2.5, 0.7),
                           (-19.0, 6.0, 2.0, 0.5)):
        clouds += 0.9 * np.outer(np.exp(-((e - ce) / se) ** 2), np.exp(-((a - ca) / sa) ** 2))
    clouds = np.minimum(clouds, 1.0)
    col = sky * (1 - clouds) + np.array([0.88, 0.88, 0.90])[:, None, None] * clouds
    # Far mountains and nearer hills (all at infinity), and fields below the horizon.
    far = 2.2 + 0.8 * np.sin(0.9 * a + 1.0) + 0.5 * np.sin(2.3 * a)
    near = 0.9 + 0.4 * np.sin(1.7 * a + 2.0) + 0.2 * np.sin(4.1 * a)
    layers = (
        (e[:, None] < far[None, :], np.array([0.30, 0.38, 0.48])[:, None, None]),
        (e[:, None] < near[None, :], np.array([0.13, 0.22, 0.10])[:, None, None]),
        ((e < 0)[:, None], np.stack([0.20 + 0.05 * np.sin(3 * a), 0.30 + 0 * a,
                                     0.08 + 0 * a])[:, None, :]),
    )
    for mask, colour in layers:
        col = np.where(mask, colour, col)
    return col


def _wall_fn(x, y):
    # Soft light from the window side and from above.
    shade = 0.93 + 0.06 * np.tanh(2.0 * y) - 0.05 * np.tanh(3.0 * x + 0.3) - 0.04 * x ** 2
    return np.stack([c * shade for c in WALL])


def _wood_fn(x, y):
    grain = 1.0 + 0.07 * np.sin(60 * y + 3 * np.sin(7 * x)) + 0.04 * np.sin(23 * y + 5 * x)
    lift = 1.0 + 0.25 * np.clip((y + 0.6) * 2, 0, 1)  # brighter near the far edge
    return np.stack([c * grain * lift for c in WOOD])


def _window(cv: Canvas) -> str:
    z = Z_WALL
    left, right = -27.0, -11.5
    bottom, top = -1.5, 14.5
    t = [math.tan(math.radians(v)) for v in (left, top, right, bottom)]
    opening = Rect.from_tan(z, *t)
    cv.surface("window", opening, fn=_landscape, depth_m=math.inf,
               description="window opening onto sky and hills at infinity")
    f = 0.07  # frame width, m
    outer = Rect(z, opening.x_m, opening.y_m, opening.w_m + 2 * f, opening.h_m + 2 * f)
    for r in (outer.child(0, 0, outer.w_m, f), outer.child(0, outer.h_m - f, outer.w_m, f),
              outer.child(0, 0, f, outer.h_m), outer.child(outer.w_m - f, 0, f, outer.h_m)):
        cv.rect(r, FRAME, depth_m=z)
    m = 0.045  # mullion and transom
    cv.rect(Rect(z, opening.x_m, opening.y_m, m, opening.h_m), FRAME, depth_m=z)
    transom = Rect(z, opening.x_m, opening.y_m + 0.12 * opening.h_m, opening.w_m, m)
    cv.rect(transom, FRAME, depth_m=z)
    sill = outer.child(-0.06, outer.h_m, outer.w_m + 0.12, 0.05)
    cv.rect(sill, (0.72, 0.71, 0.68), depth_m=z)
    cv.rect(sill.child(0, 0.05, sill.w_m, 0.02), (0.30, 0.27, 0.22), depth_m=z)
    return f"window {opening.w_m:.2f} x {opening.h_m:.2f} m in the wall (landscape at infinity)"


def _picture(cv: Canvas) -> None:
    z = Z_WALL
    r = Rect.facing(z, 20.0, 9.0, 0.95, 0.75)
    cv.surface("picture", r, (0.16, 0.10, 0.06), description="framed picture on the wall")
    c = r.inset(0.04)
    cv.rect(c, (0.72, 0.66, 0.55))
    blocks = ((0.05, 0.05, 0.40, 0.35, (0.55, 0.18, 0.08)),
              (0.50, 0.05, 0.42, 0.20, (0.62, 0.45, 0.12)),
              (0.50, 0.30, 0.20, 0.35, (0.08, 0.28, 0.30)),
              (0.05, 0.45, 0.40, 0.48, (0.12, 0.20, 0.35)),
              (0.75, 0.30, 0.17, 0.63, (0.45, 0.40, 0.32)),
              (0.50, 0.70, 0.20, 0.23, (0.50, 0.14, 0.10)))
    for bx, by, bw, bh, col in blocks:
        cv.rect(c.child(bx * c.w_m, by * c.h_m, bw * c.w_m, bh * c.h_m), col)


def _sideboard(cv: Canvas) -> None:
    z = Z_SIDEBOARD
    top_y = z * math.tan(math.radians(-3.5))
    x0, x1 = z * math.tan(math.radians(6.0)), z * math.tan(math.radians(34.0))
    bottom_y = -1.2  # the floor, below the frame
    board = Rect(z, (x0 + x1) / 2, (top_y + bottom_y) / 2, x1 - x0, top_y - bottom_y)
    # Books and a vase standing on it (same plane), painted first.
    x = x0 + 0.10
    books = ((0.045, 0.26, (0.42, 0.10, 0.07)), (0.035, 0.23, (0.10, 0.22, 0.30)),
             (0.05, 0.28, (0.60, 0.50, 0.25)), (0.03, 0.21, (0.15, 0.30, 0.14)),
             (0.045, 0.25, (0.50, 0.30, 0.28)), (0.04, 0.27, (0.20, 0.15, 0.25)))
    for i, (w, h, col) in enumerate(books):
        b = Rect(z, x + w / 2, top_y + h / 2, w, h)
        cv.surface(f"book{i}", b, col, description=f"book on the sideboard at {z:g} m")
        cv.rect(b.child(0, 0.03, w, 0.012), (0.75, 0.68, 0.40))
        x += w + 0.004
    vase = Rect(z, z * math.tan(math.radians(26.0)), top_y + 0.16, 0.16, 0.32)
    cv.surface("vase", vase, (0.55, 0.58, 0.52), inside=_rounded(0.45, 2.0),
               description=f"vase on the sideboard at {z:g} m")
    for k, (dx, dy, s) in enumerate(((-0.06, 0.30, 0.16), (0.05, 0.33, 0.14), (0.0, 0.40, 0.18))):
        leaf = Rect(z, vase.x_m + dx, top_y + dy + 0.05, s, s * 0.8)
        cv.surface(f"leaf{k}", leaf, (0.10, 0.26 + 0.04 * k, 0.08), inside=_ellipse,
                   description=f"foliage at {z:g} m")
    cv.surface("sideboard", board, SIDEBOARD, description=f"sideboard front at {z:g} m")
    cv.rect(board.child(0, 0, board.w_m, 0.025), (0.16, 0.23, 0.27))
    for k in range(1, 3):
        cv.rect(board.child(k * board.w_m / 3 - 0.004, 0.025, 0.008, 1.2), (0.06, 0.09, 0.11))
    for k in range(3):
        knob = board.child((k + 0.5) * board.w_m / 3 - 0.02, 0.12, 0.04, 0.04)
        cv.shape(knob, _ellipse, (0.62, 0.52, 0.30))


def _table(cv: Canvas) -> None:
    z = Z_TABLE
    hx, hy = cv.half_tan
    top = math.tan(math.radians(-10.5))
    r = Rect.from_tan(z, -hx * 1.2, top, hx * 1.2, -hy * 1.5)
    cv.surface("table", r, fn=_wood_fn, ss=1, description=f"table top seen edge-on at {z:g} m")
    cv.rect(r.child(0, 0, r.w_m, 0.006), (0.40, 0.24, 0.12))


def _page(cv: Canvas) -> None:
    z = Z_PAGE
    w, h = 0.148, 0.210  # A5 portrait
    top_y = z * math.tan(math.radians(-5.0))
    page = Rect(z, z * math.tan(math.radians(-13.0)), top_y - h / 2, w, h)
    cv.surface("page", page, PAPER, description=f"A5 page of text at {z * 100:g} cm")
    y = 0.014
    for text, cap_mm in PAGE_LINES:
        cap = cap_mm / 1000
        if text:
            cv.text(page.child(0.013, y, w, cap), text, INK, cap)
        y += cap * 1.7


def _phone(cv: Canvas) -> None:
    z = Z_PHONE
    w, h = 0.071, 0.146
    phone = Rect.facing(z, 17.0, -10.0, w, h)
    cv.surface("phone", phone, PHONE_BODY, inside=_rounded(0.13, h / w),
               description=f"phone at {z * 100:g} cm")
    screen = phone.child(0.0035, 0.009, w - 0.007, h - 0.018)
    cv.shape(screen, _rounded(0.08, screen.h_m / screen.w_m), SCREEN)
    sw = screen.w_m
    cv.text(screen.child(0.006, 0.004, sw, 0.0018), "9:41", INK, 0.0018)
    batt = screen.child(sw - 0.013, 0.004, 0.007, 0.0018)
    cv.rect(batt, INK)
    cv.rect(batt.inset(0.0004), SCREEN)
    cv.rect(batt.child(0.0006, 0.0006, 0.0045, 0.0006), (0.10, 0.45, 0.15))
    icon_colours = ((0.06, 0.35, 0.70), (0.80, 0.30, 0.08), (0.10, 0.50, 0.20), (0.55, 0.12, 0.40),
                    (0.85, 0.60, 0.05), (0.08, 0.45, 0.50), (0.60, 0.08, 0.10), (0.30, 0.30, 0.33))
    icon_text = "MCPSNWVO"
    s = 0.0115
    gap = (sw - 4 * s) / 5
    for k, col in enumerate(icon_colours):
        row, colm = divmod(k, 4)
        ic = screen.child(gap + colm * (s + gap), 0.012 + row * (s + 0.008), s, s)
        cv.shape(ic, _rounded(0.22, 1.0), col)
        cap = 0.0045
        cv.text(ic.child((s - cap * 5 / 7) / 2, (s - cap) / 2, s, cap), icon_text[k],
                (0.95, 0.95, 0.95), cap)
    card = screen.child(0.004, 0.052, sw - 0.008, 0.045)
    cv.shape(card, _rounded(0.06, card.h_m / card.w_m), (0.97, 0.95, 0.80))
    y = 0.004
    for text, cap_mm in PHONE_LINES:
        cap = cap_mm / 1000
        if text:
            cv.text(card.child(0.004, y, card.w_m, cap), text, INK, cap)
        y += cap * 1.8


def room_scene(width: int, height: int, fov_deg: float = FOV_DEG) -> Scene:
    """Render the room at ``width x height`` pixels through a ``fov_deg``
    horizontal field (default 60 degrees)."""
    cv = Canvas(width, height, fov_deg)
    desc, rows = _paint(cv)
    return cv.to_scene("room", desc, rows)


def room_layers(width: int, height: int, fov_deg: float = FOV_DEG) -> tuple[Plane, ...]:
    """The room as its planes, one per distance, far first, frame-sized, each
    with what nearer objects hide of it (``vrtorch.scenes.room_planes`` checks
    the arguments and adds texture margins)."""
    cv = Canvas(width, height, fov_deg, layered=True)
    _paint(cv)
    return cv.planes()


def _paint(cv: Canvas) -> tuple[str, tuple]:
    hx, hy = cv.half_tan
    wall = Rect.from_tan(Z_WALL, -hx * 1.2, hy * 1.2, hx * 1.2, -hy * 1.2)
    if cv.layers is not None:
        # The landscape goes on behind the wall: pixels near the window see past
        # its edges through the pupil. The wall covers it wholly in the view.
        cv.field(wall, _landscape, depth_m=math.inf)
    cv.surface("wall", wall, fn=_wall_fn, ss=1, description=f"back wall at {Z_WALL:g} m")
    window = _window(cv)
    _picture(cv)
    board, rows = draw_chart(cv, Z_WALL, 0.0, Z_WALL * math.tan(math.radians(4.0)))
    _sideboard(cv)
    _table(cv)
    _page(cv)
    _phone(cv)
    desc = (
        f"Room seen by a pinhole eye, horizontal fov {cv.fov_deg:g} deg, pixel pitch "
        f"{cv.pixel_arcmin:.3f} arcmin. Back wall at {Z_WALL:g} m with a Sloan chart "
        f"({board.w_m * 100:.0f} x {board.h_m * 100:.0f} cm board, centre 4 deg up), a "
        f"{window}, a picture; a sideboard with books and a vase at {Z_SIDEBOARD:g} m; a table "
        f"top at {Z_TABLE:g} m; an A5 page of text at {Z_PAGE:g} m low left; a phone at "
        f"{Z_PHONE:g} m low right. Chart rows drawn (a 20/20 letter is 5 arcmin at 6 m): "
        f"{describe_rows(rows)}."
    )
    return desc, rows
