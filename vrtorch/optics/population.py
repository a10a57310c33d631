"""Random eyes drawn from published population statistics of Zernike coefficients.

The data is the Indiana Aberration Study of Thibos, Hong, Bradley & Cheng
2002: 200 healthy, spectacle-corrected eyes of 100 subjects at a 6 mm pupil.
Orders 2 to 4 are the mean and standard deviation of each OSA/ANSI
coefficient as tabulated in PHYSICS.md "Reference eyes"; orders 5 to 7 are the
same study's 6 mm statistics from the electronic appendix of Thibos 2009
(``IASstats60.mat``: ``sample_mean`` and ``sd``), whose orders 2 to 4 equal the
PHYSICS.md table to its three decimals. Order-2 terms are what remained under
the spectacle correction, so the mean eye is nearly emmetropic.

:func:`random_eye` draws each coefficient independently from
``N(mean, SD)``. The published correlations between coefficients (e.g. the
mirror symmetry of the two eyes of one subject) are **not** modelled, so
quantities that depend on them (such as the spread of total RMS) are only
approximate. Piston and tilt are zero; orders above 7 are not in the data.

Orders 5 to 7 matter at small pupils: rescaling to a smaller pupil folds them
into the lower orders (5th-order coma into 3rd, ...). Mean higher-order RMS
(orders >= 3, µm) of 2500 random eyes (seed 2002) against the population's
own (PHYSICS.md; the standard error of that mean over its 200 eyes in
brackets), pinned by
``tests/optics/test_population.py::test_mean_higher_order_rms_at_each_pupil``
and ``::test_lower_orders_alone_fall_short_at_small_pupils``:

========  ===============  ===============  ===============  ===============
pupil     reported         orders 2-7       orders 2-6       orders 2-4
========  ===============  ===============  ===============  ===============
3 mm      0.040 (0.0015)   0.0389 (-3 %)    0.0373 (-7 %)    0.0308 (-23 %)
4.5 mm    0.125 (0.0040)   0.1216 (-3 %)    0.1207 (-3 %)    0.1106 (-12 %)
6 mm      0.279 (0.0085)   0.2910 (+4 %)    0.2903 (+4 %)    0.2822 (+1 %)
7.5 mm    0.531            --               --               --
========  ===============  ===============  ===============  ===============

7.5 mm is out of reach: the statistics are for 6 mm and a pupil cannot be
enlarged. At 3 and 4.5 mm orders 2-7 agree within sampling error (under one
standard error of the difference); orders 2-6 would leave 3 mm 7 % short,
hence the 7th order, which the same source gives. At 6 mm independent
Gaussian terms give 4 % more than the measured eyes, whose RMS is more
skewed. ``THIBOS_2002.up_to(4)`` gives the orders 2-4 table alone.

>>> eye = thibos_mean_eye()
>>> eye.coefficient(4, 0)
0.094
>>> eye = random_eye(torch.Generator().manual_seed(0), pupil_mm=4.0)
>>> eye.pupil_mm, eye.max_order
(4.0, 7)
>>> random_eye(0, statistics=THIBOS_2002.up_to(4)).max_order
4
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import torch

from vrtorch.errors import ArgumentError, OpticsError, check_range
from vrtorch.optics.wavefront import Wavefront, rescale_pupil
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

    def up_to(self, max_order: int) -> "ZernikeStatistics":
        """The same statistics without the terms above radial order ``max_order``
        (2 to ``self.max_order``)."""
        if isinstance(max_order, bool) or not isinstance(max_order, int):
            raise ArgumentError(f"max_order: expected an int, got {type(max_order).__name__}")
        check_range("max_order", max_order, 2, self.max_order, error=ArgumentError)
        if max_order == self.max_order:
            return self
        return replace(self, name=f"{self.name}-order{max_order}",
                       source=f"{self.source}; orders 2-{max_order} only",
                       rows=tuple(r for r in self.rows if r[0] <= max_order))


THIBOS_2002 = ZernikeStatistics(
    name="thibos2002",
    source=("Indiana Aberration Study, 200 healthy spectacle-corrected eyes of 100 "
            "subjects, 6 mm pupil: Thibos, Hong, Bradley & Cheng 2002, 'Statistical "
            "variation of aberration structure and image quality in a normal population "
            "of healthy eyes', J. Opt. Soc. Am. A 19(12):2329 (orders 2-4, values as in "
            "PHYSICS.md); orders 5-7 from the electronic appendix of Thibos 2009, "
            "'Retinal image quality for virtual eyes generated by a statistical model of "
            "ocular wavefront aberrations', Ophthalmic Physiol. Opt. 29 (VirtualEyes, "
            "IASstats60.mat: sample_mean, sd)"),
    pupil_mm=6.0,
    rows=(
        # n, m,   mean,   SD  (µm at 6 mm); orders 2-4 to PHYSICS.md's three decimals,
        # orders 5-7 to four (their SDs are 0.005-0.025 µm).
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
        (5, -5, -0.0039, 0.0228),
        (5, -3, +0.0074, 0.0233),
        (5, -1, -0.0096, 0.0246),
        (5, 1, +0.0020, 0.0204),
        (5, 3, -0.0019, 0.0153),
        (5, 5, -0.0017, 0.0232),
        (6, -6, -0.0001, 0.0117),
        (6, -4, -0.0007, 0.0081),
        (6, -2, +0.0011, 0.0074),
        (6, 0, -0.0007, 0.0193),
        (6, 2, +0.0009, 0.0139),
        (6, 4, +0.0094, 0.0127),
        (6, 6, -0.0008, 0.0130),
        (7, -7, +0.0020, 0.0089),
        (7, -5, -0.0008, 0.0067),
        (7, -3, -0.0023, 0.0069),
        (7, -1, +0.0007, 0.0079),
        (7, 1, +0.0005, 0.0055),
        (7, 3, -0.0001, 0.0047),
        (7, 5, -0.0005, 0.0062),
        (7, 7, +0.0010, 0.0076),
    ),
)


def _at_pupil(coefficients: torch.Tensor, stats: ZernikeStatistics, pupil_mm: float) -> Wavefront:
    eye = Wavefront(coefficients, stats.pupil_mm)
    return eye if float(pupil_mm) == stats.pupil_mm else eye.rescale(pupil_mm)


def _check_pupil(stats: ZernikeStatistics, pupil_mm: float) -> None:
    # Wavefront.rescale's own error (naming both pupils), raised before any draw.
    rescale_pupil(stats.pupil_mm, pupil_mm)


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
        A ``Wavefront`` with coefficients in µm up to the statistics' order
        ((36,), orders 0..7, for ``THIBOS_2002``).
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
