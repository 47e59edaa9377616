"""Frozen parameter dataclasses from plain dicts (YAML or ROS parameters), with clear errors."""

from __future__ import annotations

from dataclasses import MISSING, fields
from typing import Any, TypeVar

from weld_core.errors import ConfigError

T = TypeVar('T')


def dataclass_from_dict(cls: type[T], values: dict[str, Any], what: str) -> T:
    """Build a numeric parameter dataclass from a dict of its field names.

    Each value is converted to the type of the field's default (int or float).

    Args:
        cls: The dataclass.
        values: Field name -> value.
        what: What the parameters are, for messages (e.g. 'touch sensing').

    Raises:
        ConfigError: An unknown key, or a value the dataclass refuses.
    """
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ConfigError(f'unknown {what} parameter(s) {unknown}; known: {sorted(known)}')

    def convert(name: str, value: Any) -> Any:
        default = known[name].default
        return int(value) if default is not MISSING and type(default) is int else float(value)

    try:
        return cls(**{name: convert(name, value) for name, value in values.items()})
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'{what} parameters: {exc}') from exc
