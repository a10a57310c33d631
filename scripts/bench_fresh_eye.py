#!/usr/bin/env python
"""The PSF phase's share of a render with a fresh eye (issue 9, item 5).

Renders the built-in room at ``--width`` (default 1024) through ``--eyes``
random Thibos eyes (5 mm pupil), each new to the call (no cache), at
quality ``default``, and prints the PSF time, the render time and their
ratio per eye. Target: PSFs under 25% of the render. To compare two
versions side by side, run it with each one's environment in turn.

    .venv/bin/python scripts/bench_fresh_eye.py [--width 1024] [--eyes 4] [--threads N] [--out DIR]

Writes ``bench_fresh_eye.md`` (the table as printed) under ``--out``.
``--quick``: a 128 px smoke run of one eye.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path

import torch

import vrtorch
from vrtorch import load_scene, random_eye, render


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=1024)
    ap.add_argument("--eyes", type=int, default=4)
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", type=Path, default=Path("bench_out"))
    ap.add_argument("--quick", action="store_true", help="smoke run: 128 px, one eye")
    args = ap.parse_args(argv)
    if args.quick:
        args.width, args.eyes = 128, 1
    lines = []

    def say(text: str) -> None:
        print(text, flush=True)
        lines.append(text)

    torch.set_num_threads(args.threads)
    scene = load_scene("builtin:room", width=args.width)
    H, W = scene.image.shape[-2:]
    say(f"vrtorch {vrtorch.__version__}, torch {torch.__version__} ({args.threads} threads); room {W}x{H}, "
          f"quality default, load average {os.getloadavg()[0]:.2f}")
    say("| eye | PSFs ms | render ms | PSF share | layers | widest PSF px |")
    say("|---|---|---|---|---|---|")
    render(scene.image, scene.depth_m, random_eye(99, pupil_mm=5.0, dtype=torch.float32),
           fov_deg=scene.fov_deg)  # warm-up
    shares = []
    for k in range(args.eyes):
        eye = random_eye(torch.Generator().manual_seed(k), pupil_mm=5.0, dtype=torch.float32)
        r = render(scene.image, scene.depth_m, eye, fov_deg=scene.fov_deg).report
        shares.append(r.psf_seconds / r.total_seconds)
        say(f"| {k} | {1e3 * r.psf_seconds:.0f} | {1e3 * r.total_seconds:.0f} | {100 * shares[-1]:.0f}% | "
              f"{len(r.layers)} | {max(layer.psf_size for layer in r.layers)} |")
    say(f"median PSF share {100 * statistics.median(shares):.0f}% (target < 25%)")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_fresh_eye.md").write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
