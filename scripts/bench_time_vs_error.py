#!/usr/bin/env python
"""Render time against error, measured against the layered truth (issue 9, items 3 and 4).

Scenes: the built-in layered scenes (``vrtorch.bench.occlusion``: three
planes, window, white over black), each seen by its case's eye with the
Thibos 2002 mean higher-order aberrations (orders 3-4) added, so that ray
PSFs are not the closed-form disk; the three planes through the built-in
keratoconic eye (strong coma); and the built-in ``room`` as its own planes,
each with what nearer ones hide of it (``vrtorch.scenes.room.room_planes``,
moved as in ``scripts/bench_render.py``) with the Thibos mean eye at 5.7 mm,
at two pitches (PSFs up to ~30 and ~120 px). Truth: ``render_planes_reference`` (its
noise is printed). Every setting renders the truth's pinhole view and depth
map with PSFs built in the call (no cache: what a fresh eye costs); the
settings sweep one knob at a time from quality ``default`` (layer spacing as
a blur-diameter step in pixels, set directly, without the preset's cap on
the number of layers; soft or hard layers, ray count, rays or wave
optics, PSF crop energy, the coarser-grid path for wide PSFs) plus the three
presets. Baselines, timed in the same rounds: the seed exactly (hard layers at
the default spacing, 1M random rays, nearest-cell histograms, full PSFs,
Gaussian fill, ``seed_layers(splat="nearest")``), the same layered algorithm
written plainly with one ``kornia.filters.fft_conv`` per layer
(``bench_render.baseline_render``, PSFs built in the call) and the FFT floor
(only the ``rfft2``/``irfft2`` calls of the default plan's convolutions).

Errors in linear light (``vrtorch.bench.metrics``): PSNR (peak: the truth's
maximum) and maximum error over all pixels, near depth edges, and on the
determined pixels (truth independent of hidden content). Times: best of
``--repeat`` rounds after one round whose images are scored; every round runs
every setting of every scene, in a new order each round, so all of them see
the same machine load and none always follows the heaviest.

    .venv/bin/python scripts/bench_time_vs_error.py            # a few minutes
    .venv/bin/python scripts/bench_time_vs_error.py --quick    # seconds (tests)

Writes ``time_vs_error.csv``, ``time_vs_error.png`` and ``bench_time_vs_error.md``
to ``--out``; a full run also writes them to ``docs/figures`` and the section
"Time against error" of ``docs/benchmarks.md`` (``--docs`` to choose).
"""
from __future__ import annotations

import argparse
import csv
import math
import random
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchlib import Report, cpu_name, load_average, replace_section  # noqa: E402
from bench_render import baseline_render, crop_slice, hoa_eye, seed_planes  # noqa: E402

from vrtorch import load_patient  # noqa: E402
from vrtorch.bench.baselines import seed_layers  # noqa: E402
from vrtorch.bench.metrics import score  # noqa: E402
from vrtorch.bench.occlusion import occlusion_cases  # noqa: E402
from vrtorch.optics.population import THIBOS_2002, thibos_mean_eye  # noqa: E402
from vrtorch.optics.wavefront import Wavefront  # noqa: E402
from vrtorch.optics.zernike import num_terms  # noqa: E402
from vrtorch.psf import psf_stack  # noqa: E402
from vrtorch.psf.stack import ARCMIN_RAD  # noqa: E402
from vrtorch.rendering.inputs import pixel_arcmin_for, proximity_map  # noqa: E402
from vrtorch.rendering.layers import layer_census, layer_coordinate  # noqa: E402
from vrtorch.rendering.pipeline import render_plan  # noqa: E402
from vrtorch.rendering.plan import plan_render  # noqa: E402
from vrtorch.rendering.planes import render_planes_reference  # noqa: E402
from vrtorch.rendering.settings import QUALITY  # noqa: E402
from vrtorch.scenes.layered import layered_scene  # noqa: E402

REGIONS = ("all", "edges", "determined")
ROOM_FOV_DEG = 8.729  # bench_render's seed configuration: the widest PSF ~ 1/8 of the width
SEED_RAYS = 1_000_000

# One knob at a time from quality "default" (its values: step 2 px, soft, 1M rays,
# rays, crop 0.999, coarse grid from radius 96 px), then the presets.
SETTINGS = {
    "draft": {"quality": "draft"}, "default": {}, "high": {"quality": "high"},
    "step 0.5 px": {"step_px": 0.5}, "step 1 px": {"step_px": 1.0}, "step 4 px": {"step_px": 4.0},
    "step 8 px": {"step_px": 8.0},
    "hard layers": {"assignment": "hard"},
    "10k rays": {"rays": 10_000}, "100k rays": {"rays": 100_000}, "4M rays": {"rays": 4_000_000},
    "wave optics": {"method": "wave"},
    "crop 0.99": {"crop": 0.99}, "crop 0.9999": {"crop": 0.9999},
    "coarse grid from r 8": {"lowres": 4}, "coarse grid from r 32": {"lowres": 16},
    "step 1 px, 100k rays": {"step_px": 1.0, "rays": 100_000},
}
QUICK_SETTINGS = ("draft", "default", "high", "step 4 px", "hard layers", "10k rays", "crop 0.99",
                  "coarse grid from r 8")
TIMES = ("built", "cached")  # PSFs built in the call (a fresh eye), or already at hand
BASELINES = ("seed exact", "kornia fft_conv")
QUICK_CASES = ("three-planes", "window", "room")
QUICK_RAYS = 20_000


@dataclass(frozen=True)
class Case:
    name: str
    planes: tuple
    eye: Wavefront
    accommodation: float
    fov_deg: float
    width: int
    height: int
    description: str


def with_hoa(eye: Wavefront) -> Wavefront:
    """``eye`` plus the Thibos 2002 mean higher-order aberrations (orders 3-4) at its pupil."""
    hoa = thibos_mean_eye(eye.pupil_mm, statistics=THIBOS_2002.up_to(4)).coefficients.clone()
    hoa[:num_terms(2)] = 0
    c = torch.zeros(max(len(hoa), len(eye.coefficients)), dtype=torch.float64)
    c[:len(eye.coefficients)] += eye.coefficients.double()
    c[:len(hoa)] += hoa
    return Wavefront(c, eye.pupil_mm, eye.wavelength_nm)


def cases(width: int | None) -> list[Case]:
    out = []
    for oc in occlusion_cases():
        s = layered_scene(oc.scene, width=width, dtype=torch.float32)
        out.append(Case(oc.scene, s.planes, with_hoa(oc.eye()), oc.accommodation, s.fov_deg, s.width,
                        s.height, oc.description + ", Thibos mean HOA"))
    # A strongly aberrated eye, where ray PSFs are far from disks.
    s = layered_scene("three-planes", width=width, dtype=torch.float32)
    kc = load_patient("builtin:keratoconus").wavefront
    out.append(Case("three-planes, keratoconus", s.planes, kc, 0.0, s.fov_deg, s.width, s.height,
                    f"the built-in keratoconic eye ({kc.pupil_mm:g} mm pupil, far point "
                    f"{-1 / kc.refraction().M:.2f} m), relaxed"))
    W = width or 256
    H = max(64, round(W * 9 / 16))  # the built-in room is at least 64 px each way
    # The room's own planes, with what nearer planes hide of them (its view is seed_scene).
    out.append(Case("room", seed_planes(W, H, W // 6), hoa_eye(), 0.0, ROOM_FOV_DEG, W, H,
                    "the room's six planes at 0.3 m .. inf (bench_render), 5.7 mm pupil, "
                    "Thibos mean HOA, relaxed"))
    # The same at a 4x finer pitch, the seed's 1024 px one: PSFs up to ~127 px wide.
    out.append(Case("room, wide PSFs", seed_planes(W, H, W // 3), hoa_eye(), 0.0,
                    ROOM_FOV_DEG / 4, W, H, "the room at the pitch of bench_render's 1024 px run "
                    "(PSFs up to ~127 px), 5.7 mm pupil, Thibos mean HOA, relaxed"))
    return out


def vrtorch_fn(case: Case, image, depth, setting: dict, max_rays: int | None = None):
    """A callable rendering ``image`` with ``setting`` (PSFs built in the call),
    with at most ``max_rays`` rays if given (the quick smoke run)."""
    quality = setting.get("quality", "default")
    spacing = None
    if "step_px" in setting:
        pitch_mrad = pixel_arcmin_for(case.fov_deg, case.width) * ARCMIN_RAD * 1e3
        spacing = setting["step_px"] * pitch_mrad / case.eye.pupil_mm

    def run():
        plan = plan_render(image, depth, case.eye, fov_deg=case.fov_deg, accommodation=case.accommodation,
                           layer_spacing=spacing, method=setting.get("method"), channels="mono",
                           quality=quality, assignment=setting.get("assignment", "soft"),
                           generator=torch.Generator().manual_seed(0))
        # Ray count, crop and coarse-grid threshold are preset values; the sweep sets them
        # on the plan (the fields render reads), one at a time.
        request = plan.psf_request
        if "rays" in setting or max_rays:
            request = replace(request, rays=min(setting.get("rays", request.rays), max_rays or math.inf))
        if "crop" in setting:
            request = replace(request, crop_energy=setting["crop"])
            plan = replace(plan, crop_energy=setting["crop"])
        if "lowres" in setting:
            plan = replace(plan, lowres_radius=setting["lowres"])
        r = render_plan(replace(plan, psf_request=request), image, depth, case.eye)
        return r.image, r.report.psf_seconds, r.report
    return run


def baseline_fns(case: Case, image, depth, spacing: float, rays: int) -> dict:
    pixel_arcmin = pixel_arcmin_for(case.fov_deg, case.width)

    def seed():
        t = {}
        out = seed_layers(image, depth, case.eye, fov_deg=case.fov_deg, layer_spacing=spacing,
                          accommodation=case.accommodation, fill=True, channels="mono", rays=rays,
                          splat="nearest", timings=t)
        return out, t["psf"], None

    def kornia():
        t0 = time.perf_counter()
        ks = layer_census(layer_coordinate(proximity_map(depth), 0.0, spacing), True)[0]
        st = psf_stack(case.eye.to(image.dtype), [k * spacing for k in ks], pixel_arcmin,
                       accommodation=case.accommodation, rays=min(rays, QUALITY["default"].rays), channels="mono",
                       seed=0, chromatic_aberration=True)
        psfs = {k: crop_slice(st.psf[i], QUALITY["default"].crop_energy) for i, k in enumerate(ks)}
        t_psf = time.perf_counter() - t0
        return baseline_render(image, depth, psfs, spacing=spacing), t_psf, None
    return {"seed exact": seed, "kornia fft_conv": kornia}


def fft_floor_fn(plan, C: int):
    """The bare ``rfft2`` and ``irfft2`` calls of ``plan``'s FFT convolutions
    (premultiplied colour and coverage, batched by FFT size as render does)."""
    ch = C + plan.psf_channels
    shapes: dict[tuple[int, int], int] = {}
    for job in plan.jobs():
        if job.fft_shape:
            shapes[job.fft_shape] = shapes.get(job.fft_shape, 0) + ch
    data = {s: torch.rand((n, *s)) for s, n in shapes.items()}

    def run():
        for (n1, n2), x in data.items():
            torch.fft.irfft2(torch.fft.rfft2(x), s=(n1, n2))
        return None, 0.0, None
    return run, sum(shapes.values()), len(plan.layers)


def pareto(points: list[tuple[float, float, str]]) -> list[tuple[float, float, str]]:
    """The points no other point beats in both time (lower) and PSNR (higher), by time."""
    front, best = [], -math.inf
    for t, q, name in sorted(points, key=lambda p: (p[0], -p[1])):
        if q > best:
            front.append((t, q, name))
            best = q
    return front


def front_time_at(points, psnr: float) -> tuple[float, str]:
    """Least time among ``points`` (time, psnr, name) reaching at least ``psnr``."""
    t, _, name = min((p for p in points if p[1] >= psnr - 1e-9), key=lambda p: p[0])
    return t, name


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny frames, few settings, one round (tests)")
    ap.add_argument("--width", type=int, default=None, help="frame width (default: each scene's, room 256)")
    ap.add_argument("--samples", type=int, default=None, help="pupil samples of the truth (default 2048)")
    ap.add_argument("--repeat", type=int, default=None, help="timed rounds (default 5)")
    ap.add_argument("--out", type=Path, default=Path("bench_out"))
    ap.add_argument("--docs", type=Path, default=None,
                    help="Markdown file whose 'Time against error' section to write (default "
                         "docs/benchmarks.md for a full run, none for --quick)")
    args = ap.parse_args(argv)
    quick = args.quick
    width = args.width or (64 if quick else None)
    samples = args.samples or (64 if quick else 2048)
    repeat = args.repeat or (1 if quick else 5)
    settings = {k: SETTINGS[k] for k in (QUICK_SETTINGS if quick else SETTINGS)}
    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    args.out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    rep = Report()
    rep.say("# Time against error" + (" (quick smoke run: numbers are not benchmarks)" if quick else ""))
    rep.say()
    rep.say(f"{cpu_name()}, torch {torch.__version__}, {torch.get_num_threads()} threads, "
            f"{time.strftime('%Y-%m-%d %H:%M')}; load average (1 min) at the start {load_average():.2f}. "
            f"Truth: render_planes_reference, {samples} pupil samples (4 replicates), mono PSFs; "
            f"every method mono PSFs on the RGB pinhole view. Times: 'built' with the PSFs built in the "
            f"call (a fresh eye), 'cached' the same run less its PSF building (PSFs at hand).")
    rep.say()

    runs = []  # one per case: inputs, truth, callables
    for case in [c for c in cases(width) if not quick or c.name in QUICK_CASES]:
        t0 = time.perf_counter()
        truth = render_planes_reference(case.planes, case.eye, fov_deg=case.fov_deg, width=case.width,
                                        height=case.height, accommodation=case.accommodation,
                                        samples=samples, channels="mono")
        t_truth = time.perf_counter() - t0
        image, depth = truth.pinhole, truth.depth_m
        fns = {name: vrtorch_fn(case, image, depth, s, QUICK_RAYS if quick else None)
               for name, s in settings.items()}
        first = {name: fn() for name, fn in fns.items()}  # warm-up round, scored
        spacing = first["default"][2].spacing
        base = baseline_fns(case, image, depth, spacing, QUICK_RAYS if quick else SEED_RAYS)
        first.update({name: fn() for name, fn in base.items()})
        floor, floor_channels, floor_layers = fft_floor_fn(first["default"][2].plan, image.shape[1])
        floor()
        fns.update(base)
        fns["FFT floor"] = floor
        print(f"[{time.perf_counter() - t_start:.0f} s] {case.name}: truth {t_truth:.0f} s, scored",
              file=sys.stderr, flush=True)
        runs.append({"case": case, "truth": truth, "t_truth": t_truth, "fns": fns,
                     "reports": {name: v[2] for name, v in first.items()},
                     "scores": {name: score(v[0], truth) for name, v in first.items()},
                     "times": {name: [] for name in fns}, "floor": (floor_channels, floor_layers)})
    load0 = load_average()
    for i in range(repeat):
        print(f"[{time.perf_counter() - t_start:.0f} s] timed round {i + 1} of {repeat}", file=sys.stderr, flush=True)
        for run in runs:
            # A new order each round: whatever runs right after the heavy baselines
            # (1M-ray PSFs) runs slower, and in a fixed order that was always the presets.
            order = list(run["fns"].items())
            random.Random(i).shuffle(order)
            for name, fn in order:
                t0 = time.perf_counter()
                psf = fn()[1]
                dt = time.perf_counter() - t0
                run["times"][name].append((dt, dt - psf))
    load1 = load_average()
    rep.say(f"Timed rounds: {repeat} (best of them), load average (1 min) {load0:.2f} before and "
            f"{load1:.2f} after.")
    rep.say()

    methods = list(settings) + list(BASELINES)
    rows_csv = []
    for run in runs:
        run["best"] = {k: {t: min(v[i] for v in vs) for i, t in enumerate(TIMES)} for k, vs in run["times"].items()}
    for run in runs:
        case, truth, best = run["case"], run["truth"], run["best"]
        rep.say(f"## {case.name}: {case.description}")
        rep.say()
        r0 = run["reports"]["default"]
        rep.say(f"{case.width}x{case.height} px at {truth.pixel_arcmin:.3f} arcmin/px, accommodation "
                f"{case.accommodation:.3g} D, widest PSF at default {max(lr.psf_size for lr in r0.layers)} px; "
                f"truth {run['t_truth']:.0f} s, noise RMS {truth.noise_rms:.1e}; FFT floor "
                f"{1e3 * best['FFT floor']['built']:.1f} ms ({run['floor'][0]} channel transforms, "
                f"{run['floor'][1]} layers of the default plan).")
        rep.say()
        rows = []
        for name in methods:
            s, r = run["scores"][name], run["reports"][name]
            layers = len(r.layers) if r else ""
            paths = ", ".join(sorted({lr.path for lr in r.layers})) if r else ""
            spacing = (r or r0).spacing
            rows.append([name, f"{1e3 * best[name]['built']:.0f}", f"{1e3 * best[name]['cached']:.0f}", layers,
                         paths, f"{spacing:.3f}"] + [f"{s[g]['psnr']:.1f} / {s[g]['max']:.3f}" for g in REGIONS])
            rows_csv.append({"scene": case.name, "method": name,
                             "kind": "baseline" if name in BASELINES else "vrtorch",
                             "time_built_s": best[name]["built"], "time_cached_s": best[name]["cached"],
                             "times_built_s": " ".join(f"{t[0]:.4f}" for t in run["times"][name]),
                             "layers": layers, "paths": paths, "spacing_d": spacing,
                             **{f"psnr_{g.replace(' ', '_')}": s[g]["psnr"] for g in s},
                             **{f"max_{g.replace(' ', '_')}": s[g]["max"] for g in s}})
        rows_csv.append({"scene": case.name, "method": "FFT floor", "kind": "floor",
                         "time_built_s": best["FFT floor"]["built"], "time_cached_s": best["FFT floor"]["cached"],
                         "times_built_s": " ".join(f"{t[0]:.4f}" for t in run["times"]["FFT floor"])})
        rep.table(["method", "ms, PSFs built", "ms, cached", "layers", "paths", "spacing D"]
                  + [f"{g}: dB / max" for g in REGIONS], rows)

    # Over the scenes: summed time, mean PSNR and worst max error per region.
    total = {t: {m: sum(run["best"][m][t] for run in runs) for m in methods + ["FFT floor"]} for t in TIMES}
    mean = {m: {g: sum(run["scores"][m][g]["psnr"] for run in runs) / len(runs) for g in REGIONS}
            for m in methods}
    worst = {m: {g: max(run["scores"][m][g]["max"] for run in runs) for g in REGIONS} for m in methods}
    fronts = {(t, g): pareto([(total[t][m], mean[m][g], m) for m in methods]) for t in TIMES for g in REGIONS}
    rep.say(f"## All {len(runs)} scenes: summed best time, mean PSNR and worst max error")
    rep.say()
    rows = []
    for m in sorted(methods, key=lambda m: total["built"][m]):
        on = "; ".join(f"{t}: " + ", ".join(g for g in REGIONS if any(p[2] == m for p in fronts[t, g]))
                       for t in TIMES if any(any(p[2] == m for p in fronts[t, g]) for g in REGIONS))
        rows.append([m, f"{1e3 * total['built'][m]:.0f}", f"{1e3 * total['cached'][m]:.0f}",
                     f"{total['built'][m] / total['built']['default']:.2f}"]
                    + [f"{mean[m][g]:.1f} / {worst[m][g]:.3f}" for g in REGIONS] + [on or "-"])
    rep.table(["method", "ms (sum), PSFs built", "ms (sum), cached", "built / default"]
              + [f"{g}: dB / max" for g in REGIONS] + ["on the front of"], rows)
    rep.say(f"FFT floor (the default plans' bare FFTs): {1e3 * total['built']['FFT floor']:.0f} ms summed, "
            f"{total['built']['FFT floor'] / total['cached']['default']:.2f} of default's time with PSFs cached.")
    rep.say()

    rep.say("### The presets against the measured front")
    rep.say()
    rows, checks = [], {}
    for q in ("draft", "default", "high"):
        for t in TIMES:
            cells = [q, t, f"{1e3 * total[t][q]:.0f}"]
            for g in REGIONS:
                t_front, who = front_time_at([(total[t][m], mean[m][g], m) for m in methods], mean[q][g])
                checks[q, t, g] = total[t][q] / t_front
                cells.append(f"{mean[q][g]:.1f} dB: {1e3 * t_front:.0f} ms ({who}), x{checks[q, t, g]:.2f}")
            rows.append(cells)
    rep.table(["preset", "time", "ms (sum)"] + [f"{g}: fastest at its PSNR, preset / fastest" for g in REGIONS],
              rows)
    for t in TIMES:
        ok = all(checks["default", t, g] <= 1.10 for g in REGIONS)
        ratios = ", ".join(f"{g} {checks['default', t, g]:.2f}" for g in REGIONS)
        rep.say(f"Default within 10% of the front's time at its error, PSFs {t}: {'yes' if ok else 'NO'} "
                f"(ratios {ratios}).")
    rep.say()

    rep.say(f"Total {time.perf_counter() - t_start:.0f} s; load average (1 min) at the end {load_average():.2f}.")
    csv_path = args.out / "time_vs_error.csv"
    keys = list(dict.fromkeys(k for row in rows_csv for k in row))
    with open(csv_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows_csv)
    png = args.out / "time_vs_error.png"
    plot(png, methods, total, mean, fronts, len(runs))
    (args.out / "bench_time_vs_error.md").write_text("\n".join(rep.lines) + "\n")
    docs = args.docs if args.docs is not None else (None if quick else Path("docs/benchmarks.md"))
    if docs is not None:
        write_docs(docs, rep.lines, csv_path, png)
    return 0


def plot(path: Path, methods, total, mean, fronts, n_cases: int) -> None:
    fig, axes = plt.subplots(len(TIMES), len(REGIONS), figsize=(5.2 * len(REGIONS), 4.4 * len(TIMES)))
    for row, t in zip(axes, TIMES):
        for ax, g in zip(row, REGIONS):
            for m in methods:
                base = m in BASELINES
                preset = m in ("draft", "default", "high")
                ax.semilogx(total[t][m], mean[m][g], "s" if base else ("*" if preset else "o"),
                            ms=10 if preset else 5,
                            color="tab:red" if base else ("tab:green" if preset else "tab:blue"))
                ax.annotate(m, (total[t][m], mean[m][g]), fontsize=6, xytext=(3, 2), textcoords="offset points")
            f = fronts[t, g]
            ax.step([p[0] for p in f], [p[1] for p in f], where="post", color="k", lw=1, alpha=0.6,
                    label="Pareto front")
            ax.axvline(total["built"]["FFT floor"], color="grey", ls=":", lw=1, label="FFT floor (default plans)")
            ax.set_xlabel(f"time, s (sum of best over {n_cases} scenes, PSFs {t})")
            ax.set_ylabel(f"mean PSNR, dB ({g})")
            ax.set_title(f"{g} pixels, PSFs {t}")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7, loc="upper left")
    fig.suptitle("vrtorch settings (blue), presets (green stars), seed exact and kornia baselines (red)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_docs(docs: Path, lines: list[str], csv_path: Path, png: Path) -> None:
    figures = docs.parent / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    for p in (csv_path, png):
        (figures / p.name).write_bytes(p.read_bytes())
    body = ["#" + ln if ln.startswith("#") else ln for ln in lines[1:]]
    text = ("Produced by `.venv/bin/python scripts/bench_time_vs_error.py` (one command, a few minutes; "
            "tables as printed, raw numbers in `figures/time_vs_error.csv`).\n\n" + __doc__.split("\n\n", 1)[1]
            .split("    .venv")[0].strip() + "\n\n" + "\n".join(body).strip()
            + "\n\n![time against error](figures/time_vs_error.png)\n")
    replace_section(docs, "## Time against error", text)


if __name__ == "__main__":
    raise SystemExit(main())
