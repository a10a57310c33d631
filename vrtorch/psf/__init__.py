"""Depth point spread functions: ray histograms, Fourier optics, stacks."""
from vrtorch.psf.build import as_wavefront, psf_stack
from vrtorch.psf.stack import PSFStack

__all__ = ["PSFStack", "as_wavefront", "psf_stack"]
