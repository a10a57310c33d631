#!/usr/bin/env python
"""Benchmarks of render(): print tables, write a plot and the docs section.

1. The seed's configuration (Barsky 2002) at 1024x768: a grid of 26 DPSFs every
   0.25 D of which the scene uses 11, the widest used one 127 px, mono PSFs,
   5.7 mm pupil. ``render`` is timed end to end with its PSF cache cleared
   (the first call builds the PSFs) and warm (a second call reuses them), and
   its report is printed.
2. A plain baseline of the same layered algorithm: the same layers, PSFs (from
   one ``psf_stack`` at the layer proximities), soft weights, occlusion fill
   and compositing (``vrtorch.rendering.layers``), but every layer convolved over
   the full frame, one at a time, with ``kornia.filters.fft_conv`` (no bounding
   boxes, no batching, no shared kernel spectra, no skipping). Both are timed
   side by side and compared with ``render_reference`` on an occlusion-free
   variant of the scene (the same picture on a tilted plane).
3. Render time against image size (256x192 .. 2048x1536), ``render_scaling.png``.

4. The targets, met or not, and cProfile tables of warm renders (where the
   time goes), with the fill's dilation timed against an exact O(1) one.

Usage::

    python scripts/bench_render.py [--out bench_out] [--quick] [--docs PATH] [--wait-load 1.2]

Writes ``bench_render.md`` (the tables as printed), ``bench_render.json`` (raw
numbers and environment) and ``render_scaling.png`` under ``--out``. A full run
also writes the "Rendering" section of ``docs/benchmarks.md`` (other sections
are kept) and ``docs/figures/render_scaling.png``; a ``--quick`` run writes
docs only if ``--docs`` is given. Timings are the best of N runs after a
warm-up, competing configurations interleaved run by run so that they see the
same machine load; the 1-minute load average is recorded with every table.
``--quick`` is a smoke run (256x192, one or two repeats, coarse reference) that
finishes in seconds; its numbers are not benchmarks. The baseline is a peer for
measurement, not library code.
"""
from __future__ import annotations

import argparse
import cProfile
import dataclasses
import hashlib
import importlib
import json
import math
import os
import pstats
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

import vrtorch  # noqa: E402
from vrtorch.optics.population import THIBOS_2002, thibos_mean_eye  # noqa: E402
from vrtorch.optics.wavefront import Wavefront  # noqa: E402
from vrtorch.optics.zernike import num_terms  # noqa: E402
from vrtorch.psf import PSFStack, psf_stack  # noqa: E402
from vrtorch.psf.rays import ray_extent_px  # noqa: E402
from vrtorch.psf.stack import ARCMIN_RAD  # noqa: E402
from vrtorch.psf import PSFCache  # noqa: E402
from vrtorch.rendering.layers import layer_census, layer_coordinate, layer_weight, occlusion_fill  # noqa: E402
from vrtorch.rendering.inputs import pixel_arcmin_for, proximity_map  # noqa: E402
from vrtorch.scenes import room_planes  # noqa: E402
from vrtorch.rendering.settings import QUALITY  # noqa: E402
from vrtorch.rendering.reference import render_reference  # noqa: E402
from vrtorch.scenes import get_scene  # noqa: E402
from benchlib import Report, cpu_name  # scripts/benchlib.py (run as scripts/NAME.py)

reference_module = importlib.import_module("vrtorch.rendering.reference")
CACHE = PSFCache()  # the benchmark's caller-held PSF cache: warm runs reuse it


def render(*args, **kwargs):
    return vrtorch.render(*args, psf_cache=CACHE, **kwargs)

PUPIL_MM = 5.7  # the seed's rendering pupil
SPACING_D = 0.25  # the seed's layer spacing
GRID = 26  # the seed's DPSF count: 0 .. 6.25 D every 0.25 D
TARGET_PSF_PX = 127  # the seed's widest DPSF
SEED_CONV_S = (106.0, 123.0)  # Barsky 2002: convolution alone 1:46-2:03 per image, Pentium 4
TARGET_S = 1.0  # end to end, this CPU
TARGET_RATIO = 3.0  # vrtorch vs the plain baseline
ENERGY = QUALITY["default"].crop_energy  # render's PSF crop at quality="default"
RAYS = QUALITY["default"].rays
# The room scene's planes (metres) moved so that, at 0.25 D, soft assignment
# uses 11 distinct layers (1 for the sky on layer 0, 2 for each other plane).
ROOM_REMAP_M = {6.0: 3.0, 3.0: 1.2, 1.2: 0.75, 0.4: 0.38, 0.3: 0.3}
ROOM_NAMES = {math.inf: "window (landscape)", 6.0: "wall, picture, chart", 3.0: "sideboard, books, vase",
              1.2: "table", 0.4: "page", 0.3: "phone"}
SIZES = [(256, 192), (512, 384), (1024, 768), (2048, 1536)]


# --------------------------------------------------------------------------- helpers


def load() -> float:
    return os.getloadavg()[0]


def timed(fns: dict, repeat: int, warmup: int = 1) -> tuple[dict[str, list[float]], dict]:
    """Wall times of each callable, interleaved run by run (after ``warmup`` runs
    of each) so that every configuration sees the same machine load; also what
    each callable returned on its fastest run (its report goes with its time)."""
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    times, fastest = {k: [] for k in fns}, {}
    for _ in range(repeat):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            result = fn()
            dt = time.perf_counter() - t0
            if not times[k] or dt < min(times[k]):
                fastest[k] = result
            times[k].append(dt)
    return times, fastest


def fmt_s(t: float) -> str:
    return f"{t * 1e3:.0f} ms" if t < 1 else f"{t:.2f} s"


def environment() -> dict:
    cpu = cpu_name()
    import kornia
    import subprocess
    root = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True,
                                text=True, timeout=10).stdout.strip() or "?"
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "vrtorch"], cwd=root,
                                    capture_output=True, text=True, timeout=10).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        commit, dirty = "?", False
    return {"commit": commit + (" + uncommitted changes in vrtorch/" if dirty else ""),
            "python": sys.version.split()[0], "executable": sys.executable,
            "torch": torch.__version__, "kornia": kornia.__version__,
            "threads": torch.get_num_threads(), "cpu": cpu, "cores": os.cpu_count(),
            "vrtorch": getattr(vrtorch, "__version__", "?"), "date": time.strftime("%Y-%m-%d %H:%M")}


def wait_for_load(limit: float, max_s: float = 600.0) -> tuple[float, float]:
    """Poll the 1-minute load average until it is below ``limit`` (at most
    ``max_s``); returns (load, seconds waited)."""
    t0 = time.monotonic()
    while load() >= limit and time.monotonic() - t0 < max_s:
        time.sleep(10)
    return load(), time.monotonic() - t0


CONFIGS = {"cold": "vrtorch render, PSFs built (cold cache)",
           "warm": "vrtorch render, PSFs cached (warm, caller-held)",
           "disk": "vrtorch render, PSFs from the persistent cache (new PSFCache on the folder)"}

SECOND_PROCESS = """
import sys, time, torch, vrtorch
from vrtorch.psf import PSFCache
a = torch.load(sys.argv[1], weights_only=False)
cache = PSFCache(folder=sys.argv[2]) if sys.argv[2] else None
t0 = time.perf_counter()
r = vrtorch.render(a["image"], a["depth"], vrtorch.Wavefront(a["c"], a["pupil"], a["nm"]),
                   psf_cache=cache, **a["kwargs"])
print(time.perf_counter() - t0, r.report.psf_seconds, r.report.psf_cached)
"""


def second_process_renders(image, depth, eye, kwargs, folder: Path, out_dir: Path) -> dict:
    """One render in a fresh process without a cache and with the persistent one:
    seconds in all and for the PSFs, measured inside the child."""
    inputs = out_dir / "second_process_inputs.pt"
    torch.save({"image": image, "depth": depth, "c": eye.coefficients, "pupil": eye.pupil_mm, "nm": eye.wavelength_nm,
                "kwargs": kwargs}, inputs)
    out = {}
    for name, where in (("PSFs built", ""), ("PSFs from the persistent cache", str(folder))):
        done = subprocess.run([sys.executable, "-c", SECOND_PROCESS, str(inputs), where],
                              capture_output=True, text=True, check=True)
        total, psf, cached = done.stdout.split()
        assert (cached == "True") == bool(where)
        out[name] = {"total": float(total), "psf": float(psf)}
    return out


def clear_psf_cache() -> None:
    CACHE.clear()  # a benchmark's cold runs need it empty


def errors(out: torch.Tensor, ref: torch.Tensor) -> dict:
    d = (out.double() - ref.double())
    mse = float((d * d).mean())
    return {"mean_abs": float(d.abs().mean()), "max_abs": float(d.abs().max()),
            "psnr_db": 10 * math.log10(1.0 / mse) if mse > 0 else math.inf}


# --------------------------------------------------------------------------- workload
def hoa_eye(pupil_mm: float = PUPIL_MM) -> Wavefront:
    """Thibos 2002 mean higher-order aberrations (orders 3-4) at ``pupil_mm``,
    orders 0-2 zero: a corrected eye with typical HOA, far point at infinity."""
    eye = thibos_mean_eye(pupil_mm, statistics=THIBOS_2002.up_to(4))
    c = eye.coefficients.clone()
    c[:num_terms(2)] = 0.0
    return Wavefront(c, eye.pupil_mm, eye.wavelength_nm)


def seed_scene(width: int, height: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The built-in ``room`` picture with its planes moved (ROOM_REMAP_M)."""
    s = get_scene("room", width=width, height=height)
    depth = s.depth_m.clone()
    for old, new in ROOM_REMAP_M.items():
        depth[(s.depth_m - old).abs() < 1e-4] = new
    return s.image, depth


def seed_planes(width: int, height: int, margin_px: int) -> tuple:
    """The planes of ``seed_scene`` (``room_planes`` moved by ROOM_REMAP_M),
    each with what nearer planes hide of it; their pinhole view is ``seed_scene``."""
    out = []
    for p in room_planes(width, height, margin_px=margin_px):
        z = ROOM_REMAP_M.get(p.distance_m, p.distance_m)
        out.append(dataclasses.replace(p, distance_m=z, name=f"{ROOM_NAMES[p.distance_m]} at {z:g} m"))
    return tuple(out)


def tilted_scene(width: int, height: int, p_max: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Occlusion-free variant: the room picture on a tilted plane whose proximity
    (linear in image coordinates, as a plane's is) runs from 0 D at the top-left
    corner to ``p_max`` D at the bottom-right one."""
    image, _ = seed_scene(width, height)
    u = torch.linspace(0, 1, width)[None, :]
    v = torch.linspace(0, 1, height)[:, None]
    prox = p_max * (0.6 * u + 0.4 * v)
    return image, (1.0 / prox)[None, None].float()  # 1 / 0 = inf: the top-left corner is at infinity


def scene_layers(depth: torch.Tensor) -> list[int]:
    return layer_census(layer_coordinate(proximity_map(depth), 0.0, SPACING_D), True)[0]


def crop_slice(psf: torch.Tensor, energy: float = ENERGY) -> torch.Tensor:
    """Crop one (C, s, s) PSF to the smallest centred odd square holding ``energy``
    (what render does with each layer's PSF)."""
    return PSFStack(psf[None], torch.zeros(1), 1.0).crop(energy).psf[0]


def fov_for_width(eye: Wavefront, width: int, p_max: float, target: int = TARGET_PSF_PX) -> float:
    """Horizontal field (degrees) at which the PSF at ``p_max`` D, cropped as render
    crops it, is ``target`` px wide. Starts from the geometric extent and nudges."""
    extent_mrad = ray_extent_px(eye, torch.tensor([p_max], dtype=torch.float64), 1.0)
    eye32 = eye.to(torch.float32)
    best = None
    for r in np.arange(target / 2 - 1.5, target / 2 + 3.01, 0.25):
        pitch_mrad = extent_mrad / r
        fov = 2 * math.degrees(math.atan(pitch_mrad * 1e-3 * width / 2))
        st = psf_stack(eye32, [p_max], pixel_arcmin_for(fov, width), rays=RAYS, channels="mono",
                       seed=0, chromatic_aberration=True)
        size = crop_slice(st.psf[0]).shape[-1]
        if best is None or abs(size - target) < abs(best[1] - target):
            best = (fov, size)
        if size == target:
            break
    return best[0]


# --------------------------------------------------------------------------- baseline
def baseline_psfs(eye: Wavefront, ks: list[int], pixel_arcmin: float, dtype,
                  spacing: float = SPACING_D) -> dict[int, torch.Tensor]:
    """One psf_stack at the layer proximities (same rays, seed and crop as render)."""
    st = psf_stack(eye.to(dtype), [k * spacing for k in ks], pixel_arcmin, rays=RAYS,
                   channels="mono", seed=0, chromatic_aberration=True)
    return {k: crop_slice(st.psf[i]) for i, k in enumerate(ks)}


def baseline_render(image: torch.Tensor, depth_m: torch.Tensor, psfs: dict[int, torch.Tensor],
                    timings: dict | None = None, *, spacing: float = SPACING_D, fill: bool = True,
                    composite: str = "over") -> torch.Tensor:
    """The layered algorithm written plainly: every layer over the full frame, one
    ``kornia.filters.fft_conv`` call each. Same layers, weights, fill and
    compositing as render() (anchor 0 D, soft assignment, reflected borders).

    Diagnostic variants (not render's algorithm): ``fill=False`` convolves each
    layer's own weighted pixels only; ``composite="add"`` sums the blurred
    layers without occlusion or normalisation (a linear scatter by layers, the
    reference's model at layer resolution)."""
    from kornia.filters import fft_conv
    t0 = time.perf_counter()
    B, C, H, W = image.shape
    t = layer_coordinate(proximity_map(depth_m.to(image.dtype)), 0.0, spacing)
    ks = layer_census(t, True)[0]
    radius = {k: psfs[k].shape[-1] // 2 for k in ks}
    m = max(radius.values())
    padded = F.pad(image, (m,) * 4, mode="reflect")
    t_pad = F.pad(t, (m,) * 4, mode="reflect")
    out = torch.zeros_like(padded)
    cover_all = torch.zeros_like(padded[:, :1])
    t_layer = t_conv = t_comp = 0.0
    for b in range(B):
        layers = []
        hidden = torch.zeros_like(t_pad[b, 0])
        nearest = 0
        for k in reversed(ks):  # near to far
            w = layer_weight(t_pad[b, 0], k, True)
            if fill:
                premult, cover = occlusion_fill(padded[b], w, hidden, radius[k] + nearest)
            else:
                premult, cover = w * padded[b], w
            hidden = hidden + w
            nearest = max(nearest, radius[k])
            layers.append((k, torch.cat([premult, cover[None]])[None]))  # (1, C + 1, Hp, Wp)
        t1 = time.perf_counter()
        t_layer += t1 - t0
        blurred = []
        for k, data in layers:
            blurred.append(fft_conv(data, psfs[k], border_type="constant", behaviour="conv")[0])
        t2 = time.perf_counter()
        t_conv += t2 - t1
        for res in reversed(blurred):  # far to near
            colour, alpha = res[:C], res[C:].clamp(0, 1)
            if composite == "add":
                out[b] += colour
                continue
            out[b] = colour + (1 - alpha) * out[b]
            cover_all[b] = alpha + (1 - alpha) * cover_all[b]
        t0 = time.perf_counter()
        t_comp += t0 - t2
    t2 = time.perf_counter()
    if composite == "add":
        cover_all = torch.ones_like(cover_all)
    out = out[..., m:m + H, m:m + W] / cover_all[..., m:m + H, m:m + W].clamp_min(1e-6)
    t_comp += time.perf_counter() - t2
    if timings is not None:
        timings.update(layering=t_layer, convolution=t_conv, compositing=t_comp)
    return out


# --------------------------------------------------------------------------- reference
def reference(image, depth, eye, fov_deg, out_dir: Path, step_fraction: float, chunk: int = 96):
    """render_reference, run on groups of ``chunk`` proximity levels at a time and
    summed (it is linear in the image, and each level's PSF depends only on the
    level), so that its per-level full frames stay within memory. Cached under
    ``out_dir`` by a hash of its inputs."""
    pixel_arcmin = pixel_arcmin_for(fov_deg, image.shape[-1])
    step = pixel_arcmin * ARCMIN_RAD * 1e3 / PUPIL_MM * step_fraction
    h = hashlib.sha256()
    for t in (image, depth, eye.coefficients):
        h.update(t.cpu().numpy().tobytes())
    h.update(repr((fov_deg, step, RAYS)).encode())
    # ... and of the code it runs (PSFs, convolution, the reference itself): a stale result is never reused.
    src = Path(reference_module.__file__).parents[1]
    for f in sorted([*src.glob("psf/*.py"), *src.glob("optics/*.py"), src / "rendering" / "reference.py",
                     src / "rendering" / "convolve.py"]):
        h.update(f.read_bytes())
    cache = out_dir / f"reference_{h.hexdigest()[:16]}.pt"
    if cache.exists():
        return torch.load(cache), step, 0.0, True
    t0 = time.perf_counter()
    q = torch.round(proximity_map(depth.to(image.dtype)) / step)
    levels = q.unique()
    out = torch.zeros_like(image)
    for i in range(0, levels.numel(), chunk):
        group = levels[i:i + chunk]
        mask = (q >= group[0]) & (q <= group[-1])
        first = depth[mask][0]  # pixels outside the group take a depth inside it, with zero image
        out += render_reference(image * mask, torch.where(mask, depth, first), eye, fov_deg=fov_deg,
                                proximity_step=step, channels="mono").image
    seconds = time.perf_counter() - t0
    torch.save(out, cache)
    return out, step, seconds, False


# --------------------------------------------------------------------------- 1. seed configuration
def bench_seed(rep: Report, cfg: dict, out_dir: Path) -> dict:
    W, H = cfg["size"]
    rep.say(f"## 1. The seed's configuration at {W}x{H}: 11 of 26 DPSFs at 0.25 D, up to 127 px, mono")
    rep.say()
    eye = hoa_eye()
    image, depth = seed_scene(W, H)
    ks = scene_layers(depth)
    p_max = max(ks) * SPACING_D
    fov = fov_for_width(eye, W, p_max, cfg["target_px"])
    pixel_arcmin = pixel_arcmin_for(fov, W)
    pitch_mrad = pixel_arcmin * ARCMIN_RAD * 1e3
    rep.say(f"Eye: Thibos 2002 mean higher-order aberrations (orders 3-4, rescaled from 6 mm), orders "
            f"0-2 zero (far point at infinity), pupil {PUPIL_MM} mm, {eye.wavelength_nm:g} nm, rays "
            f"PSFs ({RAYS:,} rays, seed 0), cropped to {ENERGY} of their energy (quality='default').")
    rep.say(f"Scene: the built-in `room` picture at {W}x{H} (RGB, linear light) with its planes moved "
            f"so that soft assignment at 0.25 D uses 11 of the 26 layers of the grid 0 .. 6.25 D "
            f"(accommodation 0 D, so layer k sits at k x 0.25 D):")
    rep.say()
    t = layer_coordinate(proximity_map(depth), 0.0, SPACING_D)
    rows = []
    for old in (math.inf, 6.0, 3.0, 1.2, 0.4, 0.3):
        new = ROOM_REMAP_M.get(old, old)
        tk = 0.0 if math.isinf(new) else 1 / new / SPACING_D
        lo = math.floor(tk)
        lay = f"{lo}" if tk == lo else f"{lo}, {lo + 1}"
        frac = float(((depth == new) if math.isfinite(new) else torch.isinf(depth)).float().mean())
        rows.append([ROOM_NAMES[old], f"{old:g}", f"{new:g}", f"{(0 if math.isinf(new) else 1 / new):.3f}",
                     f"{tk:.2f}", lay, f"{100 * frac:.1f} %"])
    rep.table(["objects", "room depth m", "bench depth m", "proximity D", "layer coordinate t",
               "layers", "of the image"], rows)
    rep.say(f"Layers used: {ks} ({len(ks)} of {GRID}). Field of view {fov:.4f} deg, i.e. "
            f"{pixel_arcmin:.4f} arcmin ({pitch_mrad:.5f} mrad) per pixel, chosen so that the widest "
            f"used PSF (layer {max(ks)}, {p_max:g} D; defocus disk p |dP| = {PUPIL_MM * p_max:.2f} mrad "
            f"= {PUPIL_MM * p_max / pitch_mrad:.1f} px) is {cfg['target_px']} px after the crop. "
            f"`render(image, depth, eye, fov_deg={fov:.4f}, layer_spacing=0.25, channels='mono')`.")
    rep.say()

    def cold():
        clear_psf_cache()
        return render(image, depth, eye, fov_deg=fov, layer_spacing=SPACING_D, channels="mono")

    def warm():
        return render(image, depth, eye, fov_deg=fov, layer_spacing=SPACING_D, channels="mono")

    folder = out_dir / "psf_cache"  # the persistent cache, as the CLI keeps one
    shutil.rmtree(folder, ignore_errors=True)
    kwargs = dict(fov_deg=fov, layer_spacing=SPACING_D, channels="mono")
    vrtorch.render(image, depth, eye, psf_cache=PSFCache(folder=folder), **kwargs)

    def disk():  # a new cache object on the folder: every slice read from disk
        return vrtorch.render(image, depth, eye, psf_cache=PSFCache(folder=folder), **kwargs)

    load0 = load()
    times, results = timed({"cold": cold, "warm": warm, "disk": disk}, cfg["repeat"])
    second = second_process_renders(image, depth, eye, kwargs, folder, out_dir)
    load1 = load()
    best = {k: min(v) for k, v in times.items()}
    cold_r, warm_r = results["cold"].report, results["warm"].report
    assert not cold_r.psf_cached and warm_r.psf_cached and results["disk"].report.psf_cached
    widest = max(layer.psf_size for layer in warm_r.layers)
    rep.say(f"Best of {cfg['repeat']} after a warm-up, cold and warm interleaved; load average "
            f"(1 min) {load0:.2f} before, {load1:.2f} after; torch {torch.get_num_threads()} threads.")
    rep.say()
    rep.table(["configuration", "time (best)", "all runs", "PSFs", "layering + fill", "convolution",
               "compositing", "target"],
              [["seed (Barsky 2002), Pentium 4: convolution alone", "1:46-2:03", "", "", "", "1:46-2:03", "", ""]]
              + [[CONFIGS[k], fmt_s(best[k]), " ".join(f"{v:.2f}" for v in times[k]),
                  fmt_s(r.psf_seconds), fmt_s(r.layer_seconds), fmt_s(r.convolve_seconds),
                  fmt_s(r.composite_seconds),
                  f"< 1 s {'met' if best[k] < TARGET_S else 'MISSED'}"]
                 for k, r in (("cold", cold_r), ("warm", warm_r), ("disk", results["disk"].report))]
              + [[f"second process, first render, {k}", fmt_s(v["total"]), "", fmt_s(v["psf"]), "", "", "",
                  ""] for k, v in second.items()])
    rep.say("The second-process rows are one render each in a new Python process (torch imported, "
            "nothing else warmed up), PSFs computed there or read from the persistent cache the rows "
            "above filled: what a second `vrtorch render` of the same eye pays for its PSFs.")
    rep.say()
    rep.say(f"Speed-up of the convolution alone over the seed: {SEED_CONV_S[0] / warm_r.convolve_seconds:.0f}"
            f"-{SEED_CONV_S[1] / warm_r.convolve_seconds:.0f}x; end to end (warm): "
            f"{SEED_CONV_S[0] / best['warm']:.0f}-{SEED_CONV_S[1] / best['warm']:.0f}x. "
            f"Phase columns and the reports below are those of the fastest run of each.")
    rep.say()
    rep.say("`print(result.report)`, cold call (PSFs built):")
    rep.say()
    rep.block(cold_r)
    rep.say("Warm call (PSFs from the cache):")
    rep.say()
    rep.block(warm_r)
    rep.data["seed"] = {"fov_deg": fov, "pixel_arcmin": pixel_arcmin, "layers": ks, "widest_psf_px": widest,
                        "times_s": times, "best_s": best, "load": [load0, load1], "second_process": second,
                        "report_warm": str(warm_r), "report_cold": str(cold_r)}
    return {"eye": eye, "image": image, "depth": depth, "fov": fov, "ks": ks, "best": best,
            "warm_report": warm_r, "out": results["warm"].image, "pixel_arcmin": pixel_arcmin}


# --------------------------------------------------------------------------- 2. baseline and error
def bench_baseline(rep: Report, cfg: dict, seed: dict, out_dir: Path) -> dict:
    rep.say("## 2. vrtorch against a plain kornia fft_conv baseline, and both against render_reference")
    rep.say()
    eye, fov, W = seed["eye"], seed["fov"], seed["image"].shape[-1]
    image, depth = seed["image"], seed["depth"]
    rep.say("Baseline (in this script): the same layers, PSFs (one `psf_stack` at the layer proximities, "
            "same rays, seed and crop), soft weights, occlusion fill (`vrtorch.rendering.layers`) and "
            "far-to-near compositing, but each layer's premultiplied colour and coverage convolved over "
            "the full padded frame by its own `kornia.filters.fft_conv(..., behaviour='conv')` call: no "
            "bounding boxes, no batching, no shared kernel spectra, no direct/copy paths. Its PSFs are "
            "built once outside the timing ('PSFs ready'); the 'PSFs included' rows add one `psf_stack` "
            "call to the baseline and clear render's cache.")
    rep.say()

    psfs_seed = baseline_psfs(eye, seed["ks"], seed["pixel_arcmin"], image.dtype)
    t_psf0 = time.perf_counter()
    baseline_psfs(eye, seed["ks"], seed["pixel_arcmin"], image.dtype)
    t_psf = time.perf_counter() - t_psf0
    p_max = max(seed["ks"]) * SPACING_D
    t_img, t_depth = tilted_scene(W, image.shape[-2], p_max)
    ks_t = scene_layers(t_depth)
    psfs_tilt = baseline_psfs(eye, ks_t, seed["pixel_arcmin"], image.dtype)

    def vr(img, dep):
        return lambda: render(img, dep, eye, fov_deg=fov, layer_spacing=SPACING_D, channels="mono")

    def bl(img, dep, psfs):
        def fn():
            tm = {}
            return baseline_render(img, dep, psfs, tm), tm
        return fn

    def vr_cold():
        clear_psf_cache()
        return vr(image, depth)()

    def bl_cold():
        return bl(image, depth, baseline_psfs(eye, seed["ks"], seed["pixel_arcmin"], image.dtype))()

    fns = {"vr": vr(image, depth), "bl": bl(image, depth, psfs_seed),
           "vr_tilt": vr(t_img, t_depth), "bl_tilt": bl(t_img, t_depth, psfs_tilt)}
    if not cfg["quick"]:
        fns.update(vr_cold=vr_cold, bl_cold=bl_cold)
    load0 = load()
    times, fastest = timed(fns, cfg["repeat_baseline"])
    load1 = load()
    best = {k: min(v) for k, v in times.items()}
    res = {k: (v[0] if k.startswith("bl") else v) for k, v in fastest.items()}
    phases = {k: v[1] for k, v in fastest.items() if k.startswith("bl")}
    same = float((res["vr"].image - res["bl"]).abs().max())
    same_t = float((res["vr_tilt"].image - res["bl_tilt"]).abs().max())
    same_mean = float((res["vr"].image - res["bl"]).abs().mean())

    # Error against the reference on the tilted (occlusion-free) variant.
    ref, step, ref_s, ref_cached = reference(t_img, t_depth, eye, fov, out_dir, cfg["ref_step"])
    err = {"vrtorch": errors(res["vr_tilt"].image, ref), "baseline": errors(res["bl_tilt"], ref)}
    t0 = time.perf_counter()
    fine = render(t_img, t_depth, eye, fov_deg=fov, channels="mono")  # render's own default spacing
    fine_s = time.perf_counter() - t0
    err["vrtorch_default_spacing"] = errors(fine.image, ref)
    # Diagnostics: the baseline without the fill, and as a plain linear scatter by layers.
    fine_sp = fine.report.spacing
    ks_fine = layer_census(layer_coordinate(proximity_map(t_depth), 0.0, fine_sp), True)[0]
    psfs_fine = baseline_psfs(eye, ks_fine, seed["pixel_arcmin"], image.dtype, spacing=fine_sp)
    for name, sp, ps in (("", SPACING_D, psfs_tilt), ("_default_spacing", fine_sp, psfs_fine)):
        for fill, comp, key in ((False, "over", "nofill_over"), (False, "add", "nofill_add")):
            err[key + name] = errors(baseline_render(t_img, t_depth, ps, spacing=sp, fill=fill,
                                                     composite=comp), ref)

    rep.say(f"Best of {cfg['repeat_baseline']} after a warm-up, all configurations interleaved run by "
            f"run; load average (1 min) {load0:.2f} before, {load1:.2f} after.")
    rep.say()
    rows = []
    scen = {"": f"room, {len(seed['ks'])} layers", "_tilt": f"tilted plane, {len(ks_t)} layers"}
    for suffix, label in scen.items():
        v, b = best["vr" + suffix], best["bl" + suffix]
        rv, pb = res["vr" + suffix].report, phases["bl" + suffix]
        rows.append([label, "PSFs ready", fmt_s(v), fmt_s(b), f"{b / v:.2f}x",
                     f"{fmt_s(rv.layer_seconds)} / {fmt_s(pb['layering'])}",
                     f"{fmt_s(rv.convolve_seconds)} / {fmt_s(pb['convolution'])}",
                     f"{pb['convolution'] / rv.convolve_seconds:.1f}x",
                     f"{fmt_s(rv.composite_seconds)} / {fmt_s(pb['compositing'])}"])
    if "vr_cold" in best:
        v, b = best["vr_cold"], best["bl_cold"]
        rv, pb = res["vr_cold"].report, phases["bl_cold"]
        rows.append([scen[""], "PSFs included", fmt_s(v), fmt_s(b), f"{b / v:.2f}x",
                     f"{fmt_s(rv.layer_seconds)} / {fmt_s(pb['layering'])}",
                     f"{fmt_s(rv.convolve_seconds)} / {fmt_s(pb['convolution'])}",
                     f"{pb['convolution'] / rv.convolve_seconds:.1f}x",
                     f"{fmt_s(rv.composite_seconds)} / {fmt_s(pb['compositing'])}"])
    rep.table(["scene", "PSFs", "vrtorch", "baseline", "speed-up", "layering+fill vr / bl",
               "convolution vr / bl", "conv speed-up", "compositing vr / bl"], rows)
    ratio = best["bl"] / best["vr"]
    rep.say(f"One `psf_stack` of the {len(seed['ks'])} layer PSFs takes {fmt_s(t_psf)}. vrtorch and the "
            f"baseline differ by at most {same:.1e} (mean {same_mean:.1e}) on the room and {same_t:.1e} on "
            f"the tilted plane: render works inside each layer's box (fill included) and may apply wide "
            f"PSFs on a coarser grid (see the path column), the baseline fills and convolves the full "
            f"frame. Target: >= {TARGET_RATIO:g}x end to end "
            f"({'met' if ratio >= TARGET_RATIO else 'MISSED'}: {ratio:.2f}x with PSFs ready).")
    rep.say()
    rep.say(f"Error against `render_reference` on the tilted plane (occlusion-free: the same picture, "
            f"proximity linear in image coordinates from 0 D at the top-left to {p_max:g} D at the "
            f"bottom-right; same eye, rays method, {RAYS:,} rays, seed 0). The reference scatters "
            f"every pixel with the PSF at its own proximity, quantised every {step:.5f} D "
            f"({cfg['ref_step']:g} px of blur diameter), uncropped"
            + (f" ({fmt_s(ref_s)})" if not ref_cached else " (cached from an earlier run)")
            + ". Whole image, borders included, linear light, PSNR for peak 1.")
    rep.say()
    n_t, n_f = len(ks_t), len(ks_fine)
    names = {"vrtorch": f"vrtorch render, 0.25 D ({n_t} layers)",
             "baseline": f"baseline (kornia fft_conv), 0.25 D ({n_t} layers)",
             "vrtorch_default_spacing": f"vrtorch render, its default spacing {fine_sp:.4f} D "
                                        f"({n_f} layers, {fmt_s(fine_s)})",
             "nofill_over": f"diagnostic: baseline without fill, 0.25 D ({n_t} layers)",
             "nofill_add": f"diagnostic: layers summed, no fill/occlusion/normalisation, 0.25 D ({n_t} layers)",
             "nofill_over_default_spacing": f"diagnostic: baseline without fill, {fine_sp:.4f} D ({n_f} layers)",
             "nofill_add_default_spacing": f"diagnostic: layers summed, no fill/occlusion/normalisation, "
                                           f"{fine_sp:.4f} D ({n_f} layers)"}
    rep.table(["renderer", "mean abs error", "max abs error", "PSNR dB"],
              [[names[k], f"{e['mean_abs']:.2e}", f"{e['max_abs']:.2e}", f"{e['psnr_db']:.2f}"]
               for k, e in err.items()])
    eq = err["vrtorch"]["mean_abs"] <= err["baseline"]["mean_abs"] * (1 + 1e-3) and \
        err["vrtorch"]["max_abs"] <= err["baseline"]["max_abs"] * (1 + 1e-3)
    step_px = PUPIL_MM * SPACING_D / (seed["pixel_arcmin"] * ARCMIN_RAD * 1e3)
    rep.say(f"Equal or lower error than the baseline: {'yes' if eq else 'NO'} (the same algorithm). "
            f"At 0.25 D one layer step is a blur-diameter step of {step_px:.1f} px; render's default "
            f"spacing makes it {QUALITY['default'].step_px:g} px.")
    e0, e1 = err["vrtorch"]["mean_abs"], err["vrtorch_default_spacing"]["mean_abs"]
    a0, a1 = err["nofill_add"]["mean_abs"], err["nofill_add_default_spacing"]["mean_abs"]
    rep.say(f"Finer layers take render's mean error from {e0:.2e} to {e1:.2e} "
            f"({'worse' if e1 > e0 else 'better'}); the plain sum of the same blurred layers goes from "
            f"{a0:.2e} to {a1:.2e}. "
            + ("On this continuous surface the excess is the layer model, not the PSFs or the convolution: "
               "far-to-near 'over' compositing lets every thin layer's blurred coverage occlude the layers "
               "behind it (no fill: "
               f"{err['nofill_over']['mean_abs']:.2e} -> {err['nofill_over_default_spacing']['mean_abs']:.2e}), "
               "and the fill adds hidden colour on top; the more layers, the more such interfaces."
               if e1 > e0 and a1 < e1 else ""))
    rep.say()
    rep.data["baseline"] = {"times_s": times, "best_s": best, "phases_baseline": phases,
                            "reports": {k: str(r.report) for k, r in res.items() if hasattr(r, "report")},
                            "max_abs_vr_vs_baseline": {"room": same, "tilted": same_t},
                            "mean_abs_vr_vs_baseline_room": same_mean,
                            "errors": err, "reference_step_D": step, "reference_seconds": ref_s,
                            "load": [load0, load1], "psf_stack_s": t_psf}
    ratios = {"room, PSFs ready (the seed's configuration)": ratio,
              "tilted plane, PSFs ready": best["bl_tilt"] / best["vr_tilt"]}
    if "vr_cold" in best:
        ratios["room, PSFs included"] = best["bl_cold"] / best["vr_cold"]
    return {"ratio": ratio, "ratios": ratios, "equal_error": eq}


# --------------------------------------------------------------------------- 3. scaling
def bench_scaling(rep: Report, cfg: dict, seed: dict, out_dir: Path) -> None:
    rep.say("## 3. Render time against image size")
    rep.say()
    eye = seed["eye"]
    tan_half = math.tan(math.radians(seed["fov"]) / 2)
    W0 = seed["image"].shape[-1]
    rep.say(f"The part-1 scene and eye at each size, warm PSF cache, best of N after a warm-up "
            f"(vrtorch and the baseline interleaved). 'same field': the field of view of part 1 "
            f"({seed['fov']:.3f} deg), so PSFs grow with the image; 'same pitch': the field grows with "
            f"the image so the pixel pitch, and the widest PSF, stay those of part 1.")
    rep.say()
    rows, data = [], []
    for (W, H) in cfg["sizes"]:
        image, depth = seed_scene(W, H)
        fov_same_pitch = 2 * math.degrees(math.atan(tan_half * W / W0))
        ks = scene_layers(depth)
        psfs = baseline_psfs(eye, ks, pixel_arcmin_for(seed["fov"], W), image.dtype)
        def vr(fov):
            return lambda: render(image, depth, eye, fov_deg=fov, layer_spacing=SPACING_D, channels="mono")

        def bl():
            return baseline_render(image, depth, psfs)

        # Above 1024x768 a run takes tens of seconds: no separate warm-up, best of 2.
        big = W * H > 1024 * 768
        repeat = 2 if big and not cfg["quick"] else cfg["repeat_scaling"]
        fns = {"same field": vr(seed["fov"]), "same pitch": vr(fov_same_pitch), "baseline": bl}
        load0 = load()
        times, rr = timed(fns, repeat, warmup=0 if big else 1)
        best = {k: min(v) for k, v in times.items()}
        r = rr["same field"].report
        widest = {k: max(layer.psf_size for layer in rr[k].report.layers) for k in ("same field", "same pitch")}
        row = {"size": (W, H), "megapixels": W * H / 1e6, "best_s": best, "widest_px": widest,
               "phases_same_field": {"layering": r.layer_seconds, "convolution": r.convolve_seconds,
                                     "compositing": r.composite_seconds,
                                     "other": r.total_seconds - r.layer_seconds - r.convolve_seconds
                                     - r.composite_seconds},
               "load": load0, "repeat": repeat}
        data.append(row)
        rows.append([f"{W}x{H}", f"{W * H / 1e6:.2f}", widest["same field"], fmt_s(best["same field"]),
                     fmt_s(best["baseline"]), f"{best['baseline'] / best['same field']:.2f}x",
                     f"{fmt_s(r.layer_seconds)} / {fmt_s(r.convolve_seconds)} / {fmt_s(r.composite_seconds)}",
                     widest["same pitch"], fmt_s(best["same pitch"]), f"{load0:.2f}", repeat])
    rep.table(["size", "Mpx", "widest PSF px (same field)", "vrtorch (same field)", "baseline (same field)",
               "speed-up", "vrtorch layering / conv / composite", "widest PSF px (same pitch)",
               "vrtorch (same pitch)", "load", "runs"], rows)
    rep.data["scaling"] = data

    mp = np.array([d["megapixels"] for d in data])
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11.5, 4.6))
    for key, style in (("same field", "o-"), ("same pitch", "s--"), ("baseline", "^:")):
        label = {"same field": "vrtorch, same field (PSF grows)", "same pitch": "vrtorch, same pitch (PSF 127 px)",
                 "baseline": "baseline kornia fft_conv, same field"}[key]
        ax.loglog(mp, [d["best_s"][key] for d in data], style, label=label)
    ax.axhline(TARGET_S, color="grey", ls=":", lw=1, label="1 s target (at 1024x768)")
    ax.set_xticks(mp)
    ax.set_xticklabels([f"{d['size'][0]}x{d['size'][1]}" for d in data], fontsize=8)
    ax.minorticks_off()
    ax.set_xlabel("image size")
    ax.set_ylabel("render time, s (best of N, PSFs cached)")
    ax.set_title("render(): 11 layers at 0.25 D, mono PSFs")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    bottom = np.zeros(len(data))
    x = np.arange(len(data))
    totals = np.array([sum(d["phases_same_field"].values()) for d in data])
    for phase, colour in (("layering", "tab:orange"), ("convolution", "tab:blue"),
                          ("compositing", "tab:green"), ("other", "tab:grey")):
        vals = 100 * np.array([d["phases_same_field"][phase] for d in data]) / totals
        ax2.bar(x, vals, bottom=bottom, color=colour, label=phase if phase != "layering" else "layering + fill")
        bottom += vals
    for xi, tot in zip(x, totals):
        ax2.text(xi, 101, fmt_s(tot), ha="center", va="bottom", fontsize=8)
    ax2.set_xticks(x)
    ax2.set_xticklabels([f"{d['size'][0]}x{d['size'][1]}" for d in data], fontsize=8)
    ax2.set_ylim(0, 110)
    ax2.set_ylabel("% of the fastest warm run (total on top)")
    ax2.set_title("where vrtorch's time goes (same field)")
    ax2.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(out_dir / "render_scaling.png", dpi=110)
    plt.close(fig)
    rep.say("Plot: `render_scaling.png` (left: time against size; right: vrtorch's phases, same field).")
    rep.say()


# --------------------------------------------------------------------------- profile
def _dilate_integral(mask: torch.Tensor, radius: int) -> torch.Tensor:
    """Square dilation of a (H, W) 0/1 mask in O(1) per pixel: a pixel is set where
    the (2r+1)^2 window sum of the mask, from a summed-area table, is positive."""
    H, W = mask.shape
    s = F.pad(mask.double(), (radius + 1, radius, radius + 1, radius)).cumsum(0).cumsum(1)
    k = 2 * radius + 1
    win = s[k:, k:] - s[:-k, k:] - s[k:, :-k] + s[:-k, :-k]
    return (win > 0.5).to(mask.dtype)


def profile_render(image, depth, eye, fov, rows_wanted: int):
    """cProfile of one warm render: (result, rows of the top functions by own time, load)."""
    render(image, depth, eye, fov_deg=fov, layer_spacing=SPACING_D, channels="mono")
    prof = cProfile.Profile()
    load0 = load()
    prof.enable()
    result = render(image, depth, eye, fov_deg=fov, layer_spacing=SPACING_D, channels="mono")
    prof.disable()
    total = result.report.total_seconds
    rows = []
    name_of = lambda f, ln, n: n if f == "~" else f"{Path(f).name}:{ln}({n})"  # noqa: E731
    stats = pstats.Stats(prof).stats
    items = sorted(stats.items(), key=lambda kv: -kv[1][2])[:rows_wanted]

    def blame(key):
        """The nearest vrtorch function up the heaviest-caller chain (who to blame for a torch op)."""
        for _ in range(8):
            callers = stats.get(key, (0, 0, 0, 0, {}))[4]
            if not callers:
                return None
            key = max(callers.items(), key=lambda kv: kv[1][2])[0]
            if "_jit_internal" in key[0]:
                return None  # torch's shared dispatch wrapper (unique, max_pool2d, ...): ambiguous
            if f"{os.sep}vrtorch{os.sep}" in key[0]:
                return key
        return None

    for key, (cc, nc, tt, ct, callers) in items:
        top = blame(key)
        rows.append([name_of(*key), nc, f"{tt * 1e3:.1f}", f"{100 * tt / total:.0f} %",
                     f"{ct * 1e3:.1f}", name_of(*top) if top else ""])
    return result, rows, load0


def bench_profile(rep: Report, cfg: dict, seed: dict, targets: list[list]) -> None:
    rep.say("## 4. Targets, and where the time goes (cProfile of warm renders)")
    rep.say()
    rep.table(["target", "measured", "met"], targets)
    eye, image, depth, fov = seed["eye"], seed["image"], seed["depth"], seed["fov"]
    W, H = image.shape[-1], image.shape[-2]
    t_img, t_depth = tilted_scene(W, H, max(seed["ks"]) * SPACING_D)
    rep.data["profile"] = {}
    r = None
    for label, img, dep in ((f"room (part 1), {W}x{H}", image, depth),
                            (f"tilted plane (part 2), {W}x{H}", t_img, t_depth)):
        result, rows, load0 = profile_render(img, dep, eye, fov, cfg["profile_rows"])
        rr = result.report
        rep.say(f"{label}: one warm render under cProfile, {fmt_s(rr.total_seconds)} (load {load0:.2f}); "
                f"report phases: PSFs (cache look-up, layer coordinate, used layers) "
                f"{fmt_s(rr.psf_seconds)}, layering + fill {fmt_s(rr.layer_seconds)}, convolution "
                f"{fmt_s(rr.convolve_seconds)}, compositing {fmt_s(rr.composite_seconds)}. Functions by "
                f"own time (torch ops appear as built-in methods):")
        rep.say()
        rep.table(["function", "calls", "own ms", "of total", "cumulative ms", "from (vrtorch)"], rows)
        rep.data["profile"][label] = {"rows": rows, "report": str(rr)}
        r = r or rr
    depth_used = depth

    # The dilation inside occlusion_fill, measured alone at the radii the render used.
    from vrtorch.rendering.layers import _dilate
    m = max(layer.psf_size for layer in r.layers) // 2
    t = F.pad(layer_coordinate(proximity_map(depth_used), 0.0, SPACING_D), (m,) * 4, mode="reflect")[0, 0]
    radii, nearest, masks = [], 0, []
    for layer in r.layers:  # near to far, as render visits them
        k = round(layer.proximity / SPACING_D)
        radii.append(layer.psf_size // 2 + nearest)
        nearest = max(nearest, layer.psf_size // 2)
        masks.append((layer_weight(t, k, True) > 0).float())
    times, _ = timed({"maxpool": lambda: [_dilate(mk, rd) for mk, rd in zip(masks, radii)],
                      "integral": lambda: [_dilate_integral(mk, rd) for mk, rd in zip(masks, radii)]},
                     cfg["repeat"])
    pairs = [(_dilate(mk, rd), _dilate_integral(mk, rd)) for mk, rd in zip(masks, radii)]
    same = all(bool(torch.equal(a, b)) for a, b in pairs)
    superset = all(bool((a >= b).all()) for a, b in pairs)
    exact_px = max(1.0, sum(float(b.sum()) for _, b in pairs))
    extra = sum(float((a - b).clamp_min(0).sum()) for a, b in pairs) / exact_px
    rep.say(f"The fill's square dilation as vrtorch does it now (`layers._dilate`), at the room "
            f"render's radii "
            f"{radii} px, on the {t.shape[-1]}x{t.shape[-2]} padded frame (the baseline's case; render "
            f"now works on each layer's box): {fmt_s(min(times['maxpool']))} for the {len(radii)} layers. "
            f"An exact summed-area-table dilation (O(1) per pixel, `_dilate_integral` in this script) "
            f"takes {fmt_s(min(times['integral']))}; vrtorch's masks are "
            + ("identical." if same else
               f"{'a superset' if superset else 'NOT a superset'} of the exact ones "
               f"({100 * extra:.1f} % extra band pixels)."))
    rep.say()
    rep.say()
    rep.data["profile"]["dilation"] = {"vrtorch_s": times["maxpool"], "integral_s": times["integral"],
                                       "same": same, "superset": superset, "extra_fraction": extra,
                                       "radii": radii}


# --------------------------------------------------------------------------- docs
def write_docs(path: Path, lines: list[str], figure: Path) -> None:
    """Replace (or append) the '## Rendering' section of ``path``; other sections stay."""
    fig_dir = path.parent / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(figure, fig_dir / "render_scaling.png")
    body = []
    for line in lines:  # the report's own headings go one level down, inside the section
        body.append("#" + line if line.startswith("#") else line)
    body = [ln.replace("`render_scaling.png`", "`figures/render_scaling.png`") for ln in body[1:]]
    section = ("## Rendering\n\nProduced by `python scripts/bench_render.py` (tables as printed).\n\n"
               + "\n".join(body).strip() + "\n\n![render time against image size](figures/render_scaling.png)\n")
    text = path.read_text() if path.exists() else "# Benchmarks\n"
    m = re.search(r"^## Rendering[ \t]*\n", text, flags=re.M)
    if m:
        nxt = re.search(r"^## ", text[m.end():], flags=re.M)
        end = m.end() + nxt.start() if nxt else len(text)
        text = text[:m.start()] + section + ("\n" + text[end:] if nxt else "")
    else:
        text = text.rstrip("\n") + "\n\n" + section
    path.write_text(text)


# --------------------------------------------------------------------------- main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("bench_out"), help="output folder (default bench_out/)")
    ap.add_argument("--quick", action="store_true", help="short smoke run (< 20 s), numbers are not benchmarks")
    ap.add_argument("--docs", type=Path, default=None,
                    help="Markdown file whose 'Rendering' section to write (default docs/benchmarks.md "
                         "for a full run, none for --quick)")
    ap.add_argument("--wait-load", type=float, default=None, metavar="L",
                    help="before measuring, wait (up to 10 min) until the 1-minute load average is below L")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    quick = args.quick
    cfg = {"quick": quick, "size": (256, 192) if quick else (1024, 768),
           "target_px": 31 if quick else TARGET_PSF_PX,
           "repeat": 1 if quick else 5, "repeat_baseline": 1 if quick else 4,
           "repeat_scaling": 1 if quick else 3,
           "sizes": [(128, 96), (256, 192)] if quick else SIZES,
           "ref_step": 1.0 if quick else 1 / 16, "profile_rows": 8 if quick else 16}
    rep = Report()
    env = environment()
    rep.data.update(environment=env, quick=quick)
    if args.wait_load is not None:
        lv, waited = wait_for_load(args.wait_load)
        rep.data["wait_load"] = {"limit": args.wait_load, "load": lv, "waited_s": waited}
    rep.say("# Rendering benchmarks" + (" (quick smoke run: 256x192, numbers are not benchmarks)" if quick else ""))
    rep.say()
    rep.say(f"vrtorch at commit {env['commit']}; "
            f"torch {env['torch']} ({env['threads']} threads), kornia {env['kornia']}, Python {env['python']}, "
            f"{env['cpu']} x {env['cores']} cores, {env['date']}; load average (1 min) at the start "
            f"{load():.2f}" + (f" (waited {rep.data['wait_load']['waited_s']:.0f} s for < {args.wait_load:g})"
                               if args.wait_load is not None else "") + ".")
    rep.say()
    t0 = time.perf_counter()
    seed = bench_seed(rep, cfg, args.out)
    base = bench_baseline(rep, cfg, seed, args.out)
    bench_scaling(rep, cfg, seed, args.out)
    targets = [[f"end to end < {TARGET_S:g} s, PSFs built (cold)", fmt_s(seed["best"]["cold"]),
                seed["best"]["cold"] < TARGET_S],
               [f"end to end < {TARGET_S:g} s, PSFs cached (warm)", fmt_s(seed["best"]["warm"]),
                seed["best"]["warm"] < TARGET_S]]
    targets += [[f">= {TARGET_RATIO:g}x the baseline, {name}", f"{ratio:.2f}x", ratio >= TARGET_RATIO]
                for name, ratio in base["ratios"].items()]
    targets.append(["error equal to or lower than the baseline's (tilted plane, 0.25 D)",
                    "yes" if base["equal_error"] else "no", base["equal_error"]])
    targets = [[a, b, "yes" if ok else "NO"] for a, b, ok in targets]
    bench_profile(rep, cfg, seed, targets)
    rep.say(f"Total benchmark time {time.perf_counter() - t0:.0f} s; load average (1 min) at the end "
            f"{load():.2f}.")
    (args.out / "bench_render.md").write_text("\n".join(rep.lines) + "\n")
    (args.out / "bench_render.json").write_text(json.dumps(rep.data, indent=1, default=str) + "\n")
    docs = args.docs if args.docs is not None else (None if quick else Path("docs/benchmarks.md"))
    if docs is not None:
        write_docs(docs, rep.lines, args.out / "render_scaling.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
