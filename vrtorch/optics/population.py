"""Random eyes drawn from published population statistics of Zernike coefficients.

The data is the table of Thibos et al. 2002 (PHYSICS.md "Reference eyes"):
mean and standard deviation of each OSA/ANSI coefficient of orders 2 to 4 over
100 healthy, spectacle-corrected eyes at a 6 mm pupil. Order-2 terms are what
remained under the spectacle correction, so the mean eye is nearly emmetropic.

:func:`random_eye` draws each coefficient independently from
``N(mean, SD)``. The published correlations between coefficients (e.g. the
mirror symmetry of the two eyes of one subject) are **not** modelled, so
quantities that depend on them (such as the spread of total RMS) are only
approximate. Piston and tilt are zero; orders above 4 are not in the table
and are zero.

>>> eye = thibos_mean_eye()
>>> eye.coefficient(4, 0)
0.094
>>> eye = random_eye(torch.Generator().manual_seed(0), pupil_mm=4.0)
>>> eye.pupil_mm, eye.max_order
(4.0, 4)
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from vrtorch.errors import OpticsError
from vrtorch.optics.wavefront import Wavefront
from vrtorch.optics.zernike import nm_to_ansi, num_terms

__all__ = ["ZernikeStatistics", "THIBOS_2002", "random_eye", "thibos_mean_eye"]


@dataclass(frozen=True)
class ZernikeStatistics:
    """Mean and standard deviation of Zernike coefficients in a population.

    Attributes:
        name: short identifier.
        source: the publication.
        pupil_mm: pupil diameter the statistics refer to, mm.
        rows: ``(n, m, mean_um, sd_um)`` per term, OSA/ANSI indices, µm.
    """

    name: str
    source: str
    pupil_mm: float
    rows: tuple[tuple[int, int, float, float], ...]

    @property
    def max_order(self) -> int:
        return max(n for n, _, _, _ in self.rows)

    def mean(self) -> dict[tuple[int, int], float]:
        """``{(n, m): mean µm}``."""
        return {(n, m): mu for n, m, mu, _ in self.rows}

    def sd(self) -> dict[tuple[int, int], float]:
        """``{(n, m): standard deviation µm}``."""
        return {(n, m): sd for n, m, _, sd in self.rows}


THIBOS_2002 = ZernikeStatistics(
    name="thibos2002",
    source=("Thibos, Hong, Bradley & Cheng 2002, 'Statistical variation of aberration "
            "structure and image quality in a normal population of healthy eyes', "
            "J. Opt. Soc. Am. A 19(12):2329; 100 healthy eyes, spectacle-corrected, "
            "6 mm pupil (values as in PHYSICS.md)"),
    pupil_mm=6.0,
    rows=(
        # n, m,   mean,   SD  (µm at 6 mm)
        (2, -2, -0.019, 0.204),
        (2, 0, +0.335, 0.373),
        (2, 2, -0.170, 0.256),
        (3, -3, -0.021, 0.115),
        (3, -1, -0.032, 0.168),
        (3, 1, +0.002, 0.105),
        (3, 3, -0.003, 0.094),
        (4, -4, -0.017, 0.035),
        (4, -2, +0.009, 0.029),
        (4, 0, +0.094, 0.098),
        (4, 2, -0.010, 0.050),
        (4, 4, -0.011, 0.046),
    ),
)


def _at_pupil(coefficients: torch.Tensor, stats: ZernikeStatistics, pupil_mm: float) -> Wavefront:
    eye = Wavefront(coefficients, stats.pupil_mm)
    return eye if float(pupil_mm) == stats.pupil_mm else eye.rescale(pupil_mm)


def _check_pupil(stats: ZernikeStatistics, pupil_mm: float) -> None:
    # Raises Wavefront.rescale's own error (naming both pupils) before any draw.
    Wavefront(torch.zeros(1, dtype=torch.float64), stats.pupil_mm).rescale(pupil_mm)


def thibos_mean_eye(pupil_mm: float = 6.0, *, dtype: torch.dtype = torch.float64,
                    statistics: ZernikeStatistics = THIBOS_2002) -> Wavefront:
    """The population's mean coefficients as one eye (µm), rescaled from the
    statistics' pupil (6 mm) to ``pupil_mm`` (mm, at most 6).

    Same numbers as ``configs/patients/thibos-average.yaml``.
    """
    _check_pupil(statistics, pupil_mm)
    c = torch.zeros(num_terms(statistics.max_order), dtype=dtype)
    for n, m, mu, _ in statistics.rows:
        c[nm_to_ansi(n, m)] = mu
    return _at_pupil(c, statistics, pupil_mm)


def random_eye(generator: torch.Generator | int, pupil_mm: float = 6.0, *,
               dtype: torch.dtype = torch.float64,
               statistics: ZernikeStatistics = THIBOS_2002) -> Wavefront:
    """One random eye from the population statistics.

    Each coefficient is drawn independently from ``N(mean, SD)`` at the
    statistics' pupil (6 mm), in the order of ``statistics.rows``, with one
    ``torch.randn`` call; published correlations between terms are not
    modelled. The eye is then rescaled to ``pupil_mm`` with
    :meth:`Wavefront.rescale`.

    Args:
        generator: a ``torch.Generator`` (its device is used), or an int seed
            for a fresh CPU generator. The same generator state gives the same
            eye (for a given dtype).
        pupil_mm: pupil diameter of the returned coefficients, mm; at most the
            statistics' 6 mm (larger raises ``OpticsError`` naming both sizes,
            before anything is drawn).
        dtype: floating dtype of the coefficients.

    Returns:
        A ``Wavefront`` with coefficients (15,) in µm, orders 0..4.
    """
    if isinstance(generator, bool) or not isinstance(generator, (torch.Generator, int)):
        raise OpticsError(f"generator: expected a torch.Generator or an int seed, "
                          f"got {type(generator).__name__}")
    if isinstance(generator, int):
        generator = torch.Generator().manual_seed(generator)
    _check_pupil(statistics, pupil_mm)
    device = generator.device
    mean = torch.tensor([r[2] for r in statistics.rows], dtype=dtype, device=device)
    sd = torch.tensor([r[3] for r in statistics.rows], dtype=dtype, device=device)
    z = torch.randn(len(statistics.rows), generator=generator, dtype=dtype, device=device)
    idx = torch.tensor([nm_to_ansi(n, m) for n, m, _, _ in statistics.rows], device=device)
    c = torch.zeros(num_terms(statistics.max_order), dtype=dtype, device=device)
    c[idx] = mean + sd * z
    return _at_pupil(c, statistics, pupil_mm)
