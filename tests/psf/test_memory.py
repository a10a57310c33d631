"""The memory estimate psf_stack checks before allocating: an upper bound on the
measured peak, not far above it, and a refusal that names what fits."""
import json
import os
import subprocess
import sys
import textwrap

import pytest
import torch

from vrtorch.errors import ArgumentError
from vrtorch.optics.wavefront import Wavefront
from vrtorch.psf import psf_stack
from vrtorch.psf.memory import format_bytes, psf_stack_bytes

# Runs one psf_stack in a fresh process (after a small warm-up call of the same kind)
# and prints the growth of its peak resident memory next to the estimate.
_CHILD = textwrap.dedent("""
    import gc, json, resource, sys  # resource: the page size
    import torch
    torch.set_num_threads(1)
    from vrtorch.optics.wavefront import Wavefront
    from vrtorch.psf import psf_stack
    from vrtorch.psf.memory import psf_stack_bytes
    cfg = json.loads(sys.argv[1])
    eye = Wavefront.from_zernike({(2, 0): 0.5, (3, 1): 0.3, (4, 0): 0.1, (6, 0): 0.02},
                                 pupil_mm=cfg.pop("pupil_mm"), dtype=getattr(torch, cfg.pop("dtype")))
    prox = torch.linspace(0, cfg.pop("max_d"), cfg.pop("depths")).tolist()
    psf_stack(eye, prox[:1], **{**cfg, "rays": 1000})
    gc.collect()
    # Keep what is resident now resident (where allowed): a page reclaimer (this machine
    # runs DAMON) could evict some of it, and its return would count as growth.
    import ctypes
    ctypes.CDLL(None).mlockall(1)  # MCL_CURRENT; fails quietly without the privilege
    with open("/proc/self/statm") as f:
        before = int(f.read().split()[1]) * resource.getpagesize()
    st = psf_stack(eye, prox, **cfg)
    # VmHWM, the peak of this process's own memory map. Not ru_maxrss: Linux carries it
    # over an execve from the parent's map, so a parent that once held 2 GB (a pytest
    # process after a big test) would show as this child's peak.
    with open("/proc/self/status") as f:
        peak = next(int(line.split()[1]) * 1024 for line in f if line.startswith("VmHWM:"))
    m = st.meta
    est = psf_stack_bytes(method=m["method"], depths=len(st), wavelengths=len(m["wavelengths_nm"]),
                          channels=len(st.channels), size=st.size, dtype=st.dtype,
                          max_order=eye.max_order, rays=m.get("rays", 0),
                          pupil_samples=m.get("pupil_samples", 0), oversample=m.get("oversample", 1),
                          stiles_crawford=m["stiles_crawford"],
                          windows=m["windows"] if m["method"] == "wave" else None)
    print(json.dumps({"measured": peak - before, "estimate": est}))
""")


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc for resident memory")
@pytest.mark.parametrize("cfg", [
    dict(method="rays", rays=4_000_000, depths=3, max_d=1.0, pixel_arcmin=1.0),  # per-ray tensors
    dict(method="rays", rays=8_000_000, depths=3, max_d=1.0, pixel_arcmin=1.0, dtype="float32"),
    dict(method="rays", rays=200_000, depths=40, max_d=4.0, pixel_arcmin=0.5, channels="rgb"),  # histograms
    dict(method="wave", depths=160, max_d=6.0, pixel_arcmin=0.5),  # many slices, many window widths
    dict(method="wave", depths=2, max_d=8.0, pixel_arcmin=0.5, pupil_mm=7.0),  # large pupil grids
], ids=["rays", "rays-float32", "rays-rgb-histograms", "wave-slices", "wave-pupil"])
def test_estimate_bounds_the_measured_peak_within_2_5x(cfg):
    """Peak resident memory of a fresh process (after a warm-up call) against the
    estimate; the allocator's slack allows the measured peak 25% over it."""
    cfg = {"pupil_mm": 6.0, "dtype": "float64", **cfg}
    # The estimate counts what the code holds at once; glibc's heuristics (a threshold for
    # mmap that moves as blocks are freed, one heap per thread) keep freed blocks mapped by
    # amounts that vary from run to run: 0.93x to 1.32x of the estimate here, on one CI run.
    # A fixed threshold and one heap return every large block when it is freed, so the
    # peak measured is what the code holds.
    tunables = "glibc.malloc.mmap_threshold=1048576:glibc.malloc.arena_max=1"
    env = {**os.environ, "GLIBC_TUNABLES": ":".join(filter(None, [os.environ.get("GLIBC_TUNABLES"), tunables]))}
    r = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(cfg)], capture_output=True,
                       text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    measured, estimate = out["measured"], out["estimate"]
    assert measured > 150e6  # large enough that the interpreter's own noise does not matter
    assert measured <= 1.25 * estimate, (format_bytes(measured), format_bytes(estimate))
    assert estimate <= 2.5 * measured, (format_bytes(measured), format_bytes(estimate))


def test_estimate_grows_with_what_drives_it():
    kw = dict(method="rays", depths=17, wavelengths=1, channels=1, size=63)
    assert psf_stack_bytes(rays=2 * 10**9, **kw) == pytest.approx(2 * psf_stack_bytes(rays=10**9, **kw), rel=1e-3)
    wide = dict(kw, rays=10_000, size=2047)
    assert psf_stack_bytes(**{**wide, "depths": 200}) == pytest.approx(
        10 * psf_stack_bytes(**{**wide, "depths": 20}), rel=0.05)
    # Rays are drawn in float64 whatever the dtype: float32 saves only on the slices.
    assert psf_stack_bytes(rays=10**8, **kw, dtype=torch.float32) == psf_stack_bytes(rays=10**8, **kw)
    assert psf_stack_bytes(**wide, dtype=torch.float32) == pytest.approx(psf_stack_bytes(**wide) / 2, rel=0.05)
    # One depth: one slice per chunk, so grids and transforms grow as n^2 (more depths
    # share the chunk budget, which wave_psfs keeps fixed).
    wave = dict(method="wave", depths=1, wavelengths=1, channels=1, size=101, oversample=2)
    assert psf_stack_bytes(pupil_samples=2000, **wave) > 3 * psf_stack_bytes(pupil_samples=1000, **wave)
    with pytest.raises(ValueError, match="method"):
        psf_stack_bytes(method="magic", depths=1, wavelengths=1, channels=1, size=3)


@pytest.mark.parametrize("method,kwargs,match", [
    ("rays", dict(rays=10**9), r"rays: 1,000,000,000 requested; at most [\d,]+ fit"),
    ("rays", dict(proximities=[0.0] * 100_000, rays=1000), r"proximities: 100,000 depths .* at most [\d,]+ depths fit"),
    ("wave", dict(proximities=[0.0] * 100_000), r"100,000 depths"),
])
def test_psf_stack_refuses_over_the_limit_before_allocating(method, kwargs, match):
    # Coma: a pure-defocus eye needs no rays (its disk is exact, see test_disk.py).
    eye = Wavefront.from_zernike({(2, 0): 0.6, (3, 1): 0.1}, pupil_mm=4.0)
    args = dict(proximities=[0.0, 1.0], pixel_arcmin=1.0, method=method, memory_limit_bytes=1e9)
    args.update(kwargs)
    with pytest.raises(ArgumentError, match=r"expected to need [\d.]+ [GT]B of memory, more than the "
                                            r"limit of 1 GB \(memory_limit_bytes.*" + match):
        psf_stack(eye, **args)


def test_format_bytes():
    assert [format_bytes(n) for n in (512, 2e3, 3.456e6, 1.2e9, 5e12)] == [
        "512 B", "2 kB", "3.46 MB", "1.2 GB", "5 TB"]
    # Three figures that round up to the next unit are written in it.
    assert [format_bytes(n) for n in (999, 999_499, 999_500, 999_999, 999_999_999)] == [
        "999 B", "999 kB", "1 MB", "1 MB", "1 GB"]


# Each phase of the estimate in turn the largest, its bytes worked out by hand from the
# shapes (float64: 8 bytes; float32: 4; rays are drawn in float64 whatever the dtype).
# Rays: sampling 16 N + 80 n or 48 N; tracing 6 it N + (30 + 30 order) it min(N, 2^16);
# splatting ((4 + sc) it + 8) N + 4 S (size + 1)^2 it + 320 min(N D, 2^20); output
# 4 S (size + 1)^2 it + 3 S (size + 1)^2 it + 3 D C size^2 it (N = n L, S = D L).
@pytest.mark.parametrize("kw,bytes_", [
    (dict(depths=1, wavelengths=1, channels=1, size=3, rays=10**8), 96 * 10**8),  # drawing: 16 + 80 a ray
    (dict(depths=1, wavelengths=3, channels=1, size=3, rays=10**8, dtype=torch.float32),
     48 * 3 * 10**8),  # drawing: three copies of 16 bytes a sample
    (dict(depths=1, wavelengths=1, channels=1, size=3, rays=2 * 65536, max_order=6),
     48 * 2 * 65536 + (30 + 30 * 6) * 8 * 65536),  # tracing: one gradient chunk
    (dict(depths=512, wavelengths=1, channels=1, size=3, rays=4096, stiles_crawford=True),
     (5 * 8 + 8) * 4096 + 4 * 512 * 16 * 8 + 320 * 2**20),  # splatting: one scatter step
    (dict(depths=512, wavelengths=1, channels=1, size=3, rays=4096),
     (4 * 8 + 8) * 4096 + 4 * 512 * 16 * 8 + 320 * 2**20),
    (dict(depths=2, wavelengths=2, channels=3, size=101, rays=100),
     (4 + 3) * 4 * 102**2 * 8 + 3 * 2 * 3 * 101**2 * 8),  # output: histograms, sums, slices
], ids=["rays-drawing", "rays-drawing-float32", "rays-tracing", "rays-splatting-apodised",
        "rays-splatting", "rays-output"])
def test_ray_estimate_by_hand(kw, bytes_):
    assert psf_stack_bytes(method="rays", **kw) == bytes_


# Waves (n pupil samples, m = size x oversample, it = 8): grids 10 n^2 it; evaluating
# W adds (20 + 12 order) min(n^2, 2^16) it; the transform holds the grids, two m x n
# complex matrices (4 m n it), one chunk of slices (5 n^2 + 2 m n + 5 m^2) it each and
# every slice's pixels; the output every slice twice and three copies of the stack.
@pytest.mark.parametrize("kw,bytes_", [
    (dict(depths=1, wavelengths=1, size=3, pupil_samples=300),
     8 * (10 * 300**2 + (20 + 12 * 4) * 65536)),  # evaluating W
    (dict(depths=1, wavelengths=1, size=3, pupil_samples=256, max_order=6),
     8 * (10 * 256**2 + (20 + 12 * 6) * 256**2)),
    (dict(depths=4, wavelengths=1, size=101, pupil_samples=64, oversample=2),
     8 * (10 * 64**2 + 4 * 202 * 64 + 4 * (5 * 64**2 + 2 * 202 * 64 + 5 * 202**2) + 4 * 101**2)),
    # Own windows: a chunk holds the depths of one width (two), the slices their own pixels.
    (dict(depths=4, wavelengths=2, size=101, pupil_samples=64, oversample=2, windows=[101, 101, 51, 51]),
     8 * (10 * 64**2 + 4 * 202 * 64 + 2 * (5 * 64**2 + 2 * 202 * 64 + 5 * 202**2)
          + 2 * (2 * 101**2 + 2 * 51**2))),
    # 2^28 // (16 (2 n^2 + 2 m n + m^2)) = 3 slices a chunk, fewer than the 8 depths.
    (dict(depths=8, wavelengths=1, size=1023, pupil_samples=1024),
     8 * (10 * 1024**2 + 4 * 1023 * 1024 + 3 * (5 * 1024**2 + 2 * 1023 * 1024 + 5 * 1023**2)
          + 8 * 1023**2)),
    # 2^28 // (16 (2 n^2 + 2 m n + m^2)) = 3 (17 bytes a number would give 2).
    (dict(depths=8, wavelengths=1, size=1051, pupil_samples=1024),
     8 * (10 * 1024**2 + 4 * 1051 * 1024 + 3 * (5 * 1024**2 + 2 * 1051 * 1024 + 5 * 1051**2)
          + 8 * 1051**2)),
    # 2048 pupil cells: not even one slice fits the budget; a chunk is still one slice.
    (dict(depths=2, wavelengths=1, size=2047, pupil_samples=2048),
     8 * (10 * 2048**2 + 4 * 2047 * 2048 + (5 * 2048**2 + 2 * 2047 * 2048 + 5 * 2047**2) + 2 * 2047**2)),
    # 200 depths of widths 1, 3, ..., 399 (one a chunk): the output is the largest phase.
    (dict(depths=200, wavelengths=1, size=399, pupil_samples=64, windows=list(range(1, 400, 2))),
     8 * (200 * (4 * 200**2 - 1) // 3 + 200 * 399**2 + 3 * 200 * 399**2)),
], ids=["wave-evaluate", "wave-evaluate-order-6", "wave-transform", "wave-transform-own-windows",
        "wave-transform-chunk-budget", "wave-transform-chunk-budget-rounding", "wave-transform-one-slice",
        "wave-output"])
def test_wave_estimate_by_hand(kw, bytes_):
    assert psf_stack_bytes(method="wave", channels=1, **kw) == bytes_


def test_default_memory_limit_is_half_the_physical_memory():
    import os

    from vrtorch.psf.memory import default_memory_limit

    half = int(0.5 * os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    assert default_memory_limit() == default_memory_limit("cpu") == half
    assert default_memory_limit(torch.device("cpu")) == half


@pytest.mark.parametrize("page,pages,limit", [
    (4096, 1000, 2_048_000),  # any report is used: half of it
    (1, 1, 0),  # even a single byte (half of it rounds to 0)
    (4096, 0, 8 * 10**9),  # nothing reported: 8 GB
    (None, None, 8 * 10**9),  # not supported (ValueError): 8 GB
], ids=["reported", "one-byte", "zero", "unsupported"])
def test_default_memory_limit_on_what_the_platform_reports(monkeypatch, page, pages, limit):
    from vrtorch.psf import memory

    def sysconf(name):
        if page is None:
            raise ValueError(f"unrecognized configuration name {name!r}")
        return {"SC_PAGE_SIZE": page, "SC_PHYS_PAGES": pages}[name]

    monkeypatch.setattr(memory.os, "sysconf", sysconf)
    assert memory.default_memory_limit() == limit


def test_default_memory_limit_on_a_gpu_is_90_percent_of_its_memory(monkeypatch):
    """Faked device properties: the limit is 90% of the CUDA device's own memory."""
    from types import SimpleNamespace

    from vrtorch.psf import memory

    asked = []

    def properties(device):
        asked.append(device)
        return SimpleNamespace(total_memory=80 * 10**9)

    monkeypatch.setattr(memory.torch.cuda, "get_device_properties", properties)
    assert memory.default_memory_limit("cuda:1") == 72 * 10**9
    assert asked == [torch.device("cuda:1")]


def test_estimate_without_rays_or_a_pupil_grid():
    """A 1 px closed-form stack (no rays): histograms 4 x 2^2, sums 3 x 2^2, slices 3 x 1
    numbers; a wave estimate with no pupil grid given: a 1-sample field (5 numbers)
    and the slice."""
    assert psf_stack_bytes(method="rays", depths=1, wavelengths=1, channels=1, size=1) == 8 * (7 * 4 + 3)
    assert psf_stack_bytes(method="wave", depths=1, wavelengths=1, channels=1, size=1) == 8 * (5 + 1)


def test_format_bytes_switches_unit_at_each_power_of_1000():
    assert [format_bytes(n) for n in (999, 1e3, 1e6, 1e9, 1e12)] == ["999 B", "1 kB", "1 MB", "1 GB", "1 TB"]


def test_psf_stack_estimates_the_oversampling_it_is_asked_for():
    """A wave stack at 16 field samples per pixel needs twice the memory of its Nyquist
    default (4 here: 12.4 against 6.05 MB): psf_stack refuses it as psf_stacks does,
    with the same numbers."""
    from vrtorch.psf import psf_stacks

    eye = Wavefront.from_zernike({(3, 1): 0.05}, pupil_mm=3.0)

    def refusal(f, **kw):
        with pytest.raises(ArgumentError) as info:
            f(**kw)
        return str(info.value)

    kw = dict(method="wave", memory_limit_bytes=1000)
    alone = refusal(lambda **k: psf_stack(eye, [0.0, 1.0], 1.0, **k), oversample=16, **kw)
    assert alone == refusal(lambda **k: psf_stacks([eye], [0.0, 1.0], 1.0, **k)[0], oversample=16, **kw)
    assert alone != refusal(lambda **k: psf_stack(eye, [0.0, 1.0], 1.0, **k), **kw)
