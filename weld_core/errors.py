"""Error types shared by the welding-cell packages.

Algorithms raise a subclass of :class:`WeldError`; nodes catch them at the
boundary, log them and report a status.
"""


class WeldError(Exception):
    """Base class of every error raised by the welding-cell algorithms."""


class GeometryError(WeldError, ValueError):
    """A geometric quantity is out of its valid range or inconsistent."""


class ConfigError(WeldError, ValueError):
    """A configuration file or parameter is invalid; the message names the field."""
