"""An eye's (or a lens's) wavefront error as OSA/ANSI Zernike coefficients.

Units: coefficients in µm, pupil diameter ``p`` in mm (radius ``r = p / 2``),
pupil coordinates in mm with x right and y up, refraction in diopters
(minus-cylinder convention). With W in µm and x in mm, dW/dx is in mrad.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from vrtorch.errors import ArgumentError, OpticsError, check_finite, check_range
from vrtorch.optics.chromatic import DEFAULT_DISPLAY, focus_wavelength_nm, lca_diopters
from vrtorch.optics.monomials import MAX_ORDER, scaled_coefficients
from vrtorch.optics.zernike import (
    ansi_to_nm,
    nm_to_ansi,
    noll_to_nm,
    num_terms,
    zernike_basis,
    zernike_sum,
)

__all__ = ["Wavefront", "Refraction", "MAX_PUPIL_MM", "focus_proximity", "rescale_pupil"]

MAX_PUPIL_MM = 1000.0  # an aperture, eye or camera lens; eye configs check the human range
MAX_COEFFICIENT_UM = 1000.0  # beyond this a coefficient is a units mistake (mm for µm?)
MAX_REFRACTION_D = 100.0  # largest |sphere| or |cylinder| of a refraction
SQRT3, SQRT5, SQRT6, SQRT7 = (math.sqrt(k) for k in (3, 5, 6, 7))


@dataclass(frozen=True)
class Refraction:
    """A spherocylindrical refraction with its Thibos power vector (all in diopters).

    ``axis`` is in degrees in [0, 180). ``method`` says how it was computed:
    ``"paraxial"`` (from c_2^0 only, the usual) or ``"higher_order"``
    (Thibos 2004: M also from c_4^0 and c_6^0).
    """

    sphere: float
    cylinder: float
    axis: float
    M: float
    J0: float
    J45: float
    method: str = "paraxial"

    @classmethod
    def from_power_vector(cls, M: float, J0: float, J45: float, method: str = "paraxial"):
        J = math.hypot(J0, J45)
        axis = math.degrees(math.atan2(J45, J0) / 2) % 180.0 if J > 0 else 0.0
        return cls(M + J, -2 * J + 0.0, axis, M, J0, J45, method)  # + 0.0: no '-0.00'

    def __str__(self) -> str:
        return f"{self.sphere:+.2f} / {self.cylinder:+.2f} x {self.axis:.0f}"


def focus_proximity(distance_m: float, name: str = "focus_m") -> float:
    """Proximity ``1 / distance_m`` (diopters; 0 for ``inf``) of a distance in
    metres, after checking it lies in (0, inf]: zero, negative and NaN distances
    are an ``ArgumentError`` naming ``name`` and the valid range."""
    return 1.0 / check_range(name, distance_m, 0.0, math.inf, "m (inf for infinity)",
                             error=ArgumentError, low_open=True)


def _pupil(name: str, value: float) -> float:
    return check_range(name, value, 0.0, MAX_PUPIL_MM, "mm", low_open=True)


def _projected_rescale(coefficients: Tensor, N: int, e: float) -> Tensor:
    """Coefficients of ``W(e x, e y)`` by projection on a quadrature exact for
    the products of two order-N terms (see ``Wavefront.rescale``)."""
    dtype, device = coefficients.dtype, coefficients.device
    # rho-integrand R_a R_b rho has degree <= 2N + 1: N + 1 Gauss nodes are exact.
    nodes, weights = np.polynomial.legendre.leggauss(N + 1)
    rho = torch.as_tensor((nodes + 1) / 2, dtype=dtype, device=device)
    w_rho = torch.as_tensor(weights / 2, dtype=dtype, device=device) * rho
    n_theta = 2 * N + 2  # exact for trigonometric polynomials of degree <= 2N + 1
    theta = torch.arange(n_theta, dtype=dtype, device=device) * (2 * math.pi / n_theta)
    R, T = torch.meshgrid(rho, theta, indexing="ij")
    x, y = R * torch.cos(T), R * torch.sin(T)
    Z = zernike_basis(N, x, y)  # (J, K, n_theta)
    W_scaled = zernike_sum(coefficients, e * x, e * y)
    w = w_rho[:, None] * (2 * math.pi / n_theta) / math.pi  # disk mean: (1/pi) int rho drho dtheta
    return torch.einsum("jkt,kt->j", Z, W_scaled * w)


def rescale_pupil(measured_mm: float, pupil_mm: float) -> float:
    """``pupil_mm`` checked as a pupil that coefficients measured over
    ``measured_mm`` can be rescaled to (at most that: they do not extrapolate)."""
    new = _pupil("pupil_mm", pupil_mm)
    if new > measured_mm * (1 + 1e-12):
        raise OpticsError(
            f"rescale: the coefficients were measured over a {measured_mm:g} mm pupil; "
            f"cannot extrapolate to {new:g} mm (expected pupil_mm <= {measured_mm:g})")
    return new


@dataclass(frozen=True, eq=False)
class Wavefront:
    """Zernike wavefront error of an eye, immutable.

    Attributes:
        coefficients: (J,) tensor, µm, OSA/ANSI order (j = 0 is piston); its
            dtype and device are those of every computation with it.
        pupil_mm: pupil diameter the coefficients refer to, mm.
        wavelength_nm: reference wavelength of the coefficients, nm.

    >>> eye = Wavefront.from_refraction(-3.0, 0.0, 0.0, pupil_mm=5.0)
    >>> round(eye.coefficient(2, 0), 3)
    2.706
    >>> print(eye.refraction())
    -3.00 / +0.00 x 0
    """

    coefficients: Tensor
    pupil_mm: float
    wavelength_nm: float = 555.0

    def __post_init__(self):
        c = torch.as_tensor(self.coefficients)
        if not c.is_floating_point():
            c = c.to(torch.float64)
        if c.ndim != 1 or c.numel() == 0:
            raise OpticsError(f"coefficients: expected a non-empty 1-D list, got shape {tuple(c.shape)}")
        check_finite("Zernike coefficients", c)
        big = c.abs().max()
        if big > MAX_COEFFICIENT_UM:
            raise OpticsError(f"Zernike coefficients: expected |c| <= {MAX_COEFFICIENT_UM:g} µm, "
                              f"got {float(big):g} µm (millimetres given as micrometres?)")
        # Pad to a whole radial order so that max_order is well defined.
        order = 0
        while num_terms(order) < c.numel():
            order += 1
        c = torch.cat([c, c.new_zeros(num_terms(order) - c.numel())]).clone()
        object.__setattr__(self, "coefficients", c)
        object.__setattr__(self, "pupil_mm", _pupil("pupil_mm", self.pupil_mm))
        object.__setattr__(self, "wavelength_nm",
                           check_range("wavelength_nm", self.wavelength_nm, 300.0, 1100.0, "nm"))

    # ----------------------------------------------------------------- constructors
    @classmethod
    def from_zernike(cls, terms: Mapping[tuple[int, int], float], *, pupil_mm: float,
                     wavelength_nm: float = 555.0, dtype=torch.float64, device=None) -> Wavefront:
        """From ``{(n, m): coefficient_um}``."""
        if not terms:
            return cls(torch.zeros(1, dtype=dtype, device=device), pupil_mm, wavelength_nm)
        idx = {nm_to_ansi(n, m): float(v) for (n, m), v in terms.items()}
        c = torch.zeros(max(idx) + 1, dtype=dtype, device=device)
        for j, v in idx.items():
            c[j] = v
        return cls(c, pupil_mm, wavelength_nm)

    @classmethod
    def from_osa(cls, coefficients: Sequence[float], *, pupil_mm: float,
                 wavelength_nm: float = 555.0, dtype=torch.float64, device=None) -> Wavefront:
        """From a list in OSA/ANSI order starting at j = 0 (piston)."""
        return cls(torch.as_tensor(coefficients, dtype=dtype, device=device), pupil_mm, wavelength_nm)

    @classmethod
    def from_noll(cls, coefficients: Sequence[float], *, pupil_mm: float,
                  wavelength_nm: float = 555.0, dtype=torch.float64, device=None) -> Wavefront:
        """From a list in Noll order starting at Noll j = 1 (piston)."""
        if len(coefficients) == 0:  # as from_osa: a list of no terms is a mistake, not a flat eye
            raise OpticsError("coefficients: expected a non-empty 1-D list, got shape (0,)")
        terms = {noll_to_nm(j + 1): v for j, v in enumerate(coefficients)}
        return cls.from_zernike(terms, pupil_mm=pupil_mm, wavelength_nm=wavelength_nm,
                                dtype=dtype, device=device)

    @classmethod
    def from_refraction(cls, sphere: float, cylinder: float = 0.0, axis: float = 0.0, *,
                        pupil_mm: float, wavelength_nm: float = 555.0,
                        dtype=torch.float64, device=None) -> Wavefront:
        """From a spectacle refraction (diopters, minus cylinder, axis in degrees).

        Uses PHYSICS.md: ``M = S + C/2``, ``J0 = -(C/2) cos 2a``, ``J45 = -(C/2) sin 2a``,
        ``c_2^0 = -M r^2 / (4 sqrt 3)``, ``c_2^{+-2} = -J r^2 / (2 sqrt 6)``.
        """
        for name, v in (("sphere", sphere), ("cylinder", cylinder)):
            check_range(name, v, -MAX_REFRACTION_D, MAX_REFRACTION_D, "D")
        check_range("axis", axis, -360.0, 360.0, "degrees")
        r2 = (_pupil("pupil_mm", pupil_mm) / 2) ** 2
        a = math.radians(axis)
        M = sphere + cylinder / 2
        J0, J45 = -(cylinder / 2) * math.cos(2 * a), -(cylinder / 2) * math.sin(2 * a)
        return cls.from_zernike(
            {(2, 0): -M * r2 / (4 * SQRT3), (2, 2): -J0 * r2 / (2 * SQRT6),
             (2, -2): -J45 * r2 / (2 * SQRT6)},
            pupil_mm=pupil_mm, wavelength_nm=wavelength_nm, dtype=dtype, device=device)

    # ----------------------------------------------------------------- properties
    @property
    def max_order(self) -> int:
        return ansi_to_nm(self.coefficients.numel() - 1)[0]

    @property
    def radius_mm(self) -> float:
        return self.pupil_mm / 2

    @property
    def dtype(self) -> torch.dtype:
        return self.coefficients.dtype

    @property
    def device(self) -> torch.device:
        return self.coefficients.device

    def to(self, dtype=None, device=None) -> Wavefront:
        """Copy with coefficients in another dtype and/or on another device."""
        return Wavefront(self.coefficients.to(dtype=dtype, device=device), self.pupil_mm,
                         self.wavelength_nm)

    def coefficient(self, n: int, m: int) -> float:
        """Coefficient of Z_n^m in µm (0 if the expansion stops below order n)."""
        j = nm_to_ansi(n, m)
        return float(self.coefficients[j]) if j < self.coefficients.numel() else 0.0

    def terms(self) -> dict[tuple[int, int], float]:
        """Non-zero coefficients as ``{(n, m): µm}``."""
        return {ansi_to_nm(j): float(v) for j, v in enumerate(self.coefficients.tolist()) if v != 0.0}

    # ----------------------------------------------------------------- optics
    def refraction(self, *, higher_order: bool = False) -> Refraction:
        """Equivalent refraction (sphere, cylinder, axis, M, J0, J45) in diopters.

        ``higher_order=False`` uses c_2 only; ``True`` uses Thibos 2004,
        ``M = (-4 sqrt3 c_2^0 + 12 sqrt5 c_4^0 - 24 sqrt7 c_6^0) / r^2``.
        """
        r2 = self.radius_mm ** 2
        c20 = self.coefficient(2, 0)
        M = -4 * SQRT3 * c20 / r2
        if higher_order:
            M = (-4 * SQRT3 * c20 + 12 * SQRT5 * self.coefficient(4, 0)
                 - 24 * SQRT7 * self.coefficient(6, 0)) / r2
        J0 = -2 * SQRT6 * self.coefficient(2, 2) / r2
        J45 = -2 * SQRT6 * self.coefficient(2, -2) / r2
        return Refraction.from_power_vector(M, J0, J45,
                                            "higher_order" if higher_order else "paraxial")

    def with_defocus(self, diopters: float) -> Wavefront:
        """Copy with ``diopters`` added to the spherical equivalent M
        (``c_2^0 -= diopters r^2 / (4 sqrt 3)``). Viewing proximity P with
        accommodation A is ``with_defocus(P - A)`` (PHYSICS.md)."""
        c = self.coefficients.clone()
        if c.numel() < num_terms(2):
            c = torch.cat([c, c.new_zeros(num_terms(2) - c.numel())])
        c[nm_to_ansi(2, 0)] -= diopters * self.radius_mm ** 2 / (4 * SQRT3)
        return Wavefront(c, self.pupil_mm, self.wavelength_nm)

    def chromatic_shift(self, channels: str = "mono", wavelengths_nm=None,
                        display: str = DEFAULT_DISPLAY) -> float:
        """``R(lambda_f) - R(lambda_ref)`` in diopters: what the eye's longitudinal
        chromatic aberration adds to its refraction M at the rendered wavelength of
        best focus ``lambda_f`` (``focus_wavelength_nm``; arguments as
        ``psf_stack``'s) against the coefficients' reference wavelength.

        >>> round(Wavefront.from_zernike({}, pupil_mm=5.0, wavelength_nm=840).chromatic_shift(), 3)
        -0.846
        """
        return lca_diopters(focus_wavelength_nm(channels, wavelengths_nm, display)) \
            - lca_diopters(self.wavelength_nm)

    def accommodation_for(self, focus_m: float, amplitude_d: float | None = None, *,
                          channels: str = "mono", wavelengths_nm=None,
                          display: str = DEFAULT_DISPLAY) -> tuple[float, str]:
        """Accommodation (D) that focuses the eye on ``focus_m`` metres (``inf``
        allowed) at the wavelength that is rendered, limited to ``[0, amplitude_d]``,
        and a note saying when the eye could not reach it ('' otherwise).

        ``A = 1 / d + M + R(lambda_f) - R(lambda_ref)`` (PHYSICS.md, "Focus and
        wavelength"): M is the refraction at the coefficients' reference
        wavelength and ``chromatic_shift`` moves it to the rendered one;
        ``channels``, ``wavelengths_nm`` and ``display`` say what is rendered,
        as for ``psf_stack`` (default: mono at 555 nm).

        >>> eye = Wavefront.from_zernike({}, pupil_mm=5.0, wavelength_nm=840)
        >>> round(eye.accommodation_for(0.5)[0], 3)  # 2 D minus 0.846 D of LCA
        1.154
        """
        want = (focus_proximity(focus_m) + self.refraction().M
                + self.chromatic_shift(channels, wavelengths_nm, display))
        top = math.inf if amplitude_d is None else amplitude_d
        got = min(max(want, 0.0), top)
        if got == want:
            return got, ""
        reason = "beyond the far point" if want < 0 else f"needs {want:.2f} D, amplitude {top:.2f} D"
        return got, f"cannot focus {focus_m:g} m ({reason}); accommodating {got:.2f} D"

    def rescale(self, pupil_mm: float) -> Wavefront:
        """Coefficients for a smaller (or equal) pupil, exactly.

        ``W(e rho, theta)`` with ``e = pupil_mm / self.pupil_mm`` is a
        polynomial of the same order. Up to ``MAX_ORDER`` its coefficients come
        from the monomials (``scaled_coefficients``: one small linear solve);
        above, from a Gauss-Legendre x uniform-angle quadrature that integrates
        polynomials of twice the expansion's order exactly, projected onto the
        same basis. The two agree to rounding times the monomials' condition
        number (3e-15 of the coefficients at order 7; tests/optics/test_wavefront.py).
        A larger pupil is an error: coefficients do not extrapolate.
        """
        new = rescale_pupil(self.pupil_mm, pupil_mm)
        e = new / self.pupil_mm
        if self.max_order <= MAX_ORDER:
            c = scaled_coefficients(self.coefficients, e).to(self.dtype)
        else:
            c = _projected_rescale(self.coefficients, self.max_order, e)
        return Wavefront(c, new, self.wavelength_nm)

    def evaluate(self, x_mm, y_mm) -> Tensor:
        """Wavefront error W in µm at pupil points (mm; x right, y up);
        NaN outside the pupil. Output shape is the broadcast shape of x, y."""
        x, y, inside = self._unit(x_mm, y_mm)
        return torch.where(inside, zernike_sum(self.coefficients, x, y), torch.nan)

    def gradient(self, x_mm, y_mm) -> tuple[Tensor, Tensor]:
        """``(dW/dx, dW/dy)`` in mrad at pupil points (mm); NaN outside the pupil.
        This is the ray deviation ``u = grad W`` of PHYSICS.md."""
        x, y, inside = self._unit(x_mm, y_mm)
        _, gx, gy = zernike_sum(self.coefficients, x, y, grad=True)
        scale = 1.0 / self.radius_mm
        return torch.where(inside, gx * scale, torch.nan), torch.where(inside, gy * scale, torch.nan)

    def rms(self, min_order: int = 0) -> float:
        """Root-mean-square over the pupil of the terms of order >= ``min_order``, µm
        (unit-RMS basis: ``sqrt(sum c_j^2)``). Piston counts only for min_order = 0;
        ``rms(2)`` is the usual total RMS without tilt, ``rms(3)`` the higher-order RMS."""
        orders = torch.tensor([ansi_to_nm(j)[0] for j in range(self.coefficients.numel())],
                              device=self.device)
        return float(self.coefficients[orders >= min_order].square().sum().sqrt())

    def rms_by_order(self) -> dict[int, float]:
        """RMS (µm) of each radial order n = 0..max_order."""
        return {n: float(self.coefficients[num_terms(n - 1) if n else 0:num_terms(n)].square().sum().sqrt())
                for n in range(self.max_order + 1)}

    def _unit(self, x_mm, y_mm):
        x = torch.as_tensor(x_mm, dtype=self.dtype, device=self.device)
        y = torch.as_tensor(y_mm, dtype=self.dtype, device=self.device)
        x, y = torch.broadcast_tensors(x / self.radius_mm, y / self.radius_mm)
        # Points exactly on the rim must count as inside in float32 too.
        return x, y, x.square() + y.square() <= 1 + 8 * torch.finfo(self.dtype).eps

    def __repr__(self) -> str:
        terms = ", ".join(f"({n},{m}): {v:+.4f}" for (n, m), v in self.terms().items())
        return f"Wavefront(pupil_mm={self.pupil_mm:g}, wavelength_nm={self.wavelength_nm:g}, {{{terms}}})"
