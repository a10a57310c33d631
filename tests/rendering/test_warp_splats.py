"""The reference warp's pieces worked out by hand: bilinear forward splats
(weights, targets, what falls outside the frame), the nearest-surface test,
accumulation, and the background pushed across depth jumps."""
import math

import torch

from vrtorch.rendering.warp import PEELS, _accumulate, _background, _nearest, _splats, _views

M, H, W = 1, 3, 4
WP = W + 2 * M  # padded frame width


def splats(cols, rows, src):
    target, weight, source = _splats(torch.tensor(cols, dtype=torch.float64),
                                     torch.tensor(rows, dtype=torch.float64),
                                     torch.tensor(src), M, H, W, WP, torch.float64)
    return sorted(zip(target.tolist(), weight.tolist(), source.tolist()))


def test_a_splat_spreads_bilinearly_over_four_pixels():
    # Padded (2, 3) is frame (1, 2); moved 0.25 px right and 0.5 px down: (1.5, 2.25).
    assert splats([[0.25]], [[0.5]], [2 * WP + 3]) == [(6, 0.375, 0), (7, 0.125, 0), (10, 0.375, 0),
                                                       (11, 0.125, 0)]


def test_whole_pixel_moves_land_on_one_pixel_and_rays_have_their_own_frames():
    # Frame pixels (0, 0) and (1, 1); ray 0 moves the second 1 px right, ray 1 moves the first
    # out of the frame (left) and the second 1 px up; ray 1's targets follow ray 0's 3 x 4 frame.
    got = splats([[0.0, 1.0], [-1.0, 0.0]], [[0.0, 0.0], [1.0, -1.0]], [WP + 1, 2 * WP + 2])
    assert got == [(0, 1.0, 0), (1 * 4 + 2, 1.0, 1), (12 + 0 * 4 + 1, 1.0, 1)]


def test_splats_outside_the_frame_are_dropped_and_the_border_moves_in():
    # Frame (0, 3) moved half a pixel right and down: the right column is outside.
    assert splats([[0.5]], [[0.5]], [WP + 4]) == [(3, 0.25, 0), (7, 0.25, 0)]
    # The border pixel at padded (0, 0) (frame (-1, -1)) moved in by half a pixel each way.
    assert splats([[0.5]], [[0.5]], [0]) == [(0, 0.25, 0)]
    # Moved out past the bottom: nothing lands.
    assert splats([[0.0]], [[3.0]], [WP + 1]) == []


def test_the_nearest_surface_on_a_pixel_takes_everything_within_the_tolerance():
    target = torch.tensor([0, 0, 0, 1, 2, 2])
    prox = torch.tensor([1.0, 2.0, 1.95, 0.5, 3.0, 2.9], dtype=torch.float64)
    assert _nearest(target, prox, 3, 0.1).tolist() == [False, True, True, True, True, True]
    assert _nearest(target, prox, 3, 0.01).tolist() == [False, True, False, True, True, False]


def test_accumulation_sums_weights_and_weighted_colour_per_pixel():
    cover, premult = _accumulate(torch.tensor([2, 0, 2]), torch.tensor([0.5, 0.25, 0.125], dtype=torch.float64),
                                 torch.tensor([[1.0, 2.0], [4.0, 8.0], [16.0, 32.0]], dtype=torch.float64), 3)
    assert cover.tolist() == [0.25, 0.0, 0.625]
    assert premult.tolist() == [[1.0, 2.0], [0.0, 0.0], [2.5, 5.0]]


def row(values):
    return torch.tensor([[values]], dtype=torch.float64)  # (1, 1, w)


def test_the_far_side_of_a_jump_is_pushed_one_pixel_per_step():
    colour, prox = row([1.0, 1.0, 1.0, 5.0, 5.0]), torch.tensor([[2.0, 2.0, 2.0, 0.5, 0.5]], dtype=torch.float64)
    bg_c, bg_p, changed = _background(colour, prox, 0.1, 1)
    assert bg_c.tolist() == [[[1.0, 1.0, 5.0, 5.0, 5.0]]] and bg_p.tolist() == [[2.0, 2.0, 0.5, 0.5, 0.5]]
    assert changed.tolist() == [[False, False, True, False, False]]
    bg_c, bg_p, changed = _background(colour, prox, 0.1, 10)  # stops once nothing is left to push
    assert bg_c.tolist() == [[[5.0] * 5]] and changed.tolist() == [[True, True, True, False, False]]
    # Within the tolerance it is one surface: nothing moves.
    assert not _background(colour, prox, 1.6, 3)[2].any()


def test_the_pushed_colour_is_the_mean_of_the_farthest_neighbours():
    colour = torch.tensor([[[0.0, 2.0, 0.0], [0.0, 9.0, 0.0], [0.0, 4.0, 0.0]]], dtype=torch.float64)
    prox = torch.tensor([[3.0, 0.5, 3.0], [3.0, 3.0, 3.0], [3.0, 0.55, 3.0]], dtype=torch.float64)
    bg_c, bg_p, changed = _background(colour, prox, 0.1, 1)
    # The centre sees far content above (0.5) and below (0.55, within 0.1 of it): their mean.
    assert float(bg_c[0, 1, 1]) == 3.0 and float(bg_p[1, 1]) == 0.5 and bool(changed[1, 1])
    assert math.isclose(float(bg_c[0, 1, 0]), 3.0) and float(bg_p[1, 0]) == 0.5  # sees the same two


def view_of_a_row(prox, shift, fill_src=(), fill_prox=(), fill_colour=None):
    """One ray's view of a 1 x 6 row (no border) whose pixel j has colour j and
    proximity ``prox[j]``, each moved ``shift(prox)`` columns: (6,) colours."""
    colour = torch.arange(6, dtype=torch.float64)[:, None]
    prox = torch.tensor(prox, dtype=torch.float64)

    def move(q):
        return shift(q)[None], torch.zeros_like(q)[None]

    fill_colour = torch.zeros(0, 1, dtype=torch.float64) if fill_colour is None else fill_colour
    out = _views(colour, prox, fill_colour, torch.tensor(fill_prox, dtype=torch.float64),
                 torch.tensor(fill_src, dtype=torch.long), move, 0.1, 0, 1, 6, 6)
    return out[0, :, 0]


def test_six_half_covering_surfaces_on_a_pixel_peel_near_over_far_the_last_peel_taking_the_rest():
    # Pixel j (proximity j + 1) moves by 0.5 - j px: all six land at 0.5, half on pixels
    # 0 and 1 each. Near over far: 5 (1/2), 4 (1/4), 3 (1/8); the last of the 4 peels
    # takes the three left together (their cover 1.5 clamped to 1): (0 + 1 + 2) / 3 x 1/8.
    assert PEELS == 4
    view = view_of_a_row([1.0, 2.0, 3.0, 4.0, 5.0, 6.0], lambda q: 1.5 - q)
    want = 5 / 2 + 4 / 4 + 3 / 8 + (0 + 1 + 2) / 3 / 8
    torch.testing.assert_close(view[:2], torch.full((2,), want, dtype=torch.float64), rtol=1e-14, atol=0)


def test_a_half_covered_pixel_with_nothing_behind_nor_filled_is_its_surface_renormalised():
    # Pixel j moves by 0.5 j px (proximity j + 1): pixel 1 lands at 1.5, half on frame
    # pixels 1 and 2; nothing lies behind it. A pushed background pixel (at 0.5 D, moved
    # -0.25 px) lands on pixel 0 only, which pixel 0 covers already. Pixel 1 is then pixel
    # 1's colour alone, renormalised (not darkened by the half that nothing covers).
    view = view_of_a_row([1.0, 2.0, 3.0, 4.0, 5.0, 6.0], lambda q: 0.5 * (q - 1),
                         fill_src=[0], fill_prox=[0.5], fill_colour=torch.tensor([[7.0]], dtype=torch.float64))
    assert view[0] == 0.0 and view[1] == 1.0
