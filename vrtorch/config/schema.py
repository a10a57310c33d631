"""Pydantic models of vrtorch's YAML configuration files.

Every model forbids unknown keys and NaN/infinite numbers, and every default
lives here, once. Models only validate: building optics objects from them is
the job of :mod:`vrtorch.config.loading`.

Patient files (``configs/patients/*.yaml``) describe one eye. Its aberration
is given either as Zernike coefficients::

    name: keratoconus
    source: "typical published values, see PHYSICS.md"
    pupil_mm: 5.0          # pupil diameter the coefficients were measured over
    wavelength_nm: 555     # reference wavelength of the coefficients (default 555)
    zernike:               # OSA/ANSI Z_n^m -> coefficient in µm
      Z2_0: 2.809
      Z3_-1: -0.601

or as a spectacle refraction, optionally with higher-order terms on top::

    name: myope-3d
    source: "textbook -3 D myope"
    pupil_mm: 6.0
    refraction: {sphere: -3.0, cylinder: 0.0, axis: 0}   # D, D, degrees
    higher_order:          # orders n >= 3 only, µm
      Z4_0: 0.094
    age_years: 25
    accommodation_max_d: 11.0

Zernike keys are ``Z<n>_<m>`` (OSA/ANSI order ``n``, azimuthal frequency
``m``; ``m < 0`` is the sine term), e.g. ``Z2_0`` (defocus), ``Z2_-2``,
``Z3_-1`` (vertical coma), ``Z4_0`` (spherical aberration); ``Z3_+1`` is read
as ``Z3_1``. The refraction gives the order-2 terms by the Thibos power-vector
formulas (paraxial: ``Wavefront.refraction()`` of the loaded eye returns it
exactly); ``higher_order`` terms do not change them.
"""
from __future__ import annotations

import re
from functools import partial
from typing import Annotated, Any, Literal, Optional

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    model_validator,
)
from pydantic_core import PydanticCustomError

from vrtorch.optics.wavefront import MAX_COEFFICIENT_UM

__all__ = [
    "ConfigModel",
    "RefractionConfig",
    "PatientConfig",
    "DepthConfig",
    "ShackHartmannSource",
    "SceneConfig",
    "bounded",
    "parse_zernike_key",
    "zernike_terms",
    "HUMAN_PUPIL_MM",
]

HUMAN_PUPIL_MM = (1.0, 10.0)  # range of a human pupil diameter, mm


def _fail(kind: str, message: str) -> PydanticCustomError:
    """A validation error whose message is ``message`` verbatim (no template
    expansion, so braces are safe). Types start with ``vrtorch.`` so the error
    formatter knows the message already says what it got."""
    return PydanticCustomError(f"vrtorch.{kind}", "{message}", {"message": message})


class ConfigModel(BaseModel):
    """Base of all config models: unknown keys and non-finite numbers are errors."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


# ---------------------------------------------------------------- numbers

def _no_bool(value: Any) -> Any:
    # pydantic's lax mode reads YAML's true/yes as 1.0; a number was meant.
    if isinstance(value, bool):
        raise _fail("number", f"expected a number, got {value!r}")
    return value


def _in_range(low: float, high: float, unit: str, value: float) -> float:
    if not low <= value <= high:
        raise _fail("range", f"expected a value in [{low:g}, {high:g}] {unit}".rstrip()
                    + f", got {value!r}")
    return value


def bounded(low: float, high: float, unit: str = ""):
    """A float type accepting ``low <= x <= high`` (``unit`` only names it in
    messages and the JSON schema). Booleans are refused, numeric strings
    (PyYAML reads ``1e-3`` as a string) are converted."""
    return Annotated[
        float,
        BeforeValidator(_no_bool),
        AfterValidator(partial(_in_range, low, high, unit)),
        Field(json_schema_extra={"minimum": low, "maximum": high, "unit": unit}),
    ]


# ---------------------------------------------------------------- Zernike keys

_KEY = re.compile(r"^Z(\d+)_([+-]?\d+)$")
_KEY_FORM = "Z<n>_<m> with n >= 0, |m| <= n, n - m even (e.g. Z2_0, Z3_-1)"


def parse_zernike_key(key: str) -> tuple[int, int]:
    """``"Z3_-1" -> (3, -1)``; raises ``ValueError`` for anything else."""
    match = _KEY.match(key) if isinstance(key, str) else None
    if match:
        n, m = int(match[1]), int(match[2])
        if abs(m) <= n and (n - m) % 2 == 0:
            return n, m
    raise ValueError(f"expected a Zernike term {_KEY_FORM}, got {key!r}")


def _zernike_key(key: str, min_order: int = 0) -> str:
    try:
        n, _ = parse_zernike_key(key)
    except ValueError as e:
        raise _fail("zernike_key", str(e)) from None
    if n < min_order:
        raise _fail("zernike_key", f"expected a term of order n >= {min_order} "
                    f"(orders below come from `refraction`), got {key!r}")
    return key


def _unique_terms(terms: dict[str, float]) -> dict[str, float]:
    seen: dict[tuple[int, int], str] = {}
    for key in terms:
        nm = parse_zernike_key(key)
        if nm in seen:
            raise _fail("zernike_key", f"expected each term once, got {seen[nm]!r} and "
                        f"{key!r} for Z_{nm[0]}^{nm[1]}")
        seen[nm] = key
    return terms


Coefficient = bounded(-MAX_COEFFICIENT_UM, MAX_COEFFICIENT_UM, "µm")
ZernikeTerms = Annotated[
    dict[Annotated[str, AfterValidator(_zernike_key)], Coefficient],
    AfterValidator(_unique_terms),
]
HigherOrderTerms = Annotated[
    dict[Annotated[str, AfterValidator(partial(_zernike_key, min_order=3))], Coefficient],
    AfterValidator(_unique_terms),
]


def zernike_terms(terms: dict[str, float] | None) -> dict[tuple[int, int], float]:
    """Validated ``{"Z3_-1": c}`` mapping -> ``{(3, -1): c}`` (empty for None)."""
    return {parse_zernike_key(k): v for k, v in (terms or {}).items()}


# ---------------------------------------------------------------- models

class RefractionConfig(ConfigModel):
    """A spectacle refraction: sphere and cylinder in diopters, axis in degrees.

    Minus-cylinder convention is the norm (myopia negative); a plus-cylinder
    prescription gives the same eye, since the power vector does not depend on
    the convention.
    """

    sphere: bounded(-30.0, 30.0, "D")
    cylinder: bounded(-15.0, 15.0, "D") = 0.0
    axis: bounded(0.0, 180.0, "degrees") = 0.0


class ShackHartmannSource(ConfigModel):
    """An aberrometer measurement as the eye's source: a spot image (with its
    sensor geometry) or a slopes table, fitted over the patient's ``pupil_mm``.
    Paths are relative to the patient file."""

    file: Annotated[str, Field(min_length=1)]
    geometry: Optional[str] = None
    max_order: Annotated[int, Field(ge=1, le=12)] = 6


class PatientConfig(ConfigModel):
    """One eye, as written in a patient YAML file (see the module docs).

    Exactly one of ``zernike``, ``refraction`` and ``shack_hartmann``; ``higher_order`` only with
    ``refraction``. Coefficients refer to the pupil ``pupil_mm`` and the
    wavelength ``wavelength_nm``.
    """

    name: Annotated[str, Field(min_length=1)]
    description: str = ""
    source: Annotated[str, Field(min_length=1)]  # where the numbers come from
    pupil_mm: bounded(*HUMAN_PUPIL_MM, "mm")
    wavelength_nm: bounded(380.0, 1100.0, "nm") = 555.0
    zernike: Optional[ZernikeTerms] = None
    refraction: Optional[RefractionConfig] = None
    higher_order: Optional[HigherOrderTerms] = None
    shack_hartmann: Optional[ShackHartmannSource] = None
    age_years: Optional[bounded(0.0, 120.0, "years")] = None
    accommodation_max_d: Optional[bounded(0.0, 20.0, "D")] = None

    @model_validator(mode="after")
    def _one_description_of_the_eye(self) -> PatientConfig:
        given = [k for k in ("zernike", "refraction", "shack_hartmann") if getattr(self, k) is not None]
        if len(given) != 1:
            got = " and ".join(f"`{k}`" for k in given) if given else "none"
            raise _fail("choice", "expected exactly one of `zernike`, `refraction` or "
                        f"`shack_hartmann`, got {got}")
        if self.higher_order is not None and self.refraction is None:
            raise _fail("choice", "expected `higher_order` only together with `refraction` "
                        "(with `zernike`, list every term there), got `higher_order` "
                        "with `zernike`")
        return self



# ---------------------------------------------------------------- scenes

class DepthConfig(ConfigModel):
    """A depth map file: metres (float EXR/TIFF, or integers times ``scale_m``) or diopters."""

    path: str
    kind: Literal["metres", "diopters"] = "metres"
    scale_m: bounded(1e-9, 1e6, "m per count") | None = None
    channel: str | None = None


class SceneConfig(ConfigModel):
    """A scene file: an image with its depth map and field of view. Paths are
    relative to the scene file."""

    name: str
    description: str = ""
    image: str
    depth: DepthConfig
    fov_deg: bounded(0.1, 179.0, "degrees")
