"""The occlusion cases of issue 9: layered scenes, the eye that views each, and
vrtorch's and the seed-style baselines' errors against the layered truth.

Used by ``scripts/bench_occlusion.py`` (which prints the table) and by the
tests of the occluder-opacity fix.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import torch

from vrtorch.bench.baselines import seed_layers
from vrtorch.bench.metrics import score
from vrtorch.optics.wavefront import Wavefront
from vrtorch.rendering.pipeline import render
from vrtorch.rendering.planes import PlanesReference, render_planes_reference
from vrtorch.scenes.layered import LayeredScene

__all__ = ["OcclusionCase", "occlusion_cases", "truth_of", "methods_of", "edge_coverage"]


@dataclass(frozen=True)
class OcclusionCase:
    """A layered scene seen by one eye: ``sphere_d`` (diopters) and
    ``pupil_mm``, accommodated ``accommodation`` diopters."""

    scene: str
    sphere_d: float
    pupil_mm: float
    accommodation: float
    description: str

    def eye(self) -> Wavefront:
        return Wavefront.from_refraction(self.sphere_d, pupil_mm=self.pupil_mm)


def occlusion_cases() -> list[OcclusionCase]:
    """The outside check's cases (issue 9): a -1.25 D eye with a 4 mm pupil,
    far point 0.8 m, on the three planes and on white over black; an
    emmetrope focused at 1.2 m on the window (both planes between layers)."""
    return [
        OcclusionCase("three-planes", -1.25, 4.0, 0.0,
                      "-1.25 D eye, 4 mm pupil, focused at 0.8 m (the cards)"),
        OcclusionCase("window", 0.0, 4.0, 1 / 1.2, "emmetrope, 4 mm pupil, focused at 1.2 m"),
        OcclusionCase("white-over-black", -1.25, 4.0, 0.0,
                      "-1.25 D eye, 4 mm pupil, focused at 0.8 m (the black plane)"),
    ]


def truth_of(case: OcclusionCase, scene: LayeredScene, *, samples: int = 4096, seed: int = 0,
             channels: str = "mono") -> PlanesReference:
    """The layered truth of ``case`` on ``scene``."""
    return render_planes_reference(scene.planes, case.eye(), fov_deg=scene.fov_deg,
                                   width=scene.width, height=scene.height,
                                   accommodation=case.accommodation, samples=samples, seed=seed,
                                   channels=channels)


def methods_of(case: OcclusionCase, scene: LayeredScene, truth: PlanesReference, *,
               qualities=("draft", "default", "high"), channels: str = "mono") -> dict[str, dict]:
    """vrtorch at each quality and the seed-style baselines (hard layers at the
    default quality's spacing, with and without fill) on the truth's pinhole
    view; ``{method: {"image": (1, C, H, W), "spacing": D (None for quality
    'reference': no layers), "seconds": wall time, "score": ...}}``."""
    image, depth = truth.pinhole, truth.depth_m
    eye = case.eye()
    out = {}
    for q in qualities:
        t0 = time.perf_counter()
        r = render(image, depth, eye, fov_deg=scene.fov_deg, accommodation=case.accommodation,
                   quality=q, channels=channels, generator=torch.Generator().manual_seed(0))
        out[f"vrtorch {q}"] = {"image": r.image, "spacing": r.report.spacing,
                               "seconds": time.perf_counter() - t0}
    spacing = out["vrtorch default"]["spacing"] if "vrtorch default" in out else \
        next(v["spacing"] for v in out.values() if v["spacing"] is not None)
    for fill in (False, True):
        t0 = time.perf_counter()
        img = seed_layers(image, depth, eye, fov_deg=scene.fov_deg, layer_spacing=spacing,
                          accommodation=case.accommodation, fill=fill, channels=channels)
        out["hard layers" + (" + fill" if fill else "")] = {"image": img, "spacing": spacing,
                                                           "seconds": time.perf_counter() - t0}
    for entry in out.values():
        entry["score"] = score(entry["image"], truth)
    return out


def edge_coverage(image: torch.Tensor, truth: PlanesReference, plane: int) -> float:
    """Mean of ``image`` (channel 0) over the pixels where plane ``plane``'s
    true coverage is strictly between 5% and 95% (its blurred edge band): for
    a white plane over black this is the rendered coverage there, to compare
    with the same mean of ``truth.image``."""
    c = truth.coverage[:, plane:plane + 1]
    band = (c > 0.05) & (c < 0.95)
    return float(image[:, :1][band].mean())
