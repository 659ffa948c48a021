"""Strut fields of a distributed run as one ParaView dataset: a VTU piece per rank + a ``.pvtu`` per output time, and
the ``struts.pvd`` time collection (issue 12, item 4). Units: N, mm, s, tonne (crack opening mm, energies N·mm).

At each field output, rank r writes ``fields/struts_#####_r<r>.vtu`` (meshio, atomically): its **owned** struts
(``LocalLattice.strut_owned``: each strut is owned by the rank owning its first node, so the pieces hold every
strut exactly once) as lines between the local nodes they use — owned nodes and ghosts, whose rows of U are those
of the current step's exchange — with the cell data of the serial writer (:func:`csl_fem.io.results.strut_fields`:
damage, crack_opening, dissipated, dissipated_normal, dissipated_tangential; the same elementwise operations on the
same inputs, hence the serial values bit for bit), the point data displacement and rotation, and ``strut_id`` /
``node_id``: the global strut and node ids (what a comparison with the serial ``struts_#####.vtu`` keys on).
Rank 0 writes ``fields/struts_#####.pvtu`` (the pieces, and the arrays' names and types) and ``struts.pvd``
(the .pvtu files with their times); ParaView opens the .pvd as one time series of the whole lattice. A node used
by struts of two ranks appears in both pieces (the points of a partitioned VTK dataset are per piece).
"""
from __future__ import annotations

import os
from types import SimpleNamespace

import meshio
import numpy as np

from ..io import atomic
from ..io.results import strut_fields

__all__ = ["DistributedFieldWriter", "piece_name"]

_VTK_TYPES = {np.dtype("float64"): "Float64", np.dtype("float32"): "Float32", np.dtype("int64"): "Int64",
              np.dtype("int32"): "Int32", np.dtype("int8"): "Int8", np.dtype("uint8"): "UInt8"}


def piece_name(k, rank) -> str:
    """File name of rank ``rank``'s piece of field output ``k``."""
    return f"struts_{k:05d}_r{rank}.vtu"


class DistributedFieldWriter:
    """Strut-field VTU pieces of this rank + (rank 0) the .pvtu / .pvd files (module docstring).

    outdir : the run's output directory (the same path on every rank; a shared file system under MPI).
    comm : the solver's communicator; local : this rank's :class:`~csl_fem.distributed.local.LocalLattice`;
    length_of : ids → the struts' lengths ℓ (mm), for the crack opening (the serial writer's ``model.length``).
    """

    def __init__(self, outdir, comm, local, length_of):
        self.comm = comm
        self.local = local
        self.dir = os.path.join(outdir, "fields")
        self.pvd = os.path.join(outdir, "struts.pvd")
        if comm.rank == 0:
            os.makedirs(self.dir, exist_ok=True)
        comm.Barrier()
        self.entries = []
        L = local
        own = np.flatnonzero(L.strut_owned)
        used, conn = np.unique(L.struts[own], return_inverse=True)
        self._own = own
        self._used = used                                      # local node rows the piece's points are
        self._conn = conn.reshape(-1, 2)
        ids = L.strut_ids[own]
        self._model_like = SimpleNamespace(P=np.ascontiguousarray(L.P[own]), g=L.g,
                                           length=np.asarray(length_of(ids), dtype=float),
                                           volume=np.ascontiguousarray(L.volume[own]))
        self._strut_ids = np.asarray(ids, dtype=np.int64)
        self._node_ids = np.asarray(L.nodes[used], dtype=np.int64)

    def write(self, t, U, S):
        """Write this rank's piece at time t (s) from the local U (nl, 6; ghost rows current, mm/rad) and S; rank 0
        also the .pvtu and the .pvd. Collective."""
        k = len(self.entries)
        f = strut_fields(self._model_like, S[self._own])
        cd = {name: [np.ascontiguousarray(v)] for name, v in f.items()}
        cd["strut_id"] = [self._strut_ids]
        Uu = U[self._used]
        pd = {"displacement": np.ascontiguousarray(Uu[:, :3]), "rotation": np.ascontiguousarray(Uu[:, 3:]),
              "node_id": self._node_ids}
        mesh = meshio.Mesh(np.ascontiguousarray(self.local.x[self._used]), [("line", self._conn)], point_data=pd,
                           cell_data=cd)
        with atomic.atomic_path(os.path.join(self.dir, piece_name(k, self.comm.rank))) as tmp:
            meshio.write(tmp, mesh, file_format="vtu")
        self.comm.Barrier()                                     # every piece is on disk before the .pvtu names it
        name = f"struts_{k:05d}.pvtu"
        if self.comm.rank == 0:
            atomic.write_text(os.path.join(self.dir, name), self._pvtu(k, pd, cd, mesh.points.dtype))
        self.entries.append((t, name))
        if self.comm.rank == 0:
            text = '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n<Collection>\n'
            for tt, nm in self.entries:
                text += f'<DataSet timestep="{tt:.9e}" file="fields/{nm}"/>\n'
            atomic.write_text(self.pvd, text + "</Collection>\n</VTKFile>\n")

    def _pvtu(self, k, pd, cd, pdtype):
        def arr(name, a):
            a = np.asarray(a)
            nc = 1 if a.ndim == 1 else a.shape[1]
            return f'    <PDataArray type="{_VTK_TYPES[a.dtype]}" Name="{name}" NumberOfComponents="{nc}"/>\n'
        text = ('<?xml version="1.0"?>\n<VTKFile type="PUnstructuredGrid" version="0.1" byte_order="LittleEndian">\n'
                '  <PUnstructuredGrid GhostLevel="0">\n   <PPointData>\n')
        text += "".join(arr(n, v) for n, v in pd.items())
        text += "   </PPointData>\n   <PCellData>\n"
        text += "".join(arr(n, v[0]) for n, v in cd.items())
        text += (f'   </PCellData>\n   <PPoints>\n    <PDataArray type="{_VTK_TYPES[np.dtype(pdtype)]}" '
                 'NumberOfComponents="3"/>\n   </PPoints>\n')
        text += "".join(f'   <Piece Source="{piece_name(k, r)}"/>\n' for r in range(self.comm.size))
        return text + "  </PUnstructuredGrid>\n</VTKFile>\n"
