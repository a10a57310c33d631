"""Depth point spread functions: ray histograms, Fourier optics, stacks."""
