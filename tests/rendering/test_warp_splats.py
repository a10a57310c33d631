"""The reference warp's pieces worked out by hand: bilinear forward splats
(weights, targets, what falls outside the frame), the nearest-surface test,
accumulation, and the background pushed across depth jumps."""
import math

import torch

from vrtorch.rendering.warp import _accumulate, _background, _nearest, _splats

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
