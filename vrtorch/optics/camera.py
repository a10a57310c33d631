"""A thin-lens camera as an optics model: an eye with pure defocus (PHYSICS.md).

Aperture ``a = f / N``; a point at proximity P with focus at ``P_f = 1 / focus_m``
is blurred to a disk of object-space angular diameter ``a |P - P_f|`` mrad (a in
mm), exactly the PSF of an eye with pupil a and refraction ``M = -P_f``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from vrtorch.errors import check_range
from vrtorch.optics.wavefront import Wavefront

__all__ = ["ThinLens"]


@dataclass(frozen=True)
class ThinLens:
    """Thin-lens camera.

    Args:
        focal_mm: focal length f, mm.
        f_number: N, so the aperture diameter is f / N mm.
        focus_m: focus distance, m (``inf`` for infinity).
        sensor_width_mm: sensor width, mm (sets the horizontal field of view).
        wavelength_nm: wavelength for wave-optics PSFs, nm.

    >>> cam = ThinLens(100.0, 2.8, 5.0, 36.0)
    >>> round(cam.aperture_mm, 1), round(cam.fov_deg, 1)
    (35.7, 20.4)
    """

    focal_mm: float
    f_number: float
    focus_m: float
    sensor_width_mm: float = 36.0
    wavelength_nm: float = 555.0

    def __post_init__(self):
        check_range("focal_mm", self.focal_mm, 0.0, 1e5, "mm", low_open=True)
        check_range("f_number", self.f_number, 0.5, 1e3)
        check_range("focus_m", self.focus_m, 0.0, math.inf, "m", low_open=True)
        check_range("sensor_width_mm", self.sensor_width_mm, 0.0, 1e4, "mm", low_open=True)

    @property
    def aperture_mm(self) -> float:
        return self.focal_mm / self.f_number

    @property
    def focus_diopters(self) -> float:
        return 1.0 / self.focus_m

    @property
    def fov_deg(self) -> float:
        """Horizontal field of view ``2 atan(w / 2f)``, degrees."""
        return math.degrees(2 * math.atan(self.sensor_width_mm / (2 * self.focal_mm)))

    def pixel_arcmin(self, width_px: int) -> float:
        """Angular pitch of one pixel at the image centre (pixel size / f), arcmin."""
        return math.degrees(self.sensor_width_mm / width_px / self.focal_mm) * 60

    def coc_mm(self, distance_m: float) -> float:
        """Sensor circle-of-confusion diameter for a point at ``distance_m``:
        ``f * a * |P - P_f|`` (angle in rad times f)."""
        return self.focal_mm * self.aperture_mm * abs(1 / distance_m - self.focus_diopters) * 1e-3

    def wavefront(self) -> Wavefront:
        """The equivalent eye: pupil a, refraction ``M = -1 / focus_m``."""
        return Wavefront.from_refraction(-self.focus_diopters, pupil_mm=self.aperture_mm,
                                         wavelength_nm=self.wavelength_nm)
