"""Run manifest ``run.json``: what an output directory holds and whether the run that wrote it finished.

Units: none (bookkeeping; times in UTC ISO 8601 and seconds).

Every output directory gets a ``run.json`` (written atomically, csl_fem.io.atomic) with

* ``status``: ``"running"`` while the run goes on, then ``"complete"``, ``"failed"`` (an exception; its type and
  message in ``error``) or ``"interrupted"`` (Ctrl-C / SIGINT or SIGTERM). A SIGKILL leaves ``"running"`` with a
  ``pid`` that no longer exists: :func:`read_manifest` reports it as ``"running"`` and ``stale: True``;
* ``params``: the full parameter set of the run (JSON);
* ``code``: the package version and the git revision (``git rev-parse HEAD``, ``dirty`` if the work tree differs);
* ``started``/``ended`` (UTC), ``wall_s``, ``argv``, ``pid``, ``host``;
* ``files``: every file of the directory (relative path → bytes) when the run ended, ``run.json`` itself and
  temporary files excluded; ``results``: whatever the caller added with :meth:`RunManifest.update`.

Usage::

    with RunManifest(out_dir, params) as man:    # status "running" written here
        ...                                     # the computation; SIGTERM raises KeyboardInterrupt in here
        man.update(peak_kN=17.4)
    # status "complete" / "failed" / "interrupted" written on exit; exceptions propagate unchanged

``out_dir=None`` gives a manifest that writes nothing (ranks > 0 under MPI, runs without an output directory).
"""
from __future__ import annotations

import datetime as _dt
import os
import signal
import socket
import subprocess
import sys
import threading
import time

from .atomic import is_temporary, write_json

__all__ = ["RunManifest", "read_manifest", "code_version", "MANIFEST_NAME"]

MANIFEST_NAME = "run.json"
LOCK_NAME = ".csl-fem.lock"      # csl_fem.io.lock (not an output of the run)


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


_CODE_VERSION = None


def code_version() -> dict:
    """``{"package": version, "git": revision or None, "dirty": bool or None}`` of the running csl-fem."""
    global _CODE_VERSION
    if _CODE_VERSION is not None:
        return dict(_CODE_VERSION)
    try:
        from importlib.metadata import version
        pkg = version("csl-fem")
    except Exception:  # noqa: BLE001 - not installed (a source checkout): informational only
        pkg = None
    here = os.path.dirname(os.path.abspath(__file__))
    rev = dirty = None
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                             timeout=10).stdout.strip() or None
        if rev:
            st = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                                capture_output=True, text=True, timeout=10).stdout
            dirty = bool(st.strip())
    except Exception:  # noqa: BLE001 - no git: informational only
        pass
    _CODE_VERSION = {"package": pkg, "git": rev, "dirty": dirty}
    return dict(_CODE_VERSION)


def _list_files(out_dir) -> dict:
    files = {}
    for root, dirs, names in os.walk(out_dir):
        dirs.sort()
        for nm in sorted(names):
            if is_temporary(nm):
                continue
            p = os.path.join(root, nm)
            rel = os.path.relpath(p, out_dir)
            if rel in (MANIFEST_NAME, LOCK_NAME):
                continue
            try:
                files[rel] = os.path.getsize(p)
            except OSError:
                pass
    return files


def _pid_alive(pid) -> bool:
    try:
        os.kill(int(pid), 0)
    except (OSError, ValueError, TypeError):
        return False
    return True


def read_manifest(out_dir) -> dict | None:
    """The ``run.json`` of ``out_dir`` (None if there is none), with ``stale: True`` added when its status is
    "running" but its process is gone on this host (a killed run)."""
    import json
    p = os.path.join(os.fspath(out_dir), MANIFEST_NAME)
    if not os.path.exists(p):
        return None
    with open(p) as f:
        m = json.load(f)
    if m.get("status") == "running":
        m["stale"] = not (m.get("host") == socket.gethostname() and _pid_alive(m.get("pid")))
    return m


class _Terminated(KeyboardInterrupt):
    """SIGTERM turned into an exception inside a :class:`RunManifest` block."""


class RunManifest:
    """Context manager writing ``<out_dir>/run.json`` (see the module docstring).

    Parameters
    ----------
    out_dir : the output directory (created if missing) or None (no file written).
    params : the run's full parameter set (a JSON-able mapping; numpy scalars are converted).
    kind : a label of the run (e.g. "nooru-mohamed", "generate").
    handle_sigterm : turn SIGTERM into KeyboardInterrupt inside the block (main thread only) so the status
        becomes "interrupted" and ``finally`` clauses (history, checkpoints) run.
    restore_on : exception classes after which the directory's previous ``run.json`` is put back unchanged (a
        refused ``--resume``: the interrupted run's record stays as it was).
    """

    def __init__(self, out_dir, params=None, kind: str | None = None, handle_sigterm: bool = True, restore_on=()):
        self.restore_on = tuple(restore_on)
        self._previous = None
        self.out_dir = None if out_dir is None else os.path.abspath(os.fspath(out_dir))
        self.data = {"status": "new", "kind": kind, "params": dict(params or {}), "code": None,
                     "started": None, "ended": None, "wall_s": None, "argv": list(sys.argv),
                     "pid": os.getpid(), "host": socket.gethostname(), "results": {}, "files": {}}
        self.handle_sigterm = handle_sigterm
        self._old_handler = None
        self._t0 = None

    @property
    def path(self):
        return None if self.out_dir is None else os.path.join(self.out_dir, MANIFEST_NAME)

    def _write(self):
        if self.out_dir is None:
            return
        os.makedirs(self.out_dir, exist_ok=True)
        write_json(self.path, self.data)

    def update(self, **results) -> None:
        """Add entries to ``results`` (written at the end, or now with :meth:`flush`)."""
        self.data["results"].update(results)

    def flush(self) -> None:
        self._write()

    def __enter__(self):
        self._t0 = time.perf_counter()
        if self.restore_on and self.path and os.path.isfile(self.path):
            with open(self.path, "rb") as f:
                self._previous = f.read()
        self.data.update(status="running", started=_now(), code=code_version())
        self._write()
        if self.handle_sigterm and threading.current_thread() is threading.main_thread():
            def _term(signum, frame):
                raise _Terminated(f"signal {signum} (SIGTERM)")
            try:
                self._old_handler = signal.signal(signal.SIGTERM, _term)
            except (ValueError, OSError):
                self._old_handler = None
        return self

    def __exit__(self, et, ev, tb):
        if self._old_handler is not None:
            try:
                signal.signal(signal.SIGTERM, self._old_handler)
            except (ValueError, OSError):
                pass
            self._old_handler = None
        if et is not None and self._previous is not None and issubclass(et, self.restore_on):
            from .atomic import atomic_open
            with atomic_open(self.path, "wb") as f:      # a refused resume leaves the directory as it was
                f.write(self._previous)
            return False
        if et is None or (issubclass(et, SystemExit) and ev.code in (None, 0)):
            status = "complete"
        elif issubclass(et, KeyboardInterrupt):
            status = "interrupted"
            self.data["error"] = "SIGTERM" if issubclass(et, _Terminated) else "KeyboardInterrupt (SIGINT)"
        else:
            status = "failed"
            self.data["error"] = f"{et.__name__}: {ev}"
        self.data.update(status=status, ended=_now(), wall_s=time.perf_counter() - self._t0)
        if self.out_dir is not None:
            self.data["files"] = _list_files(self.out_dir)
        try:
            self._write()
        except OSError:
            if et is None:
                raise
        return False
