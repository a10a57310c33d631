"""Training pairs rendered on the fly: deterministic per seed, the same in any
worker, batch or order; physically a blur of the sharp crop."""
import pytest
import torch
from torch.utils.data import DataLoader

from vrtorch.data import AberrationDataset, AberrationStream, EyeSampler
from vrtorch.errors import ArgumentError, ShapeError
from vrtorch.io.images import write_image
from vrtorch.scenes import get_scene

FAST = dict(crop=32, channels="mono", method="wave", pixel_arcmin=1.5)


@pytest.fixture(scope="module")
def images():
    return [get_scene(name, width=72).image[0] for name in ("room", "dof")]


def aberrated(batches):
    return torch.cat([b["aberrated"] for b in batches])


def test_items_do_not_depend_on_workers_batches_or_order(images):
    make = lambda: AberrationDataset(images, length=5, eyes=EyeSampler(seed=9), **FAST)  # noqa: E731
    one_by_one = torch.stack([make()[k]["aberrated"] for k in range(5)])
    alone = make()[3]["aberrated"]
    assert torch.equal(one_by_one[3], alone)
    for workers, batch in ((0, 2), (1, 5), (2, 2)):
        got = aberrated(DataLoader(make(), batch_size=batch, num_workers=workers))
        assert torch.equal(got, one_by_one), (workers, batch)


@pytest.mark.parametrize("depth", ["tilted", "map"])
def test_items_with_depth_rendered_together_equal_each_alone(images, depth):
    """Crops with depth go through one render with one eye each; every item is
    the one it would be alone (rays, so the batched ray sampling is exercised)."""
    maps = [1 / torch.linspace(3.0, 0.2, img.shape[-2])[None, :, None].expand(1, *img.shape[-2:]).contiguous()
            for img in images] if depth == "map" else None
    ds = AberrationDataset(images, length=4, eyes=EyeSampler(seed=3), crop=32, channels="mono",
                           pixel_arcmin=1.5, depth="tilted", tilt_d=(1.0, 2.0), depths=maps,
                           return_psf=True)
    together = ds.__getitems__([0, 1, 2, 3])
    for k, item in enumerate(together):
        alone = AberrationDataset(images, length=4, eyes=EyeSampler(seed=3), crop=32, channels="mono",
                                  pixel_arcmin=1.5, depth="tilted", tilt_d=(1.0, 2.0), depths=maps,
                                  return_psf=True)[k]
        prox = 1 / item["depth"]
        assert float(prox.amax() - prox.amin()) > 0.5  # diopters: several layers
        for key in ("aberrated", "psf", "depth"):
            assert torch.equal(item[key], alone[key]), (k, key)


def test_stream_yields_the_same_items_in_any_number_of_workers(images):
    ds = AberrationDataset(images, eyes=EyeSampler(seed=5), **FAST)
    plain = sorted(int(i) for b in DataLoader(AberrationStream(ds, 4), batch_size=1) for i in b["index"])
    split = sorted(int(i) for b in DataLoader(AberrationStream(ds, 4), batch_size=1, num_workers=2)
                   for i in b["index"])
    assert plain == split == [0, 1, 2, 3]
    assert torch.equal(next(iter(AberrationStream(ds, 4)))["aberrated"], ds[0]["aberrated"])


def test_a_perfect_eye_at_its_far_point_sees_the_crop_sharp(images):
    eyes = EyeSampler(pupil_mm=(3.0, 3.0), sphere=(0.0, 0.0), hoa_scale=0.0, proximity=(0.0, 0.0))
    item = AberrationDataset(images, eyes=eyes, crop=32, channels="mono", pixel_arcmin=1.5)[0]
    assert torch.allclose(item["aberrated"], item["sharp"], atol=1e-5)


def test_blur_conserves_light_and_psf_is_returned(images):
    """A defocused eye: the crop's light is kept (a plane crop's mean, up to what the
    edges spread out and in), and the returned PSF has unit sum in its window."""
    eyes = EyeSampler(seed=3, sphere=(-2.0, -2.0), hoa_scale=1.0, proximity=(0.0, 0.0), pupil_mm=(4.0, 4.0))
    item = AberrationDataset(images, eyes=eyes, return_psf=True, psf_size=63, **FAST)[1]
    sharp, blurred = item["sharp"], item["aberrated"]
    assert (blurred - sharp).abs().mean() > 0.01  # -2 D at infinity: visibly blurred
    assert float(blurred.mean()) == pytest.approx(float(sharp.mean()), rel=0.1)
    assert item["psf"].shape == (1, 63, 63) and float(item["psf"].sum()) == pytest.approx(1.0, abs=1e-3)
    assert item["depth"].isinf().all()


def test_a_pool_of_eyes_reuses_psfs(images):
    ds = AberrationDataset(images, length=6, pool=2, eyes=EyeSampler(seed=1), **FAST)
    for k in range(6):
        ds[k]
    assert ds.cache.misses > 0 and ds.cache.hits > 0
    assert torch.equal(ds.eye(4).wavefront.coefficients, ds.eye(0).wavefront.coefficients)


def test_a_folder_of_images(tmp_path, images):
    for i, img in enumerate(images):
        write_image(tmp_path / f"{i}.png", img, bits=16)
    (tmp_path / "notes.txt").write_text("not an image")
    ds = AberrationDataset(tmp_path, **FAST)
    assert len(ds) == 2 and ds[1]["sharp"].shape == (3, 32, 32)


def test_bad_inputs_are_refused(tmp_path, images):
    with pytest.raises(ArgumentError, match="not a folder"):
        AberrationDataset(tmp_path / "missing")
    with pytest.raises(ArgumentError, match="no .png"):
        AberrationDataset(tmp_path)
    with pytest.raises(ShapeError, match="images\\[0\\]"):
        AberrationDataset([torch.zeros(3, 4)])
    with pytest.raises(ShapeError, match="smaller than crop 128.*\\(3, 64, 72\\)"):
        AberrationDataset(images, crop=128)[0]
    with pytest.raises(ArgumentError, match="psf_size"):
        AberrationDataset(images, psf_size=64)
    with pytest.raises(IndexError):
        AberrationDataset(images)[2]


@pytest.mark.parametrize("channels", ["mono", "rgb"])
def test_a_plane_is_blurred_by_exactly_the_returned_psf(images, channels):
    """A crop on a plane is one convolution with the PSF at the plane's own
    proximity (reflected borders): checked with a direct convolution."""
    ds = AberrationDataset(images, length=3, crop=40, channels=channels, pixel_arcmin=1.0,
                           return_psf=True, psf_size=81, quality="draft")
    for item in ds.__getitems__([0, 1, 2]):
        psf = item["psf"].double()  # (C or 1, 81, 81), centred; zero beyond the kernel
        assert torch.allclose(psf.sum(dim=(-2, -1)), torch.ones(psf.shape[0], dtype=torch.float64))
        nz = torch.nonzero(psf.sum(0))
        r = int((nz - 40).abs().max())  # the kernel's radius
        kernel = psf[:, 40 - r:40 + r + 1, 40 - r:40 + r + 1]
        sharp = item["sharp"].double()[None]
        padded = torch.nn.functional.pad(sharp, (r,) * 4, mode="reflect")
        C = sharp.shape[1]
        weight = kernel.flip(-1, -2).expand(C, -1, -1)[:, None]  # convolution, not correlation
        want = torch.nn.functional.conv2d(padded, weight, groups=C)[0]
        assert torch.allclose(item["aberrated"].double(), want, atol=1e-5), float((item["aberrated"] - want).abs().max())
