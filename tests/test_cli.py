"""The command line: every subcommand end to end on built-in data, and its errors."""
import json

import pytest
import torch
import yaml

from vrtorch import PSFStack, load_patient
from vrtorch.cli import main, parse_range
from vrtorch.io.images import read_image


def test_parse_range_includes_stop():
    assert parse_range("0:1:0.25") == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert parse_range("0,0.5,3") == [0.0, 0.5, 3.0]


def test_psf_writes_stack_contact_sheet_and_summary(tmp_path, capsys):
    assert main(["psf", "builtin:myope-3d", "--proximity", "0:3:1",
                 "--rays", "20000", "-o", str(tmp_path)]) == 0
    stack = PSFStack.load(tmp_path / "psf_stack.npz")
    assert stack.psf.shape[:2] == (4, 1) and stack.meta["patient"] == "myope-3d"
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["refraction"]["sphere_d"] == pytest.approx(-3.0, abs=0.05)
    assert summary["refraction"]["method"] == "paraxial"
    assert [d["proximity_d"] for d in summary["depths"]] == [0.0, 1.0, 2.0, 3.0]
    widths = [d["rms_radius_arcmin"][0] for d in summary["depths"]]
    assert widths[3] < widths[0]  # the myope's far point is 33 cm
    sheet = read_image(tmp_path / "contact_sheet.png")
    assert sheet.pixels.shape[0] >= 3 and min(sheet.pixels.shape[1:]) > 100
    assert "wrote" in capsys.readouterr().out


def test_psf_wave_reports_strehl(tmp_path):
    assert main(["psf", "builtin:emmetrope", "--method", "wave", "--proximity", "0,1",
                 "--pupil-mm", "3", "-o", str(tmp_path)]) == 0
    depths = json.loads((tmp_path / "summary.json").read_text())["depths"]
    assert 0 < depths[1]["strehl"][0] < depths[0]["strehl"][0] <= 1.0


def test_psf_strehl_never_exceeds_one_for_an_infrared_referenced_eye(tmp_path):
    """Issue 7.2: this command reported Strehl 3.8, 3.0, 5.2 (a reference defocused by
    the 840 nm eye's chromatic shift)."""
    assert main(["psf", "builtin:from-aberrometer", "--method", "wave", "--pupil-mm", "3",
                 "--proximity", "3.5,4.12,4.5", "--pixel-arcmin", "0.25", "-o", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["wavelengths_nm"] == [555.0]
    for d in summary["depths"]:
        assert 0 < d["strehl"][0] <= 1.0 and 0 <= d["strehl_marechal"][0] <= 1.0


def test_render_focuses_an_infrared_referenced_eye_at_the_rendered_wavelength(tmp_path, capsys):
    """Issue 7.1: --focus-m 0.2 for the 840 nm from-aberrometer eye rendered in mono
    (555 nm) accommodates 1 / 0.2 + M + R(555) - R(840), M at 840 nm."""
    eye = load_patient("builtin:from-aberrometer").wavefront
    lca = lambda nm: 1.68524 - 0.63346 / (nm / 1000 - 0.21410)  # noqa: E731 (Thibos 1992)
    want = 5.0 + eye.refraction().M + lca(555) - lca(840)
    assert main(["render", "--scene", "builtin:dof", "--width", "96", "--patient", "builtin:from-aberrometer",
                 "--focus-m", "0.2", "--channels", "mono", "--quality", "draft", "-o", str(tmp_path)]) == 0
    assert f"accommodation {want:g} D" in capsys.readouterr().out


def test_render_patients_and_camera(tmp_path, capsys):
    assert main(["render", "--width", "192", "--patient", "builtin:myope-3d", "--camera", "50:2",
                 "--focus-m", "2", "--quality", "draft", "-o", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "proximity D" in out and "total" in out  # the report is printed
    for name in ("room_myope-3d.png", "room_camera-50mm-f2.png", "comparison.png"):
        assert (tmp_path / name).is_file()
    img = read_image(tmp_path / "room_myope-3d.png")
    assert img.pixels.shape == (3, 108, 192) and img.bits == 8


def test_render_reuses_psfs_from_the_persistent_cache(tmp_path, capsys):
    """A second run (a new process would see the same folder) reads every PSF
    slice from --cache-dir, computes none, and writes the same pixels."""
    args = ["render", "--width", "64", "--patient", "builtin:myope-3d", "--quality", "draft",
            "--cache-dir", str(tmp_path / "cache")]
    assert main([*args, "-o", str(tmp_path / "a")]) == 0
    first = capsys.readouterr().out
    assert main([*args, "-o", str(tmp_path / "b")]) == 0
    second = capsys.readouterr().out
    computed = int(first.split(" slice(s) read, ")[1].split()[0])
    assert computed > 0 and f"0 slice(s) read, {computed} computed" in first
    assert f"{computed} slice(s) read, 0 computed" in second
    a, b = (read_image(tmp_path / d / "room_myope-3d.png").pixels for d in "ab")
    assert torch.equal(a, b)
    assert main([*args[:-2], "--no-cache", "-o", str(tmp_path / "c")]) == 0
    assert "PSF cache" not in capsys.readouterr().out
    assert torch.equal(read_image(tmp_path / "c" / "room_myope-3d.png").pixels, a)


def test_render_image_file_with_depth_map(tmp_path):
    from vrtorch.io.depth import write_depth
    from vrtorch.io.images import write_image
    from vrtorch.scenes import get_scene

    scene = get_scene("dof", width=120)
    write_image(tmp_path / "in.png", scene.image[0], bits=16)
    write_depth(tmp_path / "in_depth.exr", scene.depth_m[0])
    assert main(["render", "--scene", str(tmp_path / "in.png"), "--depth", str(tmp_path / "in_depth.exr"),
                 "--fov-deg", str(scene.fov_deg), "--patient", "builtin:emmetrope", "--quality", "draft",
                 "-o", str(tmp_path / "out")]) == 0
    img = read_image(tmp_path / "out" / "in_emmetrope.png")
    assert img.bits == 16  # output bit depth follows the input


def test_render_writes_what_the_same_job_writes(tmp_path, capsys):
    """`vrtorch render` is the one-scene shortcut of `vrtorch run`: the same eye
    (pupil, focus) and camera give the same bytes through both."""
    args = ["--width", "64", "--patient", "builtin:myope-3d", "--pupil-mm", "4", "--camera", "50:2",
            "--focus-m", "0.5", "--quality", "draft", "--no-cache"]
    assert main(["render", *args, "-o", str(tmp_path / "render")]) == 0
    job = {"name": "same", "scenes": [{"builtin": "room", "width": 64}], "eyes": [{"builtin": "myope-3d"}],
           "cameras": [{"focal_mm": 50, "f_number": 2}], "pupils_mm": [4], "focus": {"distances_m": [0.5]},
           "render": {"quality": "draft"}, "output": {"name": "{scene}_{optics}"}}
    (tmp_path / "job.yaml").write_text(yaml.safe_dump(job))
    assert main(["run", str(tmp_path / "job.yaml"), "-o", str(tmp_path / "run"), "--quiet", "--no-cache"]) == 0
    for name in ("room_myope-3d.png", "room_camera-50mm-f2.png"):
        assert (tmp_path / "render" / name).read_bytes() == (tmp_path / "run" / name).read_bytes(), name
    # and the shortcut keeps no manifest: its folder holds the images and the sheet only
    assert sorted(p.name for p in (tmp_path / "render").iterdir()) == \
        ["comparison.png", "room_camera-50mm-f2.png", "room_myope-3d.png"]


def test_render_accommodation_and_field_of_view_of_a_builtin_scene(tmp_path, capsys):
    """--accommodation (no --focus-m) is the eye's accommodation, as render()'s; --fov-deg
    sets a built-in scene's field (here the seed's 46 degree room)."""
    from vrtorch import render
    from vrtorch.io.images import write_image
    from vrtorch.scenes import get_scene

    assert main(["render", "--width", "64", "--fov-deg", "46", "--patient", "builtin:emmetrope",
                 "--accommodation", "1.5", "--quality", "draft", "--no-cache", "-o", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    scene = get_scene("room", width=64, fov_deg=46)
    assert f"at {scene.pixel_arcmin:.3f} arcmin/px" in out and "accommodation 1.5 D" in out
    want = render(scene.image, scene.depth_m, load_patient("builtin:emmetrope").wavefront, fov_deg=46,
                  accommodation=1.5, quality="draft").image[0]
    write_image(tmp_path / "want.png", want, bits=8)
    assert (tmp_path / "room_emmetrope.png").read_bytes() == (tmp_path / "want.png").read_bytes()


def test_fit_sh_writes_a_loadable_patient(tmp_path):
    out = tmp_path / "measured.yaml"
    assert main(["fit-sh", "configs/shack_hartmann/spots.png", "--geometry",
                 "configs/shack_hartmann/sensor.yaml", "-o", str(out)]) == 0
    assert out.with_suffix(".png").is_file()
    patient = load_patient(out)
    r = patient.wavefront.refraction()
    assert (r.sphere, r.cylinder) == pytest.approx((-3.0, -1.0), abs=0.02)  # D
    assert r.axis == pytest.approx(30.0, abs=0.5)  # degrees; clinics resolve 1 degree
    assert yaml.safe_load(out.read_text())["name"] == "measured"


@pytest.mark.parametrize("argv,match", [
    (["psf", "builtin:nobody"], "unknown built-in patient 'nobody'"),
    (["psf", "missing.yaml"], "missing.yaml"),
    (["psf", "--proximity", "3:1:1"], "--proximity: expected START:STOP:STEP"),
    (["psf", "--pupil-mm", "9"], "cannot extrapolate"),
    (["render", "--scene", "builtin:kitchen"], "expected one of"),
    (["render", "--scene", "photo.png"], "needs a depth map"),
    (["render", "--camera", "50"], "FOCAL_MM:F_NUMBER"),
    *[(["render", "--width", "64", *who, "--focus-m", bad], "focus_m: expected a value in (0, inf] m")
      for who in (["--patient", "builtin:emmetrope"], ["--camera", "50:2"]) for bad in ("0", "-1", "nan")],
    (["render", "--width", "64", "--camera", "50:2", "--focus-m", "0.04"],
     "focus_m: expected a focus distance beyond the focal length (0.05 m for a 50 mm lens"),
    (["fit-sh", "configs/shack_hartmann/spots.png"], "needs its sensor geometry"),
])
def test_errors_are_one_line_without_traceback(argv, match, capsys, tmp_path):
    assert main(argv + ["-o", str(tmp_path / "x.yaml" if argv[0] == "fit-sh" else tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vrtorch: error: ") and match in err and "Traceback" not in err
