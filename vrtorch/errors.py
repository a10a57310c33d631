"""One error family for vrtorch.

Every error a user can provoke with bad input is a ``VrtorchError``; each
subclass also derives from the matching builtin so ``except ValueError`` and
``except OSError`` keep working. Messages read "expected X, got Y".
"""
from __future__ import annotations

import operator
from collections.abc import Sequence

__all__ = [
    "VrtorchError",
    "ArgumentError",
    "ConfigError",
    "ShapeError",
    "OpticsError",
    "ImageIOError",
    "check_shape",
    "check_choice",
    "check_finite",
    "check_range",
]


class VrtorchError(Exception):
    """Base class of all vrtorch errors."""


class ArgumentError(VrtorchError, ValueError):
    """A function was called with a bad argument; the message names the argument,
    what was expected and what was given."""


class ConfigError(VrtorchError, ValueError):
    """A configuration file is malformed; the message names the file, the line
    and the key. (Bad arguments to a function are ``ArgumentError``.)"""


class ShapeError(VrtorchError, ValueError):
    """A tensor has the wrong shape."""

    def __init__(self, name: str, expected: str, got: Sequence[int]):
        self.name, self.expected, self.got = name, expected, tuple(got)
        super().__init__(f"{name}: expected shape {expected}, got {tuple(got)}")


class OpticsError(VrtorchError, ValueError):
    """Physically meaningless optics input (NaN coefficients, zero pupil, ...)."""


class ImageIOError(VrtorchError, OSError):
    """An image could not be read or written; the message names the path and the reason."""


def check_shape(name: str, tensor, pattern: str) -> dict[str, int]:
    """Check ``tensor.shape`` against a pattern such as ``"B C H W"`` or ``"D 1 h w"``.

    Letters bind to sizes (the same letter must match the same size), digits
    must match exactly. Returns the bound sizes, e.g. ``{"B": 2, "C": 3, ...}``.
    Raises ``ShapeError`` naming ``name``, the expected pattern and the shape.
    """
    dims = pattern.split()
    shape = tuple(tensor.shape)
    expected = "(" + ", ".join(dims) + ")"
    if len(shape) != len(dims):
        raise ShapeError(name, expected, shape)
    bound: dict[str, int] = {}
    for dim, size in zip(dims, shape):
        if dim.isdigit():
            if int(dim) != size:
                raise ShapeError(name, expected, shape)
        elif bound.setdefault(dim, size) != size:
            raise ShapeError(name, expected, shape)
    return bound


def check_choice(name: str, value, choices, error: type[VrtorchError] = ArgumentError):
    """Return ``value`` if it is one of ``choices``, else raise ``error`` listing them."""
    choices = tuple(choices)
    if value not in choices:
        listed = ", ".join(repr(c) for c in choices)
        raise error(f"{name}: expected one of {listed}, got {value!r}")
    return value


def all_finite(tensor) -> bool:
    """Whether a floating-point tensor holds no NaN or infinity: its minimum and
    maximum in one pass (NaN propagates into both), many times faster than
    ``isfinite`` (which writes a mask), so the mask is only made to say where."""
    import torch

    if tensor.numel() == 0 or not tensor.is_floating_point():
        return True
    lo, hi = torch.aminmax(tensor.detach())
    return bool(torch.isfinite(lo) & torch.isfinite(hi))


def check_finite(name: str, tensor, error: type[VrtorchError] = OpticsError) -> None:
    """Raise ``error`` if ``tensor`` holds NaN or infinity, saying how many and where."""
    import torch

    tensor = torch.as_tensor(tensor)
    if all_finite(tensor):
        return
    bad = ~torch.isfinite(tensor)
    if bool(bad.any()):
        first = tuple(int(i) for i in torch.nonzero(bad)[0])
        raise error(
            f"{name}: expected finite values, got {int(bad.sum())} non-finite "
            f"(first at index {first})"
        )


def check_range(name: str, value: float, low: float, high: float, unit: str = "",
                error: type[VrtorchError] = OpticsError, low_open: bool = False) -> float:
    """Return ``float(value)`` if ``low <= value <= high`` (``low < value`` if
    ``low_open``), else raise ``error`` naming the valid range."""
    v = float(value)
    ok = (v > low if low_open else v >= low) and v <= high
    if not ok:
        bracket = "(" if low_open else "["
        raise error(f"{name}: expected a value in {bracket}{low:g}, {high:g}] {unit}".rstrip()
                    + f", got {value!r}")
    return v


def as_integer(value) -> int | None:
    """``value`` as an int if it is one (an integral float such as 31.0 too), else
    None (bools, non-integral floats, strings, None)."""
    if isinstance(value, bool):
        return None
    try:
        return operator.index(value)
    except TypeError:
        return int(value) if isinstance(value, float) and value.is_integer() else None


def check_integer(name: str, value, low: int, high: int | None = None,
                  error: type[VrtorchError] = ArgumentError) -> int:
    """Return ``value`` as an int if it is an integer in [low, high] (no upper
    bound when ``high`` is None), else raise ``error`` naming the valid range."""
    v = as_integer(value)
    if v is None or v < low or (high is not None and v > high):
        want = f"an integer >= {low}" if high is None else f"an integer in {low}..{high}"
        raise error(f"{name}: expected {want}, got {value!r}")
    return v
