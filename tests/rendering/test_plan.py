"""RenderPlan: every decision the renderer makes, visible before it runs."""
import math
import time
from types import SimpleNamespace

import pytest
import torch

from vrtorch import (ArgumentError, PSFCache, PSFStack, ThinLens, Wavefront, execute, plan_render,
                     psf_stack, render)
from vrtorch.rendering import plan_psfs
from vrtorch.rendering.cost import CostModel, Estimate, peak_bytes, plan_counts
from vrtorch.rendering.inputs import pixel_arcmin_for
from vrtorch.rendering.pipeline import render_plan
from vrtorch.psf.build import PSFTooWideError
from vrtorch.rendering.plan import (LayerPlan, RenderPlan, _stack_grid, check_stack, has_depth_jumps,
                                    psf_settings, stack_kernels)

FOV = 10.0
EYE = Wavefront.from_zernike({(2, 0): 0.3, (3, 1): 0.1}, pupil_mm=4.0)


def scene(depth_fn, B=1, H=48, W=64, seed=0, dtype=torch.float32):
    g = torch.Generator().manual_seed(seed)
    img = torch.rand(B, 3, H, W, generator=g, dtype=dtype)
    x = torch.linspace(0, 1, W, dtype=dtype).expand(B, 1, H, W)
    return img, depth_fn(x).contiguous()


def step_depth(x):
    return torch.where(x < 0.5, torch.full_like(x, 0.4), torch.full_like(x, 3.0))


def ramp_depth(x):
    return 1 / (0.5 + 1.5 * x)


def test_render_is_plan_psfs_execute():
    img, depth = scene(step_depth, B=2)
    result = render(img, depth, EYE, fov_deg=FOV, quality="draft")
    plan = plan_render(img, depth, EYE, fov_deg=FOV, quality="draft")
    psfs, _ = plan_psfs(plan, EYE)
    again = execute(plan, img, depth, psfs)
    assert torch.equal(result.image, again.image)
    assert result.report.plan == again.report.plan and again.report.plan.psf_exact


def test_plan_reads_depth_not_colour_and_prints():
    img, depth = scene(step_depth)
    plan = plan_render(img, depth, EYE, fov_deg=FOV)
    assert plan == plan_render(torch.zeros_like(img), depth, EYE, fov_deg=FOV)
    text = str(plan)
    for layer in plan.layers:
        assert f"{layer.proximity:12.4f}" in text
    assert "estimate:" in text and "PSF sizes are upper bounds" in text
    est = plan.estimate()
    assert est.seconds > est.psf_seconds > 0 and est.peak_bytes > img.numel() * 4


def test_planned_sizes_and_boxes_bound_the_executed_ones():
    img, depth = scene(step_depth, B=2)
    plan = plan_render(img, depth, EYE, fov_deg=FOV)
    done = render(img, depth, EYE, fov_deg=FOV).report
    exact = {layer.index: layer for layer in done.plan.layers}
    for layer in plan.layers:
        assert exact[layer.index].radius <= layer.radius  # windows bound the cropped kernels
    # Every executed crop lies inside the crop the exact plan allows.
    allowed = {(j.image, j.layer): j.box for j in done.plan.jobs()}
    executed = [((b, lr.index), box) for lr in done.layers for b, box in zip(lr.images, lr.boxes)]
    assert {key for key, _ in executed} == allowed.keys()
    for key, (e0, e1, e2, e3) in executed:  # a slab's twins are two jobs on one layer each
        y0, y1, x0, x1 = allowed[key]
        assert y0 <= e0 < e1 <= y1 and x0 <= e2 < e3 <= x1, key


def test_skipped_work_is_recorded():
    # Two depths far apart with thin layers: the layers between them are empty.
    img, depth = scene(step_depth)
    plan = plan_render(img, depth, EYE, fov_deg=FOV, layer_spacing=0.1)
    assert plan.empty and not set(plan.empty) & {layer.index for layer in plan.layers}
    assert "empty layers never built" in str(plan)
    # A continuous surface has no depth jump: no occlusion work at all.
    img_r, ramp = scene(ramp_depth)
    assert plan_render(img_r, ramp, EYE, fov_deg=FOV).occlusion == (False,)
    assert plan.occlusion == (True,)
    # Mono PSFs are shared by the three colour channels.
    assert plan_render(img, depth, EYE, fov_deg=FOV, channels="mono").psf_channels == 1
    assert plan.psf_channels == 3


def test_paths_copy_direct_fft_and_coarse_grid():
    perfect = Wavefront.from_zernike({}, pupil_mm=4.0)
    img, depth = scene(lambda x: torch.where(x < 0.5, torch.full_like(x, float("inf")),
                                             torch.full_like(x, 0.1)))
    report = render(img, depth, perfect, fov_deg=FOV, channels="mono").report
    paths = {round(lr.proximity, 6): lr.path for lr in report.layers}
    assert paths[0.0] == "copy"  # in focus at infinity: a delta PSF
    assert any(p.startswith("fft") for p in paths.values())
    # A tiny blur goes direct; a huge one on a coarser grid (draft: radius >= 32 px).
    small = render(img, torch.full_like(depth, 10.0), perfect, fov_deg=FOV, channels="mono").report
    assert small.layers[0].path == "direct" and small.layers[0].psf_size <= 7
    wide = render(img, torch.full_like(depth, 0.1), perfect, fov_deg=2.0, channels="mono",
                  quality="draft").report
    assert wide.layers[0].path.startswith("fft/"), wide


def test_prepared_stack_plans_exactly_and_refuses_ignored_arguments():
    img, depth = scene(step_depth)
    pitch = pixel_arcmin_for(FOV, img.shape[-1])
    stack = psf_stack(EYE, torch.arange(0, 3.01, 0.25).tolist(), pitch, rays=20_000)
    plan = plan_render(img, depth, stack, fov_deg=FOV)
    assert plan.psf_exact and plan.psf_request is None
    assert render(img, depth, stack, fov_deg=FOV).report.plan == plan
    for bad in (dict(pupil_mm=3.0), dict(method="wave"), dict(channels="rgb"),
                dict(layer_spacing=0.1), dict(generator=torch.Generator())):
        with pytest.raises(ArgumentError, match="not used with a prepared PSFStack"):
            plan_render(img, depth, stack, fov_deg=FOV, **bad)


def test_empty_batch_plan():
    plan = plan_render(torch.zeros(0, 3, 8, 8), torch.ones(0, 1, 8, 8), EYE, fov_deg=FOV)
    assert plan.layers == () and plan.estimate().seconds >= 0


def test_camera_plan_is_achromatic_and_mono():
    img, depth = scene(step_depth)
    plan = plan_render(img, depth, ThinLens(50.0, 2.0, 2.0), fov_deg=FOV)
    assert plan.psf_request.chromatic_aberration is False and plan.psf_channels == 1


def test_cache_is_used_across_renders():
    img, depth = scene(step_depth)
    cache = PSFCache()
    render(img, depth, EYE, fov_deg=FOV, quality="draft", psf_cache=cache)
    again = render(img, depth, EYE, fov_deg=FOV, quality="draft", psf_cache=cache).report
    assert again.psf_cached and "cached" in str(again)


def hand_plan(**kw):
    """A plan written out by hand: two calm images, layers 0 (copy), 2 (direct), 3 (FFT)."""
    layers = (LayerPlan(0, 0.0, 100.4, (0,), ((0, 10, 0, 20),), 0, "copy"),
              LayerPlan(2, 0.5, 1500.0, (0, 1), ((5, 20, 10, 30), (0, 40, 0, 50)), 2, "direct"),
              LayerPlan(3, 0.75, 499.6, (0, 1), ((0, 5, 0, 5), (10, 20, 10, 20)), 5, "fft"))
    request = SimpleNamespace(proximities=[0.0, 0.5, 0.75], method="rays", channels="rgb", rays=62_500,
                              rays_at_px=None, sampling="stratified", crop_energy=0.995,
                              key=lambda: "0123456789abcdef")
    fields = dict(shape=(2, 3, 40, 50), dtype="float32", device="cpu", pixel_arcmin=9.375, spacing=0.25,
                  anchor=0.0, accommodation=0.5, quality="draft", assignment="soft", crop_energy=0.995,
                  lowres_radius=16, memory_bytes=1 << 30, pupil_mm=4.0, psf_channels=1, jump_layers=0.8,
                  occlusion=(False, False), layers=layers, empty=(1,), psf_request=request)
    return RenderPlan(**{**fields, **kw})


def test_plan_prints_its_layers_convolutions_and_skipped_work():
    plan = hand_plan()
    # FFT crops: the layer's box grown by margin (5) and radius (5): 15 x 15 and 20 x 20 px,
    # so FFTs of fast_size(15 + 5) = 20 and fast_size(20 + 5) = 28.
    assert str(plan).splitlines() == [
        "plan: 2 x 50x40 px (3 channels, float32) at 9.375 arcmin/px, quality draft, soft layers every "
        "0.25 D, accommodation 0.5 D (PSF sizes are upper bounds until the PSFs exist)",
        " proximity D  distance m     pixels   PSF    path  why",
        "      0.7500        1.33        500    11     fft  batched FFT",
        "      0.5000           2       1500     5  direct  5 px kernel: direct convolution",
        "      0.0000         inf        100     1    copy  in focus: delta PSF, copied",
        "3 layers, 5 convolutions; FFT sizes 20x20, 28x28; margin 5 px (reflect borders); mono PSFs "
        "shared by all channels",
        "skipped: 1 empty layers never built; no occlusion work in 2 of 2 images (no depth jumps: "
        "layers add)",
        "PSFs: 3 slices, rays, rgb, 62500 rays, crop 0.995, key 0123456789ab",
        f"estimate: {plan.estimate()}",
    ]


def test_exact_plan_with_rgb_psfs_and_jumps_everywhere_prints_no_skipped_work():
    base = hand_plan()
    far = LayerPlan(0, 1e-9, 100.4, (0,), ((0, 10, 0, 20),), 0, "copy")
    lines = str(hand_plan(psf_exact=True, psf_channels=3, psf_request=None, empty=(), occlusion=(True, True),
                          layers=(far,) + base.layers[1:])).splitlines()
    assert lines[0].endswith("accommodation 0.5 D")
    assert lines[4] == "      0.0000         inf        100     1    copy  in focus: delta PSF, copied"
    assert lines[5].endswith("margin 5 px (reflect borders); one PSF per channel")
    assert "FFT sizes none;" in str(hand_plan(layers=base.layers[:2]))
    assert len(lines) == 7 and lines[6].startswith("estimate: ")


def test_plan_prints_the_window_its_slices_rays_are_scaled_from():
    per_slice = SimpleNamespace(**{**vars(hand_plan().psf_request), "rays_at_px": 127})
    assert "PSFs: 3 slices, rays, rgb, 62500 rays at 127 px, crop 0.995, key 0123456789ab" in \
        str(hand_plan(psf_request=per_slice)).splitlines()


def test_layer_sizes_and_reasons():
    wide = LayerPlan(4, 1.0, 1.0, (0,), ((0, 1, 0, 1),), 70, "fft/4")
    assert wide.psf_size == 141 and wide.why == "radius 70 px: FFT on a 4x coarser grid"
    # A margin as wide as the image cannot be reflected: replicated instead.
    assert hand_plan().border == "reflect" and hand_plan(shape=(2, 3, 5, 50)).border == "replicate"


def test_each_slice_is_counted_with_the_rays_its_psf_window_needs():
    # At rays_at_px = 11 the slices' windows (their PSF sizes 1, 5, 11 px) part: 1 px and
    # 5 px need 62,500 / 121 and 62,500 x 25 / 121 = 12,913 rays (the halvings 7,744 and
    # 15,625 keep that density), 11 px all 62,500.
    per_slice = SimpleNamespace(**{**vars(hand_plan().psf_request), "rays_at_px": 11})
    assert plan_counts(hand_plan(psf_request=per_slice))["rays"] == 7_744 + 15_625 + 62_500


def test_cost_counts_and_peak_memory_of_a_plan_worked_out_by_hand():
    plan = hand_plan()
    # Crops (padded coordinates): image 0 copy 10 x 20, direct 19 x 24, FFT 15 x 15 (20 x 20);
    # image 1 direct 44 x 54 (clipped to the 50 x 60 padded frame), FFT 20 x 20 (28 x 28).
    # 3 colour channels + 1 coverage channel.
    fft = 4 * 400 * math.log2(400) + 4 * 784 * math.log2(784)
    counts = plan_counts(plan)
    assert counts == pytest.approx(dict(fft=fft, direct=4 * (456 + 2376) * 25, copy=4 * 200,
                                        layering=3657, compositing=4 * 3657, rays=3 * 62_500, wave=0.0,
                                        frames=2 * 50 * 60), rel=1e-12)
    # With rays_at_px, each slice's own rays: windows 1, 5 and 11 px all get the last
    # halving of 62,500 (250^2 -> 177^2 -> 125^2 -> 88^2 = 7,744) above 4,096.
    per_slice = SimpleNamespace(**{**vars(hand_plan().psf_request), "rays_at_px": 127})
    assert plan_counts(hand_plan(psf_request=per_slice))["rays"] == 3 * 7_744
    wave = plan_counts(hand_plan(psf_request=SimpleNamespace(proximities=[0, 1, 2], method="wave",
                                                             channels="rgb")))
    assert wave["wave"] == 16 * (1 + 5 ** 3 + 11 ** 3) and wave["rays"] == 0
    mono = plan_counts(hand_plan(psf_request=SimpleNamespace(proximities=[0, 1, 2], method="wave",
                                                             channels="mono")))
    assert mono["wave"] == 1 + 5 ** 3 + 11 ** 3
    # Frames (image, output, coverage, coordinates) + crops (data and result) + FFT spectra
    # (4 channels x n1 x (n2 // 2 + 1) complex, 3 of them) + kernels.
    frames, crops, spectra, kernels = 6000 * 8, 2 * 4 * 3657, 4 * 20 * 11 * 6 + 4 * 28 * 15 * 6, 147
    assert peak_bytes(plan) == 4 * (frames + crops + spectra + kernels)
    assert peak_bytes(hand_plan(dtype="float64")) == 8 * (frames + crops + spectra + kernels)
    assert peak_bytes(hand_plan(memory_bytes=4000)) == 4 * (frames + crops + 1000 + kernels)
    assert peak_bytes(hand_plan(memory_bytes=4003)) == 4 * (frames + crops + 1000 + kernels)  # whole floats
    both = (LayerPlan(0, 0.0, 1.0, (0, 1), ((0, 10, 0, 20), (0, 10, 0, 20)), 0, "copy"),)
    assert plan_counts(hand_plan(layers=both))["copy"] == 2 * 4 * 200  # every copy counts
    model = CostModel(fft=1, direct=2, copy=3, layering=4, compositing=5, frames=6, rays=7, wave=8, fixed=9)
    est = model.estimate(plan)
    psf = 7 * 3 * 62_500
    assert est.psf_seconds == psf and est.peak_bytes == peak_bytes(plan)
    assert est.seconds == pytest.approx(psf + fft + 2 * 4 * 2832 * 25 + 3 * 800 + 4 * 3657 + 5 * 4 * 3657
                                        + 6 * 6000 + 9, rel=1e-12)
    assert plan.estimate(model) == est
    wave = model.estimate(hand_plan(psf_request=SimpleNamespace(proximities=[0, 1, 2], method="wave",
                                                                channels="mono")))
    assert wave.psf_seconds == 8 * (1 + 5 ** 3 + 11 ** 3)


def test_estimate_prints_seconds_with_and_without_psfs_and_mebibytes():
    assert str(Estimate(1.5, 0.25, 3 * 2 ** 20)) == \
        "1.5 s (0.25 s of it PSFs, 1.25 s with PSFs cached), peak memory 3 MiB"


def test_crops_near_depth_jumps_grow_by_the_fill_band_and_the_psf():
    """Occlusion jobs: the layer's box joined with the slab below's, grown by its radius,
    the widest twin's (layers k - 1, k, k + 1) and the widest nearer layer's, clipped to
    the padded frame (margin 5)."""
    plan = hand_plan(shape=(2, 1, 40, 50), occlusion=(True, True))
    assert [(j.image, j.layer, j.box, j.path, j.fft_shape) for j in plan.jobs()] == [
        (0, 0, (0, 20, 0, 30), "copy", None),  # grown by 0 + 0 + 5
        (0, 2, (0, 37, 3, 47), "direct", None),  # 2 + 5 + 5
        (0, 3, (0, 40, 0, 50), "fft", (48, 56)),  # layers 2 and 3's boxes, grown by 5 + 5 + 5
        (1, 2, (0, 50, 0, 60), "direct", None),  # clipped to the 50 x 60 padded frame
        (1, 3, (0, 50, 0, 60), "fft", (56, 72)),
    ]
    # A wide lower twin, narrower nearer layers, and a coarse grid (radius 4 >= 2 x 2).
    layers = (LayerPlan(1, 1.0, 1.0, (0,), ((0, 10, 0, 10),), 4, "fft/2"),
              LayerPlan(2, 1.5, 1.0, (0,), ((10, 20, 10, 20),), 1, "direct"),
              LayerPlan(3, 2.0, 1.0, (0,), ((20, 30, 20, 30),), 2, "direct"))
    plan = hand_plan(shape=(1, 1, 40, 50), occlusion=(True,), layers=layers, lowres_radius=2, empty=())
    assert [(j.layer, j.box, j.fft_shape) for j in plan.jobs()] == [
        (1, (0, 26, 0, 26), (16, 16)),  # 4 + 4 + 4; FFT of ceil(26 / 2) + ceil(4 / 2) + 1
        (2, (0, 31, 0, 31), None),  # boxes of 1 and 2, grown by 1 + 4 (its lower twin) + 2
        (3, (8, 40, 8, 40), None),  # boxes of 2 and 3, grown by 2 + 2 + 2
    ]


def delta_stack(proximities, pixel_arcmin, sums=None, dtype=torch.float64):
    psf = torch.zeros(len(proximities), 1, 3, 3, dtype=dtype)
    psf[:, :, 1, 1] = 1.0
    if sums is not None:
        psf[:, 0, 1, 1] = torch.as_tensor(sums, dtype=dtype)
    return PSFStack(psf, torch.tensor(proximities, dtype=dtype), pixel_arcmin)


def test_a_prepared_stack_must_be_an_equally_spaced_grid_at_the_image_pitch():
    assert _stack_grid(delta_stack([0.5, 0.75, 1.0], 101.0), 100.0) == (0.5, 0.25)  # 1% off: accepted
    with pytest.raises(ArgumentError, match="sampled at 101 arcmin/px"):
        _stack_grid(delta_stack([0.5, 0.75, 1.0], 101.0), 99.99)
    assert _stack_grid(delta_stack([0.5, 0.75, 1.0], 2.5), 2.5 * 1.0099)[1] == pytest.approx(0.25)
    assert _stack_grid(delta_stack([2.0], 2.5), 2.5) == (2.0, 1.0)  # one slice: any spacing
    assert _stack_grid(delta_stack([0.0, 0.25, 0.5 + 1e-8], 2.5), 2.5)[1] == pytest.approx(0.25 + 5e-9)
    for bad in ([0.5, 0.5, 0.5], [1.0, 0.75, 0.5], [0.0, 0.25, 1.0], [0.0, 0.25, 0.5 + 1e-6]):
        with pytest.raises(ArgumentError, match="equally spaced ascending"):
            _stack_grid(delta_stack(bad, 2.5), 2.5)


def test_a_prepared_stack_must_hold_finite_psfs_with_positive_sums():
    check_stack(delta_stack([0.0, 0.5], 2.5, sums=[0.5, 1e-3]))  # any positive energy
    with pytest.raises(ArgumentError, match=r"^optics \(PSF stack\): expected PSFs with positive sums, got "
                                            r"0 at slice 1, channel 0"):
        check_stack(delta_stack([0.0, 0.5, 1.0], 2.5, sums=[1.0, 0.0, 1.0]))
    with pytest.raises(ArgumentError, match=r"got -1 at slice 0"):
        check_stack(delta_stack([0.0, 0.5], 2.5, sums=[-1.0, 1.0]))
    with pytest.raises(ArgumentError, match=r"^optics \(PSF stack\)"):
        check_stack(delta_stack([0.0, 0.5], 2.5, sums=[math.nan, 1.0]))


def test_stack_kernels_are_in_the_images_dtype():
    img, depth = scene(step_depth)
    stack = delta_stack([0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5],
                        pixel_arcmin_for(FOV, img.shape[-1]))
    plan = plan_render(img, depth, stack, fov_deg=FOV)
    kernels = stack_kernels(plan, stack)
    assert set(kernels) == {layer.index for layer in plan.layers}
    assert all(k.dtype == torch.float32 and k.shape == (1, 1, 1) for k in kernels.values())


def test_report_counts_cached_and_built_psf_slices_and_the_whole_time():
    img, depth = scene(step_depth)
    plan = plan_render(img, depth, EYE, fov_deg=FOV, quality="draft")
    n = len(plan.layers)
    cache = PSFCache()
    first = render_plan(plan, img, depth, EYE, psf_cache=cache).report
    assert first.psf_slices == (0, n) and not first.psf_cached
    start = time.perf_counter() - 1000.0  # as if the caller had started 1000 s ago
    again = render_plan(plan, img, depth, EYE, psf_cache=cache, t_start=start).report
    assert again.psf_slices == (n, 0) and again.psf_cached
    assert 1000.0 < again.total_seconds < 1000.0 + 600 and 0 <= again.psf_seconds < again.total_seconds
    stack = psf_stack(EYE, torch.arange(0, 3.01, 0.25).tolist(), plan.pixel_arcmin, rays=20_000)
    prepared = render(img, depth, stack, fov_deg=FOV).report
    assert prepared.psf_slices == (0, 0) and not prepared.psf_cached


def test_layer_grid_is_anchored_on_the_far_point_with_the_blur_step_spacing():
    """A -1 D myope (555 nm, mono: no chromatic shift) focusing 0.5 D: layers from
    its far point 1 + 0.5 D, every 2 px of blur-diameter step (p dP = 2 pitch), and
    occlusion acts at a blur-diameter jump of one pixel."""
    eye = Wavefront.from_refraction(-1.0, pupil_mm=4.0)
    img, depth = scene(lambda x: torch.where(x < 0.5, torch.full_like(x, 0.5), torch.full_like(x, 1.0)))
    pitch_mrad = 2 * math.tan(math.radians(FOV) / 2) / 64 * 1e3
    plan = plan_render(img, depth, eye, fov_deg=FOV, accommodation=0.5, channels="mono")
    spacing = 2 * pitch_mrad / 4.0
    assert plan.spacing == pytest.approx(spacing, rel=1e-12) and plan.anchor == pytest.approx(1.5, rel=1e-12)
    assert plan.jump_layers == pytest.approx(pitch_mrad / (4.0 * spacing), rel=1e-12)  # 0.5 layers
    ks = [layer.index for layer in plan.layers]
    for layer in plan.layers:
        assert layer.proximity == pytest.approx(1.5 + layer.index * spacing, rel=1e-12)
    # Proximities 1 and 2 D: (1 - 1.5) / spacing = -0.37 and 0.37, each split between two layers.
    t = [(p - 1.5) / spacing for p in (1.0, 2.0)]
    assert ks == sorted({math.floor(t[0]), math.floor(t[0]) + 1, math.floor(t[1]), math.floor(t[1]) + 1}) \
        == [-1, 0, 1]
    assert plan.psf_request.proximities == pytest.approx([1.0 + k * spacing for k in ks], rel=1e-12)
    assert plan.occlusion == (True,) and plan.pupil_mm == 4.0 and plan.psf_channels == 1
    # A wide range of depths widens the spacing to fit the quality's layer cap (16).
    wide = plan_render(img, torch.where(depth > 0.7, torch.full_like(depth, 100.0), torch.full_like(depth, 0.04)),
                       eye, fov_deg=FOV, channels="mono")
    assert wide.spacing == pytest.approx((25 - 0.01) / 16, rel=1e-6)
    # Without accommodation the anchor is the far point, 1 D: t = 0 (one layer) and 3.33.
    assert [layer.index for layer in plan_render(img, depth, eye, fov_deg=FOV, layer_spacing=0.3,
                                                 channels="mono").layers] == [0, 3, 4]


def test_psf_settings_follow_the_quality_optics_and_generator():
    g = torch.Generator().manual_seed(9)
    seed = int(torch.randint(2 ** 31 - 1, (1,), generator=torch.Generator().manual_seed(9)))
    assert psf_settings(EYE, 3, generator=g) == dict(method="rays", channels="rgb", rays=100_000,
                                                     rays_at_px=127, seed=seed, chromatic_aberration=True)
    assert psf_settings(EYE, 1, quality="high", method="wave") == dict(
        method="wave", channels="mono", rays=400_000, rays_at_px=127, seed=0, chromatic_aberration=True)
    assert psf_settings(ThinLens(50.0, 2.0, 2.0), 3, quality="draft", channels="rgb") == dict(
        method="rays", channels="rgb", rays=25_000, rays_at_px=127, seed=0, chromatic_aberration=False)
    assert psf_settings(ThinLens(50.0, 2.0, 2.0), 3)["channels"] == "mono"


def test_reference_plans_draw_their_seed_and_refuse_layer_settings():
    img, depth = scene(step_depth, H=12, W=16)
    g = torch.Generator().manual_seed(9)
    seed = int(torch.randint(2 ** 31 - 1, (1,), generator=torch.Generator().manual_seed(9)))
    plan = plan_render(img, depth, EYE, fov_deg=FOV, quality="reference", generator=g, method="rays",
                       pupil_mm=3.0, accommodation=0.5, channels="mono")
    assert (plan.seed, plan.pupil_mm, plan.accommodation, plan.channels) == (seed, 3.0, 0.5, "mono")
    assert plan_render(img, depth, EYE, fov_deg=FOV, quality="reference").seed == 0
    with pytest.raises(ArgumentError, match=r"^layer_spacing, method: not used with quality='reference'.*"
                                            r"leave them out"):
        plan_render(img, depth, EYE, fov_deg=FOV, quality="reference", layer_spacing=0.2, method="wave")
    with pytest.raises(ArgumentError, match=r"^assignment: not used .* leave it out"):
        plan_render(img, depth, EYE, fov_deg=FOV, quality="reference", assignment="hard")


def test_depth_jumps_are_steps_of_more_than_the_threshold_on_either_axis_per_image():
    t = torch.zeros(3, 1, 6, 8, dtype=torch.float64)
    t[0, :, :, 4:] = 0.5  # a step of exactly the threshold: no jump
    t[1, :, 3:, :] = 0.75  # along the rows
    t[2, :, :, 7:] = 0.75  # along the columns, at the last one
    assert has_depth_jumps(t, 0.5).tolist() == [False, True, True]
    assert has_depth_jumps(t, 0.75).tolist() == [False, False, False]
    assert has_depth_jumps(t, 0.49).tolist() == [True, True, True]


def test_a_slope_spanning_many_thresholds_in_small_steps_has_no_jumps():
    ramp = torch.arange(40, dtype=torch.float32).reshape(1, 1, 5, 8) / 8  # steps 1/8 and 1 (exact)
    assert has_depth_jumps(ramp, 1.0).tolist() == [False]  # spread 4.875: every neighbour checked
    assert has_depth_jumps(ramp, 0.99).tolist() == [True]
    assert has_depth_jumps(ramp, 4.875).tolist() == [False]
    across = ramp.transpose(-1, -2).contiguous()  # steps of exactly the threshold along the rows
    assert has_depth_jumps(across, 1.0).tolist() == [False] and has_depth_jumps(across, 0.99).tolist() == [True]


def test_exact_kernels_fix_each_layers_radius_path_and_the_psf_channels():
    plan = hand_plan()
    delta = torch.zeros(3, 9, 9)
    delta[:, 4, 4] = 1.0
    kernels = {0: delta, 2: torch.full((3, 5, 5), 1 / 25), 3: torch.full((3, 41, 41), 1 / 41 ** 2)}
    exact = plan.with_kernels(kernels)
    assert [(lp.radius, lp.path) for lp in exact.layers] == [(4, "copy"), (2, "direct"), (20, "fft")]
    assert exact.psf_exact and exact.psf_channels == 3 and not plan.psf_exact
    assert hand_plan(lowres_radius=10).with_kernels(kernels).layers[2].path == "fft/2"  # 20 >= 2 x 10
    assert [lp.index for lp in exact.layers] == [0, 2, 3] and exact.layers[1].boxes == plan.layers[1].boxes
    assert hand_plan(layers=()).with_kernels({}).psf_channels == 1
    # float64 goes direct at 3 x 3 only (convolve.direct_max_kernel): its 5 x 5 layer is an FFT.
    f64 = {k: v.double() for k, v in kernels.items()}
    assert [lp.path for lp in hand_plan(dtype="float64").with_kernels(f64).layers] == ["copy", "fft", "fft"]


def test_a_psf_too_wide_names_the_field_of_view_that_fits_from_its_finest_pitch():
    eye = Wavefront.from_refraction(-1.0, pupil_mm=4.0)
    near = torch.full((1, 1, 24, 32), 1e-3)
    near[..., :, 16:] = math.inf
    with pytest.raises(PSFTooWideError) as info:
        plan_render(torch.full((1, 1, 24, 32), 0.4), near, eye, fov_deg=2.5, quality="draft", channels="mono")
    finest = info.value.min_pixel_arcmin
    assert finest > pixel_arcmin_for(2.5, 32)
    fov = 2 * math.degrees(math.atan(finest * math.pi / (180 * 60) * 32 / 2))
    assert str(info.value).endswith(f", i.e. fov_deg >= {fov:.3g} over 32 px (got 2.5)")
