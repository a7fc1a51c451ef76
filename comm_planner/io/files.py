"""Writing results: one atomic writer and one JSON encoding for every output of the package.

Every output (weights, results, summaries, READMEs, figures) goes through `atomic_write_text` /
`atomic_write_bytes` (figures through `save_figure`): a temporary file in the destination
folder, fsync, then os.replace, so a crash, an exception or a stop signal leaves the old file or
none, never half a file, and no temp file behind.

`json_default` is the `json.dumps(default=...)` hook for numpy arrays and scalars, tuples, sets
and paths; `json_ready` turns a record into plain JSON values (non-finite floats -> null, since
strict JSON has neither) so that it can be written with allow_nan=False.

`generated_section` / `emit_generated_section`: the sections of README.md and docs/ that a
command writes between two marker lines (calib.readme_results, nodes.interfaces).
"""
from __future__ import annotations

import errno
import json
import math
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from comm_planner.interrupts import PENDING_FILES


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write `data` to `path` atomically (temp file in the same folder, fsync, os.replace)."""
    p = Path(path)
    folder = p.parent if str(p.parent) else Path('.')
    fd, tmp = tempfile.mkstemp(prefix=f'.{p.name}.', suffix='.tmp', dir=folder)
    PENDING_FILES.add(tmp)   # a worker ended by a signal removes it (comm_planner/interrupts.py)
    try:
        with os.fdopen(fd, 'wb') as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)       # mkstemp makes 0600; weights and results are shared files
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    finally:
        PENDING_FILES.discard(tmp)
    return p


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write `text` (UTF-8) to `path` atomically; see `atomic_write_bytes`."""
    return atomic_write_bytes(path, text.encode('utf-8'))


def generated_section(text: str, begin: str, end: str) -> str:
    """The part of a document between its marker lines `begin` and `end`: a section a command
    generates ('' when either marker is missing)."""
    if begin not in text or end not in text:
        return ''
    return text.split(begin, 1)[1].split(end, 1)[0]


def emit_generated_section(path: Path, begin: str, end: str, section: str, write: bool) -> int:
    """What a generator command does with its section: print it, or (write) put it between the
    markers of `path`, atomically. Returns the exit status: 2, with a message, when `path` lacks
    the markers (they are added by hand, once, where the section belongs)."""
    if not write:
        sys.stdout.write(section)
        return 0
    doc = path.read_text()
    if begin not in doc or end not in doc:
        print(f'{path}: no generated section (the line {begin.strip()}); add the markers first.',
              file=sys.stderr)
        return 2
    head, rest = doc.split(begin, 1)
    atomic_write_text(path, head + begin + section + end + rest.split(end, 1)[1])
    return 0


def save_figure(fig: Any, path: str | Path, **kwargs: Any) -> Path:
    """A matplotlib figure written atomically (rendered in memory in the format of the file's
    suffix, then `atomic_write_bytes`); kwargs go to `fig.savefig` (dpi, ...)."""
    import io
    buf = io.BytesIO()
    fig.savefig(buf, format=Path(path).suffix.lstrip('.').lower() or 'png', **kwargs)
    return atomic_write_bytes(path, buf.getvalue())


def json_default(o: Any) -> Any:
    """json.dumps default= for numpy arrays and scalars, tuples, sets and paths."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, (tuple, set)):
        return list(o)
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f'not JSON serialisable: {type(o).__name__}')


def json_ready(v: Any) -> Any:
    """`v` as plain JSON values: numpy via `json_default`, inf / NaN -> None."""
    return _nulls_for_non_finite(json.loads(json.dumps(v, default=json_default)))


def _nulls_for_non_finite(v: Any) -> Any:
    """`v` (decoded JSON) with every float that is not finite replaced by None (null)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _nulls_for_non_finite(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_nulls_for_non_finite(x) for x in v]
    return v


def missing_text(path: Path, what: str = 'folder') -> str:
    """Why `path` cannot be read though named: 'no such folder', or, for a symbolic link that
    leads nowhere (a loop, a missing target; Path.exists() is False for both), what it is."""
    p = Path(path)
    if not p.is_symlink():
        return f'no such {what}'
    try:
        p.resolve(strict=True)
    except (RuntimeError, OSError) as exc:   # Python 3.11: RuntimeError for a loop
        if isinstance(exc, RuntimeError) or getattr(exc, 'errno', None) == errno.ELOOP:
            return 'is a symbolic link in a loop (it points, through links, back to itself)'
    return f'is a symbolic link to {os.readlink(p)}, which does not exist'
