"""execute() with kernels chosen by hand: a PSF of half the energy is
normalised away (and noted), timings are the stages' own (a fake clock),
and the plan's kernels, dtype and device are enforced."""
import importlib
from types import SimpleNamespace

import pytest
import torch

from vrtorch import ArgumentError, ShapeError, Wavefront, execute, plan_render, psf_stack
from vrtorch.rendering.convolve import fast_size, fft_shape
from vrtorch.rendering.inputs import pixel_arcmin_for

execute_module = importlib.import_module("vrtorch.rendering.execute")  # the package exports the function

EYE = Wavefront.from_zernike({(2, 0): 0.3}, pupil_mm=4.0)
FOV = 10.0


def scene(B=1, H=24, W=32, jump=True):
    g = torch.Generator().manual_seed(0)
    img = torch.rand(B, 3, H, W, generator=g, dtype=torch.float64)
    depth = torch.full((B, 1, H, W), 0.5, dtype=torch.float64)
    if jump:
        depth[..., :, W // 2:] = 3.0
    return img, depth


def scaled_deltas(plan, energy):
    out = {}
    for layer in plan.layers:
        k = torch.zeros(3, 3, 3, dtype=torch.float64)
        k[:, 1, 1] = energy
        out[layer.index] = k
    return out


@pytest.mark.parametrize("jump", [True, False])
def test_psfs_of_half_the_energy_are_normalised_and_noted_and_deltas_are_copies(jump):
    img, depth = scene(jump=jump)
    plan = plan_render(img, depth, EYE, fov_deg=FOV, quality="draft")
    result = execute(plan, img, depth, scaled_deltas(plan, 0.5))
    if not jump:  # layers add: half the light and half the coverage everywhere
        torch.testing.assert_close(result.image, img, rtol=1e-12, atol=0)
    assert result.report.min_coverage == pytest.approx(0.5, rel=1e-12)
    assert "coverage fell to 0.500 somewhere and was normalised" in result.report.notes
    assert {lr.path for lr in result.report.layers} == {"direct"}
    full = execute(plan, img, depth, scaled_deltas(plan, 1.0))
    assert full.report.min_coverage == pytest.approx(1.0, rel=1e-12) and full.report.notes == []
    torch.testing.assert_close(full.image, img, rtol=1e-12, atol=0)
    assert {lr.path for lr in full.report.layers} == {"copy"}


def test_each_stage_reports_its_own_time(monkeypatch):
    ticks = iter(range(10, 100))
    monkeypatch.setattr(execute_module, "time", SimpleNamespace(perf_counter=lambda: float(next(ticks))))
    img, depth = scene()
    plan = plan_render(img, depth, EYE, fov_deg=FOV, quality="draft")
    report = execute(plan, img, depth, scaled_deltas(plan, 1.0)).report
    # Clock reads: start 10, layering 11-12, convolution 13-14, compositing 15-16, total at 17.
    assert (report.layer_seconds, report.convolve_seconds, report.composite_seconds,
            report.total_seconds) == (1.0, 1.0, 1.0, 7.0)
    empty = plan_render(img[:0], depth[:0], EYE, fov_deg=FOV)
    assert execute(empty, img[:0], depth[:0], {}).report.total_seconds == 1.0  # clock reads 18, 19


def test_the_report_lists_each_layers_crops_near_first():
    img, depth = scene(B=2)
    depth[1] = 0.5  # image 1 is one plane: one layer of the two
    plan = plan_render(img, depth, EYE, fov_deg=FOV, quality="draft")
    report = execute(plan, img, depth, scaled_deltas(plan, 1.0)).report
    assert [lr.index for lr in report.layers] == [layer.index for layer in reversed(plan.layers)]
    for lr, layer in zip(report.layers, reversed(plan.layers)):
        assert (lr.proximity, lr.pixels, lr.psf_size) == (layer.proximity, layer.pixels, 3)
        assert sorted(set(lr.images)) == list(layer.images) and len(lr.boxes) == len(lr.images)
        assert lr.fft_shapes == [] and lr.seconds >= 0


def test_the_plans_kernels_shape_dtype_and_device_are_enforced():
    img, depth = scene()
    plan = plan_render(img, depth, EYE, fov_deg=FOV, quality="draft")
    kernels = scaled_deltas(plan, 1.0)
    with pytest.raises(ArgumentError, match=r"^psfs: expected kernels for layers"):
        execute(plan, img, depth, dict(list(kernels.items())[1:]))
    with pytest.raises(ShapeError, match="the plan's"):
        execute(plan, img[..., :-1], depth[..., :-1], kernels)
    with pytest.raises(ArgumentError, match=r"^image: expected the plan's dtype and device \(float64, cpu\)"):
        execute(plan, img.float(), depth, kernels)
    empty = plan_render(img[:0], depth[:0], EYE, fov_deg=FOV)
    out = execute(empty, img[:0], depth[:0], {})
    assert out.image.shape == (0, 3, 24, 32) and out.report.plan is empty


def test_each_layer_reports_its_crops_fft_sizes_and_summed_time(monkeypatch):
    ticks = iter(range(10_000))
    convolve_module = importlib.import_module("vrtorch.rendering.convolve")
    monkeypatch.setattr(convolve_module, "time", SimpleNamespace(perf_counter=lambda: float(next(ticks))))
    img, depth = scene(B=2)
    plan = plan_render(img, depth, EYE, fov_deg=FOV, quality="draft")
    kernels = scaled_deltas(plan, 1.0)  # copies: one clock tick each
    report = execute(plan, img, depth, kernels).report
    for lr in report.layers:
        assert lr.seconds == len(lr.boxes) > 0 and lr.path == "copy" and lr.fft_shapes == []
    box = {k: torch.full((3, 9, 9), 1 / 81, dtype=torch.float64) for k in kernels}  # FFT: radius 4
    report = execute(plan, img, depth, box).report
    for lr in report.layers:
        assert lr.path == "fft" and lr.psf_size == 9
        assert lr.fft_shapes == [(fast_size(y1 - y0 + 4), fast_size(x1 - x0 + 4)) for y0, y1, x0, x1 in lr.boxes]


def test_coverage_is_noted_below_98_percent_only_and_kernels_take_the_images_dtype():
    img, _ = scene()
    depth = torch.full((1, 1, 24, 32), 2.0, dtype=torch.float64)  # 0.5 D: exactly on layer 1
    stack = psf_stack(EYE, [0.0, 0.5, 1.0], pixel_arcmin_for(FOV, 32), rays=4096)
    plan = plan_render(img, depth, stack, fov_deg=FOV)
    assert [layer.index for layer in plan.layers] == [1]
    for energy, noted in ((0.98, False), (0.97, True)):
        report = execute(plan, img, depth, scaled_deltas(plan, energy)).report
        assert report.min_coverage == energy and bool(report.notes) == noted
    single = {k: v.float() for k, v in scaled_deltas(plan, 0.5).items()}
    torch.testing.assert_close(execute(plan, img, depth, single).image, img, rtol=1e-12, atol=0)


def test_coarse_grid_fft_sizes_are_reported_for_crops_off_the_corner():
    img, _ = scene(H=100)
    prox = torch.linspace(0.3, 2.0, 100, dtype=torch.float64)[:, None].expand(100, 32)
    depth = (1 / prox).expand(1, 1, 100, 32).contiguous()  # a ramp down the rows: layers one below another
    plan = plan_render(img, depth, EYE, fov_deg=FOV, quality="draft", layer_spacing=0.25)
    assert plan.occlusion == (False,)  # coarse grid from radius 32 (draft)
    wide = {k: torch.full((3, 65, 65), 1 / 65 ** 2, dtype=torch.float64) for k in scaled_deltas(plan, 1.0)}
    report = execute(plan, img, depth, wide).report
    assert any(box[0] > 0 for lr in report.layers for box in lr.boxes)
    for lr in report.layers:
        assert lr.path == "fft/2"
        assert lr.fft_shapes == [fft_shape(y1 - y0, x1 - x0, 32, 2) for y0, y1, x0, x1 in lr.boxes]


def box_kernels(plan, radius):
    """A (2 radius + 1)^2 box PSF (energy 1) for every layer, or radius[k] per layer."""
    out = {}
    for layer in plan.layers:
        r = radius[layer.index] if isinstance(radius, dict) else radius
        out[layer.index] = torch.full((3, 2 * r + 1, 2 * r + 1), 1 / (2 * r + 1) ** 2, dtype=torch.float64)
    return out


@pytest.mark.parametrize("radius", [1, 2, 3])
def test_a_blurred_opaque_plane_in_front_of_another_leaves_no_pixel_uncovered(radius):
    # Near over far, both blurred by the same box: where the near plane's blurred
    # edge lets the far one show through, the far one has been filled behind it
    # (its band: both radii), so the coverage is 1 at every pixel, to rounding.
    img, depth = scene()
    plan = plan_render(img, depth, EYE, fov_deg=FOV, quality="draft")
    assert plan.occlusion == (True,) and len(plan.layers) == 3  # soft twins on each side
    report = execute(plan, img, depth, box_kernels(plan, radius)).report
    assert report.min_coverage == pytest.approx(1.0, rel=1e-12) and report.notes == []


def test_a_blurred_layer_is_filled_its_own_radius_behind_every_sharp_nearer_slab(monkeypatch):
    # Far plane (layer 0, right) blurred by a 9 x 9 box behind two sharp slabs: a
    # mid plane (layer 2, left) and a near square (layer 4) straddling the two. The
    # far layer's coverage, as convolved, is its own pixels grown by exactly its
    # radius (4) behind both (nothing nearer is blurred), and the composite covers
    # every pixel once.
    H, W = 32, 48
    img, _ = scene(H=H, W=W)
    probe = plan_render(img, torch.ones(1, 1, H, W, dtype=torch.float64), EYE, fov_deg=FOV,
                        quality="draft", layer_spacing=0.5, assignment="hard")
    depth = torch.full((1, 1, H, W), 1 / probe.anchor, dtype=torch.float64)
    depth[..., :24] = 1 / (probe.anchor + 2 * 0.5)
    depth[..., 10:20, 18:30] = 1 / (probe.anchor + 4 * 0.5)
    plan = plan_render(img, depth, EYE, fov_deg=FOV, quality="draft", layer_spacing=0.5, assignment="hard")
    assert [layer.index for layer in plan.layers] == [0, 2, 4] and plan.occlusion == (True,)
    jobs = []
    real = execute_module.convolve_jobs
    monkeypatch.setattr(execute_module, "convolve_jobs", lambda js, **kw: jobs.extend(js) or real(js, **kw))
    result = execute(plan, img, depth, box_kernels(plan, {0: 4, 2: 0, 4: 0}))
    assert result.report.min_coverage == pytest.approx(1.0, rel=1e-12)
    far = [lr for lr in result.report.layers if lr.index == 0][0]
    (job,) = [j for j in jobs if j.kernel.shape[-1] == 9]
    (y0, y1, x0, x1), m = far.boxes[0], 4
    cover = torch.zeros(H + 2 * m, W + 2 * m, dtype=torch.float64)
    cover[y0:y1, x0:x1] = job.data[3]
    own = torch.zeros(1, 1, H, W, dtype=torch.float64)
    own[..., 24:] = 1.0
    own[..., 10:20, 24:30] = 0.0
    own = torch.nn.functional.pad(own, (m,) * 4, mode="reflect")  # as the depth map is padded
    grown = torch.nn.functional.max_pool2d(own, 2 * m + 1, stride=1, padding=m)[0, 0]
    torch.testing.assert_close(cover, grown, rtol=0, atol=0)


def test_a_slab_halfway_between_two_layers_splits_its_fill_evenly_between_them(monkeypatch):
    # A wall (layer 0, top) and a table halfway between layers 2 and 3 (bottom), both
    # behind a near strip (layer 4) down the middle. The table is filled behind the
    # strip with its share of what shows there (less than all near the wall), and
    # every part of it, its fill too, lies halfway: its twins' coverages are equal.
    H, W = 48, 48
    img, _ = scene(H=H, W=W)
    probe = plan_render(img, torch.ones(1, 1, H, W, dtype=torch.float64), EYE, fov_deg=FOV,
                        quality="draft", layer_spacing=0.5)
    depth = torch.full((1, 1, H, W), 1 / probe.anchor, dtype=torch.float64)
    depth[..., 24:, :] = 1 / (probe.anchor + 2.5 * 0.5)
    depth[..., 18:30] = 1 / (probe.anchor + 4 * 0.5)
    plan = plan_render(img, depth, EYE, fov_deg=FOV, quality="draft", layer_spacing=0.5)
    assert [layer.index for layer in plan.layers] == [0, 2, 3, 4] and plan.occlusion == (True,)
    jobs = []
    real = execute_module.convolve_jobs
    monkeypatch.setattr(execute_module, "convolve_jobs", lambda js, **kw: jobs.extend(js) or real(js, **kw))
    execute(plan, img, depth, box_kernels(plan, 3))
    (lower,), (upper,) = ([j for j in jobs if j.kernel_id == k] for k in (2, 3))
    assert lower.data.shape == upper.data.shape
    cover = lower.data[3] + upper.data[3]
    partial = (cover > 0.05) & (cover < 0.95)
    assert bool(partial.any())  # the table's share behind the strip, near the wall
    torch.testing.assert_close(upper.data[3], lower.data[3], rtol=1e-6, atol=1e-12)


def test_the_farthest_slab_fills_all_it_hides_behind_a_wide_strip(monkeypatch):
    # A wall (layer 0, top), a table (layer 2, bottom) and a sharp strip (layer 4) 64 px
    # wide in front of both, wider than the occlusion zone (which fades in its middle).
    # Nothing lies beyond the wall: its coverage, as convolved, is its own pixels grown
    # by its band (its radius 4 plus the table's 4) behind the table and the strip alike.
    H, W, m = 48, 96, 4
    img, _ = scene(H=H, W=W)
    probe = plan_render(img, torch.ones(1, 1, H, W, dtype=torch.float64), EYE, fov_deg=FOV,
                        quality="draft", layer_spacing=0.5, assignment="hard")
    depth = torch.full((1, 1, H, W), 1 / probe.anchor, dtype=torch.float64)
    depth[..., 24:, :] = 1 / (probe.anchor + 2 * 0.5)
    depth[..., 16:80] = 1 / (probe.anchor + 4 * 0.5)
    plan = plan_render(img, depth, EYE, fov_deg=FOV, quality="draft", layer_spacing=0.5, assignment="hard")
    assert [layer.index for layer in plan.layers] == [0, 2, 4] and plan.occlusion == (True,)
    jobs = []
    real = execute_module.convolve_jobs
    monkeypatch.setattr(execute_module, "convolve_jobs", lambda js, **kw: jobs.extend(js) or real(js, **kw))
    report = execute(plan, img, depth, box_kernels(plan, {0: m, 2: m, 4: 0})).report
    (job,) = [j for j in jobs if j.kernel_id == 0]
    (y0, y1, x0, x1), = [lr for lr in report.layers if lr.index == 0][0].boxes
    cover = torch.zeros(H + 2 * m, W + 2 * m, dtype=torch.float64)
    cover[y0:y1, x0:x1] = job.data[3]
    own = torch.zeros(1, 1, H, W, dtype=torch.float64)
    own[..., :24, :16] = own[..., :24, 80:] = 1.0
    own = torch.nn.functional.pad(own, (m,) * 4, mode="reflect")
    grown = torch.nn.functional.max_pool2d(own, 4 * m + 1, stride=1, padding=2 * m)[0, 0]
    torch.testing.assert_close(cover, grown, rtol=0, atol=0)


@pytest.mark.parametrize("soft", [True, False])
@pytest.mark.parametrize("margin,mode", [(0, None), (3, "reflect"), (7, "reflect"), (9, "replicate")])
def test_layer_boxes_in_the_padded_frame_are_the_census_of_the_whole_padded_frame(soft, margin, mode):
    # A wavy continuous surface over 6 layers (so its layers reach the borders unevenly),
    # padded as execute pads it: the plan's boxes plus the margin strips' census give
    # what one census of the whole padded frame gives.
    from vrtorch.rendering.layers import layer_census

    y, x = torch.meshgrid(torch.arange(8.0), torch.arange(11.0), indexing="ij")
    t = (2.5 + 2.0 * torch.sin(0.7 * x) * torch.cos(0.5 * y) + 0.2 * x)[None, None].double()
    ks, _, boxes = layer_census(t, soft)
    layers = tuple(SimpleNamespace(index=k, images=(0,), boxes=(tuple(boxes[0, i].tolist()),))
                   for i, k in enumerate(ks))
    t_pad = torch.nn.functional.pad(t, (margin,) * 4, mode=mode) if margin else t
    got = execute_module._padded_boxes(SimpleNamespace(layers=layers), 0, t_pad, margin, soft)
    ks_pad, _, want = layer_census(t_pad, soft, pixels=False)
    assert sorted(got) == ks_pad == ks
    assert all(got[k] == tuple(want[0, i].tolist()) for i, k in enumerate(ks_pad))


@pytest.mark.parametrize("side", ["left", "right", "top", "bottom"])
def test_a_layer_touching_one_edge_only_is_found_in_that_margin(side):
    # A plateau on layer 3 at the middle of one edge of a flat image (layer 0): its
    # mirror in that margin grows its box by the margin's depth there, and only there.
    from vrtorch.rendering.layers import layer_census

    t = torch.zeros(1, 1, 12, 14, dtype=torch.float64)
    rows, cols = {"left": (slice(4, 7), slice(0, 2)), "right": (slice(4, 7), slice(12, 14)),
                  "top": (slice(0, 2), slice(5, 8)), "bottom": (slice(10, 12), slice(5, 8))}[side]
    t[..., rows, cols] = 3.0
    ks, _, boxes = layer_census(t, False)
    layers = tuple(SimpleNamespace(index=k, images=(0,), boxes=(tuple(boxes[0, i].tolist()),))
                   for i, k in enumerate(ks))
    t_pad = torch.nn.functional.pad(t, (3,) * 4, mode="reflect")
    got = execute_module._padded_boxes(SimpleNamespace(layers=layers), 0, t_pad, 3, False)
    want = {"left": (7, 10, 2, 5), "right": (7, 10, 15, 18), "top": (2, 5, 8, 11), "bottom": (13, 16, 8, 11)}
    assert got[3] == want[side] and got[0] == (0, 18, 0, 20)


def test_a_uniform_image_stays_uniform_over_a_smooth_bump_whose_top_layer_is_inside():
    # A continuous surface (no depth jumps) whose nearest layer lies wholly inside the
    # image: every layer's coverage divides out, so uniform light stays uniform.
    y, x = torch.meshgrid(torch.arange(40.0), torch.arange(48.0), indexing="ij")
    bump = torch.exp(-((y - 20) ** 2 + (x - 24) ** 2) / 60.0)
    depth = (1 / (0.5 + 1.5 * bump))[None, None].double()
    img = torch.full((1, 3, 40, 48), 0.25, dtype=torch.float64)
    from vrtorch import render

    out = render(img, depth, EYE, fov_deg=FOV, quality="draft", channels="mono")
    assert not any(out.report.plan.occlusion) and len(out.report.layers) >= 3
    torch.testing.assert_close(out.image, img, rtol=0, atol=1e-12)


def test_a_continuous_surface_renders_as_with_boxes_from_a_census_of_the_padded_frame(monkeypatch):
    # Soft layers crossing every border of a slope: execute's boxes (the plan's census
    # and the margins') give the render that boxes from one census of the whole padded
    # frame give, bit for bit.
    from vrtorch import render
    from vrtorch.rendering.layers import layer_census

    y, x = torch.meshgrid(torch.arange(30.0), torch.arange(36.0), indexing="ij")
    depth = (1 / (0.4 + 0.05 * x + 0.03 * y + 0.2 * torch.sin(0.4 * y)))[None, None].double()
    img = torch.rand(1, 3, 30, 36, generator=torch.Generator().manual_seed(6), dtype=torch.float64)
    kw = dict(fov_deg=FOV, quality="draft", channels="mono")
    fast = render(img, depth, EYE, **kw)
    assert not any(fast.report.plan.occlusion) and len(fast.report.layers) >= 3

    def whole_frame(plan, b, t_pad, margin, soft):
        ks, _, boxes = layer_census(t_pad, soft, pixels=False)
        return {k: tuple(boxes[0, i].tolist()) for i, k in enumerate(ks)}

    monkeypatch.setattr(execute_module, "_padded_boxes", whole_frame)
    assert torch.equal(render(img, depth, EYE, **kw).image, fast.image)
