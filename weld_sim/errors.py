"""Errors of the simulated cell; all subclass :class:`weld_core.errors.WeldError`."""

from weld_core.errors import ConfigError, WeldError


class SimError(WeldError):
    """Base class of the simulator's errors."""


class SceneError(SimError, ConfigError):
    """A scene file or scene description is invalid; the message names the field."""


class CalibrationFileError(SimError, ConfigError):
    """A cell calibration file is missing, unreadable or invalid; the message names the field."""


class ArcRefusedError(SimError):
    """The welder refuses to strike an arc (wire not at the work, absurd parameters)."""


class DepositStateError(SimError, ValueError):
    """A deposit-state message cannot be decoded or does not match the scene."""
