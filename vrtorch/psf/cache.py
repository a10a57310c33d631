"""PSFCache: PSF stacks by request, held by the caller.

There is no module-level cache: holding a ``PSFCache`` is the caching
mechanism (prysm's rule). The cache stores slices, one per single-proximity
request key, so a stack for other proximities of the same optics (another
scene, another focus setting) reuses every slice it shares. Slices do not
depend on which other slices were computed with them (``psf_stack`` gives
each its own window), so a stack from the cache equals a fresh one.

With a ``folder`` every slice is also a file ``<folder>/<key[:2]>/<key>.npz``,
written atomically; several processes on one machine (repeated CLI runs, job
workers) share it safely: a reader sees a complete file or none, and two
writers of one key write the same numbers.

>>> from vrtorch import Wavefront
>>> eye = Wavefront.from_refraction(-1.0, pupil_mm=4.0)
>>> cache = PSFCache(max_bytes=64 << 20)
>>> a = cache.get(PSFRequest.of(eye, [0.0, 1.0], 1.0, rays=10_000))
>>> b = cache.get(PSFRequest.of(eye, [1.0, 2.0], 1.0, rays=10_000))
>>> cache.hits, cache.misses
(1, 3)
"""
from __future__ import annotations

import os
from collections import OrderedDict
from dataclasses import replace
from pathlib import Path

import torch
import torch.nn.functional as F

from vrtorch.errors import ArgumentError, ImageIOError
from vrtorch.psf.request import PSFRequest, build_requests
from vrtorch.psf.stack import PSFStack

__all__ = ["PSFCache", "default_cache_dir"]


def default_cache_dir() -> Path:
    """``$VRTORCH_CACHE_DIR``, else ``$XDG_CACHE_HOME/vrtorch``, else
    ``~/.cache/vrtorch``: where the CLI keeps its persistent PSF cache."""
    if os.environ.get("VRTORCH_CACHE_DIR"):
        return Path(os.environ["VRTORCH_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "vrtorch"


class PSFCache:
    """Least-recently-used PSF slices within ``max_bytes`` of memory, optionally
    backed by ``folder`` on disk.

    Counters: ``hits`` (slices found in memory or on disk), ``disk_hits`` (of
    those, read from disk), ``misses`` (slices computed). A folder that cannot
    be written (read-only, full) does not fail the work: the first error is
    kept in ``write_error`` and nothing more is written there.
    """

    def __init__(self, max_bytes: int = 512 << 20, folder: str | os.PathLike | None = None):
        if int(max_bytes) != max_bytes or max_bytes < 0:
            raise ArgumentError(f"max_bytes: expected a number of bytes >= 0, got {max_bytes!r}")
        self.max_bytes = int(max_bytes)
        self.folder = Path(folder) if folder is not None else None
        self._slices: OrderedDict[str, PSFStack] = OrderedDict()
        self._bytes = 0
        self.hits = self.disk_hits = self.misses = 0
        self.write_error: str | None = None

    def __len__(self) -> int:
        return len(self._slices)

    @property
    def nbytes(self) -> int:
        """Bytes of PSF data held in memory."""
        return self._bytes

    def __repr__(self) -> str:
        where = f", folder={str(self.folder)!r}" if self.folder else ""
        return (f"PSFCache({len(self)} slices, {self._bytes / 2**20:.1f} of "
                f"{self.max_bytes / 2**20:.0f} MiB{where}; hits {self.hits}, "
                f"disk {self.disk_hits}, misses {self.misses})")

    # ---------------------------------------------------------------- use
    def get(self, request: PSFRequest) -> PSFStack:
        """The stack ``request.build()`` gives, computing only slices not held
        here or in the folder (all missing slices in one ``psf_stack`` call)."""
        return self.get_many([request])[0]

    def get_many(self, requests) -> list[PSFStack]:
        """``[self.get(r) for r in requests]``, with the missing slices of all
        requests computed together (``build_requests``: many eyes at one
        setting share their ray sampling and slope evaluation)."""
        return [stack for stack, _ in self.lookup_many(requests)]

    def lookup_many(self, requests) -> list[tuple[PSFStack, int]]:
        """What :meth:`get_many` gives, each stack with the number of its
        slices that were found (in memory or in the folder) rather than computed."""
        requests = list(requests)
        found: list[dict[int, PSFStack]] = []
        computed: list[int] = []
        todo: list[tuple[int, list[int], list[str]]] = []
        for n, request in enumerate(requests):
            keys = [p.key() for p in request.slices()]
            hits = {}
            for i, key in enumerate(keys):
                hit = self._lookup(key, request)
                if hit is not None:
                    hits[i] = hit
            missing = [i for i in range(len(keys)) if i not in hits]
            self.hits += len(hits)
            self.misses += len(missing)
            found.append(hits)
            computed.append(len(missing))
            if missing:
                todo.append((n, missing, keys))
        built = build_requests([requests[n].with_proximities([requests[n].proximities[i] for i in missing])
                                for n, missing, _ in todo])
        for (n, missing, keys), stack in zip(todo, built):
            for j, i in enumerate(missing):
                part = _one_slice(stack, j, keys[i])
                found[n][i] = part
                self._store(keys[i], part)
                self._write(keys[i], part)
        return [(_assemble([hits[i] for i in range(len(hits))], request), len(request.proximities) - n_new)
                for hits, request, n_new in zip(found, requests, computed)]

    def clear(self) -> None:
        """Forget the slices held in memory (files in the folder stay)."""
        self._slices.clear()
        self._bytes = 0

    def prune(self, max_bytes: int) -> int:
        """Delete the least recently used files of the folder until it holds at
        most ``max_bytes``; returns the number of files deleted."""
        if self.folder is None or not self.folder.is_dir():
            return 0
        files = sorted(self.folder.glob("*/*.npz"), key=_atime)
        total = sum(_size(f) for f in files)
        deleted = 0
        for f in files:
            if total <= max_bytes:
                break
            total -= _size(f)
            f.unlink(missing_ok=True)
            deleted += 1
        return deleted

    # ---------------------------------------------------------------- inside
    def _lookup(self, key: str, request: PSFRequest) -> PSFStack | None:
        if key in self._slices:
            self._slices.move_to_end(key)
            return self._slices[key]
        path = self._path(key)
        if path is None or not path.is_file():
            return None
        try:
            part = PSFStack.load(path, device=request.device)
        except ImageIOError:  # unreadable (e.g. another version's format): compute again
            return None
        if part.meta.get("request_key") != key:
            return None
        os.utime(path)  # recently used, for prune()
        part = part.to(dtype=getattr(torch, request.dtype))
        self.disk_hits += 1
        self._store(key, part)
        return part

    def _store(self, key: str, part: PSFStack) -> None:
        size = part.psf.numel() * part.psf.element_size()
        if size > self.max_bytes:
            return
        self._slices[key] = part
        self._bytes += size
        while self._bytes > self.max_bytes:
            _, old = self._slices.popitem(last=False)
            self._bytes -= old.psf.numel() * old.psf.element_size()

    def _path(self, key: str) -> Path | None:
        return None if self.folder is None else self.folder / key[:2] / f"{key}.npz"

    def _write(self, key: str, part: PSFStack) -> None:
        path = self._path(key)
        if path is None or self.write_error or path.exists():
            return
        try:
            part.save(path)  # atomic: a reader sees the whole file or none
        except ImageIOError as e:
            self.write_error = str(e)


def _one_slice(stack: PSFStack, index: int, key: str) -> PSFStack:
    """Slice ``index`` as a one-slice stack at its own width."""
    one = stack.select([index])
    own = one.window(0)
    return replace(one, psf=own[None].detach(),
                   meta={**one.meta, "request_key": key, "windows": [own.shape[-1]]})


def _assemble(parts: list[PSFStack], request: PSFRequest) -> PSFStack:
    """One stack from one-slice stacks: each centred in the largest size, zero around it."""
    size = max(p.size for p in parts)
    psf = torch.cat([F.pad(p.psf, ((size - p.size) // 2,) * 4) for p in parts])
    first = parts[0]
    meta = {k: v for k, v in first.meta.items() if k not in ("window_energy",)}
    meta.update(request_key=request.key(), windows=[p.size for p in parts],
                window_energy=[e for p in parts for e in p.meta.get("window_energy", [])])
    return PSFStack(psf, torch.tensor(request.proximities, dtype=psf.dtype, device=psf.device),
                    request.pixel_arcmin, request.accommodation, first.channels, meta)


def _atime(path: Path) -> float:
    try:
        return path.stat().st_atime
    except OSError:
        return 0.0


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:
        return 0
