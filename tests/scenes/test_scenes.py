"""Built-in scenes: geometry (exact depths, letter sizes from 5 arcmin at 20/20),
ranges, determinism, optotype shapes and errors."""
from __future__ import annotations

import doctest
import math

import numpy as np
import pytest
import torch

import vrtorch.scenes as scenes
from vrtorch.errors import ArgumentError
from vrtorch.optics.camera import ThinLens
from vrtorch.scenes import (
    MIN_LETTER_PX,
    SCENES,
    SLOAN_LETTERS,
    get_scene,
    scene_names,
    sloan_letter,
    tumbling_e,
)
from vrtorch.scenes import canvas, chart, dof, glyphs, room
from vrtorch.scenes.chart import ACUITY_LOGMAR, CHART_INK, CHART_PAPER


@pytest.fixture(scope="module")
def rendered():
    """Every scene at its default size, rendered once."""
    return {name: get_scene(name) for name in scene_names()}


def _interior(scene, name, shrink=2):
    """Depth values inside an object's image box, shrunk by ``shrink`` px."""
    left, top, right, bottom = scene.object(name).box_px
    i0, i1 = max(0, math.ceil(top) + shrink), min(scene.height, math.floor(bottom) - shrink)
    j0, j1 = max(0, math.ceil(left) + shrink), min(scene.width, math.floor(right) - shrink)
    assert i1 > i0 and j1 > j0, f"{name} not visible"
    return scene.depth_m[0, 0, i0:i1, j0:j1]


def _ink(scene, box, pad=1):
    """Fraction of chart ink in each pixel of ``box`` (+ ``pad`` px), from the green channel."""
    left, top, right, bottom = box
    i0, i1 = math.floor(top) - pad, math.ceil(bottom) + pad
    j0, j1 = math.floor(left) - pad, math.ceil(right) + pad
    g = scene.image[0, 1, i0:i1, j0:j1].double().numpy()
    return (CHART_PAPER[1] - g) / (CHART_PAPER[1] - CHART_INK[1])


# -- registry and sizes ------------------------------------------------------
def test_names():
    assert scene_names() == SCENES == ("room", "dof", "tumbling-e")


def test_unknown_name_lists_valid_names():
    with pytest.raises(ArgumentError, match="expected one of room, dof, tumbling-e, got 'kitchen'"):
        get_scene("kitchen")


@pytest.mark.parametrize("kw", [dict(width=10), dict(width=100000), dict(height=0),
                                dict(width=320.5), dict(width=True), dict(width=320, height=-1)])
def test_invalid_size(kw):
    with pytest.raises(ArgumentError, match=r"expected an integer in \[64, 8192\] pixels"):
        get_scene("room", **kw)


@pytest.mark.parametrize("name", SCENES)
def test_shapes_dtypes_ranges(rendered, name):
    s = rendered[name]
    w, h = scenes.default_size(name)
    assert s.name == name and (s.width, s.height) == (w, h)
    assert s.image.shape == (1, 3, h, w) and s.image.dtype == torch.float32
    assert s.depth_m.shape == (1, 1, h, w) and s.depth_m.dtype == torch.float32
    assert torch.isfinite(s.image).all()
    assert float(s.image.min()) >= 0.0 and float(s.image.max()) <= 1.0
    assert not torch.isnan(s.depth_m).any()
    assert (s.depth_m > 0).all()
    assert isinstance(s.description, str) and len(s.description) > 50


def test_one_size_keeps_aspect():
    s = get_scene("room", width=320)
    assert (s.width, s.height) == (320, 180)
    s = get_scene("dof", height=128)
    assert (s.width, s.height) == (192, 128)


@pytest.mark.parametrize("name", SCENES)
def test_deterministic(name):
    a, b = get_scene(name, width=256), get_scene(name, width=256)
    assert torch.equal(a.image, b.image) and torch.equal(a.depth_m, b.depth_m)
    assert a.description == b.description


def test_pixel_pitch(rendered):
    s = rendered["room"]
    assert s.fov_deg == 60.0
    expected = 2 * math.tan(math.radians(30)) / 960 * 180 / math.pi * 60
    assert s.pixel_arcmin == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("name", SCENES)
def test_field_of_view_narrows_the_view_of_the_same_world(name):
    """Objects keep their places in the world: at a narrower field every image
    box scales about the centre by tan(default / 2) / tan(fov / 2), and the
    pixel pitch follows the field."""
    fov0 = scenes.default_fov_deg(name)
    wide, narrow = get_scene(name, width=320), get_scene(name, width=320, fov_deg=fov0 * 0.8)
    assert (wide.fov_deg, narrow.fov_deg) == (fov0, fov0 * 0.8)
    assert narrow.pixel_arcmin == pytest.approx(
        2 * math.tan(math.radians(fov0 * 0.4)) / 320 * 180 / math.pi * 60, rel=1e-12)
    zoom = math.tan(math.radians(fov0 / 2)) / math.tan(math.radians(fov0 * 0.4))
    board = "chart" if name != "dof" else "card0"
    centre = np.array([wide.width / 2, wide.height / 2] * 2)
    assert np.allclose((np.array(narrow.object(board).box_px) - centre),
                       (np.array(wide.object(board).box_px) - centre) * zoom, rtol=1e-9, atol=1e-9)
    assert f"fov {fov0 * 0.8:.2f}" in narrow.description or f"fov {fov0 * 0.8:g}" in narrow.description


def test_room_defaults_to_60_degrees_and_takes_the_seeds_46():
    assert scenes.default_fov_deg("room") == 60.0 == get_scene("room", width=64).fov_deg
    s = get_scene("room", width=320, fov_deg=46)
    assert s.fov_deg == 46.0 and "horizontal fov 46 deg" in s.description
    assert (_interior(s, "chart") == 6.0).all() and (_interior(s, "page") == torch.tensor(0.4)).all()


@pytest.mark.parametrize("fov", [0, -5, 180, math.nan, math.inf])
def test_invalid_field_of_view(fov):
    with pytest.raises(ArgumentError, match=r"scene fov_deg: expected a value in \(0, 179\] degrees"):
        get_scene("room", width=64, fov_deg=fov)


# -- exact depths -------------------------------------------------------------
def test_room_depths(rendered):
    s = rendered["room"]
    f32 = lambda v: torch.tensor(v, dtype=torch.float32)  # noqa: E731
    assert (_interior(s, "chart") == f32(6.0)).all()
    assert (_interior(s, "page") == f32(0.4)).all()
    assert (_interior(s, "phone", shrink=12) == f32(0.3)).all()  # inside the rounded corners
    assert (_interior(s, "picture") == f32(6.0)).all()
    values = set(torch.unique(s.depth_m).tolist())
    assert values == {float(f32(v)) for v in (6.0, 3.0, 1.2, 0.4, 0.3, math.inf)}


def test_window_panes_at_infinity(rendered):
    # The window box includes a mullion and a transom at 6 m; most of it is sky.
    s = rendered["room"]
    d = _interior(s, "window")
    assert set(torch.unique(d).tolist()) <= {math.inf, 6.0}
    assert float(torch.isinf(d).double().mean()) > 0.9


def test_room_depth_edges_follow_pixel_centres():
    s = get_scene("room", width=320)
    left, top, right, bottom = s.object("page").box_px
    col = s.depth_m[0, 0, :, int(left + right) // 2]
    rows = torch.nonzero(col == torch.tensor(0.4)).flatten()
    # the page covers the centres of rows ceil(top - 0.5) ... down to the bottom edge
    assert int(rows[0]) == math.ceil(top - 0.5)


def test_dof_depths(rendered):
    s = rendered["dof"]
    assert s.fov_deg == pytest.approx(ThinLens(50.0, 2.8, math.inf, 36.0).fov_deg, rel=1e-12)
    for k, z in enumerate(dof.CARD_DISTANCES_M):
        assert (_interior(s, f"card{k}", shrink=12) == z).all()
    assert torch.isinf(s.depth_m[0, 0, 0]).all()  # sky along the top row
    assert set(torch.unique(s.depth_m).tolist()) == {1.0, 2.0, 4.0, 8.0, 16.0, math.inf}
    # the cards subtend the same angle
    widths = [s.object(f"card{k}").box_px[2] - s.object(f"card{k}").box_px[0] for k in range(4)]
    assert np.allclose(widths, widths[0], rtol=1e-9)


def test_tumbling_e_depth(rendered):
    assert (rendered["tumbling-e"].depth_m == 6.0).all()


# -- chart geometry -----------------------------------------------------------
def _check_rows(s):
    assert s.chart_rows, "expected at least one drawn row"
    for row in s.chart_rows:
        expected_px = row.letter_arcmin / s.pixel_arcmin
        assert row.letter_arcmin == pytest.approx(5 * 10 ** row.logmar)
        assert row.letter_px == pytest.approx(expected_px, rel=1e-4)
        assert row.letter_px >= MIN_LETTER_PX
        assert len(row.letters) == 5 and len(row.boxes_px) == 5
        for left, top, right, bottom in row.boxes_px:
            assert right - left == pytest.approx(expected_px, rel=1e-4)
            assert bottom - top == pytest.approx(expected_px, rel=1e-4)
    # rows are the largest ones, in order, down to the first one too small to draw
    n = len(s.chart_rows)
    assert [r.logmar for r in s.chart_rows] == list(ACUITY_LOGMAR[:n])
    if n < len(ACUITY_LOGMAR):
        assert chart.letter_arcmin(ACUITY_LOGMAR[n]) / s.pixel_arcmin < MIN_LETTER_PX


def test_room_chart_rows(rendered):
    s = rendered["room"]
    _check_rows(s)
    assert [r.snellen for r in s.chart_rows] == ["20/200", "20/160", "20/125", "20/100", "20/80"]
    assert "20/200" in s.description and "20/80" in s.description and "20/63" not in s.description


def test_tumbling_e_chart_reaches_20_20(rendered):
    s = rendered["tumbling-e"]
    _check_rows(s)
    assert s.chart_rows[-1].snellen == "20/20"


@pytest.mark.parametrize("name,row", [("room", 0), ("room", 4), ("tumbling-e", 10)])
def test_letter_size_in_pixels(rendered, name, row):
    """Measure one letter in the image: its ink area is n_cells (h / 5)^2 and its
    bounding box is h tall, with h = letter angle / pixel pitch (5 arcmin at 20/20)."""
    s = rendered[name]
    r = s.chart_rows[row]
    h_expected = r.letter_arcmin / s.pixel_arcmin
    ch = r.letters[0]
    mask = sloan_letter(ch) if name == "room" else tumbling_e(
        glyphs.TUMBLING_E_ORIENTATIONS["RULD".index(ch)])
    ink = _ink(s, r.boxes_px[0])
    h_from_area = 5 * math.sqrt(ink.sum() / mask.sum())
    assert h_from_area == pytest.approx(h_expected, rel=1e-3)
    rows = np.nonzero(ink.max(axis=1) > 0.02)[0]
    height_bbox = rows[-1] - rows[0] + 1  # pixels touched by the letter
    assert h_expected <= height_bbox <= h_expected + 2


def test_twenty_two_hundred_letter_geometry(rendered):
    # 20/200 = 50 arcmin at 6 m = 87.3 mm; at 960 px over 60 deg that is 12.09 px.
    s = rendered["room"]
    h_m = 2 * 6.0 * math.tan(math.radians(50 / 60) / 2)
    assert h_m == pytest.approx(0.0873, abs=1e-4)
    assert s.chart_rows[0].letter_px == pytest.approx(12.09, abs=0.01)


def test_no_ink_outside_drawn_letters(rendered):
    """Rows too small to draw are left blank: the board is paper except at letters."""
    s = rendered["room"]
    left, top, right, bottom = s.object("chart").box_px
    i0, i1, j0, j1 = math.ceil(top), math.floor(bottom), math.ceil(left), math.floor(right)
    paper = np.ones((i1 - i0, j1 - j0), dtype=bool)
    for row in s.chart_rows:
        for bl, bt, br, bb in row.boxes_px:
            paper[max(0, math.floor(bt) - i0):math.ceil(bb) - i0,
                  max(0, math.floor(bl) - j0):math.ceil(br) - j0] = False
    g = s.image[0, 1, i0:i1, j0:j1].numpy()
    assert np.allclose(g[paper], np.float32(CHART_PAPER[1]), atol=1e-6)


def test_small_render_has_no_rows():
    s = get_scene("room", width=256)  # 20/200 would be 3.2 px
    assert s.chart_rows == ()
    assert "no row large enough" in s.description


# -- optotypes ----------------------------------------------------------------
def test_sloan_letters_distinct_and_full_grid():
    letters = {ch: sloan_letter(ch) for ch in SLOAN_LETTERS}
    assert SLOAN_LETTERS == "CDHKNORSVZ"
    for ch, m in letters.items():
        assert m.shape == (5, 5) and m.dtype == bool
        # the letter fills its 5 x 5 box: 5 strokes tall and wide
        assert m.any(axis=1).all() and m.any(axis=0).all()
        for other, n in letters.items():
            if other != ch:
                assert not np.array_equal(m, n), (ch, other)
    assert np.array_equal(sloan_letter("z"), letters["Z"])
    with pytest.raises(ArgumentError, match="expected one of C, D, H, K, N, O, R, S, V, Z, got 'E'"):
        sloan_letter("E")


def test_sloan_letter_returns_copy():
    sloan_letter("O")[:] = True
    assert not sloan_letter("O").all()


def test_tumbling_e_rotations():
    e = {o: tumbling_e(o) for o in glyphs.TUMBLING_E_ORIENTATIONS}
    assert e["right"].astype(int).tolist() == [[1, 1, 1, 1, 1], [1, 0, 0, 0, 0], [1, 1, 1, 1, 1],
                                              [1, 0, 0, 0, 0], [1, 1, 1, 1, 1]]
    assert np.array_equal(e["up"], np.rot90(e["right"], 1))
    assert np.array_equal(e["left"], np.rot90(e["right"], 2))
    assert np.array_equal(e["down"], np.rot90(e["right"], 3))
    assert len({m.tobytes() for m in e.values()}) == 4
    for k, o in enumerate(glyphs.TUMBLING_E_ORIENTATIONS):
        assert np.array_equal(tumbling_e(90 * k), e[o])
    # bars point up: the top row has three bar ends, the bottom row is the spine
    assert e["up"][0].tolist() == [True, False, True, False, True] and e["up"][4].all()
    with pytest.raises(ArgumentError, match="expected one of right, up, left, down"):
        tumbling_e("north")
    with pytest.raises(ArgumentError, match="multiple of 90"):
        tumbling_e(45)


def test_font():
    assert glyphs.font_glyph("a").shape == (7, 5)
    assert np.array_equal(glyphs.font_glyph("a"), glyphs.font_glyph("A"))
    assert glyphs.text_bitmap("AB").shape == (7, 11)
    assert glyphs.text_bitmap("").shape == (7, 0)
    with pytest.raises(ArgumentError, match="font_glyph: expected one of"):
        glyphs.text_bitmap("a#")


# -- rasteriser ---------------------------------------------------------------
def test_rect_coverage_is_exact_area():
    cv = canvas.Canvas(64, 64, 60.0)
    r = canvas.Rect.from_tan(2.0, -0.1, 0.13, 0.21, -0.07)
    cv.rect(r, (1.0, 1.0, 1.0), depth_m=2.0)
    left, top, right, bottom = cv.box(r)
    assert cv.rgb[0].sum() == pytest.approx((right - left) * (bottom - top), rel=1e-12)
    assert cv.rgb.max() <= 1.0
    # depth at the centres inside the box only
    jj, ii = np.meshgrid(np.arange(64) + 0.5, np.arange(64) + 0.5)
    inside = (jj >= left) & (jj < right) & (ii >= top) & (ii < bottom)
    assert np.array_equal(cv.depth == 2.0, inside)


def test_doctests():
    for mod in (scenes, glyphs):
        res = doctest.testmod(mod, optionflags=doctest.ELLIPSIS)
        assert res.failed == 0 and res.attempted > 0, mod.__name__


def test_room_constants_documented():
    assert room.Z_WALL == 6.0 and room.Z_PAGE == 0.4 and room.Z_PHONE == 0.3
