"""render()'s documented defaults, and its routing: one optics or one per image,
layered qualities through execute and 'reference' through the warp."""
import importlib
from types import SimpleNamespace

import torch

from vrtorch import Wavefront, plan_render, psf_stack, render
from vrtorch.rendering.inputs import pixel_arcmin_for
from vrtorch.rendering.pipeline import plan_psfs, render_plan
from vrtorch.rendering.settings import DEFAULT_MEMORY_BYTES, QUALITY
from vrtorch.rendering.warp import WarpReport

EYE = Wavefront.from_zernike({(2, 0): 0.3}, pupil_mm=4.0)
FOV = 6.0


def scene(B=1, C=1, H=16, W=20):
    g = torch.Generator().manual_seed(0)
    img = torch.rand(B, C, H, W, generator=g, dtype=torch.float64)
    depth = torch.full((B, 1, H, W), 2.0, dtype=torch.float64)
    depth[..., W // 2:] = 0.5
    return img, depth


def test_render_defaults_are_the_documented_ones():
    img, depth = scene()
    plan = render(img, depth, EYE, fov_deg=FOV).report.plan
    assert (plan.accommodation, plan.quality, plan.assignment, plan.memory_bytes, plan.pupil_mm) == \
        (0.0, "default", "soft", DEFAULT_MEMORY_BYTES, 4.0)
    request = plan.psf_request
    assert (request.method, request.channels, request.rays, request.seed) == \
        ("rays", "mono", QUALITY["default"].rays, 0)
    assert plan.psf_request == plan_render(img, depth, EYE, fov_deg=FOV).psf_request


def test_one_optics_per_image_passes_every_setting_through():
    img, depth = scene(B=2)
    kw = dict(fov_deg=FOV, quality="draft", pupil_mm=3.0, layer_spacing=0.25, assignment="hard",
              channels="mono", memory_bytes=1 << 20)
    each = render(img, depth, [EYE, EYE], **kw)
    alone = render(img[1:], depth[1:], EYE, **kw)
    assert torch.equal(each.image[1:], alone.image)
    plan = each.report[1].plan
    assert (plan.pupil_mm, plan.spacing, plan.assignment, plan.memory_bytes) == (3.0, 0.25, "hard", 1 << 20)
    assert each.report[1].psf_slices == (0, len(plan.layers))


def test_reference_quality_warps_each_image_through_its_own_optics():
    img, depth = scene(B=2)
    kw = dict(fov_deg=FOV, quality="reference", pupil_mm=3.0, channels="mono")
    each = render(img, depth, [EYE, EYE], **kw)
    alone = render(img[1:], depth[1:], EYE, **kw)
    assert all(isinstance(r, WarpReport) for r in each.report) and isinstance(alone.report, WarpReport)
    torch.testing.assert_close(each.image[1:], alone.image, rtol=0, atol=1e-12)
    assert each.report[1].plan.pupil_mm == 3.0
    assert render(img[:0], depth[:0], [], fov_deg=FOV).report == []


def test_live_coefficients_give_the_same_render_through_the_render_pupil():
    """With gradients the PSFs come from the live optics (no cache), rescaled to the
    render pupil and in the image's dtype: bit for bit the render without them."""
    img, depth = scene()
    img = img.float()
    c = Wavefront.from_zernike({(2, 0): 0.3, (3, 1): 0.1}, pupil_mm=4.0).coefficients
    kw = dict(fov_deg=FOV, quality="draft", pupil_mm=3.0)
    plain = render(img, depth.float(), Wavefront(c.clone(), pupil_mm=4.0), **kw).image
    live = render(img, depth.float(), Wavefront(c.clone().requires_grad_(), pupil_mm=4.0), **kw)
    assert live.image.requires_grad and torch.equal(live.image.detach(), plain)
    n = len(live.report.plan.layers)
    assert live.report.psf_slices == (0, n) and not live.report.psf_cached


def test_plan_psfs_counts_no_cache_hits_without_a_cache():
    img, depth = scene()
    assert plan_psfs(plan_render(img[:0], depth[:0], EYE, fov_deg=FOV), EYE) == ({}, 0)
    stack = psf_stack(EYE, [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0], pixel_arcmin_for(FOV, 20), rays=4096)
    kernels, hits = plan_psfs(plan_render(img, depth, stack, fov_deg=FOV), stack)
    assert hits == 0 and kernels


def test_psf_time_is_shared_by_the_images_and_the_total_runs_from_the_call(monkeypatch):
    ticks = iter(range(10, 100))
    pipeline = importlib.import_module("vrtorch.rendering.pipeline")
    monkeypatch.setattr(pipeline, "time", SimpleNamespace(perf_counter=lambda: float(next(ticks))))
    img, depth = scene(B=2)
    # Clock reads: the call 10, PSFs 11-12 (shared by 2 images), then each image's total: 13, 14.
    reports = render(img, depth, [EYE, EYE], fov_deg=FOV, quality="draft").report
    assert [(r.psf_seconds, r.total_seconds) for r in reports] == [(0.5, 3.0), (0.5, 4.0)]
    # One optics: the call 15, PSFs 16-17, total at 18.
    report = render(img, depth, EYE, fov_deg=FOV, quality="draft").report
    assert (report.psf_seconds, report.total_seconds) == (1.0, 3.0)


def test_a_reference_render_reports_its_time_from_the_call(monkeypatch):
    ticks = iter(range(10, 100))
    clock = SimpleNamespace(perf_counter=lambda: float(next(ticks)))
    for name in ("pipeline", "warp"):
        monkeypatch.setattr(importlib.import_module(f"vrtorch.rendering.{name}"), "time", clock)
    img, depth = scene(B=2, H=8, W=10)
    # Clock reads: the call 10, then each image's end: 11, 12 (the warp reads no start of its own).
    reports = render(img, depth, [EYE, EYE], fov_deg=FOV, quality="reference").report
    assert [r.total_seconds for r in reports] == [1.0, 2.0]
    # A caller that planned already and started at 5: the end at 13.
    plan = plan_render(img[:1], depth[:1], EYE, fov_deg=FOV, quality="reference")
    assert render_plan(plan, img[:1], depth[:1], EYE, t_start=5.0).report.total_seconds == 8.0


def test_one_ray_seed_for_the_batch_drawn_from_the_generator():
    img, depth = scene(B=2)
    draw = int(torch.randint(2 ** 62, (1,), generator=torch.Generator().manual_seed(4)))
    seed = int(torch.randint(2 ** 31 - 1, (1,), generator=torch.Generator().manual_seed(draw)))
    reports = render(img, depth, [EYE, EYE], fov_deg=FOV, quality="draft",
                     generator=torch.Generator().manual_seed(4)).report
    assert [r.plan.psf_request.seed for r in reports] == [seed, seed]
    assert [r.plan.psf_request.seed for r in render(img, depth, [EYE, EYE], fov_deg=FOV,
                                                     quality="draft").report] == [0, 0]


def test_a_float64_depth_map_is_read_in_the_images_dtype():
    img, depth = scene()
    kw = dict(fov_deg=FOV, quality="draft", layer_spacing=0.3)
    assert torch.equal(render(img.float(), depth, EYE, **kw).image, render(img.float(), depth.float(), EYE, **kw).image)


def test_a_layered_render_reports_its_time_from_the_call_planning_included(monkeypatch):
    pipeline = importlib.import_module("vrtorch.rendering.pipeline")
    now = [0.0]
    monkeypatch.setattr(pipeline, "time", SimpleNamespace(perf_counter=lambda: now[0]))
    planned = pipeline.plan_render

    def planning_takes_100_s(*args, **kwargs):
        now[0] += 100.0
        return planned(*args, **kwargs)

    monkeypatch.setattr(pipeline, "plan_render", planning_takes_100_s)
    img, depth = scene()
    assert render(img, depth, EYE, fov_deg=FOV, quality="draft").report.total_seconds == 100.0


def test_one_eye_per_image_reads_depths_in_the_images_dtype():
    # float64 depths under a float32 image: each image renders as it does alone, where
    # planning takes the depths in the image's dtype.
    img, depth = scene(B=2)
    img = img.float()
    each = render(img, depth, [EYE, EYE], fov_deg=FOV, quality="draft")
    assert each.image.dtype == torch.float32
    for b in range(2):
        alone = render(img[b:b + 1], depth[b:b + 1], EYE, fov_deg=FOV, quality="draft")
        assert torch.equal(each.image[b:b + 1], alone.image)


def test_reference_renders_with_one_eye_per_image_take_each_focus_and_the_seed():
    img, depth = scene(B=2, H=6, W=8)
    kw = dict(fov_deg=FOV, quality="reference", pupil_mm=3.0, channels="mono")
    seeded = [render(img, depth, [EYE, EYE], generator=torch.Generator().manual_seed(s), **kw).image
              for s in (1, 1, 2)]
    assert torch.equal(seeded[0], seeded[1]) and not torch.equal(seeded[0], seeded[2])
    focused = render(img, depth, [EYE, EYE], accommodation=[0.0, 1.5], **kw)
    alone = render(img[1:], depth[1:], EYE, accommodation=1.5, **kw)
    torch.testing.assert_close(focused.image[1:], alone.image, rtol=0, atol=1e-12)
    assert focused.report[1].plan.accommodation == 1.5
