"""Which lattice solver a problem script runs, serially and under ``mpirun`` (issue 12). Units: N, mm, s, tonne.

One helper shared by every experiment (csl_fem.experiments.*, problems/*.py), as the scene layer does it
(csl_fem/scene/run.py):

* serially (no mpirun, or ``-n 1``) and with ``lattice_mpi = "replicated"``:
  :class:`~csl_fem.solver.explicit.ExplicitSolver`, exactly as before (under mpirun every rank integrates the whole
  lattice, FE regions condensed over the ranks, csl_fem.parallel);
* under ``mpirun -n P`` with P > 1 and ``lattice_mpi = "distributed"`` (the default):
  :class:`~csl_fem.distributed.solver.DistributedExplicitSolver` with the same arguments and ``energies="exact"``
  (the serial history bit for bit on the lattice; to round-off where FE regions are condensed over the ranks). Its
  checkpoints are one file per rank (csl_fem.distributed.checkpoint), resumed on the same P only.

:func:`run` returns the solver's Result with the global U, V (n, 6) and S (n_struts, NS) on EVERY rank (gathered on
rank 0 and broadcast: every rank holds the LatticeModel anyway), so the post-processing that follows a run is the
same code on every rank and serially; only rank 0 writes files (the scripts' ``root_only`` paths).
:func:`mpi_block` is the ``mpi`` block of the summary JSON: the distributed solver's own report of the last run
(``mpi_report``: nodes, struts, ghost nodes per rank, edge cut, imbalance …), the replicated block otherwise, ``{}``
serially (csl_fem.distributed.report.mpi_summary).

Public API: ``LATTICE_MPI``, ``check_lattice_mpi``, ``is_distributed``, ``solver``, ``resume_from``, ``run``,
``finish``, ``mpi_block``, ``add_argument``.
"""
from __future__ import annotations

import dataclasses
import os

__all__ = ["LATTICE_MPI", "check_lattice_mpi", "is_distributed", "solver", "resume_from", "run", "finish",
           "mpi_block", "add_argument"]

#: the values of ``--lattice-mpi`` (as the scenes' ``[control] lattice_mpi``)
LATTICE_MPI = ("distributed", "replicated")

#: whether this process ran a distributed lattice, and the mpi block of its last such run (rank 0; None elsewhere),
#: set by :func:`finish`
_LAST = {"distributed": False, "report": None}


def add_argument(ap):
    """The ``--lattice-mpi`` option of a problem script's argparse parser (validated by :func:`check_lattice_mpi`)."""
    ap.add_argument("--lattice-mpi", dest="lattice_mpi", default="distributed", metavar="MODE",
                    help="under mpirun -n P > 1: 'distributed' (default: each rank integrates its part of the "
                         "lattice, DistributedExplicitSolver) or 'replicated' (every rank integrates the whole "
                         "lattice); ignored serially")


def check_lattice_mpi(value, name="--lattice-mpi") -> str:
    """``value`` if it is one of LATTICE_MPI, else csl_fem.validate.InputError naming ``name``, the value and the
    valid ones."""
    from ..validate import choice
    return choice(name, value, LATTICE_MPI)


def is_distributed(lattice_mpi="distributed") -> bool:
    """True under ``mpirun -n P`` with P > 1 and ``lattice_mpi = "distributed"`` (checked: InputError otherwise)."""
    from .. import parallel
    check_lattice_mpi(lattice_mpi, "lattice_mpi")
    return parallel.size() > 1 and lattice_mpi == "distributed"


def resume_from(ck, resume, lattice_mpi="distributed"):
    """The checkpoint to resume from (``ck``, or None for a fresh start) when ``resume`` is asked; the same answer
    on every rank; a checkpoint of the other kind or of another number of ranks is refused naming both
    (:func:`csl_fem.distributed.checkpoint.resume_checkpoint`)."""
    from ..distributed.checkpoint import resume_checkpoint
    return resume_checkpoint(ck, resume, is_distributed(lattice_mpi))


def solver(model, bcs, t_end, lattice_mpi="distributed", resume_from=None, run_params=None, monitor_state=False,
           **kw):
    """The lattice solver of a problem script: ExplicitSolver(model, bcs, t_end, run_params=…, **kw) serially or
    replicated, DistributedExplicitSolver(model, bcs, t_end, energies="exact", **kw) under ``mpirun -n P > 1``
    with ``lattice_mpi = "distributed"`` (see the module docstring). Units: N, mm, s, tonne.

    resume_from : the checkpoint the run will resume from (:func:`resume_from`): the distributed solver is built
        on that checkpoint's partition (ptscotch is not reproducible from call to call).
    run_params : the script's parameter set bound to the checkpoint (stored in it by either solver; a resume with
        any difference is refused with the list; the distributed checkpoint also binds Δt, steps, damping, t_end,
        the output interval, platens, providers and monitors).
    monitor_state : distributed only: gather the global strut state on rank 0 into ``solver.S_global`` at every
        record, before the monitors run (for monitors that keep the state at the peak).
    Distributed: rank 0's ``out_dir`` and ``field_every`` are used by every rank (the scripts give the output
    paths to rank 0 only; the strut-field pieces of every rank go there)."""
    if not is_distributed(lattice_mpi):
        from ..solver.explicit import ExplicitSolver
        return ExplicitSolver(model, bcs, t_end, run_params=run_params, **kw)
    from mpi4py import MPI
    from ..distributed import checkpoint as dck
    from ..distributed.solver import DistributedExplicitSolver
    comm = MPI.COMM_WORLD
    kw["out_dir"], kw["field_every"] = comm.bcast((kw.get("out_dir"), kw.get("field_every")), root=0)
    part = dck.checkpoint_partition(resume_from) if resume_from else "ptscotch"
    return DistributedExplicitSolver(model, bcs, t_end, energies="exact", partition=part,
                                     monitor_state=monitor_state, run_params=run_params, **kw)


def run(solver, resume_from=None, max_steps=None):
    """``solver.run(resume_from, max_steps)``; for a DistributedExplicitSolver the Result's U, V (n, 6) and S
    (n_struts, NS) are replaced by the global arrays on every rank (gathered on rank 0, broadcast) and the solver's
    mpi block is kept for :func:`mpi_block` (collective: call it on every rank). Serially: the Result as is."""
    kw = {} if max_steps is None else {"max_steps": max_steps}
    res = solver.run(resume_from=resume_from, **kw)
    if not hasattr(solver, "gather_state"):
        return res
    return finish(solver, res)


def finish(solver, res):
    """The global U, V, S of a distributed run ``res`` on every rank (collective) and the solver's mpi block kept
    for :func:`mpi_block`; also for a run that ended otherwise than through :func:`run`."""
    comm = solver.comm
    U, V, S = solver.gather(solver.U), solver.gather(solver.V), solver.gather_state()
    U, V, S = comm.bcast((U, V, S), root=0)
    _LAST["report"] = solver.mpi_report()             # rank 0: the block; None elsewhere
    _LAST["distributed"] = True
    return dataclasses.replace(res, U=U, V=V, S=S)


def mpi_block(n_nodes, n_struts) -> dict:
    """``{"mpi": block}`` to merge into a summary (collective under MPI): the distributed solver's report of the
    last distributed run of this process (rank 0; ``{"mpi": None}`` elsewhere), else the replicated block of a
    lattice of ``n_nodes`` nodes and ``n_struts`` struts (csl_fem.distributed.report.mpi_summary); ``{}``
    serially, so a serial summary is unchanged."""
    from ..distributed.report import mpi_summary
    if _LAST["distributed"]:
        return {"mpi": _LAST["report"]}
    return mpi_summary(n_nodes, n_struts)
