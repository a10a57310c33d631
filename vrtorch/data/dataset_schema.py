"""Pydantic models of dataset job files (``vrtorch dataset JOB.yaml``): which
photographs, through which population of eyes, how many pairs, where to.

::

    name: training-pairs
    images:
      glob: "photos/*.png"             # or folder: photos
      depth: "photos/depth/{stem}.png" # optional; left out, each crop goes on a plane
      depth_kind: diopters
      depth_scale_m: 0.0001
      pixel_arcmin: 1.0
    depth: plane                       # images without maps: plane or tilted (see tilt_d)
    eyes: {pupil_mm: [3, 6], sphere: [-2, 0.5], proximity: [0, 2]}
    count: 1000
    seed: 0
    crop: 128
    render: {quality: draft, channels: mono}
    output: {folder: out/pairs, extras: [depth, psf, coefficients], webdataset: {samples_per_shard: 500}}

Paths are relative to the job file; the output folder to the working
directory. Every model forbids unknown keys.
"""
from __future__ import annotations

from typing import Annotated, Literal, Optional

from pydantic import Field, model_validator

from vrtorch.config.schema import ConfigModel, _fail, bounded
from vrtorch.jobs.schema import Name, _exactly_one

__all__ = ["DatasetImages", "DatasetEyes", "DatasetCameras", "DatasetRender", "WebDatasetSpec", "DatasetOutput",
           "DatasetJobConfig", "MAX_COUNT"]

MAX_COUNT = 100_000_000  # pairs of one job


def _pair(low: float, high: float, unit: str):
    """A (min, max) pair of numbers in [low, high]."""
    return Annotated[list[bounded(low, high, unit)], Field(min_length=2, max_length=2)]


def _ordered(model, keys: tuple[str, ...]) -> None:
    for key in keys:
        value = getattr(model, key)
        if value is not None and value[0] > value[1]:
            raise _fail("range", f"expected `{key}` as [min, max] with min <= max, got {list(value)}")


class DatasetImages(ConfigModel):
    """The photographs: exactly one of ``folder`` (its PNG, JPEG, TIFF and EXR
    files) or ``glob``, read as linear light; sample ``k`` crops image
    ``k mod N`` (sorted by path). ``depth`` is an optional template of each
    image's depth map, in which ``{stem}`` is the image's name without
    extension; every image must then have one. ``pixel_arcmin`` is the angular
    size of one pixel: a crop of ``crop`` pixels spans ``crop * pixel_arcmin``
    arcmin (exactly: 2 tan(field / 2) = crop x pitch)."""

    folder: Optional[Name] = None
    glob: Optional[Name] = None
    depth: Optional[Name] = None
    depth_kind: Literal["metres", "diopters"] = "metres"
    depth_scale_m: Optional[bounded(1e-9, 1e6, "m per count")] = None
    pixel_arcmin: bounded(0.01, 60.0, "arcmin") = 1.0

    @model_validator(mode="after")
    def _one_kind(self) -> DatasetImages:
        _exactly_one(self, ("folder", "glob"))
        if self.depth is None and self.depth_scale_m is not None:
            raise _fail("choice", "expected `depth_scale_m` only with `depth`, got it without")
        return self


class DatasetEyes(ConfigModel):
    """The population of eyes (``vrtorch.data.EyeSampler``): Thibos 2002 at
    6 mm, piston and tilt zero. ``pupil_mm``, ``accommodation`` and
    ``proximity`` are [min, max] ranges drawn uniformly; ``sphere`` (with
    optional ``cylinder``, minus cylinder, and ``axis``) replaces the
    population's refraction by a uniformly drawn spectacle one; ``hoa_scale``
    scales orders >= 3. ``proximity`` is where an image without a depth map is
    placed (0 D is infinity). ``pool``: draw only ``pool`` eyes and use eye
    ``k mod pool`` (their PSFs then repeat and are built once per process)."""

    pupil_mm: _pair(0.001, 6.0, "mm") = [3.0, 6.0]
    sphere: Optional[_pair(-20.0, 20.0, "D")] = None
    cylinder: Optional[_pair(-10.0, 0.0, "D")] = None
    axis: Optional[_pair(0.0, 180.0, "degrees")] = None
    hoa_scale: bounded(0.0, 10.0) = 1.0
    accommodation: _pair(0.0, 20.0, "D") = [0.0, 0.0]
    proximity: _pair(0.0, 20.0, "D") = [0.0, 3.0]
    pool: Optional[Annotated[int, Field(ge=1, le=MAX_COUNT)]] = None

    @model_validator(mode="after")
    def _ranges(self) -> DatasetEyes:
        _ordered(self, ("pupil_mm", "sphere", "cylinder", "axis", "accommodation", "proximity"))
        if self.sphere is None and (self.cylinder is not None or self.axis is not None):
            raise _fail("choice", "expected `sphere` with `cylinder` and `axis` (they replace the "
                                  "population's refraction together), got no sphere")
        return self


class DatasetCameras(ConfigModel):
    """Thin-lens cameras instead of eyes (``vrtorch.data.CameraSampler``):
    focal length, f-number, focus (diopters, 0 is infinity) and the plane
    proximity of images without a depth map, each a [min, max] range drawn
    uniformly. The nearest focus must be possible for the longest, widest
    lens drawn."""

    focal_mm: _pair(1.0, 5000.0, "mm") = [35.0, 85.0]
    f_number: _pair(0.5, 1000.0, "") = [2.8, 16.0]
    focus_d: _pair(0.0, 100.0, "D") = [0.0, 2.0]
    proximity: _pair(0.0, 20.0, "D") = [0.0, 3.0]
    sensor_mm: bounded(1.0, 1000.0, "mm") = 36.0
    pool: Optional[Annotated[int, Field(ge=1, le=MAX_COUNT)]] = None

    @model_validator(mode="after")
    def _ranges(self) -> DatasetCameras:
        from vrtorch.data.cameras import CameraSampler
        from vrtorch.errors import ArgumentError

        _ordered(self, ("focal_mm", "f_number", "focus_d", "proximity"))
        try:
            CameraSampler(focal_mm=tuple(self.focal_mm), f_number=tuple(self.f_number),
                          focus_d=tuple(self.focus_d), sensor_mm=self.sensor_mm)
        except ArgumentError as e:
            raise _fail("range", str(e)) from None
        return self


class DatasetRender(ConfigModel):
    """Settings of every render (as :func:`vrtorch.render`'s arguments);
    ``channels`` left out: RGB (the eye's chromatic aberration) for colour
    images, else mono."""

    quality: Literal["draft", "default", "high"] = "draft"
    method: Literal["rays", "wave"] = "rays"
    channels: Optional[Literal["mono", "rgb"]] = None


class WebDatasetSpec(ConfigModel):
    """WebDataset tar shards ``shards/pairs-NNNNNN.tar``: shard ``s`` holds
    samples ``s * samples_per_shard`` to ``(s + 1) * samples_per_shard - 1``,
    written once all of them are done."""

    samples_per_shard: Annotated[int, Field(ge=1, le=1_000_000)] = 1000


class DatasetOutput(ConfigModel):
    """What is written for sample ``k`` (six digits or more, ``000042``):
    ``aberrated/k.png`` and ``sharp/k.png`` (8- or 16-bit sRGB-encoded PNG),
    one ``metadata.jsonl`` row (Hugging Face imagefolder) and with ``extras``:
    ``depth`` (``depth/k.npy``, float32 metres, (crop, crop), ``inf`` for
    infinity), ``psf`` (``psf/k.npy``, float32 (channels, psf_size, psf_size),
    the PSF at the crop's median proximity, centred) and ``coefficients``
    (the eye's Zernike coefficients in the metadata). ``webdataset``: also
    tar shards of the same files."""

    folder: Optional[Name] = None  # default out/<job name>
    format: Literal["png8", "png16"] = "png8"
    extras: list[Literal["depth", "psf", "coefficients"]] = ["coefficients"]
    psf_size: Annotated[int, Field(ge=1, le=1023, multiple_of=1)] = 63
    webdataset: Optional[WebDatasetSpec] = None

    @model_validator(mode="after")
    def _odd_psf(self) -> DatasetOutput:
        if self.psf_size % 2 == 0:
            raise _fail("range", f"expected an odd `psf_size` (a centred PSF), got {self.psf_size}")
        return self


class DatasetJobConfig(ConfigModel):
    """A dataset job file: ``count`` pairs, sample ``k`` drawn from
    ``sample_seed(seed, k)`` alone (eye, crop place, plane), so any sample can
    be regenerated alone and the set does not depend on workers or shards.
    ``depth``: where images without a depth map go, ``plane`` (fronto-parallel
    at the sample's proximity) or ``tilted`` (a plane through that proximity at
    the crop's centre whose proximity changes by a span drawn from ``tilt_d``,
    diopters, across the crop along a random direction). ``eyes`` or
    ``cameras``: the population each sample's optics are drawn from
    (default: ``eyes`` with its defaults)."""

    name: Name
    description: str = ""
    images: DatasetImages
    depth: Literal["plane", "tilted"] = "plane"
    tilt_d: _pair(0.0, 20.0, "D") = [0.0, 2.0]
    eyes: Optional[DatasetEyes] = None  # default: DatasetEyes(); or cameras (not both)
    cameras: Optional[DatasetCameras] = None
    count: Annotated[int, Field(ge=1, le=MAX_COUNT)]
    seed: Annotated[int, Field(ge=0, le=2**62)] = 0
    crop: Annotated[int, Field(ge=8, le=4096)] = 128
    render: DatasetRender = DatasetRender()
    output: DatasetOutput = DatasetOutput()

    @model_validator(mode="after")
    def _ranges(self) -> DatasetJobConfig:
        _ordered(self, ("tilt_d",))
        return self

    @property
    def optics(self) -> DatasetEyes | DatasetCameras:
        """The sampler's section: ``cameras`` if given, else ``eyes`` (or its defaults)."""
        return self.cameras or self.eyes or DatasetEyes()
