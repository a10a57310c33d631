"""PSFRequest: what to compute, as a value.

A request names every input of :func:`~vrtorch.psf.build.psf_stack` (the
optics as plain numbers, the sampling, the proximities) plus the per-slice
crop, dtype and device. It is frozen, hashable and JSON-serialisable, and its
:meth:`~PSFRequest.key` (a SHA-256 of canonical JSON and the vrtorch version)
is the same in every process and on every machine, so caches, manifests and
job workers can name a PSF stack without computing it. :meth:`build` calls
``psf_stack`` with exactly the request's fields, so the key and the
computation cannot drift apart.

>>> eye = Wavefront.from_refraction(-1.0, pupil_mm=4.0)
>>> req = PSFRequest.of(eye, [0.0, 1.0], pixel_arcmin=1.0, rays=10_000)
>>> req.key() == PSFRequest.from_json(req.to_json()).key()
True
>>> tuple(req.build().psf.shape)
(2, 1, 17, 17)
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import MISSING, dataclass, fields, replace

import torch

from vrtorch._version import __version__
from vrtorch.errors import ArgumentError, check_choice
from vrtorch.optics.camera import ThinLens
from vrtorch.optics.chromatic import DEFAULT_DISPLAY
from vrtorch.optics.wavefront import Wavefront
from vrtorch.psf.build import DEFAULT_RAYS, as_wavefront, psf_stack, psf_stacks, slice_windows
from vrtorch.psf.stack import PSFStack

__all__ = ["PSFRequest", "build_requests"]

_DTYPES = {"float32": torch.float32, "float64": torch.float64}
# Fields that describe the optics; every other field but crop_energy, dtype and
# device is a keyword argument of psf_stack of the same name.
_OPTICS = ("coefficients_um", "pupil_mm", "wavelength_nm")
_NOT_PSF_STACK = _OPTICS + ("proximities", "pixel_arcmin", "crop_energy", "dtype", "device")


def _canonical(value):
    """Floats as themselves (JSON writes the shortest round-trip form), -0.0 as
    0.0, tuples as lists: one text for one value."""
    if isinstance(value, float):
        return 0.0 if value == 0 else value
    if isinstance(value, (tuple, list)):
        return [_canonical(v) for v in value]
    return value


@dataclass(frozen=True)
class PSFRequest:
    """A PSF stack to compute (units as in :func:`~vrtorch.psf.build.psf_stack`).

    Attributes:
        coefficients_um: OSA/ANSI Zernike coefficients, µm, trailing zeros dropped.
        pupil_mm: pupil diameter the coefficients refer to (the rendering pupil), mm.
        wavelength_nm: wavelength the coefficients refer to, nm.
        proximities: diopters of the slices.
        pixel_arcmin: angular pitch of the PSF grid, arcmin.
        accommodation: diopters the eye focuses on top of its refraction.
        chromatic_aberration: the eye's LCA (True for eyes, False for cameras).
        method, channels, rays, rays_at_px, seed, sampling, stiles_crawford,
        wavelengths_nm, display, size, oversample: as in ``psf_stack``.
        crop_energy: crop each slice to the smallest centred square holding this
            fraction of its energy (zero outside, renormalised); None keeps the
            full window.
        dtype: ``"float32"`` or ``"float64"``; device: e.g. ``"cpu"``, ``"cuda"``.
    """

    coefficients_um: tuple[float, ...]
    pupil_mm: float
    wavelength_nm: float
    proximities: tuple[float, ...]
    pixel_arcmin: float
    accommodation: float = 0.0
    chromatic_aberration: bool = True
    method: str = "rays"
    channels: str = "mono"
    rays: int = DEFAULT_RAYS
    rays_at_px: int | None = None
    seed: int = 0
    sampling: str = "stratified"
    stiles_crawford: bool = False
    wavelengths_nm: tuple[float, ...] | None = None
    display: str = DEFAULT_DISPLAY
    size: int | None = None
    oversample: int | None = None
    crop_energy: float | None = None
    dtype: str = "float64"
    device: str = "cpu"

    def __post_init__(self):
        c = [float(v) for v in self.coefficients_um]
        while len(c) > 1 and c[-1] == 0.0:
            c.pop()
        object.__setattr__(self, "coefficients_um", tuple(c))
        object.__setattr__(self, "proximities", tuple(float(p) for p in self.proximities))
        if self.wavelengths_nm is not None:
            object.__setattr__(self, "wavelengths_nm", tuple(float(v) for v in self.wavelengths_nm))
        check_choice("method", self.method, ("rays", "wave"))
        check_choice("channels", self.channels, ("mono", "rgb"))
        check_choice("dtype", self.dtype, tuple(_DTYPES))
        if self.crop_energy is not None and not 0 < self.crop_energy <= 1:
            raise ArgumentError(f"crop_energy: expected a fraction in (0, 1] or None, "
                                f"got {self.crop_energy!r}")

    # ---------------------------------------------------------------- making one
    @classmethod
    def of(cls, optics, proximities, pixel_arcmin: float, *, pupil_mm: float | None = None,
           chromatic_aberration: bool | None = None, dtype=None, device=None,
           **settings) -> PSFRequest:
        """The request for ``psf_stack(optics, proximities, pixel_arcmin, **settings)``.

        ``optics`` is a ``Wavefront`` or ``ThinLens`` (rescaled to ``pupil_mm``
        if given); ``dtype`` and ``device`` default to the optics'. Other
        keywords are ``psf_stack``'s, plus ``crop_energy``.
        """
        wf = as_wavefront(optics, pupil_mm)
        if chromatic_aberration is None:
            chromatic_aberration = not isinstance(optics, ThinLens)
        dtype = dtype or wf.dtype
        allowed = {f.name for f in fields(cls)} - set(_NOT_PSF_STACK) | {"crop_energy"}
        if set(settings) - allowed:
            raise ArgumentError(f"PSFRequest.of: unknown settings {sorted(set(settings) - allowed)}; "
                                f"expected some of {sorted(allowed)}")
        prox = torch.as_tensor(proximities, dtype=torch.float64).reshape(-1).tolist()
        return cls(coefficients_um=tuple(wf.coefficients.detach().double().cpu().tolist()),
                   pupil_mm=wf.pupil_mm, wavelength_nm=wf.wavelength_nm,
                   proximities=tuple(prox), pixel_arcmin=float(pixel_arcmin),
                   chromatic_aberration=bool(chromatic_aberration),
                   dtype=str(dtype).removeprefix("torch."),
                   device=str(torch.device(device) if device is not None else wf.device), **settings)

    def with_proximities(self, proximities) -> PSFRequest:
        return replace(self, proximities=tuple(float(p) for p in proximities))

    def slices(self) -> list[PSFRequest]:
        """One single-proximity request per slice (what a cache stores)."""
        return [self.with_proximities([p]) for p in self.proximities]

    # ---------------------------------------------------------------- computing
    def wavefront(self) -> Wavefront:
        """The optics as a ``Wavefront`` in the request's dtype and device."""
        return Wavefront(torch.tensor(self.coefficients_um, dtype=_DTYPES[self.dtype],
                                      device=self.device), self.pupil_mm, self.wavelength_nm)

    def stack_arguments(self) -> dict:
        """Keyword arguments of ``psf_stack`` this request stands for."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in _NOT_PSF_STACK}

    def build(self, wavefront: Wavefront | None = None) -> PSFStack:
        """Compute the stack. ``wavefront`` replaces the request's own optics by
        a live one with the same numbers (e.g. coefficients that carry
        gradients); it must describe the same eye."""
        if wavefront is None:
            return build_requests([self])[0]
        if (wavefront.pupil_mm, wavefront.wavelength_nm) != (self.pupil_mm, self.wavelength_nm):
            raise ArgumentError("wavefront: expected the request's pupil and wavelength "
                                f"({self.pupil_mm:g} mm, {self.wavelength_nm:g} nm), got "
                                f"({wavefront.pupil_mm:g} mm, {wavefront.wavelength_nm:g} nm)")
        return self._finish(psf_stack(wavefront, list(self.proximities), self.pixel_arcmin,
                                      **self.stack_arguments()))

    def _finish(self, stack: PSFStack) -> PSFStack:
        if self.crop_energy is not None:
            stack = stack.trim(self.crop_energy)
        return replace(stack, meta={**stack.meta, "request_key": self.key()})

    def windows(self) -> list[int]:
        """Each slice's window width in pixels, without computing it (an upper
        bound of its cropped kernel; see :func:`~vrtorch.psf.build.slice_windows`)."""
        return slice_windows(self.wavefront(), self.proximities, self.pixel_arcmin,
                             accommodation=self.accommodation, method=self.method,
                             channels=self.channels, wavelengths_nm=self.wavelengths_nm,
                             size=self.size, chromatic_aberration=self.chromatic_aberration)

    # ---------------------------------------------------------------- naming
    def to_dict(self) -> dict:
        # Not dataclasses.asdict: its deep copy of every tuple was most of key()'s
        # time; the fields are numbers, strings and tuples of them.
        return {f.name: _canonical(getattr(self, f.name)) for f in fields(self)}

    def to_json(self) -> str:
        """Canonical JSON (sorted keys, no spaces): equal requests give equal text."""
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"), allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> PSFRequest:
        data = json.loads(text)
        names = {f.name for f in fields(cls)}
        if not isinstance(data, dict) or set(data) - names:
            raise ArgumentError(f"PSFRequest.from_json: expected an object with keys from "
                                f"{sorted(names)}, got {text[:80]!r}")
        missing = sorted(f.name for f in fields(cls) if f.default is MISSING and f.name not in data)
        if missing:
            raise ArgumentError(f"PSFRequest.from_json: expected the keys {missing} too, got "
                                f"{text[:80]!r}")
        tuples = ("coefficients_um", "proximities", "wavelengths_nm")
        return cls(**{k: tuple(v) if k in tuples and v is not None else v for k, v in data.items()})

    def key(self) -> str:
        """SHA-256 (hex) of the canonical JSON and the vrtorch version, with the
        device reduced to its type (``cuda:1`` computes what ``cuda:0`` does)."""
        data = self.to_dict()
        data["device"] = torch.device(self.device).type
        text = json.dumps({"vrtorch": __version__, "request": data}, sort_keys=True,
                          separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode()).hexdigest()


def build_requests(requests) -> list[PSFStack]:
    """``[r.build() for r in requests]``, computed together: requests that
    differ only in their optics and proximities (many eyes at one setting)
    go through one :func:`~vrtorch.psf.build.psf_stacks` call, which shares
    the ray sampling and the slope evaluation among them."""
    requests = list(requests)
    out: list[PSFStack | None] = [None] * len(requests)
    groups: dict[str, list[int]] = {}
    for i, r in enumerate(requests):
        setting = json.dumps({**r.stack_arguments(), "pixel_arcmin": r.pixel_arcmin,
                              "dtype": r.dtype, "device": r.device}, sort_keys=True, default=str)
        groups.setdefault(setting, []).append(i)
    for members in groups.values():
        first = requests[members[0]]
        stacks = psf_stacks([requests[i].wavefront() for i in members],
                            [list(requests[i].proximities) for i in members], first.pixel_arcmin,
                            **first.stack_arguments())
        for i, stack in zip(members, stacks):
            out[i] = requests[i]._finish(stack)
    return out
