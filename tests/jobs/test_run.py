"""Running jobs: outputs and manifest, resume, failures, shards, shared PSF stacks, workers."""
import json
import math
import os

import OpenImageIO as oiio
import pytest
import torch

from vrtorch import ThinLens, load_scene, render
from vrtorch.cli import main
from vrtorch.errors import ImageIOError
from vrtorch.io.images import read_image
from vrtorch.jobs.manifest import Manifest, completed, file_sha256, read_records
from vrtorch.jobs.tasks import shard_tasks


def _hashes(folder, records):
    return {r["name"]: r["outputs"][0]["sha256"] for r in records(folder)}


def test_run_writes_outputs_and_a_manifest_that_proves_them(write_job, tiny_job, tmp_path, records, capsys):
    out = tmp_path / "out"
    assert main(["run", str(write_job(tiny_job(output={"extras": ["psf_sheet", "depth"]}))),
                 "-o", str(out), "--quiet"]) == 0
    done = records(out)
    assert sorted(r["index"] for r in done) == [0, 1, 2, 3]
    r = done[0]
    assert {"key", "inputs", "optics", "pupil_mm", "focus_d", "seed", "versions", "timings", "psf"} <= set(r)
    assert r["optics"]["coefficients_um"] and r["versions"]["torch"] == torch.__version__
    for rec in done:
        assert [o["path"] for o in rec["outputs"]] == [rec["name"] + s for s in (".png", "_psf.png", "_depth.exr")]
        for o in rec["outputs"]:
            assert file_sha256(out / o["path"]) == o["sha256"]
    assert read_image(out / done[0]["outputs"][0]["path"]).pixels.shape == (3, 64, 64)
    assert "rendered" in capsys.readouterr().out  # the summary table, even with --quiet


def test_rerun_skips_every_task_the_manifest_proves(write_job, tiny_job, tmp_path, records, capsys):
    path, out = write_job(tiny_job()), tmp_path / "out"
    assert main(["run", str(path), "-o", str(out), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["run", str(path), "-o", str(out)]) == 0
    assert "4 of 4 tasks already done" in capsys.readouterr().out
    assert len(records(out)) == 4


def test_rerun_redoes_exactly_the_tasks_not_proven(write_job, tiny_job, tmp_path, records):
    path, out = write_job(tiny_job()), tmp_path / "out"
    assert main(["run", str(path), "-o", str(out), "--quiet"]) == 0
    first = _hashes(out, records)
    by_index = {r["index"]: r for r in records(out)}
    (out / by_index[1]["outputs"][0]["path"]).unlink()  # lost
    with open(out / by_index[2]["outputs"][0]["path"], "ab") as f:  # damaged
        f.write(b"\0")
    manifest = out / "manifest.jsonl"
    text = manifest.read_text()
    last = text.rstrip("\n").rsplit("\n", 1)[1]
    manifest.write_text(text[: len(text) - len(last) // 2 - 1])  # killed while appending task 3's record
    assert json.loads(last)["index"] == 3
    assert main(["run", str(path), "-o", str(out), "--quiet"]) == 0
    redone = [r["index"] for r in records(out)][3:]
    assert sorted(redone) == [1, 2, 3]
    assert _hashes(out, records) == first  # deterministic: the same bytes again
    assert len(completed(out)) == 4


def test_appending_after_a_partial_line_keeps_the_new_record(tmp_path):
    m = Manifest(tmp_path / "manifest.jsonl")
    m.append({"kind": "task", "n": 1})
    with open(m.path, "a") as f:
        f.write('{"kind": "task", "n": 2')  # a writer killed mid-line
    m.append({"kind": "task", "n": 3})
    assert [r["n"] for r in read_records(tmp_path)] == [1, 3]
    from vrtorch.errors import ArgumentError
    from vrtorch.io.atomic import append_line

    with pytest.raises(ArgumentError, match="expected one line"):
        append_line(m.path, "two\nlines")
    (tmp_path / "ro").mkdir()
    (tmp_path / "ro").chmod(0o500)
    try:
        if not os.access(tmp_path / "ro", os.W_OK):  # root writes anyway
            with pytest.raises(ImageIOError, match="cannot append"):
                append_line(tmp_path / "ro" / "m.jsonl", "x")
    finally:
        (tmp_path / "ro").chmod(0o700)


def test_failing_task_is_recorded_and_the_job_goes_on(write_job, tiny_job, tmp_path, records, capsys):
    from vrtorch.io.images import write_image

    write_image(tmp_path / "img.png", torch.rand(3, 64, 64))
    write_image(tmp_path / "depth.exr", torch.ones(1, 32, 32), bits=32)  # wrong size: fails at load
    job = tiny_job(scenes=[{"builtin": "room", "width": 64},
                           {"image": "img.png", "depth": "depth.exr", "fov_deg": 40}])
    out = tmp_path / "out"
    assert main(["run", str(write_job(job)), "-o", str(out), "--quiet"]) == 1
    text = capsys.readouterr().out
    failed = records(out, status="failed")
    assert len(failed) == 4 and len(records(out)) == 4
    assert all("expected a depth map of (64, 64) pixels" in r["error"] for r in failed)
    assert "0       4" in text and "failed: task" in text


def test_shards_union_equals_the_unsharded_run(write_job, tiny_job, tmp_path, records):
    path = write_job(tiny_job(pupils_mm=[3.0, 4.0], focus={"distances_m": ["inf"]}))
    assert main(["run", str(path), "-o", str(tmp_path / "all"), "--quiet"]) == 0
    for i in range(3):
        assert main(["run", str(path), "-o", str(tmp_path / "sharded"), "--shard", f"{i}/3", "--quiet"]) == 0
    assert sorted((tmp_path / "sharded").glob("manifest*.jsonl")) == \
        [tmp_path / "sharded" / f"manifest.shard-{i}-of-3.jsonl" for i in range(3)]
    assert _hashes(tmp_path / "sharded", records) == _hashes(tmp_path / "all", records)
    assert len(records(tmp_path / "sharded")) == 4  # each task rendered once


@pytest.mark.parametrize("total", [0, 1, 5, 17])
@pytest.mark.parametrize("n", [1, 2, 3, 7])
def test_shards_partition_the_canonical_order(total, n):
    tasks = list(range(total))
    parts = [shard_tasks(tasks, (i, n)) for i in range(n)]
    assert sum(parts, []) == tasks
    assert max(map(len, parts)) - min(map(len, parts)) <= 1


def test_focus_sweep_frames_share_one_psf_stack(tmp_path, records):
    out = tmp_path / "out"
    assert main(["run", "builtin:rack-focus", "-o", str(out), "--quiet", "--set", "focus.sweep.frames=5",
                 "--set", "scenes.0.width=64", "--set", "scenes.0.height=64", "--no-cache"]) == 0
    frames = records(out)
    assert len(frames) == 5
    stack = records(out, kind="psf_stack", status=None)
    assert len(stack) == 1 and stack[0]["slices_built"] == stack[0]["slices"] > 0
    assert sorted(stack[0]["tasks"]) == sorted(r["key"] for r in frames)
    assert all(r["psf"]["slices_built"] == 0 and r["psf"]["slices_cached"] == r["psf"]["slices"]
               for r in frames)
    assert len({r["psf"]["request_key"] for r in frames}) > 1  # each frame needs other slices
    gif = out / "dof_lens-100mm-f2.8" / "frame-sweep.gif"
    inp = oiio.ImageInput.open(str(gif))
    n = 0
    while inp.seek_subimage(n, 0):
        n += 1
    inp.close()
    assert n == 5
    strip = read_image(out / "dof_lens-100mm-f2.8" / "frame-sweep_strip.png").pixels
    assert strip.shape == (3, 64, 5 * 64 + 4 * 2)
    previews = records(out, kind="preview")
    assert len(previews) == 1
    assert main(["run", "builtin:rack-focus", "-o", str(out), "--quiet", "--set", "focus.sweep.frames=5",
                 "--set", "scenes.0.width=64", "--set", "scenes.0.height=64"]) == 0
    assert len(records(out, kind="preview")) == 1  # proven current: not written again


def test_camera_focus_renders_as_the_camera_focused_there(write_job, tmp_path, records):
    """A camera task renders the lens focused at infinity with the focus as
    accommodation; that is the lens focused at the distance (same blur disk)."""
    job = {"name": "cam", "scenes": [{"builtin": "dof", "width": 64}],
           "cameras": [{"focal_mm": 50, "f_number": 2.0}], "focus": {"distances_m": [1.5]},
           "render": {"quality": "draft", "channels": "mono"}, "output": {"format": "exr"}}
    out = tmp_path / "out"
    assert main(["run", str(write_job(job)), "-o", str(out), "--quiet"]) == 0
    got = read_image(out / records(out)[0]["outputs"][0]["path"]).pixels
    scene = load_scene("builtin:dof", width=64)
    want = render(scene.image, scene.depth_m, ThinLens(50, 2.0, 1.5), fov_deg=scene.fov_deg,
                  quality="draft", channels="mono").image[0]  # seed 0: render()'s default sampling
    assert torch.allclose(got, want, atol=1e-5)
    # and not the unfocused image: the check can fail
    far = render(scene.image, scene.depth_m, ThinLens(50, 2.0, math.inf), fov_deg=scene.fov_deg,
                 quality="draft", channels="mono").image[0]
    assert (got - far).abs().max() > 0.05


def test_eye_focus_accommodates_as_the_render_command_does(write_job, tiny_job, tmp_path, records):
    from vrtorch import load_patient

    job = tiny_job(eyes=[{"builtin": "presbyope"}], focus={"distances_m": [2.0, 0.25]})
    out = tmp_path / "out"
    assert main(["run", str(write_job(job)), "-o", str(out), "--quiet"]) == 0
    eye = load_patient("builtin:presbyope")
    by_focus = {r["focus_d"]: r for r in records(out)}
    for focus_m in (2.0, 0.25):
        acc, note = eye.wavefront.accommodation_for(focus_m, eye.accommodation_max_d, channels="rgb")
        assert by_focus[1 / focus_m]["accommodation_d"] == pytest.approx(acc)
        assert by_focus[1 / focus_m]["note"] == note
    assert by_focus[4.0]["note"].startswith("cannot focus 0.25 m")  # 0.5 D of amplitude


def test_two_workers_write_what_one_process_writes(write_job, tiny_job, tmp_path, records):
    torch.set_num_threads(1)  # as each of two workers on two cores
    path = write_job(tiny_job(pupils_mm=[3.0, 4.0]))
    assert main(["run", str(path), "-o", str(tmp_path / "one"), "--quiet"]) == 0
    assert main(["run", str(path), "-o", str(tmp_path / "two"), "--quiet", "--workers", "2"]) == 0
    assert sorted(p.name for p in (tmp_path / "two").glob("manifest*.jsonl")) == \
        ["manifest.w0.jsonl", "manifest.w1.jsonl"]
    assert _hashes(tmp_path / "two", records) == _hashes(tmp_path / "one", records)
    # whole batches (same optics and pupil) stay on one worker
    for w in ("w0", "w1"):
        lines = [json.loads(line) for line in (tmp_path / "two" / f"manifest.{w}.jsonl").read_text().splitlines()]
        batches = {(r["optics"]["name"], r["pupil_mm"]) for r in lines if r["kind"] == "task"}
        assert len(lines) > 0 and len(batches) == 2


def test_a_crashed_worker_fails_the_run_and_leaves_its_tasks():
    from vrtorch.jobs.run import RunSummary

    summary = RunSummary(done=[0], crashed=["worker 1 (exit status -9)"])
    assert summary.exit_code == 1
    assert "crashed: worker 1 (exit status -9); its tasks left render on the next run" in summary.table(3)


def test_workers_beyond_the_cores_are_refused(write_job, tiny_job, tmp_path, capsys):
    assert main(["run", str(write_job(tiny_job())), "-o", str(tmp_path / "o"), "--workers", "999"]) == 2
    assert "--workers: expected 1.." in capsys.readouterr().err


def test_scene_files_and_image_scenes_render_and_hash_their_inputs(write_job, tiny_job, tmp_path, records):
    from vrtorch.io.depth import write_depth
    from vrtorch.io.images import write_image

    scene = load_scene("builtin:dof", width=64)
    write_image(tmp_path / "pic.exr", scene.image[0], bits=32)
    write_depth(tmp_path / "pic_depth.exr", scene.depth_m[0])
    (tmp_path / "scene.yaml").write_text("name: pic-scene\nimage: pic.exr\ndepth: {path: pic_depth.exr}\n"
                                         "fov_deg: 30\n")
    job = tiny_job(scenes=[{"file": "scene.yaml"},
                           {"image": "pic.exr", "depth": "pic_depth.exr", "fov_deg": 30, "name": "pic"}],
                   eyes=[{"builtin": "myope-3d"}], focus=None, output={"format": "exr"})
    out = tmp_path / "out"
    assert main(["run", str(write_job(job)), "-o", str(out), "--quiet"]) == 0
    done = {r["scene"]["name"]: r for r in records(out)}
    assert sorted(done) == ["pic", "pic-scene"]
    assert len(done["pic-scene"]["inputs"]) == 3 and len(done["pic"]["inputs"]) == 2
    a, b = (read_image(out / done[n]["outputs"][0]["path"]).pixels for n in ("pic", "pic-scene"))
    assert torch.equal(a, b)  # the same picture, by either route
    assert not torch.allclose(a, scene.image[0], atol=1e-3)  # and blurred


def test_comparison_sheets_show_every_optics_once_all_are_done(write_job, tiny_job, tmp_path, records):
    out = tmp_path / "out"
    job = tiny_job(output={"extras": ["comparison"]})
    assert main(["run", str(write_job(job)), "-o", str(out), "--quiet", "--shard", "0/2"]) == 0
    assert not list(out.glob("*comparison*"))  # the other shard's optics are missing
    assert main(["run", str(write_job(job)), "-o", str(out), "--quiet", "--shard", "1/2"]) == 0
    sheets = sorted(p.name for p in out.glob("*comparison*"))
    assert sheets == ["room_comparison_native_0.5m.png", "room_comparison_native_inf.png"]
    made = records(out, kind="preview")
    assert len(made) == 2 and all(len(r["frames"]) == 2 for r in made)  # two eyes each
    assert read_image(out / sheets[0]).pixels.shape[-1] > 200


def test_a_job_runs_in_a_thread_too(write_job, tiny_job, tmp_path):
    """Signal handlers can only be set in the main thread; a run elsewhere goes on without."""
    import threading

    from vrtorch.jobs import load_job, run_job

    job = load_job(write_job(tiny_job()), out=tmp_path / "out")
    result = {}
    thread = threading.Thread(target=lambda: result.update(s=run_job(job, quiet=True)))
    thread.start()
    thread.join()
    assert result["s"].exit_code == 0 and len(result["s"].done) == 4


@pytest.mark.slow
def test_ray_executor_writes_what_the_local_one_writes(write_job, tiny_job, tmp_path, records):
    pytest.importorskip("ray")
    torch.set_num_threads(1)  # as each of two Ray tasks on two cores
    path = write_job(tiny_job(pupils_mm=[3.0, 4.0]))
    assert main(["run", str(path), "-o", str(tmp_path / "local"), "--quiet"]) == 0
    assert main(["run", str(path), "-o", str(tmp_path / "ray"), "--quiet", "--executor", "ray",
                 "--workers", "2"]) == 0
    assert sorted(p.name for p in (tmp_path / "ray").glob("manifest*.jsonl")) == \
        ["manifest.r0.jsonl", "manifest.r1.jsonl"]
    assert _hashes(tmp_path / "ray", records) == _hashes(tmp_path / "local", records)  # byte for byte
    assert len(records(tmp_path / "ray")) == 8


def test_a_rerun_takes_its_psfs_from_the_persistent_cache(write_job, tiny_job, tmp_path, records):
    path, cache = write_job(tiny_job()), tmp_path / "psf-cache"
    assert main(["run", str(path), "-o", str(tmp_path / "a"), "--quiet", "--cache-dir", str(cache)]) == 0
    first = records(tmp_path / "a", kind="psf_stack", status=None)
    assert first and all(r["slices_built"] > 0 for r in first) and list(cache.glob("*/*.npz"))
    assert main(["run", str(path), "-o", str(tmp_path / "b"), "--quiet", "--cache-dir", str(cache)]) == 0
    assert all(r["slices_built"] == 0 for r in records(tmp_path / "b", kind="psf_stack", status=None))
    assert _hashes(tmp_path / "b", records) == _hashes(tmp_path / "a", records)
