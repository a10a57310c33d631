"""keep_freed_memory: freed FFT buffers are reused instead of faulted in afresh."""
import platform
import subprocess
import sys
from types import SimpleNamespace

import pytest

from vrtorch import allocator, keep_freed_memory

# In a child process: the settings are process-wide and would stay in the test runner.
_CHILD = """
import resource, torch
from vrtorch.rendering.convolve import ConvJob, convolve_jobs
from vrtorch import keep_freed_memory
torch.set_num_threads(1)
data, kernel = torch.rand(3, 300, 300), torch.full((1, 9, 9), 1 / 81)

def faults_per_call():
    convolve_jobs([ConvJob(data, kernel, 0)])
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(10):
        convolve_jobs([ConvJob(data, kernel, 0)])
    return (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 10

default = faults_per_call()
assert keep_freed_memory()
print(default, faults_per_call())
"""


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt settings are glibc's")
def test_after_it_a_convolution_faults_in_no_fresh_pages():
    r = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    default, kept = map(float, r.stdout.split())
    # The batch, its spectra and the results span about 1,500 pages of 4 kB. Once freed
    # memory is kept, a call faults in about 20 (small blocks). glibc's defaults vary
    # with its history of frees: 1,500 a call in most runs here, 90 in one, so only
    # the kept case is asserted.
    assert kept < 100, (default, kept)


def test_without_mallopt_it_changes_nothing_and_says_so(monkeypatch):
    monkeypatch.setattr(allocator.ctypes, "CDLL", lambda name: object())  # a C library without mallopt
    assert keep_freed_memory() is False

    def missing(name):
        raise OSError("no C library")
    monkeypatch.setattr(allocator.ctypes, "CDLL", missing)
    assert keep_freed_memory() is False


def test_it_passes_glibcs_parameter_numbers_and_sizes(monkeypatch):
    calls = []

    def mallopt(param, value):
        calls.append((param, value))
        return 1
    monkeypatch.setattr(allocator.ctypes, "CDLL", lambda name: SimpleNamespace(mallopt=mallopt))
    assert keep_freed_memory() is True
    # malloc.h: M_MMAP_THRESHOLD is -3, M_TRIM_THRESHOLD -1.
    assert calls == [(-3, 32 << 20), (-1, 256 << 20)]
    calls.clear()
    monkeypatch.setattr(allocator.ctypes, "CDLL", lambda name: SimpleNamespace(mallopt=lambda p, v: 0))
    assert keep_freed_memory() is False  # musl's mallopt accepts nothing
