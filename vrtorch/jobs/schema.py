"""Pydantic models of job files: what to render, through what, and where to write it.

A job names its axes (scenes, eyes, cameras, pupils, focus) and renders their
product, or an explicit list of ``tasks`` drawn from them::

    name: seed-figures
    scenes:
      - builtin: room                 # or file: scene.yaml, image: + depth: + fov_deg:,
        width: 320                    #    or glob: "shots/*.png" with depth: "{stem}_depth.exr"
    eyes:
      - builtin: keratoconus          # or patient: my-eye.yaml
      - name: aberration-free         # inline: zernike: {...} or refraction: {...}
        zernike: {}
        pupil_mm: 6.0
    cameras:
      - {focal_mm: 100, f_number: [2.8, 5.6]}   # a list of f-numbers: one camera each
    pupils_mm: [5.7]                  # or {from_mm: 2, to_mm: 7, frames: 6}; default: each eye's own
    focus: {distances_m: [inf, 0.4]}  # or {diopters: {start, stop, step}} or {sweep: {...}}
    render: {quality: draft}
    output: {folder: out/seed, format: png8, name: "{scene}_{optics}_{pupil}_{focus}"}

Paths in a job file are relative to the file; the output folder is relative
to the working directory. Every model forbids unknown keys; every default is
here, once. ``docs/jobs.md`` is generated from these models
(``scripts/gen_jobs_docs.py``).
"""
from __future__ import annotations

import math
import string
from typing import Annotated, Any, Literal, Optional, Union

from pydantic import AfterValidator, Field, PlainValidator, WithJsonSchema, model_validator

from vrtorch.config.schema import (HUMAN_PUPIL_MM, ConfigModel, HigherOrderTerms, RefractionConfig,
                                   ZernikeTerms, _fail, bounded)

__all__ = ["SceneSpec", "EyeSpec", "CameraSpec", "PupilSweep", "FocusRange", "FocusSweep",
           "FocusSpec", "RenderSpec", "OutputSpec", "TaskSpec", "JobConfig", "NAME_FIELDS",
           "MIN_DISTANCE_M", "MAX_FRAMES"]

MIN_DISTANCE_M = 0.01  # nearest focus or depth distance a job may name, m (100 D)
MAX_FRAMES = 10_000  # frames of one sweep
#: Placeholders of ``output.name``.
NAME_FIELDS = ("job", "scene", "optics", "pupil", "focus", "frame", "index")


def _distance(value: Any) -> float:
    """A distance in metres: a number >= MIN_DISTANCE_M, or ``inf`` (YAML ``.inf`` or
    the word ``inf``) for infinity."""
    if isinstance(value, str) and value.strip().lower() in ("inf", ".inf", "infinity"):
        return math.inf
    if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value) \
            or not (value == math.inf or MIN_DISTANCE_M <= value <= 1e6):
        raise _fail("distance", f"expected a distance in [{MIN_DISTANCE_M:g}, 1e6] m or inf, "
                                f"got {value!r}")
    return float(value)


Distance = Annotated[Any, PlainValidator(_distance),
                     WithJsonSchema({"anyOf": [{"type": "number", "minimum": MIN_DISTANCE_M},
                                               {"const": "inf"}], "unit": "m"})]
Pupil = bounded(*HUMAN_PUPIL_MM, "mm")
Name = Annotated[str, Field(min_length=1, max_length=80)]
Frames = Annotated[int, Field(ge=2, le=MAX_FRAMES)]
ImageSize = Annotated[int, Field(ge=64, le=8192)]


def _exactly_one(model, keys: tuple[str, ...]) -> str:
    given = [k for k in keys if getattr(model, k) is not None]
    if len(given) != 1:
        got = " and ".join(f"`{k}`" for k in given) if given else "none"
        raise _fail("choice", f"expected exactly one of {', '.join(f'`{k}`' for k in keys)}, got {got}")
    return given[0]


def _only_with(model, kind: str, allowed: dict[str, tuple[str, ...]]) -> None:
    """Keys that belong to other kinds of entry than ``kind`` are refused."""
    for key, kinds in allowed.items():
        if getattr(model, key) is not None and kind not in kinds:
            raise _fail("choice", f"expected `{key}` only with {' or '.join(f'`{k}`' for k in kinds)}, "
                                  f"got it with `{kind}`")


# ---------------------------------------------------------------- scenes

class SceneSpec(ConfigModel):
    """One scene, or a folder of them: exactly one of ``builtin`` (a procedural
    scene, sized by ``width``/``height``, seen through ``fov_deg``, default the
    scene's: room 60, dof 39.6, tumbling-e 16 degrees), ``file`` (a scene
    YAML), ``image`` (with ``depth`` and ``fov_deg``) or ``glob`` (image files;
    ``depth`` is a template in which ``{stem}`` is each image's name without
    extension)."""

    builtin: Optional[Literal["room", "dof", "tumbling-e"]] = None
    file: Optional[Name] = None
    image: Optional[Name] = None
    glob: Optional[Name] = None
    depth: Optional[Name] = None
    fov_deg: Optional[bounded(0.1, 179.0, "degrees")] = None
    depth_kind: Literal["metres", "diopters"] = "metres"
    depth_scale_m: Optional[bounded(1e-9, 1e6, "m per count")] = None
    width: Optional[ImageSize] = None
    height: Optional[ImageSize] = None
    name: Optional[Name] = None

    @model_validator(mode="after")
    def _one_kind(self) -> SceneSpec:
        kind = _exactly_one(self, ("builtin", "file", "image", "glob"))
        _only_with(self, kind, {"width": ("builtin",), "height": ("builtin",),
                                "depth": ("image", "glob"), "fov_deg": ("builtin", "image", "glob"),
                                "depth_scale_m": ("image", "glob")})
        if kind in ("image", "glob") and (self.depth is None or self.fov_deg is None):
            raise _fail("choice", f"expected `depth` and `fov_deg` with `{kind}`, got "
                                  f"depth={self.depth!r}, fov_deg={self.fov_deg!r}")
        if kind == "glob" and self.name is not None:
            raise _fail("choice", "expected no `name` with `glob` (each scene is named by its file)")
        return self

    @property
    def kind(self) -> str:
        return next(k for k in ("builtin", "file", "image", "glob") if getattr(self, k) is not None)


# ---------------------------------------------------------------- optics

class EyeSpec(ConfigModel):
    """One eye: exactly one of ``builtin`` (a built-in patient), ``patient`` (a
    patient YAML), ``zernike`` (inline OSA/ANSI coefficients, µm) or
    ``refraction`` (an inline prescription, with optional ``higher_order``).
    Inline eyes need ``name`` and ``pupil_mm`` (the pupil their coefficients
    refer to)."""

    builtin: Optional[Name] = None
    patient: Optional[Name] = None
    zernike: Optional[ZernikeTerms] = None
    refraction: Optional[RefractionConfig] = None
    higher_order: Optional[HigherOrderTerms] = None
    name: Optional[Name] = None
    pupil_mm: Optional[Pupil] = None
    wavelength_nm: Optional[bounded(380.0, 1100.0, "nm")] = None
    accommodation_max_d: Optional[bounded(0.0, 20.0, "D")] = None

    @model_validator(mode="after")
    def _one_kind(self) -> EyeSpec:
        kind = _exactly_one(self, ("builtin", "patient", "zernike", "refraction"))
        inline = ("zernike", "refraction")
        _only_with(self, kind, {"higher_order": ("refraction",), "pupil_mm": inline,
                                "wavelength_nm": inline, "accommodation_max_d": inline})
        if kind in inline and (self.name is None or self.pupil_mm is None):
            raise _fail("choice", f"expected `name` and `pupil_mm` with an inline eye (`{kind}`), "
                                  f"got name={self.name!r}, pupil_mm={self.pupil_mm!r}")
        return self


class CameraSpec(ConfigModel):
    """A thin-lens camera; a list of ``f_number`` values gives one camera each
    (a depth-of-field sweep). Its focus comes from the job's ``focus``."""

    name: Optional[Name] = None
    focal_mm: bounded(1.0, 5000.0, "mm")
    f_number: Union[bounded(0.5, 1000.0), Annotated[list[bounded(0.5, 1000.0)], Field(min_length=1)]]
    sensor_mm: bounded(1.0, 1000.0, "mm") = 36.0

    @property
    def f_numbers(self) -> list[float]:
        return list(self.f_number) if isinstance(self.f_number, list) else [self.f_number]


# ---------------------------------------------------------------- pupils and focus

class PupilSweep(ConfigModel):
    """``frames`` pupil diameters from ``from_mm`` to ``to_mm``, equally spaced."""

    from_mm: Pupil
    to_mm: Pupil
    frames: Frames


class FocusRange(ConfigModel):
    """Focus proximities ``start, start + step, ...`` up to ``stop`` (included),
    diopters (0 is infinity)."""

    start: bounded(0.0, 1 / MIN_DISTANCE_M, "D")
    stop: bounded(0.0, 1 / MIN_DISTANCE_M, "D")
    step: bounded(1e-3, 1 / MIN_DISTANCE_M, "D")

    @model_validator(mode="after")
    def _ordered(self) -> FocusRange:
        if self.stop < self.start:
            raise _fail("range", f"expected stop >= start, got start={self.start:g}, stop={self.stop:g}")
        if (self.stop - self.start) / self.step >= MAX_FRAMES:
            raise _fail("range", f"expected at most {MAX_FRAMES} values, got "
                                 f"{(self.stop - self.start) / self.step + 1:.0f}")
        return self


class FocusSweep(ConfigModel):
    """A focus pull over ``frames`` frames from ``from_m`` to ``to_m`` metres,
    equally spaced in diopters (default) or in metres."""

    from_m: Distance
    to_m: Distance
    frames: Frames
    linear_in: Literal["diopters", "metres"] = "diopters"

    @model_validator(mode="after")
    def _finite_in_metres(self) -> FocusSweep:
        if self.linear_in == "metres" and math.inf in (self.from_m, self.to_m):
            raise _fail("range", "expected finite distances for a sweep linear in metres "
                                 "(use linear_in: diopters to start or end at infinity)")
        return self


class FocusSpec(ConfigModel):
    """Where eyes and cameras focus: exactly one of ``distances_m`` (a list),
    ``diopters`` (a range) or ``sweep`` (a focus pull). An eye accommodates
    within its amplitude (a note says when it cannot); a camera focuses exactly."""

    distances_m: Optional[Annotated[list[Distance], Field(min_length=1)]] = None
    diopters: Optional[FocusRange] = None
    sweep: Optional[FocusSweep] = None

    @model_validator(mode="after")
    def _one_kind(self) -> FocusSpec:
        _exactly_one(self, ("distances_m", "diopters", "sweep"))
        return self


# ---------------------------------------------------------------- settings and outputs

class RenderSpec(ConfigModel):
    """Settings of every render (as :func:`vrtorch.render`'s arguments).
    ``seed`` seeds the ray sampling; 0 is :func:`vrtorch.render`'s own
    sampling, so a job's default render is the one ``vrtorch render`` makes."""

    quality: Literal["draft", "default", "high", "reference"] = "default"
    method: Literal["rays", "wave"] = "rays"
    channels: Optional[Literal["mono", "rgb"]] = None  # default: rgb for eyes on colour scenes
    assignment: Literal["soft", "hard"] = "soft"
    layer_spacing: Optional[bounded(1e-4, 10.0, "D")] = None
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)] = 0  # ray sampling

    @model_validator(mode="after")
    def _reference_has_no_layers(self) -> RenderSpec:
        if self.quality == "reference":
            unused = [k for k, bad in (("layer_spacing", self.layer_spacing is not None),
                                       ("method: wave", self.method == "wave"),
                                       ("assignment: hard", self.assignment == "hard")) if bad]
            if unused:
                raise _fail("choice", f"expected no {', '.join(f'`{k}`' for k in unused)} with "
                                      "`quality: reference` (no layers or PSFs: the image is warped "
                                      "through each pupil ray)")
        return self


def _template(text: str) -> str:
    try:
        fields = [f for _, f, _, _ in string.Formatter().parse(text) if f is not None]
    except ValueError as e:
        raise _fail("template", f"expected a name template such as '{{scene}}_{{optics}}', "
                                f"got {text!r} ({e})") from None
    bad = [f for f in fields if f not in NAME_FIELDS]
    if bad:
        raise _fail("template", f"expected placeholders from {{{', '.join(NAME_FIELDS)}}}, "
                                f"got {{{bad[0]}}}")
    return text


class OutputSpec(ConfigModel):
    """Where and how results are written. ``name`` is a template of each
    task's file name (without extension; ``/`` makes sub-folders) with the
    placeholders ``{job}``, ``{scene}``, ``{optics}``, ``{pupil}`` (e.g.
    ``5.7mm``, ``native``), ``{focus}`` (e.g. ``0.4m``, ``inf``, ``relaxed``),
    ``{frame}`` (000, 001, ... along ``animate``) and ``{index}`` (the task's
    number). ``extras``: ``psf_sheet`` (each task's PSF contact sheet),
    ``depth`` (each task's depth map as EXR), ``comparison`` (for each scene,
    pupil and focus, the renders of all optics side by side, written when all
    are done; named like the tasks with ``{optics}`` = ``comparison``). ``animate``: the axis along
    which frames form an animation; each group of frames also gets a GIF
    preview and a contact strip."""

    folder: Optional[Name] = None  # default out/<job name>
    format: Literal["png8", "png16", "exr"] = "png8"
    name: Annotated[str, Field(min_length=1, max_length=200), AfterValidator(_template)] = \
        "{scene}_{optics}_{pupil}_{focus}"
    extras: list[Literal["psf_sheet", "depth", "comparison"]] = []
    animate: Optional[Literal["focus", "pupil", "f_number"]] = None
    fps: Annotated[int, Field(ge=1, le=60)] = 12


class TaskSpec(ConfigModel):
    """One task of an explicit list: a scene and an eye or a camera, by name
    (as the axes name them), with a pupil and a focus distance."""

    scene: Name
    eye: Optional[Name] = None
    camera: Optional[Name] = None
    pupil_mm: Optional[Pupil] = None
    focus_m: Optional[Distance] = None

    @model_validator(mode="after")
    def _one_optics(self) -> TaskSpec:
        _exactly_one(self, ("eye", "camera"))
        return self


class JobConfig(ConfigModel):
    """A job file. Tasks are the product scenes x (eyes + cameras) x pupils x
    focus, or the explicit ``tasks`` list. ``pupils_mm`` applies to eyes only
    (a camera's aperture is its focal length over its f-number); left out, each
    eye renders at its own (measured) pupil. ``focus`` left out: eyes relaxed
    (no accommodation), cameras focused at infinity."""

    name: Name
    description: str = ""
    scenes: Annotated[list[SceneSpec], Field(min_length=1)]
    eyes: list[EyeSpec] = []
    cameras: list[CameraSpec] = []
    pupils_mm: Optional[Union[Annotated[list[Pupil], Field(min_length=1)], PupilSweep]] = None
    focus: Optional[FocusSpec] = None
    render: RenderSpec = RenderSpec()
    output: OutputSpec = OutputSpec()
    tasks: Optional[Annotated[list[TaskSpec], Field(min_length=1)]] = None

    @model_validator(mode="after")
    def _some_optics(self) -> JobConfig:
        if not self.eyes and not self.cameras:
            raise _fail("choice", "expected at least one entry in `eyes` or `cameras`, got none")
        if self.render.quality == "reference" and "psf_sheet" in self.output.extras:
            raise _fail("choice", "expected no `psf_sheet` in `output.extras` with `render.quality: "
                                  "reference` (it renders without PSFs)")
        if self.tasks is not None and (self.pupils_mm is not None or self.focus is not None):
            raise _fail("choice", "expected `pupils_mm` and `focus` in each task when `tasks` "
                                  "is given, got them at the top level too")
        return self
