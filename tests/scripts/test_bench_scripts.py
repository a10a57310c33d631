"""Benchmark scripts run end to end in their quick mode (no timing assertions)."""
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def run_quick(script: str, out: Path, timeout: int) -> None:
    """Run ``scripts/SCRIPT --quick --out OUT`` (in OUT, Agg backend); it must succeed."""
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / script), "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=timeout, cwd=out,
                          env={**os.environ, "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]


def test_bench_psf_quick(tmp_path):
    run_quick("bench_psf.py", tmp_path, timeout=120)
    for name in ("bench_psf.md", "bench_psf.json", "ray_error.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert (tmp_path / "ray_error.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = (tmp_path / "bench_psf.md").read_text()
    for heading in ("## 1.", "## 2.", "## 3."):
        assert heading in table
    data = json.loads((tmp_path / "bench_psf.json").read_text())
    assert data["quick"] is True
    assert data["seed"]["size"] == 127
    assert set(data["ray_error"]["l1"]) == {"stratified", "random"}


def test_bench_occlusion_quick(tmp_path):
    run_quick("bench_occlusion.py", tmp_path, timeout=300)
    table = (tmp_path / "bench_occlusion.md").read_text()
    for scene in ("three-planes", "window", "white-over-black"):
        assert f"## {scene}" in table
    data = json.loads((tmp_path / "bench_occlusion.json").read_text())
    methods = data["cases"]["window"]["methods"]
    assert set(methods) == {"vrtorch draft", "vrtorch default", "vrtorch high", "hard layers",
                            "hard layers + fill"}
    assert set(methods["vrtorch default"]["score"]) == {"all", "edges", "away", "determined",
                                                        "determined edges"}


@pytest.mark.slow
def test_bench_jobs_quick(tmp_path):
    run_quick("bench_jobs.py", tmp_path, timeout=300)
    table = (tmp_path / "bench_jobs.md").read_text()
    for heading in ("## 1.", "## 2.", "## 3."):
        assert heading in table
    data = json.loads((tmp_path / "bench_jobs.json").read_text())
    rack = data["rack_focus"]
    assert rack["slices_built_by_frames"] == 0 and len(rack["per_frame_s"]) == rack["frames"] == 3
    assert data["overhead"]["tasks"] == 8


def test_bench_time_vs_error_quick(tmp_path):
    run_quick("bench_time_vs_error.py", tmp_path, timeout=300)
    table = (tmp_path / "bench_time_vs_error.md").read_text()
    for scene in ("three-planes", "window", "room"):  # the quick run's scenes
        assert f"## {scene}:" in table
    assert "### The presets against the measured front" in table
    assert (tmp_path / "time_vs_error.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with open(tmp_path / "time_vs_error.csv") as f:
        rows = list(csv.DictReader(f))
    methods = {r["method"] for r in rows if r["scene"] == "window"}
    assert {"draft", "default", "high", "seed exact", "kornia fft_conv", "FFT floor"} <= methods
    scored = [r for r in rows if r["kind"] != "floor"]
    assert all(float(r["time_built_s"]) > 0 and r["psnr_determined"] for r in scored)


def test_bench_scaling_quick(tmp_path):
    run_quick("bench_scaling.py", tmp_path, timeout=300)
    table = (tmp_path / "bench_scaling.md").read_text()
    for heading in ("## 1. Image size", "## 2. Batch size", "## 3. Number of used layers",
                    "## 4. PSF width and convolution path"):
        assert heading in table
    with open(tmp_path / "bench_scaling.csv") as f:
        parts = {r["part"] for r in csv.DictReader(f)}
    assert parts == {"size", "batch", "layers", "psf_width", "render_psf_width"}
    assert (tmp_path / "scaling.png").stat().st_size > 0


def test_bench_seed_table1_quick(tmp_path):
    run_quick("bench_seed_table1.py", tmp_path, timeout=300)
    with open(tmp_path / "bench_seed_table1.csv") as f:
        rows = [r["row"] for r in csv.DictReader(f)]
    assert rows == ["DPSFs", "figure 1", "figure 4", "figure 5a", "figure 5b", "rack 6a", "rack 6b", "rack 6c"]


def test_bench_fresh_eye_quick(tmp_path):
    run_quick("bench_fresh_eye.py", tmp_path, timeout=120)
    table = (tmp_path / "bench_fresh_eye.md").read_text()
    assert "| 0 |" in table and "median PSF share" in table


@pytest.mark.slow
def test_bench_dataset_quick(tmp_path):
    run_quick("bench_dataset.py", tmp_path, timeout=600)
    table = (tmp_path / "bench_dataset.md").read_text()
    for heading in ("## 1.", "## 2.", "## 3."):
        assert heading in table
    data = json.loads((tmp_path / "bench_dataset.json").read_text())
    assert set(data["workers"]) == {"0", "1", "2"}
    # 1 arcmin/px with glibc's defaults, then freed memory kept at 1 and 2 arcmin/px
    assert list(data["pairs"]) == ["1 arcmin/px, glibc malloc defaults", "1 arcmin/px, freed memory kept",
                                   "2 arcmin/px, freed memory kept"]
    assert all(min(run["layers"]) >= 4 for run in data["pairs"].values())
