"""Many eyes in one call: psf_stacks, build_requests and PSFCache.get_many give
what one call per eye gives, bit for bit; and the pupil samples they share."""
import math

import pytest
import torch

from vrtorch import ArgumentError, PSFCache, PSFRequest, ThinLens, Wavefront, psf_stack, random_eye
from vrtorch.psf import build_requests, psf_stacks
from vrtorch.psf.rays import ray_psfs, ray_psfs_many, sample_pupil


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


def _concentric(su, sv):
    """Shirley & Chiu's concentric map of the square [-1, 1]^2 onto the unit disk."""
    use_u = su.abs() > sv.abs()
    r = torch.where(use_u, su, sv)
    phi = torch.where(use_u, (math.pi / 4) * sv / su, (math.pi / 2) - (math.pi / 4) * su / sv)
    return r * torch.cos(phi), r * torch.sin(phi)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_sample_pupil_draws_are_the_seeds(dtype):
    """The rays a seed gives (the cache keys on it): "random" is R sqrt(u) (cos 2 pi v,
    sin 2 pi v) for n uniforms u, then n uniforms v; "stratified" jitters cell (i, j)
    of a k x k grid by the next 2 k^2 uniforms (columns' then rows'), mapped
    concentrically. Each call takes exactly those draws: a second call is the next."""
    g, ref = torch.Generator().manual_seed(7), torch.Generator().manual_seed(7)
    R, n, k = 2.5, 1000, 30
    tol = 1e-5 if dtype == torch.float32 else 1e-13
    for _ in range(2):
        u = torch.rand(n, generator=ref, dtype=dtype)
        v = torch.rand(n, generator=ref, dtype=dtype)
        x, y = sample_pupil(n, R, g, sampling="random", dtype=dtype)
        assert x.dtype == y.dtype == dtype
        assert torch.allclose(x, R * u.sqrt() * torch.cos(2 * math.pi * v), rtol=0, atol=tol)
        assert torch.allclose(y, R * u.sqrt() * torch.sin(2 * math.pi * v), rtol=0, atol=tol)
    for _ in range(2):
        jit = torch.rand((2, k, k), generator=ref, dtype=dtype)
        i = torch.arange(k, dtype=dtype)
        su = ((i[None, :] + jit[0]) / k * 2 - 1).reshape(-1)
        sv = ((i[:, None] + jit[1]) / k * 2 - 1).reshape(-1)
        wx, wy = _concentric(su, sv)
        x, y = sample_pupil(k * k - 5, R, g, dtype=dtype)  # rounds to k^2
        assert x.dtype == y.dtype == dtype
        assert torch.allclose(x, R * wx, rtol=0, atol=tol) and torch.allclose(y, R * wy, rtol=0, atol=tol)


@pytest.mark.parametrize("sampling", ["random", "stratified"])
def test_sample_pupil_covers_the_disk_uniformly(sampling):
    """Uniform over the disk of radius R: every point inside; <x> = <y> = 0,
    <x^2> = <y^2> = R^2 / 4, and a quarter of the points in each quadrant and in each
    of four equal-area rings (to 5 sigma of 40,000 samples)."""
    R, n = 1.5, 40_000
    x, y = sample_pupil(n, R, torch.Generator().manual_seed(11), sampling=sampling)
    assert x.numel() == n
    r2 = (x * x + y * y) / R ** 2
    assert float(r2.max()) <= 1 + 1e-12
    sigma = 1 / math.sqrt(n)
    for m, want in ((x.mean() / R, 0.0), (y.mean() / R, 0.0), ((x * x).mean() / R ** 2, 0.25),
                    ((y * y).mean() / R ** 2, 0.25)):
        assert abs(float(m) - want) < 5 * sigma
    quadrant = (x > 0).long() * 2 + (y > 0).long()
    ring = (r2 * 4).floor().clamp(max=3).long()
    for cells in (quadrant, ring):
        share = torch.bincount(cells, minlength=4).double() / n
        assert torch.allclose(share, torch.full((4,), 0.25, dtype=torch.float64), atol=5 * sigma)


def test_float32_stiles_crawford_rays_are_float32():
    """An apodised float32 eye splats float32 weights: its PSFs are float32 and the
    float64 eye's to float32 rounding."""
    eye = _eyes()[0]
    defocus = torch.tensor([[0.5]], dtype=torch.float64)

    def run(wf):
        return ray_psfs(wf, defocus, 41, 0.29, rays=4096, generator=torch.Generator().manual_seed(3),
                        stiles_crawford=True)[0]

    got = run(eye.to(dtype=torch.float32))
    assert got.dtype == torch.float32
    assert torch.allclose(got.double(), run(eye), atol=1e-6)


@pytest.mark.parametrize("sampling", ["stratified", "random"])
def test_ray_psf_centroid_is_the_mean_of_the_seeds_float64_rays(sampling):
    """The bilinear splat keeps each ray's first moment: a slice's centroid is the mean
    position (grad W - delta (x, y)) / pitch, rows down, of the rays sample_pupil
    draws in float64 from the seed on the unit disk, scaled to the pupil, whatever
    the eye's dtype (to its rounding)."""
    eye = Wavefront.from_zernike({(2, 0): 0.3, (3, 1): 0.2, (1, 1): 0.4}, pupil_mm=4.0)
    delta, pitch, size = 0.7, 0.29, 61
    x, y = sample_pupil(2000, 1.0, torch.Generator().manual_seed(9), sampling=sampling, dtype=torch.float64)
    gx, gy = eye.gradient(2.0 * x, 2.0 * y)
    want = torch.stack([(gx - delta * 2.0 * x).mean(), -(gy - delta * 2.0 * y).mean()]) / pitch
    offsets = torch.arange(size, dtype=torch.float64) - size // 2
    for wf, tol in ((eye, 1e-12), (eye.to(dtype=torch.float32), 1e-5)):
        psf, energy = ray_psfs(wf, torch.tensor([[delta]], dtype=wf.dtype), size, pitch, rays=2000,
                               generator=torch.Generator().manual_seed(9), sampling=sampling)
        p = psf[0, 0].double()
        assert float(energy[0, 0]) == pytest.approx(1.0, abs=1e-6)  # every ray inside the grid
        got = torch.stack([(p.sum(0) * offsets).sum(), (p.sum(1) * offsets).sum()])
        assert torch.allclose(got, want, rtol=0, atol=tol), (got, want)
