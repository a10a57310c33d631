"""The seed-style baseline: one depth is one convolution; the fill removes the
dark band that hard layers leave behind a sharp occluder."""
import math

import torch
import torch.nn.functional as F

from vrtorch import Wavefront, psf_stack
from vrtorch.bench.baselines import seed_layers, seed_psfs
from vrtorch.rendering.inputs import pixel_arcmin_for

FOV = 8.0


def test_one_depth_is_one_convolution():
    eye = Wavefront.from_zernike({(2, 2): 0.2, (3, 1): 0.2}, pupil_mm=4.0)  # M = 0: layers at k / 4 D
    g = torch.Generator().manual_seed(0)
    img = torch.rand(1, 1, 40, 48, generator=g, dtype=torch.float64)
    depth = torch.full((1, 1, 40, 48), 2.0, dtype=torch.float64)
    out = seed_layers(img, depth, eye, fov_deg=FOV, layer_spacing=0.25, rays=40_000)
    psf = psf_stack(eye, [0.5], pixel_arcmin_for(FOV, 48), rays=40_000).psf[0, 0]
    k = psf.shape[-1]
    want = F.conv2d(F.pad(img, (k // 2,) * 4, mode="reflect"), psf.flip(-1, -2)[None, None])
    assert torch.allclose(out, want, atol=1e-10)


def test_fill_removes_the_dark_band_behind_a_sharp_occluder():
    eye = Wavefront.from_refraction(-2.0, pupil_mm=5.0)  # 0.5 m sharp, 4 m blurred
    img = torch.full((1, 1, 48, 64), 0.8, dtype=torch.float64)
    depth = torch.full((1, 1, 48, 64), 4.0, dtype=torch.float64)
    depth[..., :, :32] = 0.5
    img[..., :, :32] = 0.2
    kw = dict(fov_deg=FOV, layer_spacing=0.25, rays=40_000)
    plain, filled = seed_layers(img, depth, eye, **kw), seed_layers(img, depth, eye, fill=True, **kw)
    beside = (slice(None), slice(None), slice(8, -8), slice(32, 36))  # background next to the edge
    assert float(plain[beside].min()) < 0.7  # blurred against the hole left by the occluder
    # The fill reaches the radius holding 0.999 of the PSF's energy (the seed's rule), so at
    # most the last 0.001 of it still sees the hole: the exact disk's rim puts 1.6e-4 there.
    assert float((filled[beside] - 0.8).abs().max()) < 0.8 * (1 - 0.999)
    assert torch.allclose(plain[..., :, :31], img[..., :, :31]) and torch.allclose(filled[..., :, :31], img[..., :, :31])


def test_seed_psfs_put_a_tilted_eye_in_one_cell_and_a_defocused_one_on_its_disk():
    pitch_arcmin = 2.0
    pitch_mrad = pitch_arcmin * math.pi / 180 / 60 * 1e3
    r = 2.0  # 4 mm pupil
    # Tilt c_1^1 = c moves every ray by 2c / r mrad along +x (PHYSICS.md): 3 pixels right.
    eye = Wavefront.from_zernike({(1, 1): 1.5 * pitch_mrad * r}, pupil_mm=2 * r)
    st = seed_psfs(eye, [0.0], pitch_arcmin, rays=5000)
    psf = st.psf[0, 0]
    c = psf.shape[-1] // 2
    assert float(psf[c, c + 3]) == 1.0
    # Pure defocus of 1 D: a uniform disk of diameter p D mrad; nearest cells keep the
    # mean square radius R^2 / 2 to within the cell's own variance (1/6 px^2).
    defocused = seed_psfs(Wavefront.from_refraction(0.0, pupil_mm=2 * r), [1.0], pitch_arcmin,
                          rays=200_000).psf[0, 0]
    n = defocused.shape[-1]
    yy, xx = torch.meshgrid(torch.arange(n) - n // 2, torch.arange(n) - n // 2, indexing="ij")
    radius_px = 2 * r * 1.0 / pitch_mrad / 2
    r2 = float((defocused * (xx ** 2 + yy ** 2)).sum())
    assert abs(r2 - radius_px ** 2 / 2 - 1 / 6) < 0.02 * radius_px ** 2
    assert float(defocused[(xx ** 2 + yy ** 2).sqrt() > radius_px + 0.75].sum()) == 0.0
    assert abs(float((defocused * xx).sum())) < 0.02 and abs(float((defocused * yy).sum())) < 0.02


def test_seed_exact_baseline_on_one_depth_is_one_convolution_with_its_histograms():
    eye = Wavefront.from_zernike({(2, 2): 0.2, (3, 1): 0.2}, pupil_mm=4.0)
    g = torch.Generator().manual_seed(0)
    img = torch.rand(1, 1, 40, 48, generator=g, dtype=torch.float64)
    depth = torch.full((1, 1, 40, 48), 2.0, dtype=torch.float64)
    out = seed_layers(img, depth, eye, fov_deg=FOV, layer_spacing=0.25, rays=40_000, splat="nearest")
    psf = seed_psfs(eye, [0.5], pixel_arcmin_for(FOV, 48), rays=40_000).psf[0, 0]
    k = psf.shape[-1]
    want = F.conv2d(F.pad(img, (k // 2,) * 4, mode="reflect"), psf.flip(-1, -2)[None, None])
    assert torch.allclose(out, want, atol=1e-10)
