"""Running a job's tasks: skip what the manifest proves done, render the rest.

One process renders its tasks in the job's canonical order with one
:class:`~vrtorch.psf.PSFCache` for all of them. Tasks of one batch (same
optics and pupil) on one scene differ only in focus, and an eye's or a
camera's PSF for layer k depends on k times the layer spacing only, not on
the focus (see ``plan_render``): their PSF requests differ only in which
slices they list. Their union is built once, in one ``psf_stack`` call, before
the first of them renders, so every frame of a focus sweep takes all its PSFs
from that one stack (the manifest records ``slices_built: 0`` for each). A
camera is rendered as the same lens focused at infinity with the focus as
accommodation, the same blur (object-space disk ``a |P - P_f|``), so that its
focus settings share PSFs too.

``--workers N`` starts N processes, each with its own cache, its own manifest
file and ``cores // N`` torch threads; whole batches go to one worker.
``--executor ray`` deals the batches the same way into N Ray tasks. A failing
task is recorded with its error and the run goes on. Ctrl-C (SIGINT) stops
every process, local or Ray, after its current task; a second Ctrl-C stops at
once (writes are atomic: no partial file either way).

``vrtorch render`` runs its views through :func:`run_tasks` too, as tasks
without a manifest that raise their first error.
"""
from __future__ import annotations

import math
import os
import signal
import socket
import sys
import time
from collections import OrderedDict
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path
from types import SimpleNamespace

from vrtorch.errors import ArgumentError
from vrtorch.jobs.manifest import Manifest, completed, file_sha256, read_records, versions
from vrtorch.jobs.tasks import Job, Task, shard_tasks

__all__ = ["RunSummary", "Scenes", "run_job", "run_tasks", "render_task", "plan_task",
           "manifest_name", "cpu_cores", "task_table", "write_previews"]

SCENES_HELD = 8  # loaded scenes kept per process


@dataclass
class RunSummary:
    """What a run did: tasks ``done`` now, ``skipped`` (proven done before),
    ``failed`` (index, name, error), previews written, and whether it was interrupted."""

    done: list[int] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)
    failed: list[tuple[int, str, str]] = field(default_factory=list)
    previews: list[str] = field(default_factory=list)
    interrupted: bool = False
    crashed: list[str] = field(default_factory=list)  # workers that died (killed, out of memory)
    seconds: float = 0.0

    @property
    def exit_code(self) -> int:
        return 130 if self.interrupted else 1 if self.failed or self.crashed else 0

    def table(self, total: int) -> str:
        left = total - len(self.done) - len(self.skipped) - len(self.failed)
        lines = [f"{'rendered':>10} {'skipped':>8} {'failed':>7} {'left':>6} {'seconds':>8}",
                 f"{len(self.done):10d} {len(self.skipped):8d} {len(self.failed):7d} {left:6d} "
                 f"{self.seconds:8.1f}"]
        for index, name, error in self.failed:
            lines.append(f"failed: task {index} {name}: {error}")
        lines += [f"crashed: {c}; its tasks left render on the next run" for c in self.crashed]
        if self.interrupted:
            lines.append("interrupted: the tasks left render on the next run")
        return "\n".join(lines)


def cpu_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1


def manifest_name(shard: tuple[int, int] | None, worker: str | None = None) -> str:
    """``manifest[.shard-I-of-N][.WORKER].jsonl`` (worker ``w0``, ``w1``, ... local; ``r0``, ... Ray)."""
    stem = "manifest" if shard is None else f"manifest.shard-{shard[0]}-of-{shard[1]}"
    return stem + ("" if worker is None else f".{worker}") + ".jsonl"


# ---------------------------------------------------------------- one task

class Scenes:
    """The last few scenes loaded, by load spec (a task's ``scene``)."""

    def __init__(self):
        self._held: OrderedDict[str, object] = OrderedDict()

    def get(self, spec: dict):
        from vrtorch.config.scenes import load_scene

        key = repr(sorted(spec.items()))
        if key not in self._held:
            source, options = spec["source"], {k: v for k, v in spec.items() if k != "source"}
            self._held[key] = load_scene(source, **options)
            while len(self._held) > SCENES_HELD:
                self._held.popitem(last=False)
        self._held.move_to_end(key)
        return self._held[key]


def _view(task: Task, scene):
    """(optics, accommodation D, note) of a task on a loaded scene."""
    import torch

    from vrtorch.optics.camera import ThinLens
    from vrtorch.optics.chromatic import default_channels
    from vrtorch.optics.wavefront import Wavefront

    o = task.optics
    if o["kind"] == "camera":
        return ThinLens(o["focal_mm"], o["f_number"], math.inf, o["sensor_mm"]), task.focus_d or 0.0, ""
    eye = Wavefront(torch.tensor(o["coefficients_um"], dtype=torch.float64), o["pupil_mm"],
                    o["wavelength_nm"])
    if task.pupil_mm is not None:
        eye = eye.rescale(task.pupil_mm)
    if task.focus_d is None:
        return eye, task.accommodation_d, ""
    channels = task.render["channels"] or default_channels(scene.image.shape[1], chromatic_aberration=True)
    focus_m = math.inf if task.focus_d == 0 else 1 / task.focus_d
    acc, note = eye.accommodation_for(focus_m, o["accommodation_max_d"], channels=channels)
    return eye, acc, note


def _render_args(task: Task, scene, accommodation: float) -> dict:
    """Keyword arguments of ``plan_render`` (and ``render``) for a task on its scene."""
    import torch

    r = task.render
    # Seed 0 is render()'s own sampling (no generator), so that a job's default
    # render is the one `vrtorch render` and `vrtorch.render` make.
    generator = None if r["seed"] == 0 else torch.Generator().manual_seed(r["seed"])
    return dict(fov_deg=scene.fov_deg, accommodation=accommodation, layer_spacing=r["layer_spacing"],
                method=r["method"], channels=r["channels"], quality=r["quality"],
                assignment=r["assignment"], generator=generator)


def plan_task(task: Task, scenes: Scenes | None = None):
    """The task's :class:`~vrtorch.rendering.RenderPlan` (nothing is rendered)."""
    from vrtorch.rendering import plan_render

    scene = (scenes or Scenes()).get(task.scene)
    optics, acc, _ = _view(task, scene)
    return plan_render(scene.image, scene.depth_m, optics, **_render_args(task, scene, acc))


def render_task(task: Task, folder: Path, cache, scenes: Scenes, plan=None):
    """Render one task (from ``plan`` if it was planned already), write its files
    atomically; return its ``done`` record and the ``RenderResult``."""
    from vrtorch.figures import psf_contact_sheet
    from vrtorch.io.depth import write_depth
    from vrtorch.io.images import write_image
    from vrtorch.rendering import plan_render
    from vrtorch.rendering.pipeline import render_plan

    t0 = time.perf_counter()
    scene = scenes.get(task.scene)
    optics, acc, note = _view(task, scene)
    t1 = time.perf_counter()
    if plan is None:
        plan = plan_render(scene.image, scene.depth_m, optics, **_render_args(task, scene, acc))
    result = render_plan(plan, scene.image, scene.depth_m, optics, psf_cache=cache, t_start=t1)
    t2 = time.perf_counter()
    files = task.outputs()
    bits = {"png8": 8, "png16": 16, "exr": 32}[task.format]
    write_image(folder / files[0], result.image[0], bits=bits)
    plan = result.report.plan
    for rel in files[1:]:
        if rel.endswith("_psf.png"):
            psf_contact_sheet(cache.get(plan.psf_request), folder / rel,
                              title=f"{task.optics_name}, {task.scene_name}")
        else:
            write_depth(folder / rel, scene.depth_m[0])
    t3 = time.perf_counter()
    hits, built = result.report.psf_slices
    record = {
        "kind": "task", "status": "done", "key": task.key, "index": task.index, "name": task.name,
        "scene": {"name": task.scene_name, "spec": task.scene, "fov_deg": scene.fov_deg,
                  "size": list(scene.image.shape[-2:])},
        "inputs": task.inputs,
        "optics": {"name": task.optics_name, **task.optics},
        "pupil_mm": task.pupil_mm, "focus_d": task.focus_d, "accommodation_d": acc, "note": note,
        "seed": task.render["seed"], "render": task.render,
        "psf": {"request_key": plan.psf_request.key() if plan.psf_request else None,
                "slices": len(plan.layers), "slices_cached": hits, "slices_built": built},
        "plan": {"layers": len(plan.layers), "spacing_d": plan.spacing, "anchor_d": plan.anchor},
        "versions": versions(),
        "timings": {"load_s": round(t1 - t0, 4), "render_s": round(t2 - t1, 4),
                    "psf_s": round(result.report.psf_seconds, 4), "write_s": round(t3 - t2, 4),
                    "total_s": round(t3 - t0, 4)},
        "outputs": [{"path": rel, "sha256": file_sha256(folder / rel),
                     "bytes": (folder / rel).stat().st_size} for rel in files],
        "host": socket.gethostname(), "pid": os.getpid(),
        "finished_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }
    return record, result


def _failed(task: Task, error: BaseException) -> dict:
    text = " ".join(str(error).split()) or type(error).__name__
    return {"kind": "task", "status": "failed", "key": task.key, "index": task.index,
            "name": task.name, "error": text, "error_type": type(error).__name__,
            "versions": versions(), "host": socket.gethostname(), "pid": os.getpid(),
            "finished_at": datetime.now(timezone.utc).isoformat(timespec="seconds")}


def _prefetch(tasks: list[Task], cache, scenes: Scenes, manifest: Manifest | None) -> dict:
    """Build, in one call, the union of the PSF slices that ``tasks`` (one batch, one
    scene: they differ only in focus) request, so each of them finds all its slices.
    Returns their plans by key (to be rendered as planned)."""
    t_plan = time.perf_counter()
    try:
        plans = {task.key: plan_task(task, scenes) for task in tasks}
    except Exception:  # the failing task will be recorded when it runs; nothing to share
        return {}
    requests = [p.psf_request for p in plans.values()]
    first = requests[0]
    family = None if first is None else replace(first, proximities=())
    if any(r is None or replace(r, proximities=()) != family for r in requests):
        return plans
    union = sorted({p for r in requests for p in r.proximities})
    t0, misses = time.perf_counter(), cache.misses
    cache.get(first.with_proximities(union))
    if manifest is not None:
        manifest.append({"kind": "psf_stack", "tasks": [t.key for t in tasks], "slices": len(union),
                         "slices_built": cache.misses - misses, "plan_s": round(t0 - t_plan, 4),
                         "seconds": round(time.perf_counter() - t0, 4),
                         "finished_at": datetime.now(timezone.utc).isoformat(timespec="seconds")})
    return plans


def run_tasks(tasks: list[Task], folder: Path, manifest: Manifest | None, cache, *,
              scenes: Scenes | None = None, should_stop=lambda: False,
              on_record=lambda record, result: None, keep_going: bool = True) -> bool:
    """Render ``tasks`` in order in this process with one PSF cache, appending a
    record per task to ``manifest`` (None: keep none) and passing it, with the
    ``RenderResult`` (None for a failed task), to ``on_record``. A failing task is
    recorded and the rest go on; with ``keep_going=False`` its error is raised
    instead. Returns False if it stopped early (``should_stop()`` became true)."""
    scenes = scenes or Scenes()
    i = 0
    while i < len(tasks):
        j = i
        while j < len(tasks) and (tasks[j].batch, tasks[j].scene) == (tasks[i].batch, tasks[i].scene):
            j += 1
        plans = _prefetch(tasks[i:j], cache, scenes, manifest) if j - i > 1 and not should_stop() else {}
        for task in tasks[i:j]:
            if should_stop():
                return False
            try:
                record, result = render_task(task, folder, cache, scenes, plans.pop(task.key, None))
            except Exception as e:  # recorded; the job goes on
                if not keep_going:
                    raise
                record, result = _failed(task, e), None
            if manifest is not None:
                manifest.append(record)
            on_record(record, result)
        i = j
    return True


# ---------------------------------------------------------------- processes

def _brief(record: dict) -> dict:
    """What the parent needs of a record (the record itself is in the worker's manifest)."""
    return {k: record[k] for k in ("status", "index", "name")} | {
        "error": record.get("error", ""), "timings": record.get("timings", {}), "psf": record.get("psf", {})}


def _worker(slot: int, tasks: list[Task], folder: str, manifest_path: str, threads: int,
            cache_dir, stop, queue) -> None:
    import torch

    from vrtorch.psf import PSFCache

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when to stop
    torch.set_num_threads(threads)
    try:
        run_tasks(tasks, Path(folder), Manifest(manifest_path), PSFCache(folder=cache_dir),
                  should_stop=stop.is_set, on_record=lambda r, _: queue.put(_brief(r)))
    finally:
        queue.put(None)


class _RayStop:
    """A Ray actor holding the run's stop flag: the driver sets it on Ctrl-C, each
    Ray task reads it before each of its tasks."""

    def __init__(self):
        self.stopped = False

    def set(self) -> None:
        self.stopped = True

    def is_set(self) -> bool:
        return self.stopped


def _ray_share(tasks: list[Task], folder: str, manifest_path: str, threads: int,
               cache_dir, stop) -> tuple[bool, list[dict]]:
    """One Ray task: a share of the job's tasks, with its own PSF cache and manifest
    file, stopping after its current task once the ``stop`` actor is set; (all
    rendered, the records in brief)."""
    import ray
    import torch

    from vrtorch.psf import PSFCache

    torch.set_num_threads(threads)
    records: list[dict] = []
    finished = run_tasks(tasks, Path(folder), Manifest(manifest_path), PSFCache(folder=cache_dir),
                         should_stop=lambda: ray.get(stop.is_set.remote()),
                         on_record=lambda r, _: records.append(_brief(r)))
    return finished, records


def _run_ray(job: Job, todo: list[Task], shard, workers: int, on_record,
             address: str | None, cache_dir) -> tuple[bool, list[str]]:
    """Run the tasks as ``workers`` Ray tasks (whole batches each, as local workers get
    them) on the cluster at ``address``, or on a local one started for this run, and
    collect their records; (not interrupted, crashed Ray tasks). The output folder
    must be one every node writes to (a shared file system). Ctrl-C sets a stop
    flag that every Ray task reads before its next task, as local workers do."""
    try:
        import ray
    except ImportError:
        raise ArgumentError("--executor ray: Ray is not installed; pip install 'vrtorch[ray]'") from None
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, num_cpus=None if address else cpu_cores(), include_dashboard=False,
                 log_to_driver=False, configure_logging=False)
    try:
        shares = _deal(todo, workers)
        threads = max(1, cpu_cores() // len(shares)) if address is None else 1
        stop = ray.remote(num_cpus=0)(_RayStop).remote()
        remote = ray.remote(num_cpus=threads, max_retries=0)(_ray_share)
        pending = [remote.remote(share, str(job.folder), str(job.folder / manifest_name(shard, f"r{k}")),
                                 threads, cache_dir, stop) for k, share in enumerate(shares)]
        crashed, finished = [], True
        with _StopFlag(SimpleNamespace(set=stop.set.remote)):
            while pending:
                # a timeout, so that a Ctrl-C is handled within a second whatever Ray does
                done, pending = ray.wait(pending, num_returns=1, timeout=1.0)
                for ref in done:
                    try:
                        all_rendered, records = ray.get(ref)
                    except ray.exceptions.RayError as e:  # a node or worker died; its tasks are left
                        crashed.append(f"a Ray task ({type(e).__name__})")
                        continue
                    finished = finished and all_rendered
                    for record in records:
                        on_record(record)
        return finished, crashed
    finally:
        if started:
            ray.shutdown()


def _deal(tasks: list[Task], workers: int) -> list[list[Task]]:
    """Whole batches to workers, largest first to the least loaded; each worker's
    share stays in canonical order."""
    batches: dict[int, list[Task]] = {}
    for t in tasks:
        batches.setdefault(t.batch, []).append(t)
    shares: list[list[Task]] = [[] for _ in range(workers)]
    for batch in sorted(batches.values(), key=lambda b: (-len(b), b[0].index)):
        min(shares, key=len).extend(batch)
    return [sorted(s, key=lambda t: t.index) for s in shares if s]


class _StopFlag:
    """SIGINT sets the flag (the current tasks finish); a second SIGINT interrupts."""

    def __init__(self, event=None):
        self.event, self.set_once = event, False

    def __enter__(self):
        try:
            self.previous = signal.signal(signal.SIGINT, self._handle)
        except ValueError:  # not the main thread: signals stay the caller's business
            self.previous = None
        return self

    def __exit__(self, *exc):
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)

    def _handle(self, signum, frame):
        if self.set_once:
            raise KeyboardInterrupt
        self.set_once = True
        if self.event is not None:
            self.event.set()
        print("vrtorch: stopping after the current task (Ctrl-C again to stop now)", file=sys.stderr)

    def is_set(self) -> bool:
        return self.set_once


def run_job(job: Job, *, shard: tuple[int, int] | None = None, workers: int = 1,
            quiet: bool = False, log=None, executor: str = "local",
            ray_address: str | None = None, cache_dir=None) -> RunSummary:
    """Run a job (or one shard of it): skip the tasks the manifest proves done,
    render the rest, then write the previews and comparison sheets of groups
    whose tasks are all done. See the module docs.

    Args:
        job: from :func:`~vrtorch.jobs.load_job`.
        shard: (I, N): only shard I of N (see ``shard_tasks``).
        workers: local processes (1: this one), at most the number of cores; with
            Ray, the number of Ray tasks the job is dealt into.
        quiet: no progress bar or log lines.
        log: where log lines go (default: printed above the progress bar).
        executor: ``"local"`` or ``"ray"`` (``ray.init(address=ray_address)``; None
            starts a local cluster with this machine's cores).
        cache_dir: a folder every process keeps its PSF slices in too (a
            persistent :class:`~vrtorch.psf.PSFCache`: a rerun builds none
            again); None keeps them in memory, per process.
    """
    from tqdm import tqdm

    from vrtorch.errors import check_choice
    from vrtorch.psf import PSFCache

    check_choice("--executor", executor, ("local", "ray"))
    top = cpu_cores() if executor == "local" else 10_000
    if not 1 <= workers <= top:
        raise ArgumentError(f"--workers: expected 1..{top}" + (" (this machine's cores)" if
                                                                 executor == "local" else "")
                            + f", got {workers}")
    log = log or (lambda text: None if quiet else tqdm.write(text, file=sys.stdout))
    t0 = time.perf_counter()
    todo, summary = pending(job.tasks, shard, job.folder, "tasks", log)
    bar = tqdm(total=len(todo), desc=job.name, unit="task", disable=quiet or None, file=sys.stderr)

    def on_record(r):
        if r["status"] == "done":
            summary.done.append(r["index"])
            psf = r.get("psf", {})
            log(f"task {r['index']} {r['name']}: {r.get('timings', {}).get('total_s', 0):.2f} s, PSF slices "
                f"{psf.get('slices_cached', 0)} cached, {psf.get('slices_built', 0)} built")
        else:
            summary.failed.append((r["index"], r["name"], r.get("error", "")))
            log(f"task {r['index']} {r['name']}: failed: {r.get('error', '')}")
        bar.update(1)

    job.folder.mkdir(parents=True, exist_ok=True)
    if executor == "ray" and todo:
        finished, summary.crashed = _run_ray(job, todo, shard, workers, on_record, ray_address, cache_dir)
    elif workers == 1 or len(todo) < 2:
        with _StopFlag() as stop:
            finished = run_tasks(todo, job.folder, Manifest(job.folder / manifest_name(shard)),
                                 PSFCache(folder=cache_dir), should_stop=stop.is_set,
                                 on_record=lambda r, _: on_record(r))
    else:
        finished, summary.crashed = _run_processes(job, todo, shard, workers, on_record, cache_dir)
    bar.close()
    summary.interrupted = not finished
    if finished and not summary.crashed:
        summary.previews = write_previews(job, shard)
    summary.seconds = time.perf_counter() - t0
    return summary


def pending(items, shard, folder, noun: str, log) -> tuple[list, RunSummary]:
    """The items of ``shard`` (tasks or samples, each with ``key`` and
    ``index``) that the manifests in ``folder`` do not prove done, and a
    summary listing the skipped ones (logged)."""
    summary = RunSummary()
    mine = shard_tasks(items, shard)
    proven = completed(folder)
    todo = [t for t in mine if t.key not in proven]
    summary.skipped = [t.index for t in mine if t.key in proven]
    if summary.skipped:
        log(f"{len(summary.skipped)} of {len(mine)} {noun} already done (manifest), skipped")
    return todo, summary


def _run_processes(job: Job, todo: list[Task], shard, workers: int, on_record,
                   cache_dir) -> tuple[bool, list[str]]:
    """Run the tasks in worker processes; (not interrupted, crashed workers)."""
    return run_processes(_worker, _deal(todo, workers), lambda k, share, threads: (
        k, share, str(job.folder), str(job.folder / manifest_name(shard, f"w{k}")), threads, cache_dir),
        on_record)


def run_processes(target, shares: list, arguments, on_record) -> tuple[bool, list[str]]:
    """One process per share running ``target(*arguments(k, share, threads),
    stop, queue)``, with torch threads such that processes times threads fit
    the cores. Workers put records on ``queue`` (None when done), which the
    parent hands to ``on_record``; Ctrl-C sets ``stop``, which workers check
    between tasks. Returns (not interrupted, crashed workers)."""
    import multiprocessing as mp

    # fork where there is one: no re-import of torch per worker (spawn costs seconds each)
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    stop, queue = ctx.Event(), ctx.Queue()
    threads = max(1, cpu_cores() // len(shares))
    procs = [ctx.Process(target=target, args=(*arguments(k, share, threads), stop, queue), daemon=True)
             for k, share in enumerate(shares)]
    with _StopFlag(stop):
        for p in procs:
            p.start()
        running = len(procs)
        while running:
            try:
                item = queue.get(timeout=1.0)
            except Exception:  # queue.Empty: check that the workers live
                if not any(p.is_alive() for p in procs) and queue.empty():
                    break
                continue
            if item is None:
                running -= 1
            else:
                on_record(item)
        for p in procs:
            p.join()
    crashed = [f"worker {k} (exit status {p.exitcode})" for k, p in enumerate(procs) if p.exitcode != 0]
    return not stop.is_set(), crashed


# ---------------------------------------------------------------- previews

def write_previews(job: Job, shard=None) -> list[str]:
    """Files made from several tasks' outputs, for every group whose tasks are all
    proven done, unless a record already proves them current: per animation
    group a GIF and a contact strip, per comparison group a comparison sheet."""
    import hashlib

    from vrtorch.figures import comparison_sheet
    from vrtorch.io.images import read_image
    from vrtorch.jobs.preview import write_contact_strip, write_gif
    from vrtorch.jobs.tasks import focus_label

    groups: dict[tuple[str, str], list[Task]] = {}
    for t in job.tasks:
        if t.group:
            groups.setdefault(("preview", t.group), []).append(t)
        if t.compare:
            groups.setdefault(("comparison", t.compare), []).append(t)
    if not groups:
        return []
    proven = completed(job.folder, read_records(job.folder))
    manifest = Manifest(job.folder / manifest_name(shard))
    written = []
    for (kind, name), members in groups.items():
        members.sort(key=lambda t: (t.frame, t.index))
        if any(t.key not in proven for t in members):
            continue
        key = hashlib.sha256(f"{kind}:{name}:{','.join(t.key for t in members)}".encode()).hexdigest()
        if key in proven:
            continue
        paths = [job.folder / t.outputs()[0] for t in members]
        if kind == "preview":
            files = [write_gif(job.folder / f"{name}.gif", paths, job.config.output.fps),
                     write_contact_strip(job.folder / f"{name}_strip.png", paths)]
        else:
            t = members[0]
            pupil = "" if t.pupil_mm is None else f", {t.pupil_mm:g} mm pupil"
            panels = [(m.optics_name, read_image(p).pixels) for m, p in zip(members, paths)]
            files = [comparison_sheet(panels, job.folder / f"{name}.png",
                                      title=f"{t.scene_name}: focus {focus_label(t.focus_d)}{pupil}")]
        rels = [str(f.relative_to(job.folder)) for f in files]
        manifest.append({"kind": "preview", "status": "done", "key": key, "name": name,
                         "frames": [t.key for t in members],
                         "outputs": [{"path": r, "sha256": file_sha256(job.folder / r)} for r in rels]})
        written += rels
    return written


# ---------------------------------------------------------------- tables

def task_table(job: Job, tasks: list[Task], *, estimate: bool = False) -> str:
    """One row per task: its number, state (done: proven by the manifest, or
    todo), optics, pupil, focus, scene and file; with ``estimate``, each todo
    task's plan: layers, estimated seconds (PSFs counted once per batch and
    scene, as they are built) and peak memory, and the total."""
    from vrtorch.jobs.tasks import focus_label

    proven = completed(job.folder) if job.folder.is_dir() else {}
    scenes = Scenes()
    head = f"{'task':>5} {'state':>5}  {'optics':<22} {'pupil':>7} {'focus':>8}  {'scene':<16}"
    if estimate:
        head += f" {'layers':>6} {'est. s':>7} {'MiB':>6}"
    lines = [head + "  file"]
    total_s, peak, shared, todo = 0.0, 0, set(), 0
    for t in tasks:
        state = "done" if t.key in proven else "todo"
        row = (f"{t.index:5d} {state:>5}  {t.optics_name[:22]:<22} "
               f"{'native' if t.pupil_mm is None else f'{t.pupil_mm:g}mm':>7} "
               f"{focus_label(t.focus_d):>8}  {t.scene_name[:16]:<16}")
        if estimate:
            if state == "todo":
                todo += 1
                plan = plan_task(t, scenes)
                est = plan.estimate()
                seconds = est.seconds if (t.batch, repr(t.scene)) not in shared else est.seconds - est.psf_seconds
                shared.add((t.batch, repr(t.scene)))
                total_s += seconds
                peak = max(peak, est.peak_bytes)
                row += f" {len(plan.layers):6d} {seconds:7.2f} {est.peak_bytes / 2**20:6.0f}"
            else:
                row += f" {'':>6} {'':>7} {'':>6}"
        lines.append(row + "  " + t.outputs()[0])
    done = sum(1 for t in tasks if t.key in proven)
    lines.append(f"{len(tasks)} tasks ({done} done, {len(tasks) - done} to render) in {job.folder}")
    if estimate:
        lines.append(f"estimate: {total_s:.3g} s for {todo} tasks in one process (PSFs built once per "
                     f"batch and scene), peak memory {peak / 2**20:.0f} MiB per process")
    return "\n".join(lines)
