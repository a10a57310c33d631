"""The ``vrtorch`` command line. It parses arguments and calls the library.

Every ``VrtorchError`` (bad file, bad value, bad shape) and every argument
argparse refuses is printed as one line, ``vrtorch: error: ...``, with exit
status 2; no traceback. Ctrl-C prints ``vrtorch: interrupted`` and exits 130
(128 + SIGINT); files are written atomically, so none is left half-written.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

from vrtorch.allocator import keep_freed_memory
from vrtorch.errors import ArgumentError, ConfigError, VrtorchError

DEFAULT_PATIENT = "builtin:thibos-average"
DEFAULT_RENDER_PATIENTS = ("builtin:emmetrope", "builtin:myope-3d", "builtin:presbyope",
                           "builtin:keratoconus")
CACHE_FOLDER_BYTES = 2 << 30  # the persistent PSF cache's files, least recently used deleted beyond
MAX_PROXIMITIES = 10_000_000  # values a --proximity range may expand to (psf_stack bounds memory)


class _Parser(argparse.ArgumentParser):
    """argparse, but its errors are one line like every other error of the command."""

    def error(self, message):
        self.exit(2, f"vrtorch: error: {message} (see `{self.prog} --help`)\n")


def _integer(text: str) -> int:
    """An integer flag's value; ``1e6`` is accepted as 1000000."""
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not value.is_integer():  # also NaN and infinity
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}")
    return int(value)


def parse_range(text: str) -> list[float]:
    """``"0:4:0.25"`` (start:stop:step, stop included) or ``"0,0.5,2"``."""
    bad = ArgumentError(f"--proximity: expected START:STOP:STEP with finite values, STEP > 0 and "
                        f"STOP >= START, or a comma list of diopters, got {text!r}")
    try:
        if ":" in text:
            start, stop, step = (float(v) for v in text.split(":"))
            if not (math.isfinite(start) and math.isfinite(stop) and step > 0 and stop >= start):
                raise bad
            n = round((stop - start) / step)
            if n >= MAX_PROXIMITIES:
                raise ArgumentError(f"--proximity: expected at most {MAX_PROXIMITIES:,} values, "
                                    f"got {n + 1:,} from {text!r}")
            values = [start + k * step for k in range(n + 1) if start + k * step <= stop + 1e-9]
        else:
            values = [float(v) for v in text.split(",")]
    except ValueError:
        raise bad from None
    return [round(v, 10) for v in values]


def write_json(path: Path, data) -> Path:
    """Write JSON atomically."""
    from vrtorch.io.atomic import write_text

    return write_text(path, json.dumps(data, indent=2))


def cmd_psf(args) -> int:
    from vrtorch.config.loading import load_patient
    from vrtorch.figures import check_contact_sheet_args, psf_contact_sheet
    from vrtorch.psf import psf_stack
    from vrtorch.psf.summary import psf_summary

    check_contact_sheet_args(args.scale, args.gamma)  # before the work, not after the first file
    patient = load_patient(args.patient)
    eye = patient.wavefront if args.pupil_mm is None else patient.wavefront.rescale(args.pupil_mm)
    prox = parse_range(args.proximity)
    limit = None if args.memory_gb is None else args.memory_gb * 1e9
    t0 = time.perf_counter()
    stack = psf_stack(eye, prox, args.pixel_arcmin, accommodation=args.accommodation,
                      method=args.method, rays=args.rays, channels=args.channels,
                      size=args.size, seed=args.seed, stiles_crawford=args.stiles_crawford,
                      memory_limit_bytes=limit)
    elapsed = time.perf_counter() - t0
    if stack.size < stack.meta["support_px"]:
        # A window would crop the PSF, and every number of summary.json would describe
        # the cropped one: refuse rather than write a stack and a summary that disagree.
        raise ArgumentError(f"--size: {stack.size} px crops the PSF, which needs "
                            f"{stack.meta['support_px']} px at {args.pixel_arcmin:g} arcmin/px; pass "
                            f"--size {stack.meta['support_px']} or more, or leave it out")
    summary = psf_summary(stack, eye)
    summary.update(patient=patient.name, source=patient.source, seconds=round(elapsed, 3))
    out = Path(args.output)
    stack = replace(stack, meta={**stack.meta, "patient": patient.name})
    files = [stack.save(out / "psf_stack.npz"),
             psf_contact_sheet(stack, out / "contact_sheet.png", scale=args.scale, gamma=args.gamma,
                               title=f"{patient.name}: {eye.pupil_mm:g} mm pupil, {args.method}"),
             write_json(out / "summary.json", summary)]
    r = summary["refraction"]
    print(f"{patient.name}: {eye.pupil_mm:g} mm pupil, refraction {r['sphere_d']:+.2f} / "
          f"{r['cylinder_d']:+.2f} x {r['axis_deg']:.0f} (paraxial, at {eye.wavelength_nm:g} nm), HOA RMS "
          f"{summary['rms_um']['higher_order']:.3f} µm")
    print(f"{len(stack)} depths x {len(stack.channels)} channel(s), {stack.size}x{stack.size} px "
          f"at {args.pixel_arcmin:g} arcmin, {args.method}, {elapsed:.2f} s")
    for f in files:
        print(f"  wrote {f}")
    return 0


def _parse_camera(text: str, focus_m: float | None, sensor_mm: float):
    from vrtorch.optics.camera import ThinLens

    try:
        focal, f_number = (float(v) for v in text.split(":"))
    except ValueError:
        raise ConfigError(f"--camera: expected FOCAL_MM:F_NUMBER such as 50:2.8, got {text!r}") from None
    if focus_m is None:
        raise ConfigError("--camera: a camera needs a focus distance (--focus-m)")
    return ThinLens(focal, f_number, focus_m, sensor_mm)


def _cache_dir(args) -> Path | None:
    """The persistent PSF cache's folder: ``--cache-dir``, else
    ``default_cache_dir()``; None with ``--no-cache``."""
    from vrtorch.psf.cache import default_cache_dir

    return None if args.no_cache else Path(args.cache_dir or default_cache_dir())


def _psf_cache(args):
    """The process's PSF cache, persistent in ``_cache_dir(args)``."""
    from vrtorch.psf.cache import PSFCache

    return PSFCache(folder=_cache_dir(args))


def _close_cache(cache) -> None:
    """Say what the cache saved and keep its folder within its budget."""
    if cache.folder is None:
        return
    print(f"PSF cache {cache.folder}: {cache.disk_hits} slice(s) read, {cache.misses} computed")
    if cache.write_error:
        print(f"PSF cache: not written ({cache.write_error})")
    cache.prune(CACHE_FOLDER_BYTES)


def cmd_render(args) -> int:
    """One scene through each eye and camera: one job task per view, run by the job
    runner (``vrtorch.jobs.run.run_tasks``, as ``vrtorch run``), without a
    manifest, stopping at the first error; then the comparison sheet."""
    from tqdm import tqdm

    from vrtorch.config.loading import load_patient
    from vrtorch.figures import comparison_sheet
    from vrtorch.io.names import OutputFolder
    from vrtorch.jobs.run import Scenes, run_tasks
    from vrtorch.jobs.schema import RenderSpec
    from vrtorch.jobs.tasks import Task, camera_optics, eye_optics, keyed
    from vrtorch.optics.wavefront import focus_proximity

    scenes = Scenes()
    spec = {"source": args.scene, "depth": args.depth, "fov_deg": args.fov_deg, "depth_kind": args.depth_kind,
            "depth_scale_m": args.depth_scale_m, "width": args.width, "height": args.height}
    scene = scenes.get(spec)
    out = OutputFolder(args.output)  # names from YAML files: made safe, unique in this run
    comparison = out.path("comparison", suffix=".png")
    # PNG holds 8 or 16 bits: 8-bit sources and built-in scenes get 8, 16-bit and float
    # (half, float, double) sources 16. Settled here, before any view is rendered.
    bits = args.bits or {None: 8, 8: 8}.get(scene.source_bits, 16)
    focus_d = None if args.focus_m is None else focus_proximity(args.focus_m)
    views = []  # (caption, optics name, optics, pupil), every input checked before any render
    if args.camera:
        cam = _parse_camera(args.camera, args.focus_m, args.sensor_mm)
        views.append((f"camera {cam.focal_mm:g} mm f/{cam.f_number:g}, focus {cam.focus_m:g} m",
                      *camera_optics(cam.focal_mm, cam.f_number, cam.sensor_width_mm), None))
    for who in args.patient or (() if args.camera else DEFAULT_RENDER_PATIENTS):
        patient = load_patient(who)
        eye = patient.wavefront if args.pupil_mm is None else patient.wavefront.rescale(args.pupil_mm)
        focus = f"accommodation {args.accommodation:g} D" if focus_d is None else f"focus {args.focus_m:g} m"
        views.append((f"{patient.name} ({eye.refraction()}), {eye.pupil_mm:g} mm, {focus}",
                      patient.name, eye_optics(patient), args.pupil_mm))
    settings = RenderSpec.model_construct(quality=args.quality, method=args.method, channels=args.channels,
                                          assignment=args.assignment, layer_spacing=args.layer_spacing)
    tasks = [keyed(Task(index=k, name=out.path(scene.name, name, suffix="").name, scene_name=scene.name,
                        scene=spec, optics_name=name, optics=optics, pupil_mm=pupil, focus_d=focus_d,
                        accommodation_d=args.accommodation if optics["kind"] == "eye" else 0.0,
                        render=settings.model_dump(), format=f"png{bits}", extras=(), inputs={}, batch=k))
             for k, (_, name, optics, pupil) in enumerate(views)]
    panels = [(f"{scene.name} as drawn (pinhole)", scene.image[0])]
    written = []
    bar = tqdm(total=len(tasks), desc="render", unit="view", disable=len(tasks) < 2 or None)

    def show(record, result):
        caption = views[record["index"]][0]
        if record["note"]:
            print(f"{record['optics']['name']}: {record['note']}")
        print(f"== {caption}")
        print(result.report)
        written.append(Path(args.output) / record["outputs"][0]["path"])
        panels.append((caption, result.image[0]))
        bar.update()

    cache = _psf_cache(args)
    run_tasks(tasks, Path(args.output), None, cache, scenes=scenes, on_record=show, keep_going=False)
    bar.close()
    written.append(comparison_sheet(panels, comparison,
                                    title=f"{scene.name}: {scene.width}x{scene.height} px, "
                                          f"{scene.fov_deg:g} deg field"))
    _close_cache(cache)
    for f in written:
        print(f"  wrote {f}")
    return 0


def cmd_fit_sh(args) -> int:
    import yaml

    from vrtorch.io.atomic import write_text
    from vrtorch.io.shack_hartmann import fit_measurement, fit_to_patient_dict, plot_fit

    fit = fit_measurement(args.measurement, args.geometry, max_order=args.max_order,
                          pupil_mm=args.pupil_mm)
    out = Path(args.output)
    if out.suffix.lower() not in (".yaml", ".yml"):
        raise ConfigError(f"-o: expected a patient .yaml path, got {str(out)!r}")
    patient = fit_to_patient_dict(fit, name=args.name or out.stem)
    write_text(out, f"# Fitted by `vrtorch fit-sh {args.measurement}`; see docs/shack_hartmann.md.\n"
               + yaml.safe_dump(patient, sort_keys=False, allow_unicode=True))
    png = plot_fit(fit, out.with_suffix(".png"))
    print(fit.summary())
    print(f"  wrote {out}\n  wrote {png}")
    return 0


def _load_job(args):
    from vrtorch.jobs import load_job
    from vrtorch.jobs.tasks import parse_shard, shard_tasks

    shard = parse_shard(args.shard) if args.shard else None
    try:
        job = load_job(args.job, args.set or (), args.out)
    except ConfigError:
        if _is_dataset_job(args):
            raise ConfigError(f"{args.job}: a dataset job (images, count): write its pairs with "
                              f"`vrtorch dataset {args.job}`") from None
        raise
    return job, shard, shard_tasks(job.tasks, shard)


def _is_dataset_job(args) -> bool:
    from vrtorch.data.dataset_job import load_dataset_job

    try:
        load_dataset_job(args.job, args.set or (), args.out)
    except VrtorchError:
        return False
    return True


def cmd_validate(args) -> int:
    from vrtorch.jobs.run import task_table

    job, shard, tasks = _load_job(args)
    part = f" (shard {shard[0]}/{shard[1]}: {len(tasks)} of {len(job.tasks)})" if shard else ""
    print(f"{job.source}: valid; job {job.name!r}, {len(job.tasks)} tasks{part}")
    if not args.quiet:
        print(task_table(job, tasks))
    return 0


def cmd_run(args) -> int:
    from vrtorch.jobs import run_job
    from vrtorch.jobs.run import task_table

    job, shard, tasks = _load_job(args)
    if args.dry_run:
        print(task_table(job, tasks, estimate=True))
        return 0
    folder = _cache_dir(args)  # each process of the run holds its own cache on it
    summary = run_job(job, shard=shard, workers=args.workers, quiet=args.quiet,
                      executor=args.executor, ray_address=args.ray_address, cache_dir=folder)
    print(summary.table(len(tasks)))
    if folder is not None:
        _psf_cache(args).prune(CACHE_FOLDER_BYTES)
    return summary.exit_code


def cmd_dataset(args) -> int:
    from vrtorch.data.dataset_job import load_dataset_job, run_dataset, sample_table
    from vrtorch.jobs.tasks import parse_shard, shard_tasks

    shard = parse_shard(args.shard) if args.shard else None
    job = load_dataset_job(args.job, args.set or (), args.out)
    if args.dry_run:
        print(sample_table(job, shard_tasks(job.samples, shard), estimate=True))
        return 0
    summary = run_dataset(job, shard=shard, workers=args.workers, quiet=args.quiet)
    print(summary.table(len(shard_tasks(job.samples, shard))))
    return summary.exit_code


def _job_arguments(p) -> None:
    p.add_argument("job", help="job YAML, or builtin:NAME (vrtorch/builtin/jobs)")
    p.add_argument("--set", action="append", metavar="KEY.PATH=VALUE",
                   help="override a field of the job file, e.g. render.quality=draft or "
                        "scenes.0.width=64 (value read as YAML; repeatable)")
    p.add_argument("-o", "--out", "--output", dest="out", default=None,
                   help="output folder (default: the job's output.folder)")
    p.add_argument("--shard", default=None, metavar="I/N",
                   help="only shard I of N (0 <= I < N) of the tasks, e.g. $SLURM_ARRAY_TASK_ID/8")
    p.add_argument("--quiet", action="store_true", help="no progress bars or per-task lines")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="vrtorch", description="Vision-realistic rendering.")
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
    p.add_argument("--rays", type=_integer, default=1_000_000,
                   help="rays, split among the wavelengths (default 1e6)")
    p.add_argument("--channels", choices=("mono", "rgb"), default="mono")
    p.add_argument("--size", type=_integer, default=None,
                   help="odd PSF width, px, at least what the PSF needs (default: that)")
    p.add_argument("--seed", type=_integer, default=0, help="ray sampling seed, 0..2^63-1")
    p.add_argument("--memory-gb", type=float, default=None,
                   help="refuse a stack estimated to need more memory (default: half the physical memory)")
    p.add_argument("--stiles-crawford", action="store_true", help="apodise the pupil")
    p.add_argument("--scale", choices=("shared", "tile"), default="shared",
                   help="contact-sheet intensity scale (default shared)")
    p.add_argument("--gamma", type=float, default=0.5, help="contact-sheet display gamma, (0, 10]")
    p.add_argument("-o", "--output", default="out/psf", help="output folder (default out/psf)")
    p.set_defaults(run=cmd_psf)

    r = sub.add_parser("render", help="render a scene through eyes or a camera")
    r.add_argument("--scene", default="builtin:room",
                   help="builtin:room|dof|tumbling-e, a scene YAML, or an image (with --depth, "
                        "--fov-deg); default builtin:room")
    r.add_argument("--depth", help="depth map for an image scene (EXR/TIFF metres, PNG with --depth-scale-m)")
    r.add_argument("--depth-kind", choices=("metres", "diopters"), default="metres")
    r.add_argument("--depth-scale-m", type=float, default=None, help="metres per count of an integer depth map")
    r.add_argument("--fov-deg", type=float, default=None,
                   help="horizontal field of view, degrees: an image scene's (required), or a built-in "
                        "scene's (default: the scene's own, 60 for the room)")
    r.add_argument("--width", type=_integer, default=None, help="size of a built-in scene, px")
    r.add_argument("--height", type=_integer, default=None)
    r.add_argument("--patient", action="append",
                   help="patient YAML or builtin:NAME, repeatable (default: "
                        + ", ".join(DEFAULT_RENDER_PATIENTS) + ")")
    r.add_argument("--camera", help="thin-lens camera FOCAL_MM:F_NUMBER (needs --focus-m)")
    r.add_argument("--sensor-mm", type=float, default=36.0, help="camera sensor width, mm")
    r.add_argument("--pupil-mm", type=float, default=None, help="render pupil, mm (default: measured)")
    r.add_argument("--focus-m", type=float, default=None,
                   help="distance the eye focuses on (accommodation within its amplitude) or the camera focus")
    r.add_argument("--accommodation", type=float, default=0.0, help="diopters, when --focus-m is not given")
    r.add_argument("--method", choices=("rays", "wave"), default="rays")
    r.add_argument("--channels", choices=("mono", "rgb"), default=None,
                   help="PSF channels (default rgb for eyes: chromatic aberration)")
    r.add_argument("--quality", choices=("draft", "default", "high", "reference"), default="default",
                   help="reference: the image warped through each pupil sample (slow; no layers)")
    r.add_argument("--assignment", choices=("soft", "hard"), default="soft")
    r.add_argument("--layer-spacing", type=float, default=None, help="diopters between layers")
    r.add_argument("--bits", type=int, choices=(8, 16), default=None,
                   help="PNG bit depth (default: an integer input's, 16 for float inputs, "
                        "8 for built-in scenes)")
    r.add_argument("--cache-dir", default=None,
                   help="persistent PSF cache folder (default $VRTORCH_CACHE_DIR, else "
                        "$XDG_CACHE_HOME/vrtorch or ~/.cache/vrtorch)")
    r.add_argument("--no-cache", action="store_true", help="keep PSFs in memory only, for this run")
    r.add_argument("-o", "--output", default="out/render", help="output folder (default out/render)")
    r.set_defaults(run=cmd_render)

    f = sub.add_parser("fit-sh", help="fit a patient to a Shack-Hartmann spot image or slopes table")
    f.add_argument("measurement", help="spot image (PNG/TIFF/EXR) or slopes (CSV/JSON)")
    f.add_argument("--geometry", help="sensor geometry YAML (required for spot images)")
    f.add_argument("--max-order", type=_integer, default=6, help="highest fitted radial order (default 6)")
    f.add_argument("--pupil-mm", type=float, default=None, help="fit pupil, mm (default: the lit pupil)")
    f.add_argument("--name", default=None, help="patient name (default: the output file's stem)")
    f.add_argument("-o", "--output", default="out/patient.yaml", help="patient YAML to write; a PNG goes beside it")
    f.set_defaults(run=cmd_fit_sh)

    j = sub.add_parser("run", help="run a job file: many scenes x eyes x cameras x pupils x focus, resumably")
    _job_arguments(j)
    j.add_argument("--dry-run", action="store_true",
                   help="print the task table with each task's plan estimate; render nothing")
    j.add_argument("--workers", type=_integer, default=1,
                   help="local worker processes (threads split so that workers x threads <= cores); "
                        "with --executor ray, Ray tasks")
    j.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="where tasks run: this machine, or a Ray cluster (pip install 'vrtorch[ray]')")
    j.add_argument("--ray-address", default=None,
                   help="Ray cluster to join (ray.init(address=...), e.g. auto); default: start a local one")
    j.add_argument("--cache-dir", default=None,
                   help="persistent PSF cache folder, shared by the run's processes (default "
                        "$VRTORCH_CACHE_DIR, else $XDG_CACHE_HOME/vrtorch or ~/.cache/vrtorch)")
    j.add_argument("--no-cache", action="store_true", help="keep PSFs in memory only, for this run")
    j.set_defaults(run=cmd_run)

    d = sub.add_parser("dataset", help="write sharp and aberrated training pairs (a dataset job file), "
                                       "resumably (docs/training_data.md)")
    _job_arguments(d)
    d.add_argument("--dry-run", action="store_true",
                   help="print the first samples, the counts and an estimate; render nothing")
    d.add_argument("--workers", type=_integer, default=1,
                   help="local worker processes (threads split so that workers x threads <= cores)")
    d.set_defaults(run=cmd_dataset)

    v = sub.add_parser("validate", help="check a job file and print its tasks; render nothing")
    _job_arguments(v)
    v.set_defaults(run=cmd_validate)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    keep_freed_memory()  # FFT buffers reused, not faulted in afresh (vrtorch.allocator)
    try:
        return args.run(args)
    except VrtorchError as e:
        print(f"vrtorch: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vrtorch: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
