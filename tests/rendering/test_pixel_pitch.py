"""Image pixel pitch at a wide field: the angle one pixel subtends at the image
centre is ``2 tan(fov / 2) / W`` rad (PHYSICS.md, pinhole projection), not the
small-angle ``fov / W``. At 90 degrees the two differ by 4 / pi = 1.27, at
120 degrees by 1.65, so each check below tells them apart by far more than
its tolerance."""
import math

import pytest
import torch

from vrtorch import Wavefront
from vrtorch.rendering.inputs import fov_for_pitch, pixel_arcmin_for
from vrtorch.rendering.plan import plan_render
from vrtorch.rendering.planes import render_planes_reference
from vrtorch.scenes.canvas import Canvas, Scene
from vrtorch.scenes.layered import Plane

RAD_ARCMIN = 180 * 60 / math.pi

# (fov_deg, W, tan(fov / 2)) with the tangent written out: 1 at 90 degrees, sqrt(3) at 120.
WIDE = [(90.0, 100, 1.0), (120.0, 64, math.sqrt(3.0)), (60.0, 960, 1 / math.sqrt(3.0))]


@pytest.mark.parametrize("fov_deg,W,half_tan", WIDE)
def test_pixel_arcmin_for_is_the_pinhole_pitch(fov_deg, W, half_tan):
    assert pixel_arcmin_for(fov_deg, W) == pytest.approx(2 * half_tan / W * RAD_ARCMIN, rel=1e-12)


@pytest.mark.parametrize("fov_deg,W,half_tan", WIDE)
def test_fov_for_pitch_is_the_field_of_the_pinhole_pitch(fov_deg, W, half_tan):
    # The inverse: W pixels of 2 tan(fov / 2) / W rad span fov, not W times the pitch.
    assert fov_for_pitch(2 * half_tan / W * RAD_ARCMIN, W) == pytest.approx(fov_deg, rel=1e-12)


def test_pixel_arcmin_for_is_not_the_small_angle_pitch():
    """Negative control: the small-angle pitch is 27 % off at 90 degrees."""
    small_angle = math.radians(90.0) / 100 * RAD_ARCMIN
    assert pixel_arcmin_for(90.0, 100) / small_angle == pytest.approx(4 / math.pi, rel=1e-12)


def test_render_plan_uses_the_pinhole_pitch():
    """plan_render blurs with PSFs sampled at the pinhole pitch of its field."""
    image = torch.full((1, 1, 6, 8), 0.5, dtype=torch.float64)
    depth = torch.full((1, 1, 6, 8), 2.0, dtype=torch.float64)
    plan = plan_render(image, depth, Wavefront.from_zernike({}, pupil_mm=3.0), fov_deg=90.0,
                       quality="draft")
    assert plan.pixel_arcmin == pytest.approx(2 * 1.0 / 8 * RAD_ARCMIN, rel=1e-12)


def test_planes_reference_uses_the_pinhole_pitch():
    W, H, m = 8, 6, 2
    plane = Plane(1.0, torch.full((1, H + 2 * m, W + 2 * m), 0.5, dtype=torch.float64))
    ref = render_planes_reference([plane], Wavefront.from_zernike({}, pupil_mm=3.0), fov_deg=120.0,
                                  width=W, height=H, accommodation=1.0, samples=64, replicates=2)
    assert ref.pixel_arcmin == pytest.approx(2 * math.sqrt(3.0) / W * RAD_ARCMIN, rel=1e-12)


@pytest.mark.parametrize("fov_deg,W,half_tan", WIDE)
def test_scene_and_canvas_pitch_is_the_pinhole_pitch(fov_deg, W, half_tan):
    want = 2 * half_tan / W * RAD_ARCMIN
    assert Canvas(W, 4, fov_deg).pixel_arcmin == pytest.approx(want, rel=1e-12)
    scene = Scene(name="t", image=torch.zeros(1, 3, 4, W), depth_m=torch.ones(1, 1, 4, W),
                  fov_deg=fov_deg, description="")
    assert scene.pixel_arcmin == pytest.approx(want, rel=1e-12)
