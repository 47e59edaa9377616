"""The payload format of the joint QR codes, shared by the simulator and the localiser.

A person sticks one QR code on each joint; its text names the joint's place in
the welding sequence and, optionally, a name::

    weldjoint:<sequence>            e.g. ``weldjoint:2``
    weldjoint:<sequence>:<name>     e.g. ``weldjoint:1:plate_A``

A bare positive integer (``"3"``) is accepted too, since that is what a person
printing "joint 1, 2, 3" codes by hand would make. Names are 1-32 characters of
``[A-Za-z0-9_-]`` so that they can be used in frame names (``joint_<n>``).
"""

from __future__ import annotations

import re

from weld_core.errors import WeldError

PAYLOAD_PREFIX = 'weldjoint'
_NAME = re.compile(r'^[A-Za-z0-9_-]{1,32}$')
_FULL = re.compile(r'^weldjoint:(\d{1,4})(?::([A-Za-z0-9_-]{1,32}))?$')


class MarkerPayloadError(WeldError, ValueError):
    """A marker payload is not in the joint payload format."""


def format_joint_payload(sequence: int, name: str | None = None) -> str:
    """Text of a joint QR code.

    Args:
        sequence: Place in the welding sequence, 1..9999.
        name: Optional joint name, ``[A-Za-z0-9_-]{1,32}``.

    Raises:
        MarkerPayloadError: Sequence out of range or an invalid name.
    """
    if isinstance(sequence, bool) or not isinstance(sequence, int) or not 1 <= sequence <= 9999:
        raise MarkerPayloadError(f'sequence={sequence!r} must be an integer in 1..9999')
    if name is None or name == '':
        return f'{PAYLOAD_PREFIX}:{sequence}'
    if not _NAME.match(name):
        raise MarkerPayloadError(f'name={name!r} must be 1-32 characters of [A-Za-z0-9_-]')
    return f'{PAYLOAD_PREFIX}:{sequence}:{name}'


def parse_joint_payload(text: str) -> tuple[int, str | None]:
    """Sequence number and optional name of a joint QR code's text.

    Args:
        text: Decoded QR text.

    Returns:
        ``(sequence, name)``; name is None when absent.

    Raises:
        MarkerPayloadError: The text is not a joint payload.
    """
    stripped = text.strip() if isinstance(text, str) else ''
    if stripped.isdigit() and 1 <= int(stripped) <= 9999:
        return int(stripped), None
    match = _FULL.match(stripped)
    if not match or not 1 <= int(match.group(1)) <= 9999:
        raise MarkerPayloadError(
            f'payload {text!r} is not a joint payload (expected "weldjoint:<n>[:<name>]" '
            f'or a bare sequence number)')
    return int(match.group(1)), match.group(2)
