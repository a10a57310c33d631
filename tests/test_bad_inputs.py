"""Bad inputs a demanding user tries (issue 7, items 11-13): each ends in one line
``vrtorch: error: ...`` naming what the user gave and what is valid, exit status 2,
and no file written; nothing exhausts memory or prints a traceback."""
import json
import os
import re
import signal
import subprocess
import sys
import textwrap

import pytest
import torch

from vrtorch import PSFStack
from vrtorch.cli import main
from vrtorch.errors import ArgumentError, OpticsError, ShapeError
from vrtorch.io.depth import write_depth
from vrtorch.io.images import read_image, write_image
from vrtorch.optics.wavefront import Wavefront
from vrtorch.optics.zernike import zernike, zernike_basis, zernike_grad, zernike_sum
from vrtorch.psf import psf_stack


def run_cli(argv, capsys) -> tuple[int, str]:
    """Exit status and stderr of ``vrtorch argv`` run in this process."""
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse exits itself
        rc = e.code
    except KeyboardInterrupt:  # escaping, it would end the test session
        rc = "KeyboardInterrupt escaped main()"
    return rc, capsys.readouterr().err


def run_limited(code: str, *, memory_gb: float = 6, timeout: float = 240) -> subprocess.CompletedProcess:
    """Run Python ``code`` in a child whose address space is capped (RLIMIT_AS), so
    that a regression fails with MemoryError instead of taking the machine down."""
    limit = int(memory_gb * 2**30)
    prelude = (f"import resource; resource.setrlimit(resource.RLIMIT_AS, ({limit}, {limit}))\n")
    return subprocess.run([sys.executable, "-c", prelude + textwrap.dedent(code)],
                          capture_output=True, text=True, timeout=timeout)


def assert_one_line_error(rc: int, err: str, *needles: str) -> None:
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith("vrtorch: error: "), err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, f"{needle!r} not in {err!r}"


def nothing_written(folder) -> bool:
    return not folder.exists() or not any(folder.rglob("*"))


# ---------------------------------------------------------------- item 11: memory

BOMB = "".join(f"{k}: &{k} [{', '.join([f'*{p}'] * 9) if p else ', '.join(['lol'] * 9)}]\n"
               for p, k in zip([""] + list("abcdefgh"), "abcdefghi"))


def test_yaml_alias_bomb_is_refused_without_exhausting_memory(tmp_path):
    """A few hundred bytes of nested aliases stand for 9^9 = 387 million strings; the
    old line mapper walked them all (killed at 22 GB). Under a 3 GB address-space cap
    and a timeout, the loader now refuses the first alias with its line."""
    assert len(BOMB) < 400 and BOMB.count("*") == 72
    path = tmp_path / "bomb.yaml"
    path.write_text(BOMB)
    r = run_limited(f"""
        import sys
        from vrtorch.cli import main
        sys.exit(main(["psf", {str(path)!r}, "-o", {str(tmp_path / 'out')!r}]))
        """, memory_gb=3, timeout=120)
    assert_one_line_error(r.returncode, r.stderr, f"{path}:2:", "aliases are not supported (*a)")
    assert nothing_written(tmp_path / "out")


@pytest.mark.parametrize("text,match", [
    ("name: x\nsource: y\npupil_mm: 5\nzernike: &z {Z2_0: 1}\nhigher: *z\n", ":5:9: unsupported YAML: aliases"),
    ("base: &b {x: 1}\nother:\n  <<: *b\n", ":3:7: unsupported YAML: aliases"),  # merge keys use aliases
    ("a: " + "[" * 2000 + "]" * 2000 + "\n", "expected at most 32 levels of nesting"),
    ("a:\n" + "".join(" " * (2 * i + 2) + f"k{i}:\n" for i in range(200)), "at most 32 levels"),
])
def test_yaml_the_loader_cannot_be_made_to_recurse_or_expand(tmp_path, text, match):
    from vrtorch.config.loading import load_patient

    path = tmp_path / "p.yaml"
    path.write_text(text)
    with pytest.raises(Exception) as info:  # the old code raised RecursionError here
        load_patient(path)
    assert type(info.value).__name__ == "ConfigError" and match in str(info.value)


def test_yaml_files_over_the_size_limit_are_refused_before_parsing(tmp_path):
    from vrtorch.config.loading import MAX_YAML_BYTES, ConfigError, load_patient

    path = tmp_path / "huge.yaml"
    path.write_text("name: x\nsource: y\npupil_mm: 5\nnote: [" + "0, " * (MAX_YAML_BYTES // 3) + "0]\n")
    with pytest.raises(ConfigError, match=r"huge.yaml: expected a YAML file of at most 1 MiB, got 1.0 MiB"):
        load_patient(path)


def test_anchors_without_aliases_and_normal_files_still_load(tmp_path):
    from vrtorch.config.loading import load_patient

    path = tmp_path / "p.yaml"
    path.write_text("name: anchored\nsource: test\npupil_mm: &p 5\nzernike: {Z2_0: 1.0}\n")
    assert load_patient(path).pupil_mm == 5.0


@pytest.mark.slow  # CLI subprocesses
@pytest.mark.parametrize("argv,needles", [
    (["--rays", "10000000000"], ["rays: 10,000,000,000 requested; at most", "fit"]),
    (["--rays", "100000000", "--memory-gb", "4"], ["rays: 100,000,000 requested", "limit of 4 GB"]),
    (["--proximity", "0:4:0.000001"], ["proximities: 4,000,001 depths", "depths fit"]),
    (["--method", "wave", "--proximity", "0:4:0.0001", "--memory-gb", "1"], ["40,001 depths"]),
])
def test_requests_too_large_for_memory_are_refused_with_the_estimate(tmp_path, argv, needles):
    """The estimate comes before any allocation: under a 6 GB address-space cap the old
    code died of RuntimeError / MemoryError tracebacks, the new one refuses in a line."""
    out = tmp_path / "out"
    r = run_limited(f"""
        import sys
        from vrtorch.cli import main
        sys.exit(main(["psf", "builtin:emmetrope", *{argv!r}, "-o", {str(out)!r}]))
        """)
    assert_one_line_error(r.returncode, r.stderr, "expected to need", "more than the limit of",
                          *needles)
    assert nothing_written(out)


def test_memory_refusal_names_the_largest_request_that_fits():
    from vrtorch.psf.memory import psf_stack_bytes

    eye = Wavefront.from_zernike({(2, 0): 0.6, (3, 1): 0.1}, pupil_mm=5.0)  # coma: rays are traced
    limit = 2e8  # bytes
    with pytest.raises(ArgumentError, match=r"at most ([\d,]+) fit") as info:
        psf_stack(eye, [0.0, 1.0], 1.0, rays=10**8, memory_limit_bytes=limit)
    fit = int(re.search(r"at most ([\d,]+) fit", str(info.value)).group(1).replace(",", ""))
    kw = dict(method="rays", depths=2, wavelengths=1, channels=1, size=int(psf_stack(
        eye, [0.0, 1.0], 1.0, rays=1000).size), max_order=eye.max_order)
    assert psf_stack_bytes(rays=fit, **kw) <= limit < psf_stack_bytes(rays=fit + 1, **kw)
    assert psf_stack(eye, [0.0, 1.0], 1.0, rays=fit // 100, memory_limit_bytes=limit).psf.shape[0] == 2


def test_default_memory_limit_is_half_the_physical_memory():
    from vrtorch.psf.memory import default_memory_limit

    total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    assert default_memory_limit() == pytest.approx(total / 2, rel=1e-6)


# ---------------------------------------------------------------- item 12: what to blame

def _patient(tmp_path, zernike: str, pupil_mm: float = 6.0):
    path = tmp_path / "eye.yaml"
    path.write_text(f"name: eye\nsource: test\npupil_mm: {pupil_mm}\nzernike: {{{zernike}}}\n")
    return str(path)


def test_a_huge_coefficient_is_blamed_not_the_size(tmp_path, capsys):
    rc, err = run_cli(["psf", _patient(tmp_path, "Z2_0: 999"), "-o", str(tmp_path / "o")], capsys)
    assert_one_line_error(rc, err, "Z2_0 = 999 µm", "the eye's coefficients alone",
                          "use a coarser pixel_arcmin (at least 7.77 fits)")
    assert "size:" not in err


def test_a_tiny_pixel_pitch_is_blamed_with_the_pitch_that_fits(tmp_path, capsys):
    rc, err = run_cli(["psf", "--pixel-arcmin", "0.001", "-o", str(tmp_path)], capsys)
    assert_one_line_error(rc, err, "at pixel_arcmin=0.001", "at least 0.0359 fits")  # thibos-average, orders 2-7
    assert "size:" not in err
    # The pitch it names does fit, a slightly finer one does not.
    eye = Wavefront.from_zernike({(2, 0): 0.5}, pupil_mm=6.0)
    with pytest.raises(OpticsError, match=r"at least ([\d.]+) fits") as info:
        psf_stack(eye, [0.0, 4.0], 0.01, rays=1000)
    finest = float(re.search(r"at least ([\d.]+) fits", str(info.value)).group(1))
    assert psf_stack(eye, [0.0, 4.0], finest, rays=1000).size <= 2047
    with pytest.raises(OpticsError, match="PSF too wide"):
        psf_stack(eye, [0.0, 4.0], finest * 0.99, rays=1000)


def test_a_wide_defocus_range_is_blamed_with_the_range_that_fits():
    eye = Wavefront.from_zernike({(4, 0): 0.1}, pupil_mm=6.0)
    with pytest.raises(OpticsError, match=r"proximities 0..20 D \(objects at 0.05 m\) .*"
                                          r"proximities up to ([\d.]+) D \(objects beyond") as info:
        psf_stack(eye, [0.0, 20.0], 0.1, rays=1000)
    up = float(re.search(r"up to ([\d.]+) D", str(info.value)).group(1))
    assert psf_stack(eye, [0.0, up * 0.999], 0.1, rays=1000).size <= 2047
    with pytest.raises(OpticsError, match="PSF too wide"):
        psf_stack(eye, [0.0, up * 1.01], 0.1, rays=1000)


@pytest.fixture(scope="module")
def image_files(tmp_path_factory):
    """A 64 x 64 image as 8-bit PNG and float32 EXR, depth maps at 2 m and at 0.1 mm,
    a 16-bit depth PNG of counts, an EXR with one NaN, and a truncated PNG."""
    d = tmp_path_factory.mktemp("scene")
    g = torch.Generator().manual_seed(0)
    img = torch.rand((3, 64, 64), generator=g)
    write_image(d / "img.png", img)
    write_image(d / "img.exr", img)
    write_depth(d / "depth.exr", torch.full((1, 64, 64), 2.0))
    write_depth(d / "tiny_depth.exr", torch.full((1, 64, 64), 1e-4))
    write_image(d / "depth16.png", torch.full((1, 64, 64), 0.5), bits=16, encode_srgb=False)
    nan = img.clone()
    nan[1, 3, 4] = float("nan")
    write_image(d / "nan.exr", nan)
    (d / "corrupt.png").write_bytes((d / "img.png").read_bytes()[:3000])
    return d


def _render_image(files, image="img.png", depth="depth.exr", fov="30"):
    return ["render", "--scene", str(files / image), "--depth", str(files / depth), "--fov-deg", fov,
            "--patient", "builtin:emmetrope", "--quality", "draft"]


def test_a_tiny_field_of_view_is_blamed_with_the_field_that_fits(image_files, tmp_path, capsys):
    rc, err = run_cli(_render_image(image_files, fov="0.01") + ["-o", str(tmp_path)], capsys)
    assert_one_line_error(rc, err, "fov_deg >= 0.0151 over 64 px (got 0.01)")
    assert "size:" not in err and nothing_written(tmp_path)


def test_a_tiny_depth_is_blamed_with_the_distance_that_fits(image_files, tmp_path, capsys):
    rc, err = run_cli(_render_image(image_files, depth="tiny_depth.exr") + ["-o", str(tmp_path)], capsys)
    assert_one_line_error(rc, err, "(objects at 0.0001 m)", "proximities up to")
    assert "size:" not in err and nothing_written(tmp_path)


def test_a_nan_pixel_names_its_file_and_place(image_files, tmp_path, capsys):
    rc, err = run_cli(_render_image(image_files, image="nan.exr") + ["-o", str(tmp_path)], capsys)
    assert_one_line_error(rc, err, f"{image_files / 'nan.exr'}: expected finite pixel values",
                          "channel 'G' at row 3, column 4")
    assert nothing_written(tmp_path)


def test_a_corrupt_png_is_one_line_without_libpng_noise(image_files, tmp_path, capfd):
    """libpng prints "libpng error: ..." on file descriptor 2 itself, and OpenImageIO's
    reason had two lines: capfd sees the process's real stderr."""
    rc = main(_render_image(image_files, image="corrupt.png") + ["-o", str(tmp_path)])
    err = capfd.readouterr().err
    assert_one_line_error(rc, err, f"{image_files / 'corrupt.png'}: cannot read pixels", "IDAT")
    assert "libpng error" not in err


# ---------------------------------------------------------------- item 13: other

def test_a_float_exr_renders_to_16_bit_png_by_default(image_files, tmp_path, capsys):
    """The default took the EXR's 32 bits and failed after the first view."""
    argv = _render_image(image_files, image="img.exr") + ["--patient", "builtin:myope-3d", "-o", str(tmp_path)]
    rc, err = run_cli(argv, capsys)
    assert rc == 0, err
    for name in ("img_emmetrope.png", "img_myope-3d.png"):
        assert read_image(tmp_path / name).bits == 16


def test_psf_size_smaller_than_the_psf_is_refused_with_the_size_that_fits(tmp_path, capsys):
    """A window would crop the PSF and make every number of summary.json describe the
    cropped one; the command refuses instead (the library keeps windows: meta says
    how much each held)."""
    argv = ["psf", "builtin:myope-3d", "--proximity", "0,3", "--rays", "20000"]
    rc, err = run_cli(argv + ["--size", "11", "-o", str(tmp_path / "small")], capsys)
    assert_one_line_error(rc, err, "--size: 11 px crops the PSF, which needs")
    assert nothing_written(tmp_path / "small")
    need = int(re.search(r"needs (\d+) px", err).group(1))
    rc, err = run_cli(argv + ["--size", str(need), "-o", str(tmp_path / "fits")], capsys)
    assert rc == 0, err
    summary = json.loads((tmp_path / "fits" / "summary.json").read_text())
    assert summary["psf_size_px"] == need
    stack = PSFStack.load(tmp_path / "fits" / "psf_stack.npz")
    assert min(stack.meta["window_energy"]) > 1 - 1e-9  # nothing cropped


def test_ctrl_c_exits_130_with_one_line(monkeypatch, capsys):
    import vrtorch.psf

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(vrtorch.psf, "psf_stack", interrupted)
    rc, err = run_cli(["psf", "--rays", "1000"], capsys)
    assert rc == 130 and err == "vrtorch: interrupted\n"


def test_a_real_sigint_mid_computation_exits_130_with_one_line(tmp_path):
    out = tmp_path / "out"
    # The signal is sent from inside the ray splat, so it lands mid-computation on
    # any machine (a timer raced the computation, and PSF slices cached by earlier
    # tests made it finish first); the process gets a cache of its own, and Python's
    # own SIGINT handler, as in a terminal (a test run started in the background,
    # nohup or '&', ignores SIGINT, and children inherit that).
    code = textwrap.dedent(f"""
        import os, signal, sys
        signal.signal(signal.SIGINT, signal.default_int_handler)
        import vrtorch.psf.rays as rays
        from vrtorch.cli import main
        splat = rays._splat
        def interrupted_splat(*args, **kwargs):
            os.kill(os.getpid(), signal.SIGINT)
            return splat(*args, **kwargs)
        rays._splat = interrupted_splat
        sys.exit(main(["psf", "--rays", "4000000", "--proximity", "0:4:0.05", "-o", {str(out)!r}]))
        """)
    env = {**os.environ, "VRTORCH_CACHE_DIR": str(tmp_path / "cache")}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 128 + signal.SIGINT and r.stderr == "vrtorch: interrupted\n", r.stderr
    assert nothing_written(out)


def test_zero_size_inputs_give_empty_results_or_clear_errors():
    e = torch.empty(0, dtype=torch.float64)
    assert zernike(2, 0, e, e).shape == (0,)
    assert [t.shape for t in zernike_grad(3, 1, e, e)] == [(0,), (0,)]
    assert zernike_sum(torch.tensor([0.0, 1.0], dtype=torch.float64), e, e).shape == (0,)
    assert zernike_basis(2, e, e).shape == (6, 0)
    eye = Wavefront.from_zernike({(2, 0): 0.5}, pupil_mm=4.0)
    assert eye.evaluate(e, e).shape == (0,) and eye.gradient(e, e)[0].shape == (0,)
    assert Wavefront.from_zernike({}, pupil_mm=4.0).rms() == 0.0  # no terms: a perfect eye
    for make in (lambda: Wavefront(e, 4.0), lambda: Wavefront.from_osa([], pupil_mm=4.0),
                 lambda: Wavefront.from_noll([], pupil_mm=4.0)):
        with pytest.raises(OpticsError, match="coefficients: expected a non-empty 1-D list"):
            make()
    with pytest.raises(OpticsError, match="proximities: expected at least one"):
        psf_stack(eye, [], 1.0)
    with pytest.raises(OpticsError, match="wavelengths_nm: expected at least one wavelength"):
        psf_stack(eye, [0.0], 1.0, wavelengths_nm=[], channels="rgb")
    for psf, channels in ((torch.zeros(0, 1, 5, 5), ("Y",)), (torch.zeros(2, 0, 5, 5), ())):
        with pytest.raises(ShapeError, match=r"with D, C >= 1 and odd h and w"):
            PSFStack(psf, torch.zeros(psf.shape[0]), 1.0, channels=channels)
    with pytest.raises(ShapeError, match=r"C, H, W >= 1"):
        write_image("never.png", torch.zeros(3, 0, 4))


# ---------------------------------------------------------------- every numeric flag

BAD = ("nan", "inf", "-1", "0", "1e30")
# flag -> (command prefix, values that are valid among BAD, names the message may use)
FLAGS = {
    "--pixel-arcmin": ("psf", (), ("pixel_arcmin",)),
    "--pupil-mm": ("psf", (), ("pupil_mm",)),
    "--accommodation": ("psf", ("0",), ("accommodation",)),
    "--rays": ("psf", (), ("rays",)),
    "--size": ("psf", (), ("size",)),
    "--seed": ("psf", ("0",), ("seed",)),
    "--gamma": ("psf", (), ("gamma",)),
    "--memory-gb": ("psf", ("inf", "1e30"), ("memory_limit_bytes",)),
    "--width": ("render", (), ("width",)),
    "--height": ("render", (), ("height",)),
    "--layer-spacing": ("render", (), ("layer_spacing",)),
    "--sensor-mm": ("camera", (), ("sensor_width_mm",)),
    "--depth-scale-m": ("counts", (), ("scale_m",)),
    "--fov-deg": ("image", (), ("fov_deg",)),
    "--max-order": ("fit-sh", (), ("max_order",)),
}
RANGE = re.compile(r"expected (a value in [\[(]|an integer|an odd PSF width in|a positive integer|"
                   r"to need .* at most)")


@pytest.mark.parametrize("flag,value", [(f, v) for f, (_, ok, _) in FLAGS.items() for v in BAD if v not in ok])
def test_every_numeric_flag_refuses_nan_inf_negative_zero_and_huge(flag, value, image_files, tmp_path, capsys):
    kind, _, names = FLAGS[flag]
    out = tmp_path / "out"
    base = {
        "psf": ["psf", "--proximity", "0,1", "--rays", "1000"],
        "render": ["render", "--width", "64", "--patient", "builtin:emmetrope", "--quality", "draft"],
        "camera": ["render", "--width", "64", "--camera", "50:2", "--focus-m", "2", "--quality", "draft"],
        "counts": _render_image(image_files, depth="depth16.png") + ["--depth-scale-m", "0.001"],
        "image": ["render", "--scene", str(image_files / "img.png"), "--depth",
                  str(image_files / "depth.exr"), "--patient", "builtin:emmetrope", "--quality", "draft"],
        "fit-sh": ["fit-sh", "configs/shack_hartmann/spots.png", "--geometry", "configs/shack_hartmann/sensor.yaml"],
    }[kind]
    target = out / "p.yaml" if kind == "fit-sh" else out
    rc, err = run_cli(base + [flag, value, "-o", str(target)], capsys)
    assert_one_line_error(rc, err)
    assert flag in err or any(n in err for n in names), err
    assert RANGE.search(err), err
    assert nothing_written(out)
