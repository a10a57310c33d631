"""`vrtorch dataset JOB.yaml`: pairs on disk that load with `datasets` and
`webdataset`, the same bytes alone, sharded, in workers and after kills."""
import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from kill_loop import kill_at_random_moments, manifest_lines
import torch
import yaml

from vrtorch.cli import main
from vrtorch.config.loading import builtin_names
from vrtorch.data import AberrationDataset, EyeSampler
from vrtorch.data.cameras import CameraSampler
from vrtorch.data.dataset_job import load_dataset_job
from vrtorch.data.planes import tilted_plane_depth
from vrtorch.errors import ArgumentError, ConfigError, ShapeError
from vrtorch.io.depth import write_depth
from vrtorch.io.images import read_image, write_image
from vrtorch.jobs.manifest import completed
from vrtorch.jobs.run import cpu_cores
from vrtorch.scenes import get_scene

EXAMPLES = {"training-pairs": ["count=3", "crop=24", "render.channels=mono", "render.method=wave"]}


@pytest.fixture(scope="module")
def photos(tmp_path_factory):
    """Two small photographs with depth maps (EXR metres) and one without."""
    root = tmp_path_factory.mktemp("photos")
    for name in ("room", "dof"):
        scene = get_scene(name, width=64, height=64)
        write_image(root / "maps" / f"{name}.png", scene.image[0], bits=16)
        write_depth(root / "maps" / "depth" / f"{name}.exr", scene.depth_m[0, 0])
    write_image(root / "flat" / "chart.png", get_scene("tumbling-e", width=64).image[0], bits=8)
    return root


def job_file(photos, name="job.yaml", **changes):
    job = {"name": "pairs", "images": {"glob": "maps/*.png", "depth": "maps/depth/{stem}.exr",
                                       "pixel_arcmin": 2.0},
           "eyes": {"pupil_mm": [3.0, 5.0], "sphere": [-1.5, 0.0], "pool": 2},
           "count": 4, "seed": 3, "crop": 16,
           "render": {"quality": "draft", "channels": "mono", "method": "wave"},
           "output": {"extras": ["depth", "psf", "coefficients"], "webdataset": {"samples_per_shard": 3}}}
    job.update(changes)
    path = photos / name
    path.write_text(yaml.safe_dump(job, sort_keys=False))
    return path


def run(*args):
    return main(["dataset", *map(str, args), "--quiet"])


def contents(folder):
    """Every file but the manifests: relative path -> bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(Path(folder).rglob("*"))
            if p.is_file() and not p.name.startswith("manifest")}


def done_records(folder):
    out = []
    for path in sorted(Path(folder).glob("manifest*.jsonl")):
        for line in path.read_text().splitlines():
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                continue
            if r.get("kind") == "task" and r.get("status") == "done":
                out.append(r)
    return out


@pytest.fixture(scope="module")
def full(photos, tmp_path_factory):
    """The unsharded run of the 4-sample job (two shards of three and one)."""
    out = tmp_path_factory.mktemp("full") / "out"
    assert run(job_file(photos), "-o", out) == 0
    return out


def test_writes_pairs_depth_psf_and_metadata(full, photos, tmp_path):
    files = contents(full)
    for k in range(4):
        for rel in (f"aberrated/{k:06d}.png", f"sharp/{k:06d}.png", f"depth/{k:06d}.npy", f"psf/{k:06d}.npy"):
            assert rel in files
    rows = [json.loads(line) for line in (full / "metadata.jsonl").read_text().splitlines()]
    assert [r["index"] for r in rows] == [0, 1, 2, 3]
    job = load_dataset_job(job_file(photos), out=full)
    ds = job.dataset()
    for r in rows:
        item = ds.item(r["index"])  # sample k alone, in this process
        assert r["coefficients_um"] == item["coefficients"].tolist()
        assert r["pupil_mm"] == item["pupil_mm"] and r["seed"] == item["seed"]
        depth = np.load(full / r["depth_file"])
        assert torch.equal(torch.from_numpy(depth), item["depth"][0])
        assert r["median_proximity_d"] == pytest.approx(float(np.median(1 / depth)), abs=1e-6)
        psf = np.load(full / r["psf_file"])
        assert psf.shape == (1, 63, 63) and psf.sum() == pytest.approx(1.0, abs=1e-3)
        for key, rel in (("sharp", r["sharp_file_name"]), ("aberrated", r["file_name"])):
            again = write_image(tmp_path / f"{key}.png", item[key], bits=8)
            assert again.read_bytes() == (full / rel).read_bytes()
        assert r["source_image"] == os.path.join("maps", Path(job.images[r["index"] % 2]).name)
        # depth-aware: the crop's depth is the photograph's map at the crop's place
        photo = read_image(photos / r["source_image"]).pixels
        depth_map = read_image(photos / r["source_depth"]).pixels[0]
        places = [(y, x) for y in range(photo.shape[1] - 15) for x in range(photo.shape[2] - 15)
                  if torch.equal(photo[:, y:y + 16, x:x + 16], item["sharp"])]
        assert len(places) == 1
        y, x = places[0]
        assert np.array_equal(depth, depth_map[y:y + 16, x:x + 16].numpy())


def test_metadata_loads_with_hugging_face_datasets(full):
    datasets = pytest.importorskip("datasets")
    data = datasets.load_dataset("imagefolder", data_dir=str(full), split="train")
    assert len(data) == 4
    assert {"image", "sharp", "coefficients_um", "pupil_mm", "depth_file"} <= set(data.column_names)
    for k in range(4):
        row = data[k]
        want = read_image(full / f"aberrated/{row['index']:06d}.png", linear=False).pixels
        got = torch.from_numpy(np.asarray(row["image"], dtype=np.float32)).permute(2, 0, 1) / 255
        assert torch.allclose(got, want, atol=1e-6)
        assert row["sharp"].size == (16, 16)


def test_webdataset_shards_load_with_webdataset(full):
    wds = pytest.importorskip("webdataset")
    tars = sorted(str(p) for p in (full / "shards").glob("*.tar"))
    assert [Path(t).name for t in tars] == ["pairs-000000.tar", "pairs-000001.tar"]
    samples = list(wds.WebDataset(tars, shardshuffle=False).decode("torchrgb"))
    assert [s["__key__"] for s in samples] == ["000000", "000001", "000002", "000003"]
    for s in samples:
        k = int(s["__key__"])
        assert s["json"]["index"] == k
        assert np.array_equal(s["depth.npy"], np.load(full / f"depth/{k:06d}.npy"))
        want = read_image(full / f"aberrated/{k:06d}.png", linear=False).pixels
        assert torch.allclose(s["aberrated.png"], want, atol=1e-6)


def test_shards_workers_and_one_sample_alone_equal_the_full_run(full, photos, tmp_path):
    path, want = job_file(photos), contents(full)
    sharded = tmp_path / "sharded"
    for i in range(3):
        assert run(path, "-o", sharded, "--shard", f"{i}/3") == 0
    assert contents(sharded) == want  # pairs, extras, metadata.jsonl and tars: byte for byte
    workers = tmp_path / "workers"
    assert run(path, "-o", workers, "--workers", min(2, cpu_cores())) == 0
    assert contents(workers) == want
    alone = tmp_path / "alone"
    assert run(path, "-o", alone, "--shard", "3/4") == 0  # sample 3 only
    got = contents(alone)
    assert sorted(got) == ["aberrated/000003.png", "depth/000003.npy", "psf/000003.npy",
                           "shards/pairs-000001.tar", "sharp/000003.png"]
    assert all(got[k] == want[k] for k in got)


def test_rerun_skips_what_is_done_and_more_samples_render_only_the_new(full, photos, tmp_path, capsys):
    out = tmp_path / "out"
    path = job_file(photos)
    assert run(path, "-o", out, "--set", "count=2") == 0
    assert len(done_records(out)) == 2
    assert len((out / "metadata.jsonl").read_text().splitlines()) == 2
    assert main(["dataset", str(path), "-o", str(out)]) == 0
    assert "2 of 4 samples already done (manifest), skipped" in capsys.readouterr().out
    assert len(done_records(out)) == 4  # two more, none again
    assert run(path, "-o", out) == 0
    assert len(done_records(out)) == 4
    assert contents(out) == contents(full)


def test_a_failing_sample_is_recorded_and_the_others_are_done(photos, tmp_path, capsys):
    """dof's depth map holds a NaN: its samples (0 and 2: images sorted, k mod 2) fail
    with the reader's message, the others are written; no metadata.jsonl until all are
    done, and only the tar whose samples are all done."""
    bad = tmp_path / "bad"
    for name in ("room", "dof"):
        (bad / "depth").mkdir(parents=True, exist_ok=True)
        write_image(bad / f"{name}.png", read_image(photos / "maps" / f"{name}.png").pixels, bits=16)
        depth = read_image(photos / "maps" / "depth" / f"{name}.exr").pixels[0]
        if name == "dof":
            depth[3, 5] = float("nan")  # write_depth refuses it; a float EXR keeps it
        write_image(bad / "depth" / f"{name}.exr", depth[None], bits=32, channel_names=["Z"])
    path = job_file(bad, images={"glob": "*.png", "depth": "depth/{stem}.exr", "pixel_arcmin": 2.0})
    out = tmp_path / "out"
    assert main(["dataset", str(path), "-o", str(out), "--quiet"]) == 1
    printed = capsys.readouterr().out
    assert "failed: task 0 000000: " in printed and "failed: task 2 000002: " in printed
    assert "dof.exr: expected depth > 0 m (inf allowed) in channel 'Z'" in printed
    assert sorted(r["index"] for r in done_records(out)) == [1, 3]
    assert not (out / "metadata.jsonl").exists()
    assert [t.name for t in (out / "shards").iterdir()] == ["pairs-000001.tar"]  # sample 3's: all done


def test_a_changed_setting_renders_again(photos, full, tmp_path):
    out = tmp_path / "out"
    path = job_file(photos)
    assert run(path, "-o", out, "--set", "count=1") == 0
    assert run(path, "-o", out, "--set", "count=1", "--set", "eyes.hoa_scale=0.5") == 0
    assert len(done_records(out)) == 2  # a new key: the old proof does not cover it


def test_images_without_depth_on_tilted_planes(photos, tmp_path):
    path = job_file(photos, images={"folder": "flat", "pixel_arcmin": 2.0}, depth="tilted",
                    tilt_d=[1.0, 2.0], eyes={"proximity": [0.5, 1.0]}, count=2,
                    output={"extras": ["depth"]})
    out = tmp_path / "out"
    assert run(path, "-o", out) == 0
    rows = [json.loads(line) for line in (out / "metadata.jsonl").read_text().splitlines()]
    for r in rows:
        assert r["source_depth"] is None and "coefficients_um" not in r
        proximity = 1 / np.load(out / r["depth_file"]).astype(np.float64)
        spread = proximity.max() - proximity.min()  # span x 15/16 (pixel centres) x (|cos| + |sin|)
        assert 1.0 * 15 / 16 - 1e-4 <= spread <= 2.0 * 15 / 16 * np.sqrt(2) + 1e-4
        assert proximity.min() >= 0
        assert r["median_proximity_d"] == pytest.approx(float(np.median(proximity)), abs=0.1)
        assert r["median_proximity_d"] >= r["proximity_d"] - 0.1  # the centre, raised if needed


@pytest.mark.parametrize("angle", [0.0, 0.7, 2.5, 4.0])
def test_a_tilted_plane_is_a_plane_in_space(angle):
    """Points z (tx, ty, 1) of every pixel lie on one plane; the proximity changes by
    the span across the crop's width along the angle; nothing lies beyond infinity."""
    size, pitch, span = 24, 0.01, 1.5
    depth, centre = tilted_plane_depth(size, 2.0, span, angle, dtype=torch.float64)
    t = (torch.arange(size, dtype=torch.float64) - (size - 1) / 2) * pitch
    ty, tx = torch.meshgrid(t, t, indexing="ij")
    z = depth[0]
    points = torch.stack([z * tx, z * ty, z], -1).reshape(-1, 3)
    centred = points - points.mean(0)
    assert torch.linalg.svdvals(centred)[-1] < 1e-9 * torch.linalg.svdvals(centred)[0]
    p = 1 / z
    step = span / size  # per pixel along the angle
    assert torch.allclose(p[:, 1:] - p[:, :-1], torch.full((size, size - 1), step * np.cos(angle), dtype=torch.float64), atol=1e-12)
    assert torch.allclose(p[1:] - p[:-1], torch.full((size - 1, size), step * np.sin(angle), dtype=torch.float64), atol=1e-12)
    assert centre == 2.0
    near_infinity, raised = tilted_plane_depth(size, 0.1, span, angle, dtype=torch.float64)
    assert raised == pytest.approx(span / 2 * (abs(np.cos(angle)) + abs(np.sin(angle))))
    assert float((1 / near_infinity).min()) >= 0 and float((1 / near_infinity).min()) < step * 1.5


def test_depth_maps_are_cropped_with_their_images():
    """An image whose channels are its x and y coordinates, a depth map that is a
    function of them: every crop's depth is the map at the crop's place."""
    y, x = torch.meshgrid(torch.arange(40.0), torch.arange(50.0), indexing="ij")
    image = torch.stack([x, y, x * 0]) / 50
    depth = (1 + 0.02 * x + 0.03 * y)[None]
    ds = AberrationDataset([image], depths=[depth], length=3, crop=16, channels="mono", method="wave",
                           pixel_arcmin=2.0, eyes=EyeSampler(seed=4))
    for k in range(3):
        item = ds[k]
        want = 1 + 0.02 * item["sharp"][0] * 50 + 0.03 * item["sharp"][1] * 50
        assert torch.allclose(item["depth"][0], want, atol=1e-4)
        assert item["median_proximity"] == pytest.approx(float((1 / item["depth"].double()).median()))
    with pytest.raises(ArgumentError, match="one entry per image"):
        AberrationDataset([image], depths=[depth, depth])
    with pytest.raises(ShapeError):
        AberrationDataset([image], depths=[depth[0]])
    with pytest.raises(ShapeError, match="the size of images"):
        AberrationDataset([image], depths=[depth[..., :30]], crop=16)[0]


def test_cameras_instead_of_eyes_blur_by_their_aperture():
    """A thin lens: in focus on the plane, the crop is unchanged; 1 D off, its PSF is
    the geometric disk of angular diameter aperture x defocus (RMS radius R / sqrt 2,
    plus a pixel's own spread)."""
    image = [get_scene("room", width=64, height=64).image[0]]
    lens = dict(focal_mm=(25.0, 25.0), f_number=(5.0, 5.0), proximity=(2.0, 2.0))
    sharp = AberrationDataset(image, crop=32, pixel_arcmin=2.0, channels="mono",
                              eyes=CameraSampler(focus_d=(2.0, 2.0), **lens))[0]
    assert torch.equal(sharp["aberrated"], sharp["sharp"])
    assert (sharp["pupil_mm"], sharp["focal_mm"], sharp["focus_d"]) == (5.0, 25.0, 2.0)
    assert "coefficients" not in sharp
    item = AberrationDataset(image, crop=32, pixel_arcmin=2.0, channels="mono", quality="default",
                             eyes=CameraSampler(focus_d=(1.0, 1.0), **lens), return_psf=True)[0]
    psf = item["psf"][0].double()
    r = torch.arange(63, dtype=torch.float64) - 31
    rms = float((psf * (r[None] ** 2 + r[:, None] ** 2)).sum() / psf.sum()) ** 0.5
    radius_px = 5e-3 * 1.0 / 2 / (2.0 * np.pi / 180 / 60)  # 5 mm aperture, 1 D: 5 mrad across
    assert rms == pytest.approx((radius_px ** 2 / 2 + 2 / 12) ** 0.5, rel=0.03)


def test_camera_samples_depend_on_seed_and_index_only_and_bad_ranges_are_refused():
    a, b = CameraSampler(seed=3), CameraSampler(seed=3)
    assert a(5) == b(5) and a(5) != a(6) and CameraSampler(seed=4)(5) != a(5)
    assert 35 <= a(5).lens.focal_mm <= 85 and 2.8 <= a(5).lens.f_number <= 16
    for bad in (dict(focal_mm=(50, 20)), dict(f_number=(0.1, 2)), dict(sensor_mm=0.0),
                dict(focal_mm=(200, 200), focus_d=(0, 8)), dict(seed=-1)):
        with pytest.raises(ArgumentError):
            CameraSampler(**bad)
    with pytest.raises(ArgumentError, match="EyeSampler or a CameraSampler"):
        AberrationDataset([torch.zeros(3, 16, 16)], crop=8, eyes="thibos")


def test_a_camera_dataset_job(photos, tmp_path):
    path = job_file(photos, eyes=None, cameras={"focal_mm": [20, 30], "f_number": [8, 16], "focus_d": [0, 1]},
                    count=2, output={"extras": ["coefficients"]})
    out = tmp_path / "out"
    assert run(path, "-o", out) == 0
    rows = [json.loads(line) for line in (out / "metadata.jsonl").read_text().splitlines()]
    for r in rows:
        assert 20 <= r["focal_mm"] <= 30 and 8 <= r["f_number"] <= 16 and 0 <= r["focus_d"] <= 1
        assert r["pupil_mm"] == pytest.approx(r["focal_mm"] / r["f_number"])
        assert "coefficients_um" not in r and "accommodation_d" not in r


def test_dry_run_prints_the_samples_and_writes_nothing(photos, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["dataset", str(job_file(photos)), "-o", str(out), "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "4 samples (0 done, 4 to render) from 2 images" in text and "estimate:" in text
    assert "aberrated/000003.png" in text
    assert not out.exists()


@pytest.mark.parametrize("changes,where,match", [
    ({"colour": 1}, "colour", "unknown key; expected one of: name"),
    ({"depth": "curved"}, "depth", "plane"),
    ({"count": 0}, "count", "greater than or equal to 1, got 0"),
    ({"images": {"glob": "none/*.png"}}, "images.glob", "found none"),
    ({"images": {"glob": "maps/*.png", "depth": "maps/{stem}.exr"}}, "images.depth", "depth map for every image"),
    ({"images": {"folder": "maps", "glob": "maps/*.png"}}, "images", "exactly one of"),
    ({"crop": 200}, "crop", "crop <= every image"),
    ({"eyes": {"pupil_mm": [5, 3]}}, "eyes", "min <= max"),
    ({"eyes": {"cylinder": [-1, 0]}}, "eyes", "sphere"),
    ({"eyes": {"pupil_mm": [3, 7]}}, "eyes.pupil_mm.1", "6"),
    ({"output": {"psf_size": 64}}, "output", "odd"),
    ({"output": {"format": "exr"}}, "output.format", "png8"),
    ({"cameras": {"focal_mm": [50, 50]}}, "cameras", "expected `eyes` or `cameras`, got both"),
    ({"eyes": None, "cameras": {"focal_mm": [200, 200], "f_number": [1, 1], "focus_d": [0, 8]}},
     "cameras", "the nearest focus (8 D) is impossible"),
])
def test_bad_job_files_exit_2_with_one_line_and_write_nothing(photos, tmp_path, capsys, changes, where, match):
    path, out = job_file(photos, name="bad.yaml", **changes), tmp_path / "out"
    assert main(["dataset", str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith(f"vrtorch: error: {path}:") and f": {where}" in err and match in err, err
    assert not out.exists()


def test_bad_override_and_shard_exit_2(photos, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["dataset", str(job_file(photos)), "-o", str(out), "--set", "count"]) == 2
    assert main(["dataset", str(job_file(photos)), "-o", str(out), "--shard", "3/3"]) == 2
    assert main(["dataset", str(job_file(photos)), "-o", str(out), "--set", "render.quality=best"]) == 2
    assert main(["dataset", str(job_file(photos)), "-o", str(out), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert "--set" in err and "--shard" in err and "render.quality" in err and "draft" in err
    assert "--workers: expected 1.." in err
    assert not out.exists()


@pytest.mark.parametrize("command", ["run", "validate"])
def test_run_and_validate_point_a_dataset_job_to_vrtorch_dataset(command, capsys, tmp_path):
    assert main([command, "builtin:training-pairs", "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("vrtorch: error: builtin:training-pairs: a dataset job (images, count): write its "
                   "pairs with `vrtorch dataset builtin:training-pairs`")
    assert not (tmp_path / "out").exists()


def test_builtin_dataset_examples_run(tmp_path):
    dataset_jobs = set()
    for name in builtin_names("jobs"):
        try:
            load_dataset_job(f"builtin:{name}")
            dataset_jobs.add(name)
        except ConfigError:
            pass  # a `vrtorch run` job
    assert dataset_jobs == set(EXAMPLES)
    for name, sets in EXAMPLES.items():
        out = tmp_path / name
        assert run(f"builtin:{name}", "-o", out, *[a for s in sets for a in ("--set", s)]) == 0
        job = load_dataset_job(f"builtin:{name}", sets, out)
        assert {s.key for s in job.samples} <= set(completed(out))
        assert len((out / "metadata.jsonl").read_text().splitlines()) == 3
        assert list((out / "shards").glob("*.tar"))


# ---------------------------------------------------------------- kills

def _start(path, out):
    return subprocess.Popen([sys.executable, "-m", "vrtorch", "dataset", str(path), "-o", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"})


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sigkill_at_random_moments_then_rerun(photos, tmp_path, seed):
    # Samples heavy enough (48 px, RGB ray PSFs of a new eye each) that a quiet
    # machine does not finish a batch of 8 before the kill lands.
    path = job_file(photos, name=f"kill{seed}.yaml", count=24, crop=48, eyes={"pupil_mm": [3.0, 5.0]},
                    render={"quality": "draft", "channels": "rgb", "method": "rays"},
                    output={"extras": ["depth"], "webdataset": {"samples_per_shard": 4}})
    ref = tmp_path / "ref"
    assert run(path, "-o", ref) == 0
    want = contents(ref)
    out = tmp_path / "out"
    kills = kill_at_random_moments(lambda: _start(path, out), lambda: manifest_lines(out),
                                   lambda: len(completed(out)) >= 24, seed)
    assert kills >= 2
    final = _start(path, out)
    _, err = final.communicate(timeout=300)
    assert final.returncode == 0, err
    done = done_records(out)
    assert Counter(r["key"] for r in done).most_common(1)[0][1] == 1  # no sample recorded twice
    assert sorted(r["index"] for r in done) == list(range(24))
    assert contents(out) == want  # every pair, extra, tar and metadata row, valid
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]


# ---------------------------------------------------------------- docs

ROOT = Path(__file__).resolve().parents[2]


def test_dataset_docs_schema_is_up_to_date():
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "gen_dataset_docs.py"), "--check"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_dataset_job_shown_in_the_docs_follows_the_schema():
    import re

    from vrtorch.data.dataset_schema import DatasetJobConfig

    shown = [b for b in re.findall(r"```yaml\n(.*?)```", (ROOT / "docs/training_data.md").read_text(), re.S)
             if b.startswith("name:") and "\nimages:" in b]
    assert len(shown) == 1
    config = DatasetJobConfig.model_validate(yaml.safe_load(shown[0]))  # files aside, every key valid
    assert config.depth == "tilted" and config.output.webdataset.samples_per_shard == 250


@pytest.mark.slow
def test_sigint_stops_after_the_current_sample(photos, tmp_path):
    path, out = job_file(photos, name="int.yaml", count=12, eyes={"pupil_mm": [3.0, 5.0]}), tmp_path / "out"
    proc = _start(path, out)
    while not done_records(out) and proc.poll() is None:
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "stopping after the current task" in stderr and "interrupted" in stdout
    assert 1 <= len(done_records(out)) < 12 and not (out / "metadata.jsonl").exists()
    assert run(path, "-o", out) == 0
    assert sorted(r["index"] for r in done_records(out)) == list(range(12))
