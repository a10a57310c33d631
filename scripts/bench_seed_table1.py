#!/usr/bin/env python
"""The seed's Table 1 (Barsky et al. 2002), row by row, with vrtorch's time beside the seed's.

What the repository records of Table 1 (``scripts/bench_psf.py``,
``scripts/bench_render.py``, ``scripts/bench_jobs.py``, issues 2, 3 and 10) is
used as it stands; the per-figure rows below are rebuilt from it:

* the DPSF workload: 1 million rays into 26 DPSFs (0 .. 6.25 D every 0.25 D)
  of width up to 127 px, 26 s on a 2.4 GHz Pentium 4;
* figures 1, 4, 5a and 5b: 1024x768 images whose 26 DPSFs at 0.25 D (1M rays,
  up to 127 px) are 11 used by the scene, the convolution alone taking 1:46
  to 2:03 per image. The repository does not hold a separate time for each
  of these figures, so each row carries those two seed figures. The eyes are
  the seed-figures job's (``configs/jobs/seed-figures.yaml``): keratoconus
  (figure 1, 5 mm, the pupil its coefficients were measured over), an
  aberration-free eye (figure 4) and an eye before and after LASIK
  (figures 5a, 5b, built-in ``myope-3d`` and ``post-lasik``), at 5.7 mm;
  which eye is which figure is this script's reading of the seed.
  Scene: ``bench_render``'s (the room with its planes moved so that 11 of the
  26 layers are used, field 8.729 deg), each eye relaxed, mono PSFs.
* the rack focus, rows 6a-6c: 720x486 frames, a 23 degree field, a 100 mm
  lens at f/2.8, 136 DPSFs, 6 to 20 minutes a frame. Here: the dof picture on
  a ground plane from 10 m (top) to 1 m (bottom), focused at 10 m, 3.2 m and
  1 m, at the seed's spacing rule (1 arcmin / aperture) widened to
  ``MAX_LAYERS`` layers, RGB.

vrtorch is timed with its PSFs built in the call ("cold", a fresh eye) and
from a cache ("warm"), best of ``--repeat`` (rack-focus frames: one run
each), on this machine; the seed's
figures are from its 2002 Pentium 4.

    .venv/bin/python scripts/bench_seed_table1.py            # about a minute
    .venv/bin/python scripts/bench_seed_table1.py --quick    # seconds (tests)

Writes ``bench_seed_table1.md`` and ``bench_seed_table1.csv`` to ``--out``; a
full run also writes the section "The seed's Table 1" of ``docs/benchmarks.md``.
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchlib import Report, cpu_name, load_average, replace_section  # noqa: E402
from bench_psf import seed_workload  # noqa: E402
from bench_render import SEED_CONV_S, seed_scene  # noqa: E402

import vrtorch  # noqa: E402
from vrtorch.optics.camera import ThinLens  # noqa: E402
from vrtorch.optics.wavefront import Wavefront  # noqa: E402
from vrtorch.psf import PSFCache, as_wavefront, psf_stack  # noqa: E402
from vrtorch.rendering.settings import MAX_LAYERS  # noqa: E402
from vrtorch.scenes import get_scene  # noqa: E402

SEED_DPSF_S = 26.0
SEED_RACK_MIN = (6, 20)
SEED_RACK_DPSFS = 136
FOV_SEED = 8.729  # bench_render: the widest used PSF ~127 px at 1024 px
FIGURES = (("1", "keratoconus", "builtin:keratoconus", 5.0), ("4", "aberration-free", None, 5.7),
           ("5a", "before LASIK (myope-3d)", "builtin:myope-3d", 5.7),
           ("5b", "after LASIK (post-lasik)", "builtin:post-lasik", 5.7))
RACK = (("6a", 10.0), ("6b", 3.2), ("6c", 1.0))


def best(fn, repeat: int) -> tuple[float, object]:
    t, out = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        t = min(t, time.perf_counter() - t0)
    return t, out


def fmt(t: float) -> str:
    return f"{1e3 * t:.0f} ms" if t < 1 else f"{t:.2f} s"


def eye_of(spec: str | None, pupil_mm: float) -> Wavefront:
    if spec is None:
        return Wavefront(torch.zeros(6, dtype=torch.float64), pupil_mm, 555.0)
    return as_wavefront(vrtorch.load_patient(spec).wavefront, pupil_mm)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small frames, few rays, one run (tests)")
    ap.add_argument("--repeat", type=int, default=None, help="timed runs of each row (default 3)")
    ap.add_argument("--out", type=Path, default=Path("bench_out"))
    ap.add_argument("--docs", type=Path, default=None,
                    help="Markdown file whose \"The seed's Table 1\" section to write (default "
                         "docs/benchmarks.md for a full run, none for --quick)")
    args = ap.parse_args(argv)
    quick = args.quick
    repeat = args.repeat or (1 if quick else 3)
    W, H = (256, 192) if quick else (1024, 768)
    RW, RH = (180, 122) if quick else (720, 486)
    rays = 20_000 if quick else 1_000_000
    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    args.out.mkdir(parents=True, exist_ok=True)
    rep = Report()
    rep.say("# The seed's Table 1" + (" (quick smoke run: numbers are not benchmarks)" if quick else ""))
    rep.say()
    rep.say(f"{cpu_name()}, torch {torch.__version__}, {torch.get_num_threads()} threads, "
            f"{time.strftime('%Y-%m-%d %H:%M')}; load average (1 min) at the start {load_average():.2f}.")
    rep.say()
    rows, out = [], []
    seed_conv = "-".join(f"{t // 60:.0f}:{t % 60:02.0f}" for t in SEED_CONV_S)  # 1:46-2:03

    # The DPSF workload.
    eye, prox, pitch = seed_workload()
    t, st = best(lambda: psf_stack(eye.to(torch.float32), prox, pitch, rays=rays, channels="mono"), repeat)
    rows.append(["DPSFs alone", "Thibos mean HOA, 5.7 mm", "-", f"26 / {rays:,} / {st.size}", fmt(t), "-",
                 f"26 / 1,000,000 / 127", "26 s", f"{SEED_DPSF_S / t:.0f}x", f"{load_average():.2f}"])
    out.append({"row": "DPSFs", "cold_s": t, "seed_s": SEED_DPSF_S})

    # Figures 1, 4, 5a, 5b.
    image, depth = seed_scene(W, H)
    for fig, name, spec, pupil in FIGURES:
        wf = eye_of(spec, pupil).to(torch.float32)
        kw = dict(fov_deg=FOV_SEED, layer_spacing=0.25, channels="mono", quality="draft" if quick else "default")
        cache = PSFCache()
        t_cold, cold = best(lambda: vrtorch.render(image, depth, wf, **kw), repeat)
        vrtorch.render(image, depth, wf, psf_cache=cache, **kw)
        t_warm, _ = best(lambda: vrtorch.render(image, depth, wf, psf_cache=cache, **kw), repeat)
        r = cold.report
        widest = max(layer.psf_size for layer in r.layers)
        rows.append([f"figure {fig}", f"{name}, {pupil:g} mm", f"{W}x{H}",
                     f"{len(r.layers)} used / {r.plan.psf_request.rays:,} / {widest}",
                     fmt(t_cold), fmt(t_warm), "26 (11 used) / 1,000,000 / 127",
                     f"26 s + {seed_conv}", f"{(SEED_DPSF_S + SEED_CONV_S[0]) / t_cold:.0f}x", f"{load_average():.2f}"])
        out.append({"row": f"figure {fig}", "cold_s": t_cold, "warm_s": t_warm, "layers": len(r.layers),
                    "widest_px": widest, "seed_s": SEED_DPSF_S + SEED_CONV_S[0]})

    # Rack focus 6a-6c.
    scene = get_scene("dof", width=RW, height=RH)
    rows_p = torch.linspace(0.1, 1.0, RH).reshape(1, 1, RH, 1).expand(1, 1, RH, RW)
    rack_depth = (1 / rows_p).to(scene.image.dtype).contiguous()
    aperture_mm = 100 / 2.8
    spacing = max(2.91e-4 / (aperture_mm * 1e-3), 0.9 / (MAX_LAYERS - 2))
    cam = ThinLens(100.0, 2.8, math.inf, 36.0)
    cache = PSFCache()
    for row, focus_m in RACK:  # one run each: a frame takes seconds
        kw = dict(fov_deg=23.0, accommodation=1 / focus_m, layer_spacing=spacing, channels="rgb")
        t_cold, cold = best(lambda: vrtorch.render(scene.image, rack_depth, cam, **kw), 1)
        vrtorch.render(scene.image, rack_depth, cam, psf_cache=cache, **kw)
        t_warm, _ = best(lambda: vrtorch.render(scene.image, rack_depth, cam, psf_cache=cache, **kw), 1)
        r = cold.report
        widest = max(layer.psf_size for layer in r.layers)
        rows.append([f"rack focus {row}", f"100 mm f/2.8 at {focus_m:g} m", f"{RW}x{RH}",
                     f"{len(r.layers)} / closed-form disk / {widest}", fmt(t_cold), fmt(t_warm),
                     f"{SEED_RACK_DPSFS} / ? / ?", f"{SEED_RACK_MIN[0]}-{SEED_RACK_MIN[1]} min",
                     f"{SEED_RACK_MIN[0] * 60 / t_cold:.0f}x", f"{load_average():.2f}"])
        out.append({"row": f"rack {row}", "cold_s": t_cold, "warm_s": t_warm, "layers": len(r.layers),
                    "widest_px": widest, "seed_s": SEED_RACK_MIN[0] * 60})

    rep.table(["row", "optics", "size", "vrtorch DPSFs / rays / widest px", "vrtorch, PSFs built",
               "vrtorch, PSFs cached", "seed DPSFs / rays / width", "seed (Pentium 4, 2002)",
               "speed-up (cold, vs the seed's lower figure)", "load"], rows)
    rep.say(f"Rack-focus layer spacing {spacing:.4f} D (the seed's rule, 1 arcmin / {aperture_mm:.1f} mm, "
            f"gives {2.91e-4 / (aperture_mm * 1e-3):.4f} D, more than {MAX_LAYERS} layers over the 0.9 D "
            "of the ground plane); camera PSFs are the closed-form disk (no rays). The seed's rays and widths "
            "of rows 6a-6c are not recorded in the repository ('?').")
    rep.say()
    rep.say(f"Load average (1 min) at the end {load_average():.2f}.")
    with open(args.out / "bench_seed_table1.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(dict.fromkeys(k for o in out for k in o)))
        w.writeheader()
        w.writerows(out)
    (args.out / "bench_seed_table1.md").write_text("\n".join(rep.lines) + "\n")
    docs = args.docs if args.docs is not None else (None if quick else Path("docs/benchmarks.md"))
    if docs is not None:
        body = ["#" + ln if ln.startswith("#") else ln for ln in rep.lines[1:]]
        replace_section(docs, "## The seed's Table 1",
                        "Produced by `.venv/bin/python scripts/bench_seed_table1.py`.\n\n"
                        + __doc__.split("\n\n", 1)[1].split("    .venv")[0].strip() + "\n\n"
                        + "\n".join(body).strip() + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
