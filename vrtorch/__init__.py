"""vrtorch: vision-realistic rendering in PyTorch.

An eye's optics (Zernike coefficients, a refraction, or a thin-lens camera)
becomes a stack of depth point spread functions; an image with a depth map is
blurred layer by layer with them. Conventions: docs/physics.md.
"""
from vrtorch.errors import (
    ConfigError,
    ImageIOError,
    OpticsError,
    ShapeError,
    VrtorchError,
)
from vrtorch.optics.camera import ThinLens
from vrtorch.optics.chromatic import channel_weights, lca_diopters
from vrtorch.optics.wavefront import Refraction, Wavefront
from vrtorch.psf import PSFStack, as_wavefront, psf_stack
from vrtorch.optics.zernike import (
    ansi_to_nm,
    nm_to_ansi,
    nm_to_noll,
    noll_to_nm,
    num_terms,
    zernike,
    zernike_basis,
    zernike_grad,
)

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "ImageIOError",
    "OpticsError",
    "PSFStack",
    "Refraction",
    "ShapeError",
    "ThinLens",
    "VrtorchError",
    "Wavefront",
    "ansi_to_nm",
    "as_wavefront",
    "channel_weights",
    "lca_diopters",
    "nm_to_ansi",
    "nm_to_noll",
    "noll_to_nm",
    "num_terms",
    "psf_stack",
    "zernike",
    "zernike_basis",
    "zernike_grad",
]
