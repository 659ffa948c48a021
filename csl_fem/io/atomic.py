"""Atomic file writes: a file is either its old complete version or its new complete version, never a mix.

Units: none (file I/O only). Used for every result file of csl-fem (CSV, NPZ, JSON, PNG, VTU/PVD, the
meso-structure, checkpoints; docs/reliability.md).

How: the content goes to a temporary name in the *same* directory (``.<name>.<random>.tmp<ext>``, keeping the
extension so that meshio / matplotlib / numpy pick the right format and add no suffix), is flushed and
``fsync``-ed, then ``os.replace``-d onto the final name (atomic on POSIX within one file system), and the
directory is fsync-ed. After a SIGKILL at any moment the final name holds the old file or the new one; at most a
hidden ``*.tmp*`` file is left behind (:func:`is_temporary` recognises it; :func:`remove_stale_temporaries`
deletes them).

Public API
----------
atomic_path(path)          context manager → a temporary path to write to; renamed onto ``path`` on success
atomic_open(path, mode)    context manager → an open file (text "w" or binary "wb")
write_text / write_bytes / write_json / savez    one-call helpers
fsync_file(path), fsync_dir(path)
is_temporary(name), remove_stale_temporaries(directory)
"""
from __future__ import annotations

import contextlib
import json
import os
import re
import secrets

import numpy as np

__all__ = ["atomic_path", "atomic_open", "write_text", "write_bytes", "write_json", "savez", "fsync_file",
           "fsync_dir", "is_temporary", "remove_stale_temporaries", "json_default"]

_TMP_TAG = ".tmp"
_TMP_RE = re.compile(r"^\..+\.[0-9a-f]{8}\.tmp(\.[^.]+)?$")


def temporary_name(path) -> str:
    """The temporary name used for ``path``: same directory, hidden, random, same extension."""
    path = os.fspath(path)
    d, base = os.path.split(os.path.abspath(path))
    ext = os.path.splitext(base)[1]
    return os.path.join(d, f".{base}.{secrets.token_hex(4)}{_TMP_TAG}{ext}")


def is_temporary(name) -> bool:
    """True for a name :func:`temporary_name` makes (a write that was interrupted leaves one behind)."""
    return _TMP_RE.match(os.path.basename(os.fspath(name))) is not None


def fsync_file(path) -> None:
    """Flush a file's data to the disk."""
    fd = os.open(os.fspath(path), os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_dir(path) -> None:
    """Flush a directory entry (a rename) to the disk; silently skipped where directories cannot be opened."""
    try:
        fd = os.open(os.fspath(path) or ".", os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path, makedirs: bool = True):
    """Yield a temporary path next to ``path``; when the block ends without an exception the temporary file is
    fsync-ed and renamed onto ``path``. On an exception (or KeyboardInterrupt) it is removed and ``path`` is left
    untouched. The block must create the file at the yielded path (any writer: meshio, savefig, h5py, …)."""
    path = os.path.abspath(os.fspath(path))
    d = os.path.dirname(path)
    if makedirs:
        os.makedirs(d, exist_ok=True)
    tmp = temporary_name(path)
    try:
        yield tmp
        if not os.path.exists(tmp):
            raise FileNotFoundError(f"atomic write of {path}: the writer created no file at {tmp}")
        fsync_file(tmp)
        os.replace(tmp, path)
        fsync_dir(d)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise


@contextlib.contextmanager
def atomic_open(path, mode: str = "w", **kw):
    """``open()`` onto a temporary name, renamed onto ``path`` when the block ends without an exception.
    ``mode``: "w" (text; ``newline``/``encoding`` pass through) or "wb"."""
    if mode not in ("w", "wb", "wt"):
        raise ValueError(f"atomic_open: mode = {mode!r} is invalid: use 'w' or 'wb' (a file is written whole)")
    with atomic_path(path) as tmp:
        with open(tmp, mode, **kw) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())


def write_bytes(path, data: bytes) -> str:
    with atomic_open(path, "wb") as f:
        f.write(data)
    return os.fspath(path)


def write_text(path, text: str) -> str:
    with atomic_open(path, "w", encoding="utf-8") as f:
        f.write(text)
    return os.fspath(path)


def json_default(o):
    """JSON conversion of numpy scalars / arrays (and anything with ``tolist``)."""
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (set, frozenset, tuple)):
        return list(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_json(path, obj, indent: int = 2) -> str:
    """``json.dump`` (numpy scalars/arrays converted) to ``path``, atomically; ends with a newline."""
    text = json.dumps(obj, indent=indent, default=json_default) + "\n"
    return write_text(path, text)


def savez(path, compressed: bool = False, **arrays) -> str:
    """``np.savez`` (or ``savez_compressed``) to ``path`` atomically. ``path`` should end in ``.npz``."""
    with atomic_open(path, "wb") as f:
        (np.savez_compressed if compressed else np.savez)(f, **arrays)
    return os.fspath(path)


def remove_stale_temporaries(directory) -> list:
    """Delete the temporary files interrupted atomic writes left in ``directory`` (not recursive); return them."""
    out = []
    with contextlib.suppress(FileNotFoundError):
        for e in os.listdir(directory):
            if is_temporary(e):
                p = os.path.join(directory, e)
                with contextlib.suppress(OSError):
                    os.remove(p)
                    out.append(p)
    return out
