"""Pairs of sharp and aberrated images for training, rendered on the fly.

``AberrationDataset`` is a map-style torch dataset: item ``k`` crops image
``k mod N`` (and its depth map, if it has one) at a place drawn from
``sample_seed(seed, k)``, draws eye ``k`` from an ``EyeSampler`` (or eye
``k mod eyes`` of a fixed pool) and renders the crop through it. An image
without a depth map is placed on a plane (``vrtorch.data.planes``).
Everything random comes from that one seed, so an item is the same alone, in
order, shuffled, and in any DataLoader worker; batching and the number of
workers change nothing. Each worker holds its own PSF cache (the
dataset's, copied into the worker when it starts): with a pool of eyes, a
worker builds each eye's PSFs once.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import torch
from torch import Tensor
from torch.utils.data import Dataset, IterableDataset, get_worker_info

from vrtorch.data.cameras import CameraSampler
from vrtorch.data.eyes import EyeSampler, _range
from vrtorch.data.planes import plane_depth, tilted_plane_depth
from vrtorch.errors import ArgumentError, ShapeError, as_integer, check_choice, check_integer
from vrtorch.psf.cache import PSFCache

__all__ = ["AberrationDataset", "AberrationStream", "IMAGE_SUFFIXES"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".exr")


def _images(source) -> list:
    """A folder's image paths (sorted), or the given paths / (C, H, W) tensors."""
    if isinstance(source, (str, Path)):
        folder = Path(source)
        if not folder.is_dir():
            raise ArgumentError(f"images: {folder} is not a folder")
        found = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not found:
            raise ArgumentError(f"images: no {'/'.join(IMAGE_SUFFIXES)} files in {folder}")
        return found
    items = list(source)
    if not items:
        raise ArgumentError("images: expected a folder or a non-empty list of images")
    for i, item in enumerate(items):
        if isinstance(item, Tensor) and (item.ndim != 3 or not item.is_floating_point()):
            raise ShapeError(f"images[{i}] ({item.dtype})", "(C, H, W) floating point", item.shape)
    return items


def _depths(depths, n: int) -> list:
    """``depths`` as a list of ``n`` entries: None (no map), a path or a
    (1, H, W) tensor of metres."""
    if depths is None:
        return [None] * n
    items = list(depths)
    if len(items) != n:
        raise ArgumentError(f"depths: expected one entry per image ({n}), got {len(items)}")
    for i, item in enumerate(items):
        if isinstance(item, Tensor) and (item.ndim != 3 or item.shape[0] != 1):
            raise ShapeError(f"depths[{i}]", "(1, H, W) metres", item.shape)
    return items


def _fit(psf: Tensor, size: int) -> Tensor:
    """``psf`` (C, n, n), n odd, centred in (C, size, size): zero-padded or cropped."""
    d = (size - psf.shape[-1]) // 2
    if d >= 0:
        return torch.nn.functional.pad(psf, (d, d, d, d))
    return psf[..., -d:d, -d:d].contiguous()


def _stacked(prepared: list[tuple]) -> tuple[Tensor, Tensor]:
    """The prepared items' sharp crops (B, C, crop, crop) and depths (B, 1, crop, crop)."""
    shapes = {(c.shape[0], c.dtype) for _, c, _ in prepared}
    if len(shapes) > 1:
        raise ShapeError("images (rendered together)", "one channel count and dtype",
                         sorted(str(s) for s in shapes))
    return torch.stack([c for _, c, _ in prepared]), torch.stack([d for _, _, d in prepared])


class AberrationDataset(Dataset):
    """Sharp and aberrated crops, one drawn eye per item.

    Args:
        images: a folder of images (PNG, JPEG, TIFF, EXR; read as linear light)
            or a sequence of paths or float (C, H, W) tensors in linear light.
        length: number of items (default: one per image).
        crop: side of the square crop rendered, pixels (the cost follows the
            crop, not the photograph); images smaller than it are refused.
        pixel_arcmin: angular size of one pixel (sets the field of view).
        eyes: an ``EyeSampler`` (default: Thibos 2002, seed 0), or a
            ``CameraSampler`` (thin-lens cameras instead of eyes).
        pool: None draws a new eye per item; an int ``P`` uses eye ``k mod P``
            (PSFs then repeat and the worker's cache serves them).
        depths: depth maps aligned with ``images`` (for a folder: its sorted
            files), each None (that image is placed on a plane), a path
            (read with ``depth_kind`` and ``depth_scale_m``, as
            ``vrtorch.io.depth.read_depth``) or a (1, H, W) tensor of metres.
            A map is cropped with its image.
        depth: where images without a map go: ``"plane"``, a fronto-parallel
            plane at the sample's proximity; ``"tilted"``, a plane whose
            proximity is the sample's at the crop's centre and changes by a
            span drawn from ``tilt_d`` (D) across the crop, along a drawn
            direction (``vrtorch.data.planes``).
        channels, method, quality: passed to ``render``.
        return_psf: add ``psf``, the PSF at the crop's median proximity
            (the plane's, for a fronto-parallel plane) with the render's
            settings, centred in ``psf_size`` x ``psf_size`` pixels
            (zero-padded, or cropped: then its sum is below 1), so that
            items batch.
        cache_bytes: memory budget of each worker's PSF cache.

    Items are dicts: ``sharp`` and ``aberrated`` (C, crop, crop), ``depth``
    (1, crop, crop) metres, ``pupil_mm``, for eyes ``coefficients`` (µm,
    OSA/ANSI) and ``accommodation`` (D), for cameras ``focal_mm``,
    ``f_number`` and ``focus_d`` (``pupil_mm`` is then the aperture),
    ``proximity`` (D: the sampler's plane proximity),
    ``median_proximity`` (D, of the crop's depth), ``index``, ``seed`` (and
    ``psf``).
    """

    def __init__(self, images, *, length: int | None = None, crop: int = 128,
                 pixel_arcmin: float = 1.0, eyes: EyeSampler | None = None, pool: int | None = None,
                 depths=None, depth_kind: str = "metres", depth_scale_m: float | None = None,
                 depth: str = "plane", tilt_d: tuple[float, float] = (0.0, 2.0),
                 channels: str | None = None, method: str = "rays",
                 quality: str = "draft", return_psf: bool = False, psf_size: int = 63,
                 cache_bytes: int = 256 << 20):
        self.images: Sequence = _images(images)
        self.length = len(self.images) if length is None else check_integer("length", length, 1)
        crop = check_integer("crop", crop, 8, 4096)
        if not (math.isfinite(pixel_arcmin) and 0.01 <= pixel_arcmin <= 60):
            raise ArgumentError(f"pixel_arcmin: expected 0.01..60, got {pixel_arcmin!r}")
        pool = None if pool is None else check_integer("pool", pool, 1)
        check_choice("depth", depth, ("plane", "tilted"))
        check_choice("depth_kind", depth_kind, ("metres", "diopters"))
        self.depths = _depths(depths, len(self.images))
        self.depth, self.tilt_d = depth, _range("tilt_d", tilt_d, 0.0, 20.0)
        self.depth_read = dict(kind=depth_kind, scale_m=depth_scale_m)
        self.psf_size = check_integer("psf_size", psf_size, 1)
        if self.psf_size % 2 == 0:
            raise ArgumentError(f"psf_size: expected an odd integer >= 1, got {psf_size!r}")
        self.crop, self.pixel_arcmin, self.pool = crop, float(pixel_arcmin), pool
        if eyes is not None and not isinstance(eyes, (EyeSampler, CameraSampler)):
            raise ArgumentError(f"eyes: expected an EyeSampler or a CameraSampler, got {type(eyes).__name__}")
        self.eyes = eyes if eyes is not None else EyeSampler()
        self.render_kw = dict(channels=channels, method=method, quality=quality)
        self.return_psf = bool(return_psf)
        self.cache = PSFCache(max_bytes=cache_bytes)
        from vrtorch.rendering.inputs import fov_for_pitch

        # The crop's field of view: 2 tan(fov / 2) = crop * pitch (PHYSICS.md).
        self.fov_deg = fov_for_pitch(self.pixel_arcmin, self.crop)

    def __len__(self) -> int:
        return self.length

    def eye(self, index: int):
        """The eye (or camera) of item ``index``: sample ``index mod pool`` of ``eyes``."""
        return self.eyes(index if self.pool is None else index % self.pool)

    def _image(self, index: int) -> tuple[Tensor, Tensor | None]:
        """Image ``index mod N`` and its depth map (or None)."""
        from vrtorch.io.depth import read_depth
        from vrtorch.io.images import read_image

        i = index % len(self.images)
        item, depth = self.images[i], self.depths[i]
        pixels = item if isinstance(item, Tensor) else read_image(item, finite=True).pixels
        if min(pixels.shape[-2:]) < self.crop:
            raise ShapeError(f"images[{i}] (smaller than crop {self.crop})",
                             f"(C, >= {self.crop}, >= {self.crop})", pixels.shape)
        if depth is not None and not isinstance(depth, Tensor):
            depth = read_depth(depth, **self.depth_read)
        if depth is not None and depth.shape[-2:] != pixels.shape[-2:]:
            raise ShapeError(f"depths[{i}] (the size of images[{i}])",
                             f"(1, {pixels.shape[-2]}, {pixels.shape[-1]})", depth.shape)
        return pixels, depth

    def __getitem__(self, index: int) -> dict:
        i = as_integer(index)
        if i is None or not 0 <= i < self.length:
            raise IndexError(f"index {index!r} out of range 0..{self.length - 1}")
        return self.item(i)

    def __getitems__(self, indices) -> list[dict]:
        """Items ``indices`` rendered together (what a DataLoader with a batch
        size asks for): the eyes' PSFs are built in one batched call and the
        crops rendered in one ``render``; each item equals ``self[i]``."""
        for index in indices:
            i = as_integer(index)
            if i is None or not 0 <= i < self.length:
                raise IndexError(f"index {index!r} out of range 0..{self.length - 1}")
        return self.items([int(i) for i in indices])

    def item(self, index: int) -> dict:
        """Item ``index``, any integer >= 0 (beyond ``length`` the images cycle
        and the eyes go on): what ``AberrationStream`` yields."""
        return self.items([index])[0]

    def prepare(self, index: int) -> tuple:
        """Item ``index``'s eye (or camera), sharp crop (C, crop, crop) and its
        depth (1, crop, crop) metres: all but the render."""
        sample = self.eye(index)
        g = torch.Generator().manual_seed(sample.seed)
        pixels, depth_map = self._image(index)
        H, W = pixels.shape[-2:]
        y = int(torch.randint(H - self.crop + 1, (), generator=g))
        x = int(torch.randint(W - self.crop + 1, (), generator=g))
        sharp = pixels[..., y:y + self.crop, x:x + self.crop].contiguous()
        if depth_map is not None:
            depth = depth_map[..., y:y + self.crop, x:x + self.crop].to(sharp.dtype).contiguous()
        elif self.depth == "tilted":  # drawn after the crop: plane items keep their draws
            u = torch.rand(2, generator=g, dtype=torch.float64).tolist()
            span = self.tilt_d[0] + (self.tilt_d[1] - self.tilt_d[0]) * u[0]
            depth, _ = tilted_plane_depth(self.crop, sample.proximity, span, 2 * math.pi * u[1],
                                          dtype=sharp.dtype)
        else:
            depth = plane_depth(self.crop, sample.proximity, dtype=sharp.dtype)
        return sample, sharp, depth

    def _on_plane(self, index: int) -> bool:
        """Whether item ``index`` is a crop on a fronto-parallel plane (no depth map)."""
        return self.depth == "plane" and self.depths[index % len(self.images)] is None

    def items(self, indices) -> list[dict]:
        """Items ``indices`` (integers >= 0), rendered together.

        A crop on a fronto-parallel plane is blurred by the PSF at the plane's
        own proximity (one slice, not two neighbouring layers): ``render`` with
        that slice as a prepared stack, one per item, built in one batched call
        through the dataset's PSF cache. A crop with depth (a map or a tilted
        plane) is rendered in layers, alone; its ``psf`` is the PSF at its
        median proximity with the render's settings."""
        prepared = [self.prepare(i) for i in indices]
        flat = [b for b, i in enumerate(indices) if self._on_plane(i)]
        out: list[dict | None] = [None] * len(indices)
        if flat:
            done = self._plane_items([indices[b] for b in flat], [prepared[b] for b in flat])
            for b, item in zip(flat, done):
                out[b] = item
        layered = [b for b, item in enumerate(out) if item is None]
        if layered:
            done = self._layered_items([indices[b] for b in layered], [prepared[b] for b in layered])
            for b, item in zip(layered, done):
                out[b] = item
        return out

    def _item(self, index: int, sample, sharp: Tensor, aberrated: Tensor, depth: Tensor,
              median: float) -> dict:
        return {"sharp": sharp, "aberrated": aberrated, "depth": depth, **sample.values(),
                "proximity": sample.proximity, "median_proximity": median, "index": index,
                "seed": sample.seed}

    def _plane_items(self, indices: list[int], prepared: list[tuple]) -> list[dict]:
        from vrtorch.psf.request import PSFRequest
        from vrtorch.rendering import render
        from vrtorch.rendering.inputs import proximity_map
        from vrtorch.rendering.plan import psf_settings
        from vrtorch.rendering.settings import QUALITY

        samples = [s for s, _, _ in prepared]
        crops, depths = _stacked(prepared)
        C, dtype = crops.shape[1], crops.dtype
        # Each PSF at the proximity the renderer reads off the plane's depth (1 / (1 / P)
        # can differ from P in the last bit), so the plane lies exactly on its slice.
        planes = [float(proximity_map(d[:, :1, :1])) for d in depths]
        kw = {k: v for k, v in self.render_kw.items() if k != "quality"}
        quality = self.render_kw["quality"]
        requests = [PSFRequest.of(s.optics, [p], self.pixel_arcmin, accommodation=s.accommodation,
                                  dtype=dtype, **psf_settings(s.optics, C, quality=quality, **kw))
                    for s, p in zip(samples, planes)]
        stacks = self.cache.get_many(requests)
        result = render(crops, depths, stacks, fov_deg=self.fov_deg,
                        accommodation=[s.accommodation for s in samples],
                        quality=self.render_kw["quality"])
        crop_energy = QUALITY[self.render_kw["quality"]].crop_energy
        out = []
        for b, (index, sample) in enumerate(zip(indices, samples)):
            item = self._item(index, sample, prepared[b][1], result.image[b], prepared[b][2], planes[b])
            if self.return_psf:  # the kernel the render applied
                item["psf"] = _fit(stacks[b].trim(crop_energy).kernel(0), self.psf_size)
            out.append(item)
        return out

    def _layered_items(self, indices: list[int], prepared: list[tuple]) -> list[dict]:
        """Crops with depth, rendered in layers: one ``render`` with one eye per
        crop (each planned as it would be alone, the PSFs of all built together)."""
        from vrtorch.rendering import render

        samples = [s for s, _, _ in prepared]
        sharp, depth = _stacked(prepared)
        result = render(sharp, depth, [s.optics for s in samples], fov_deg=self.fov_deg,
                        accommodation=[s.accommodation for s in samples], psf_cache=self.cache,
                        **self.render_kw)
        medians = [float((1 / d.double()).median()) for d in depth]  # proximity, D (1 / inf = 0)
        out = [self._item(index, sample, prepared[b][1], result.image[b], prepared[b][2], medians[b])
               for b, (index, sample) in enumerate(zip(indices, samples))]
        if self.return_psf:  # the render's PSF settings, at the median itself (not its layers)
            requests = [report.plan.psf_request.with_proximities([m])
                        for report, m in zip(result.report, medians)]
            for item, stack in zip(out, self.cache.get_many(requests)):
                item["psf"] = _fit(stack.psf[0], self.psf_size)
        return out


class AberrationStream(IterableDataset):
    """An ``AberrationDataset`` as a stream: items ``0, 1, 2, ...`` (``length``
    of them, or without end when ``length`` is None), split across DataLoader
    workers by index (worker ``w`` of ``n`` takes ``k = w, w + n, ...``), so
    the set of items does not depend on the number of workers."""

    def __init__(self, dataset: AberrationDataset, length: int | None = None):
        if not isinstance(dataset, AberrationDataset):
            raise ArgumentError(f"dataset: expected an AberrationDataset, got {type(dataset).__name__}")
        self.dataset = dataset
        self.length = None if length is None else check_integer("length", length, 1)

    def __iter__(self):
        info = get_worker_info()
        start, step = (0, 1) if info is None else (info.id, info.num_workers)
        k = start
        while self.length is None or k < self.length:
            yield self.dataset.item(k)
            k += step
