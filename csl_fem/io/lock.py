"""One run per output directory: an exclusive ``flock`` on ``<out>/.csl-fem.lock`` for as long as the run lives.

Units: none (bookkeeping).

A run or a resume takes the lock before it touches the directory (before ``--overwrite`` empties it) and keeps it
until it ends; the kernel drops it when the process dies, whatever killed it. A second run, resume or
``--overwrite`` on the same directory while the holder lives is refused, naming the holder's PID, host, start time
and command. The lock file holds that description (JSON); a lock whose holder died (a SIGKILL) is simply taken
over, with a message naming the dead PID. Under MPI only rank 0 takes it.

Usage::

    with OutputLock(out_dir, what="--out"):
        ...   # prepare the directory, run, write

The lock file is not an output: ``run.json``'s file list and the "not empty" checks ignore it (:data:`LOCK_NAME`).
"""
from __future__ import annotations

import datetime as _dt
import fcntl
import json
import os
import socket
import sys

from ..validate import LOCK_NAME, InputError

__all__ = ["LOCK_NAME", "OutputLock", "DirectoryInUse"]


class DirectoryInUse(InputError):
    """The output directory is locked by another live csl-fem process."""


def _describe(info: dict) -> str:
    argv = " ".join(info.get("argv", [])[:6])
    return (f"pid {info.get('pid')} on {info.get('host')}, started {info.get('started')}"
            + (f": {argv}" if argv else ""))


class OutputLock:
    """Exclusive lock of an output directory (module docstring). ``out_dir`` is created if missing; ``None``
    gives a lock that does nothing (ranks > 0 under MPI, runs without an output directory). ``log``: where the
    take-over message of a dead holder's lock goes (default: stderr)."""

    def __init__(self, out_dir, what: str = "--out", log=None):
        self.out_dir = None if out_dir is None else os.path.abspath(os.fspath(out_dir))
        self.what = what
        self.log = log or (lambda msg: print(msg, file=sys.stderr))
        self._fd = None
        self._created = False

    @property
    def path(self):
        return None if self.out_dir is None else os.path.join(self.out_dir, LOCK_NAME)

    def acquire(self):
        if self.out_dir is None or self._fd is not None:
            return self
        try:
            os.makedirs(self.out_dir, exist_ok=True)
            self._created = not os.path.exists(self.path)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise InputError(f"{self.what} = {self.out_dir!r}: cannot create its lock file ({e.strerror or e})") \
                from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            info = self._read(fd)
            os.close(fd)
            raise DirectoryInUse(f"{self.what} = {self.out_dir!r} is in use by another csl-fem run "
                                 f"({_describe(info) if info else 'holder unknown'}): wait for it to end, stop it, "
                                 "or choose another directory") from None
        prev = self._read(fd)
        if prev.get("pid") and prev.get("pid") != os.getpid():
            self.log(f"csl-fem: {self.what} {self.out_dir}: taking over the lock of a run that is gone "
                     f"({_describe(prev)})")
        me = {"pid": os.getpid(), "host": socket.gethostname(), "argv": list(sys.argv),
              "started": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(me).encode(), 0)
        self._fd = fd
        return self

    @staticmethod
    def _read(fd) -> dict:
        try:
            raw = os.pread(fd, 65536, 0)
            return json.loads(raw.decode()) if raw.strip() else {}
        except (OSError, ValueError, UnicodeDecodeError):
            return {}

    def release(self):
        if self._fd is None:
            return
        try:
            os.ftruncate(self._fd, 0)          # an empty lock file: nobody holds it (nothing to take over)
            if self._created and os.listdir(self.out_dir) == [LOCK_NAME]:
                os.unlink(self.path)           # a run refused in an empty directory leaves it empty
        except OSError:
            pass
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)
        self._fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()
        return False
