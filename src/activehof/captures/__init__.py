"""Real posed captures: format readers, alignment to the project's frame, masks, visual hull.

>>> from activehof.captures import import_capture
>>> import_capture("temple", "middlebury", "T")  # -> T/views.npz, capture.json, figures
"""

from activehof.captures.formats import (
    FORMATS,
    CaptureError,
    FormatSpec,
    RawCapture,
    read_capture,
    register_format,
)
from activehof.captures.importer import import_capture
from activehof.captures.plausibility import ImplausibleCaptureError

__all__ = ["FORMATS", "CaptureError", "FormatSpec", "ImplausibleCaptureError", "RawCapture",
           "import_capture", "read_capture", "register_format"]
