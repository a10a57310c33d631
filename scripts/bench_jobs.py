#!/usr/bin/env python
"""Benchmarks of batch jobs (vrtorch run): machinery overhead, workers, the rack focus.

1. Overhead: the same tasks (2 eyes x 4 focus distances on the room) run as a
   job (``run_job``: validation done before, manifest records, output hashes,
   the shared-stack prefetch, previews) against a plain loop that loads the
   scene once and calls ``render()`` with one PSF cache and writes each image
   (``write_image``). Best of N, interleaved; target: under 5%.
2. Workers: a job of 4 batches (4 eyes x 3 focus distances, room 640 px) with 1
   and with 2 local workers (forked processes; their start-up is included).
3. The seed's rack focus (Table 1, rows 6a-6c: 720x486 frames, a 23 degree
   field, a 100 mm lens at f/2.8, 136 DPSFs, 6 to 20 minutes a frame in
   2002): the dof scene's picture and depth as an image scene at 23 degrees,
   focus pulled over F frames (48) from 10 m to 1 m in diopters, at the seed's
   layer spacing rule (theta / aperture) widened to the renderer's cap of
   ``MAX_LAYERS`` layers. Reported: the shared stack's build time, seconds per
   frame, against the 2002 figures.

Usage::

    python scripts/bench_jobs.py [--out bench_out] [--quick]

Writes ``bench_jobs.md`` (the tables as printed) and ``bench_jobs.json`` under
``--out``. ``--quick`` is a smoke run (small images, few frames, one repeat)
whose numbers are not benchmarks.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import torch
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchlib import Report, cpu_name  # noqa: E402

from vrtorch import load_patient, load_scene, render  # noqa: E402
from vrtorch.io.depth import write_depth  # noqa: E402
from vrtorch.io.images import write_image  # noqa: E402
from vrtorch.jobs import load_job, run_job  # noqa: E402
from vrtorch.jobs.run import cpu_cores, manifest_name  # noqa: E402
from vrtorch.psf import PSFCache  # noqa: E402
from vrtorch.rendering.settings import MAX_LAYERS  # noqa: E402

SEED_MINUTES_PER_FRAME = (6, 20)  # Table 1, rows 6a-6c (2002)
SEED_DPSFS = 136


def _job(folder: Path, data: dict) -> Path:
    path = folder / f"{data['name']}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _fresh(path: Path) -> Path:
    shutil.rmtree(path, ignore_errors=True)
    return path


def overhead(rep: Report, work: Path, width: int, repeat: int) -> dict:
    eyes = ["myope-3d", "presbyope"]
    focus = [math.inf, 2.0, 1.0, 0.5]
    job = load_job(_job(work, {"name": "overhead", "scenes": [{"builtin": "room", "width": width}],
                               "eyes": [{"builtin": e} for e in eyes],
                               "focus": {"distances_m": ["inf" if f == math.inf else f for f in focus]},
                               "render": {"quality": "draft"}}), out=work / "job")

    machinery = []  # per job run: wall time outside the tasks' own work (load, render, write, PSF prefetch)

    def as_job():
        t0 = time.perf_counter()
        run_job(replace_folder(job, _fresh(work / "job")), quiet=True)
        wall = time.perf_counter() - t0
        records = [json.loads(line) for line in (work / "job" / manifest_name(None)).read_text().splitlines()]
        work_s = sum(r["timings"]["total_s"] for r in records if r["kind"] == "task") \
            + sum(r["seconds"] + r["plan_s"] for r in records if r["kind"] == "psf_stack")
        machinery.append((wall - work_s) / wall)

    def as_loop():
        out = _fresh(work / "loop")
        cache = PSFCache(max_bytes=1 << 30)
        scene = load_scene("builtin:room", width=width)
        for e in eyes:
            patient = load_patient(f"builtin:{e}")
            for f in focus:
                acc, _ = patient.wavefront.accommodation_for(f, patient.accommodation_max_d, channels="rgb")
                result = render(scene.image, scene.depth_m, patient.wavefront, fov_deg=scene.fov_deg,
                                accommodation=acc, quality="draft", psf_cache=cache)
                write_image(out / f"{e}_{f:g}.png", result.image[0], bits=8)

    times = {"job": [], "loop": []}
    for _ in range(repeat):
        for name, fn in (("loop", as_loop), ("job", as_job)):
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    best = {k: min(v) for k, v in times.items()}
    pct = 100 * (best["job"] / best["loop"] - 1)
    own = 100 * machinery[times["job"].index(best["job"])]
    rep.say(f"## 1. Job machinery against a render() loop ({len(job.tasks)} tasks, room {width} px, draft)")
    rep.say()
    rep.table(["run", "best s", "all s"], [[k, f"{best[k]:.3f}", ", ".join(f"{t:.3f}" for t in v)]
                                           for k, v in times.items()])
    rep.say(f"job against loop: {pct:+.1f}% (target < 5%){'' if pct < 5 else ' -- not met'}; the job "
            "builds each eye's PSFs for all its focus settings in one call, the loop as each render needs them")
    rep.say(f"job machinery alone (wall time outside the tasks' load, plan, render and write and the "
            f"shared PSF build: manifest, hashes, previews): {own:.1f}% of the job's time")
    rep.say()
    return {"tasks": len(job.tasks), "width": width, "seconds": times, "overhead_pct": pct,
            "machinery_pct": own}


def replace_folder(job, folder: Path):
    from dataclasses import replace

    return replace(job, folder=folder)


def workers(rep: Report, work: Path, width: int, repeat: int) -> dict:
    job = load_job(_job(work, {"name": "workers", "scenes": [{"builtin": "room", "width": width}],
                               "eyes": [{"builtin": e} for e in ("myope-3d", "presbyope", "astigmat",
                                                                 "keratoconus")],
                               "focus": {"distances_m": ["inf", 1.0, 0.5]},
                               "render": {"quality": "default"}}), out=work / "w")
    counts = [1, 2] if cpu_cores() >= 2 else [1]
    times = {n: [] for n in counts}
    for _ in range(repeat):
        for n in counts:
            t0 = time.perf_counter()
            run_job(replace_folder(job, _fresh(work / f"w{n}")), workers=n, quiet=True)
            times[n].append(time.perf_counter() - t0)
    best = {n: min(v) for n, v in times.items()}
    rep.say(f"## 2. Local workers ({len(job.tasks)} tasks in 4 batches, room {width} px, default quality; "
            f"{cpu_cores()} cores)")
    rep.say()
    rep.table(["workers", "threads each", "best s", "speed-up"],
              [[n, torch.get_num_threads() if n == 1 else max(1, cpu_cores() // n), f"{best[n]:.2f}",
                f"{best[1] / best[n]:.2f}x"] for n in counts])
    return {"tasks": len(job.tasks), "width": width, "cores": cpu_cores(),
            "seconds": {str(n): v for n, v in times.items()}}


def rack_focus(rep: Report, work: Path, width: int, frames: int) -> dict:
    height = round(width * 486 / 720)
    scene = load_scene("builtin:dof", width=width, height=height)
    near_d, far_d = 1.0, 0.1  # 1 m .. 10 m focus pull
    # The dof picture on a continuous depth ramp (a receding ground plane: proximity
    # linear in rows, 1 D at the bottom to 0.1 D at the top), so that every layer of
    # the range is used, as in the seed's rack focus (the built-in scene's planes
    # would use a dozen).
    rows = torch.linspace(far_d, near_d, height).reshape(1, height, 1).expand(1, height, width)
    write_image(work / "dof.exr", scene.image[0], bits=32)
    write_depth(work / "dof_depth.exr", 1 / rows)
    aperture_mm = 100 / 2.8
    seed_spacing = 2.91e-4 / (aperture_mm * 1e-3)  # dP = theta / p, theta = 1 arcmin
    scene_range = near_d - far_d
    spacing = max(seed_spacing, scene_range / (MAX_LAYERS - 2))
    job = load_job(_job(work, {
        "name": "rack", "scenes": [{"image": "dof.exr", "depth": "dof_depth.exr", "fov_deg": 23.0}],
        "cameras": [{"name": "lens", "focal_mm": 100, "f_number": 2.8}],
        "focus": {"sweep": {"from_m": 1 / far_d, "to_m": 1 / near_d, "frames": frames}},
        "render": {"quality": "default", "channels": "rgb", "layer_spacing": spacing},
        "output": {"name": "frame-{frame}", "animate": "focus"}}), out=_fresh(work / "rack"))
    t0 = time.perf_counter()
    summary = run_job(job, quiet=True)
    total = time.perf_counter() - t0
    records = [json.loads(line) for line in (job.folder / manifest_name(None)).read_text().splitlines()]
    stack = next(r for r in records if r["kind"] == "psf_stack")
    tasks = [r for r in records if r["kind"] == "task" and r["status"] == "done"]
    per_frame = [r["timings"]["total_s"] for r in tasks]
    layers = [r["plan"]["layers"] for r in tasks]
    built = sum(r["psf"]["slices_built"] for r in tasks)
    mean = sum(per_frame) / len(per_frame)
    rep.say(f"## 3. Rack focus: {width}x{height} px, 23 deg, 100 mm f/2.8, {frames} frames 10 m -> 1 m "
            "over a ground plane from 10 m to 1 m")
    rep.say()
    rep.say(f"layer spacing {spacing:.4f} D (the seed's rule gives {seed_spacing:.4f} D, "
            f"{scene_range / seed_spacing:.0f} layers over the scene; capped at {MAX_LAYERS} layers), "
            f"{min(layers)}-{max(layers)} layers a frame; one shared stack of {stack['slices']} slices "
            f"built in {stack['seconds']:.1f} s, then {built} slices built by the frames")
    rep.say()
    rep.table(["", "per frame", f"{frames} frames"],
              [["vrtorch (this machine, PSFs shared)", f"{mean:.2f} s",
                f"{total:.1f} s (incl. stack {stack['seconds']:.1f} s, previews)"],
               ["seed, Table 1 rows 6a-6c (2002)",
                f"{SEED_MINUTES_PER_FRAME[0]}-{SEED_MINUTES_PER_FRAME[1]} min",
                f"{SEED_MINUTES_PER_FRAME[0] * frames / 60:.1f}-{SEED_MINUTES_PER_FRAME[1] * frames / 60:.1f} h"]])
    rep.say(f"speed-up per frame: {SEED_MINUTES_PER_FRAME[0] * 60 / mean:.0f}x to "
            f"{SEED_MINUTES_PER_FRAME[1] * 60 / mean:.0f}x (the seed: {SEED_DPSFS} DPSFs)")
    rep.say()
    return {"width": width, "height": height, "frames": frames, "spacing_d": spacing,
            "seed_spacing_d": seed_spacing, "layers": layers, "stack": stack, "per_frame_s": per_frame,
            "total_s": total, "slices_built_by_frames": built, "failed": summary.failed}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench_out")
    parser.add_argument("--quick", action="store_true", help="smoke run: small, few frames, one repeat")
    parser.add_argument("--frames", type=int, default=48, help="rack-focus frames (default 48, the seed's sweep)")
    parser.add_argument("--sections", default="1,2,3", help="which sections to run, e.g. 3")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rep = Report()
    rep.say(f"# vrtorch jobs benchmark{' (quick: not a benchmark)' if args.quick else ''}")
    rep.say()
    rep.say(f"CPU: {cpu_name()}, {cpu_cores()} cores, torch {torch.__version__} "
            f"({torch.get_num_threads()} threads), load {os.getloadavg()[0]:.2f}")
    rep.say()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        sections = set(args.sections.split(","))
        data = {"quick": args.quick}
        if "1" in sections:
            data["overhead"] = overhead(rep, work, 96 if args.quick else 320, 1 if args.quick else 3)
        if "2" in sections:
            data["workers"] = workers(rep, work, 96 if args.quick else 640, 1 if args.quick else 2)
        if "3" in sections:
            data["rack_focus"] = rack_focus(rep, work, 96 if args.quick else 720, 3 if args.quick else args.frames)
    (out / "bench_jobs.md").write_text("\n".join(rep.lines) + "\n")
    (out / "bench_jobs.json").write_text(json.dumps(data, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
