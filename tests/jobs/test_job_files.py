"""Job files: expansion into tasks, overrides, and bad files refused with one located line."""

import pytest
import yaml

from vrtorch.cli import main
from vrtorch.errors import ArgumentError, ConfigError
from vrtorch.jobs import load_job
from vrtorch.jobs.tasks import apply_override, parse_shard


def test_product_of_axes_sorted_so_tasks_sharing_psfs_are_adjacent(write_job, tiny_job):
    job = load_job(write_job(tiny_job(pupils_mm=[3.0, 4.0])), out="unused")
    assert len(job.tasks) == 2 * 2 * 2  # eyes x pupils x focus
    assert [t.index for t in job.tasks] == list(range(8))
    # same optics and pupil (one batch) together, focus innermost
    assert [(t.optics_name, t.pupil_mm, t.focus_d) for t in job.tasks[:2]] == \
        [("myope-3d", 3.0, 0.0), ("myope-3d", 3.0, 2.0)]
    assert [t.batch for t in job.tasks] == [0, 0, 1, 1, 2, 2, 3, 3]
    assert len({t.key for t in job.tasks}) == 8 and len({t.name for t in job.tasks}) == 8
    assert job.tasks[0].name == "room_myope-3d_3mm_inf"
    assert job.tasks[1].name == "room_myope-3d_3mm_0.5m"


def test_keys_are_stable_and_change_with_anything_that_changes_the_output(write_job, tiny_job):
    a = load_job(write_job(tiny_job()), out="x")
    b = load_job(write_job(tiny_job()), out="elsewhere")
    assert [t.key for t in a.tasks] == [t.key for t in b.tasks]  # the folder is not part of it
    c = load_job(write_job(tiny_job(render={"quality": "draft", "seed": 1})), out="x")
    assert not {t.key for t in a.tasks} & {t.key for t in c.tasks}


def test_input_files_are_hashed_into_the_key(write_job, tiny_job, tmp_path):
    patient = tmp_path / "eye.yaml"
    patient.write_text("name: e\nsource: test\npupil_mm: 5\nrefraction: {sphere: -1}\n")
    job = tiny_job(eyes=[{"patient": "eye.yaml"}])
    first = load_job(write_job(job), out="x").tasks[0]
    assert str(patient) in first.inputs
    patient.write_text("name: e\nsource: test, edited\npupil_mm: 5\nrefraction: {sphere: -1}\n")
    assert load_job(write_job(job), out="x").tasks[0].key != first.key


def test_focus_forms(write_job, tiny_job):
    sweep = load_job(write_job(tiny_job(focus={"sweep": {"from_m": "inf", "to_m": 0.5, "frames": 5}})), out="x")
    assert [t.focus_d for t in sweep.tasks[:5]] == pytest.approx([0, 0.5, 1, 1.5, 2])
    metres = load_job(write_job(tiny_job(focus={"sweep": {"from_m": 1, "to_m": 3, "frames": 3,
                                                          "linear_in": "metres"}})), out="x")
    assert [t.focus_d for t in metres.tasks[:3]] == pytest.approx([1, 0.5, 1 / 3])
    rng = load_job(write_job(tiny_job(focus={"diopters": {"start": 0, "stop": 1, "step": 0.5}})), out="x")
    assert [t.focus_d for t in rng.tasks[:3]] == pytest.approx([0, 0.5, 1])


def test_f_number_list_gives_one_camera_each_and_cameras_take_no_pupil(write_job, tiny_job):
    job = load_job(write_job(tiny_job(eyes=[], cameras=[{"focal_mm": 50, "f_number": [2, 8]}],
                                      pupils_mm=[3.0])), out="x")
    assert [t.optics_name for t in job.tasks] == ["camera-50mm-f2"] * 2 + ["camera-50mm-f8"] * 2
    assert all(t.pupil_mm is None for t in job.tasks)


def test_glob_scenes_pair_each_image_with_its_depth():
    job = load_job("builtin:photos-through-eyes", out="x")
    assert sorted({t.scene_name for t in job.tasks}) == ["dof", "room"]
    t = job.tasks[0]
    assert t.scene["depth"].endswith(f"photos/depth/{t.scene_name}.png") and len(t.inputs) == 2


def test_glob_without_matches_is_refused(write_job, tiny_job):
    with pytest.raises(ConfigError, match=r"job.yaml:\d+: scenes.0.glob: expected files matching 'none/\*.png'"):
        load_job(write_job(tiny_job(scenes=[{"glob": "none/*.png", "depth": "{stem}.exr", "fov_deg": 40}])))


def test_explicit_tasks_pick_from_the_axes(write_job, tiny_job):
    job = load_job(write_job(tiny_job(focus=None, tasks=[
        {"scene": "room", "eye": "ideal", "pupil_mm": 3.0, "focus_m": 2.0},
        {"scene": "room", "eye": "myope-3d"}])), out="x")
    assert [(t.optics_name, t.pupil_mm, t.focus_d) for t in job.tasks] == \
        [("myope-3d", None, None), ("ideal", 3.0, 0.5)]


def test_set_overrides_nested_fields_and_list_items():
    data = {"render": {"quality": "high"}, "scenes": [{"builtin": "room"}]}
    data = apply_override(data, "render.quality=draft")
    data = apply_override(data, "scenes.0.width=64")
    data = apply_override(data, "focus.distances_m=[inf, 2]")
    assert data == {"render": {"quality": "draft"}, "scenes": [{"builtin": "room", "width": 64}],
                    "focus": {"distances_m": ["inf", 2]}}  # the schema reads the word
    with pytest.raises(ArgumentError, match=r"scenes is a list of 1 items; expected an index 0..0, got '3'"):
        apply_override(data, "scenes.3.width=64")
    with pytest.raises(ArgumentError, match="expected KEY.PATH=VALUE"):
        apply_override(data, "render.quality")


def test_shard_argument():
    assert parse_shard("2/4") == (2, 4)
    for bad in ("4/4", "-1/2", "1", "a/b", "0/0"):
        with pytest.raises(ArgumentError, match=r"--shard: expected I/N with 0 <= I < N"):
            parse_shard(bad)


def test_validate_prints_the_task_count_and_table(write_job, tiny_job, tmp_path, capsys):
    path = write_job(tiny_job())
    assert main(["validate", str(path), "-o", str(tmp_path / "out"), "--set", "scenes.0.width=80"]) == 0
    out = capsys.readouterr().out
    assert "valid; job 'tiny', 4 tasks" in out and "room_ideal_native_0.5m.png" in out
    assert not (tmp_path / "out").exists()


def test_dry_run_prints_estimates_and_writes_nothing(write_job, tiny_job, tmp_path, capsys):
    path = write_job(tiny_job())
    assert main(["run", str(path), "-o", str(tmp_path / "out"), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "est. s" in out and "estimate: " in out and "4 tasks (0 done, 4 to render)" in out
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------- bad job files

BAD = [
    # (job text, --set, expected message: file:line: key path: what was expected)
    ("name: j\nscenes:\n  - builtin: room\neyes:\n  - builtin: emmetrope\nrender:\n  qualty: draft\n", [],
     r"job.yaml:7: render.qualty: unknown key; expected one of: quality, method, channels"),
    ("name: j\nscenes:\n  - builtin: room\neyes:\n  - builtin: emmetrope\n", ["render.quality=best"],
     r"job.yaml: render.quality: expected 'draft', 'default', 'high' or 'reference', got 'best'"),
    ("name: j\nscenes:\n  - builtin: room\neyes:\n  - builtin: emmetrope\n  - builtin: nobody\n", [],
     r"job.yaml:6: eyes.1.builtin: builtin:nobody: unknown built-in patient 'nobody'; expected one of: astigmat"),
    ("name: j\nscenes:\n  - image: missing.png\n    depth: d.exr\n    fov_deg: 40\neyes:\n  - builtin: emmetrope\n",
     [], r"job.yaml:3: scenes.0.image: expected an existing file, got '.*missing.png'"),
    ("name: j\nscenes:\n  - builtin: room\neyes:\n  - builtin: keratoconus\npupils_mm: [4, 6]\n", [],
     r"job.yaml:6: pupils_mm: expected pupils <= 5 mm \(the pupil keratoconus's coefficients were "
     r"measured over\), got 6 mm"),
    ("name: j\nscenes:\n  - builtin: room\neyes:\n  - builtin: emmetrope\noutput:\n  name: '{scene}_{eye}'\n",
     [], r"job.yaml:7: output.name: expected placeholders from \{job, scene, optics, pupil, focus, frame, "
         r"index\}, got \{eye\}"),
    ("name: j\nscenes:\n  - builtin: room\neyes:\n  - builtin: emmetrope\nfocus:\n  distances_m: [1, 2]\n"
     "output:\n  name: '{scene}'\n", [],
     r"job.yaml:9: output.name: expected a template giving every task its own file, got '\{scene\}', "
     r"which names tasks 0 and 1 both 'room'"),
    ("name: j\nscenes:\n  - file: s.yaml\n    fov_deg: 30\neyes:\n  - builtin: emmetrope\n", [],
     r"job.yaml:3: scenes.0: expected `fov_deg` only with `builtin` or `image` or `glob`, got it with `file`"),
    ("name: j\nscenes:\n  - builtin: room\n    fov_deg: 180\neyes:\n  - builtin: emmetrope\n", [],
     r"job.yaml:4: scenes.0.fov_deg: expected a value in \[0.1, 179\] degrees, got 180"),
    ("name: j\nscenes:\n  - builtin: room\ncameras:\n  - {focal_mm: 100, f_number: 2}\nfocus:\n"
     "  distances_m: [0.05]\n", [],
     r"job.yaml:6: focus: expected focus distances beyond camera-100mm-f2's focal length \(0.1 m\), got 0.05 m"),
    ("name: j\nscenes:\n  - builtin: room\ncameras:\n  - {focal_mm: 20, f_number: 2}\nfocus:\n"
     "  distances_m: [0.03]\n", [],
     r"job.yaml:6: focus: expected camera focus distances >= 0.03333 m, got 0.03 m"),
    ("name: j\nscenes:\n  - builtin: room\neyes:\n  - builtin: emmetrope\nfocus:\n  distances_m: [-1]\n", [],
     r"job.yaml:7: focus.distances_m.0: expected a distance in \[0.01, 1e6\] m or inf, got -1"),
    ("name: j\nscenes:\n  - builtin: room\neyes:\n  - builtin: emmetrope\ntasks:\n  - {scene: hall, eye: emmetrope}\n",
     [], r"job.yaml:7: tasks.0.scene: expected one of the scenes' names \(room\), got 'hall'"),
    ("name: j\nscenes: []\neyes: []\ncameras: 3\n", [],
     r"job.yaml:2: scenes: List should have at least 1 item after validation, not 0, got a list "
     r"\(and 1 more problem\)"),
    ("name: j\nscenes:\n  - builtin: room\n  eyes: oops\n", [], r"job.yaml:4:3: malformed YAML"),
]


@pytest.mark.parametrize("text,sets,message", BAD, ids=[m[:40] for _, _, m in BAD])
def test_bad_job_exits_2_with_one_located_line_and_writes_nothing(tmp_path, capsys, text, sets, message):
    path = tmp_path / "job.yaml"
    path.write_text(text)
    out = tmp_path / "out"
    argv = ["run", str(path), "-o", str(out)] + [a for s in sets for a in ("--set", s)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert err.startswith("vrtorch: error: ")
    import re
    assert re.search(message, err), err
    assert not out.exists()


def test_an_overridden_value_is_not_blamed_on_the_file_line(write_job, tiny_job):
    path = write_job(tiny_job())
    text = path.read_text().splitlines()
    block, value = text.index("render:") + 1, text.index("  quality: draft") + 1
    # the enclosing block's line, not the line of the value --set replaced
    with pytest.raises(ConfigError, match=rf"job.yaml:{block}: render.quality: expected 'draft', "
                                          "'default', 'high' or 'reference', got 'best'"):
        load_job(path, ["render.quality=best"])
    with pytest.raises(ConfigError, match=rf"job.yaml:{value}: render.quality: expected 'draft'"):
        load_job(write_job(tiny_job(render={"quality": "best"})))


def test_load_job_raises_config_error(write_job):
    with pytest.raises(ConfigError, match="expected at least one entry in `eyes` or `cameras`"):
        load_job(write_job(yaml.safe_dump({"name": "j", "scenes": [{"builtin": "room"}]})))
