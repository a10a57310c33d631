"""Layer assignment and occlusion fill (vrtorch.rendering.layers) against hand
values: soft weights that sum to one, a census that agrees with the weights, a
dilation that is the square dilation, a fill that extends flat colour flatly."""
import pytest
import torch
import torch.nn.functional as F

from vrtorch.rendering import layers
from vrtorch.rendering.layers import (_dilate, _smooth, bounding_box, layer_census, layer_coordinate,
                                      layer_weight, occlusion_fill, occlusion_zone, slab_coordinate)


def coordinates(B=2, H=9, W=11, seed=0):
    g = torch.Generator().manual_seed(seed)
    t = torch.rand(B, 1, H, W, generator=g, dtype=torch.float64) * 5 - 1.5
    t[0, 0, 2, 3] = 2.0  # exactly on a layer
    t[1, 0, :, :] += 1.25  # the second image spans other layers
    return t


def test_layer_coordinate_counts_spacings_from_the_anchor():
    prox = torch.tensor([0.5, 1.0, 2.25], dtype=torch.float64)
    torch.testing.assert_close(layer_coordinate(prox, 0.5, 0.25), torch.tensor([0.0, 2.0, 7.0],
                                                                               dtype=torch.float64))


@pytest.mark.parametrize("soft", [True, False])
def test_layer_weights_sum_to_one_at_every_pixel(soft):
    t = coordinates()
    total = sum(layer_weight(t, k, soft) for k in range(-3, 8))
    torch.testing.assert_close(total, torch.ones_like(t), rtol=0, atol=1e-15)


def test_soft_weights_are_linear_between_the_two_nearest_layers():
    t = torch.tensor([2.25, 2.0, -0.5, 3.75], dtype=torch.float64)
    torch.testing.assert_close(layer_weight(t, 2, True), torch.tensor([0.75, 1.0, 0.0, 0.0],
                                                                      dtype=torch.float64))
    torch.testing.assert_close(layer_weight(t, 3, True), torch.tensor([0.25, 0.0, 0.0, 0.25],
                                                                      dtype=torch.float64))
    torch.testing.assert_close(layer_weight(t, -1, True), torch.tensor([0.0, 0.0, 0.5, 0.0],
                                                                       dtype=torch.float64))
    assert layer_weight(t, 2, False).tolist() == [1.0, 1.0, 0.0, 0.0]
    assert layer_weight(t, 4, False).tolist() == [0.0, 0.0, 0.0, 1.0]


def test_slab_is_the_floor_and_its_fraction_the_upper_twins_weight():
    t = torch.tensor([2.25, 2.0, -0.5, 3.75], dtype=torch.float64)
    slab, frac = slab_coordinate(t, True)
    assert slab.tolist() == [2.0, 2.0, -1.0, 3.0] and frac.tolist() == [0.25, 0.0, 0.5, 0.75]
    slab, frac = slab_coordinate(t, False)
    assert slab.tolist() == [2.0, 2.0, -0.0, 4.0] and frac.tolist() == [0.0] * 4


@pytest.mark.parametrize("soft", [True, False])
def test_census_agrees_with_the_weights(soft):
    t = coordinates()
    B, _, H, W = t.shape
    ks, pixels, boxes = layer_census(t, soft)
    every = [k for k in range(-4, 9) if bool((layer_weight(t, k, soft) > 0).any())]
    assert ks == every
    for i, k in enumerate(ks):
        w = layer_weight(t, k, soft)
        torch.testing.assert_close(pixels[:, i], w.sum((1, 2, 3)), rtol=1e-12, atol=0)
        for b in range(B):
            box = bounding_box(w[b, 0] > 0, 0)
            assert tuple(boxes[b, i].tolist()) == (box if box else (-1, -1, -1, -1)), (k, b)
    assert (boxes == -1).any()  # some layer is in one image only


def test_bounding_box_grows_by_the_margin_and_stays_in_the_mask():
    mask = torch.zeros(10, 12, dtype=torch.bool)
    assert bounding_box(mask, 3) is None
    mask[4, 5] = mask[6, 8] = True
    assert bounding_box(mask, 0) == (4, 7, 5, 9)
    assert bounding_box(mask, 2) == (2, 9, 3, 11)
    assert bounding_box(mask, 5) == (0, 10, 0, 12)


def square_dilation(mask, r):
    return F.max_pool2d(mask[None, None], 2 * r + 1, stride=1, padding=r)[0, 0]


@pytest.mark.parametrize("radius", [0, 1, 3, 7])
def test_narrow_dilation_is_the_square_dilation(radius):
    mask = torch.zeros(20, 23, dtype=torch.float64)
    mask[5, 6] = mask[12, 18] = mask[19, 0] = 1.0
    assert torch.equal(_dilate(mask, radius), square_dilation(mask, radius))


@pytest.mark.parametrize("radius", [16, 40])
def test_wide_dilation_covers_the_radius_and_less_than_two_coarse_pixels_more(radius):
    mask = torch.zeros(97, 101, dtype=torch.float64)
    mask[40, 41] = mask[43, 70] = 1.0
    f = radius // 8
    out = _dilate(mask, radius)
    assert out.shape == mask.shape
    assert bool((out >= square_dilation(mask, radius)).all())
    assert bool((out <= square_dilation(mask, radius + 2 * f - 1)).all())


@pytest.mark.parametrize("radius", [16, 40])
def test_wide_dilation_is_made_on_a_grid_coarser_by_radius_over_8(radius):
    mask = torch.zeros(97, 101, dtype=torch.float64)
    mask[40, 41] = 1.0
    f = radius // 8
    n, m = 97 // f * f, 101 // f * f
    blocks = _dilate(mask, radius)[:n, :m].reshape(n // f, f, m // f, f)
    assert torch.equal(blocks.amax((1, 3)), blocks.amin((1, 3)))  # constant on f x f blocks


def line_spread(x, radius, axis):
    """Centre and standard deviation of the smoothed profile across a line (C=1)."""
    out = _smooth(x, radius)[0]
    p = out[out.shape[0] // 2] if axis == 1 else out[:, out.shape[1] // 2]
    i = torch.arange(p.numel(), dtype=torch.float64)
    m = (p * i).sum() / p.sum()
    return float(m), float(((p * (i - m) ** 2).sum() / p.sum()).sqrt()), float(p.sum())


@pytest.mark.parametrize("radius", [8, 16, 40])
@pytest.mark.parametrize("axis", [0, 1])
def test_smoothing_is_a_blur_of_about_half_the_radius_on_both_axes(radius, axis):
    x = torch.zeros(1, 200, 240, dtype=torch.float64)
    if axis == 1:
        x[0, :, 120] = 1.0
    else:
        x[0, 100, :] = 1.0
    centre, sigma, energy = line_spread(x, radius, axis)
    assert 0.35 * radius < sigma < 0.5 * radius
    assert abs(centre - (120 if axis == 1 else 100)) <= radius // 8 and energy == pytest.approx(1.0, rel=1e-12)


def test_smoothing_a_short_or_narrow_image_keeps_its_shape_and_flat_colour():
    for shape in ((2, 14, 240), (2, 240, 14), (1, 3, 3)):
        flat = torch.full(shape, 0.3, dtype=torch.float64)
        torch.testing.assert_close(_smooth(flat, 40), flat, rtol=1e-12, atol=0)


@pytest.mark.parametrize("shape", [(1, 20, 120), (1, 120, 20)])
def test_smoothing_keeps_four_coarse_pixels_across_a_short_or_narrow_image(shape):
    # The grid coarser by radius / 4 is capped at a quarter of the image's height
    # and width: 20 px across at radius 40 are smoothed as at radius 20 (by 5).
    x = torch.rand(shape, generator=torch.Generator().manual_seed(6), dtype=torch.float64)
    torch.testing.assert_close(_smooth(x, 40), _smooth(x, 20), rtol=0, atol=0)


@pytest.mark.parametrize("axis", [0, 1])
def test_smoothing_an_image_four_coarse_pixels_across_is_the_full_blur(axis):
    # At radius 40 the grid is coarser by 10: an image 40 px across (exactly four
    # coarse pixels, the cap) is blurred along its other axis as a wide one is.
    short = torch.zeros(1, 40, 240, dtype=torch.float64)
    tall = torch.zeros(1, 200, 240, dtype=torch.float64)
    short[0, :, 120] = tall[0, :, 120] = 1.0
    if axis == 0:
        short, tall = short.transpose(-2, -1), tall.transpose(-2, -1)
    out_short, out_tall = _smooth(short, 40), _smooth(tall, 40)
    if axis == 0:
        out_short, out_tall = out_short.transpose(-2, -1), out_tall.transpose(-2, -1)
    torch.testing.assert_close(out_short[0], out_tall[0, :40].expand(40, 240), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("axis", [0, 1])
def test_smoothing_keeps_a_line_in_place_where_the_coarse_grid_overhangs(axis):
    # 249 px at radius 40 (a grid coarser by 10): the last coarse pixel holds 9 px,
    # which must still count (dropping it would stretch the image by 249 / 240).
    x = torch.zeros(1, 249, 249, dtype=torch.float64)
    if axis == 1:
        x[0, :, 200] = 1.0
    else:
        x[0, 200, :] = 1.0
    centre, _, energy = line_spread(x, 40, axis)
    assert abs(centre - 200) <= 40 // 8 and energy == pytest.approx(1.0, rel=1e-2)  # 249 / 250


def test_smoothing_continues_the_image_past_its_border_as_its_edge_pixels():
    # Fill colours near a crop's edge: what lies past it is taken to be its edge
    # pixels (replicate), not a mirror image of the pixels inside.
    g = torch.Generator().manual_seed(3)
    x = torch.rand(2, 20, 24, generator=g, dtype=torch.float64)
    wide = F.pad(x[None], (8, 8, 8, 8), mode="replicate")[0]
    torch.testing.assert_close(_smooth(x, 4), _smooth(wide, 4)[:, 8:-8, 8:-8], rtol=1e-12, atol=1e-15)


def test_smoothing_keeps_flat_colour_flat_and_blurs_a_step():
    flat = torch.full((2, 40, 50), 0.3, dtype=torch.float64)
    torch.testing.assert_close(_smooth(flat, 12), flat, rtol=1e-12, atol=0)
    step = torch.zeros(1, 40, 50, dtype=torch.float64)
    step[:, :, 25:] = 1.0
    out = _smooth(step, 4)[0]
    assert float(out[:, 0].max()) < 1e-3 and float(out[:, -1].min()) > 1 - 1e-3
    assert 0.2 < float(out[20, 24]) < 0.8 and bool((out[:, 1:] >= out[:, :-1] - 1e-12).all())


def step_coordinates(H=40, W=120, edge=60):
    t = torch.zeros(H, W, dtype=torch.float64)
    t[:, edge:] = 3.0
    return t


def test_no_jump_no_occlusion_zone():
    t = torch.linspace(0, 2, 50, dtype=torch.float64).expand(30, 50).clone()  # 0.04 per pixel
    fill, hide = occlusion_zone(t, 0.5, 4)
    assert not fill.any() and not hide.any()


@pytest.mark.parametrize("axis", [0, 1])
def test_occlusion_zone_is_one_at_the_jump_and_falls_to_zero_away_from_it(axis):
    """A jump between columns 59 and 60 (or rows): fill is 1 within the radius r (3),
    falls to 0 across the 7 px blur past its 2 r band; hide is 1 wherever fill is
    not 0 and falls to 0 past its 4 r band; both mirror-symmetric about the jump."""
    t = step_coordinates()
    t = t if axis == 1 else t.T.contiguous()
    r = 3
    fill, hide = occlusion_zone(t, 0.5, r)
    dist = (torch.arange(120, dtype=torch.float64) - 59.5).abs()  # from the jump, along the axis
    dist = dist.expand(40, 120) if axis == 1 else dist[:, None].expand(120, 40)
    torch.testing.assert_close(fill[dist <= r + 0.5], torch.ones_like(fill[dist <= r + 0.5]))
    assert bool((fill[dist <= 2 * r + 2.5] > 0.05).all()) and not fill[dist > 2 * r + 3.5].any()
    assert bool((hide[dist <= 2 * r + 3.5] == 1).all()) and bool((hide[dist <= 4 * r + 2.5] > 0.05).all())
    assert not hide[dist > 4 * r + 3.5].any()
    flip = -1 if axis == 1 else 0
    assert torch.equal(fill, fill.flip(flip)) and torch.equal(hide, hide.flip(flip))
    assert 0 <= float(fill.min()) and float(hide.max()) <= 1


@pytest.mark.parametrize("axis", [0, 1])
def test_jumps_below_the_threshold_are_not_edges(axis):
    t = step_coordinates()
    t = t if axis == 1 else t.T.contiguous()
    assert not occlusion_zone(t, 3.0, 3)[0].any()  # a jump of 3.0 is not more than 3.0
    assert occlusion_zone(t, 2.99, 3)[0].any()


def test_occlusion_fill_extends_flat_colour_flatly_behind_nearer_layers():
    H, W = 30, 40
    colour = torch.empty(3, H, W, dtype=torch.float64)
    colour[:] = torch.tensor([0.2, 0.5, 0.9], dtype=torch.float64)[:, None, None]
    weight = torch.zeros(H, W, dtype=torch.float64)
    weight[:, :20] = 0.75
    hidden = torch.zeros(H, W, dtype=torch.float64)
    hidden[:, 20:] = 1.0
    hidden[:, 10:20] = 0.25  # nearer content over part of the layer's own pixels
    r = 6
    # Nothing farther is visible anywhere: the layer's share of what is seen is 1.
    premult, cover = occlusion_fill(colour, weight, hidden, r, visible=torch.where(weight > 0, weight, 0.0))
    band = torch.zeros(H, W, dtype=torch.float64)
    band[:, :20 + r] = 1.0
    band = band * hidden
    torch.testing.assert_close(cover, weight + band, rtol=0, atol=1e-15)
    seen = cover > 0
    torch.testing.assert_close((premult / cover.clamp_min(1e-300))[:, seen],
                               colour[:, seen], rtol=1e-12, atol=0)
    assert not cover[:, 20 + r:].any()


def test_occlusion_fill_takes_the_nearest_colour_behind_an_edge():
    H, W = 32, 64
    colour = torch.zeros(1, H, W, dtype=torch.float64)
    colour[:, :, :16] = 1.0  # the layer is 1 far from the occluder, 0 next to it
    weight = torch.zeros(H, W, dtype=torch.float64)
    weight[:, :32] = 1.0
    hidden = 1 - weight
    premult, cover = occlusion_fill(colour, weight, hidden, 8)
    fill = premult / cover.clamp_min(1e-300)
    # Just behind the edge, the visible colour nearest to it (0), not the layer's mean
    # (0.5), which stands in at the far end of the band, beyond every average's reach.
    assert float(fill[:, :, 32:35].abs().max()) < 0.1
    torch.testing.assert_close(fill[:, :, 39], torch.full((1, H), 0.5, dtype=torch.float64), rtol=1e-3, atol=0)
    torch.testing.assert_close(cover[:, 32:40], torch.ones(H, 8, dtype=torch.float64))
    assert not cover[:, 40:].any()


def test_occlusion_fill_behind_an_occluder_on_two_layers_goes_on_from_each_side():
    # A strip (columns 24-39) in front of a near layer (rows 32-63: a table) and a
    # farther one (rows 0-31: the wall). Behind the strip the table goes on only
    # from its own side: fully near the bottom, not at all near the top, half at
    # the boundary; the wall fills the rest of what the strip hides.
    H, W = 64, 64
    strip = torch.zeros(H, W, dtype=torch.float64)
    strip[:, 24:40] = 1.0
    table = torch.zeros(H, W, dtype=torch.float64)
    table[32:] = 1.0
    table = table * (1 - strip)
    colour = torch.ones(1, H, W, dtype=torch.float64)
    _, cover = occlusion_fill(colour, table, strip, 16)  # visible: 1 - strip
    behind = cover[:, 28:36].mean(1)
    assert float(behind[56:].min()) > 0.95  # the widest average (16 px) still sees some wall
    assert float(behind[:8].max()) < 0.01
    assert abs(float(behind[30:34].mean()) - 0.5) < 0.1
    assert bool((behind[1:] >= behind[:-1] - 1e-12).all())  # grows towards the table
    wall = (1 - strip) * (1 - table)
    _, cover_wall = occlusion_fill(colour, wall, strip + table, 16, visible=wall)
    # Nothing farther than the wall: it fills all it hides within its band (16 px).
    torch.testing.assert_close(cover_wall[:48, 28:36], torch.ones(48, 8, dtype=torch.float64))
    assert not cover_wall[48:, 28:36].any()


def test_farthest_layer_however_faint_fills_all_it_hides_within_its_band():
    # Nothing farther is visible (visible = the layer's own weight): behind the
    # nearer layers it covers exactly what they hide, even where its own weight is
    # a soft assignment's 1e-9.
    H, W = 24, 40
    weight = torch.zeros(H, W, dtype=torch.float64)
    weight[:, :16] = 1e-9
    hidden = 1 - weight
    _, cover = occlusion_fill(torch.ones(1, H, W, dtype=torch.float64), weight, hidden, 6)
    torch.testing.assert_close(cover[:, :22], torch.ones(H, 22, dtype=torch.float64), rtol=0, atol=1e-15)
    assert not cover[:, 22:].any()


def test_occlusion_fill_goes_on_wholly_behind_its_own_pixels():
    # A layer at weight 0.5 under a nearer one (0.25) with a farther one showing
    # (0.25): behind its own pixels it is not shared with the farther layer, it fills
    # all the nearer one hides there with its own colour; beyond them, its share.
    H, W = 24, 48
    weight = torch.zeros(H, W, dtype=torch.float64)
    weight[:, :24] = 0.5
    hidden = torch.zeros(H, W, dtype=torch.float64)
    hidden[:, 16:32] = 0.25
    visible = 1 - hidden
    colour = torch.rand(2, H, W, generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    premult, cover = occlusion_fill(colour, weight, hidden, 4, visible)
    torch.testing.assert_close(cover[:, :24], (weight + hidden)[:, :24], rtol=0, atol=1e-15)
    torch.testing.assert_close(premult[:, :, :24], (colour * (weight + hidden))[:, :, :24], rtol=1e-12, atol=0)
    beyond = cover[:, 24:27]  # its share of what shows there, falling off away from it
    assert bool((beyond < 0.25).all()) and bool((beyond > 0).all())
    assert bool((beyond[:, 1:] < beyond[:, :-1]).all())


@pytest.mark.parametrize("radius,scales", [(3, [4]), (4, [4]), (5, [8, 4]), (20, [32, 16, 8, 4])])
def test_occlusion_fill_averages_at_4_8_16_px_up_to_the_band_coarse_to_fine(monkeypatch, radius, scales):
    used = []
    smooth = layers._smooth
    monkeypatch.setattr(layers, "_smooth", lambda x, r: used.append(r) or smooth(x, r))
    weight = torch.zeros(16, 48, dtype=torch.float64)
    weight[:, :24] = 1.0
    layers.occlusion_fill(torch.ones(1, 16, 48, dtype=torch.float64), weight, 1 - weight, radius)
    assert used == scales


def test_occlusion_fill_with_nothing_hidden_is_the_layer_itself():
    g = torch.Generator().manual_seed(5)
    colour = torch.rand(3, 12, 14, generator=g, dtype=torch.float64)
    weight = torch.rand(12, 14, generator=g, dtype=torch.float64)
    premult, cover = occlusion_fill(colour, weight, torch.zeros(12, 14, dtype=torch.float64), 5)
    torch.testing.assert_close(premult, weight * colour, rtol=0, atol=0)
    assert cover is weight


@pytest.mark.parametrize("soft", [True, False])
def test_census_box_of_a_layer_in_the_first_row_and_column_only(soft):
    t = torch.zeros(1, 1, 3, 4, dtype=torch.float64)
    t[0, 0, 0, 0] = 5.0
    ks, pixels, boxes = layer_census(t, soft)
    assert ks == [0, 5] and pixels.tolist() == [[11.0, 1.0]]
    assert boxes[0, 1].tolist() == [0, 1, 0, 1] and boxes[0, 0].tolist() == [0, 3, 0, 4]


@pytest.mark.parametrize("soft,value", [(True, 2.0), (False, 2.0), (False, 2.25)])
def test_census_of_a_plane_on_one_layer_is_every_pixel_of_every_image(soft, value):
    # A plane on a layer (hard: within half a spacing of it), as a training pair's:
    # one layer, all H W pixels of each image, a box of the whole image, in t's dtype
    # and shapes (B, 1) and (B, 1, 4), as for any other census.
    t = torch.full((2, 1, 3, 5), value, dtype=torch.float64)
    ks, pixels, boxes = layer_census(t, soft)
    assert ks == [2]
    assert pixels.dtype == torch.float64 and pixels.tolist() == [[15.0], [15.0]]
    assert boxes.shape == (2, 1, 4) and boxes.tolist() == [[[0, 3, 0, 5]], [[0, 3, 0, 5]]]


def test_census_without_sums_gives_boxes_only_and_far_apart_layers_keep_their_indices():
    plane = torch.full((1, 1, 3, 4), 2.0, dtype=torch.float64)
    ks, sums, boxes = layer_census(plane, True, pixels=False)
    assert (ks, sums, boxes.tolist()) == ([2], None, [[[0, 3, 0, 4]]])
    # 301 layers apart (more than a byte counts): both layers, at their own indices.
    t = torch.zeros(1, 1, 2, 3, dtype=torch.float64)
    t[0, 0, 1, 2] = 300.0
    for soft in (True, False):
        ks, sums, boxes = layer_census(t, soft)
        assert ks == [0, 300] and sums.tolist() == [[5.0, 1.0]], soft
        assert boxes.tolist() == [[[0, 2, 0, 3], [1, 2, 2, 3]]]
        assert layer_census(t, soft, pixels=False)[1] is None
