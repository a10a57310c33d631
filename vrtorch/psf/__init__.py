"""Depth point spread functions: ray histograms, Fourier optics, stacks,
requests (what to compute, as a value) and caller-held caches."""
from vrtorch.psf.build import as_wavefront, psf_stack, psf_stacks
from vrtorch.psf.cache import PSFCache
from vrtorch.psf.request import PSFRequest, build_requests
from vrtorch.psf.stack import PSFStack

__all__ = ["PSFCache", "PSFRequest", "PSFStack", "as_wavefront", "build_requests", "psf_stack", "psf_stacks"]
