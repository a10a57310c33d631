"""render_planes_reference: the layered ground truth against closed forms.

One plane is one convolution with the PSF (vrtorch's ray PSF of independent
rays, within the reference's stated noise, orientation included; a pure
tilt and a defocus disk exactly); a sharp plane over a blurred one is the
near plane over the blurred far plane; opaque planes hide what is behind
(and the 'determined' mask says where hidden content matters); flat fields
and energy are conserved; the error falls with the sample count at the
stratified rate."""
import math

import pytest
import torch
import torch.nn.functional as F

from vrtorch import ThinLens, Wavefront, psf_stack
from vrtorch.errors import ArgumentError, ShapeError
from vrtorch.rendering.planes import render_planes_reference
from vrtorch.scenes.layered import Plane
from vrtorch.scenes.textures import pink_noise

H, W, M = 40, 56, 20  # frame and texture margin, pixels
FOV = 4.0  # degrees over W: 4.3 arcmin (1.25 mrad) per pixel


def texture(C=1, seed=0, dtype=torch.float64, h=H + 2 * M, w=W + 2 * M):
    """A positive 1/f texture with detail down to the pixel, (C, h, w)."""
    g = torch.Generator().manual_seed(seed)
    return torch.stack([0.5 + 0.15 * pink_noise(h, w, g) for _ in range(C)]).to(dtype)


def convolve_frame(tex, psf):
    """True convolution of a (C, H + 2M, W + 2M) texture with a (C or 1, k, k)
    PSF, on the frame (the texture's margin supplies the real surround)."""
    C = tex.shape[0]
    k = psf.shape[-1]
    r = k // 2
    crop = tex[:, M - r:M + H + r, M - r:M + W + r]
    weight = psf.flip(-1, -2).expand(C, k, k)[:, None].to(tex.dtype)
    return F.conv2d(crop[None], weight, groups=C)[0]


def pitch_mrad():
    return 2 * math.tan(math.radians(FOV) / 2) / W * 1e3


def coma_eye():
    """Asymmetric: defocus, oblique astigmatism, coma and trefoil (4 mm)."""
    return Wavefront.from_zernike({(2, 0): 0.4, (2, -2): 0.25, (3, 1): 0.2, (3, -3): 0.12},
                                  pupil_mm=4.0)


@pytest.mark.parametrize("optics,stiles_crawford", [("eye", False), ("eye", True), ("camera", False)])
def test_one_plane_is_one_convolution_with_the_ray_psf(optics, stiles_crawford):
    """Orientation pinned: the truth's shift direction against psf_stack's ray
    histogram (u = +grad W_eff, columns right, rows down for -y). The
    difference is within the reported noise; the PSF rotated by 180 degrees
    or transposed is > 30 noise levels off."""
    if optics == "eye":
        lens, distance, accommodation = coma_eye(), 1.0, 0.5
    else:  # 50 mm f/8, focused at 1 m, plane at 2 m: a disk of 3.1 mrad (2.5 px)
        lens, distance, accommodation = ThinLens(50.0, 8.0, focus_m=1.0), 2.0, 0.0
    tex = texture()
    ref = render_planes_reference([Plane(distance, tex)], lens, fov_deg=FOV, width=W, height=H,
                                  accommodation=accommodation, samples=4096, replicates=8, seed=1,
                                  stiles_crawford=stiles_crawford)
    pixel_arcmin = ref.pixel_arcmin
    stack = psf_stack(lens, [1 / distance], pixel_arcmin, accommodation=accommodation,
                      rays=1_000_000, stiles_crawford=stiles_crawford)
    psf = stack.psf[0]
    noise = ref.noise_rms
    assert 1e-5 < noise < 1e-3

    def rms(x):
        return float(x.square().mean().sqrt())

    assert rms(ref.image[0] - convolve_frame(tex, psf)) < 2.0 * noise
    if optics == "eye":
        assert rms(ref.image[0] - convolve_frame(tex, psf.flip(-1, -2))) > 30 * noise
        assert rms(ref.image[0] - convolve_frame(tex, psf.transpose(-1, -2))) > 30 * noise


@pytest.mark.slow
def test_rgb_plane_matches_the_rgb_psf_with_chromatic_defocus():
    """Per-wavelength chromatic defocus with psf_stack's channel weights: each
    channel is the convolution with that channel's PSF (blue focuses nearer)."""
    eye = Wavefront.from_zernike({(2, 0): 0.3, (3, 1): 0.1}, pupil_mm=4.0)
    tex = texture(C=3)
    ref = render_planes_reference([Plane(0.5, tex)], eye, fov_deg=FOV, width=W, height=H,
                                  accommodation=1.0, samples=8192, seed=2)
    stack = psf_stack(eye, [2.0], ref.pixel_arcmin, accommodation=1.0, rays=1_600_000,
                      channels="rgb")
    want = convolve_frame(tex, stack.psf[0])
    err = (ref.image[0] - want).square().mean((-2, -1)).sqrt()
    noise = ref.noise[0].square().mean((-2, -1)).sqrt()
    assert bool((err < 2.5 * noise).all()), (err, noise)
    mono = convolve_frame(tex, psf_stack(eye, [2.0], ref.pixel_arcmin, accommodation=1.0,
                                         rays=400_000).psf[0])
    assert float((ref.image[0, 2] - mono[2]).square().mean().sqrt()) > 10 * float(noise[2])


def test_tilt_moves_the_image_by_two_c_over_r(device):
    """c_1^1 = c µm moves the image by +2c/r mrad along +x (right), c_1^-1 along
    +y (up, rows decrease): exact integer shifts, no noise, on every device."""
    r = 2.0  # 4 mm pupil
    c_x = 3 * pitch_mrad() * r / 2  # 3 pixels right
    c_y = 2 * pitch_mrad() * r / 2  # 2 pixels up
    eye = Wavefront.from_zernike({(1, 1): c_x, (1, -1): c_y}, pupil_mm=4.0)
    tex = texture().to(device)
    ref = render_planes_reference([Plane(math.inf, tex)], eye, fov_deg=FOV, width=W, height=H,
                                  samples=256)
    want = tex[:, M + 2:M + 2 + H, M - 3:M - 3 + W]
    assert ref.image.device == tex.device
    assert torch.allclose(ref.image[0], want, atol=1e-10)
    assert ref.noise_max < 1e-10


def disk_tent_kernel(radius_px: float) -> torch.Tensor:
    """Exact PSF of a uniform disk of ``radius_px`` with every ray splatted
    bilinearly (tent weights), by 1-D quadrature of a closed-form inner
    integral: K[a, b] = (1 / pi R^2) int_disk tent(a - y) tent(b - x)."""
    R = radius_px
    n = math.ceil(R) + 1
    phi = torch.linspace(-math.pi / 2, math.pi / 2, 40001, dtype=torch.float64)
    x, c = R * torch.sin(phi), R * torch.cos(phi)
    dx = R * torch.cos(phi) * (phi[1] - phi[0])

    def tent_cdf(z):  # integral of the tent from -inf to z
        return torch.where(z <= -1, 0.0, torch.where(z <= 0, (z + 1) ** 2 / 2,
                                                      torch.where(z <= 1, 1 - (1 - z) ** 2 / 2, 1.0)))

    offs = torch.arange(-n, n + 1, dtype=torch.float64)
    inner = tent_cdf(offs[:, None] + c) - tent_cdf(offs[:, None] - c)  # (rows a, phi)
    tent_x = (1 - (offs[:, None] - x).abs()).clamp_min(0)  # (cols b, phi)
    w = dx.clone()
    w[0] /= 2
    w[-1] /= 2
    return torch.einsum("ap,bp,p->ab", inner, tent_x, w) / (math.pi * R * R)


def test_defocus_disk_converges_at_the_stratified_rate():
    """Pure defocus: the exact limit is the convolution with the disk (x) tent
    kernel. Jittered stratified sampling of a Lipschitz integrand converges as
    1/N (plain Monte Carlo: 1/sqrt(N)); the fitted slope must be below -0.8,
    and the reported noise must track the actual error."""
    eye = Wavefront.from_refraction(0.0, pupil_mm=4.0)
    D = 2 * 4.3 * pitch_mrad() / 4.0  # blur radius 4.3 px
    kernel = disk_tent_kernel(4.3)
    assert float(kernel.sum()) == pytest.approx(1.0, abs=1e-9)
    tex = texture(seed=3)
    want = convolve_frame(tex, kernel[None])
    counts = [64, 256, 1024, 4096]
    errors, ratios = [], []
    for n in counts:
        ref = render_planes_reference([Plane(1 / D, tex)], eye, fov_deg=FOV, width=W, height=H,
                                      samples=n, seed=4)
        err = float((ref.image[0] - want).square().mean().sqrt())
        errors.append(err)
        ratios.append(err / ref.noise_rms)
    logs = torch.tensor([[math.log(n), 1.0] for n in counts], dtype=torch.float64)
    slope = float(torch.linalg.lstsq(logs, torch.tensor(errors, dtype=torch.float64).log()[:, None])
                  .solution[0, 0])
    assert slope < -0.8, (errors, slope)
    assert all(0.4 < q < 2.5 for q in ratios), ratios


def test_sharp_near_plane_over_blurred_far_plane():
    """Near plane in focus (no aberration but defocus, so its rays do not move):
    the image is alpha_near near + (1 - alpha_near) (far plane alone), exactly,
    with the same pupil samples; where the near plane is opaque it is the near
    plane itself. The order the planes are given in does not matter."""
    eye = Wavefront.from_refraction(0.0, pupil_mm=4.0)
    far = Plane(2.0, texture(seed=5))
    alpha = torch.zeros(H + 2 * M, W + 2 * M, dtype=torch.float64)
    alpha[:, M + 20:M + 36] = 1.0
    alpha[M + 10:M + 14, :] = 0.5  # a soft band too
    near = Plane(0.5, texture(seed=6) * 1.5, alpha)
    kw = dict(fov_deg=FOV, width=W, height=H, accommodation=2.0, samples=1024, seed=7)
    both = render_planes_reference([near, far], eye, **kw)
    alone = render_planes_reference([far], eye, **kw)
    a = alpha[M:M + H, M:M + W]
    want = a * near.colour[:, M:M + H, M:M + W] + (1 - a) * alone.image[0]
    assert torch.allclose(both.image[0], want, atol=1e-12)
    opaque = a == 1
    assert torch.allclose(both.image[0][:, opaque], near.colour[:, M:M + H, M:M + W][:, opaque],
                          atol=1e-12)
    swapped = render_planes_reference([far, near], eye, **kw)
    assert torch.allclose(swapped.image, both.image, atol=1e-15)
    assert float((both.image[0] - alone.image[0])[:, ~opaque].abs().max()) > 0.05  # the far plane shows


def test_opaque_plane_hides_what_is_behind_and_determined_pixels_ignore_hidden_content():
    """Behind an opaque plane covering everything, nothing matters. With a
    partial occluder, changing the far plane only where the pinhole view cannot
    see it (behind the occluder, outside the frame) changes no determined
    pixel, and does change undetermined ones."""
    eye = coma_eye()
    kw = dict(fov_deg=FOV, width=W, height=H, accommodation=0.0, samples=1024, seed=8)
    wall = Plane(0.8, texture(seed=9))
    far_a, far_b = Plane(4.0, texture(seed=10)), Plane(4.0, texture(seed=11))
    assert torch.equal(render_planes_reference([wall, far_a], eye, **kw).image,
                       render_planes_reference([wall, far_b], eye, **kw).image)

    alpha = torch.zeros(H + 2 * M, W + 2 * M, dtype=torch.float64)
    alpha[M + 8:M + 30, M + 10:M + 30] = 1.0
    occluder = Plane(0.5, texture(seed=12), alpha)
    hidden = torch.ones_like(alpha, dtype=torch.bool)
    hidden[M:M + H, M:M + W] = alpha[M:M + H, M:M + W] > 0
    changed = Plane(4.0, torch.where(hidden, texture(seed=13), far_a.colour))
    one = render_planes_reference([occluder, far_a], eye, **kw)
    two = render_planes_reference([occluder, changed], eye, **kw)
    diff = (one.image - two.image).abs().amax(1, keepdim=True)
    det = one.determined
    assert torch.equal(det, two.determined)
    assert float(diff[det].max()) < 1e-12
    assert float(diff[~det].max()) > 0.01
    assert 0.2 < float(det.float().mean()) < 0.9
    assert bool(one.in_frame[det].all()) and not bool(one.in_frame.all())


def test_flat_field_and_energy_are_conserved():
    """Planes all of one colour with any alphas over an opaque far plane give
    that colour everywhere; a bright patch well inside the frame keeps its
    total energy (the truth has no borders to lose light at)."""
    eye = coma_eye()
    kw = dict(fov_deg=FOV, width=W, height=H, accommodation=0.2, samples=256, seed=14)
    flat = torch.full((1, H + 2 * M, W + 2 * M), 0.6, dtype=torch.float64)
    alpha = torch.rand(H + 2 * M, W + 2 * M, generator=torch.Generator().manual_seed(15),
                       dtype=torch.float64)
    planes = [Plane(0.4, flat, alpha), Plane(0.7, flat, 1 - alpha), Plane(3.0, flat)]
    ref = render_planes_reference(planes, eye, **kw)
    assert torch.allclose(ref.image, torch.full_like(ref.image, 0.6), atol=1e-12)
    assert torch.allclose(ref.coverage.sum(1), torch.ones(1, H, W, dtype=torch.float64), atol=1e-12)
    patch = torch.zeros_like(flat)
    patch[:, M + 14:M + 26, M + 20:M + 36] = 2.0
    ref = render_planes_reference([Plane(1.0, patch)], eye, **kw)
    assert float(ref.image.sum()) == pytest.approx(float(patch.sum()), rel=1e-12)
    assert float((ref.image[0] - patch[:, M:M + H, M:M + W]).abs().max()) > 0.3  # and blurred


def test_noise_is_honest_and_results_are_deterministic_for_a_seed():
    eye = coma_eye()
    tex = texture(seed=16)
    kw = dict(fov_deg=FOV, width=W, height=H, accommodation=0.5, samples=1024)
    a = render_planes_reference([Plane(1.0, tex)], eye, seed=1, **kw)
    b = render_planes_reference([Plane(1.0, tex)], eye, seed=1, **kw)
    c = render_planes_reference([Plane(1.0, tex)], eye, seed=2, **kw)
    assert torch.equal(a.image, b.image) and torch.equal(a.noise, b.noise)
    spread = float((a.image - c.image).square().mean().sqrt())
    assert 0.5 < spread / (math.sqrt(2) * a.noise_rms) < 2.0  # two runs differ by about sqrt(2) SE
    assert a.samples == 1024 and a.replicates == 4


@pytest.mark.parametrize("C", [1, 3])  # mono, and rgb: 16 wavelength groups weighted in float32
def test_float32_close_to_float64(C):
    eye = coma_eye()
    kw = dict(fov_deg=FOV, width=W, height=H, accommodation=0.5, samples=256, seed=3)
    a = render_planes_reference([Plane(1.0, texture(C))], eye, **kw)
    b = render_planes_reference([Plane(1.0, texture(C, dtype=torch.float32))], eye, **kw)
    assert b.image.dtype == torch.float32
    assert float((a.image - b.image.double()).abs().max()) < 1e-4


def test_pinhole_view_and_depth_map():
    """The pinhole view is the unshifted composite; the depth map the nearest
    opaque plane (with soft alpha, the largest visible weight; ties to the
    nearer plane), inf where nothing covers a pixel."""
    tex = texture()
    a_near = torch.zeros(H + 2 * M, W + 2 * M, dtype=torch.float64)
    a_near[:, :M + 20] = 1.0
    a_near[:, M + 20:M + 24] = 0.5
    a_mid = torch.zeros_like(a_near)
    a_mid[:M + 30] = 1.0
    planes = [Plane(3.0, tex * 0.5, a_mid), Plane(0.5, tex, a_near)]
    ref = render_planes_reference(planes, Wavefront.from_refraction(-1.0, pupil_mm=3.0),
                                  fov_deg=FOV, width=W, height=H, samples=64)
    d = ref.depth_m[0, 0]
    assert bool((d[:, :20] == 0.5).all()) and bool((d[:, 20:24] == 0.5).all())  # tie: nearer
    assert bool((d[:30, 24:] == 3.0).all()) and bool(torch.isinf(d[30:, 24:]).all())
    a = a_near[M:M + H, M:M + W]
    want = a * tex[:, M:M + H, M:M + W] + (1 - a) * a_mid[M:M + H, M:M + W] * 0.5 * tex[:, M:M + H, M:M + W]
    assert torch.allclose(ref.pinhole[0], want, atol=1e-15)


def test_bad_inputs_are_clear_errors():
    eye = coma_eye()
    tex = texture()
    kw = dict(fov_deg=FOV, width=W, height=H)
    with pytest.raises(ArgumentError, match=r"margin is 20 px .* at least \d+ px"):
        render_planes_reference([Plane(0.05, tex)], eye, **kw)  # 20 D: shifts beyond 30 px
    with pytest.raises(ArgumentError, match="replicates: expected an integer >= 2"):
        render_planes_reference([Plane(1.0, tex)], eye, replicates=1, **kw)
    with pytest.raises(ShapeError, match="channels='rgb'"):
        render_planes_reference([Plane(1.0, tex)], eye, channels="rgb", **kw)
    with pytest.raises(ShapeError, match=r"planes\[1\].colour"):
        render_planes_reference([Plane(1.0, tex), Plane(2.0, tex[:, 1:])], eye, **kw)
    with pytest.raises(ArgumentError, match="planes: expected at least one Plane"):
        render_planes_reference([], eye, **kw)
    with pytest.raises(ArgumentError, match="distance_m: expected a distance > 0"):
        Plane(0.0, tex)
    with pytest.raises(ArgumentError, match=r"alpha: expected values in \[0, 1\]"):
        Plane(1.0, tex, torch.full(tex.shape[-2:], 1.5, dtype=torch.float64))
    with pytest.raises(ArgumentError, match="channels: expected one of"):
        render_planes_reference([Plane(1.0, tex)], eye, channels="grey", **kw)


def test_argument_ranges_are_exact_and_named():
    """fov_deg in (0, 179] degrees, accommodation in [0, 30] D, samples >= 1:
    each bound accepted exactly at its edge, refused just past it with the
    message naming the argument, range and unit."""
    eye, tex = coma_eye(), texture()
    kw = dict(width=W, height=H, samples=2, replicates=2)
    ok = [dict(fov_deg=179.0), dict(fov_deg=FOV, samples=1),
          dict(fov_deg=FOV, accommodation=30.0, planes=[Plane(1 / 30, tex)])]  # in focus at 30 D
    bad = [(dict(fov_deg=0.0), "fov_deg: expected a value in (0, 179] degrees, got 0.0"),
           (dict(fov_deg=179.01), "fov_deg: expected a value in (0, 179] degrees, got 179.01"),
           (dict(fov_deg=FOV, accommodation=-1e-9), "accommodation: expected a value in [0, 30] D, got -1e-09"),
           (dict(fov_deg=FOV, accommodation=30.01), "accommodation: expected a value in [0, 30] D, got 30.01"),
           (dict(fov_deg=FOV, samples=0), "samples: expected an integer >= 1, got 0")]
    for args in ok:
        planes = args.pop("planes", [Plane(1.0, tex)])
        assert render_planes_reference(planes, eye, **{**kw, **args}).image.shape == (1, 1, H, W)
    for args, message in bad:
        with pytest.raises(ArgumentError) as info:
            render_planes_reference([Plane(1.0, tex)], eye, **{**kw, **args})
        assert str(info.value) == message


def test_defaults_pupil_chunks_and_what_the_reference_reports():
    """Defaults are 4096 samples at seed 0; ``pupil_mm`` rescales the eye; chunking
    the rays changes nothing but rounding; the largest shift lies just inside the
    defocus rim p D / 2; the masks mark what they say at known pixels."""
    tex = texture()
    kw = dict(fov_deg=FOV, width=W, height=H)
    eye6 = Wavefront.from_zernike({(2, 0): 0.5, (3, 1): 0.2}, pupil_mm=6.0)
    assert torch.equal(render_planes_reference([Plane(1.0, tex)], eye6, pupil_mm=4.0, samples=64, **kw).image,
                       render_planes_reference([Plane(1.0, tex)], eye6.rescale(4.0), samples=64, **kw).image)
    flat = Wavefront.from_zernike({}, pupil_mm=4.0)
    d = render_planes_reference([Plane(1.0, tex)], flat, **kw)
    assert d.samples == 4096
    assert torch.equal(d.image, render_planes_reference([Plane(1.0, tex)], flat, samples=4096, seed=0, **kw).image)
    rim = 1.0 * 2.0 / pitch_mrad()  # 1 D over a 2 mm pupil radius, in pixels
    assert 0.95 * rim < d.max_shift_px <= rim

    m = 12  # a texture margin other than the frame's half height
    alpha = torch.zeros(H + 2 * m, W + 2 * m, dtype=torch.float64)
    alpha[m + 8:m + 30, m + 10:m + 30] = 1.0  # frame rows 8-29, columns 10-29
    planes = [Plane(0.5, texture(seed=12, h=H + 2 * m, w=W + 2 * m), alpha),
              Plane(4.0, texture(seed=10, h=H + 2 * m, w=W + 2 * m))]
    kw.update(samples=256, seed=8)
    ref = render_planes_reference(planes, coma_eye(), **kw)
    assert ref.max_shift_px < 4  # the occluder's blur reaches under 4 px
    det, in_frame, mixed = ref.determined[0, 0], ref.in_frame[0, 0], ref.mixed[0, 0]
    assert bool(det[19, 20]) and not bool(mixed[19, 20])  # inside the occluder: only it is seen
    assert bool(mixed[19, 10])  # on its left edge both planes are
    assert bool(in_frame[4:-4, 4:-4].all()) and not bool(in_frame[H - 1, W - 1])  # corners sample outside
    assert not bool(mixed[H - 1, W - 1]) and not bool(mixed[2, 45])
    chunked = render_planes_reference(planes, coma_eye(), chunk_elements=1, **kw)
    assert float((chunked.image - ref.image).abs().max()) < 1e-12


def test_stiles_crawford_spot_moment_and_exact_sums_whatever_the_sample_count():
    """A point on a plane 4 D out of focus through a flat 6 mm pupil images to the
    pupil, scaled: its second moment is E[r^2] (4 D / pitch)^2 plus the bilinear
    texel's 2 x 1/6 px^2, with E[r^2] = R^2 / 2 unweighted and, with the
    Stiles-Crawford weight 10^(-rho r^2) (rho = 0.041 mm^-2, a = rho ln 10),
    1 / a - R^2 e^(-a R^2) / (1 - e^(-a R^2)). A flat field stays flat to
    rounding in float64 with Stiles-Crawford weights (whose sums are not exact in
    float32); the RGB truth reports the samples asked for."""
    kw = dict(fov_deg=FOV, width=W, height=H)
    point = torch.zeros(1, H + 2 * M, W + 2 * M, dtype=torch.float64)
    point[0, M + H // 2, M + W // 2] = 1.0
    R, a = 3.0, 0.041 * math.log(10)
    px_per_mm = 4.0 / pitch_mrad()  # 4 D of defocus: 4 mrad of ray angle per mm of pupil radius
    want = {False: R * R / 2, True: 1 / a - R * R * math.exp(-a * R * R) / (1 - math.exp(-a * R * R))}
    yy, xx = torch.meshgrid(torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64),
                            indexing="ij")
    for sc, e_r2 in want.items():
        img = render_planes_reference([Plane(0.25, point)], Wavefront.from_zernike({}, pupil_mm=6.0),
                                      samples=4096, stiles_crawford=sc, **kw).image[0, 0]
        cy, cx = float((img * yy).sum()), float((img * xx).sum())
        m2 = float((img * ((yy - cy) ** 2 + (xx - cx) ** 2)).sum())
        assert m2 - 1 / 3 == pytest.approx(e_r2 * px_per_mm ** 2, rel=5e-3)
    field = render_planes_reference([Plane(1.0, torch.full_like(point, 0.6))], coma_eye(), samples=300,
                                    stiles_crawford=True, **kw)
    torch.testing.assert_close(field.image, torch.full_like(field.image, 0.6), rtol=0, atol=1e-12)
    rgb = render_planes_reference([Plane(1.0, texture(C=3))], coma_eye(), samples=64, channels="rgb", **kw)
    assert rgb.samples == 64 and rgb.image.shape == (1, 3, H, W)
