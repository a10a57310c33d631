"""Where an image without a depth map is placed: a fronto-parallel plane, or a
tilted one.

A plane in front of the eye has a proximity ``P = 1 / z`` that is linear in
the image's tangent coordinates: points ``z (tx, ty, 1)`` on the plane
``n . X = h`` have ``1 / z = (n_x tx + n_y ty + n_z) / h``. So a tilted plane
is exactly a proximity ramp across the image, and that is how it is drawn:
``P0`` at the crop's centre, changing by ``span`` diopters across the crop's
width along a direction at ``angle`` (radians, from the +x axis).
"""
from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = ["plane_depth", "tilted_plane_depth"]


def plane_depth(size: int, proximity: float, dtype=torch.float32) -> Tensor:
    """(1, size, size) depth in metres of a fronto-parallel plane (``inf`` at 0 D)."""
    z = math.inf if proximity == 0 else 1 / proximity
    return torch.full((1, size, size), z, dtype=dtype)


def tilted_plane_depth(size: int, proximity: float, span: float, angle: float,
                       dtype=torch.float32) -> tuple[Tensor, float]:
    """(1, size, size) depth in metres of a plane tilted so that its proximity
    changes by ``span`` D across the crop along ``angle``, and the proximity at
    the centre. The centre's proximity is ``proximity``, raised where needed so
    that no pixel lies beyond infinity (the farthest corner is then at infinity)."""
    c, s = math.cos(angle), math.sin(angle)
    centre = max(proximity, span / 2 * (abs(c) + abs(s)))  # corners reach centre - span/2 (|c| + |s|)
    u = (torch.arange(size, dtype=torch.float64) - (size - 1) / 2) / size
    ramp = centre + span * (u[None, :] * c + u[:, None] * s)  # rows are y
    depth = 1 / ramp.clamp_min(0)  # 1 / 0 = inf: at infinity
    return depth[None].to(dtype), centre
