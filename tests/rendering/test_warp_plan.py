"""A reference (warp) plan's printed summary, estimate and report, against
numbers worked out by hand; its largest move and hole-fill reach against the
defocus disk of a perfect eye."""
import importlib
import math
from dataclasses import replace
from types import SimpleNamespace

import pytest
import torch

from vrtorch import Wavefront
from vrtorch.rendering.settings import DEFAULT_MEMORY_BYTES
from vrtorch.rendering.warp import WarpPlan, WarpReport, plan_warp, render_warp

PLAN = WarpPlan(shape=(1, 3, 20, 30), dtype="float32", device="cpu", pixel_arcmin=2.5, accommodation=0.5,
                pupil_mm=4.0, channels="rgb", chromatic=True, samples=4096, rays=4096, replicates=4,
                groups=16, seed=7, max_shift_px=6.3, margin=8, tolerance_d=0.0123, fill_steps=5,
                memory_bytes=1 << 30)


def test_warp_plan_prints_its_sampling_moves_and_estimate():
    assert str(PLAN).splitlines() == [
        "plan: 1 x 30x20 px (3 channels, float32) at 2.500 arcmin/px, quality reference: no layers or "
        "PSFs; the pinhole image warped through each pupil sample by its depth, nearer over farther, "
        "views averaged",
        "pupil 4 mm, accommodation 0.5 D, rgb with chromatic aberration: 4096 samples (4 replicates x 16 "
        "wavelength groups x 64), seed 7",
        "largest move 6.3 px, reflected border 8 px; one surface within 0.0123 D; holes filled from the "
        "far side of depth jumps pushed up to 5 px",
        f"estimate: {PLAN.estimate()}",
    ]
    for chromatic in (False, True):  # an eye's mono plan has one group: no chromatic groups to speak of
        mono = replace(PLAN, channels="mono", groups=1, chromatic=chromatic)
        assert "pupil 4 mm, accommodation 0.5 D, mono: 4096 samples (4 replicates x 1 wavelength groups x " \
            "1024)" in str(mono)


def test_warp_estimate_counts_splats_frames_and_one_chunk():
    padded = (20 + 16) * (30 + 16)
    frames = (4 * 16 + 2) * 3 * 20 * 30 + 4 * (3 + 1) * padded  # views, output, noise; padded frames
    est = PLAN.estimate()
    assert est.seconds == pytest.approx(3e-7 * 4096 * padded, rel=1e-12) and est.psf_seconds == 0.0
    assert replace(PLAN, shape=(2, 3, 20, 30)).estimate().seconds == pytest.approx(2 * est.seconds, rel=1e-12)
    assert est.peak_bytes == (1 << 16) * 160 + 4 * frames  # a chunk of 2^16 splats x 160 bytes
    assert replace(PLAN, dtype="float64").estimate().peak_bytes == (1 << 16) * 160 + 8 * frames
    assert replace(PLAN, memory_bytes=1_000_000).estimate().peak_bytes == 1_000_000 + 4 * frames
    # The chunk holds at least one sample's splats of every padded pixel.
    assert replace(PLAN, memory_bytes=1000).estimate().peak_bytes == padded * 160 + 4 * frames


def test_warp_report_gives_the_noise_rms_and_max():
    report = WarpReport(PLAN, total_seconds=1.5, noise=torch.tensor([[3.0, 4.0]]))
    assert report.noise_rms == pytest.approx(math.sqrt(12.5)) and report.noise_max == 4.0
    assert str(report) == ("reference render 1 x 30x20 px: 4096 pupil samples warped, sampling noise "
                           "rms 3.54 (max 4), total 1500 ms")


def test_largest_move_is_the_defocus_disk_radius_of_the_nearest_content():
    eye = Wavefront.from_zernike({}, pupil_mm=4.0)
    fov, W = 4.0, 40
    pitch = 2 * math.tan(math.radians(fov) / 2) / W * 1e3  # mrad per pixel
    depth = torch.full((1, 1, 16, W), 2.0, dtype=torch.float64)  # 0.5 D
    depth[..., 8:, :] = 0.5  # 2 D
    plan = plan_warp(torch.rand(1, 1, 16, W, dtype=torch.float64), depth, eye, fov_deg=fov,
                     accommodation=0.25, samples=1024, channels="mono")
    # A ray at pupil radius r moves content of defocus d by d r / pitch: here 1.75 D x 2 mm,
    # a little less since no sample is on the rim.
    reach = 1.75 * 2.0 / pitch
    assert 0.97 * reach < plan.max_shift_px < reach
    assert plan.margin == math.floor(plan.max_shift_px) + 2
    # Near and far content part by (2 - 0.5) D x r: the holes they open.
    rel = 1.5 * 2.0 / pitch
    assert math.ceil(0.97 * rel) + 1 <= plan.fill_steps <= math.ceil(rel) + 1
    assert plan.tolerance_d == pytest.approx(1.0 * pitch / 4.0, rel=1e-12)  # one blur pixel
    assert plan.rays == 4 * 256 and plan.groups == 1 and plan.replicates == 4 and plan.samples == 1024
    assert plan.accommodation == 0.25 and plan.pupil_mm == 4.0 and plan.seed == 0


def test_render_warp_defaults_and_arguments_reach_the_plan():
    eye = Wavefront.from_zernike({(2, 0): 0.2}, pupil_mm=4.0)
    img = torch.rand(1, 1, 6, 8, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    depth = torch.full((1, 1, 6, 8), 1.0, dtype=torch.float64)
    plan = render_warp(img, depth, eye, fov_deg=2.0).report.plan
    assert (plan.samples, plan.replicates, plan.seed, plan.memory_bytes, plan.accommodation, plan.pupil_mm,
            plan.channels) == (4096, 4, 0, DEFAULT_MEMORY_BYTES, 0.0, 4.0, "mono")
    given = render_warp(img, depth, eye, fov_deg=2.0, accommodation=0.5, pupil_mm=3.0, samples=64,
                        replicates=2, seed=3, memory_bytes=1 << 20).report.plan
    assert (given.samples, given.replicates, given.seed, given.memory_bytes, given.accommodation,
            given.pupil_mm) == (64, 2, 3, 1 << 20, 0.5, 3.0)
    assert plan_warp(img, depth, eye, fov_deg=2.0, samples=64, replicates=2, seed=3, accommodation=0.5,
                     pupil_mm=3.0, memory_bytes=1 << 20) == given


def test_render_warp_traces_the_pupil_it_was_given_and_times_from_the_call(monkeypatch):
    eye = Wavefront.from_zernike({(2, 0): 0.2}, pupil_mm=4.0)
    img = torch.rand(1, 1, 6, 8, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    depth = torch.full((1, 1, 6, 8), 1.0, dtype=torch.float64)
    depth[..., 4:] = 0.25
    kw = dict(fov_deg=2.0, samples=64, replicates=2)
    # pupil_mm=3 is the eye rescaled to 3 mm: the same rays, the same image.
    assert torch.equal(render_warp(img, depth, eye, pupil_mm=3.0, **kw).image,
                       render_warp(img, depth, eye.rescale(3.0), **kw).image)
    ticks = iter([10.0, 20.0, 40.0])  # the call, then the end (or a start of its own, then the end)
    monkeypatch.setattr(importlib.import_module("vrtorch.rendering.warp"), "time",
                        SimpleNamespace(perf_counter=lambda: next(ticks)))
    assert render_warp(img, depth, eye, **kw).report.total_seconds == 10.0


def test_a_float32_rgb_warp_weighs_its_wavelength_groups_in_float32():
    eye = Wavefront.from_zernike({(2, 0): 0.2}, pupil_mm=4.0)
    img = torch.rand(1, 3, 6, 8, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    depth = torch.full((1, 1, 6, 8), 1.0, dtype=torch.float64)
    kw = dict(fov_deg=2.0, samples=64, replicates=2)
    a = render_warp(img, depth, eye, **kw)
    b = render_warp(img.float(), depth, eye, **kw)
    assert a.report.plan.channels == "rgb" and b.image.dtype == torch.float32
    assert float((a.image - b.image.double()).abs().max()) < 1e-5
