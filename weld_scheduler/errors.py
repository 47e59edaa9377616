"""Errors of the multi-pass planner; all subclass :class:`weld_core.errors.WeldError`."""

from weld_core.errors import ConfigError, WeldError


class ScheduleError(WeldError):
    """No valid schedule can be planned for the groove and procedure."""


class ProcedureError(ConfigError):
    """The welding procedure (WPS) file or data is invalid; the message names the field."""


class ProcedureLimitError(ScheduleError):
    """A pass or the groove breaks a limit the procedure qualifies; the schedule is refused."""


class GrooveOutOfRangeError(ProcedureLimitError):
    """The groove's geometry is outside the range the procedure qualifies."""


class CostWeightsError(ConfigError):
    """Cost weights are negative, not finite, or do not sum to 1."""


class GrooveFileError(ConfigError):
    """A GROOVE.yaml file is missing, unreadable, or lacks a key."""
