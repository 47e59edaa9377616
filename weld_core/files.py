"""Atomic file writes: a file is either the old one or the whole new one, never half-written."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def _current_umask() -> int:
    # /proc reads it without the set-and-restore of os.umask, which races other threads
    try:
        for line in Path('/proc/self/status').read_text().splitlines():
            if line.startswith('Umask:'):
                return int(line.split()[1], 8)
    except OSError:
        pass
    return 0o022


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write text through a temporary file in the same folder, fsync and rename.

    Args:
        path: Target file; its folder is created if needed.
        text: The whole content (UTF-8).

    Returns:
        The path written.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=f'.{target.name}.', dir=target.parent)
    try:
        # mkstemp makes the file 0600; a report or schedule gets the usual umask mode
        os.fchmod(handle, 0o666 & ~_current_umask())
        with os.fdopen(handle, 'w', encoding='utf-8') as stream:
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, target)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise
    return target
