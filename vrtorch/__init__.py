"""vrtorch: vision-realistic rendering in PyTorch.

An eye's optics (Zernike coefficients, a refraction, or a thin-lens camera)
becomes a stack of depth point spread functions; an image with a depth map is
blurred layer by layer with them. Conventions: docs/physics.md.
"""
from vrtorch._version import __version__
from vrtorch.allocator import keep_freed_memory
from vrtorch.errors import (
    ArgumentError,
    ConfigError,
    ImageIOError,
    OpticsError,
    ShapeError,
    VrtorchError,
)
from vrtorch.config.loading import Patient, load_patient, patient_names
from vrtorch.config.scenes import load_scene
from vrtorch.data import AberrationDataset, AberrationStream, EyeSampler
from vrtorch.optics.camera import ThinLens
from vrtorch.optics.chromatic import channel_weights, focus_wavelength_nm, lca_diopters
from vrtorch.optics.population import random_eye, thibos_mean_eye
from vrtorch.optics.wavefront import Refraction, Wavefront
from vrtorch.psf import PSFCache, PSFRequest, PSFStack, as_wavefront, psf_stack, psf_stacks
from vrtorch.optics.zernike import (
    ansi_to_nm,
    nm_to_ansi,
    nm_to_noll,
    noll_to_nm,
    num_terms,
    zernike,
    zernike_basis,
    zernike_grad,
    zernike_sum,
)
from vrtorch.rendering import RenderPlan, RenderReport, RenderResult, execute, plan_render, render
from vrtorch.rendering.planes import PlanesReference, render_planes_reference
from vrtorch.rendering.reference import render_reference
from vrtorch.rendering.warp import WarpPlan, WarpReport, render_warp
from vrtorch.scenes.layered import LayeredScene, Plane, layered_scene
from vrtorch.scenes import room_planes


__all__ = [
    "AberrationDataset",
    "AberrationStream",
    "ArgumentError",
    "EyeSampler",
    "ConfigError",
    "Patient",
    "RenderPlan",
    "RenderReport",
    "RenderResult",
    "ImageIOError",
    "OpticsError",
    "PSFCache",
    "PSFRequest",
    "PSFStack",
    "Plane",
    "PlanesReference",
    "LayeredScene",
    "Refraction",
    "ShapeError",
    "ThinLens",
    "VrtorchError",
    "WarpPlan",
    "WarpReport",
    "Wavefront",
    "ansi_to_nm",
    "as_wavefront",
    "channel_weights",
    "execute",
    "focus_wavelength_nm",
    "keep_freed_memory",
    "lca_diopters",
    "layered_scene",
    "load_patient",
    "load_scene",
    "nm_to_ansi",
    "nm_to_noll",
    "noll_to_nm",
    "num_terms",
    "patient_names",
    "plan_render",
    "psf_stack",
    "psf_stacks",
    "random_eye",
    "render",
    "render_planes_reference",
    "render_reference",
    "render_warp",
    "room_planes",
    "thibos_mean_eye",
    "zernike",
    "zernike_basis",
    "zernike_grad",
    "zernike_sum",
]
