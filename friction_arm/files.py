"""
Output files written whole or not at all: atomic replacement, and JSON.

Every file the package writes (results, figures, model files) goes through
:func:`atomic_output`, so that a run that fails leaves no half-written file
and an earlier result in place.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile


class OutputError(RuntimeError):
    """An output file cannot be written where it was asked for (the message says why)."""


@contextlib.contextmanager
def atomic_output(path):
    """Yield a temporary path beside ``path``; it replaces ``path`` only if the block succeeds."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise OutputError(f'cannot write {path}: folder {folder} does not exist')
    fd, tmp = tempfile.mkstemp(dir=folder, prefix='.tmp-', suffix=os.path.splitext(path)[1])
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~umask)   # mkstemp's 0600 would hide the result from others
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _plain(value):
    """Convert numpy scalars and arrays to the Python numbers and lists JSON knows."""
    if hasattr(value, 'tolist'):
        return value.tolist()
    raise TypeError(f'{type(value).__name__} is not JSON serializable')


def write_json(path, data) -> None:
    """Write ``data`` as indented JSON to ``path``, atomically."""
    with atomic_output(path) as tmp, open(tmp, 'w') as stream:
        json.dump(data, stream, indent=2, allow_nan=False, default=_plain)
        stream.write('\n')
