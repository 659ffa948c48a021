"""Checkpoints of the explicit solver (HDF5 via h5py), bound to the whole scene. Units: N, mm, s, tonne.

A checkpoint holds everything the loop of :class:`csl_fem.solver.explicit.ExplicitSolver` needs to continue
after step n: U^{n+1}, V^{n+1/2}, the law's state, the work accumulators, platen and provider states and the
history so far, so that a resumed run is bit-identical to an uninterrupted one.

Signature (issue 13): the checkpoint stores, as JSON, the *complete parameter set* of the run — the caller's
``run_params`` (e.g. the problem script's options) and everything the solver knows (Δt, damping C, t_end, steps,
output interval, every boundary condition with its node set and load / displacement history, the material
parameters, the force providers) — and SHA-256 digests of the lattice model's arrays (nodes, struts, areas,
masses, per-strut constants, …: the meso-structure). Resuming with any difference is refused
(:class:`CheckpointMismatch`) with the list of the differing parameters.

Robustness: written to a temporary name, fsync-ed and renamed (csl_fem.io.atomic); the previous checkpoint is kept
as ``<name>.prev<ext>`` (the last two are kept). A checkpoint that cannot be read (truncated, corrupt, a missing
dataset) or holds a non-finite value (NaN/inf in the state) is reported as corrupt, naming the file, and the
previous one is used; if none is good, :class:`CheckpointError` names both files.

Public API: ``CheckpointError``, ``CheckpointMismatch``, ``previous_path(path)``, ``exists(path)``,
``scene_record(solver, run_params)``, ``signature(record)`` (SHA-256 of the record's canonical JSON, stored as the
file's ``signature``), ``save(path, solver, step, loop, hist, fields, record)``,
``load(path, solver, record, log=print)``, ``describe(obj)``, ``diff(a, b)``.
"""
from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import sys

import numpy as np

from ..validate import InputError
from .atomic import fsync_dir, fsync_file, temporary_name

__all__ = ["CheckpointError", "CheckpointMismatch", "previous_path", "exists", "writing_keeping_previous",
           "write_state_group", "read_state_group", "scene_record", "signature", "save", "load", "describe", "diff",
           "FORMAT"]

FORMAT = 2   # 1: the seven-number signature of before issue 13 (refused: no parameter record)


class CheckpointError(RuntimeError):
    """No usable checkpoint: the file (and the kept previous one) is missing, truncated or corrupt."""


class CheckpointMismatch(InputError):
    """The checkpoint belongs to another scene or other parameters (the message lists the differences)."""


def previous_path(path) -> str:
    """Name of the kept previous checkpoint: ``checkpoint.h5`` → ``checkpoint.prev.h5``."""
    root, ext = os.path.splitext(os.fspath(path))
    return f"{root}.prev{ext}"


def exists(path) -> bool:
    """True if ``path`` or its kept previous checkpoint exists (something to resume from)."""
    return bool(path) and (os.path.exists(path) or os.path.exists(previous_path(path)))


def write_state_group(g, state: dict) -> None:
    """Store a provider's ``get_state()`` dict in the HDF5 group ``g``: arrays as datasets, scalars as attributes,
    None as an attribute ``<key>__none`` (bit for bit; :func:`read_state_group` reads it back)."""
    for k, v in state.items():
        if v is None:
            g.attrs[k + "__none"] = 1
        elif np.ndim(v):
            g.create_dataset(k, data=np.asarray(v))
        else:
            g.attrs[k] = v


def read_state_group(g) -> dict:
    """The dict :func:`write_state_group` stored in the HDF5 group ``g`` (for a provider's ``set_state``)."""
    st = {k: g[k][()] for k in g.keys()}
    for k, v in g.attrs.items():
        if k.endswith("__none"):
            st[k[:-6]] = None
        else:
            st[k] = v.item() if hasattr(v, "item") else v
    return st


@contextlib.contextmanager
def writing_keeping_previous(path, prev):
    """Write a checkpoint atomically, keeping the one it replaces: yields a temporary name next to ``path`` to
    write; on success the temporary file is fsync-ed, the existing ``path`` (if any) renamed to ``prev``, the
    temporary file renamed to ``path`` and the directory fsync-ed; on any exception the temporary file is removed
    and the exception propagates. Shared by :func:`save` and csl_fem.distributed.checkpoint (one file per rank)."""
    tmp = temporary_name(path)
    try:
        yield tmp
        fsync_file(tmp)
        if os.path.exists(path):
            os.replace(path, prev)
        os.replace(tmp, path)
        fsync_dir(os.path.dirname(path))
    except BaseException:
        try:
            os.remove(tmp)
        except OSError:
            pass
        raise


# ------------------------------------------------------------------------------------------------
# the parameter record
# ------------------------------------------------------------------------------------------------
def _digest(a) -> str:
    a = np.ascontiguousarray(a)
    h = hashlib.sha256()
    h.update(str(a.dtype).encode())
    h.update(repr(a.shape).encode())
    h.update(a.view(np.uint8).reshape(-1) if a.size else b"")
    return h.hexdigest()[:32]


def describe(obj, depth: int = 0):
    """A JSON-able description of ``obj``: dataclasses field by field (private fields skipped), arrays of more
    than 16 entries by their SHA-256 digest and shape, floats exactly (JSON round-trips Python floats)."""
    if depth > 8:
        return repr(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        d = {"type": type(obj).__name__}
        for f in dataclasses.fields(obj):
            if not f.name.startswith("_"):
                d[f.name] = describe(getattr(obj, f.name), depth + 1)
        return d
    if isinstance(obj, np.ndarray):
        if obj.size <= 16 and obj.dtype.kind in "fc":
            return obj.tolist()
        return {"sha256": _digest(obj), "shape": list(obj.shape), "dtype": str(obj.dtype)}
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    if isinstance(obj, (bool, int, float, str)) or obj is None:
        return obj
    if isinstance(obj, (list, tuple)):
        return [describe(x, depth + 1) for x in obj]
    if isinstance(obj, dict):
        return {str(k): describe(v, depth + 1) for k, v in obj.items()}
    return type(obj).__name__


def _model_arrays(model) -> dict:
    out = {}
    for f in dataclasses.fields(model):
        v = getattr(model, f.name)
        if isinstance(v, np.ndarray):
            out[f.name] = _digest(v)
    return out


def _provider_record(pv):
    rec = {"type": type(pv).__name__, "name": getattr(pv, "name", None)}
    fn = getattr(pv, "parameters", None)
    if callable(fn):
        rec["parameters"] = describe(fn())
    return rec


def scene_record(solver, run_params=None) -> dict:
    """The complete parameter set of a solver run: ``run`` (the caller's ``run_params``), ``solver`` (Δt, C,
    t_end, steps, intervals, boundary conditions, material, providers, monitors) and ``arrays`` (digests of the
    model arrays, the initial velocity and the providers' stiffness rows)."""
    m = solver.m
    s = {"dt": solver.dt, "t_end": solver.t_end, "n_steps": solver.n_steps, "damping": solver.C,
         "output_every": solver.output_every, "field_every": solver.field_every, "blowup_tol": solver.blowup_tol,
         "material": describe(m.material), "use_confinement": bool(m.use_confinement),
         "snapback": describe(m.snapback), "g": describe(np.asarray(m.g)),
         "bcs": {"fixed": [describe(b) for b in solver.fixed], "prescribed": [describe(b) for b in solver.prescribed],
                 "loads": [describe(b) for b in solver.loads], "platens": [describe(p.platen) for p in solver.platens]},
         "providers": [_provider_record(pv) for pv in solver.providers],
         "monitors": sorted(solver.monitors)}
    arrays = _model_arrays(m)
    v0 = getattr(solver, "initial_velocity", None)
    arrays["initial_velocity"] = _digest(v0) if v0 is not None else None
    rows = getattr(solver, "stiffness_rows", None)
    arrays["provider_stiffness_rows"] = _digest(rows) if rows is not None else None
    run = json.loads(json.dumps(run_params or {}, default=lambda o: describe(o)))
    return {"format": FORMAT, "run": run, "solver": s, "arrays": arrays}


def signature(record) -> str:
    """SHA-256 of the canonical JSON of a :func:`scene_record` (the checkpoint's signature)."""
    return hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()


def _flatten(d, prefix=""):
    out = {}
    if isinstance(d, dict):
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(d, list) and any(isinstance(x, (dict, list)) for x in d):
        for i, v in enumerate(d):
            out.update(_flatten(v, f"{prefix}[{i}]"))
        out[f"{prefix}.len"] = len(d)
    else:
        out[prefix] = d
    return out


def diff(old: dict, new: dict) -> list:
    """[(key, value in old, value in new)] of the flattened records where they differ."""
    a, b = _flatten(old), _flatten(new)
    same = lambda x, y: json.dumps(x, sort_keys=True) == json.dumps(y, sort_keys=True)  # noqa: E731 (NaN == NaN)
    order = {"run": 0, "solver": 1, "arrays": 2}
    keys = sorted(set(a) | set(b), key=lambda k: (order.get(k.split(".")[0].split("[")[0], 3), k))
    return [(k, a.get(k, "<absent>"), b.get(k, "<absent>")) for k in keys
            if not same(a.get(k, "<absent>"), b.get(k, "<absent>"))]


def _summarise(d, n=10) -> str:
    """The differences as text: the caller's options (``run.*``) with both values first, then the solver / scene
    entries (array digests collapsed onto the array's name)."""
    parts, seen = [], set()
    for k, x, y in d:
        if k.startswith("run."):
            parts.append(f"{k[4:]}: {_short(x)} in the checkpoint, {_short(y)} now")
            continue
        base = k.rsplit(".", 1)[0] if k.rsplit(".", 1)[-1] in ("sha256", "shape", "dtype") else k
        if base in seen:
            continue
        seen.add(base)
        if base == k:
            parts.append(f"{k}: {_short(x)} in the checkpoint, {_short(y)} now")
        else:
            parts.append(f"{base}: other array")
    n_run = sum(1 for k, _, _ in d if k.startswith("run."))
    if n_run:           # the user's own keys and options differ: name those; the solver entries follow from them
        rest = len(parts) - n_run
        return "; ".join(parts[:min(n, n_run)]) + (f" (and {n_run - n} more)" if n_run > n else "") + \
            (f" (and {rest} solver entries that follow from them)" if rest else "")
    more = f" (and {len(parts) - n} more)" if len(parts) > n else ""
    return "; ".join(parts[:n]) + more


def _short(v, n=60):
    s = json.dumps(v) if not isinstance(v, str) else v
    return s if len(s) <= n else s[:n - 1] + "…"


# ------------------------------------------------------------------------------------------------
# writing
# ------------------------------------------------------------------------------------------------
def save(path, solver, step, loop, hist, fields, record) -> None:
    """Write the checkpoint after ``step`` atomically; the checkpoint it replaces is kept as
    :func:`previous_path`. ``loop``: W_ext, W_damp, e_scale, E0, dU_prev, Vold; ``record``: :func:`scene_record`."""
    import h5py
    path = os.path.abspath(os.fspath(path))
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with writing_keeping_previous(path, previous_path(path)) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT
            f.attrs["step"] = int(step)
            text = json.dumps(record, sort_keys=True)
            f.attrs["params_json"] = text
            f.attrs["signature"] = signature(record)
            for k in ("U", "V", "S"):
                f.create_dataset(k, data=getattr(solver, k))
            for k in ("dU_prev", "Vold"):
                f.create_dataset(k, data=loop[k])
            for k in ("W_ext", "W_damp", "e_scale", "E0"):
                f.attrs[k] = float(loop[k])
            for i, ps in enumerate(solver.platens):
                g = f.create_group(f"platen{i}")
                for k, v in ps.checkpoint_state().items():
                    if np.ndim(v):
                        g.create_dataset(k, data=np.asarray(v))
                    else:
                        g.attrs[k] = v
            for i, pv in enumerate(solver.providers):
                write_state_group(f.create_group(f"provider{i}"), pv.get_state())
            h = f.create_group("history")
            for k, v in hist.arrays().items():
                h.create_dataset(k, data=v)
            h.attrs["keys"] = json.dumps(list(hist.rows[0].keys()) if hist.rows else [])
            f.attrs["fields"] = json.dumps(fields.entries if fields is not None else [])
            f.attrs["complete"] = 1      # last attribute: a file cut before it is recognised as incomplete


# ------------------------------------------------------------------------------------------------
# reading
# ------------------------------------------------------------------------------------------------
class _Corrupt(Exception):
    pass


def _finite(name, v):
    a = np.asarray(v)
    if a.dtype.kind in "fc" and not np.all(np.isfinite(a)):
        raise _Corrupt(f"non-finite value (NaN or inf) in '{name}'")


def _read(path) -> dict:
    """Everything in the file, checked for completeness and finiteness; raises _Corrupt."""
    import h5py
    try:
        with h5py.File(path, "r") as f:
            if "params_json" not in f.attrs:
                return {"old_format": True}
            if int(f.attrs.get("complete", 0)) != 1:
                raise _Corrupt("incomplete file (written by an interrupted run)")
            raw = {"record": json.loads(f.attrs["params_json"]), "step": int(f.attrs["step"]),
                   "signature": str(f.attrs["signature"])}
            for k in ("U", "V", "S", "dU_prev", "Vold"):
                raw[k] = f[k][()]
            for k in ("W_ext", "W_damp", "e_scale", "E0"):
                raw[k] = float(f.attrs[k])
            pl = []
            i = 0
            while f"platen{i}" in f:
                g = f[f"platen{i}"]
                st = {k: g[k][()] for k in g.keys()}
                st.update({k: (v.item() if hasattr(v, "item") else v) for k, v in g.attrs.items()})
                pl.append(st)
                i += 1
            raw["platens"] = pl
            pv = []
            i = 0
            while f"provider{i}" in f:
                pv.append(read_state_group(f[f"provider{i}"]))
                i += 1
            raw["providers"] = pv
            keys = json.loads(f["history"].attrs["keys"])
            cols = {k: f["history"][k][()] for k in keys}
            raw["history"] = [{k: cols[k][i].item() for k in keys} for i in range(len(cols[keys[0]]))] if keys else []
            raw["fields"] = [tuple(e) for e in json.loads(f.attrs["fields"])]
    except _Corrupt:
        raise
    except (OSError, KeyError, ValueError, TypeError, IndexError) as e:
        raise _Corrupt(f"unreadable ({type(e).__name__}: {e})") from None
    for k in ("U", "V", "S", "dU_prev", "Vold", "W_ext", "W_damp", "e_scale", "E0"):
        _finite(k, raw[k])
    for grp in ("platens", "providers"):
        for i, p in enumerate(raw[grp]):
            for k, v in p.items():
                if v is not None:
                    _finite(f"{grp[:-1]}{i}/{k}", v)
    return raw


def _check(path, raw, solver, record):
    if raw.get("old_format"):
        raise CheckpointMismatch(f"checkpoint {path} was written before checkpoints recorded their parameters "
                                 "(format 1): it cannot be verified against this run and is not resumed; remove it "
                                 "(or run with --overwrite) to start afresh")
    d = [] if raw["signature"] == signature(record) else diff(raw["record"], record)
    if not d and raw["signature"] != signature(record):
        raise CheckpointMismatch(f"checkpoint {path}: its signature does not match its parameter record (edited?)")
    old_c = raw["record"].get("solver", {}).get("damping")
    if d and old_c == 0 and solver.C > 0 and raw["Vold"].shape != solver.V.shape:
        raise CheckpointMismatch(f"checkpoint {path} was written without damping (no V^(n-3/2) stored): resume it "
                                 f"with the damping it was run with (C = 0), not C = {solver.C:g} 1/s; all "
                                 f"differences: " + _summarise(d))
    if d:
        raise CheckpointMismatch(f"checkpoint {path} belongs to another scene or other parameters: "
                                 f"{_summarise(d)}. Resume with the same options, or start afresh (--overwrite / "
                                 "another --out)")
    if raw["S"].shape != solver.S.shape:
        raise CheckpointMismatch(f"checkpoint {path}: constitutive state of shape {raw['S'].shape}, this version "
                                 f"keeps {solver.S.shape}: it was written by another version of csl-fem")
    for k in ("U", "V"):
        if raw[k].shape != getattr(solver, k).shape:
            raise CheckpointMismatch(f"checkpoint {path}: {k} of shape {raw[k].shape}, this scene has "
                                     f"{getattr(solver, k).shape}")
    if solver.C > 0 and raw["Vold"].shape != solver.V.shape:
        raise CheckpointMismatch(f"checkpoint {path} was written without damping (no V^(n-3/2) stored): resume it "
                                 f"with the damping it was run with (C = 0), not C = {solver.C:g} 1/s")
    if len(raw["platens"]) != len(solver.platens) or len(raw["providers"]) != len(solver.providers):
        raise CheckpointMismatch(f"checkpoint {path}: {len(raw['platens'])} platens / {len(raw['providers'])} "
                                 f"providers, this scene has {len(solver.platens)} / {len(solver.providers)}")


def _apply(raw, solver) -> dict:
    for k in ("U", "V", "S"):
        np.copyto(getattr(solver, k), raw[k])
    for ps, p in zip(solver.platens, raw["platens"]):
        ps.restore_state(p)
    for pv, st in zip(solver.providers, raw["providers"]):
        pv.set_state(st)
    return {k: raw[k] for k in ("step", "dU_prev", "Vold", "W_ext", "W_damp", "e_scale", "E0", "history", "fields")}


def _rank() -> int:
    mpi = sys.modules.get("mpi4py.MPI")
    return 0 if mpi is None else mpi.COMM_WORLD.rank


def _barrier():
    mpi = sys.modules.get("mpi4py.MPI")
    if mpi is not None and mpi.COMM_WORLD.size > 1:
        mpi.COMM_WORLD.Barrier()


def load(path, solver, record, log=None) -> dict:
    """Restore the solver from the checkpoint ``path`` (or, if it is missing, truncated, corrupt or holds a NaN,
    from its kept previous one, reporting why through ``log``, default: stderr). Refuses a checkpoint of another
    scene (:class:`CheckpointMismatch`). Returns the loop's state (step, accumulators, history, fields).

    Under MPI every rank reads the same file (the run is replicated); a barrier after reading keeps rank 0 from
    replacing it before the others have read it."""
    if log is None:
        def log(msg):
            print(msg, file=sys.stderr, flush=True)
    path = os.fspath(path)
    problems = []
    try:
        for p in (path, previous_path(path)):
            if not os.path.exists(p):
                problems.append(f"{p}: missing")
                continue
            try:
                raw = _read(p)
            except _Corrupt as e:
                problems.append(f"{p}: {e}")
                log(f"csl-fem: checkpoint {p} is corrupt: {e}; "
                    + ("trying the previous one" if p == path else "no other checkpoint"))
                continue
            _check(p, raw, solver, record)
            if p != path:
                log(f"csl-fem: resuming from the previous checkpoint {p} (step {raw['step']})")
            elif _rank() == 0:
                log(f"csl-fem: resuming from checkpoint {p} (step {raw['step']})")
            return _apply(raw, solver)
    finally:
        _barrier()
    raise CheckpointError("no usable checkpoint to resume from: " + "; ".join(problems)
                          + ". Start afresh (--overwrite) or restore the files")
