"""Zernike expansions as polynomials in x and y, for fast gradients at many points.

A wavefront of radial order N is a polynomial of degree N in the unit-disk
coordinates, so its gradient is two polynomials of degree N - 1: one small
matrix product over the monomials ``x^a y^b`` instead of the radial
recursion, trigonometry and ``atan2`` per term. The conversion is exact
(integer arithmetic); its float64 evaluation loses accuracy as the monomial
coefficients grow with N, so it is used up to ``MAX_ORDER`` only (the ray
trace; ``tests/optics/test_monomials.py`` bounds the difference).
"""
from __future__ import annotations

import math

import torch
from torch import Tensor

from vrtorch.errors import OpticsError
from vrtorch.optics.zernike import ansi_to_nm, num_terms

__all__ = ["MAX_ORDER", "zernike_to_monomials", "MonomialGradient", "powers"]

MAX_ORDER = 10  # float64 gradients within ~1e-12 of the recursion up to here (test)


def _poly_mul(p: dict, q: dict) -> dict:
    out: dict = {}
    for (a, b), u in p.items():
        for (c, d), v in q.items():
            out[(a + c, b + d)] = out.get((a + c, b + d), 0) + u * v
    return out


def _zernike_poly(n: int, m: int) -> dict:
    """The radial-times-angular part of Z_n^m (without its normalisation) as
    ``{(a, b): integer coefficient of x^a y^b}``: exact, the radial
    coefficients being integers."""
    k = abs(m)
    # Re / Im of (x + i y)^k: sum_j C(k, j) x^(k-j) (i y)^j.
    trig = {(k - j, j): (-1) ** (j // 2) * math.comb(k, j)
            for j in range(k + 1) if (j % 2 == 0) == (m >= 0)}  # real parts for cosine, imaginary for sine
    out: dict = {}
    rho2 = {(2, 0): 1, (0, 2): 1}
    for s in range((n - k) // 2 + 1):
        c = ((-1) ** s * math.factorial(n - s)
             // (math.factorial(s) * math.factorial((n + k) // 2 - s) * math.factorial((n - k) // 2 - s)))
        term = {(0, 0): c}
        for _ in range((n - 2 * s - k) // 2):  # rho^(n - 2s - k) = (x^2 + y^2)^j
            term = _poly_mul(term, rho2)
        for key, v in _poly_mul(term, trig).items():
            out[key] = out.get(key, 0) + v
    return {key: v for key, v in out.items() if v != 0}


def _monomials(degree: int) -> list[tuple[int, int]]:
    return [(a, t - a) for t in range(degree + 1) for a in range(t, -1, -1)]


def zernike_to_monomials(max_order: int) -> Tensor:
    """(J, P) float64: row j holds Z_j (OSA/ANSI order, J = num_terms(max_order))
    in the monomials ``x^a y^b``, a + b <= max_order, ordered by total degree."""
    mono = _monomials(max_order)
    col = {key: i for i, key in enumerate(mono)}
    rows = []
    for j in range(num_terms(max_order)):
        n, m = ansi_to_nm(j)
        norm = math.sqrt(2 * (n + 1) / (1 + (m == 0)))
        row = [0.0] * len(mono)
        for key, v in _zernike_poly(n, m).items():
            row[col[key]] = v * norm
        rows.append(row)
    return torch.tensor(rows, dtype=torch.float64)


class MonomialGradient:
    """``grad W`` of ``W = sum_j c_j Z_j`` as two polynomials: built once from the
    coefficients (differentiable in them), then evaluated at any number of
    unit-disk points, in float64 (callers cast). Order <= ``MAX_ORDER``."""

    def __init__(self, coefficients: Tensor):
        N = ansi_to_nm(coefficients.numel() - 1)[0]
        if N > MAX_ORDER:
            raise OpticsError(f"coefficients: order {N} above MAX_ORDER {MAX_ORDER} (use zernike_sum)")
        self.order = N
        self.terms = _monomials(max(N - 1, 0))  # x^a y^b of the gradient
        c = coefficients.to(torch.float64)
        mono = c @ zernike_to_monomials(N).to(c.device)  # (P,) coefficients of x^a y^b in W
        row = {key: i for i, key in enumerate(self.terms)}
        # d/dx x^a y^b = a x^(a-1) y^b, d/dy = b x^a y^(b-1); the constant drops out.
        parts = [[], []]
        for i, (a, b) in enumerate(_monomials(N)):
            for axis, (power, key) in enumerate(((a, (a - 1, b)), (b, (a, b - 1)))):
                if power:
                    parts[axis].append((row[key], i, power))
        matrix = torch.zeros(2, len(self.terms), dtype=torch.float64, device=c.device)
        for axis, entries in enumerate(parts):
            if entries:
                rows, cols, exponents = (list(t) for t in zip(*entries))
                matrix = matrix.index_put(
                    (torch.full((len(rows),), axis, device=c.device), torch.tensor(rows, device=c.device)),
                    mono[cols] * torch.tensor(exponents, dtype=torch.float64, device=c.device),
                    accumulate=True)
        # The same coefficients on a grid: grid[axis, a, b] multiplies x^a y^b.
        d = max(N - 1, 0)
        a_idx = torch.tensor([a for a, _ in self.terms], device=c.device)
        b_idx = torch.tensor([b for _, b in self.terms], device=c.device)
        self.grid = torch.zeros(2, d + 1, d + 1, dtype=torch.float64, device=c.device).index_put(
            (torch.arange(2, device=c.device)[:, None], a_idx[None, :], b_idx[None, :]), matrix)

    def __call__(self, x: Tensor, y: Tensor) -> tuple[Tensor, Tensor]:
        x, y = torch.broadcast_tensors(x.to(torch.float64), y.to(torch.float64))
        gx, gy = self.from_powers(powers(x.reshape(-1), y.reshape(-1), self.order - 1))
        return gx.reshape(x.shape), gy.reshape(x.shape)

    def from_powers(self, table: tuple[Tensor, Tensor]) -> Tensor:
        """(2, N) gradient from ``powers`` at N points, of this or a higher
        degree: ``sum_a x^a (sum_b grid[a, b] y^b)``, two passes over
        (degree + 1) x N numbers instead of one per monomial."""
        xp, yp = table
        d = self.grid.shape[-1]
        return ((self.grid @ yp[:d]) * xp[:d]).sum(1)


def powers(x: Tensor, y: Tensor, degree: int) -> tuple[Tensor, Tensor]:
    """``(x^0..x^degree, y^0..y^degree)``, each (degree + 1, N) float64, at N
    points: what ``MonomialGradient.from_powers`` evaluates, shared by eyes of
    every order up to ``degree + 1``."""
    x, y = x.to(torch.float64), y.to(torch.float64)
    xp, yp = [torch.ones_like(x)], [torch.ones_like(y)]
    for _ in range(max(degree, 0)):
        xp.append(xp[-1] * x)
        yp.append(yp[-1] * y)
    return torch.stack(xp), torch.stack(yp)
