"""Compositing of convolved layer crops (vrtorch.rendering.execute) worked out by
hand: 'over' near depth jumps with known alphas, twins that add, layers that
add on continuous surfaces, far to near whatever order the crops come in."""
import torch

from vrtorch.rendering.convolve import ConvJob
from vrtorch.rendering.execute import _composite, _negative_lobe

H, W = 4, 5


def job(colour, alpha):
    """A convolved crop: premultiplied colour (1 channel) and coverage."""
    j = ConvJob(torch.zeros(2, 1, 1), torch.ones(1, 1, 1), kernel_id=0)
    j.out = torch.stack([torch.as_tensor(colour),
                         torch.as_tensor(alpha)])
    return j


def full(shape, value):
    return torch.full(shape, value, dtype=torch.float64)


def frame():
    return torch.zeros(1, 1, H, W, dtype=torch.float64)


ALPHA = torch.tensor([[0.0, 0.25, 0.5, 1.0, 1.2],  # 1.2: coverage past 1 hides at most all
                      [0.1, 0.2, 0.3, 0.4, -0.1],  # -0.1: FFT rounding, no coverage
                      [0.9, 0.8, 0.7, 0.6, 0.5],
                      [1.0, 1.0, 0.0, 0.0, 0.75]], dtype=torch.float64)


def test_near_slab_goes_over_the_far_one():
    a, b = 0.3, 0.8  # far and near colours
    far = job(full((H, W), a), full((H, W), 1.0))
    near = job(b * ALPHA, ALPHA)
    whole = (0, H, 0, W)
    # Given near first: compositing still goes far (slab 0) to near (slab 1).
    [(out, cover)] = _composite([near, far], [(0, 1, 1, whole), (0, 0, 0, whole)], [full((H, W), 1.0)],
                            frame(), 1, 1, 0)
    alpha = ALPHA.clamp(0, 1)
    torch.testing.assert_close(out[0], b * ALPHA + (1 - alpha) * a, rtol=0, atol=1e-15)
    torch.testing.assert_close(cover[0], full((H, W), 1.0), rtol=0, atol=1e-15)


def test_the_hide_zone_weighs_over_against_adding():
    a, b = 0.3, 0.8
    hide = full((H, W), 0.5)
    hide[0] = 0.0  # a continuous surface: layers add
    far = job(full((H, W), a), full((H, W), 1.0))
    near = job(b * ALPHA, ALPHA)
    whole = (0, H, 0, W)
    [(out, cover)] = _composite([far, near], [(0, 0, 0, whole), (0, 1, 1, whole)], [hide], frame(), 1, 1, 0)
    keep = 1 - ALPHA.clamp(0, 1) * hide
    torch.testing.assert_close(out[0], b * ALPHA + keep * a, rtol=0, atol=1e-15)
    torch.testing.assert_close(cover[0], ALPHA.clamp(0, 1) + keep, rtol=0, atol=1e-15)
    torch.testing.assert_close(out[0, 0], b * ALPHA[0] + a, rtol=0, atol=1e-15)


def test_twins_add_on_the_union_of_their_boxes_before_going_over():
    a = 0.5
    far = job(full((H, W), a), full((H, W), 1.0))
    lower = job(full((2, 3), 0.2), full((2, 3), 0.75))  # layer 1, rows 0-1, cols 0-2
    upper = job(full((3, 2), 0.4), full((3, 2), 0.5))  # layer 2, rows 1-3, cols 2-3
    [(out, cover)] = _composite([far, lower, upper],
                            [(0, 0, 0, (0, H, 0, W)), (0, 1, 1, (0, 2, 0, 3)), (0, 1, 2, (1, 4, 2, 4))],
                            [full((H, W), 1.0)], frame(), 1, 1, 0)
    alpha = torch.zeros(H, W, dtype=torch.float64)
    colour = torch.zeros(H, W, dtype=torch.float64)
    alpha[0:2, 0:3] += 0.75
    colour[0:2, 0:3] += 0.2
    alpha[1:4, 2:4] += 0.5
    colour[1:4, 2:4] += 0.4
    # Where the twins overlap (row 1, column 2) they sum to 1.25: as an occluder, at most all.
    hidden = alpha.clamp(max=1)
    torch.testing.assert_close(out[0], colour + (1 - hidden) * a, rtol=0, atol=1e-15)
    torch.testing.assert_close(cover[0], alpha + (1 - hidden), rtol=0, atol=1e-15)


def test_layers_add_in_an_image_without_depth_jumps_and_images_stay_apart():
    padded = torch.zeros(2, 1, H, W, dtype=torch.float64)
    one = job(full((2, 2), 0.25), full((2, 2), 0.5))
    two = job(full((3, 3), 0.5), full((3, 3), 0.75))
    three = job(full((H, W), 0.125), full((H, W), 2.0))
    three.out[1, 0, 0] = -0.25  # an FFT lobe: no coverage
    done = _composite([one, two, three],
                     [(1, 0, 0, (0, 2, 0, 2)), (1, 1, 1, (1, 4, 1, 4)), (0, 0, 0, (0, H, 0, W))],
                     [None, None], padded, 1, 1, 0)
    want_c = torch.zeros(H, W, dtype=torch.float64)
    want_a = torch.zeros(H, W, dtype=torch.float64)
    want_c[0:2, 0:2] += 0.25
    want_a[0:2, 0:2] += 0.5
    want_c[1:4, 1:4] += 0.5
    want_a[1:4, 1:4] += 0.75
    torch.testing.assert_close(done[1][0][0], want_c, rtol=0, atol=0)
    torch.testing.assert_close(done[1][1][0], want_a, rtol=0, atol=0)
    torch.testing.assert_close(done[0][0][0], full((H, W), 0.125), rtol=0, atol=0)
    want = full((H, W), 1.0)
    want[0, 0] = 0.0
    torch.testing.assert_close(done[0][1][0], want, rtol=0, atol=0)


def test_an_image_on_one_layer_is_its_colour_over_the_kernels_sums():
    one = ConvJob(torch.zeros(1, H, W), full((1, 3, 3), 0.1), kernel_id=0)  # sums to 0.9
    one.out = full((1, H, W), 0.45)  # colour only: the job of a whole image
    two = job(full((H, W), 0.5), full((H, W), 0.75))  # an image with its coverage convolved
    done = _composite([one, two], [(0, 0, 0, (0, H, 0, W)), (1, 0, 0, (0, H, 0, W))], [None, None],
                      torch.zeros(2, 1, H, W, dtype=torch.float64), 1, 1, 0)
    assert torch.equal(done[0][0], one.out) and done[0][0].data_ptr() == one.out.data_ptr()  # no copy
    torch.testing.assert_close(done[0][1], full((1, 1, 1), 0.9), rtol=0, atol=1e-15)
    torch.testing.assert_close(done[1][0], full((1, H, W), 0.5), rtol=0, atol=0)
    torch.testing.assert_close(done[1][1], full((1, H, W), 0.75), rtol=0, atol=0)
    # With a margin of 1 both come back in the image's window; the kernel's sums stay (1, 1, 1).
    framed = _composite([one, two], [(0, 0, 0, (0, H, 0, W)), (1, 0, 0, (0, H, 0, W))], [None, None],
                        torch.zeros(2, 1, H, W, dtype=torch.float64), 1, 1, 1)
    assert [tuple(t.shape) for pair in framed for t in pair] == \
        [(1, H - 2, W - 2), (1, 1, 1), (1, H - 2, W - 2), (1, H - 2, W - 2)]


def test_negative_lobe_is_the_most_negative_value_in_image_units():
    assert _negative_lobe([], 1, 1.0) == 0.0
    jobs = [job([[0.5, -0.25]], [[1.0, 0.0]]), job([[0.0, 1.0]], [[-0.125, 1.0]])]
    assert _negative_lobe(jobs, 1, 1.0) == -0.25
    assert _negative_lobe(jobs, 1, 0.25) == -0.125  # colour -0.0625 in image units; coverage -0.125
    assert _negative_lobe(jobs, 1, 4.0) == -1.0
    assert _negative_lobe([job([[0.5]], [[0.25]])], 1, 1.0) == 0.0
