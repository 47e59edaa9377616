"""Errors of workpiece localisation, calibration and touch sensing.

Every error subclasses :class:`weld_core.errors.WeldError`; nodes catch them at
the boundary and report them as a status.
"""

from weld_core.errors import WeldError


class LocalizationError(WeldError):
    """Base class of the errors of this package."""


class ImageReadError(LocalizationError, OSError):
    """An image file is missing, unreadable or not an image."""


class NoMarkerError(LocalizationError):
    """No usable fiducial marker is in view."""


class DuplicateSequenceError(LocalizationError):
    """Two markers in one view carry the same sequence number."""


class ObliqueMarkerError(LocalizationError):
    """A marker is seen too obliquely for a trustworthy pose."""


class PayloadError(LocalizationError, ValueError):
    """A marker payload does not follow the joint payload format."""


class MarkerPoseError(LocalizationError):
    """The marker pose could not be solved (degenerate corners, no valid solution)."""


class CalibrationError(LocalizationError):
    """Camera or hand-eye calibration failed or its input is unusable."""


class DegenerateMotionError(CalibrationError):
    """The hand-eye motion set cannot determine the transform (too few poses, no rotation)."""


class PoseLookupError(LocalizationError):
    """No robot pose is known at the time an image was taken."""


class TouchSensingError(LocalizationError):
    """The touch-sensing search failed (maximum travel, touching at start)."""
