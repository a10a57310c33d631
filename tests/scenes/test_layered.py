"""Layered test scenes and their textures: geometry, luminance ratios,
determinism, the pinhole view, and errors."""
import math

import pytest
import torch

from vrtorch.errors import ArgumentError
from vrtorch.scenes import LAYERED_SCENES, layered_scene
from vrtorch.scenes.textures import disk_mask, pink_noise, text_mask, tinted_texture


def luminance(rgb):
    return 0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2]


@pytest.mark.parametrize("name", LAYERED_SCENES)
def test_scenes_are_deterministic_with_textures_larger_than_the_frame(name):
    a = layered_scene(name, width=96, margin_px=12)
    b = layered_scene(name, width=96, margin_px=12)
    assert a.width == 96 and a.height == round(96 * 3 / 4) and a.margin_px == 12
    for pa, pb in zip(a.planes, b.planes):
        assert pa.colour.shape == (3, a.height + 24, a.width + 24)
        assert torch.equal(pa.colour, pb.colour) and torch.equal(pa.alpha, pb.alpha)
        assert float(pa.colour.min()) >= 0 and bool(torch.isfinite(pa.colour).all())
    image, depth = a.pinhole_view()
    assert image.shape == (1, 3, a.height, a.width) and depth.shape == (1, 1, a.height, a.width)
    assert set(depth.flatten().tolist()) == {p.distance_m for p in a.planes}  # every plane shows


def test_three_planes_distances_and_occlusions():
    scene = layered_scene("three-planes")
    assert [p.distance_m for p in scene.planes] == [4.0, 0.8, 0.3]
    _, depth = scene.pinhole_view()
    d = depth[0, 0]
    # The post covers the full height; the cards and the wall both show beside it.
    post_col = round(0.18 * scene.width)
    assert bool((d[:, post_col] == 0.3).all())
    frac = {z: float((d == z).float().mean()) for z in (0.3, 0.8, 4.0)}
    assert all(0.1 < f < 0.6 for f in frac.values()), frac
    assert float(scene.planes[0].alpha.min()) == 1.0  # the wall is opaque


def test_window_sky_is_ten_times_the_frame_and_has_panes():
    scene = layered_scene("window")
    sky, frame = scene.planes
    assert math.isinf(sky.distance_m) and frame.distance_m == 0.5
    ratio = float(luminance(sky.colour).mean() / luminance(frame.colour).mean())
    assert ratio == pytest.approx(10.0, rel=1e-9)
    m = scene.margin_px
    panes = float((frame.alpha[m:m + scene.height, m:m + scene.width] == 0).float().mean())
    assert 0.3 < panes < 0.8 and bool(((frame.alpha == 0) | (frame.alpha == 1)).all())


def test_white_over_black():
    black, white = layered_scene("white-over-black").planes
    assert float(black.colour.abs().max()) == 0 and float(white.colour.min()) == 1
    assert white.distance_m == 0.4 and black.distance_m == 0.8
    image, _ = layered_scene("white-over-black").pinhole_view()
    assert float(image.mean()) == pytest.approx(0.5 * 0.4, abs=0.01)  # half the height, 0.4 the width


def test_pink_noise_has_a_one_over_f_amplitude_spectrum():
    g = torch.Generator().manual_seed(0)
    n = pink_noise(256, 256, g)
    assert float(n.mean()) == pytest.approx(0, abs=1e-12)
    assert float(n.square().mean()) == pytest.approx(1, rel=1e-9)
    amp = torch.fft.rfft2(n).abs()
    f = torch.sqrt(torch.fft.fftfreq(256)[:, None] ** 2 + torch.fft.rfftfreq(256)[None] ** 2)
    low = amp[(f > 0.02) & (f < 0.04)].mean()
    high = amp[(f > 0.2) & (f < 0.4)].mean()
    assert float(low / high) == pytest.approx(10.0, rel=0.2)  # 10x the frequency, 1/10 the amplitude


def test_texture_helpers():
    g = torch.Generator().manual_seed(1)
    tex = tinted_texture(32, 48, g, (0.2, 0.4, 0.6))
    assert torch.allclose(tex.mean((-2, -1)), torch.tensor([0.2, 0.4, 0.6], dtype=torch.float64))
    ink = text_mask(20, 60, ["AB"], cell_px=2, top_px=1, left_px=1)
    assert float(ink.sum()) > 0 and float(ink.max()) == 1
    disk = disk_mask(21, 21, (10.5, 10.5), 6.0)
    assert float(disk.sum()) == pytest.approx(math.pi * 36, rel=0.01)
    assert 0 < float(disk[10, 4]) < 1 and float(disk[10, 10]) == 1  # soft rim, solid inside


def test_bad_arguments():
    with pytest.raises(ArgumentError, match="name: expected one of 'three-planes'"):
        layered_scene("four-planes")
    with pytest.raises(ArgumentError, match=r"width: expected an integer in \[16, 4096\]"):
        layered_scene("window", width=8)
    with pytest.raises(ArgumentError, match="margin_px: expected an integer"):
        layered_scene("window", margin_px=-1)


def test_planes_of_view_give_back_their_pinhole_view():
    from vrtorch.scenes import get_scene
    from vrtorch.scenes.layered import pinhole_view, planes_of_view

    room = get_scene("room", width=96)
    planes = planes_of_view(room.image, room.depth_m, 10)
    distances = [p.distance_m for p in planes]
    assert distances == sorted(set(room.depth_m.flatten().tolist()), reverse=True)
    image, depth = pinhole_view(planes, 96, room.image.shape[-2])
    assert torch.equal(image, room.image) and torch.equal(depth, room.depth_m)
    # Beyond the frame the textures are reflections of it.
    assert torch.equal(planes[0].colour[:, 10:-10, 9], planes[0].colour[:, 10:-10, 11])
    with pytest.raises(ArgumentError, match="margin_px"):
        planes_of_view(room.image, room.depth_m, -1)


def test_room_planes_keep_what_nearer_objects_hide():
    from vrtorch.scenes import get_scene, room_planes
    from vrtorch.scenes.layered import pinhole_view
    from vrtorch.scenes.room import Z_PAGE, Z_PHONE, Z_TABLE, Z_WALL

    W, H = 160, 90
    room = get_scene("room", width=W, height=H)
    planes = room_planes(W, H, margin_px=12)
    by_z = {p.distance_m: p for p in planes}
    assert [p.distance_m for p in planes] == sorted(by_z, reverse=True)  # far first
    assert {float(torch.tensor(z)) for z in by_z} == set(room.depth_m.flatten().tolist())  # float32 depth
    # Their pinhole view is the room's picture (the same painting, composited by plane).
    image, depth = pinhole_view(planes, W, H)
    torch.testing.assert_close(image, room.image, rtol=0, atol=1e-6)
    frame = (slice(12, 12 + H), slice(12, 12 + W))
    # The depths differ only on outline pixels (point-sampled against most visible).
    partial = torch.stack([(p.alpha[frame] > 0) & (p.alpha[frame] < 1) for p in planes]).any(0)
    differ = (depth != room.depth_m)[0, 0]
    assert bool(differ.any()) and not bool((differ & ~partial).any())
    # Hidden content is there: the wall behind the phone, the table under the page,
    # the landscape behind the whole wall; the window opening is cut out of the wall.
    phone = room.object("phone").box_px
    centre = (int((phone[1] + phone[3]) / 2), int((phone[0] + phone[2]) / 2))
    assert float(by_z[Z_PHONE].alpha[frame][centre]) == 1.0
    assert float(by_z[Z_WALL].alpha[frame][centre]) == 1.0
    page = room.object("page").box_px
    below = (min(H - 1, int(page[3]) - 1), int((page[0] + page[2]) / 2))
    assert float(by_z[Z_PAGE].alpha[frame][below]) == 1.0 and float(by_z[Z_TABLE].alpha[frame][below]) == 1.0
    assert bool((by_z[math.inf].alpha[frame] == 1).all())
    window = room.object("window").box_px
    inside = (int((window[1] + window[3]) / 2) + 2, int(window[0]) + 3)
    assert float(by_z[Z_WALL].alpha[frame][inside]) == 0.0
    assert bool((room.depth_m[0, 0][inside] == math.inf))
