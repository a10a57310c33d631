"""Pairs of sharp and aberrated images for training, rendered on the fly.

``AberrationDataset`` is a map-style torch dataset: item ``k`` crops image
``k mod N`` at a place drawn from ``sample_seed(seed, k)``, draws eye ``k``
from an ``EyeSampler`` (or eye ``k mod eyes`` of a fixed pool) and renders the
crop through it. Everything random comes from that one seed, so an item is the
same alone, in order, shuffled, and in any DataLoader worker; batching and the
number of workers change nothing. Each worker holds its own PSF cache (the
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

from vrtorch.data.eyes import EyeSample, EyeSampler
from vrtorch.errors import ArgumentError, ShapeError, as_integer, check_choice, check_integer
from vrtorch.psf.cache import PSFCache
from vrtorch.psf.stack import ARCMIN_RAD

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


def _fit(psf: Tensor, size: int) -> Tensor:
    """``psf`` (C, n, n), n odd, centred in (C, size, size): zero-padded or cropped."""
    d = (size - psf.shape[-1]) // 2
    if d >= 0:
        return torch.nn.functional.pad(psf, (d, d, d, d))
    return psf[..., -d:d, -d:d].contiguous()


class AberrationDataset(Dataset):
    """Sharp and aberrated crops, one drawn eye per item.

    Args:
        images: a folder of images (PNG, JPEG, TIFF, EXR; read as linear light)
            or a sequence of paths or float (C, H, W) tensors in linear light.
        length: number of items (default: one per image).
        crop: side of the square crop rendered, pixels (the cost follows the
            crop, not the photograph); images smaller than it are refused.
        pixel_arcmin: angular size of one pixel (sets the field of view).
        eyes: an ``EyeSampler`` (default: Thibos 2002, seed 0).
        pool: None draws a new eye per item; an int ``P`` uses eye ``k mod P``
            (PSFs then repeat and the worker's cache serves them).
        depth: ``"plane"``: each crop on a fronto-parallel plane at the
            sample's proximity. (Images with depth maps: use ``render``.)
        channels, method, quality: passed to ``render``.
        return_psf: add ``psf``, the PSF at the plane's proximity with the
            render's settings, centred in ``psf_size`` x ``psf_size`` pixels
            (zero-padded, or cropped: then its sum is below 1), so that items
            batch.
        cache_bytes: memory budget of each worker's PSF cache.

    Items are dicts: ``sharp`` and ``aberrated`` (C, crop, crop), ``depth``
    (1, crop, crop) metres, ``coefficients`` (µm, OSA/ANSI), ``pupil_mm``,
    ``accommodation`` and ``proximity`` (D), ``index``, ``seed`` (and ``psf``).
    """

    def __init__(self, images, *, length: int | None = None, crop: int = 128,
                 pixel_arcmin: float = 1.0, eyes: EyeSampler | None = None, pool: int | None = None,
                 depth: str = "plane", channels: str | None = None, method: str = "rays",
                 quality: str = "draft", return_psf: bool = False, psf_size: int = 63,
                 cache_bytes: int = 256 << 20):
        self.images: Sequence = _images(images)
        self.length = len(self.images) if length is None else check_integer("length", length, 1)
        crop = check_integer("crop", crop, 8, 4096)
        if not (math.isfinite(pixel_arcmin) and 0.01 <= pixel_arcmin <= 60):
            raise ArgumentError(f"pixel_arcmin: expected 0.01..60, got {pixel_arcmin!r}")
        pool = None if pool is None else check_integer("pool", pool, 1)
        check_choice("depth", depth, ("plane",))
        self.psf_size = check_integer("psf_size", psf_size, 1)
        if self.psf_size % 2 == 0:
            raise ArgumentError(f"psf_size: expected an odd integer >= 1, got {psf_size!r}")
        self.crop, self.pixel_arcmin, self.pool = crop, float(pixel_arcmin), pool
        self.eyes = eyes if eyes is not None else EyeSampler()
        self.render_kw = dict(channels=channels, method=method, quality=quality)
        self.return_psf = bool(return_psf)
        self.cache = PSFCache(max_bytes=cache_bytes)
        # The crop's field of view: 2 tan(fov / 2) = crop * pitch (PHYSICS.md).
        self.fov_deg = math.degrees(2 * math.atan(self.crop * self.pixel_arcmin * ARCMIN_RAD / 2))

    def __len__(self) -> int:
        return self.length

    def eye(self, index: int) -> EyeSample:
        """The eye of item ``index`` (its sample index is ``index mod pool``)."""
        return self.eyes(index if self.pool is None else index % self.pool)

    def _image(self, index: int) -> Tensor:
        from vrtorch.io.images import read_image

        item = self.images[index % len(self.images)]
        pixels = item if isinstance(item, Tensor) else read_image(item, finite=True).pixels
        if min(pixels.shape[-2:]) < self.crop:
            raise ShapeError(f"images[{index % len(self.images)}] (smaller than crop {self.crop})",
                             f"(C, >= {self.crop}, >= {self.crop})", pixels.shape)
        return pixels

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

    def items(self, indices) -> list[dict]:
        """Items ``indices`` (integers >= 0), rendered together.

        A crop on a plane is blurred by the PSF at the plane's own proximity
        (one slice, not two neighbouring layers): ``render`` with that slice
        as a prepared stack, one per item, built in one batched call through
        the dataset's PSF cache."""
        from vrtorch.psf.request import PSFRequest
        from vrtorch.rendering import render
        from vrtorch.rendering.inputs import proximity_map
        from vrtorch.rendering.plan import adapt_rays, psf_settings
        from vrtorch.rendering.settings import QUALITY

        samples = [self.eye(i) for i in indices]
        crops, depths = [], []
        for index, sample in zip(indices, samples):
            g = torch.Generator().manual_seed(sample.seed)
            pixels = self._image(index)
            H, W = pixels.shape[-2:]
            y = int(torch.randint(H - self.crop + 1, (), generator=g))
            x = int(torch.randint(W - self.crop + 1, (), generator=g))
            crops.append(pixels[..., y:y + self.crop, x:x + self.crop].contiguous())
            z = math.inf if sample.proximity == 0 else 1 / sample.proximity
            depths.append(torch.full((1, self.crop, self.crop), z, dtype=crops[-1].dtype))
        shapes = {(c.shape[0], c.dtype) for c in crops}
        if len(shapes) > 1:
            raise ShapeError("images (rendered together)", "one channel count and dtype",
                             sorted(str(s) for s in shapes))
        C, dtype = shapes.pop()
        # Each PSF at the proximity the renderer reads off the plane's depth (1 / (1 / P)
        # can differ from P in the last bit), so the plane lies exactly on its slice.
        planes = [float(proximity_map(d[:, :1, :1])) for d in depths]
        kw = {k: v for k, v in self.render_kw.items() if k != "quality"}
        quality = self.render_kw["quality"]
        requests = [adapt_rays(PSFRequest.of(s.wavefront, [p], self.pixel_arcmin,
                                             accommodation=s.accommodation, dtype=dtype,
                                             **psf_settings(s.wavefront, C, quality=quality, **kw)), quality)
                    for s, p in zip(samples, planes)]
        stacks = self.cache.get_many(requests)
        result = render(torch.stack(crops), torch.stack(depths), stacks, fov_deg=self.fov_deg,
                        accommodation=[s.accommodation for s in samples],
                        quality=self.render_kw["quality"])
        crop_energy = QUALITY[self.render_kw["quality"]].crop_energy
        out = []
        for b, (index, sample) in enumerate(zip(indices, samples)):
            item = {"sharp": crops[b], "aberrated": result.image[b], "depth": depths[b],
                    "coefficients": sample.wavefront.coefficients, "pupil_mm": sample.wavefront.pupil_mm,
                    "accommodation": sample.accommodation, "proximity": sample.proximity,
                    "index": index, "seed": sample.seed}
            if self.return_psf:  # the kernel the render applied
                item["psf"] = _fit(stacks[b].trim(crop_energy).kernel(0), self.psf_size)
            out.append(item)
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
