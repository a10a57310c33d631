"""Every example job of configs/jobs runs (at reduced size through --set), and
docs/jobs.md's schema section is generated from the models."""
import subprocess
import sys
from pathlib import Path

import pytest

from vrtorch.cli import main
from vrtorch.config.loading import builtin_names
from vrtorch.jobs import load_job
from vrtorch.jobs.manifest import completed

ROOT = Path(__file__).resolve().parents[2]

REDUCED = {  # job -> --set overrides that keep it small
    "seed-figures": ["scenes.0.width=64", "render.quality=draft"],
    "rack-focus": ["scenes.0.width=64", "scenes.0.height=64", "focus.sweep.frames=3", "render.quality=draft"],
    "dof-sweep": ["scenes.0.width=64", "cameras.0.f_number=[1.4, 16]"],
    "pupil-sweep": ["scenes.0.width=64", "pupils_mm.frames=3"],
    "photos-through-eyes": ["eyes=[{builtin: emmetrope}, {builtin: presbyope}]"],
}


DATASET_JOBS = {"training-pairs"}  # `vrtorch dataset` jobs: tests/data/test_dataset_job.py runs them


def test_every_example_is_listed():
    assert sorted(REDUCED) == sorted(set(builtin_names("jobs")) - DATASET_JOBS)


@pytest.mark.parametrize("name", sorted(REDUCED))
def test_example_job_runs(name, tmp_path):
    sets = [a for s in REDUCED[name] for a in ("--set", s)]
    out = tmp_path / name
    assert main(["run", f"builtin:{name}", "-o", str(out), "--quiet", *sets]) == 0
    job = load_job(f"builtin:{name}", REDUCED[name], out)
    proven = completed(out)
    assert {t.key for t in job.tasks} <= set(proven)
    for t in job.tasks:
        assert all((out / f).is_file() for f in t.outputs())
    if job.config.output.animate:
        assert list(out.rglob("*.gif")) and list(out.rglob("*_strip.png"))


def test_full_size_examples_validate(capsys):
    counts = {}
    for name in REDUCED:
        assert main(["validate", f"builtin:{name}", "--quiet"]) == 0
        counts[name] = int(capsys.readouterr().out.split("', ")[1].split()[0])
    assert counts == {"seed-figures": 4, "rack-focus": 48, "dof-sweep": 8, "pupil-sweep": 6,
                      "photos-through-eyes": 8}


def test_jobs_docs_schema_is_up_to_date():
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "gen_jobs_docs.py"), "--check"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


@pytest.mark.parametrize("doc", ["README.md", "docs/jobs.md"])
def test_job_files_shown_in_the_docs_follow_the_schema(doc):
    import re

    import yaml

    from vrtorch.jobs.schema import JobConfig

    shown = [b for b in re.findall(r"```yaml\n(.*?)```", (ROOT / doc).read_text(), re.S)
             if b.startswith("name:") and "\nscenes:" in b]
    assert shown
    for text in shown:
        JobConfig.model_validate(yaml.safe_load(text))  # files aside, every key and value is valid
