"""Output files that are never half-written: atomic replacement and strict JSON.

A file is written to a temporary name in its own folder and renamed into place, so a
reader sees the old file or the whole new one, and a failed write leaves neither a
partial file nor the temporary one. A temporary name is hidden and carries the writer's
process id (``.NAME.PID.*``): one left by a process that was killed (SIGKILL) is removed
by the next write of the same file. Files honour the umask (``mkstemp`` alone makes
0600). JSON is strict: a missing or non-finite number is ``null``, never ``NaN``.
"""
from __future__ import annotations

import glob
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np


def current_umask() -> int:
    """The process's umask (read by setting it and putting it back)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def temporary_prefix(path: Path) -> str:
    """The hidden prefix of this process's temporary files for ``path``: ``.NAME.PID.``"""
    return f".{path.name}.{os.getpid()}."


def remove_stale_temporaries(path: Path) -> None:
    """Delete the temporary files of ``path`` whose writer is gone (killed, or the machine
    stopped): a live writer's are kept."""
    path = Path(path)
    for candidate in path.parent.glob(f".{glob.escape(path.name)}.*"):
        pid = candidate.name[len(path.name) + 2:].split(".", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
            candidate.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:          # another user's process
        return True
    return True


def replace_atomically(path: Path, write) -> None:
    """``write(temporary_path)``, then rename the temporary file onto ``path``. An error
    names ``path``; the temporary file never outlives the call."""
    path = Path(path)
    remove_stale_temporaries(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=temporary_prefix(path), suffix=path.suffix)
    os.close(fd)
    try:
        os.chmod(tmp, 0o666 & ~current_umask())
        write(tmp)
        os.replace(tmp, path)
    except OSError as problem:       # name the file the user asked for, not the temporary one
        if problem.filename in (None, tmp):
            problem.filename = str(path)
        raise
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def strict(value):
    """``value`` with NumPy types as Python ones and non-finite floats as None."""
    if isinstance(value, dict):
        return {k: strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict(v) for v in value]
    if isinstance(value, np.ndarray):
        return strict(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path: Path, payload) -> None:
    """``payload`` as strict, indented JSON, atomically."""
    text = json.dumps(strict(payload), indent=1, allow_nan=False)

    def write(tmp):
        with open(tmp, "w") as f:
            f.write(text)
    replace_atomically(path, write)


def cache_dir() -> Path:
    """``$SMAMUSCLE_CACHE``, default ``~/.cache/smamuscle`` (also when it is empty or blank):
    the calibrations and the compiled wire step."""
    folder = os.environ.get("SMAMUSCLE_CACHE", "").strip()
    return Path(folder) if folder else Path.home() / ".cache" / "smamuscle"
