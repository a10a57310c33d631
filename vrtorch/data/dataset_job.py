"""``vrtorch dataset JOB.yaml``: pairs of sharp and aberrated crops written to
disk, resumable and sharded through the batch-job manifest.

A dataset job (:class:`~vrtorch.data.dataset_schema.DatasetJobConfig`) is read
like a batch job (``--set`` overrides, errors naming the file, line and key
path, every input checked before anything is written) and becomes ``count``
samples. Sample ``k`` is item ``k`` of an :class:`AberrationDataset` built
from the job: its eye, crop place and plane come from ``sample_seed(seed, k)``
alone, so it is the same bytes whichever process, worker or shard renders it,
and alone or in the full run.

Each sample is one task of the batch-job manifest (``vrtorch.jobs.manifest``):
its files are written atomically, then a ``done`` record with their hashes
and its metadata row; a rerun skips exactly the samples the manifest proves
done. Shards are contiguous index ranges (``shard_tasks``); ``--workers N``
deals the samples left to N processes, each with its own PSF cache and
manifest file. When every sample is proven done, a run writes
``metadata.jsonl`` (Hugging Face imagefolder) from the records, and each
WebDataset tar whose samples are all done, recorded in the manifest like a
job's previews, so a rerun writes none twice.
"""
from __future__ import annotations

import hashlib
import io
import json
import math
import os
import signal
import socket
import sys
import tarfile
import time
from dataclasses import dataclass
from functools import cached_property
from datetime import datetime, timezone
from pathlib import Path

from vrtorch._version import __version__
from vrtorch.data.dataset_schema import DatasetJobConfig
from vrtorch.errors import ArgumentError
from vrtorch.jobs.manifest import Manifest, completed, file_sha256, read_records, versions

__all__ = ["DatasetJob", "Sample", "load_dataset_job", "run_dataset", "sample_table",
           "write_metadata", "write_shards"]

SUFFIX = ".png"
RENDER_BATCH = 8  # samples rendered together (their PSFs built in one call) ...
BATCH_PIXELS = 1 << 18  # ... and at most this many crop pixels (8 crops of 181 px)
METADATA = "metadata.jsonl"


@dataclass(frozen=True)
class Sample:
    """Sample ``index`` of a dataset job: its image (and depth map), the files it
    writes and its manifest key (a hash of all that decides those files)."""

    index: int
    image: str
    depth: str | None
    key: str

    @property
    def name(self) -> str:
        return f"{self.index:06d}"


@dataclass(frozen=True)
class DatasetJob:
    """A validated dataset job: its config, source, output folder, images (sorted)
    with their depth maps (or None), and every input file's SHA-256."""

    config: DatasetJobConfig
    source: str
    folder: Path
    images: tuple[str, ...]
    depths: tuple[str | None, ...]
    hashes: dict

    @property
    def name(self) -> str:
        return self.config.name

    def outputs(self, sample: Sample) -> list[str]:
        """Relative paths of the files sample writes (aberrated first)."""
        files = [f"aberrated/{sample.name}{SUFFIX}", f"sharp/{sample.name}{SUFFIX}"]
        files += [f"{extra}/{sample.name}.npy" for extra in ("depth", "psf")
                  if extra in self.config.output.extras]
        return files

    def sample(self, index: int) -> Sample:
        """Sample ``index`` (any integer >= 0): image ``index mod N`` and its key."""
        i = index % len(self.images)
        image, depth = self.images[i], self.depths[i]
        inputs = f"{self.hashes[image]}:{None if depth is None else self.hashes[depth]}"
        key = hashlib.sha256(f"{self._identity}:{index}:{inputs}".encode()).hexdigest()
        return Sample(index, image, depth, key)

    @property
    def samples(self) -> list[Sample]:
        return [self.sample(k) for k in range(self.config.count)]

    @cached_property
    def _identity(self) -> str:
        """A hash of what every sample's files depend on besides its index and its
        input files (not ``count``: more samples leave the first ones done; not
        paths: the files' hashes are in each key)."""
        c = self.config
        kind = "cameras" if c.cameras is not None else "eyes"
        values = {"vrtorch": __version__, "seed": c.seed, "crop": c.crop, "depth": c.depth,
                  "tilt_d": c.tilt_d, kind: c.optics.model_dump(), "render": c.render.model_dump(),
                  "images": c.images.model_dump(exclude={"folder", "glob", "depth"}),
                  "n_images": len(self.images),
                  "output": c.output.model_dump(exclude={"folder", "webdataset"})}
        return hashlib.sha256(json.dumps(values, sort_keys=True).encode()).hexdigest()

    def dataset(self):
        """The :class:`AberrationDataset` whose item ``k`` is sample ``k``."""
        from vrtorch.data.cameras import CameraSampler
        from vrtorch.data.dataset import AberrationDataset
        from vrtorch.data.eyes import EyeSampler

        c, e = self.config, self.config.optics
        pair = lambda v: None if v is None else tuple(v)  # noqa: E731
        if c.cameras is not None:
            eyes = CameraSampler(seed=c.seed, focal_mm=pair(e.focal_mm), f_number=pair(e.f_number),
                                 focus_d=pair(e.focus_d), proximity=pair(e.proximity), sensor_mm=e.sensor_mm)
        else:
            eyes = EyeSampler(seed=c.seed, pupil_mm=pair(e.pupil_mm), hoa_scale=e.hoa_scale,
                              sphere=pair(e.sphere), cylinder=pair(e.cylinder), axis=pair(e.axis),
                              accommodation=pair(e.accommodation), proximity=pair(e.proximity))
        return AberrationDataset(list(self.images), length=c.count, crop=c.crop,
                                 pixel_arcmin=c.images.pixel_arcmin, eyes=eyes, pool=e.pool,
                                 depths=list(self.depths), depth_kind=c.images.depth_kind,
                                 depth_scale_m=c.images.depth_scale_m, depth=c.depth,
                                 tilt_d=tuple(c.tilt_d), channels=c.render.channels,
                                 method=c.render.method, quality=c.render.quality,
                                 return_psf="psf" in c.output.extras, psf_size=c.output.psf_size)


# ---------------------------------------------------------------- loading

def load_dataset_job(spec: str | os.PathLike, overrides=(),
                     out: str | os.PathLike | None = None) -> DatasetJob:
    """Read, override and validate a dataset job file, and find its images.

    Args:
        spec: a dataset job YAML, or ``builtin:NAME`` (``vrtorch/builtin/jobs``).
        overrides: ``"key.path=value"`` strings (``--set``), applied in order.
        out: output folder replacing ``output.folder``.

    Raises:
        ConfigError: naming the file, line and key path: invalid keys or values,
            no images, a missing depth map, an image smaller than the crop.
    """
    from vrtorch.data.dataset import IMAGE_SUFFIXES
    from vrtorch.io.names import safe_name
    from vrtorch.jobs.tasks import read_job_file

    config, path, at = read_job_file(spec, DatasetJobConfig, overrides)
    if config.eyes is not None and config.cameras is not None:
        raise at.error(("cameras",), "expected `eyes` or `cameras`, got both")
    base, im = path.parent, config.images
    if im.folder is not None:
        where = base / im.folder
        if not where.is_dir():
            raise at.error(("images", "folder"), f"expected a folder, got {str(where)!r}")
        images = sorted(p for p in where.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
        loc = ("images", "folder")
    else:
        images = sorted(p for p in base.glob(im.glob) if p.is_file())
        loc = ("images", "glob")
    if not images:
        raise at.error(loc, f"expected {'/'.join(IMAGE_SUFFIXES)} files in {im.folder or im.glob!r} "
                            f"(relative to {base}), found none")
    depths: list[Path | None] = [None] * len(images)
    if im.depth is not None:
        try:
            depths = [base / im.depth.format(stem=p.stem) for p in images]
        except (KeyError, IndexError, ValueError):
            raise at.error(("images", "depth"), f"expected a path template with {{stem}}, "
                                                f"got {im.depth!r}") from None
        missing = [d for d in depths if not d.is_file()]
        if missing:
            raise at.error(("images", "depth"), f"expected a depth map for every image, got none at "
                                                f"{str(missing[0])!r} ({len(missing)} missing)")
    for p in images:
        w, h = _image_size(p)
        if min(w, h) < config.crop:
            raise at.error(("crop",), f"expected a crop <= every image's sides, got {config.crop} "
                                      f"with {p} of {w}x{h} pixels")
    files = [str(p) for p in images] + [str(d) for d in depths if d is not None]
    folder = Path(out) if out is not None else Path(config.output.folder or f"out/{safe_name(config.name)}")
    return DatasetJob(config=config, source=str(path), folder=folder, images=tuple(str(p) for p in images),
                      depths=tuple(None if d is None else str(d) for d in depths),
                      hashes={f: file_sha256(f) for f in files})


def _image_size(path: Path) -> tuple[int, int]:
    """(width, height) from the file's header."""
    import OpenImageIO as oiio

    from vrtorch.errors import ImageIOError

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        oiio.geterror()
        raise ImageIOError(f"{path}: cannot open as an image")
    try:
        return inp.spec().width, inp.spec().height
    finally:
        inp.close()


# ---------------------------------------------------------------- one sample

def _write_npy(path: Path, array) -> None:
    import numpy as np

    from vrtorch.io.atomic import atomic_open

    with atomic_open(path) as f:
        np.save(f, np.ascontiguousarray(array, dtype=np.float32))


def _row(job: DatasetJob, sample: Sample, item: dict, files: list[str]) -> dict:
    """The sample's metadata.jsonl row: imagefolder's ``file_name`` (the aberrated
    image, column ``image``) and ``sharp_file_name`` (column ``sharp``)."""
    extras = job.config.output.extras
    base = Path(job.source).parent
    row = {"file_name": files[0], "sharp_file_name": files[1], "index": sample.index,
           "seed": item["seed"], "source_image": os.path.relpath(sample.image, base),
           "source_depth": None if sample.depth is None else os.path.relpath(sample.depth, base),
           "pupil_mm": item["pupil_mm"], "proximity_d": item["proximity"],
           "median_proximity_d": item["median_proximity"]}
    if "accommodation" in item:  # an eye
        row["accommodation_d"] = item["accommodation"]
    else:  # a camera
        row.update(focal_mm=item["focal_mm"], f_number=item["f_number"], focus_d=item["focus_d"])
    for extra in ("depth", "psf"):
        if extra in extras:
            row[f"{extra}_file"] = f"{extra}/{sample.name}.npy"
    if "coefficients" in extras and "coefficients" in item:  # a camera has none
        row["coefficients_um"] = [float(c) for c in item["coefficients"].tolist()]
    return row


def write_sample(job: DatasetJob, sample: Sample, item: dict, render_s: float) -> dict:
    """Write sample ``sample``'s files (``item``: its ``AberrationDataset`` item)
    atomically and return its ``done`` record (with its metadata row)."""
    from vrtorch.io.images import write_image

    t1 = time.perf_counter()
    files = job.outputs(sample)
    bits = 16 if job.config.output.format == "png16" else 8
    folder = job.folder
    write_image(folder / files[0], item["aberrated"], bits=bits)
    write_image(folder / files[1], item["sharp"], bits=bits)
    for rel in files[2:]:
        _write_npy(folder / rel, item["depth"][0] if rel.startswith("depth/") else item["psf"])
    t2 = time.perf_counter()
    return {"kind": "task", "status": "done", "key": sample.key, "index": sample.index,
            "name": sample.name, "row": _row(job, sample, item, files), "versions": versions(),
            "timings": {"render_s": round(render_s, 4), "write_s": round(t2 - t1, 4)},
            "outputs": [{"path": rel, "sha256": file_sha256(folder / rel),
                         "bytes": (folder / rel).stat().st_size} for rel in files],
            "host": socket.gethostname(), "pid": os.getpid(),
            "finished_at": datetime.now(timezone.utc).isoformat(timespec="seconds")}


def run_samples(job: DatasetJob, samples: list[Sample], manifest_path: Path, *,
                should_stop=lambda: False, on_record=lambda record: None) -> bool:
    """Render ``samples`` in this process, a few at a time (``AberrationDataset.items``:
    the eyes' PSFs in one batched build; the same bytes as one at a time), one
    record each, in order (a failure is recorded and the run goes on; ``render_s``
    is the sample's share of its batch). False if it stopped early
    (``should_stop()``, asked between batches)."""
    from vrtorch.jobs.run import _failed

    dataset, manifest = job.dataset(), Manifest(manifest_path)
    size = max(1, min(RENDER_BATCH, BATCH_PIXELS // job.config.crop ** 2))
    for start in range(0, len(samples), size):
        if should_stop():
            return False
        batch = samples[start:start + size]
        t0 = time.perf_counter()
        try:
            items = dataset.items([s.index for s in batch])
        except Exception:  # one of them fails: each alone, so the others are done
            items = None
        share = (time.perf_counter() - t0) / len(batch)
        for k, sample in enumerate(batch):
            try:
                if items is None:
                    t0 = time.perf_counter()
                    item = dataset.item(sample.index)
                    share = time.perf_counter() - t0
                else:
                    item = items[k]
                record = write_sample(job, sample, item, share)
            except Exception as e:  # recorded; the job goes on
                record = _failed(sample, e)
            manifest.append(record)
            on_record(record)
    return True


# ---------------------------------------------------------------- processes

def _worker(job, samples, manifest_path, threads, stop, queue) -> None:
    import torch

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when to stop
    torch.set_num_threads(threads)
    try:
        run_samples(job, samples, manifest_path, should_stop=stop.is_set,
                    on_record=lambda r: queue.put({k: r.get(k, "") for k in ("status", "index", "name",
                                                                               "error")}))
    finally:
        queue.put(None)


def _run_processes(job: DatasetJob, todo: list[Sample], shard, workers: int,
                   on_record) -> tuple[bool, list[str]]:
    """Samples dealt round-robin to ``workers`` processes; (not interrupted, crashed workers)."""
    from vrtorch.jobs.run import manifest_name, run_processes

    shares = [todo[w::workers] for w in range(min(workers, len(todo)))]
    return run_processes(_worker, shares, lambda k, share, threads: (
        job, share, job.folder / manifest_name(shard, f"w{k}"), threads), on_record)


def run_dataset(job: DatasetJob, *, shard: tuple[int, int] | None = None, workers: int = 1,
                quiet: bool = False, log=None):
    """Render the samples of ``job`` (or of one shard) that the manifest does not
    prove done, then, if every sample of the job is done, write ``metadata.jsonl``
    and the WebDataset shards. Returns a :class:`vrtorch.jobs.RunSummary`."""
    from tqdm import tqdm

    from vrtorch.jobs.run import _StopFlag, cpu_cores, manifest_name, pending

    if not 1 <= workers <= cpu_cores():
        raise ArgumentError(f"--workers: expected 1..{cpu_cores()} (this machine's cores), got {workers}")
    log = log or (lambda text: None if quiet else tqdm.write(text, file=sys.stdout))
    t0 = time.perf_counter()
    todo, summary = pending(job.samples, shard, job.folder, "samples", log)
    bar = tqdm(total=len(todo), desc=job.name, unit="pair", disable=quiet or None, file=sys.stderr)

    def on_record(r):
        if r["status"] == "done":
            summary.done.append(r["index"])
        else:
            summary.failed.append((r["index"], r["name"], r.get("error", "")))
            log(f"sample {r['index']}: failed: {r.get('error', '')}")
        bar.update(1)

    job.folder.mkdir(parents=True, exist_ok=True)
    if workers == 1 or len(todo) < 2:
        with _StopFlag() as stop:
            finished = run_samples(job, todo, job.folder / manifest_name(shard),
                                   should_stop=stop.is_set, on_record=on_record)
    else:
        finished, summary.crashed = _run_processes(job, todo, shard, workers, on_record)
    bar.close()
    summary.interrupted = not finished
    if finished and not summary.crashed:
        proven = completed(job.folder)
        left = sum(1 for s in job.samples if s.key not in proven)
        if left:
            log(f"{METADATA}: written once all {job.config.count} samples are done ({left} left)")
        else:
            summary.previews = [write_metadata(job, proven)]
        summary.previews += write_shards(job, proven, shard)
    summary.seconds = time.perf_counter() - t0
    return summary


# ---------------------------------------------------------------- collections

def write_metadata(job: DatasetJob, proven: dict) -> str:
    """``metadata.jsonl`` from the records of every sample (all proven done), in
    index order; the same bytes however the samples were run."""
    from vrtorch.io.atomic import write_text

    rows = [proven[s.key]["row"] for s in job.samples]
    write_text(job.folder / METADATA,
               "".join(json.dumps(r, sort_keys=True, allow_nan=False) + "\n" for r in rows))
    return METADATA


def _tar_member(tar: tarfile.TarFile, name: str, data: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size, info.mtime, info.mode = len(data), 0, 0o644  # the same bytes on every run
    tar.addfile(info, io.BytesIO(data))


def write_shards(job: DatasetJob, proven: dict, shard=None) -> list[str]:
    """The WebDataset tars whose samples are all proven done and that no record
    proves written already. Sample ``k``'s files go in as ``k.aberrated.png``,
    ``k.sharp.png``, ``k.depth.npy``, ``k.psf.npy`` and ``k.json`` (its metadata
    row). Each tar is written atomically, then recorded."""
    from vrtorch.io.atomic import atomic_open
    from vrtorch.jobs.run import manifest_name

    spec = job.config.output.webdataset
    if spec is None:
        return []
    n, count = spec.samples_per_shard, job.config.count
    manifest, written = Manifest(job.folder / manifest_name(shard)), []
    for s in range(math.ceil(count / n)):
        members = [job.sample(k) for k in range(s * n, min(count, (s + 1) * n))]
        if any(m.key not in proven for m in members):
            continue
        key = hashlib.sha256(f"webdataset:{','.join(m.key for m in members)}".encode()).hexdigest()
        if key in proven:
            continue
        rel = f"shards/pairs-{s:06d}.tar"
        with atomic_open(job.folder / rel) as f, \
                tarfile.open(fileobj=f, mode="w", format=tarfile.USTAR_FORMAT) as tar:
            for m in members:
                for path in job.outputs(m):
                    kind, suffix = path.split("/")[0], Path(path).suffix
                    _tar_member(tar, f"{m.name}.{kind}{suffix}", (job.folder / path).read_bytes())
                row = json.dumps(proven[m.key]["row"], sort_keys=True, allow_nan=False)
                _tar_member(tar, f"{m.name}.json", row.encode())
        manifest.append({"kind": "preview", "status": "done", "key": key, "name": rel,
                         "samples": [m.index for m in members],
                         "outputs": [{"path": rel, "sha256": file_sha256(job.folder / rel)}]})
        written.append(rel)
    return written


# ---------------------------------------------------------------- tables

def sample_table(job: DatasetJob, samples: list[Sample], *, rows: int = 20, estimate: bool = False) -> str:
    """The first ``rows`` samples (number, state, eye, proximity, image, files),
    the counts, and with ``estimate`` the render plan's estimate of sample 0 times
    the samples left (a new eye per pair builds its PSFs: counted each time)."""
    proven = completed(job.folder) if job.folder.is_dir() else {}
    dataset = job.dataset()
    lines = [f"{'sample':>7} {'state':>5}  {'optics':<24} {'prox D':>6}  image -> files"]
    for s in samples[:rows]:
        drawn = dataset.eye(s.index)
        if job.config.cameras is not None:
            optics = f"{drawn.lens.focal_mm:.0f} mm f/{drawn.lens.f_number:.1f} at {drawn.focus_d:.2f} D"
        else:
            optics = f"{drawn.wavefront.pupil_mm:.2f} mm, {drawn.wavefront.refraction()}"
        state = "done" if s.key in proven else "todo"
        lines.append(f"{s.index:7d} {state:>5}  {optics:<24} {drawn.proximity:6.2f}  "
                     f"{Path(s.image).name} -> {', '.join(job.outputs(s))}")
    if len(samples) > rows:
        lines.append(f"... {len(samples) - rows} more")
    todo = sum(1 for s in samples if s.key not in proven)
    lines.append(f"{len(samples)} samples ({len(samples) - todo} done, {todo} to render) from "
                 f"{len(job.images)} images in {job.folder}")
    if estimate and todo:
        est = _estimate(dataset)
        lines.append(f"estimate: {est.seconds * todo:.3g} s for {todo} pairs in one process "
                     f"({est.seconds:.3g} s each), peak memory {est.peak_bytes / 2**20:.0f} MiB")
    return "\n".join(lines)


def _estimate(dataset):
    """The render plan's estimate for sample 0 (its crop on its plane or map)."""
    from vrtorch.rendering import plan_render

    sample, sharp, depth = dataset.prepare(0)
    plan = plan_render(sharp[None], depth[None], sample.optics, fov_deg=dataset.fov_deg,
                       accommodation=sample.accommodation, **dataset.render_kw)
    return plan.estimate()
