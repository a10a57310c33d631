"""Built-in procedural scenes with exact depth.

Each scene is seen by a pinhole camera at the eye; every object is a planar
rectangle facing the viewer at a designed distance, so the depth map is exact
(see ``vrtorch.scenes.canvas`` for the projection and anti-aliasing). Images
are linear light in [0, 1], depth in metres with ``inf`` at infinity.

>>> scene = get_scene("room", width=320, height=180)
>>> tuple(scene.image.shape), tuple(scene.depth_m.shape), scene.fov_deg
((1, 3, 180, 320), (1, 1, 180, 320), 60.0)
>>> float(scene.depth_m.max()), round(float(scene.depth_m.min()), 2)
(inf, 0.3)
"""
from __future__ import annotations

from collections.abc import Callable

from vrtorch.errors import ArgumentError, check_range
from vrtorch.scenes.canvas import ChartRow, Scene, SceneObject
from vrtorch.scenes.chart import MIN_LETTER_PX, TUMBLING_E_FOV_DEG, tumbling_e_scene
from vrtorch.scenes.dof import FOV_DEG as DOF_FOV_DEG
from vrtorch.scenes.dof import dof_scene
from vrtorch.scenes.layered import LAYERED_SCENES, LayeredScene, Plane, layered_scene, with_margin
from vrtorch.scenes.glyphs import (
    SLOAN_LETTERS,
    TUMBLING_E_ORIENTATIONS,
    font_glyph,
    sloan_letter,
    text_bitmap,
    tumbling_e,
)
from vrtorch.scenes.room import FOV_DEG as ROOM_FOV_DEG
from vrtorch.scenes.room import room_layers, room_scene

__all__ = [
    "Scene",
    "SceneObject",
    "ChartRow",
    "SCENES",
    "MIN_SIZE_PX",
    "MAX_SIZE_PX",
    "MAX_FOV_DEG",
    "MIN_LETTER_PX",
    "SLOAN_LETTERS",
    "TUMBLING_E_ORIENTATIONS",
    "scene_names",
    "get_scene",
    "default_size",
    "default_fov_deg",
    "sloan_letter",
    "tumbling_e",
    "font_glyph",
    "text_bitmap",
    "Plane",
    "room_planes",
    "LayeredScene",
    "LAYERED_SCENES",
    "layered_scene",
]

MIN_SIZE_PX = 64
MAX_SIZE_PX = 8192
MAX_FOV_DEG = 179.0  # widest horizontal field, degrees (render's bound on any scene)

# name -> (builder(width, height, fov_deg), default (width, height), default fov_deg)
_REGISTRY: dict[str, tuple[Callable[[int, int, float], Scene], tuple[int, int], float]] = {
    "room": (room_scene, (960, 540), ROOM_FOV_DEG),
    "dof": (dof_scene, (960, 640), DOF_FOV_DEG),
    "tumbling-e": (tumbling_e_scene, (960, 720), TUMBLING_E_FOV_DEG),
}

SCENES: tuple[str, ...] = tuple(_REGISTRY)
"""Names of the built-in scenes."""


def scene_names() -> tuple[str, ...]:
    """Names of the built-in scenes, for ``get_scene``."""
    return SCENES


def default_size(name: str) -> tuple[int, int]:
    """Default ``(width, height)`` of scene ``name``, pixels."""
    return _lookup(name)[1]


def default_fov_deg(name: str) -> float:
    """Default horizontal field of view of scene ``name``, degrees: room 60,
    dof 39.6 (a 50 mm lens on a 36 mm sensor), tumbling-e 16."""
    return _lookup(name)[2]


def _lookup(name: str):
    if name not in _REGISTRY:
        raise ArgumentError(f"scene: expected one of {', '.join(SCENES)}, got {name!r}")
    return _REGISTRY[name]


def _check_size(key: str, value) -> int:
    ok = (isinstance(value, int) and not isinstance(value, bool)
          and MIN_SIZE_PX <= value <= MAX_SIZE_PX)
    if not ok:
        raise ArgumentError(f"scene {key}: expected an integer in [{MIN_SIZE_PX}, {MAX_SIZE_PX}] "
                          f"pixels, got {value!r}")
    return value


def get_scene(name: str, *, width: int | None = None, height: int | None = None,
              fov_deg: float | None = None) -> Scene:
    """Render the built-in scene ``name``.

    Args:
        name: one of ``scene_names()``.
        width, height: image size, pixels, each in [``MIN_SIZE_PX``,
            ``MAX_SIZE_PX``]. Left out, they take the scene's default; given
            one alone, the other follows the default aspect ratio.
        fov_deg: horizontal field of view, degrees, in (0, ``MAX_FOV_DEG``];
            left out, the scene's default (``default_fov_deg``). Objects keep
            their places and sizes in the world, so a narrower field sees
            less of the scene; the pixel pitch is ``2 tan(fov / 2) / width``.

    Returns:
        A ``Scene``: image ``(1, 3, H, W)`` float32 linear light in [0, 1],
        depth ``(1, 1, H, W)`` float32 metres (``inf`` at infinity).

    Raises:
        ArgumentError: unknown name (the message lists the valid ones), or a size
            or field of view outside the valid range.
    """
    builder, (w0, h0), fov0 = _lookup(name)
    if width is None and height is None:
        width, height = w0, h0
    elif height is None:
        width = _check_size("width", width)
        height = max(MIN_SIZE_PX, round(width * h0 / w0))
    elif width is None:
        height = _check_size("height", height)
        width = max(MIN_SIZE_PX, round(height * w0 / h0))
    fov = fov0 if fov_deg is None else _check_fov(fov_deg)
    return builder(_check_size("width", width), _check_size("height", height), fov)


def _check_fov(fov_deg) -> float:
    return check_range("scene fov_deg", fov_deg, 0.0, MAX_FOV_DEG, "degrees", error=ArgumentError,
                       low_open=True)


def room_planes(width: int, height: int, fov_deg: float = ROOM_FOV_DEG, *,
                margin_px: int = 0) -> tuple[Plane, ...]:
    """The room as its planes, one per distance, far first, each with what
    nearer objects hide of it (the wall behind the sideboard, the table under
    the page and the phone, the landscape behind the wall): a scene with the
    room's pinhole view whose truth (``render_planes_reference``) is known at
    depth edges too, not only where the view shows everything.

    Args:
        width, height: frame size, pixels, each in [``MIN_SIZE_PX``, ``MAX_SIZE_PX``].
        fov_deg: horizontal field of view, degrees, in (0, ``MAX_FOV_DEG``].
        margin_px: texture margin beyond the frame, by reflection (``with_margin``).
    """
    return with_margin(room_layers(_check_size("width", width), _check_size("height", height),
                                   _check_fov(fov_deg)), margin_px)
