"""colour-science, imported once, quietly, and tidied up at exit.

colour warns at import when optional packages are missing and keeps module-level
OpenImageIO objects alive; with torch loaded, nanobind then reports them as
leaks when the interpreter exits. Dropping those references at exit keeps the
command line's output clean.
"""
from __future__ import annotations

import atexit
import sys
import warnings


def import_colour():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import colour
        import colour.colorimetry  # noqa: F401  (spectral data used by vrtorch.optics.chromatic)
    return colour


@atexit.register
def _release_openimageio_objects() -> None:
    module = sys.modules.get("colour.io.image")
    if module is None:
        return
    for name in ("DOUBLE", "FLOAT", "HALF", "UINT8", "UINT16", "ImageSpec"):
        module.__dict__.pop(name, None)
    mapping = getattr(module, "MAPPING_BIT_DEPTH", None)
    if mapping is not None:
        mapping.clear()
