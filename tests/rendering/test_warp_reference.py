"""quality='reference': the pinhole image warped by its depth through each pupil sample.

One plane is one convolution with the ray PSF (render_planes_reference with
the same rays exactly; psf_stack's PSF of independent rays within the noise,
orientation pinned; a tilt is an exact shift). On the built-in layered scenes
it is the truth on every pixel the pinhole view determines (to rounding with
the truth's rays, >= 40 dB with independent ones); the hole fill is exact
where the hidden content continues what is seen. Deterministic for a seed,
float32 close to float64, inputs untouched, a batch equals its images one by
one, and the plan says what it does."""
import math

import pytest
import torch
import torch.nn.functional as F

from vrtorch import ThinLens, Wavefront, plan_render, psf_stack, render
from vrtorch.bench.metrics import score
from vrtorch.bench.occlusion import occlusion_cases, truth_of
from vrtorch.errors import ArgumentError, ConfigError
from vrtorch.rendering.planes import render_planes_reference
from vrtorch.rendering.warp import WarpPlan, WarpReport, render_warp
from vrtorch.scenes.layered import Plane, layered_scene
from vrtorch.scenes.textures import pink_noise

H, W, M = 32, 44, 12  # frame and texture margin, pixels
FOV = 4.0  # degrees over W: 5.5 arcmin (1.59 mrad) per pixel


def texture(C=1, seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    return torch.stack([0.5 + 0.15 * pink_noise(H + 2 * M, W + 2 * M, g) for _ in range(C)]).to(dtype)


def frame(t):
    return t[..., M:M + H, M:M + W]


def coma_eye():
    return Wavefront.from_zernike({(2, 0): 0.4, (2, -2): 0.25, (3, 1): 0.2, (3, -3): 0.12},
                                  pupil_mm=4.0)


def one_plane(tex, distance):
    return frame(tex)[None], torch.full((1, 1, H, W), distance, dtype=tex.dtype)


def interior(t, r):
    """Pixels farther than r from the frame's border (the truth sees the real
    surround there, the warp a reflection)."""
    return t[..., r:-r, r:-r]


@pytest.mark.parametrize("optics", ["eye", "camera"])
def test_one_plane_is_one_convolution_with_the_ray_psf(optics):
    if optics == "eye":
        lens, distance, accommodation = coma_eye(), 1.0, 0.5
    else:  # 50 mm f/8 focused at 1 m, plane at 2 m
        lens, distance, accommodation = ThinLens(50.0, 8.0, focus_m=1.0), 2.0, 0.0
    tex = texture()
    kw = dict(fov_deg=FOV, accommodation=accommodation, samples=1024, seed=1)
    warp = render_warp(*one_plane(tex, distance), lens, **kw)
    truth = render_planes_reference([Plane(distance, tex)], lens, width=W, height=H, **kw)
    r = math.ceil(warp.report.plan.max_shift_px) + 1
    # The same rays: the same image (forward bilinear splats are the transpose of
    # the truth's bilinear sampling), and the same noise.
    assert torch.allclose(interior(warp.image, r), interior(truth.image, r), atol=1e-12)
    assert torch.allclose(interior(warp.report.noise, r), interior(truth.noise, r), atol=1e-12)
    # Independent rays: psf_stack's PSF, within the noise; its 180-degree turn far off.
    psf = psf_stack(lens, [1 / distance], warp.report.plan.pixel_arcmin,
                    accommodation=accommodation, rays=1_000_000).psf[0]
    k = psf.shape[-1] // 2
    crop = tex[:, M - k:M + H + k, M - k:M + W + k][None]

    def rms_to(kernel):
        want = F.conv2d(crop, kernel.flip(-1, -2)[None])[0]
        return float(interior(warp.image[0] - want, r).square().mean().sqrt())

    noise = warp.report.noise_rms
    assert 1e-5 < noise < 1e-3
    assert rms_to(psf) < 2.0 * noise
    if optics == "eye":
        assert rms_to(psf.flip(-1, -2)) > 20 * noise


def test_rgb_eye_traces_the_truths_chromatic_rays():
    """An eye's colour: 16 wavelength groups, each with its chromatic defocus and
    psf_stack's channel weights, exactly as render_planes_reference traces them
    (and unlike one group: blue focuses nearer)."""
    eye = Wavefront.from_zernike({(2, 0): 0.3, (3, 1): 0.1}, pupil_mm=4.0)
    tex = texture(C=3)
    kw = dict(fov_deg=FOV, accommodation=1.0, samples=1024, seed=3)
    warp = render_warp(*one_plane(tex, 0.5), eye, **kw)
    truth = render_planes_reference([Plane(0.5, tex)], eye, width=W, height=H, **kw)
    plan = warp.report.plan
    assert plan.channels == "rgb" and plan.groups == 16
    r = math.ceil(plan.max_shift_px) + 1
    assert torch.allclose(interior(warp.image, r), interior(truth.image, r), atol=1e-12)
    mono = render_warp(*one_plane(tex, 0.5), eye, channels="mono", **kw)
    assert float(interior(warp.image - mono.image, r)[:, 2].abs().max()) > 0.01


def test_tilt_is_an_exact_shift():
    """c_1^1 moves the image +2c/r mrad right, c_1^-1 up: 3 px right, 2 px up."""
    pitch = 2 * math.tan(math.radians(FOV) / 2) / W * 1e3
    eye = Wavefront.from_zernike({(1, 1): 3 * pitch, (1, -1): 2 * pitch}, pupil_mm=4.0)
    tex = texture()
    res = render(*one_plane(tex, math.inf), eye, fov_deg=FOV, quality="reference", channels="mono")
    want = tex[:, M + 2:M + 2 + H, M - 3:M - 3 + W]
    assert torch.allclose(res.image[0, :, 4:-4, 4:-4], want[:, 4:-4, 4:-4], atol=1e-12)
    assert res.report.noise_max < 1e-12


def test_layered_scenes_are_the_truth_on_determined_pixels_with_the_truths_rays():
    """Same rays as the truth: determined pixels agree to rounding (window,
    white over black, binary alphas), and above 50 dB on the three planes,
    whose leaf has a soft rim that the pinhole view blends with what is
    behind it (a mixed pixel moves as one)."""
    floors = {"three-planes": 50.0, "window": 200.0, "white-over-black": 200.0}
    for case in occlusion_cases():
        scene = layered_scene(case.scene, width=64)
        truth = truth_of(case, scene, samples=256, seed=0)
        res = render_warp(truth.pinhole, truth.depth_m, case.eye(), fov_deg=scene.fov_deg,
                          accommodation=case.accommodation, channels="mono", samples=256, seed=0)
        s = score(res.image, truth)
        assert s["determined"]["psnr"] > floors[case.scene], (case.scene, s)
        assert s["determined edges"]["pixels"] > 50
        assert s["all"]["psnr"] > 30.0, (case.scene, s)


@pytest.mark.slow
def test_layered_scenes_reach_the_truth_within_the_noise_with_independent_rays():
    """render(quality='reference') against the truth of other rays: >= 40 dB on
    determined pixels and never below quality high there; with binary alphas
    (window, white over black) the error there is the two renders' sampling
    noise."""
    for case in occlusion_cases():
        scene = layered_scene(case.scene, width=96)
        truth = truth_of(case, scene, samples=4096, seed=0)
        kw = dict(fov_deg=scene.fov_deg, accommodation=case.accommodation, channels="mono",
                  generator=torch.Generator().manual_seed(5))
        ref = render(truth.pinhole, truth.depth_m, case.eye(), quality="reference", **kw)
        high = render(truth.pinhole, truth.depth_m, case.eye(), quality="high", **kw)
        s_ref, s_high = score(ref.image, truth), score(high.image, truth)
        assert s_ref["determined"]["psnr"] >= 40.0, (case.scene, s_ref)
        assert s_ref["determined"]["psnr"] >= s_high["determined"]["psnr"] - 0.5, (case.scene, s_ref, s_high)
        if case.scene != "three-planes":  # the leaf's soft rim: mixed pinhole pixels
            det = truth.determined.expand_as(truth.image)
            err = float((ref.image - truth.image)[det].square().mean().sqrt())
            noise = math.sqrt(float(truth.noise[det].square().mean() + ref.report.noise[det].square().mean()))
            assert err < 1.5 * noise, (case.scene, err, noise)


def test_holes_are_filled_from_the_far_side():
    """A near square over a flat far plane: what the near square uncovers is
    hidden in the pinhole view, and the fill (the far side pushed behind the
    near one) gets it exactly, as the hidden content continues what is seen."""
    eye = Wavefront.from_refraction(-1.0, pupil_mm=5.0)
    alpha = torch.zeros(H + 2 * M, W + 2 * M, dtype=torch.float64)
    alpha[M + 8:M + 24, M + 12:M + 30] = 1.0
    far = Plane(2.0, torch.full((1, H + 2 * M, W + 2 * M), 0.3, dtype=torch.float64))
    near = Plane(0.3, texture(seed=3), alpha)
    kw = dict(fov_deg=FOV, accommodation=0.0, samples=256, seed=2)
    truth = render_planes_reference([near, far], eye, width=W, height=H, **kw)
    assert not bool(truth.determined.all())
    res = render_warp(truth.pinhole, truth.depth_m, eye, **kw)
    assert torch.allclose(res.image, truth.image, atol=1e-12)
    assert int((~truth.determined).sum()) > 20  # holes there were


def test_deterministic_for_a_seed_and_noise_is_honest():
    case = occlusion_cases()[0]
    scene = layered_scene(case.scene, width=48)
    image, depth = scene.pinhole_view()
    kw = dict(fov_deg=scene.fov_deg, channels="mono", samples=512)
    a, b, c = (render_warp(image, depth, case.eye(), seed=seed, **kw) for seed in (1, 1, 2))
    assert torch.equal(a.image, b.image) and torch.equal(a.report.noise, b.report.noise)
    spread = float((a.image - c.image).square().mean().sqrt())
    assert 0.5 < spread / (math.sqrt(2) * a.report.noise_rms) < 2.0
    # render's generator seeds it, as it seeds the layered qualities' rays.
    seeds = [plan_render(image, depth, case.eye(), fov_deg=scene.fov_deg, quality="reference",
                         generator=torch.Generator().manual_seed(s)).seed for s in (7, 7, 8)]
    assert seeds[0] == seeds[1] != seeds[2]


def test_float32_close_to_float64_and_inputs_untouched():
    """(float32 once divided a sliver of coverage 1 - (1 - 3e-8) = 0 into its colour:
    1e28.) A float32 depth map moves 0.8 m to 0.80000001 m, and the depth tests near
    hidden content may then decide otherwise: compared with float64 depth, and the
    all-float32 render stays within the image's range."""
    case = occlusion_cases()[0]
    scene = layered_scene(case.scene, width=128)
    image, depth = scene.pinhole_view()
    kw = dict(fov_deg=scene.fov_deg, accommodation=case.accommodation, channels="mono", samples=64)
    before = image.clone(), depth.clone()
    a = render_warp(image, depth, case.eye(), **kw)
    b = render_warp(image.float(), depth, case.eye(), **kw)
    assert torch.equal(image, before[0]) and torch.equal(depth, before[1])
    assert b.image.dtype == torch.float32 and a.image.dtype == torch.float64
    assert float((a.image - b.image.double()).abs().max()) < 1e-5 * float(a.image.max())
    c = render_warp(image.float(), depth.float(), case.eye(), **kw).image
    assert 0 <= float(c.min()) and float(c.max()) <= float(image.max()) * (1 + 1e-6)


def test_batch_equals_one_by_one():
    eye = coma_eye()
    images, depths = [], []
    for name in ("window", "white-over-black"):
        scene = layered_scene(name, width=40, height=30)
        image, depth = scene.pinhole_view()
        images.append(image)
        depths.append(depth)
    kw = dict(fov_deg=6.0, accommodation=0.3, samples=128, seed=6)
    both = render_warp(torch.cat(images), torch.cat(depths), eye, **kw)
    for i in range(2):
        one = render_warp(images[i], depths[i], eye, **kw)
        # (The batch's wider depth range widens the border; chunks and sums differ.)
        assert torch.allclose(both.image[i:i + 1], one.image, atol=1e-12)
        assert torch.allclose(both.report.noise[i:i + 1], one.report.noise, atol=1e-12)
    # One eye per image: each image as it would be alone.
    eyes = [eye, Wavefront.from_refraction(-2.0, pupil_mm=3.0)]
    each = render(torch.cat(images), torch.cat(depths), eyes, fov_deg=6.0, accommodation=[0.3, 0.0],
                  quality="reference", channels="mono")
    alone = render(images[1], depths[1], eyes[1], fov_deg=6.0, quality="reference", channels="mono")
    assert len(each.report) == 2 and isinstance(each.report[1], WarpReport)
    assert torch.allclose(each.image[1:], alone.image, atol=1e-12)


def test_plan_says_what_it_does_and_bad_settings_are_clear_errors():
    scene = layered_scene("white-over-black", width=32)
    image, depth = scene.pinhole_view()
    eye = Wavefront.from_refraction(-1.25, pupil_mm=4.0)
    plan = plan_render(image, depth, eye, fov_deg=scene.fov_deg, quality="reference")
    assert isinstance(plan, WarpPlan) and plan.layers == () and plan.psf_request is None
    text = str(plan)
    assert "quality reference" in text and "4096 samples" in text and "estimate:" in text
    assert plan.estimate().seconds > 0 and plan.estimate().psf_seconds == 0
    assert plan.channels == "rgb" and plan.groups == 16  # an eye's colour: chromatic groups
    res = render(image, depth, eye, fov_deg=scene.fov_deg, quality="reference", channels="mono")
    assert isinstance(res.report, WarpReport) and "reference render" in str(res.report)
    for bad, word in ((dict(layer_spacing=0.25), "layer_spacing"), (dict(method="wave"), "method"),
                      (dict(assignment="hard"), "assignment")):
        with pytest.raises(ArgumentError, match=word):
            plan_render(image, depth, eye, fov_deg=scene.fov_deg, quality="reference", **bad)
    stack = psf_stack(eye, [1.25, 2.5], plan.pixel_arcmin, rays=4096)
    with pytest.raises(ArgumentError, match="PSFStack"):
        render(image, depth, stack, fov_deg=scene.fov_deg, quality="reference")
    with pytest.raises(ArgumentError, match="replicates"):
        render_warp(image, depth, eye, fov_deg=scene.fov_deg, replicates=1)


def test_job_key_plans_a_warp(tmp_path):
    import yaml

    from vrtorch.jobs import load_job
    from vrtorch.jobs.run import plan_task

    job = {"name": "ref", "scenes": [{"builtin": "room", "width": 64}],
           "eyes": [{"builtin": "myope-3d"}], "render": {"quality": "reference"}}
    (tmp_path / "job.yaml").write_text(yaml.safe_dump(job))
    task = load_job(tmp_path / "job.yaml", (), tmp_path / "out").tasks[0]
    assert isinstance(plan_task(task), WarpPlan)
    for extra, word in (({"render": {"quality": "reference", "layer_spacing": 0.2}}, "layer_spacing"),
                        ({"output": {"extras": ["psf_sheet"]}}, "psf_sheet")):
        (tmp_path / "bad.yaml").write_text(yaml.safe_dump({**job, **extra}))
        with pytest.raises(ConfigError, match=word):
            load_job(tmp_path / "bad.yaml", (), tmp_path / "out")


@pytest.mark.slow
def test_cli_flag(tmp_path, capsys):
    from vrtorch.cli import main

    assert main(["render", "--width", "64", "--patient", "builtin:emmetrope", "--channels", "mono",
                 "--quality", "reference", "-o", str(tmp_path)]) == 0
    assert "reference render 1 x 64x" in capsys.readouterr().out
