"""A job file, read and expanded into tasks: plain values any process can run.

:func:`load_job` reads a job YAML (or ``builtin:NAME``), applies ``--set``
overrides, validates it against :class:`~vrtorch.jobs.schema.JobConfig`,
resolves every input (files exist, eyes load, cameras are possible, pupils
fit the eyes) and expands the axes into :class:`Task` values with
deterministic names and keys. Any problem is one ``ConfigError`` naming the
file, the line, the key path and what was expected; nothing is rendered or
written before every task is known to be valid.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from vrtorch._version import __version__
from vrtorch.config.loading import (_load_yaml_with_lines, _line_of, load_patient, parse_model,
                                    patient_from_config, resolve_config_path)
from vrtorch.config.schema import PatientConfig, SceneConfig
from vrtorch.errors import ArgumentError, ConfigError, VrtorchError
from vrtorch.io.names import safe_name
from vrtorch.jobs.manifest import file_sha256
from vrtorch.jobs.schema import JobConfig

__all__ = ["Job", "Task", "load_job", "apply_override", "parse_shard", "shard_tasks",
           "focus_label", "eye_optics", "camera_optics", "keyed"]

SUFFIX = {"png8": ".png", "png16": ".png", "exr": ".exr"}
MAX_ACCOMMODATION_D = 30.0  # render()'s bound on accommodation (rendering.inputs.check_settings)


@dataclass(frozen=True)
class Task:
    """One render of a job, as plain (picklable, JSON-able) values.

    Attributes:
        index: position in the job's canonical order (sorted so that tasks
            sharing PSFs, the same optics and pupil, are adjacent).
        name: output stem relative to the job folder (``/`` separates folders).
        scene: ``load_scene``'s arguments: ``source`` (``builtin:NAME``, a scene
            YAML or an image) and its options (size, field of view, depth map).
        optics: ``kind`` eye (coefficients µm, pupil mm, wavelength nm,
            accommodation amplitude D) or camera (focal mm, f-number, sensor mm);
            see :func:`eye_optics` and :func:`camera_optics`.
        pupil_mm: render pupil of an eye (None: its measured one; cameras None).
        focus_d: focus proximity, diopters (0 is infinity); None: eyes at
            ``accommodation_d``, cameras at infinity.
        render: RenderSpec fields; format: png8/png16/exr; extras: see OutputSpec.
        inputs: file path -> SHA-256 of every input file the task reads.
        batch: tasks of one batch share their optics and pupil (one PSF family).
        group, frame: animation group ("" for none) and frame number within it.
        compare: comparison sheet the task appears on ("" for none).
        accommodation_d: an eye's accommodation, D, when ``focus_d`` is None
            (job files relax their eyes: 0; ``vrtorch render --accommodation``).
        key: SHA-256 of everything above that decides the outputs.
    """

    index: int
    name: str
    scene_name: str
    scene: dict
    optics_name: str
    optics: dict
    pupil_mm: float | None
    focus_d: float | None
    render: dict
    format: str
    extras: tuple[str, ...]
    inputs: dict
    batch: int
    group: str = ""
    frame: int = 0
    compare: str = ""
    accommodation_d: float = 0.0
    key: str = field(default="", compare=False)

    def outputs(self) -> list[str]:
        """Relative paths of the files the task writes (image first)."""
        files = [self.name + SUFFIX[self.format]]
        if "psf_sheet" in self.extras:
            files.append(self.name + "_psf.png")
        if "depth" in self.extras:
            files.append(self.name + "_depth.exr")
        return files

    def identity(self) -> dict:
        """The values the key hashes."""
        return {"vrtorch": __version__, "name": self.name, "scene": self.scene,
                "inputs": self.inputs, "optics": self.optics, "pupil_mm": self.pupil_mm,
                "focus_d": self.focus_d, "accommodation_d": self.accommodation_d,
                "render": self.render, "format": self.format, "extras": list(self.extras)}


@dataclass(frozen=True)
class Job:
    """A validated job: its config, source, output folder and tasks (canonical order)."""

    config: JobConfig
    source: str
    folder: Path
    tasks: tuple[Task, ...]

    @property
    def name(self) -> str:
        return self.config.name


def eye_optics(patient) -> dict:
    """A task's ``optics`` for a loaded patient: plain values a worker rebuilds the eye from."""
    wf = patient.wavefront
    return {"kind": "eye", "coefficients_um": [float(c) for c in wf.coefficients.tolist()],
            "pupil_mm": wf.pupil_mm, "wavelength_nm": wf.wavelength_nm,
            "accommodation_max_d": patient.accommodation_max_d}


def camera_optics(focal_mm: float, f_number: float, sensor_mm: float,
                  name: str | None = None) -> tuple[str, dict]:
    """(optics name, a task's ``optics``) of a thin-lens camera: ``NAME-fN``, by
    default ``camera-<focal>mm-f<N>`` (``camera-50mm-f2``)."""
    base = name or f"camera-{focal_mm:g}mm"
    return f"{base}-f{f_number:g}", {"kind": "camera", "focal_mm": focal_mm, "f_number": f_number,
                                    "sensor_mm": sensor_mm, "base": base}


def keyed(task: Task) -> Task:
    """``task`` with its ``key``: the SHA-256 of its :meth:`Task.identity`."""
    text = json.dumps(task.identity(), sort_keys=True, separators=(",", ":"))
    return replace(task, key=hashlib.sha256(text.encode()).hexdigest())


def focus_label(focus_d: float | None) -> str:
    if focus_d is None:
        return "relaxed"
    return "inf" if focus_d == 0 else f"{1 / focus_d:.4g}m"


# ---------------------------------------------------------------- overrides

def apply_override(data: Any, text: str) -> Any:
    """``data`` with ``--set key.path=value`` applied (value read as YAML; list
    items by index, e.g. ``scenes.0.width=64``). Returns the new data."""
    if "=" not in text:
        raise ArgumentError(f"--set: expected KEY.PATH=VALUE, got {text!r}")
    path, raw = text.split("=", 1)
    parts = path.strip().split(".")
    if not all(parts):
        raise ArgumentError(f"--set: expected a dotted key path such as render.quality, got {path!r}")
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError:
        raise ArgumentError(f"--set {path}: expected a YAML value, got {raw!r}") from None
    root = {} if data is None else data
    node = root
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        where = ".".join(parts[:i]) or "the job"
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ArgumentError(f"--set {path}: {where} is a list of {len(node)} items; "
                                    f"expected an index 0..{len(node) - 1}, got {part!r}")
            part = int(part)
        elif not isinstance(node, dict):
            raise ArgumentError(f"--set {path}: {where} is a value, not a mapping or a list")
        if last:
            node[part] = value
        else:
            if isinstance(node, dict) and not isinstance(node.get(part), (dict, list)):
                node[part] = {}
            node = node[part]
    return root


# ---------------------------------------------------------------- sharding

def parse_shard(text: str) -> tuple[int, int]:
    """``"I/N"`` -> (I, N) with 0 <= I < N (SLURM_ARRAY_TASK_ID or a Kubernetes
    job completion index starting at 0)."""
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        i, n = -1, 0
    if not (n >= 1 and 0 <= i < n):
        raise ArgumentError(f"--shard: expected I/N with 0 <= I < N, such as 0/4, got {text!r}")
    return i, n


def shard_tasks(tasks, shard: tuple[int, int] | None):
    """Shard I of N: the I-th of N contiguous, nearly equal slices of the
    canonical order (contiguous, so tasks sharing PSFs stay together). The
    shards' union is every task, each once."""
    if shard is None:
        return list(tasks)
    i, n = shard
    total = len(tasks)
    return list(tasks[i * total // n:(i + 1) * total // n])


# ---------------------------------------------------------------- loading

class _Located:
    """Error messages located in the job file."""

    def __init__(self, source: str, lines: dict):
        self.source, self.lines = source, lines

    def error(self, loc: tuple, message: str) -> ConfigError:
        line = _line_of(self.lines, loc)
        head = f"{self.source}:{line}" if line is not None else self.source
        return ConfigError(f"{head}: {'.'.join(str(p) for p in loc)}: {message}")


def _first_line(error: ConfigError) -> ConfigError:
    """One line: the first problem, and how many more there are."""
    lines = str(error).splitlines()
    if len(lines) <= 1:
        return error
    return ConfigError(f"{lines[0]} (and {len(lines) - 1} more problem{'s' * (len(lines) > 2)})")


def read_job_file(spec, model, overrides=()):
    """``(config, path, located)``: the job file ``spec`` (a path or
    ``builtin:NAME`` in ``vrtorch/builtin/jobs``) read with ``overrides``
    (``"key.path=value"``, in order) applied and validated as ``model``;
    ``located`` turns a key path into an error naming the file and line.
    Shared by batch jobs and dataset jobs."""
    path = resolve_config_path(spec, "jobs")
    data, lines = _load_yaml_with_lines(path)
    for text in overrides:
        data = apply_override(data, text)
        # An overridden value is not on the file's line any more: errors about it name
        # the line of the block that holds it (or none), never the replaced value's.
        parts = tuple(text.split("=", 1)[0].strip().split("."))
        lines = {k: v for k, v in lines.items() if k[:len(parts)] != parts}
    try:
        config = parse_model(model, data, path, lines=lines)
    except ConfigError as e:
        raise _first_line(e) from None
    return config, path, _Located(str(path), lines)


def load_job(spec: str | os.PathLike, overrides=(), out: str | os.PathLike | None = None) -> Job:
    """Read, override, validate and expand a job file (see the module docs).

    Args:
        spec: a job YAML path, or ``builtin:NAME`` (``vrtorch/builtin/jobs``).
        overrides: ``"key.path=value"`` strings (``--set``), applied in order.
        out: output folder replacing ``output.folder``.
    """
    config, path, at = read_job_file(spec, JobConfig, overrides)
    base = path.parent
    folder = Path(out) if out is not None else Path(config.output.folder or f"out/{safe_name(config.name)}")
    hashes: dict[str, str] = {}

    def digest(p: Path) -> dict:
        key = str(p)
        if key not in hashes:
            hashes[key] = file_sha256(p)
        return {key: hashes[key]}

    scenes = _scenes(config, base, at, digest)
    optics = _optics(config, base, at, digest)
    tasks = _expand(config, scenes, optics, at)
    return Job(config=config, source=str(path), folder=folder, tasks=tuple(tasks))


def _existing(p: Path, at: _Located, loc: tuple) -> Path:
    if not p.is_file():
        raise at.error(loc, f"expected an existing file, got {str(p)!r}")
    return p


def _scenes(config: JobConfig, base: Path, at: _Located, digest) -> list[tuple[str, dict, dict, int]]:
    """(name, load spec, input hashes, axis index) for every scene, globs expanded."""
    out = []
    for i, s in enumerate(config.scenes):
        loc = ("scenes", i)
        if s.builtin is not None:
            out.append((s.name or s.builtin, {"source": f"builtin:{s.builtin}", "width": s.width,
                                              "height": s.height, "fov_deg": s.fov_deg}, {}, i))
        elif s.file is not None:
            f = _existing(base / s.file, at, loc + ("file",))
            try:
                data, lines = _load_yaml_with_lines(f)
                cfg = parse_model(SceneConfig, data, f, lines=lines)
            except ConfigError as e:
                raise _first_line(e) from None
            image = _existing(f.parent / cfg.image, at, loc + ("file",))
            depth = _existing(f.parent / cfg.depth.path, at, loc + ("file",))
            out.append((s.name or cfg.name, {"source": str(f)},
                        {**digest(f), **digest(image), **digest(depth)}, i))
        else:
            if s.image is not None:
                pairs = [(_existing(base / s.image, at, loc + ("image",)),
                          _existing(base / s.depth, at, loc + ("depth",)))]
            else:
                matches = sorted(p for p in base.glob(s.glob) if p.is_file())
                if not matches:
                    raise at.error(loc + ("glob",), f"expected files matching {s.glob!r} in {base}, "
                                                    "found none")
                try:
                    pairs = [(m, _existing(base / s.depth.format(stem=m.stem), at, loc + ("depth",)))
                             for m in matches]
                except (KeyError, IndexError, ValueError):
                    raise at.error(loc + ("depth",), f"expected a path template with {{stem}}, "
                                                     f"got {s.depth!r}") from None
            for image, depth in pairs:
                name = s.name if s.image is not None and s.name else image.stem
                out.append((name, {"source": str(image), "depth": str(depth),
                                   "fov_deg": s.fov_deg, "depth_kind": s.depth_kind,
                                   "depth_scale_m": s.depth_scale_m},
                            {**digest(image), **digest(depth)}, i))
    return out


def _optics(config: JobConfig, base: Path, at: _Located, digest) -> list[tuple[str, dict, dict, int]]:
    """(name, optics values, input hashes, axis index) of every eye and camera."""
    from vrtorch.optics.camera import ThinLens

    out = []
    for i, e in enumerate(config.eyes):
        loc = ("eyes", i)
        inputs = {}
        try:
            if e.builtin is not None:
                patient = load_patient(f"builtin:{e.builtin}")
            elif e.patient is not None:
                f = _existing(base / e.patient, at, loc + ("patient",))
                patient = load_patient(f)
                inputs = digest(f)
            else:
                given = {k: getattr(e, k) for k in ("wavelength_nm", "zernike", "refraction",
                                                     "higher_order", "accommodation_max_d")
                         if getattr(e, k) is not None}  # the rest: PatientConfig's defaults
                cfg = PatientConfig(name=e.name, source=f"inline in {at.source}", pupil_mm=e.pupil_mm,
                                    **given)
                patient = patient_from_config(cfg, at.source)
        except ConfigError as err:
            key = "builtin" if e.builtin is not None else "patient" if e.patient is not None else "zernike"
            raise at.error(loc + (key,), str(err).splitlines()[0]) from None
        out.append((e.name or patient.name, eye_optics(patient), inputs, i))
    for i, c in enumerate(config.cameras):
        for f_number in c.f_numbers:
            try:
                ThinLens(c.focal_mm, f_number, math.inf, c.sensor_mm)
            except VrtorchError as err:
                raise at.error(("cameras", i), str(err)) from None
            out.append((*camera_optics(c.focal_mm, f_number, c.sensor_mm, c.name), {},
                        len(config.eyes) + i))
    return out


def _pupils(config: JobConfig) -> list[float | None]:
    p = config.pupils_mm
    if p is None:
        return [None]
    if isinstance(p, list):
        return list(p)
    return [round(p.from_mm + (p.to_mm - p.from_mm) * k / (p.frames - 1), 10) for k in range(p.frames)]


def _focus(config: JobConfig) -> list[float | None]:
    """Focus proximities, diopters (0 = infinity); [None] when focus is left out."""
    f = config.focus
    if f is None:
        return [None]
    if f.distances_m is not None:
        return [0.0 if d == math.inf else 1 / d for d in f.distances_m]
    if f.diopters is not None:
        r = f.diopters
        n = round((r.stop - r.start) / r.step)
        return [round(r.start + k * r.step, 10) for k in range(n + 1) if r.start + k * r.step <= r.stop + 1e-9]
    s = f.sweep
    a, b = (0.0 if d == math.inf else 1 / d for d in (s.from_m, s.to_m))
    if s.linear_in == "diopters":
        return [a + (b - a) * k / (s.frames - 1) for k in range(s.frames)]
    return [1 / (s.from_m + (s.to_m - s.from_m) * k / (s.frames - 1)) for k in range(s.frames)]


def _combinations(config, scenes, optics, at):
    """(scene entry, optics entry, pupil, focus, sort key, location) of every task;
    the location is the task's key path in an explicit list, () in a product."""
    pupils, focus = _pupils(config), _focus(config)
    if config.tasks is None:
        for oi, o in enumerate(optics):
            for pi, p in enumerate(pupils if o[1]["kind"] == "eye" else [None]):
                for si, s in enumerate(scenes):
                    for fi, f in enumerate(focus):
                        yield s, o, p, f, (oi, pi, si, fi), ()
        return
    scene_by = {s[0]: s for s in scenes}
    optics_by = {o[0]: o for o in optics}
    for ti, t in enumerate(config.tasks):
        loc = ("tasks", ti)
        if t.scene not in scene_by:
            raise at.error(loc + ("scene",), f"expected one of the scenes' names "
                                             f"({', '.join(scene_by)}), got {t.scene!r}")
        kind, name = ("eye", t.eye) if t.eye is not None else ("camera", t.camera)
        names = [o[0] for o in optics if o[1]["kind"] == kind]
        if name not in names:
            raise at.error(loc + (kind,), f"expected one of the {kind}s' names "
                                          f"({', '.join(names) or 'none given'}), got {name!r}")
        if kind == "camera" and t.pupil_mm is not None:
            raise at.error(loc + ("pupil_mm",), "expected no pupil_mm for a camera (its aperture is "
                                                "focal_mm / f_number)")
        o = optics_by[name]
        f = None if t.focus_m is None else (0.0 if t.focus_m == math.inf else 1 / t.focus_m)
        key = (optics.index(o), t.pupil_mm or 0.0, scenes.index(scene_by[t.scene]), f or 0.0, ti)
        yield scene_by[t.scene], o, t.pupil_mm, f, key, loc


def _expand(config: JobConfig, scenes, optics, at: _Located) -> list[Task]:
    rows = []
    for scene, opt, pupil, focus_d, sort_key, loc in _combinations(config, scenes, optics, at):
        o = opt[1]
        if o["kind"] == "eye" and pupil is not None and pupil > o["pupil_mm"] + 1e-9:
            where = loc + ("pupil_mm",) if loc else ("pupils_mm",)
            raise at.error(where, f"expected pupils <= {o['pupil_mm']:g} mm (the pupil {opt[0]}'s "
                                  f"coefficients were measured over), got {pupil:g} mm")
        if o["kind"] == "camera" and focus_d is not None:
            where = loc + ("focus_m",) if loc else ("focus",)
            if focus_d * o["focal_mm"] * 1e-3 >= 1:
                raise at.error(where, f"expected focus distances beyond {opt[0]}'s focal length "
                                      f"({o['focal_mm'] / 1e3:g} m), got {1 / focus_d:g} m")
            if focus_d > MAX_ACCOMMODATION_D:  # a camera's focus is rendered as accommodation
                raise at.error(where, f"expected camera focus distances >= {1 / MAX_ACCOMMODATION_D:.4g} m, "
                                      f"got {1 / focus_d:g} m")
        rows.append((sort_key, scene, opt, pupil, focus_d))
    rows.sort(key=lambda r: r[0])
    out = config.output
    groups: dict[tuple, list[int]] = {}
    batches: dict[tuple, int] = {}
    tasks = []
    for index, (sort_key, scene, opt, pupil, focus_d) in enumerate(rows):
        group = _group_key(out.animate, scene, opt, pupil, focus_d)
        frames = groups.setdefault(group, []) if group is not None else None
        frame = len(frames) if frames is not None else index
        if frames is not None:
            frames.append(index)
        labels = dict(job=config.name, scene=scene[0], optics=opt[0],
                      pupil="native" if pupil is None else f"{pupil:g}mm",
                      focus=focus_label(focus_d), frame=f"{frame:03d}", index=f"{index:04d}")
        name = _format_name(out.name, labels)
        batch = batches.setdefault((sort_key[0], sort_key[1]), len(batches))
        tasks.append(Task(index=index, name=name, scene_name=scene[0], scene=scene[1],
                          optics_name=opt[0], optics=opt[1], pupil_mm=pupil, focus_d=focus_d,
                          render=config.render.model_dump(), format=out.format,
                          extras=tuple(out.extras), inputs={**scene[2], **opt[2]}, batch=batch,
                          group="" if group is None else _group_name(out.name, labels, out.animate, opt),
                          frame=frame if group is not None else 0,
                          compare=_format_name(out.name, {**labels, "optics": "comparison",
                                                          "frame": "comparison", "index": "comparison"})
                          if "comparison" in out.extras else ""))
    seen: dict[str, Task] = {}
    for t in tasks:
        other = seen.setdefault(t.name.casefold(), t)
        if other is not t:
            raise at.error(("output", "name"), f"expected a template giving every task its own file, "
                                               f"got {out.name!r}, which names tasks {other.index} and "
                                               f"{t.index} both {t.name!r} (add {{focus}}, {{pupil}}, "
                                               "{frame} or {index})")
    return [keyed(t) for t in tasks]


def _group_key(animate, scene, opt, pupil, focus_d):
    if animate is None:
        return None
    if animate == "focus":
        return (scene[0], opt[0], pupil)
    if animate == "pupil":
        return (scene[0], opt[0], focus_d) if opt[1]["kind"] == "eye" else None
    return (scene[0], opt[1]["base"], focus_d) if opt[1]["kind"] == "camera" else None


def _group_name(template: str, labels: dict, animate: str, opt) -> str:
    """The stem of a group's preview files: the frames' name with the animated
    label (and the frame number) replaced by ``sweep``."""
    labels = {**labels, "frame": "sweep", "index": "sweep"}
    if animate == "f_number":
        labels["optics"] = f"{opt[1]['base']}-sweep"
    else:
        labels[animate] = "sweep"
    return _format_name(template, labels)


def _format_name(template: str, labels: dict) -> str:
    text = template.format(**labels)
    parts = [safe_name(p) for p in text.replace("\\", "/").split("/") if p.strip(". ")]
    return "/".join(parts) or "unnamed"

