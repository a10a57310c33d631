#!/usr/bin/env python
"""How render cost grows (issue 9, item 7): image size, batch, used layers, PSF width.

1. Image size, 256x192 to 4096x3072: the seed configuration of
   ``scripts/bench_render.py`` (the room with its planes moved, 11 layers at
   0.25 D, Thibos mean HOA, 5.7 mm pupil, mono PSFs) at the pixel pitch of its
   1024x768 run, so the PSFs (up to 127 px) stay the same and the field grows
   with the image; PSFs cached (the same slices serve every size). Sizes whose
   estimated peak memory (``RenderPlan.estimate``) exceeds ``--memory-gb`` are
   not run (the table says so).
2. Batch size 1 to 8 at 512x384 (the same image repeated), seconds per image.
3. Used layers: the room picture on vertical stripes, one per layer, hard
   layers 0.125 D apart, 1 to 26 layers spread over 0 .. 3.125 D (PSFs from in
   focus to about 115 px).
4. PSF width and convolution path: one (4, 512, 512) crop (the room picture's
   colour and a full coverage) convolved with a disk PSF of each width by each
   path (direct, FFT, FFT on a 2x and a 4x coarser grid: their error against
   the FFT is printed), and the path the plan takes at each quality; then
   whole renders of one plane at the defocus giving each width, per quality.

Timings: best of ``--repeat`` after a warm-up, the configurations of a table
interleaved in each round; load average with every table.

    .venv/bin/python scripts/bench_scaling.py            # a few minutes
    .venv/bin/python scripts/bench_scaling.py --quick    # seconds (tests)

Writes ``bench_scaling.md``, ``bench_scaling.csv`` and ``scaling.png`` to
``--out``; a full run also writes the figure and CSV to ``docs/figures`` and
the section "How cost grows" of ``docs/benchmarks.md`` (``--docs`` to choose).
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchlib import Report, cpu_name, load_average, replace_section  # noqa: E402
from bench_render import hoa_eye, seed_scene  # noqa: E402

import vrtorch  # noqa: E402
from vrtorch.optics.wavefront import Wavefront  # noqa: E402
from vrtorch.psf import PSFCache, psf_stack  # noqa: E402
from vrtorch.psf.stack import ARCMIN_RAD  # noqa: E402
from vrtorch.rendering.convolve import ConvJob, _direct, conv_path, convolve_jobs  # noqa: E402
from vrtorch.rendering.inputs import pixel_arcmin_for  # noqa: E402
from vrtorch.rendering.settings import QUALITY  # noqa: E402

SEED_FOV_1024 = 8.729  # bench_render: the widest used PSF is 127 px at 1024 px wide
SPACING = 0.25
PUPIL_MM = 5.7


def fov_at(width: int) -> float:
    """The field that keeps the 1024 px run's pixel pitch at ``width`` px."""
    return 2 * math.degrees(math.atan(math.tan(math.radians(SEED_FOV_1024) / 2) * width / 1024))


def best_of(fns: dict, repeat: int, warmup: bool = True) -> tuple[dict, dict]:
    """Best wall time of each callable, interleaved round by round; and what each returned."""
    out = {}
    if warmup:
        out = {k: fn() for k, fn in fns.items()}
    times = {k: [] for k in fns}
    for _ in range(repeat):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            out[k] = fn()
            times[k].append(time.perf_counter() - t0)
    return {k: min(v) for k, v in times.items()}, out


def fmt(t: float) -> str:
    return f"{1e3 * t:.1f} ms" if t < 1 else f"{t:.2f} s"


def paths(report) -> str:
    counts = {}
    for layer in report.layers:
        counts[layer.path] = counts.get(layer.path, 0) + 1
    return ", ".join(f"{n} {p}" for p, n in sorted(counts.items()))


def part_size(rep, cfg, eye, cache, csv_rows) -> list[dict]:
    rep.say("## 1. Image size")
    rep.say()
    rows, data = [], []
    limit = cfg["memory_gb"] * 2 ** 30
    for W in cfg["sizes"]:
        H = W * 3 // 4
        image, depth = seed_scene(W, H)
        kw = dict(fov_deg=fov_at(W), layer_spacing=SPACING, channels="mono", psf_cache=cache)
        plan = vrtorch.plan_render(image, depth, eye, **{k: v for k, v in kw.items() if k != "psf_cache"})
        est = plan.estimate()
        if est.peak_bytes > limit:
            rows.append([f"{W}x{H}", f"{W * H / 1e6:.1f}", "", "", "", f"{est.peak_bytes / 2 ** 30:.1f} GiB",
                         f"not run: estimated peak over {cfg['memory_gb']:g} GiB", "", f"{load_average():.2f}"])
            continue
        vrtorch.render(image, depth, eye, **kw)  # PSFs into the cache (the same for every size)
        load0 = load_average()
        big = W * H > 1024 * 768
        best, res = best_of({"r": lambda: vrtorch.render(image, depth, eye, **kw)},
                            1 if big else cfg["repeat"], warmup=not big)
        r = res["r"].report
        d = {"size": W, "height": H, "mpx": W * H / 1e6, "s": best["r"], "layering": r.layer_seconds,
             "convolution": r.convolve_seconds, "compositing": r.composite_seconds,
             "estimate_s": est.seconds - est.psf_seconds, "peak_gib": est.peak_bytes / 2 ** 30}
        data.append(d)
        csv_rows.append({"part": "size", "x": W, "config": "render", "seconds": best["r"]})
        rows.append([f"{W}x{H}", f"{d['mpx']:.1f}", fmt(best["r"]), f"{1e9 * best['r'] / (W * H):.0f}",
                     f"{fmt(r.layer_seconds)} / {fmt(r.convolve_seconds)} / {fmt(r.composite_seconds)}",
                     f"{d['peak_gib']:.2f} GiB", fmt(d["estimate_s"]), paths(r), f"{load0:.2f}"])
    rep.table(["size", "Mpx", "time (best)", "ns / px", "layering / convolution / compositing",
               "estimated peak", "estimated time", "paths", "load"], rows)
    return data


def part_batch(rep, cfg, eye, cache, csv_rows) -> list[dict]:
    rep.say("## 2. Batch size")
    rep.say()
    W, H = cfg["batch_size"]
    image, depth = seed_scene(W, H)
    kw = dict(fov_deg=fov_at(W), layer_spacing=SPACING, channels="mono", psf_cache=cache)
    fns = {b: (lambda b=b: vrtorch.render(image.expand(b, -1, -1, -1).contiguous(),
                                          depth.expand(b, -1, -1, -1).contiguous(), eye, **kw))
           for b in cfg["batches"]}
    load0 = load_average()
    best, _ = best_of(fns, cfg["repeat"])
    rows, data = [], []
    for b in cfg["batches"]:
        data.append({"batch": b, "s": best[b], "per_image": best[b] / b})
        csv_rows.append({"part": "batch", "x": b, "config": "render", "seconds": best[b]})
        rows.append([b, fmt(best[b]), fmt(best[b] / b), f"{best[b] / b / best[cfg['batches'][0]]:.2f}"])
    rep.say(f"{W}x{H} px, the part-1 scene and eye; load average {load0:.2f} before, "
            f"{load_average():.2f} after.")
    rep.say()
    rep.table(["batch", "time (best)", "per image", "per image / batch 1"], rows)
    return data


def part_layers(rep, cfg, eye, cache, csv_rows) -> list[dict]:
    rep.say("## 3. Number of used layers")
    rep.say()
    W, H = cfg["layers_size"]
    image, _ = seed_scene(W, H)
    fns, used = {}, {}
    for n in cfg["layer_counts"]:
        ks = sorted({round(v) for v in torch.linspace(0, 25, n).tolist()})
        stripe = (torch.arange(W) * len(ks) // W)
        prox = torch.tensor([k * SPACING / 2 for k in ks], dtype=torch.float32)[stripe]
        depth = (1 / prox).expand(1, 1, H, W).contiguous()
        used[n] = ks
        fns[n] = (lambda depth=depth: vrtorch.render(image, depth, eye, fov_deg=fov_at(W), layer_spacing=SPACING / 2,
                                                      channels="mono", assignment="hard", psf_cache=cache))
    load0 = load_average()
    best, res = best_of(fns, cfg["repeat"])
    rows, data = [], []
    for n in cfg["layer_counts"]:
        r = res[n].report
        data.append({"layers": len(r.layers), "s": best[n]})
        csv_rows.append({"part": "layers", "x": len(r.layers), "config": "render", "seconds": best[n]})
        rows.append([len(r.layers), max(layer.psf_size for layer in r.layers), fmt(best[n]),
                     fmt(best[n] / len(r.layers)), paths(r)])
    rep.say(f"{W}x{H} px, vertical stripes one per layer (hard layers, {SPACING / 2} D apart, spread over "
            f"0..{25 * SPACING / 2} D); load average {load0:.2f} before, {load_average():.2f} after.")
    rep.say()
    rep.table(["used layers", "widest PSF px", "time (best)", "per layer", "paths"], rows)
    return data


def disk_kernel(width: int, pitch_arcmin: float) -> torch.Tensor:
    """A pure-defocus PSF (the closed-form disk) ``width`` px wide, (1, w, w)."""
    eye = Wavefront.from_refraction(0.0, pupil_mm=PUPIL_MM, dtype=torch.float32)
    pitch_mrad = pitch_arcmin * ARCMIN_RAD * 1e3
    defocus = max(1e-3, (width - 2) * pitch_mrad / PUPIL_MM)
    return psf_stack(eye, [defocus], pitch_arcmin, size=width).psf[0]


def part_psf_width(rep, cfg, eye, csv_rows) -> dict:
    rep.say("## 4. PSF width and convolution path")
    rep.say()
    n = cfg["crop"]
    room, _ = seed_scene(max(n, 256), max(n, 256))
    data = torch.cat([room[0, :, :n, :n], torch.ones(1, n, n)])  # colour and coverage
    pitch = pixel_arcmin_for(fov_at(1024), 1024)
    rows, out = [], {"width": [], "direct": [], "fft": [], "fft/2": [], "fft/4": []}
    load0 = load_average()
    for w in cfg["widths"]:
        kernel = disk_kernel(w, pitch)
        r = w // 2

        def run(path, kernel=kernel, r=r):
            job = ConvJob(data, kernel, 0)
            if path == "direct":
                return _direct(job)
            lowres = None if path == "fft" else max(1, r // int(path[4:]))
            convolve_jobs([job], lowres_radius=lowres)
            return job.out
        fns = {"fft": run_fn(run, "fft")}
        if w <= cfg["direct_max"]:
            fns["direct"] = run_fn(run, "direct")
        for f in (2, 4):
            if r >= 2 * f:
                fns[f"fft/{f}"] = run_fn(run, f"fft/{f}")
        best, res = best_of(fns, cfg["repeat"])
        ref = res["fft"]
        err = {k: float((v - ref).abs().max()) for k, v in res.items() if k != "fft"}
        picks = {q: conv_path(w, False, QUALITY[q].lowres_radius) for q in QUALITY}
        exact = {k: best[k] for k in ("direct", "fft") if k in best}
        cheaper = min(exact, key=exact.get)
        out["width"].append(w)
        for k in ("direct", "fft", "fft/2", "fft/4"):
            out[k].append(best.get(k, math.nan))
            if k in best:
                csv_rows.append({"part": "psf_width", "x": w, "config": k, "seconds": best[k]})
        plan_exact = "direct" if picks["high"] == "direct" else "fft"
        rows.append([w] + [fmt(best[k]) if k in best else "" for k in ("direct", "fft", "fft/2", "fft/4")]
                    + [f"{err.get('fft/2', math.nan):.1e} / {err.get('fft/4', math.nan):.1e}",
                       " / ".join(picks[q] for q in ("draft", "default", "high")), cheaper,
                       "yes" if plan_exact == cheaper else "no"])
    rep.say(f"One ({data.shape[0]}, {n}, {n}) crop, disk PSFs at the part-1 pitch ({pitch:.3f} arcmin); "
            f"direct timed up to {cfg['direct_max']} px; load average {load0:.2f} before, "
            f"{load_average():.2f} after. 'coarse error': max |coarse - FFT| (image values 0..1).")
    rep.say()
    rep.table(["PSF px", "direct", "FFT", "FFT, 2x coarser", "FFT, 4x coarser", "coarse error 2x / 4x",
               "plan's path draft / default / high", "cheaper exact path", "plan takes it"], rows)
    rep.say("The plan applies kernels up to 7 px directly and larger ones by FFT (the exact paths); "
            "the coarser grid is a trade of error for time, taken from radius 2 x 16 px (draft) and "
            "2 x 48 px (default), never at high (`QUALITY.lowres_radius`).")
    rep.say()

    # Whole renders: one plane at the defocus that gives each width, per quality.
    W, H = cfg["layers_size"]
    image, _ = seed_scene(W, H)
    fns, cache_plane = {}, PSFCache()
    pitch_mrad = pixel_arcmin_for(fov_at(W), W) * ARCMIN_RAD * 1e3
    for w in cfg["render_widths"]:
        prox = max(1e-3, (w - 3) * pitch_mrad / PUPIL_MM)
        depth = torch.full((1, 1, H, W), 1 / prox)
        for q in QUALITY:
            fns[(w, q)] = (lambda depth=depth, q=q: vrtorch.render(image, depth, eye, fov_deg=fov_at(W), quality=q,
                                                                    channels="mono", psf_cache=cache_plane))
    load0 = load_average()
    best, res = best_of(fns, cfg["repeat"])
    rows = []
    renders = {q: [] for q in QUALITY}
    for w in cfg["render_widths"]:
        cells = [w]
        for q in QUALITY:
            layer = res[(w, q)].report.layers[0]
            cells.append(f"{fmt(best[(w, q)])} ({layer.psf_size} px, {layer.path})")
            renders[q].append((layer.psf_size, best[(w, q)]))
            csv_rows.append({"part": "render_psf_width", "x": layer.psf_size, "config": q, "seconds": best[(w, q)]})
        rows.append(cells)
    rep.say(f"Whole renders of one plane ({W}x{H} px, PSFs cached), by quality; load average {load0:.2f} "
            f"before, {load_average():.2f} after:")
    rep.say()
    rep.table(["target PSF px"] + [f"{q}: time (PSF, path)" for q in QUALITY], rows)
    out["renders"] = renders
    return out


def run_fn(run, path):
    return lambda: run(path)


def plot(path, size, batch, layers, width):
    fig, ax = plt.subplots(1, 4, figsize=(19, 4.4))
    if size:
        ax[0].loglog([d["mpx"] for d in size], [d["s"] for d in size], "o-", label="measured")
        ax[0].loglog([d["mpx"] for d in size], [d["estimate_s"] for d in size], "x--", label="plan estimate")
        ax[0].set_xlabel("megapixels")
        ax[0].set_ylabel("render time, s (PSFs cached)")
        ax[0].set_title("image size (same pitch, PSFs up to 127 px)")
        ax[0].legend(fontsize=8)
    ax[1].plot([d["batch"] for d in batch], [d["per_image"] for d in batch], "o-")
    ax[1].set_xlabel("batch size")
    ax[1].set_ylabel("seconds per image")
    ax[1].set_title("batch")
    ax[2].plot([d["layers"] for d in layers], [d["s"] for d in layers], "o-")
    ax[2].set_xlabel("used layers")
    ax[2].set_ylabel("render time, s")
    ax[2].set_title("used layers")
    for k, style in (("direct", "o-"), ("fft", "s-"), ("fft/2", "^--"), ("fft/4", "v--")):
        ax[3].loglog(width["width"], width[k], style, label=f"{k} (one 512^2 crop)")
    ax[3].axvline(7.5, color="grey", ls=":", lw=1, label="plan: direct up to 7 px")
    ax[3].set_xlabel("PSF width, px")
    ax[3].set_ylabel("convolution time, s")
    ax[3].set_title("convolution paths")
    ax[3].legend(fontsize=7)
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes, one round (tests)")
    ap.add_argument("--repeat", type=int, default=None, help="timed rounds (default 3)")
    ap.add_argument("--memory-gb", type=float, default=8.0, help="largest estimated peak memory to run")
    ap.add_argument("--out", type=Path, default=Path("bench_out"))
    ap.add_argument("--docs", type=Path, default=None,
                    help="Markdown file whose 'How cost grows' section to write (default "
                         "docs/benchmarks.md for a full run, none for --quick)")
    args = ap.parse_args(argv)
    quick = args.quick
    cfg = {"repeat": args.repeat or (1 if quick else 3), "memory_gb": args.memory_gb,
           "sizes": [256, 512] if quick else [256, 512, 1024, 2048, 4096],
           "batch_size": (256, 192) if quick else (512, 384), "batches": [1, 2] if quick else [1, 2, 4, 8],
           "layers_size": (256, 192) if quick else (512, 384),
           "layer_counts": [1, 4] if quick else [1, 2, 4, 8, 16, 26],
           "crop": 128 if quick else 512, "widths": [3, 9, 33] if quick else [3, 5, 7, 9, 11, 15, 21, 31, 63, 127, 255],
           "direct_max": 33 if quick else 31,
           "render_widths": [9, 41] if quick else [9, 31, 63, 127, 191]}
    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    args.out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    rep = Report()
    rep.say("# How cost grows" + (" (quick smoke run: numbers are not benchmarks)" if quick else ""))
    rep.say()
    rep.say(f"{cpu_name()}, torch {torch.__version__}, {torch.get_num_threads()} threads, "
            f"{time.strftime('%Y-%m-%d %H:%M')}; load average (1 min) at the start {load_average():.2f}.")
    rep.say()
    eye = hoa_eye(PUPIL_MM)
    cache = PSFCache()
    csv_rows: list[dict] = []
    size = part_size(rep, cfg, eye, cache, csv_rows)
    batch = part_batch(rep, cfg, eye, cache, csv_rows)
    layers = part_layers(rep, cfg, eye, cache, csv_rows)
    width = part_psf_width(rep, cfg, eye, csv_rows)
    rep.say(f"Total {time.perf_counter() - t_start:.0f} s; load average (1 min) at the end {load_average():.2f}.")
    png, csv_path = args.out / "scaling.png", args.out / "bench_scaling.csv"
    plot(png, size, batch, layers, width)
    with open(csv_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["part", "x", "config", "seconds"])
        w.writeheader()
        w.writerows(csv_rows)
    (args.out / "bench_scaling.md").write_text("\n".join(rep.lines) + "\n")
    docs = args.docs if args.docs is not None else (None if quick else Path("docs/benchmarks.md"))
    if docs is not None:
        figures = docs.parent / "figures"
        figures.mkdir(parents=True, exist_ok=True)
        for p in (png, csv_path):
            (figures / p.name).write_bytes(p.read_bytes())
        body = ["#" + ln if ln.startswith("#") else ln for ln in rep.lines[1:]]
        replace_section(docs, "## How cost grows",
                        "Produced by `.venv/bin/python scripts/bench_scaling.py` (tables as printed, raw "
                        "numbers in `figures/bench_scaling.csv`).\n\n" + __doc__.split("\n\n", 1)[1]
                        .split("    .venv")[0].strip() + "\n\n" + "\n".join(body).strip()
                        + "\n\n![how cost grows](figures/scaling.png)\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
