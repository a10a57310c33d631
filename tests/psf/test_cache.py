"""PSFCache: caller-held, least recently used within a byte budget, shared on disk."""
import os
import subprocess
import sys

import pytest
import torch

from vrtorch import ArgumentError, PSFCache, PSFRequest, Wavefront

EYE = Wavefront.from_zernike({(2, 0): 0.4, (3, 1): 0.1}, pupil_mm=4.0)


def req(prox, **kw):
    return PSFRequest.of(EYE, prox, 1.0, **{"rays": 10_000, **kw})


def test_cached_stack_equals_a_fresh_one_bitwise():
    cache = PSFCache()
    cache.get(req([0.0, 1.0, 2.0]))
    mixed = cache.get(req([2.0, 0.5, 0.0]))  # two held, one new
    fresh = req([2.0, 0.5, 0.0]).build()
    assert (cache.hits, cache.misses) == (2, 4)
    assert torch.equal(mixed.psf, fresh.psf) and mixed.proximities.tolist() == [2.0, 0.5, 0.0]


def test_least_recently_used_slices_leave_first():
    probe = PSFCache()
    probe.get(req([1.0]))
    one = probe.nbytes
    cache = PSFCache(max_bytes=int(2.5 * one))  # room for two slices of that size
    for p in (1.0, 1.0 + 1e-9, 1.0 + 2e-9):  # three slices, all the same size
        cache.get(req([p]))
    assert len(cache) == 2 and cache.nbytes <= cache.max_bytes
    cache.get(req([1.0 + 2e-9]))  # the newest is still there
    assert cache.hits == 1
    cache.get(req([1.0]))  # the oldest was evicted
    assert cache.misses == 4
    with pytest.raises(ArgumentError, match="max_bytes"):
        PSFCache(max_bytes=-1)


def test_folder_is_shared_with_a_second_process(tmp_path):
    folder = tmp_path / "psf"
    r = req([0.0, 0.75, 1.5], channels="rgb")
    first = PSFCache(folder=folder).get(r)
    files = sorted(folder.glob("*/*.npz"))
    assert len(files) == 3 and not list(folder.rglob(".*tmp"))
    code = ("import sys, torch; from vrtorch import PSFCache, PSFRequest\n"
            "cache = PSFCache(folder=sys.argv[1])\n"
            "stack = cache.get(PSFRequest.from_json(sys.stdin.read()))\n"
            "torch.save(stack.psf, sys.argv[2])\n"
            "print(cache.hits, cache.disk_hits, cache.misses)")
    out = tmp_path / "psf.pt"
    done = subprocess.run([sys.executable, "-c", code, str(folder), str(out)], input=r.to_json(),
                          capture_output=True, text=True, check=True)
    assert done.stdout.split() == ["3", "3", "0"]  # all from disk, nothing computed
    assert torch.equal(torch.load(out), first.psf)


def test_unreadable_or_foreign_files_are_recomputed(tmp_path):
    cache = PSFCache(folder=tmp_path)
    r = req([0.5])
    cache.get(r)
    (path,) = tmp_path.glob("*/*.npz")
    path.write_bytes(b"not an npz")
    again = PSFCache(folder=tmp_path)
    stack = again.get(r)
    assert again.misses == 1 and torch.equal(stack.psf, r.build().psf)


def test_prune_removes_the_least_recently_used_files(tmp_path):
    cache = PSFCache(folder=tmp_path)
    for i, p in enumerate((0.0, 1.0, 2.0)):
        cache.get(req([p]))
        for f in tmp_path.glob("*/*.npz"):  # make the order of use unambiguous
            st = f.stat()
            os.utime(f, (st.st_atime - 10 * (3 - i), st.st_mtime))
    sizes = {f: f.stat().st_size for f in tmp_path.glob("*/*.npz")}
    newest = max(sizes, key=lambda f: f.stat().st_atime)
    assert cache.prune(sizes[newest]) == 2
    assert list(tmp_path.glob("*/*.npz")) == [newest]


def test_a_folder_that_cannot_be_written_does_not_fail_the_work(tmp_path):
    blocker = tmp_path / "file"  # a file where the cache expects a folder: every write fails
    blocker.write_bytes(b"")
    cache = PSFCache(folder=blocker / "psf")
    r = req([0.0, 1.0])
    stack = cache.get(r)
    assert torch.equal(stack.psf, r.build().psf) and cache.misses == 2
    assert "cannot" in cache.write_error and str(blocker) in cache.write_error


def test_a_second_cache_on_the_folder_reads_every_slice_from_disk(tmp_path):
    """In one process: files at <folder>/<key[:2]>/<key>.npz, read back (then held in
    memory), equal to a fresh stack in pixels, proximities and what meta reports."""
    r = req([0.1, 0.75], accommodation=0.5)
    PSFCache(folder=tmp_path).get(r)
    keys = sorted(s.key() for s in r.slices())
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.glob("*/*.npz")) == [
        f"{k[:2]}/{k}.npz" for k in keys]
    again = PSFCache(folder=tmp_path)
    stack = again.get(r)
    assert (again.hits, again.disk_hits, again.misses, len(again)) == (2, 2, 0, 2)
    again.get(r)  # now from memory
    assert (again.hits, again.disk_hits, again.misses) == (4, 2, 0)
    fresh = r.build()
    assert torch.equal(stack.psf, fresh.psf)
    assert stack.proximities.tolist() == [0.1, 0.75] and stack.accommodation == 0.5
    assert stack.pixel_arcmin == 1.0 and stack.channels == ("Y",)
    for k in ("method", "rays", "seed", "windows", "window_energy", "request_key"):
        assert stack.meta[k] == fresh.meta[k], k


def test_a_file_under_another_key_is_not_used(tmp_path):
    a, b = req([0.5]), req([1.5])
    PSFCache(folder=tmp_path).get(a)
    (path,) = tmp_path.glob("*/*.npz")
    key = b.slices()[0].key()
    (tmp_path / key[:2]).mkdir(exist_ok=True)
    path.rename(tmp_path / key[:2] / f"{key}.npz")  # a's slice where b's belongs
    cache = PSFCache(folder=tmp_path)
    assert torch.equal(cache.get(b).psf, b.build().psf)
    assert (cache.disk_hits, cache.misses) == (0, 1)


def test_new_and_cleared_caches_hold_nothing():
    cache = PSFCache(max_bytes=0)  # nothing held in memory: still works
    assert cache.nbytes == 0 and cache.write_error is None and len(cache) == 0
    cache.get(req([0.5]))
    assert len(cache) == 0 and cache.misses == 1
    full = PSFCache()
    full.get(req([0.5, 1.0]))
    assert full.nbytes > 0
    full.clear()
    assert full.nbytes == 0 and len(full) == 0


@pytest.mark.parametrize("max_bytes", [-1, 1.5])
def test_max_bytes_must_be_a_whole_number_of_bytes(max_bytes):
    with pytest.raises(ArgumentError) as info:
        PSFCache(max_bytes=max_bytes)
    assert str(info.value) == f"max_bytes: expected a number of bytes >= 0, got {max_bytes!r}"


def test_a_budget_of_exactly_one_slice_holds_it_and_counts_what_it_holds():
    probe = PSFCache()
    probe.get(req([1.0]))
    one = probe.nbytes
    assert one == 8 * probe.get(req([1.0])).psf.numel()
    cache = PSFCache(max_bytes=one)
    cache.get(req([1.0]))
    assert (len(cache), cache.nbytes) == (1, one)
    cache.get(req([1.0 + 1e-9]))  # the same size: evicts the first
    assert (len(cache), cache.nbytes) == (1, one)


def test_repr_says_what_is_held(tmp_path):
    cache = PSFCache(max_bytes=3 << 20)
    assert repr(cache) == "PSFCache(0 slices, 0.0 of 3 MiB; hits 0, disk 0, misses 0)"
    cache.get(PSFRequest.of(EYE, [0.0], 1.0, rays=1000, size=255))  # 255^2 x 8 bytes = 0.50 MiB
    assert repr(cache) == "PSFCache(1 slices, 0.5 of 3 MiB; hits 0, disk 0, misses 1)"
    on_disk = PSFCache(max_bytes=3 << 20, folder=tmp_path)
    assert repr(on_disk) == f"PSFCache(0 slices, 0.0 of 3 MiB, folder={str(tmp_path)!r}; hits 0, disk 0, misses 0)"


def test_default_cache_dir(monkeypatch, tmp_path):
    from vrtorch.psf.cache import default_cache_dir

    monkeypatch.setenv("VRTORCH_CACHE_DIR", str(tmp_path / "mine"))
    assert default_cache_dir() == tmp_path / "mine"
    monkeypatch.delenv("VRTORCH_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "xdg" / "vrtorch"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert default_cache_dir() == tmp_path / "home" / ".cache" / "vrtorch"


def test_prune_without_a_folder_deletes_nothing(tmp_path):
    assert PSFCache().prune(0) == 0
    assert PSFCache(folder=tmp_path / "missing").prune(0) == 0


def test_after_a_write_error_nothing_more_is_written(tmp_path):
    blocker = tmp_path / "psf"
    blocker.write_bytes(b"")  # a file where the folder should be: the first write fails
    cache = PSFCache(folder=blocker)
    cache.get(req([0.0]))
    assert cache.write_error
    blocker.unlink()
    blocker.mkdir()  # writable now; the cache has stopped writing
    cache.get(req([1.0]))
    assert list(blocker.rglob("*.npz")) == []


def test_prune_goes_by_last_use_not_by_name(tmp_path):
    cache = PSFCache(folder=tmp_path)
    cache.get(req([0.0, 1.0, 2.0]))
    files = sorted(tmp_path.glob("*/*.npz"))  # by name
    for age, f in enumerate(files):  # the first by name is the most recently used
        os.utime(f, (1e9 - 100 * age, 1e9))
    assert cache.prune(files[0].stat().st_size) == 2
    assert list(tmp_path.glob("*/*.npz")) == [files[0]]


def test_eviction_counts_the_bytes_of_what_stays():
    """Slices of two sizes: evicting the oldest leaves the other two's bytes."""
    probe = PSFCache()
    a, b = probe.get(req([0.0])), probe.get(req([2.0]))
    sa, sb = 8 * a.psf.numel(), 8 * b.psf.numel()
    assert sa != sb
    cache = PSFCache(max_bytes=sa + sb)
    for p in (0.0, 2.0, 1e-9):  # the third is the size of the first, which it evicts
        cache.get(req([p]))
    assert (len(cache), cache.nbytes) == (2, sb + sa)
