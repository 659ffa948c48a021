"""The two inputs of the distributed lattice solver (csl_fem.distributed.solver): the lattice from a model held by
every rank (its part cut from it), or from a meso-structure HDF5 file read per rank. Units: N, mm, s, tonne (MPa).

Each source gives the solver the same things — the partition, the rank's local part (owned + ghost nodes, the
struts and tetrahedra touching them), the stiffness and node rows of that part, the global sums the exact-energy
mode needs — so that the solver's loop is the same for both.
"""
from __future__ import annotations

import numpy as np

from .forces import make_partition
from .local import local_part, local_part_h5, local_stiffness_rows
from .partition import METHODS, Partition, partition_nodes, partition_stats


class ModelSource:
    """The lattice from a :class:`~csl_fem.lattice.model.LatticeModel` held by every rank (its part is cut from it)."""

    def __init__(self, model):
        self.model = model
        self.n_nodes, self.n_struts = model.n_nodes, model.n_struts
        self.alpha = model.material.alpha

    def partition(self, comm, partition):
        return make_partition(self.model, comm, partition)

    def local(self, part, rank):
        return local_part(self.model, part, rank)

    def stiffness_rows(self, L):
        sl = L.strut_ids
        m = self.model
        return local_stiffness_rows(L, lambda i0, i1: m.meso.m_dir[sl[i0:i1]], lambda i0, i1: m.length[sl[i0:i1]],
                                    self.alpha)

    def node_rows(self, J):
        return self.model.mass[J], self.model.x[J]

    def axis_mean(self, a):
        return self.model.x[:, a].mean()

    def exact_globals(self):
        return self.model.mass, self.model.inertia, self.model.volume

    def power_dt_crit(self, extra_rows=None):
        return self.model.critical_time_step(extra_rows, method="power")

    def length_of(self, ids):
        return self.model.length[ids]

    def close(self):
        pass


class H5Source:
    """The lattice from a meso-structure HDF5 file (:mod:`csl_fem.io.meso_h5`): each rank reads its part only.
    Rank 0 reads the strut connectivity (8 B per strut) to partition, and, in ``energies="exact"`` mode, the node
    masses and strut volumes (the serial sums); every rank holds the owner array (4 B per node)."""

    def __init__(self, path, comm, material, mass_scale, use_confinement):
        from ..io.meso_h5 import MesoH5
        from ..lattice.material import CSLMaterial
        self.h5 = path if isinstance(path, MesoH5) else MesoH5(path)
        self.comm = comm
        self.material = material or CSLMaterial()
        if not (np.isfinite(mass_scale) and mass_scale > 0):
            raise ValueError(f"mass_scale = {mass_scale!r} is invalid: it must be > 0")
        self.rho = self.material.density * mass_scale
        self.mass_scale, self.use_confinement = mass_scale, use_confinement
        self.n_nodes, self.n_struts = self.h5.n_nodes, self.h5.n_struts
        self.alpha = self.material.alpha

    def partition(self, comm, partition):
        """The Partition into comm.size parts, computed (or checked) on rank 0 from the struts and broadcast."""
        n, P = self.n_nodes, comm.size
        if isinstance(partition, str):
            if partition not in METHODS:           # checked on every rank (rank 0 alone would leave the others waiting)
                raise ValueError(f"partition = {partition!r} is invalid: use one of {METHODS}, a Partition or an "
                                 "(n,) owner array")
            if partition == "ptscotch":
                from petsc4py import PETSc  # noqa: F401  PetscInitialize is collective on COMM_WORLD: all ranks import
            p = None
            if comm.rank == 0:
                struts = self.h5.read("struts")
                p = partition_nodes(struts, P, partition, n_nodes=n)
                del struts
            return comm.bcast(p, root=0)
        part = np.asarray(getattr(partition, "part", partition), dtype=np.int32)
        if part.shape != (n,) or part.min() < 0 or part.max() >= P:
            raise ValueError(f"partition: expected ({n},) owner ranks in 0 … {P - 1}, got shape {part.shape}")
        ref = comm.bcast(part if comm.rank == 0 else None, root=0)
        from mpi4py import MPI
        if not comm.allreduce(int(np.array_equal(ref, part)), op=MPI.MIN):
            raise ValueError("partition: the ranks were given different partitions")
        if isinstance(partition, Partition):
            return partition
        p = partition_stats(part, self.h5.read("struts"), n, P) if comm.rank == 0 else None
        return comm.bcast(p, root=0)

    def local(self, part, rank):
        return local_part_h5(self.h5, part, rank, material=self.material, mass_scale=self.mass_scale,
                             use_confinement=self.use_confinement)

    def stiffness_rows(self, L):
        sl = L.strut_ids
        h = self.h5
        return local_stiffness_rows(L, lambda i0, i1: h.rows("m_dir", sl[i0:i1]),
                                    lambda i0, i1: h.rows("length", sl[i0:i1]), self.alpha)

    def node_rows(self, J):
        return self.rho * self.h5.rows("cell_volume", J), np.ascontiguousarray(self.h5.rows("x", J), dtype=float)

    def axis_mean(self, a):
        # collective: every rank sets up the same boundary conditions in the same order
        return self.comm.bcast(self.h5.axis_mean(a) if self.comm.rank == 0 else None, root=0)

    def exact_globals(self):
        h = self.h5
        return (self.rho * h.read("cell_volume"), self.rho * h.read("cell_inertia"),
                h.read("area") * h.read("length"))

    def length_of(self, ids):
        return self.h5.rows("length", ids)

    def power_dt_crit(self, extra_rows=None):
        raise ValueError("dt_estimate = 'power' needs the whole lattice (a power iteration on M⁻¹K): with a "
                         "meso-structure file use dt_estimate='bound'")

    def close(self):
        self.h5.close()
