"""Occlusion against the layered ground truth (issue 9): vrtorch.render at
quality draft/default/high and the seed-style baselines (hard layers with and
without the Gaussian fill, at the default spacing) on the built-in layered
scenes, scored against render_planes_reference in linear light.

Regions (vrtorch.bench.metrics.regions): all; edges (pixels that see more
than one plane over the pupil or content hidden in the pinhole view, frame
border left out); away (the rest: one plane, all visible); determined (truth
independent of hidden content); determined edges (determined, more than one
plane). Each cell is PSNR dB / max error.

    .venv/bin/python scripts/bench_occlusion.py            # default sizes, 4096 pupil samples
    .venv/bin/python scripts/bench_occlusion.py --quick    # small and fast (tests)
    .venv/bin/python scripts/bench_occlusion.py --reference --width 128  # and quality='reference' (slow)

Writes bench_occlusion.md and bench_occlusion.json to --out (default: here).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchlib import Report, cpu_name  # noqa: E402

from vrtorch.bench.metrics import regions  # noqa: E402
from vrtorch.bench.occlusion import edge_coverage, methods_of, occlusion_cases, truth_of  # noqa: E402
from vrtorch.scenes.layered import layered_scene  # noqa: E402


def edge_brightness(image, truth, distance_m: float) -> float:
    """Mean of ``image`` over the pixels of the plane at ``distance_m`` (pinhole
    depth) that see another plane over the pupil, relative to the truth's: the
    brightness error of a blurred occluder's edge (0 is right)."""
    band = (truth.depth_m == distance_m) & truth.mixed & truth.in_frame
    band = band.expand_as(image)
    return float(image[band].mean() / truth.image[band].mean()) - 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small frames and few samples")
    ap.add_argument("--samples", type=int, default=None, help="pupil samples of the truth")
    ap.add_argument("--width", type=int, default=None, help="frame width (default: each scene's)")
    ap.add_argument("--channels", default="mono", choices=("mono", "rgb"))
    ap.add_argument("--reference", action="store_true",
                    help="also quality='reference' (the depth-map warp: minutes per scene)")
    ap.add_argument("--out", type=Path, default=Path("."))
    args = ap.parse_args(argv)
    samples = args.samples or (256 if args.quick else 4096)
    width = args.width or (64 if args.quick else None)
    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))

    rep = Report()
    rep.say("# Occlusion against the layered truth")
    rep.say()
    rep.say(f"CPU: {cpu_name()}, torch {torch.__version__}, {torch.get_num_threads()} threads; "
            f"truth: {samples} pupil samples (4 replicates), {args.channels} PSFs; "
            "cells: PSNR dB / max error in linear light.")
    rep.say()
    data = {"quick": args.quick, "samples": samples, "channels": args.channels, "cases": {}}
    for case in occlusion_cases():
        scene = layered_scene(case.scene, width=width, dtype=torch.float32)
        t0 = time.perf_counter()
        truth = truth_of(case, scene, samples=samples, channels=args.channels)
        t_truth = time.perf_counter() - t0
        qualities = ("draft", "default", "high") + (("reference",) if args.reference else ())
        methods = methods_of(case, scene, truth, channels=args.channels, qualities=qualities)
        names = list(regions(truth))
        counts = {k: int(v.sum()) for k, v in regions(truth).items()}
        rep.say(f"## {case.scene}: {case.description}")
        rep.say()
        rep.say(f"{scene.width}x{scene.height} px at {truth.pixel_arcmin:.3f} arcmin/px; planes "
                + ", ".join(f"{p.name} at {p.distance_m:g} m" for p in scene.planes)
                + f"; truth noise RMS {truth.noise_rms:.1e}, max {truth.noise_max:.1e} "
                f"({t_truth:.0f} s); layer spacing " + ", ".join(
                    f"{k.split()[-1]} {v['spacing']:.3f} D" for k, v in methods.items()
                    if v["spacing"] is not None))
        rep.say()
        nearest = min(p.distance_m for p in scene.planes)
        header = (["method"] + [f"{n} ({counts[n]} px)" for n in names]
                  + ["near edge brightness", "time s"])
        rows = []
        for name, entry in methods.items():
            s = entry["score"]
            rows.append([name] + [f"{s[n]['psnr']:.1f} / {s[n]['max']:.3f}" for n in names]
                        + [f"{100 * edge_brightness(entry['image'], truth, nearest):+.1f}%",
                           f"{entry['seconds']:.2f}"])
        rep.table(header, rows)
        entry = {"size": [scene.width, scene.height], "truth_noise_rms": truth.noise_rms,
                 "truth_seconds": t_truth,
                 "methods": {k: {"spacing": v["spacing"], "score": v["score"], "seconds": v["seconds"],
                                 "near_edge_brightness": edge_brightness(v["image"], truth, nearest)}
                             for k, v in methods.items()}}
        if case.scene == "white-over-black":
            white = next(i for i, p in enumerate(scene.planes) if p.name == "white square")
            cov = {k: edge_coverage(v["image"], truth, white) for k, v in methods.items()}
            cov_truth = edge_coverage(truth.image, truth, white)
            rep.say(f"Mean over the white square's blurred edge band (true coverage 5-95%): truth "
                    f"{cov_truth:.3f}; " + ", ".join(f"{k} {v:.3f}" for k, v in cov.items()))
            rep.say()
            entry["edge_coverage"] = {"truth": cov_truth, **cov}
        data["cases"][case.scene] = entry
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_occlusion.md").write_text("\n".join(rep.lines) + "\n")
    (args.out / "bench_occlusion.json").write_text(json.dumps(data, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
