#!/usr/bin/env python
"""Training-data throughput: aberrated 512x512 pairs per second, a new eye per pair.

1. The per-eye cost of PSFs: ``psf_stacks`` over E eyes in one call against
   E ``psf_stack`` calls (the quality's rays, one slice per eye, mono and rgb),
   timed side by side.
2. Pairs per second with a new random eye per pair (Thibos 2002 population),
   side by side in one process, best of ``--repeat`` rounds after a warm-up:
   deepinv's ``DiffractionBlurGenerator`` plus one FFT convolution per pair
   (``conv2d_fft``, reflected borders) at the same PSF size (the median
   width of vrtorch's plane kernels, odd); vrtorch's ``AberrationDataset``
   on a plane (one PSF per pair at the plane's proximity, batched), and
   depth-aware: ``render`` of a tilted plane (0.4 to 5 m, several layers)
   with one eye per image. The PSF cache is off (``cache_bytes=0``): every
   pair builds its own PSF. Section 2 runs three times: at 1 arcmin/px with
   glibc's malloc defaults, then after ``vrtorch.keep_freed_memory()``
   (what the CLI does; it applies to every row alike, deepinv's included:
   one process) at 1 and at 2 arcmin/px. deepinv's time grows with its PSF
   size (about 2x from 17 to 31 px); vrtorch's hardly does.
3. The plane dataset through a DataLoader with 0 workers (the main process,
   all cores' threads), 1 and 2 workers (one torch thread each), freed
   memory kept.

deepinv is a benchmark-only peer: it lives in ``.venv-bench`` (docs/benchmarks.md
says how to make it), never in vrtorch's environment; without it the deepinv
rows are skipped with a note.

Usage::

    .venv-bench/bin/python scripts/bench_dataset.py [--out bench_out] [--quick]
        [--pairs N] [--batch B] [--repeat R]

Writes ``bench_dataset.md`` (the tables as printed) and ``bench_dataset.json``
under ``--out``. ``--quick`` is a smoke run (small crops, few pairs) whose
numbers are not benchmarks.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

import torch
from torch.utils.data import DataLoader

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchlib import Report, cpu_name  # noqa: E402

import vrtorch  # noqa: E402
from vrtorch import AberrationDataset, EyeSampler, keep_freed_memory, psf_stack, psf_stacks, render  # noqa: E402
from vrtorch.rendering.settings import QUALITY, RAYS_AT_PX  # noqa: E402
from vrtorch.scenes import get_scene  # noqa: E402

CORES = os.cpu_count() or 1
# Pixel pitches of the pairs: at 1 arcmin/px (about the eye's acuity) the eyes' plane PSFs
# are 7-47 px wide, median 31, deepinv's size in the issue; at 2 arcmin/px, 5-25 px. deepinv's
# PSFs take the median width of each (printed).
PIXEL_ARCMIN = 1.0
COARSE_ARCMIN = 2.0
QUALITY_NAME = "draft"


def best(fn, repeat: int) -> float:
    """Best wall time of ``repeat`` calls after one warm-up."""
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def images(crop: int) -> list[torch.Tensor]:
    """Photograph-like inputs: the built-in scenes, larger than the crop."""
    return [get_scene(name, width=crop + 64, height=crop + 64).image[0] for name in ("room", "dof")]


def tilted_depth(B: int, size: int) -> torch.Tensor:
    """(B, 1, size, size) a plane tilted from 5 m (top) to 0.4 m (bottom)."""
    prox = torch.linspace(0.2, 2.5, size, dtype=torch.float32)
    return (1 / prox)[None, None, :, None].expand(B, 1, size, size).contiguous()


def section_psfs(rep: Report, quick: bool, repeat: int) -> None:
    rep.say("## 1. PSFs for many eyes: one psf_stacks call against one psf_stack call per eye")
    rep.say()
    E = 4 if quick else 16
    rays = QUALITY[QUALITY_NAME].rays
    kw = dict(rays=rays, rays_at_px=RAYS_AT_PX)  # the preset's rays, as a render asks
    eyes = [EyeSampler(seed=1)(k) for k in range(E)]
    rows, data = [], []
    for channels in ("mono", "rgb"):
        wfs = [s.wavefront for s in eyes]
        prox = [[s.proximity] for s in eyes]
        single = best(lambda: [psf_stack(w, p, PIXEL_ARCMIN, channels=channels, **kw)
                               for w, p in zip(wfs, prox)], repeat)
        many = best(lambda: psf_stacks(wfs, prox, PIXEL_ARCMIN, channels=channels, **kw), repeat)
        traced = [st.meta["slice_rays"][0] * len(st.meta["wavelengths_nm"])
                  for st in psf_stacks(wfs, prox, PIXEL_ARCMIN, channels=channels, **kw)]
        rows.append([channels, E, f"{rays:,} at {RAYS_AT_PX} px; median {statistics.median(traced):,.0f}",
                     f"{1e3 * single / E:.1f}", f"{1e3 * many / E:.1f}", f"{single / many:.2f}x"])
        data.append(dict(channels=channels, eyes=E, rays=rays, single_s=single, batched_s=many))
    rep.table(["channels", "eyes", "rays", "ms/eye, one call each", "ms/eye, one call", "speed-up"], rows)
    rep.say()
    rep.data["psfs"] = data


def deepinv_pairs(crop: int, batch: int, size: int):
    """A function making ``batch`` deepinv pairs with (size x size) PSFs, or
    None (with the reason)."""
    try:
        from deepinv.physics.functional import conv2d_fft
        from deepinv.physics.generator import DiffractionBlurGenerator
    except Exception as exc:  # noqa: BLE001 (any import failure means: not here)
        return None, f"{type(exc).__name__}: {exc}"
    gen = DiffractionBlurGenerator((size, size), rng=torch.Generator().manual_seed(0))
    x = torch.stack([images(crop)[0][:, :crop, :crop]] * batch)

    def make():
        psf = gen.step(batch_size=batch)["filter"]  # (B, 1, size, size)
        return conv2d_fft(x, psf, padding="reflect")
    return make, None


def section_pairs(rep: Report, quick: bool, repeat: int, pairs: int, batch: int, malloc: str,
                  pitch: float) -> None:
    crop = 64 if quick else 512
    rep.say(f"## 2. Pairs per second, {crop}x{crop} RGB at {pitch:g} arcmin/px, a new eye per pair "
            f"(batches of {batch}), {malloc}")
    rep.say()
    src = images(crop)
    results = {}
    psf_px = kernel_sizes(src, crop, pitch)
    size = int(statistics.median(psf_px)) // 2 * 2 + 1  # odd, as deepinv's PSFs are
    make_deepinv, why = deepinv_pairs(crop, batch, size)
    for channels in ("mono", "rgb"):
        ds = AberrationDataset(src, length=pairs, crop=crop, pixel_arcmin=pitch,
                               channels=channels, quality=QUALITY_NAME, cache_bytes=0,
                               eyes=EyeSampler(seed=2))
        batches = [list(range(i, min(i + batch, pairs))) for i in range(0, pairs, batch)]
        results[f"vrtorch plane, {channels}"] = (lambda ds=ds, batches=batches:
                                                 [ds.__getitems__(b) for b in batches], pairs)
    depth = tilted_depth(batch, crop)
    sampler = EyeSampler(seed=3)
    crops = torch.stack([src[k % 2][:, :crop, :crop] for k in range(batch)])
    fov = math.degrees(2 * math.atan(crop * pitch * math.pi / (180 * 60) / 2))
    counter = iter(range(10 ** 9))

    def depth_aware():
        eyes = [sampler(next(counter)) for _ in range(batch)]
        return render(crops, depth, [e.wavefront for e in eyes], fov_deg=fov, quality=QUALITY_NAME,
                      accommodation=[e.accommodation for e in eyes])
    results["vrtorch depth-aware (tilted plane), rgb"] = (depth_aware, batch)
    if make_deepinv is not None:
        results["deepinv DiffractionBlurGenerator + conv2d_fft"] = (make_deepinv, batch)
    torch.set_num_threads(CORES)
    times = {name: [] for name in results}
    for name, (fn, _) in results.items():
        fn()  # warm-up
    for _ in range(repeat):  # interleaved rounds: every configuration sees the same load
        for name, (fn, _) in results.items():
            t = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t)
    layers = [len(r.layers) for r in depth_aware().report]
    rate = {name: results[name][1] / min(ts) for name, ts in times.items()}
    ref = rate.get("deepinv DiffractionBlurGenerator + conv2d_fft")
    rows = []
    for name, r in rate.items():
        rows.append([name, f"{r:.1f}", f"{1e3 / r:.1f}", f"{r / ref:.2f}x" if ref else "n/a"])
    rep.table(["configuration", "pairs/s", "ms/pair", "vs deepinv"], rows)
    rep.say()
    notes = [f"vrtorch at {pitch:g} arcmin/px, quality {QUALITY_NAME} "
             f"({QUALITY[QUALITY_NAME].rays:,} rays for a {RAYS_AT_PX} px PSF, narrower ones the same "
             f"density), pupils 3-6 mm, planes at 0-3 D: "
             f"PSF widths median {statistics.median(psf_px):.0f} px (range {min(psf_px)}-{max(psf_px)}); "
             f"deepinv {size} x {size}. Depth-aware: {min(layers)}-{max(layers)} layers per image."]
    if why:
        notes.append(f"deepinv not importable here ({why}): its row is skipped.")
    for n in notes:
        rep.say(n)
    rep.say()
    rep.data.setdefault("pairs", {})[f"{pitch:g} arcmin/px, {malloc}"] = dict(crop=crop, batch=batch, pairs=pairs, rates=rate,
                                                    layers=layers, psf_px=psf_px, deepinv=why is None,
                                                    deepinv_psf_px=size)


def kernel_sizes(src, crop: int, pitch: float) -> list[int]:
    """Widths of the kernels the plane dataset applies (16 eyes), pixels."""
    ds = AberrationDataset(src, length=16, crop=crop, pixel_arcmin=pitch, channels="mono",
                           quality=QUALITY_NAME, return_psf=True, psf_size=255, cache_bytes=0,
                           eyes=EyeSampler(seed=2))
    sizes = []
    for item in ds.__getitems__(list(range(16))):
        nz = torch.nonzero(item["psf"].sum(0))
        sizes.append(2 * int((nz - 127).abs().max()) + 1)
    return sizes


def section_workers(rep: Report, quick: bool, pairs: int, batch: int) -> None:
    crop = 64 if quick else 512
    rep.say(f"## 3. The plane dataset through a DataLoader ({pairs} pairs, rgb, batches of {batch})")
    rep.say()
    rows, data = [], {}
    for workers in (0, 1, 2):
        ds = AberrationDataset(images(crop), length=pairs, crop=crop, pixel_arcmin=PIXEL_ARCMIN,
                               channels="rgb", quality=QUALITY_NAME, cache_bytes=0,
                               eyes=EyeSampler(seed=4))
        # DataLoader workers run one torch thread each (its default): more OpenMP
        # threads in a forked worker can deadlock, and 2 workers x 1 fill the cores.
        loader = DataLoader(ds, batch_size=batch, num_workers=workers, persistent_workers=workers > 0)
        for _ in loader:  # warm-up epoch (starts the workers)
            pass
        t = time.perf_counter()
        for _ in loader:
            pass
        seconds = time.perf_counter() - t
        threads = CORES if workers == 0 else 1
        rows.append([workers, threads, f"{pairs / seconds:.1f}"])
        data[workers] = pairs / seconds
    rep.table(["workers", "torch threads each", "pairs/s"], rows)
    rep.say()
    rep.data["workers"] = data


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench_out")
    parser.add_argument("--quick", action="store_true", help="smoke run: tiny crops, few pairs")
    parser.add_argument("--pairs", type=int, default=None, help="pairs per timed round (default 32)")
    parser.add_argument("--batch", type=int, default=8, help="pairs rendered together (default 8)")
    parser.add_argument("--repeat", type=int, default=None, help="timed rounds (default 5)")
    args = parser.parse_args(argv)
    pairs = args.pairs or (8 if args.quick else 32)
    repeat = args.repeat or (1 if args.quick else 5)
    batch = min(args.batch, pairs)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rep = Report()
    load = os.getloadavg()[0]
    rep.say(f"vrtorch {vrtorch.__version__}; torch {torch.__version__} ({CORES} threads), "
            f"{cpu_name()}, {time.strftime('%Y-%m-%d %H:%M')}; load average (1 min) at the start "
            f"{load:.2f}")
    rep.say()
    section_psfs(rep, args.quick, repeat)
    section_pairs(rep, args.quick, repeat, pairs, batch, "glibc malloc defaults", PIXEL_ARCMIN)
    kept = "freed memory kept" if keep_freed_memory() else "keep_freed_memory unavailable here (no glibc)"
    for pitch in (PIXEL_ARCMIN, COARSE_ARCMIN):
        section_pairs(rep, args.quick, repeat, pairs, batch, kept, pitch)
    section_workers(rep, args.quick, pairs, batch)
    rep.say(f"(load average, 1 min: {load:.2f} at the start, {os.getloadavg()[0]:.2f} at the end, "
            f"on {CORES} cores; other processes share them.)")
    rep.data["load"] = [load, os.getloadavg()[0]]
    (out / "bench_dataset.md").write_text("\n".join(rep.lines) + "\n")
    (out / "bench_dataset.json").write_text(json.dumps(rep.data, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
