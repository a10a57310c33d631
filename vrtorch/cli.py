"""The ``vrtorch`` command line. It parses arguments and calls the library.

Every ``VrtorchError`` (bad file, bad value, bad shape) is printed as one line,
``vrtorch: error: ...``, with exit status 2; no traceback.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from vrtorch.errors import ConfigError, VrtorchError

DEFAULT_PATIENT = "builtin:thibos-average"


def parse_range(text: str) -> list[float]:
    """``"0:4:0.25"`` (start:stop:step, stop included) or ``"0,0.5,2"``."""
    try:
        if ":" in text:
            start, stop, step = (float(v) for v in text.split(":"))
            if step <= 0 or stop < start:
                raise ValueError
            n = int(round((stop - start) / step))
            values = [start + k * step for k in range(n + 1) if start + k * step <= stop + 1e-9]
        else:
            values = [float(v) for v in text.split(",")]
    except ValueError:
        raise ConfigError(f"--proximity: expected START:STOP:STEP with STEP > 0 and STOP >= START, "
                          f"or a comma list of diopters, got {text!r}") from None
    return [round(v, 10) for v in values]


def write_json(path: Path, data) -> Path:
    """Write JSON atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".json.part")
    with os.fdopen(fd, "w") as f:
        json.dump(data, f, indent=2)
    os.replace(tmp, path)
    return path


def cmd_psf(args) -> int:
    from vrtorch.config.loading import load_patient
    from vrtorch.figures import psf_contact_sheet
    from vrtorch.optics.wavefront import Wavefront
    from vrtorch.psf import psf_stack
    from vrtorch.psf.summary import psf_summary

    patient = load_patient(args.patient)
    eye = patient.wavefront if args.pupil_mm is None else patient.wavefront.rescale(args.pupil_mm)
    prox = parse_range(args.proximity)
    t0 = time.perf_counter()
    stack = psf_stack(eye, prox, args.pixel_arcmin, accommodation=args.accommodation,
                      method=args.method, rays=args.rays, channels=args.channels,
                      size=args.size, seed=args.seed, stiles_crawford=args.stiles_crawford)
    elapsed = time.perf_counter() - t0
    reference = None
    if args.method == "wave":  # Strehl needs the diffraction-limited PSF on the same grid
        perfect = Wavefront.from_zernike({}, pupil_mm=eye.pupil_mm, wavelength_nm=eye.wavelength_nm)
        reference = psf_stack(perfect, [0.0], args.pixel_arcmin, method="wave",
                              channels=args.channels, size=stack.size)
    summary = psf_summary(stack, eye, reference)
    summary.update(patient=patient.name, source=patient.source, seconds=round(elapsed, 3))
    out = Path(args.output)
    stack = replace(stack, meta={**stack.meta, "patient": patient.name})
    files = [stack.save(out / "psf_stack.npz"),
             psf_contact_sheet(stack, out / "contact_sheet.png", scale=args.scale, gamma=args.gamma,
                               title=f"{patient.name}: {eye.pupil_mm:g} mm pupil, {args.method}"),
             write_json(out / "summary.json", summary)]
    r = summary["refraction"]
    print(f"{patient.name}: {eye.pupil_mm:g} mm pupil, refraction {r['sphere_d']:+.2f} / "
          f"{r['cylinder_d']:+.2f} x {r['axis_deg']:.0f} (paraxial), HOA RMS "
          f"{summary['rms_um']['higher_order']:.3f} µm")
    print(f"{len(stack)} depths x {len(stack.channels)} channel(s), {stack.size}x{stack.size} px "
          f"at {args.pixel_arcmin:g} arcmin, {args.method}, {elapsed:.2f} s")
    for f in files:
        print(f"  wrote {f}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vrtorch", description="Vision-realistic rendering.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("psf", help="depth PSF stack of an eye: stack, contact sheet, summary")
    p.add_argument("patient", nargs="?", default=DEFAULT_PATIENT,
                   help=f"patient YAML or builtin:NAME (default {DEFAULT_PATIENT})")
    p.add_argument("--proximity", default="0:4:0.25",
                   help="diopters, START:STOP:STEP or a comma list (default 0:4:0.25)")
    p.add_argument("--pixel-arcmin", type=float, default=1.0, help="PSF pixel pitch, arcmin (default 1)")
    p.add_argument("--pupil-mm", type=float, default=None,
                   help="render pupil, mm (<= the measured one; default the measured one)")
    p.add_argument("--accommodation", type=float, default=0.0, help="diopters (default 0)")
    p.add_argument("--method", choices=("rays", "wave"), default="rays")
    p.add_argument("--rays", type=int, default=1_000_000, help="rays per wavelength group")
    p.add_argument("--channels", choices=("mono", "rgb"), default="mono")
    p.add_argument("--size", type=int, default=None, help="odd PSF width, px (default: fits)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--stiles-crawford", action="store_true", help="apodise the pupil")
    p.add_argument("--scale", choices=("shared", "tile"), default="shared",
                   help="contact-sheet intensity scale (default shared)")
    p.add_argument("--gamma", type=float, default=0.5, help="contact-sheet display gamma")
    p.add_argument("-o", "--output", default="out/psf", help="output folder (default out/psf)")
    p.set_defaults(run=cmd_psf)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except VrtorchError as e:
        print(f"vrtorch: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
