"""scripts/mutation_summary.py: the counts docs/testing.md reports, from mutmut's
result lines, with equivalent mutants counted apart and stale entries flagged."""
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("mutation_summary", ROOT / "scripts" / "mutation_summary.py")
summary = importlib.util.module_from_spec(spec)
spec.loader.exec_module(summary)

LINES = """\
    vrtorch.optics.zernike.x_num_terms__mutmut_1: killed
    vrtorch.optics.zernike.x_num_terms__mutmut_2: survived
    vrtorch.optics.zernike.x_num_terms__mutmut_3: survived
    vrtorch.optics.zernike.x_num_terms__mutmut_4: timeout
    vrtorch.optics.camera.x_coc_mm__mutmut_1: no tests
    vrtorch.optics.camera.x_coc_mm__mutmut_2: not checked
    vrtorch.psf.rays.x_ray_psfs__mutmut_1: killed
    vrtorch.psf.rays.x_ray_psfs__mutmut_2: killed
""".splitlines()


def test_counts_per_package_with_equivalents_apart():
    results = summary.read_results(LINES)
    equivalent = {"vrtorch.optics.zernike.x_num_terms__mutmut_3": "same value",
                  "vrtorch.psf.rays.x_ray_psfs__mutmut_2": "listed, but killed"}
    text = summary.summarise(results, equivalent, [])
    rows = {line.split()[0]: line.split()[1:] for line in text.splitlines()[1:3]}
    # mutants killed survived equivalent unchecked score: the timeout counts as killed,
    # 'no tests' as a survivor, 'not checked' is left out of the score.
    assert rows["vrtorch.optics"] == ["6", "2", "2", "1", "1", "50.0%"]
    assert rows["vrtorch.psf"] == ["2", "2", "0", "0", "0", "100.0%"]
    assert "vrtorch.optics.zernike.x_num_terms__mutmut_2: survived" in text
    assert "vrtorch.optics.camera.x_coc_mm__mutmut_1: no tests" in text
    assert "vrtorch.optics.zernike.x_num_terms__mutmut_3" not in text.split("survivors")[1].split("stale")[0]
    assert "vrtorch.psf.rays.x_ray_psfs__mutmut_2: killed, but listed as equivalent" in text


def test_globs_select_the_packages_run():
    text = summary.summarise(summary.read_results(LINES), {}, ["vrtorch.psf.*"])
    assert "vrtorch.psf " in text and "vrtorch.optics" not in text


def test_equivalent_entry_needs_a_reason(tmp_path):
    f = tmp_path / "eq.txt"
    f.write_text("# comment\n\nvrtorch.a.b.x_f__mutmut_1  a * 1.0 is a\nvrtorch.a.b.x_f__mutmut_2\n")
    with pytest.raises(SystemExit, match=r"eq.txt:4: vrtorch.a.b.x_f__mutmut_2: expected the mutant's name"):
        summary.read_equivalent(f)
    f.write_text("vrtorch.a.b.x_f__mutmut_1  a * 1.0 is a\n")
    assert summary.read_equivalent(f) == {"vrtorch.a.b.x_f__mutmut_1": "a * 1.0 is a"}


def test_the_shipped_equivalent_list_reads():
    for name, reason in summary.read_equivalent().items():
        assert name.startswith("vrtorch.") and "__mutmut_" in name and reason


def test_pending_lists_the_unjudged_mutants_of_the_globs():
    results = summary.read_results(LINES)
    assert summary.pending(results, ["vrtorch.optics.*"]) == ["vrtorch.optics.camera.x_coc_mm__mutmut_2"]
    assert summary.pending(results, ["vrtorch.psf.*"]) == []


def test_survivors_lists_what_to_retest():
    results = summary.read_results(LINES)
    assert summary.pending(results, ["vrtorch.optics.*"], survivors=True) == [
        "vrtorch.optics.camera.x_coc_mm__mutmut_1", "vrtorch.optics.zernike.x_num_terms__mutmut_2",
        "vrtorch.optics.zernike.x_num_terms__mutmut_3"]


def test_survivors_to_retest_leave_out_the_recorded_equivalents():
    results = summary.read_results(LINES)
    equivalent = {"vrtorch.optics.zernike.x_num_terms__mutmut_2": "(n + 1)(n + 2) / 2 for // 2"}
    assert summary.pending(results, ["vrtorch.optics.*"], survivors=True, equivalent=equivalent) == [
        "vrtorch.optics.camera.x_coc_mm__mutmut_1", "vrtorch.optics.zernike.x_num_terms__mutmut_3"]
