"""Eyes drawn from a population, one per sample index, reproducible alone.

Every draw takes its randomness from a generator seeded by ``sample_seed(seed,
index)``, a hash of the sampler's seed and the sample's index: sample ``k`` is
the same whether it is drawn alone, in order, by any DataLoader worker or in
any shard.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import torch

from vrtorch.errors import ArgumentError, check_integer
from vrtorch.optics.population import THIBOS_2002, ZernikeStatistics, random_eye
from vrtorch.optics.wavefront import Wavefront
from vrtorch.optics.zernike import nm_to_ansi

__all__ = ["EyeSample", "EyeSampler", "sample_seed"]


def sample_seed(seed: int, index: int) -> int:
    """A 63-bit seed for sample ``index`` of a set seeded ``seed``: the first
    bytes of ``sha256("seed:index")``, so neighbouring indices are unrelated."""
    seed, index = check_integer("seed", seed, 0), check_integer("index", index, 0)
    digest = hashlib.sha256(f"{seed}:{index}".encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


def _range(name: str, value, low: float, high: float) -> tuple[float, float] | None:
    """``value`` as a (min, max) pair within [low, high], or None."""
    if value is None:
        return None
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ArgumentError(f"{name}: expected a pair (min, max), got {value!r}") from None
    if not (math.isfinite(a) and math.isfinite(b) and low <= a <= b <= high):
        raise ArgumentError(f"{name}: expected {low:g} <= min <= max <= {high:g}, got ({a:g}, {b:g})")
    return a, b


@dataclass(frozen=True)
class EyeSample:
    """One drawn eye and how it looks at the scene."""

    index: int
    seed: int  # sample_seed(sampler seed, index): also seeds the sample's rays and crop
    wavefront: Wavefront
    accommodation: float  # diopters the eye focuses on top of its refraction
    proximity: float  # diopters of the plane a depth-less image is placed on

    @property
    def optics(self) -> Wavefront:
        return self.wavefront

    def values(self) -> dict:
        """What a dataset item records of the eye."""
        return {"coefficients": self.wavefront.coefficients, "pupil_mm": self.wavefront.pupil_mm,
                "accommodation": self.accommodation}


@dataclass(frozen=True)
class EyeSampler:
    """A population of eyes: Thibos 2002 statistics (6 mm) by default, with
    optional overrides. Piston and tilt are set to zero: they move the image,
    not blur it, and would misalign a sharp and aberrated pair.

    Args:
        seed: the set's seed; sample ``k`` depends only on ``(seed, k)``.
        pupil_mm: (min, max) pupil diameter, drawn uniformly, within (0, 6] mm
            (the statistics' pupil: smaller pupils are exact rescales).
        sphere, cylinder, axis: (min, max) of a uniformly drawn spectacle
            refraction (D, minus cylinder; degrees) replacing the population's
            second-order terms; None keeps the population's own. Give sphere
            to override; cylinder defaults to (0, 0) and axis to (0, 180) then.
        hoa_scale: factor on the population's higher-order terms (orders >= 3).
        accommodation: (min, max) diopters, drawn uniformly.
        proximity: (min, max) diopters of the plane on which an image without
            a depth map is placed (0 is infinity).
        statistics: the population.
    """

    seed: int = 0
    pupil_mm: tuple[float, float] = (3.0, 6.0)
    sphere: tuple[float, float] | None = None
    cylinder: tuple[float, float] | None = None
    axis: tuple[float, float] | None = None
    hoa_scale: float = 1.0
    accommodation: tuple[float, float] = (0.0, 0.0)
    proximity: tuple[float, float] = (0.0, 3.0)
    statistics: ZernikeStatistics = THIBOS_2002

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen)
        set_("seed", check_integer("seed", self.seed, 0))
        set_("pupil_mm", _range("pupil_mm", self.pupil_mm, 1e-3, self.statistics.pupil_mm))
        set_("sphere", _range("sphere", self.sphere, -20.0, 20.0))
        if self.sphere is None and (self.cylinder is not None or self.axis is not None):
            raise ArgumentError("cylinder, axis: give sphere too (they replace the population's "
                                "refraction together)")
        set_("cylinder", _range("cylinder", self.cylinder or (0.0, 0.0), -10.0, 0.0))
        set_("axis", _range("axis", self.axis or (0.0, 180.0), 0.0, 180.0))
        if not (math.isfinite(self.hoa_scale) and 0 <= self.hoa_scale <= 10):
            raise ArgumentError(f"hoa_scale: expected 0..10, got {self.hoa_scale!r}")
        set_("accommodation", _range("accommodation", self.accommodation, 0.0, 20.0))
        set_("proximity", _range("proximity", self.proximity, 0.0, 20.0))

    def __call__(self, index: int) -> EyeSample:
        """Sample ``index`` (any integer >= 0)."""
        index = check_integer("index", index, 0)
        seed = sample_seed(self.seed, index)
        g = torch.Generator().manual_seed(seed)
        u = torch.rand(6, generator=g, dtype=torch.float64).tolist()  # before the eye: fixed order
        lerp = lambda r, t: r[0] + (r[1] - r[0]) * t  # noqa: E731
        pupil = lerp(self.pupil_mm, u[0])
        eye = random_eye(g, pupil, statistics=self.statistics)
        c = eye.coefficients.clone()
        c[:nm_to_ansi(2, -2)] = 0  # piston and tilt only move the image: pairs stay aligned
        c[nm_to_ansi(2, 2) + 1:] *= self.hoa_scale  # orders >= 3
        if self.sphere is not None:
            rx = Wavefront.from_refraction(lerp(self.sphere, u[1]), lerp(self.cylinder, u[2]),
                                           lerp(self.axis, u[3]), pupil_mm=pupil)
            c[nm_to_ansi(2, -2):nm_to_ansi(2, 2) + 1] = rx.coefficients[3:6]
        return EyeSample(index, seed, Wavefront(c, pupil, eye.wavelength_nm),
                         lerp(self.accommodation, u[4]), lerp(self.proximity, u[5]))
