"""Checkpoints of the distributed explicit solver, one HDF5 file per rank (issue 12, item 4). Units: N, mm, s, tonne.

``checkpoint_path = "run/ck.h5"`` under ``mpirun -n P`` writes ``run/ck.rank<r>of<P>.h5`` on every rank r after
the steps the solver is told (``checkpoint_every``, or the last step of ``run(max_steps=…)``): this rank's part of
the loop state — U (owned rows), V^{n+1/2}, the constitutive state of its struts, ΔU, V^{n−3/2} (damping), its
work accumulators, the platen states (replicated), in ``energies="exact"`` mode the products of the pending
half-step and, on rank 0, the global velocities it keeps for the serial sums — and, on rank 0, the history so far
and the owner array of the partition. Everything is stored bit for bit, so ``run(resume_from="run/ck.h5")`` on the
same P continues to the result of an uninterrupted run, bit for bit (tested).

Each file is written to a temporary name, fsync-ed and renamed (csl_fem.io.checkpoint.writing_keeping_previous, the
serial checkpoint's helper); the file it replaces is kept as
``ck.rank<r>of<P>.prev.h5``. A kill while the ranks write can leave some ranks one checkpoint ahead: the resume
takes the newest step that every rank has (current or previous file), or refuses, naming the files.

Refused with a clear message (ValueError): another number of ranks than wrote the checkpoint (no
redistribution: resume with ``mpirun -n <P>``), another partition (ptscotch is not reproducible from call to
call: build the solver with ``partition=checkpoint_partition(path)``), or other run parameters (Δt, steps,
damping, t_end, output interval, energy mode, lattice size, platens) — the differing parameters are listed.

Public API: ``rank_path(path, rank, size)``, ``save(path, solver, step, loop, hist)``, ``load(path, solver)``,
``checkpoint_partition(path, comm=None)``, ``FORMAT``.
"""
from __future__ import annotations

import glob
import hashlib
import json
import os
import re

import numpy as np

__all__ = ["rank_path", "save", "load", "checkpoint_partition", "written_rank_counts", "resume_checkpoint",
           "same_value", "REL_TOL", "FORMAT"]

FORMAT = "csl-fem distributed checkpoint 1"


def rank_path(path, rank, size, prev=False) -> str:
    """``ck.h5`` → ``ck.rank<rank>of<size>.h5`` (``.prev.h5`` for the kept previous one)."""
    root, ext = os.path.splitext(os.path.abspath(os.fspath(path)))
    return f"{root}.rank{rank}of{size}{'.prev' if prev else ''}{ext or '.h5'}"


def _sha(a) -> str:
    a = np.ascontiguousarray(a)
    return hashlib.sha256(a.view(np.uint8).ravel().tobytes() + str(a.dtype).encode()).hexdigest()


def _record(solver) -> dict:
    """The run parameters a checkpoint is bound to (JSON-able)."""
    return {"ranks": int(solver.comm.size), "n_nodes": int(solver.source.n_nodes),
            "n_struts": int(solver.source.n_struts), "dt_s": float(solver.dt), "n_steps": int(solver.n_steps),
            "damping_per_s": float(solver.C), "t_end_s": float(solver.t_end), "output_every": int(solver.output_every),
            "energies": solver.energies, "platens": [ps.platen.name for ps in solver.platens],
            "providers": [[type(pv).__name__, getattr(pv, "name", None)] for pv in solver.providers],
            "monitors": sorted(solver.monitors), "field_every": solver.field_every,
            "partition_sha256": _sha(solver.partition.part),
            **{f"run.{k}": v for k, v in getattr(solver, "run_params", {}).items()}}


#: relative tolerance on the real-valued run parameters of a checkpoint record (Δt, damping, t_end): a scene with FE
#: regions derives them from an elastic analysis whose FE condensation over the ranks is not reproducible in the last
#: bits (≈ 1e-15 relative between two runs), so an exact test would refuse every resume of such a run
REL_TOL = 1e-9


def same_value(a, b) -> bool:
    """Whether two record entries agree: reals (not bools) to REL_TOL relative, everything else exactly."""
    real = (float, np.floating)
    if isinstance(a, real) and isinstance(b, real) and not isinstance(a, bool) and not isinstance(b, bool):
        return abs(float(a) - float(b)) <= REL_TOL * max(abs(float(a)), abs(float(b)))
    return a == b


def save(path, solver, step, loop, hist) -> None:
    """Write this rank's checkpoint after ``step`` (collective only in that every rank calls it at the same step).
    ``loop``: W (dict W_ext, W_damp, fric), e_scale, E0, pending (exact mode: the half-step products or None),
    dU_prev, Vold; ``hist``: the HistoryWriter (rank 0)."""
    import h5py
    from ..io.checkpoint import write_state_group, writing_keeping_previous
    comm = solver.comm
    final = rank_path(path, comm.rank, comm.size)
    os.makedirs(os.path.dirname(final), exist_ok=True)
    L = solver.local
    with writing_keeping_previous(final, rank_path(path, comm.rank, comm.size, prev=True)) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT
            f.attrs["step"] = int(step)
            f.attrs["rank"] = int(comm.rank)
            f.attrs["record"] = json.dumps(_record(solver), sort_keys=True)
            f.attrs["owned_sha256"] = _sha(L.owned)
            f.create_dataset("U", data=solver.U[:L.n_owned])
            f.create_dataset("V", data=solver.V)
            f.create_dataset("S", data=solver.S)
            f.create_dataset("dU_prev", data=loop["dU_prev"])
            f.create_dataset("Vold", data=loop["Vold"])
            W = loop["W"]
            f.attrs["W_ext"], f.attrs["W_damp"] = float(W["W_ext"]), float(W["W_damp"])
            f.create_dataset("W_fric", data=np.asarray(W["fric"], dtype=float))
            f.attrs["e_scale"], f.attrs["E0"] = float(loop["e_scale"]), float(loop["E0"])
            pend = loop["pending"]
            f.attrs["pending"] = int(pend is not None)
            if pend is not None:
                f.create_dataset("pending_con", data=pend[0])
                f.create_dataset("pending_load", data=pend[1])
                for i, a in enumerate(pend[2]):
                    f.create_dataset(f"pending_fric{i}", data=a)
            for i, ps in enumerate(solver.platens):
                g = f.create_group(f"platen{i}")
                for k, v in ps.state.checkpoint_state().items():
                    if np.ndim(v):
                        g.create_dataset(k, data=np.asarray(v))
                    else:
                        g.attrs[k] = v
            for i, pv in enumerate(solver.providers):      # replicated provider state (FE DOFs, work), every rank
                write_state_group(f.create_group(f"provider{i}"), pv.get_state())
            if comm.rank == 0:
                f.attrs["fields"] = json.dumps(list(loop.get("fields") or []))
                f.create_dataset("partition", data=solver.partition.part)
                if solver.exact:
                    f.create_dataset("g_V", data=solver._g_V)
                    f.create_dataset("g_Vold", data=solver._g_Vold)
                h = f.create_group("history")
                keys = list(hist.rows[0].keys()) if hist.rows else []
                h.attrs["keys"] = json.dumps(keys)
                for k, v in hist.arrays().items():
                    h.create_dataset(k, data=v)
            f.attrs["complete"] = 1          # last: a file cut before it is recognised as incomplete


def _step_of(p):
    """The step of a complete checkpoint file, or None (missing, unreadable, incomplete)."""
    import h5py
    try:
        with h5py.File(p, "r") as f:
            if f.attrs.get("format") != FORMAT or not f.attrs.get("complete"):
                return None
            return int(f.attrs["step"])
    except (OSError, KeyError):
        return None


def written_rank_counts(path) -> list:
    """The rank counts P of the per-rank checkpoint files ``<path>.rank<r>of<P>[.prev].h5`` present (sorted; [] if none)."""
    root, ext = os.path.splitext(os.path.abspath(os.fspath(path)))
    sizes = set()
    for p in glob.glob(f"{glob.escape(root)}.rank*of*{ext or '.h5'}"):
        m = re.search(r"\.rank\d+of(\d+)(\.prev)?" + re.escape(ext or ".h5") + "$", p)
        if m:
            sizes.add(int(m.group(1)))
    return sorted(sizes)


def _choose(path, comm):
    """The file (current or previous) of this rank holding the newest step every rank has; refusals named."""
    P = comm.size
    cur, prev = rank_path(path, comm.rank, P), rank_path(path, comm.rank, P, prev=True)
    if not (os.path.exists(cur) or os.path.exists(prev)):
        mine = False
    else:
        mine = True
    if not comm.allreduce(int(mine), op=_mpi().MIN):
        other = [s for s in written_rank_counts(path) if s != P]
        if other:
            raise ValueError(f"resume_from = {path!r}: the checkpoint was written by {other[0]} rank(s), this run has "
                             f"{P}: resume with mpirun -n {other[0]} (redistributing a checkpoint over another number "
                             "of ranks is not supported)")
        raise ValueError(f"resume_from = {path!r}: no checkpoint file {os.path.basename(cur)} (or its .prev) for "
                         f"every one of the {P} ranks")
    steps = {p: _step_of(p) for p in (cur, prev)}
    have = {s for s in steps.values() if s is not None}
    allsets = comm.allgather(sorted(have))
    common = set(allsets[0]).intersection(*map(set, allsets[1:]))
    if not common:
        raise ValueError(f"resume_from = {path!r}: the ranks' checkpoint files hold no common complete step "
                         f"(steps per rank: {allsets}); the files are corrupt or from different runs")
    step = max(common)
    return next(p for p, s in steps.items() if s == step), step


def _mpi():
    from mpi4py import MPI
    return MPI


def load(path, solver) -> dict:
    """Restore this rank's state from the checkpoint set ``path`` (see the module docstring) into ``solver``
    (U owned rows, V, S, platen states; on rank 0 in exact mode the global velocities) and return the loop state:
    step, W, e_scale, E0, pending, dU_prev, Vold, history (rank 0: list of rows)."""
    import h5py
    from ..io.checkpoint import read_state_group
    comm = solver.comm
    file, step = _choose(path, comm)
    L = solver.local
    with h5py.File(file, "r") as f:
        rec = json.loads(f.attrs["record"])
        own_ok = f.attrs["owned_sha256"] == _sha(L.owned)
        now = _record(solver)
        diffs = [f"{k}: checkpoint {rec.get(k)!r}, this run {now[k]!r}" for k in now
                 if k != "partition_sha256" and not same_value(rec.get(k), now[k])]
        part_ok = rec.get("partition_sha256") == now["partition_sha256"] and own_ok
        msgs = comm.allgather((diffs, part_ok))
        if any(d for d, _ in msgs):
            from ..io.checkpoint import CheckpointMismatch
            raise CheckpointMismatch(f"resume_from = {path!r} belongs to another run: " + "; ".join(
                msgs[0][0] or next(d for d, _ in msgs if d)))
        if not all(ok for _, ok in msgs):
            raise ValueError(f"resume_from = {path!r}: the checkpoint was written with another partition of the nodes "
                             "(ptscotch is not reproducible between calls): build the solver with "
                             "partition=csl_fem.distributed.checkpoint.checkpoint_partition(path)")
        no = L.n_owned
        solver.U[:no] = f["U"][()]
        np.copyto(solver.V, f["V"][()])
        np.copyto(solver.S, f["S"][()])
        out = {"step": step, "dU_prev": f["dU_prev"][()], "Vold": f["Vold"][()],
               "W": {"W_ext": float(f.attrs["W_ext"]), "W_damp": float(f.attrs["W_damp"]),
                     "fric": [float(x) for x in f["W_fric"][()]]},
               "e_scale": float(f.attrs["e_scale"]), "E0": float(f.attrs["E0"]), "pending": None, "history": []}
        fl = json.loads(f.attrs["fields"]) if comm.rank == 0 and "fields" in f.attrs else []
        out["fields"] = comm.bcast(fl, root=0)
        if int(f.attrs["pending"]):
            out["pending"] = (f["pending_con"][()], f["pending_load"][()],
                              [f[f"pending_fric{i}"][()] for i in range(len(solver.platens))])
        for i, ps in enumerate(solver.platens):
            g = f[f"platen{i}"]
            st = {k: g.attrs[k] for k in g.attrs}
            st.update({k: g[k][()] for k in g})
            ps.state.restore_state(st)
        for i, pv in enumerate(solver.providers):
            pv.set_state(read_state_group(f[f"provider{i}"]))
        if comm.rank == 0:
            if solver.exact:
                solver._g_V = f["g_V"][()]
                solver._g_Vold = f["g_Vold"][()]
            h = f["history"]
            keys = json.loads(h.attrs["keys"])
            cols = [h[k][()] for k in keys]
            out["history"] = [dict(zip(keys, vals)) for vals in zip(*cols)] if keys else []
            import sys
            print(f"csl-fem: resuming from checkpoint {file} and its other ranks' files (step {step}, "
                  f"{comm.size} ranks)", file=sys.stderr, flush=True)
    return out


def checkpoint_partition(path, comm=None):
    """The owner array (n,) of the partition a checkpoint set was written with (read by rank 0, broadcast): pass it
    as ``partition=`` to the solver that resumes."""
    import h5py
    if comm is None:
        comm = _mpi().COMM_WORLD
    part = err = None
    if comm.rank == 0:
        sizes = written_rank_counts(path)
        for p in ([rank_path(path, 0, sizes[0]), rank_path(path, 0, sizes[0], prev=True)] if sizes else []):
            if _step_of(p) is not None:
                with h5py.File(p, "r") as f:
                    part = f["partition"][()]
                break
        if part is None:
            err = f"checkpoint {path!r}: no complete file {os.path.basename(rank_path(path, 0, comm.size))}"
    part, err = comm.bcast((part, err), root=0)
    if err:
        raise ValueError(err)
    return part


def resume_checkpoint(ck, resume, distributed):
    """The checkpoint a run resumes from — ``ck`` (the serial file name; the distributed solver writes
    ``<ck>.rank<r>of<P>.h5`` beside it), or None for a fresh start — when ``resume`` is asked; the same answer on
    every rank. ``distributed``: whether this run is the distributed lattice (mpirun -n P > 1). A checkpoint of the
    other kind, or of another number of ranks, is refused (:class:`csl_fem.validate.InputError` naming both), never
    silently ignored: the serial (and replicated-lattice) solver resumes ``ck``, the distributed one its P files."""
    from .. import parallel
    from ..io import checkpoint as sck
    from ..validate import InputError
    if not (resume and ck):
        return None
    P = parallel.size()
    sizes = written_rank_counts(ck)
    serial = sck.exists(ck)
    where = os.path.dirname(os.path.abspath(ck))
    if distributed and P not in sizes and (sizes or serial):
        was = f"mpirun -n {sizes[0]} on the distributed lattice" if sizes else "a serial (or replicated-lattice) run"
        raise InputError(f"resume: the checkpoint in {where} was written by {was}; this run has {P} ranks on the "
                         "distributed lattice. Resume it the way it was run (redistributing a checkpoint over another "
                         "number of ranks is not supported), or start afresh in a new output directory")
    if not distributed and sizes and not serial:
        raise InputError(f"resume: the checkpoint in {where} was written by mpirun -n {sizes[0]} on the distributed "
                         f"lattice; this run is {'serial' if P == 1 else 'on the replicated lattice'}. Resume it with "
                         f"mpirun -n {sizes[0]} (lattice_mpi = \"distributed\", --lattice-mpi distributed), or start "
                         "afresh in a new output directory")
    have = (P in sizes) if distributed else serial
    if P > 1:
        have = _mpi().COMM_WORLD.bcast(bool(have), root=0)
    return ck if have else None
