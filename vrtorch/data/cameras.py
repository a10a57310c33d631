"""Thin-lens cameras drawn per sample, instead of eyes: the same per-sample
seeds as ``EyeSampler`` (``sample_seed(seed, index)``), so sample ``k`` is the
same alone, in any worker and in any shard."""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from vrtorch.data.eyes import _range, sample_seed
from vrtorch.errors import ArgumentError, check_integer
from vrtorch.optics.camera import ThinLens

__all__ = ["CameraSample", "CameraSampler"]


@dataclass(frozen=True)
class CameraSample:
    """One drawn camera, focused at ``focus_d`` diopters (0 is infinity)."""

    index: int
    seed: int  # sample_seed(sampler seed, index): also seeds the sample's crop
    lens: ThinLens
    focus_d: float
    proximity: float  # diopters of the plane a depth-less image is placed on
    accommodation: float = 0.0  # a camera focuses by its lens, not by accommodating

    @property
    def optics(self) -> ThinLens:
        return self.lens

    def values(self) -> dict:
        """What a dataset item records of the camera."""
        return {"pupil_mm": self.lens.aperture_mm, "focal_mm": self.lens.focal_mm,
                "f_number": self.lens.f_number, "focus_d": self.focus_d}


@dataclass(frozen=True)
class CameraSampler:
    """Thin-lens cameras with focal length, f-number, focus and plane proximity
    each drawn uniformly from a (min, max) range.

    Args:
        seed: the set's seed; sample ``k`` depends only on ``(seed, k)``.
        focal_mm: focal length range, mm (1..5000).
        f_number: f-number range (0.5..1000).
        focus_d: focus proximity range, diopters (0 is infinity); the nearest
            focus must lie beyond every drawn focal length.
        proximity: (min, max) diopters of the plane on which an image without
            a depth map is placed.
        sensor_mm: sensor width (recorded in the lens; the field of view of a
            crop comes from its pixels' angular size).
    """

    seed: int = 0
    focal_mm: tuple[float, float] = (35.0, 85.0)
    f_number: tuple[float, float] = (2.8, 16.0)
    focus_d: tuple[float, float] = (0.0, 2.0)
    proximity: tuple[float, float] = (0.0, 3.0)
    sensor_mm: float = 36.0

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen)
        set_("seed", check_integer("seed", self.seed, 0))
        set_("focal_mm", _range("focal_mm", self.focal_mm, 1.0, 5000.0))
        set_("f_number", _range("f_number", self.f_number, 0.5, 1000.0))
        set_("focus_d", _range("focus_d", self.focus_d, 0.0, 100.0))
        set_("proximity", _range("proximity", self.proximity, 0.0, 20.0))
        if not (math.isfinite(self.sensor_mm) and 1 <= self.sensor_mm <= 1000):
            raise ArgumentError(f"sensor_mm: expected 1..1000, got {self.sensor_mm!r}")
        try:  # the nearest focus with the longest lens and the widest aperture: every draw is possible
            self._lens(self.focal_mm[1], self.f_number[0], self.focus_d[1])
        except ArgumentError as e:
            raise ArgumentError(f"focus_d: the nearest focus ({self.focus_d[1]:g} D) is impossible "
                                f"for the longest, widest lens drawn: {e}") from None

    def _lens(self, focal: float, f_number: float, focus_d: float) -> ThinLens:
        return ThinLens(focal, f_number, math.inf if focus_d == 0 else 1 / focus_d, self.sensor_mm)

    def __call__(self, index: int) -> CameraSample:
        """Sample ``index`` (any integer >= 0)."""
        index = check_integer("index", index, 0)
        seed = sample_seed(self.seed, index)
        g = torch.Generator().manual_seed(seed)
        u = torch.rand(4, generator=g, dtype=torch.float64).tolist()
        lerp = lambda r, t: r[0] + (r[1] - r[0]) * t  # noqa: E731
        focus = lerp(self.focus_d, u[2])
        lens = self._lens(lerp(self.focal_mm, u[0]), lerp(self.f_number, u[1]), focus)
        return CameraSample(index, seed, lens, focus, lerp(self.proximity, u[3]))
