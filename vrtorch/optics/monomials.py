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

import numpy as np
import torch
from torch import Tensor

from vrtorch.errors import OpticsError
from vrtorch.optics.zernike import ansi_to_nm, num_terms

__all__ = ["MAX_ORDER", "zernike_to_monomials", "MonomialGradient", "powers", "scaled_coefficients"]

MAX_ORDER = 10  # float64 gradients within ~1e-12 of the recursion up to here (test)


def _monomials(degree: int) -> list[tuple[int, int]]:
    return [(a, t - a) for t in range(degree + 1) for a in range(t, -1, -1)]


def zernike_to_monomials(max_order: int) -> Tensor:
    """(J, P) float64: row j holds Z_j (OSA/ANSI order, J = num_terms(max_order))
    in the monomials ``x^a y^b``, a + b <= max_order, ordered by total degree
    (so P = J: the matrix is square and invertible).

    Z_n^m = norm * R_n^k(rho) * (cos or sin)(k theta), k = |m|, with
    ``R = sum_s c_s rho^(n - 2s)``, ``c_s = (-1)^s (n-s)! / (s! ((n+k)/2-s)! ((n-k)/2-s)!)``,
    ``rho^(n-2s-k) = (x^2 + y^2)^q = sum_i C(q, i) x^(2i) y^(2q-2i)`` and
    ``rho^k (cos, sin)(k theta) = Re, Im (x + i y)^k = sum_t C(k, t) i^t x^(k-t) y^t``
    (even t for cosines, odd for sines). Every term (j, s, i, t) at once, in
    exact integer arithmetic, then the norm; int64 holds 20! but not 21!."""
    N = max_order
    if not 0 <= N <= 20:
        raise OpticsError(f"max_order: expected 0..20 (exact in int64), got {N}")
    J = num_terms(N)
    nm = np.array([ansi_to_nm(j) for j in range(J)]).reshape(J, 2)
    fact = np.array([math.factorial(v) for v in range(N + 1)], dtype=np.int64)
    comb = np.array([[math.comb(u, v) for v in range(N + 1)] for u in range(N + 1)], dtype=np.int64)
    n, m = nm[:, 0, None, None, None], nm[:, 1, None, None, None]
    k = np.abs(m)
    s = np.arange(N // 2 + 1)[None, :, None, None]
    i = np.arange(N // 2 + 1)[None, None, :, None]
    t = np.arange(N + 1)[None, None, None, :]
    q = (n - 2 * s - k) // 2
    j, s, i, t = np.nonzero((2 * s <= n - k) & (i <= q) & (t <= k) & ((t % 2 == 0) == (m >= 0)))
    n, m = nm[j, 0], nm[j, 1]
    k = np.abs(m)
    q = (n - 2 * s - k) // 2
    c = (-1) ** s * fact[n - s] // (fact[s] * fact[(n + k) // 2 - s] * fact[(n - k) // 2 - s])
    coefficient = c * comb[q, i] * comb[k, t] * (-1) ** (t // 2)
    a, b = 2 * i + k - t, 2 * (q - i) + t
    degree = a + b
    M = np.zeros((J, J), dtype=np.int64)
    np.add.at(M, (j, degree * (degree + 1) // 2 + degree - a), coefficient)  # column of x^a y^b
    norm = np.sqrt(2 * (nm[:, 0] + 1) / (1 + (nm[:, 1] == 0)))
    return torch.from_numpy(M * norm[:, None])


def scaled_coefficients(coefficients: Tensor, e: float) -> Tensor:
    """Zernike coefficients of ``W(e x, e y)`` (the same order; float64): in the
    monomials ``x^a y^b`` scaling multiplies each by ``e^(a + b)``, and the
    square Zernike-to-monomial matrix takes them back. Exact to rounding up to
    ``MAX_ORDER`` (its condition number is 1.2e3 at order 7, 3.3e4 at 10)."""
    N = ansi_to_nm(coefficients.numel() - 1)[0]
    if N > MAX_ORDER:
        raise OpticsError(f"coefficients: order {N} above MAX_ORDER {MAX_ORDER}")
    M = zernike_to_monomials(N).to(coefficients.device)
    degree = torch.tensor([a + b for a, b in _monomials(N)], dtype=torch.float64, device=M.device)
    scaled = (coefficients.to(torch.float64) @ M) * e ** degree
    return torch.linalg.solve(M.T, scaled)  # c' M = scaled


class MonomialGradient:
    """``grad W`` of ``W = sum_j c_j Z_j`` as two polynomials: built once from the
    coefficients (differentiable in them), then evaluated at any number of
    unit-disk points, in float64 (callers cast). Order <= ``MAX_ORDER``."""

    def __init__(self, coefficients: Tensor):
        N = ansi_to_nm(coefficients.numel() - 1)[0]
        if N > MAX_ORDER:
            raise OpticsError(f"coefficients: order {N} above MAX_ORDER {MAX_ORDER} (use zernike_sum)")
        self.order = N
        c = coefficients.to(torch.float64)
        mono = c @ zernike_to_monomials(N).to(c.device)  # (P,) coefficients of x^a y^b in W
        a, b = torch.tensor(_monomials(N), device=c.device).reshape(-1, 2).T
        # d/dx x^a y^b = a x^(a-1) y^b, d/dy = b x^a y^(b-1) (the constant drops out),
        # on a grid: grid[axis, i, j] multiplies x^i y^j.
        d = max(N - 1, 0)
        dx, dy = a > 0, b > 0
        grid = torch.zeros(2, d + 1, d + 1, dtype=torch.float64, device=c.device)
        grid = grid.index_put((torch.zeros_like(a[dx]), a[dx] - 1, b[dx]), mono[dx] * a[dx])
        self.grid = grid.index_put((torch.ones_like(b[dy]), a[dy], b[dy] - 1), mono[dy] * b[dy])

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
