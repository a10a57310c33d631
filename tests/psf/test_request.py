"""PSFRequest: a value that names a PSF stack, stable across processes."""
import inspect
import json
import subprocess
import sys

import pytest
import torch

from vrtorch import ArgumentError, PSFRequest, ThinLens, Wavefront, psf_stack
from vrtorch.psf.build import slice_windows

EYE = Wavefront.from_zernike({(2, 0): 0.4, (3, -1): 0.15, (4, 0): 0.05}, pupil_mm=4.0)


def request(**kw):
    return PSFRequest.of(EYE, [0.0, 0.5, 1.0], 1.0, **{"rays": 10_000, **kw})


def test_fields_are_exactly_psf_stacks_arguments():
    # The key and the computation cannot drift apart: every psf_stack keyword is a
    # field with the same default, but pupil_mm (the request holds the rescaled
    # optics) and memory_limit_bytes (a resource limit, not what is computed).
    params = inspect.signature(psf_stack).parameters
    wanted = {n: p.default for n, p in params.items()
              if p.kind is p.KEYWORD_ONLY and n not in ("pupil_mm", "memory_limit_bytes")}
    fields = PSFRequest.__dataclass_fields__
    got = {n: fields[n].default for n in request().stack_arguments()}
    assert got.keys() == wanted.keys()
    for name, default in wanted.items():
        if name != "chromatic_aberration":  # psf_stack infers it from the optics; a request states it
            assert got[name] == default or (name == "wavelengths_nm" and got[name] is None), name


def test_build_is_psf_stack_of_the_same_arguments():
    r = request(channels="rgb", seed=3)
    direct = psf_stack(EYE, [0.0, 0.5, 1.0], 1.0, rays=10_000, channels="rgb", seed=3)
    assert torch.equal(r.build().psf, direct.psf)


def test_key_is_stable_and_sensitive():
    r = request()
    assert r == PSFRequest.from_json(r.to_json()) and hash(r) == hash(PSFRequest.from_json(r.to_json()))
    assert r.key() == PSFRequest.from_json(r.to_json()).key()
    # Trailing zero coefficients and -0.0 name the same optics.
    padded = Wavefront(torch.cat([EYE.coefficients, torch.zeros(10, dtype=torch.float64)]), 4.0)
    assert PSFRequest.of(padded, [0.0, 0.5, 1.0], 1.0, rays=10_000).key() == r.key()
    assert PSFRequest.of(EYE, [-0.0, 0.5, 1.0], 1.0, rays=10_000).key() == r.key()
    for change in (dict(seed=1), dict(rays=10_001), dict(method="wave"), dict(crop_energy=0.99),
                   dict(dtype=torch.float32), dict(channels="rgb"), dict(accommodation=0.5)):
        assert request(**change).key() != r.key(), change
    assert PSFRequest.of(EYE, [0.0, 0.5, 1.0], 1.0 + 1e-12, rays=10_000).key() != r.key()
    # A camera is achromatic: a different request from the eye of the same numbers.
    cam = ThinLens(50.0, 2.0, 2.0)
    assert PSFRequest.of(cam, [0.5], 1.0).chromatic_aberration is False
    json.loads(r.to_json())  # plain JSON


def test_key_is_the_same_in_another_process():
    r = request(channels="rgb")
    code = ("import sys; from vrtorch import PSFRequest; "
            "print(PSFRequest.from_json(sys.stdin.read()).key())")
    done = subprocess.run([sys.executable, "-c", code], input=r.to_json(), capture_output=True,
                          text=True, check=True)
    assert done.stdout.strip() == r.key()


def test_slices_and_windows():
    r = request()
    parts = r.slices()
    assert [p.proximities for p in parts] == [(0.0,), (0.5,), (1.0,)]
    stack = r.build()
    windows = r.windows()
    assert windows == slice_windows(EYE, [0.0, 0.5, 1.0], 1.0)
    # Each slice's kernel fits its window (the window is an upper bound of the support).
    for i, w in enumerate(windows):
        assert stack.kernel(i).shape[-1] <= w
    assert stack.size == max(windows)


def test_crop_energy_trims_each_slice_on_its_own():
    full, trimmed = request().build(), request(crop_energy=0.99).build()
    for i in range(3):
        k = trimmed.kernel(i)
        assert k.sum() == pytest.approx(1.0)
        assert k.shape[-1] <= full.kernel(i).shape[-1]
        one = PSFRequest.of(EYE, [[0.0, 0.5, 1.0][i]], 1.0, rays=10_000, crop_energy=0.99).build()
        assert torch.equal(one.kernel(0), k)  # independent of the other slices


def test_bad_requests_are_clear_errors():
    with pytest.raises(ArgumentError, match="unknown settings"):
        PSFRequest.of(EYE, [0.0], 1.0, bogus=1)
    with pytest.raises(ArgumentError, match="method: expected one of 'rays', 'wave'"):
        request(method="sparkles")
    with pytest.raises(ArgumentError, match="crop_energy"):
        request(crop_energy=1.5)
    with pytest.raises(ArgumentError, match="from_json"):
        PSFRequest.from_json('{"nope": 1}')


CANONICAL = ('{"accommodation":0.0,"channels":"mono","chromatic_aberration":true,"coefficients_um":[0.0,0.1,0.0,'
             '0.0,0.5],"crop_energy":null,"device":"cpu","display":"Typical CRT Brainard 1997","dtype":"float64",'
             '"method":"rays","oversample":null,"pixel_arcmin":1.0,"proximities":[0.0,1.0],"pupil_mm":4.0,'
             '"rays":1000000,"rays_at_px":null,"sampling":"stratified","seed":0,"size":null,"stiles_crawford":false,'
             '"wavelength_nm":555.0,"wavelengths_nm":null}')


def plain(**kw):
    return PSFRequest(**{"coefficients_um": [0.0, 0.1, 0.0, 0.0, 0.5, 0.0], "pupil_mm": 4.0,
                         "wavelength_nm": 555.0, "proximities": [0, 1], "pixel_arcmin": 1.0, **kw})


def test_canonical_json_and_key_text():
    """Sorted keys, no spaces, trailing zero coefficients dropped, integers as floats;
    the key is the SHA-256 of {"request": ..., "vrtorch": version} written the same way."""
    import hashlib

    from vrtorch._version import __version__

    r = plain()
    assert r.to_json() == CANONICAL
    text = '{"request":' + CANONICAL + ',"vrtorch":"' + __version__ + '"}'
    assert r.key() == hashlib.sha256(text.encode()).hexdigest()
    assert PSFRequest.from_json(CANONICAL) == r


def test_key_names_the_device_type_only():
    assert plain(device="cuda:0").key() == plain(device="cuda:1").key() == plain(device="cuda").key()
    assert plain(device="cuda").key() != plain().key()


def test_not_a_number_has_no_json_and_no_key():
    r = plain(coefficients_um=[0.0, float("nan")])
    with pytest.raises(ValueError, match="not JSON compliant"):
        r.to_json()
    with pytest.raises(ValueError, match="not JSON compliant"):
        r.key()


def test_fields_are_normalised_to_tuples_of_floats():
    assert plain(coefficients_um=[0.0, 0.0]).coefficients_um == (0.0,)
    assert plain(coefficients_um=[0.5, 0.0]).coefficients_um == (0.5,)
    assert plain(coefficients_um=[0.0, 0.3]).coefficients_um == (0.0, 0.3)
    r = plain(wavelengths_nm=[450, 650])
    assert r.proximities == (0.0, 1.0) and r.wavelengths_nm == (450.0, 650.0)
    assert all(type(v) is float for v in r.proximities + r.wavelengths_nm)


@pytest.mark.parametrize("kw,message", [
    (dict(method="magic"), "method: expected one of 'rays', 'wave', got 'magic'"),
    (dict(channels="cmyk"), "channels: expected one of 'mono', 'rgb', got 'cmyk'"),
    (dict(dtype="float16"), "dtype: expected one of 'float32', 'float64', got 'float16'"),
    (dict(crop_energy=0.0), "crop_energy: expected a fraction in (0, 1] or None, got 0.0"),
    (dict(crop_energy=1.5), "crop_energy: expected a fraction in (0, 1] or None, got 1.5"),
])
def test_bad_fields_name_themselves(kw, message):
    with pytest.raises(ArgumentError) as info:
        plain(**kw)
    assert str(info.value) == message
    assert plain(crop_energy=1.0).crop_energy == 1.0


@pytest.mark.parametrize("text,message", [
    ("[]", "PSFRequest.from_json: expected an object with keys from"),
    ('{"magic": 1}', "PSFRequest.from_json: expected an object with keys from"),
    ('{"coefficients_um": [0.1], "pupil_mm": 4.0, "wavelength_nm": 555.0, "proximities": [0.0]}',
     "PSFRequest.from_json: expected the keys ['pixel_arcmin'] too"),
])
def test_from_json_refuses_what_is_not_a_request(text, message):
    with pytest.raises(ArgumentError) as info:
        PSFRequest.from_json(text)
    assert str(info.value).startswith(message)


def test_of_rescales_the_pupil_and_keeps_the_device_and_wavelength():
    eye = Wavefront.from_zernike({(2, 0): 0.4, (4, 0): 0.05}, pupil_mm=4.0, wavelength_nm=840.0)
    r = PSFRequest.of(eye, [0.0], 1.0, pupil_mm=3.0, device="cuda")
    assert r.pupil_mm == 3.0 and r.device == "cuda"
    # The request's coefficients are the rescaled eye's, trailing zeros dropped.
    rescaled = eye.rescale(3.0).coefficients.tolist()
    assert r.coefficients_um == PSFRequest.of(eye.rescale(3.0), [0.0], 1.0).coefficients_um
    assert list(r.coefficients_um) == rescaled[:len(r.coefficients_um)] and r.coefficients_um[-1] != 0
    assert not any(rescaled[len(r.coefficients_um):])
    wf = PSFRequest.of(eye, [0.0], 1.0).wavefront()
    assert (wf.wavelength_nm, wf.dtype) == (840.0, torch.float64)


def test_built_stack_carries_its_request_key():
    r = request()
    assert r.build().meta["request_key"] == r.key()


@pytest.mark.parametrize("kw", [
    dict(method="wave", rays=1000), dict(accommodation=1.0), dict(wavelengths_nm=[450.0, 650.0]),
    dict(wavelengths_nm=[450.0, 650.0], chromatic_aberration=False), dict(size=31),
], ids=["wave", "accommodation", "chromatic", "achromatic", "size"])
def test_windows_are_the_ones_the_stack_gets(kw):
    r = request(**kw)
    assert r.windows() == r.build().meta["windows"]


def test_build_with_a_live_wavefront_keeps_the_requests_settings():
    r = request(channels="rgb", seed=3, accommodation=0.5)
    live = Wavefront(EYE.coefficients.clone().requires_grad_(True), EYE.pupil_mm)
    got = r.build(live)
    assert got.channels == ("R", "G", "B") and got.accommodation == 0.5 and got.meta["seed"] == 3
    assert torch.allclose(got.psf.detach(), r.build().psf, atol=1e-12)
