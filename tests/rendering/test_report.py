"""A render's printed report, line by line, against text written out by hand."""
from types import SimpleNamespace

from vrtorch.rendering.report import LayerReport, RenderReport


def report(**kw):
    plan = SimpleNamespace(shape=(2, 3, 48, 64), pixel_arcmin=9.375, spacing=0.25, accommodation=1.5,
                           empty=(3, 4), occlusion=(True, False))
    layers = [LayerReport(5, 3.0, 10.0, 5, "direct", 0.002),
              LayerReport(2, 2.0, 1234.4, 15, "fft", 0.0125),
              LayerReport(1, 0.25, 99.6, 129, "fft/2", 1.25),
              LayerReport(0, 0.0, 5000.0, 1, "copy", 0.0)]
    return RenderReport(plan, layers=layers, psf_seconds=2.5, psf_slices=(3, 1), layer_seconds=1.5,
                        convolve_seconds=3.5, composite_seconds=4.5, total_seconds=12.5,
                        notes=["coverage fell to 0.950 somewhere and was normalised"], **kw)


def test_report_prints_every_layer_and_stage():
    assert str(report()).splitlines() == [
        "render 2 x 64x48 px at 9.375 arcmin/px, layers every 0.25 D, accommodation 1.5 D",
        " proximity D  distance m     pixels   PSF     path       ms",
        "      3.0000       0.333         10     5   direct      2.0",
        "      2.0000         0.5       1234    15      fft     12.5",
        "      0.2500           4        100   129    fft/2   1250.0",
        "      0.0000         inf       5000     1     copy      0.0",
        "layers: 4 (1 fft, 1 fft on a coarser grid, 1 direct, 1 copy); PSFs 2500 ms (3 of 4 slices "
        "cached), layering 1500 ms, convolution 3500 ms, compositing 4500 ms, total 12500 ms",
        "skipped: 2 empty layers never built; no occlusion work in 1 of 2 images (no depth jumps)",
        "note: coverage fell to 0.950 somewhere and was normalised",
    ]


def test_report_headline_numbers_come_from_the_plan():
    r = report()
    assert r.image_size == (48, 64) and r.batch == 2 and r.pixel_arcmin == 9.375
    assert r.spacing == 0.25 and r.accommodation == 1.5
    assert (r.count("fft"), r.count("fft/2"), r.count("direct"), r.count("copy"), r.count("x")) == (1, 1, 1, 1, 0)


def test_report_without_cache_hits_or_skipped_work_says_neither():
    r = report()
    r.psf_slices = (0, 4)
    r.plan.empty, r.plan.occlusion = (), (True, True)
    r.notes = []
    r.layers[-1].proximity = 1e-9  # as good as infinity
    lines = str(r).splitlines()
    assert len(lines) == 7 and "PSFs 2500 ms, layering" in lines[-1]
    assert lines[5] == "      0.0000         inf       5000     1     copy      0.0"


def test_reference_report_prints_its_levels():
    r = RenderReport(None, total_seconds=1.5, reference={"levels": 12, "step_d": 0.0123456, "psf_size": 31})
    assert str(r) == "reference render: 12 proximity levels every 0.01235 D, PSFs 31 px, 1500 ms"
    assert str(RenderReport(None, total_seconds=0.0)) == \
        "reference render: None proximity levels every 0 D, PSFs None px, 0 ms"
