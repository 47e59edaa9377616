"""Reading a YAML file with a clear error: the caller's error type, naming the file and the cause."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml


def read_yaml(path: str | os.PathLike, error_type: type[Exception], what: str) -> Any:
    """Parse a UTF-8 YAML file.

    Args:
        path: The file.
        error_type: Exception raised on failure (the caller's, e.g. ``SceneError``).
        what: How messages name the file, with its path, e.g. ``f'scene file {path}'``.

    Returns:
        The document (None for an empty file).

    Raises:
        error_type: ``cannot read <what>: <reason>`` (missing, unreadable or not
            UTF-8) or ``<what> is not valid YAML: <parser message>``.
    """
    try:
        text = Path(path).read_text(encoding='utf-8')
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        raise error_type(f'cannot read {what}: {reason}') from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise error_type(f'{what} is not valid YAML: {exc}') from exc


def read_yaml_mapping(path: str | os.PathLike, error_type: type[Exception], what: str,
                      expected: str = 'a YAML mapping') -> dict:
    """Parse a UTF-8 YAML file whose document must be a mapping.

    Args:
        path: The file.
        error_type: Exception raised on failure (the caller's).
        what: How messages name the file, with its path, e.g. ``f'groove file {path}'``.
        expected: What the document must be, for the message, e.g. ``'a mapping of a, b'``.

    Returns:
        The mapping.

    Raises:
        error_type: As :func:`read_yaml`, or ``<what> must be <expected>``.
    """
    data = read_yaml(path, error_type, what)
    if not isinstance(data, dict):
        raise error_type(f'{what} must be {expected}')
    return data
