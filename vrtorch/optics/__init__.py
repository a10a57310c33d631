"""Optics models: Zernike wavefronts, refraction, chromatic aberration, cameras."""
