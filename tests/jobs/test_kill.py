"""A job killed at random moments (SIGKILL) and rerun ends with every output valid and
no task recorded twice; SIGINT stops after the current task."""
import os
import signal
import subprocess
import sys
import time
from collections import Counter

import pytest
from kill_loop import kill_at_random_moments, manifest_lines

from vrtorch.cli import main
from vrtorch.jobs.manifest import completed, file_sha256


def _job(tiny_job):
    return tiny_job(pupils_mm=[3.0, 3.5, 4.0], output={"format": "png16"},
                    focus={"distances_m": ["inf", 1.0]}, render={"quality": "default"})  # 12 tasks


def _start(path, out, *extra):
    return subprocess.Popen([sys.executable, "-m", "vrtorch", "run", str(path), "-o", str(out), "--quiet", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"})


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sigkill_at_random_moments_then_rerun(write_job, tiny_job, tmp_path, records, seed):
    # 256 px tasks: at 64 px a quiet machine rendered all 12 before a second kill could land.
    path, sets = write_job(_job(tiny_job)), ["--set", "scenes.0.width=256"]
    assert main(["run", str(path), "-o", str(tmp_path / "ref"), "--quiet", *sets]) == 0
    want = {r["name"]: r["outputs"][0]["sha256"] for r in records(tmp_path / "ref")}
    assert len(want) == 12
    out = tmp_path / "out"
    kills = kill_at_random_moments(lambda: _start(path, out, *sets), lambda: manifest_lines(out),
                                   lambda: len(completed(out)) >= 12, seed)
    assert kills >= 2
    final = _start(path, out, *sets)
    _, err = final.communicate(timeout=300)
    assert final.returncode == 0, err
    done = records(out)
    assert Counter(r["key"] for r in done).most_common(1)[0][1] == 1  # no task recorded twice
    assert {r["name"]: r["outputs"][0]["sha256"] for r in done} == want  # all there, all valid
    for r in done:
        assert file_sha256(out / r["outputs"][0]["path"]) == r["outputs"][0]["sha256"]
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]  # no temporaries left


@pytest.mark.slow
@pytest.mark.parametrize("executor", ["local", "ray"])
def test_sigint_stops_after_the_current_task(write_job, tiny_job, tmp_path, records, executor):
    """SIGINT to the whole process group (a terminal's Ctrl-C reaches the Ray workers
    too): every process finishes its current task and stops; what is recorded is
    complete, and a rerun renders exactly the rest."""
    sets, ray = [], []
    if executor == "ray":
        pytest.importorskip("ray")
        # two Ray tasks of 6; 1024 px tasks (about 1 s on a quiet machine) outlast the stop
        # flag's round trip (at 256 and 512 px a quiet machine could finish every task first)
        sets, ray = ["--set", "scenes.0.width=1024"], ["--executor", "ray", "--workers", "2"]
    path, out = write_job(_job(tiny_job)), tmp_path / "out"
    proc = _start(path, out, *sets, *ray)
    while not records(out) and proc.poll() is None:
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "stopping after the current task" in stderr and "interrupted" in stdout
    assert "crashed" not in stdout  # no Ray task was killed by the signal
    done = records(out)
    assert 1 <= len(done) < 12
    assert all(file_sha256(out / r["outputs"][0]["path"]) == r["outputs"][0]["sha256"] for r in done)
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]  # no partial output
    assert main(["run", str(path), "-o", str(out), "--quiet", *sets]) == 0  # the rest, here
    after = records(out)
    assert len(after) == 12 and Counter(r["key"] for r in after).most_common(1)[0][1] == 1
