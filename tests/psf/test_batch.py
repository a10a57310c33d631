"""Many eyes in one call: psf_stacks, build_requests and PSFCache.get_many give
what one call per eye gives, bit for bit."""
import pytest
import torch

from vrtorch import ArgumentError, PSFCache, PSFRequest, ThinLens, Wavefront, psf_stack, random_eye
from vrtorch.psf import build_requests, psf_stacks
from vrtorch.psf.rays import ray_psfs, ray_psfs_many


def _eyes(dtype=torch.float64):
    eyes = [random_eye(torch.Generator().manual_seed(k), pupil_mm=p, dtype=dtype)
            for k, p in enumerate((6.0, 4.5, 3.0))]
    high = Wavefront.from_zernike({(2, 0): 0.5, (12, 0): 0.02}, pupil_mm=5.0)  # order 12 > MAX_ORDER
    return eyes + [high.to(dtype=dtype)]


@pytest.mark.parametrize("channels", ["mono", "rgb"])
@pytest.mark.parametrize("stiles_crawford", [False, True])
def test_psf_stacks_equal_one_call_per_eye(channels, stiles_crawford):
    eyes = _eyes()
    kw = dict(rays=20_000, channels=channels, stiles_crawford=stiles_crawford, seed=5)
    many = psf_stacks(eyes, [0.0, 0.4, 1.5], 1.0, **kw)
    for eye, got in zip(eyes, many):
        want = psf_stack(eye, [0.0, 0.4, 1.5], 1.0, **kw)
        assert torch.equal(got.psf, want.psf)
        assert got.meta == want.meta
        assert torch.equal(got.proximities, want.proximities)


def test_psf_stacks_float32_and_own_proximities_per_eye():
    eyes = _eyes(torch.float32)
    prox = [[0.0], [0.5, 1.0], [2.0], [0.1, 0.2, 0.3]]
    many = psf_stacks(eyes, prox, 2.0, rays=10_000)
    for eye, p, got in zip(eyes, prox, many):
        assert got.psf.dtype == torch.float32 and len(got) == len(p)
        assert torch.equal(got.psf, psf_stack(eye, p, 2.0, rays=10_000).psf)


def test_psf_stacks_mix_closed_form_wave_and_rays():
    """A camera (a disk, in closed form) and eyes share one call; wave stacks too."""
    optics = [ThinLens(50.0, 2.0, focus_m=2.0), *_eyes()[:2]]
    for method in ("rays", "wave"):
        many = psf_stacks(optics, [0.2, 0.6], 1.0, rays=10_000, method=method)
        for o, got in zip(optics, many):
            assert torch.equal(got.psf, psf_stack(o, [0.2, 0.6], 1.0, rays=10_000, method=method).psf)


def test_ray_psfs_many_traces_one_sampling_for_all_eyes():
    """The batch draws the rays once: the generator ends where one eye's call ends."""
    eyes = _eyes()[:3]
    defocus = torch.tensor([[0.0], [1.0]], dtype=torch.float64)
    g1, g2 = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    ray_psfs(eyes[0], defocus, 41, 0.29, rays=4096, generator=g1)
    out = ray_psfs_many(eyes, [defocus] * 3, [41] * 3, 0.29, rays=4096, generator=g2)
    assert torch.equal(torch.rand(4, generator=g1), torch.rand(4, generator=g2))
    for psf, energy in out:
        assert torch.allclose(psf.sum(dim=(-2, -1)), torch.ones(2, 1, dtype=torch.float64))
        assert bool((energy <= 1 + 1e-12).all())  # a fraction of the rays (to rounding)


def test_psf_stacks_bad_input():
    with pytest.raises(ArgumentError, match="at least one"):
        psf_stacks([], [0.0], 1.0)
    with pytest.raises(ArgumentError, match=r"one per eye \(2\), got 3"):
        psf_stacks(_eyes()[:2], [[0.0], [1.0], [2.0]], 1.0)


def test_build_requests_and_cache_get_many_equal_single_builds():
    eyes = _eyes()
    requests = [PSFRequest.of(e, [0.0, 1.0], 1.0, rays=10_000, crop_energy=0.999) for e in eyes]
    requests.append(PSFRequest.of(eyes[0], [0.5], 1.0, rays=4_000, channels="rgb"))  # another setting
    built = build_requests(requests)
    for r, got in zip(requests, built):
        want = r.build()
        assert torch.equal(got.psf, want.psf) and got.meta == want.meta
    cache = PSFCache()
    cache.get(requests[0].with_proximities([1.0]))  # one slice held already
    found = cache.lookup_many(requests)
    assert [n for _, n in found] == [1, 0, 0, 0, 0]
    assert (cache.hits, cache.misses) == (1, 1 + 1 + 6 + 1)  # the first get, then 1 + 2 x 3 + 1
    for (got, _), want in zip(found, built):
        assert torch.equal(got.psf, want.psf)
    again = cache.get_many(requests)
    assert cache.misses == 9 and all(torch.equal(a.psf, b.psf) for a, b in zip(again, built))


def test_psf_stacks_random_sampling_mixed_dtypes_and_tensor_proximities():
    eyes = _eyes()[:2]
    mixed = [eyes[0], eyes[1].to(dtype=torch.float32)]
    kw = dict(rays=5000, sampling="random", seed=2)
    shared = psf_stacks(mixed, torch.tensor([0.0, 1.0], dtype=torch.float64), 1.0, **kw)
    for eye, got in zip(mixed, shared):
        assert got.dtype == eye.dtype
        assert torch.equal(got.psf, psf_stack(eye, [0.0, 1.0], 1.0, **kw).psf)
    rows = torch.tensor([[0.0, 1.0], [0.5, 2.0]], dtype=torch.float64)  # one row per eye
    own = psf_stacks(eyes, rows, 1.0, **kw)
    assert [s.proximities.tolist() for s in own] == [[0.0, 1.0], [0.5, 2.0]]


def test_psf_stacks_wave_keeps_the_requested_oversampling():
    eye = Wavefront.from_zernike({(3, 1): 0.05}, pupil_mm=3.0)
    (st,) = psf_stacks([eye], [0.0], 1.0, method="wave", oversample=3)
    assert st.meta["oversample"] == 3
    assert torch.equal(st.psf, psf_stack(eye, [0.0], 1.0, method="wave", oversample=3).psf)


def test_ray_psfs_many_defaults_and_sampling():
    """No apodisation unless asked; "random" draws other rays than the stratified grid
    (the same for a seed), in float64 for a float32 eye too."""
    eye = _eyes()[0]
    defocus = torch.tensor([[0.5]], dtype=torch.float64)

    def run(wf, **kw):
        return ray_psfs_many([wf], [defocus], [41], 0.29, rays=4096, generator=torch.Generator().manual_seed(3),
                             **kw)[0][0]

    assert torch.equal(run(eye), run(eye, stiles_crawford=False))
    assert not torch.allclose(run(eye), run(eye, stiles_crawford=True))
    assert torch.equal(run(eye, sampling="random"), run(eye, sampling="random"))
    assert not torch.allclose(run(eye, sampling="random"), run(eye))
    # Rays in float64 whatever the dtype: a float32 eye splats the same rays (to float32 rounding).
    assert torch.allclose(run(eye.to(dtype=torch.float32)).double(), run(eye), atol=1e-6)


def test_ray_psfs_is_ray_psfs_many_for_one_eye_with_every_option():
    """ray_psfs passes its apodisation, sampling and windows on: it is ray_psfs_many of
    one eye from the same generator state, bit for bit, and each option changes it."""
    eye = _eyes()[0]
    defocus = torch.tensor([[0.5], [1.5]], dtype=torch.float64)
    kw = dict(stiles_crawford=True, sampling="random", windows=[41, 21])

    def one(**options):
        return ray_psfs(eye, defocus, 41, 0.29, rays=4000, generator=torch.Generator().manual_seed(3), **options)

    many = ray_psfs_many([eye], [defocus], [41], 0.29, rays=4000, generator=torch.Generator().manual_seed(3),
                         stiles_crawford=True, sampling="random", windows=[[41, 21]])[0]
    got = one(**kw)
    assert torch.equal(got[0], many[0]) and torch.equal(got[1], many[1])
    for name, default in (("stiles_crawford", False), ("sampling", "stratified"), ("windows", None)):
        assert not torch.allclose(one(**{**kw, name: default})[0], got[0]), name


@pytest.mark.parametrize("method", ["rays", "wave"])
def test_psf_stacks_without_options_is_psf_stack_with_its_defaults(method):
    """Nothing but the request: the same PSFs and the same record (seed 0 included)."""
    eye = _eyes()[2]
    (st,) = psf_stacks([eye], [0.5], 2.0, method=method, rays=4096)
    one = psf_stack(eye, [0.5], 2.0, method=method, rays=4096)
    assert st.meta == one.meta and st.meta["seed"] == 0
    assert torch.equal(st.psf, one.psf)
