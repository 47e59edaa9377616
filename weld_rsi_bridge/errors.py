"""Errors of the RSI bridge and of the simulated controller."""

from weld_core.errors import ConfigError, WeldError


class RsiConfigError(ConfigError):
    """An RSI_EthernetConfig.xml is unreadable or invalid; the message names the field."""


class MalformedDatagram(WeldError, ValueError):
    """A UDP datagram is not a valid <Rob> or <Sen> RSI document."""


class LimitError(WeldError, ValueError):
    """A command or a correction is outside the configured safety limits."""


class MoveRejected(LimitError):
    """A move command was refused before any motion; the message gives the reason."""
