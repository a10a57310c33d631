"""Scenes from anywhere: a built-in name, a scene YAML, or an image with a depth map."""
from __future__ import annotations

import os
from pathlib import Path

from vrtorch.config.loading import _load_yaml_with_lines, parse_model
from vrtorch.config.schema import SceneConfig
from vrtorch.errors import ConfigError
from vrtorch.scenes import Scene, get_scene

__all__ = ["load_scene"]

BUILTIN = "builtin:"


def load_scene(spec: str | os.PathLike, *, depth: str | os.PathLike | None = None,
               fov_deg: float | None = None, depth_kind: str = "metres",
               depth_scale_m: float | None = None, width: int | None = None,
               height: int | None = None) -> Scene:
    """A scene to render.

    ``spec`` is ``builtin:NAME`` (procedural, exact depth; ``width``/``height``
    set its size, ``fov_deg`` its field of view, default the scene's), a scene
    ``.yaml`` (image, depth and field of view, paths relative to the file), or
    an image file, which then needs ``depth`` (a depth map file) and ``fov_deg``.

    >>> load_scene("builtin:room", width=160).image.shape
    torch.Size([1, 3, 90, 160])
    """
    from vrtorch.io.depth import read_depth
    from vrtorch.io.images import read_image

    spec_s = str(spec)
    if spec_s.startswith(BUILTIN):
        return get_scene(spec_s[len(BUILTIN):], width=width, height=height, fov_deg=fov_deg)
    path = Path(spec)
    if path.suffix.lower() in (".yaml", ".yml"):
        data, lines = _load_yaml_with_lines(path)
        cfg = parse_model(SceneConfig, data, path, lines=lines)
        base = path.parent
        image_path, depth_path = base / cfg.image, base / cfg.depth.path
        depth_kind, depth_scale_m, channel = cfg.depth.kind, cfg.depth.scale_m, cfg.depth.channel
        name, description, fov_deg = cfg.name, cfg.description, cfg.fov_deg
    else:
        if depth is None or fov_deg is None:
            raise ConfigError(f"{path}: an image scene needs a depth map (--depth) and a field of "
                              f"view (--fov-deg); got depth={depth!r}, fov_deg={fov_deg!r}")
        image_path, depth_path, channel = path, Path(depth), None
        name, description = path.stem, f"{path.name} with depth {Path(depth).name}"
    image = read_image(image_path, finite=True)  # a NaN found here can name its file
    depth_m = read_depth(depth_path, channel=channel, scale_m=depth_scale_m, kind=depth_kind)
    colour = [c for c in range(image.pixels.shape[0]) if c != image.alpha]
    pixels = image.pixels[colour]
    if pixels.shape[-2:] != depth_m.shape[-2:]:
        raise ConfigError(f"{depth_path}: expected a depth map of {tuple(pixels.shape[-2:])} pixels "
                          f"(the size of {image_path}), got {tuple(depth_m.shape[-2:])}")
    return Scene(name=name, image=pixels[None], depth_m=depth_m[None], fov_deg=float(fov_deg),
                 description=description, source_bits=image.bits)
