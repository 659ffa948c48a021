"""MPI context of a run (one job: who writes the outputs).

The lattice loop is replicated on every rank (the meso-structure and the explicit step are deterministic, tested
equal across ranks); FE regions are assembled and condensed over ``MPI.COMM_WORLD`` (csl_fem.fe). Only rank 0
writes files and prints, so a problem script gives the same result files under ``mpirun -n 2`` as serially.
"""
from __future__ import annotations

__all__ = ["rank", "size", "is_root", "root_only"]


def _comm():
    try:
        from mpi4py import MPI
    except ImportError:  # pragma: no cover - mpi4py is a declared dependency
        return None
    return MPI.COMM_WORLD


def rank() -> int:
    c = _comm()
    return 0 if c is None else c.rank


def size() -> int:
    c = _comm()
    return 1 if c is None else c.size


def is_root() -> bool:
    return rank() == 0


def root_only(value):
    """``value`` on rank 0, None elsewhere (for output paths: only rank 0 writes)."""
    return value if is_root() else None
