"""Every public function and class of vrtorch answers bad arguments with a
vrtorch error (a ValueError or OSError subclass naming the argument), never a
bare ValueError, KeyError, IndexError, RuntimeError or ZeroDivisionError from
deep inside torch or numpy."""
import inspect
import math

import pytest
import torch

import vrtorch
from vrtorch import VrtorchError

NAN, INF = math.nan, math.inf
EYE = vrtorch.Wavefront.from_refraction(-1.0, pupil_mm=4.0)
IMG = torch.rand(1, 3, 16, 20)
DEPTH = torch.full((1, 1, 16, 20), 2.0)
STACK = vrtorch.psf_stack(EYE, [0.0, 0.5], 1.0, rays=2_000)

# name -> calls with bad arguments (each must raise a VrtorchError)
BAD = {
    "ansi_to_nm": [lambda: vrtorch.ansi_to_nm(-1), lambda: vrtorch.ansi_to_nm(1.5)],
    "nm_to_ansi": [lambda: vrtorch.nm_to_ansi(2, 1), lambda: vrtorch.nm_to_ansi(-1, 0)],
    "noll_to_nm": [lambda: vrtorch.noll_to_nm(0), lambda: vrtorch.noll_to_nm(-3)],
    "nm_to_noll": [lambda: vrtorch.nm_to_noll(3, 2), lambda: vrtorch.nm_to_noll(1, 3)],
    "num_terms": [lambda: vrtorch.num_terms(-2)],
    "zernike": [lambda: vrtorch.zernike(2, 1, 0.5, 0.0), lambda: vrtorch.zernike(-1, 0, 0.5, 0.0)],
    "zernike_grad": [lambda: vrtorch.zernike_grad(3, 2, 0.1, 0.1)],
    "zernike_basis": [lambda: vrtorch.zernike_basis(-1, 0.1, 0.1)],
    "zernike_sum": [lambda: vrtorch.zernike_sum(torch.zeros(2, 3), 0.1, 0.1)],
    "Wavefront": [lambda: vrtorch.Wavefront(torch.tensor([0.0, NAN]), 4.0),
                  lambda: vrtorch.Wavefront(torch.zeros(3), -1.0),
                  lambda: vrtorch.Wavefront(torch.zeros(3), 4.0, wavelength_nm=5000),
                  lambda: vrtorch.Wavefront(torch.zeros(0), 4.0),
                  lambda: EYE.rescale(8.0), lambda: EYE.accommodation_for(0.0),
                  lambda: EYE.accommodation_for(NAN), lambda: EYE.with_defocus(NAN)],
    "Refraction": [lambda: vrtorch.Wavefront.from_refraction(NAN, pupil_mm=4.0),
                   lambda: vrtorch.Wavefront.from_refraction(-1.0, axis=720, pupil_mm=4.0)],
    "ThinLens": [lambda: vrtorch.ThinLens(50, 2, 0.0), lambda: vrtorch.ThinLens(50, 2, 0.04),
                 lambda: vrtorch.ThinLens(-50, 2, 2.0), lambda: vrtorch.ThinLens(50, NAN, 2.0)],
    "as_wavefront": [lambda: vrtorch.as_wavefront("an eye"), lambda: vrtorch.as_wavefront(EYE, -2.0)],
    "lca_diopters": [lambda: vrtorch.lca_diopters(NAN), lambda: vrtorch.lca_diopters(-100.0)],
    "channel_weights": [lambda: vrtorch.channel_weights("cmyk", [555.0]),
                        lambda: vrtorch.channel_weights("rgb", [555.0], display="no such display")],
    "focus_wavelength_nm": [lambda: vrtorch.focus_wavelength_nm("cmyk"),
                            lambda: vrtorch.focus_wavelength_nm("rgb", [])],
    "random_eye": [lambda: vrtorch.random_eye(0, pupil_mm=-1.0), lambda: vrtorch.random_eye(0, pupil_mm=9.0)],
    "thibos_mean_eye": [lambda: vrtorch.thibos_mean_eye(pupil_mm=0.0)],
    "psf_stack": [lambda: vrtorch.psf_stack(EYE, [], 1.0), lambda: vrtorch.psf_stack(EYE, [NAN], 1.0),
                  lambda: vrtorch.psf_stack(EYE, [0.0], -1.0), lambda: vrtorch.psf_stack(EYE, [0.0], 1.0, method="x"),
                  lambda: vrtorch.psf_stack(EYE, [0.0], 1.0, rays=0), lambda: vrtorch.psf_stack(EYE, [0.0], 1.0, size=4),
                  lambda: vrtorch.psf_stack(EYE, [0.0], 1.0, channels="cmyk"),
                  lambda: vrtorch.psf_stack(EYE, [0.0], 1.0, seed=-1),
                  lambda: vrtorch.psf_stack(EYE, [0.0], 1.0, wavelengths_nm=[100.0]),
                  lambda: vrtorch.psf_stack(EYE, [0.0], 1e-5)],
    "psf_stacks": [lambda: vrtorch.psf_stacks([], [0.0], 1.0),
                   lambda: vrtorch.psf_stacks([EYE, "eye"], [0.0], 1.0),
                   lambda: vrtorch.psf_stacks([EYE], [[0.0], [1.0]], 1.0),
                   lambda: vrtorch.psf_stacks([EYE, EYE], [0.0], -1.0),
                   lambda: vrtorch.psf_stacks([EYE], [[NAN]], 1.0)],
    "PSFStack": [lambda: vrtorch.PSFStack(torch.zeros(2, 1, 4, 4), torch.zeros(2), 1.0),
                 lambda: vrtorch.PSFStack(torch.zeros(2, 1, 5, 5), torch.zeros(3), 1.0),
                 lambda: STACK.crop(2.0), lambda: STACK.crop(size=4), lambda: STACK.index(9.0),
                 lambda: STACK.trim(0.0), lambda: vrtorch.PSFStack.load("/nonexistent/x.npz"),
                 lambda: STACK.save("/tmp/stack.txt")],
    "PSFRequest": [lambda: vrtorch.PSFRequest.of(EYE, [0.0], 1.0, method="x"),
                   lambda: vrtorch.PSFRequest.of(EYE, [0.0], 1.0, bogus=1),
                   lambda: vrtorch.PSFRequest.from_json("{}")],
    "PSFCache": [lambda: vrtorch.PSFCache(max_bytes=-5)],
    "plan_render": [lambda: vrtorch.plan_render(IMG, DEPTH, EYE, fov_deg=0.0),
                    lambda: vrtorch.plan_render(IMG, -DEPTH, EYE, fov_deg=10.0),
                    lambda: vrtorch.plan_render(IMG, DEPTH[:, :, :5], EYE, fov_deg=10.0),
                    lambda: vrtorch.plan_render(IMG, DEPTH, EYE, fov_deg=10.0, quality="best"),
                    lambda: vrtorch.plan_render(IMG, DEPTH, "eye", fov_deg=10.0)],
    "render": [lambda: vrtorch.render(IMG * NAN, DEPTH, EYE, fov_deg=10.0),
               lambda: vrtorch.render(IMG, DEPTH[..., :5], EYE, fov_deg=10.0),
               lambda: vrtorch.render(IMG.numpy(), DEPTH, EYE, fov_deg=10.0),
               lambda: vrtorch.render(IMG.half(), DEPTH.half(), EYE, fov_deg=10.0),
               lambda: vrtorch.render(IMG, DEPTH, EYE, fov_deg=10.0, assignment="fuzzy"),
               lambda: vrtorch.render(IMG, DEPTH, EYE, fov_deg=10.0, accommodation=-1.0),
               lambda: vrtorch.render(IMG, DEPTH, EYE, fov_deg=10.0, layer_spacing=0.0),
               lambda: vrtorch.render(IMG, DEPTH, EYE, fov_deg=10.0, pupil_mm=6.0),
               lambda: vrtorch.render(IMG, DEPTH, STACK, fov_deg=10.0, method="wave"),
               lambda: vrtorch.render(torch.zeros(1, 3, 0, 4), torch.ones(1, 1, 0, 4), EYE, fov_deg=10.0)],
    "execute": [lambda: vrtorch.execute(vrtorch.plan_render(IMG, DEPTH, EYE, fov_deg=10.0),
                                        IMG[..., :10], DEPTH[..., :10], {}),
                lambda: vrtorch.execute(vrtorch.plan_render(IMG, DEPTH, EYE, fov_deg=10.0), IMG, DEPTH, {})],
    "render_warp": [lambda: vrtorch.render_warp(IMG, DEPTH, STACK, fov_deg=10.0),
                    lambda: vrtorch.render_warp(IMG, DEPTH, EYE, fov_deg=200.0),
                    lambda: vrtorch.render_warp(IMG, DEPTH, EYE, fov_deg=10.0, samples=0),
                    lambda: vrtorch.render_warp(IMG, DEPTH, EYE, fov_deg=10.0, replicates=1),
                    lambda: vrtorch.render_warp(IMG, DEPTH, EYE, fov_deg=10.0, accommodation=NAN),
                    lambda: vrtorch.render_warp(IMG[:, :1], DEPTH, EYE, fov_deg=10.0, channels="rgb"),
                    lambda: vrtorch.render_warp(IMG, -DEPTH, EYE, fov_deg=10.0)],
    "render_reference": [lambda: vrtorch.render_reference(IMG, DEPTH, STACK, fov_deg=10.0),
                         lambda: vrtorch.render_reference(IMG, DEPTH, EYE, fov_deg=200.0)],
    "load_patient": [lambda: vrtorch.load_patient("builtin:nobody"),
                     lambda: vrtorch.load_patient("/nonexistent/patient.yaml")],
    "patient_names": [],  # takes no arguments
    "load_scene": [lambda: vrtorch.load_scene("builtin:kitchen"), lambda: vrtorch.load_scene("builtin:room", width=10),
                   lambda: vrtorch.load_scene("/nonexistent/image.png", depth="/nonexistent/d.exr", fov_deg=40)],
    "layered_scene": [lambda: vrtorch.layered_scene("nowhere"), lambda: vrtorch.layered_scene("window", width=-4)],
    "room_planes": [lambda: vrtorch.room_planes(-4, 64), lambda: vrtorch.room_planes(64, 64, fov_deg=200.0),
                    lambda: vrtorch.room_planes(64, 64, margin_px=-1)],
    "render_planes_reference": [lambda: vrtorch.render_planes_reference([], EYE, fov_deg=10.0, width=16, height=16),
                                lambda: vrtorch.render_planes_reference(
                                    vrtorch.layered_scene("window", width=64).planes, EYE, fov_deg=-1.0,
                                    width=64, height=48)],
    "Plane": [lambda: vrtorch.Plane(-1.0, torch.zeros(3, 8, 8)), lambda: vrtorch.Plane(1.0, torch.zeros(8, 8))],
    "EyeSampler": [lambda: vrtorch.EyeSampler(pupil_mm=(2.0, 9.0)), lambda: vrtorch.EyeSampler(seed=1.5),
                   lambda: vrtorch.EyeSampler(seed="a"), lambda: vrtorch.EyeSampler()("1"),
                   lambda: vrtorch.EyeSampler(sphere=(1.0,)), lambda: vrtorch.EyeSampler()(-1)],
    "AberrationDataset": [lambda: vrtorch.AberrationDataset([]), lambda: vrtorch.AberrationDataset("/nonexistent"),
                          lambda: vrtorch.AberrationDataset([IMG[0]], crop=4),
                          lambda: vrtorch.AberrationDataset([IMG[0]], crop="x"),
                          lambda: vrtorch.AberrationDataset([IMG[0]], crop=8, pool=None, length=[2]),
                          lambda: vrtorch.AberrationDataset([IMG[0]], pixel_arcmin=NAN),
                          lambda: vrtorch.AberrationDataset([IMG[0]], length=0),
                          lambda: vrtorch.AberrationDataset([IMG[0]], depth="curved"),
                          lambda: vrtorch.AberrationDataset([IMG[0]], depth="tilted", tilt_d=(2.0, 1.0)),
                          lambda: vrtorch.AberrationDataset([IMG[0]], depths=[None, None]),
                          lambda: vrtorch.AberrationDataset([IMG[0]], crop=8, pool=0)],
    "AberrationStream": [lambda: vrtorch.AberrationStream([IMG[0]]),
                         lambda: vrtorch.AberrationStream(vrtorch.AberrationDataset([IMG[0]], crop=8), length=-1)],
}
# Plain records and the errors themselves take no checked arguments.
VALUE_TYPES = {"Patient", "RenderPlan", "RenderReport", "RenderResult", "PlanesReference", "LayeredScene",
               "WarpPlan", "WarpReport"}
ERRORS = {"VrtorchError", "ArgumentError", "ConfigError", "ShapeError", "OpticsError", "ImageIOError"}
NO_ARGUMENTS = {"keep_freed_memory"}  # nothing to pass, so nothing to pass wrongly


def test_every_public_callable_is_covered():
    public = {n for n in vrtorch.__all__ if callable(getattr(vrtorch, n))}
    covered = public - ERRORS - VALUE_TYPES - NO_ARGUMENTS
    assert covered == set(BAD), sorted(covered ^ set(BAD))
    assert all(not inspect.signature(getattr(vrtorch, n)).parameters for n in NO_ARGUMENTS)


@pytest.mark.parametrize("name,i,call", [(n, i, c) for n, calls in sorted(BAD.items())
                                         for i, c in enumerate(calls)])
def test_bad_arguments_raise_vrtorch_errors(name, i, call):
    with pytest.raises(Exception) as info:
        call()
    assert isinstance(info.value, VrtorchError), f"{name} case {i}: {type(info.value).__name__}: {info.value}"
    assert str(info.value), f"{name} case {i}: empty message"
