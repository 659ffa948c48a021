"""Ghost exchange of the node displacements/rotations U (n, 6) [mm, rad] once per step, over MPI.

Two transports with the same result:

* ``"neighbor"`` (default) — a distributed graph communicator (``Create_dist_graph_adjacent``: sources = the ranks
  owning my ghosts, destinations = the ranks that need my nodes) and one ``Neighbor_alltoallv`` per exchange,
  received in place into the ghost rows of U (ghosts are numbered by owner, so each neighbour's block is contiguous);
* ``"p2p"`` — persistent point-to-point requests (``Send_init``/``Recv_init`` bound to the send buffer and to the
  ghost rows of one U array; ``Startall``/``Waitall`` per exchange).

Which owned rows each neighbour needs is agreed once at setup (each rank sends the owners the global ids of its
ghosts). ``time_s``/``count`` accumulate the wall time spent in :meth:`GhostExchange.exchange`.
"""
from __future__ import annotations

import time

import numpy as np

__all__ = ["GhostExchange"]


class GhostExchange:
    """Fills the ghost rows of a local (nl, c) float64 array from their owners (c = 6 for U).

    local : :class:`~csl_fem.distributed.local.LocalLattice` of this rank; comm : an mpi4py communicator whose size
    is the number of parts and whose rank is ``local.rank``.
    """

    def __init__(self, local, comm, method="neighbor", columns=6):
        from mpi4py import MPI
        if method not in ("neighbor", "p2p"):
            raise ValueError(f"method = {method!r} is invalid: use 'neighbor' or 'p2p'")
        if comm.size != local.n_parts or comm.rank != local.rank:
            raise ValueError(f"the communicator (rank {comm.rank} of {comm.size}) does not match the local part (rank "
                             f"{local.rank} of {local.n_parts} parts)")
        self.MPI = MPI
        self.comm = comm
        self.method = method
        self.c = int(columns)
        self.n_owned = local.n_owned
        self.n_local = local.n_local
        # receive side: ghosts grouped by owner
        owners, rstart, rcount = np.unique(local.ghost_owner, return_index=True, return_counts=True)
        self.sources = owners.astype(int).tolist()
        self.rcount = rcount.astype(np.int64)
        self.rstart = rstart.astype(np.int64)
        # tell each owner which of its nodes I need (global ids); receive the requests of the others
        ghosts = local.nodes[local.n_owned:]
        req = [np.zeros(0, dtype=np.int64) for _ in range(comm.size)]
        for o, s, c in zip(self.sources, self.rstart, self.rcount):
            req[o] = np.ascontiguousarray(ghosts[s:s + c], dtype=np.int64)
        got = comm.alltoall(req)
        self.destinations = [r for r in range(comm.size) if len(got[r])]
        send_lists = []
        for r in self.destinations:
            k, pos = local.local_of(got[r], owned_only=True)
            if len(pos) != len(got[r]):
                raise RuntimeError(f"rank {comm.rank}: rank {r} asks for nodes this rank does not own")
            send_lists.append(k)
        self.send_idx = (np.concatenate(send_lists) if send_lists else np.zeros(0, dtype=np.int64)).astype(np.int64)
        self.scount = np.array([len(k) for k in send_lists], dtype=np.int64)
        self.sstart = np.concatenate([[0], np.cumsum(self.scount)[:-1]]).astype(np.int64) if send_lists else \
            np.zeros(0, dtype=np.int64)
        self.sendbuf = np.zeros((len(self.send_idx), self.c))
        self.time_s = 0.0
        self.count = 0
        self._bound = None
        if method == "neighbor":
            self.graph = comm.Create_dist_graph_adjacent(self.sources, self.destinations, reorder=False)
            c = self.c
            self._s_spec = ((self.scount * c).tolist(), (self.sstart * c).tolist())
            self._r_spec = ((self.rcount * c).tolist(), (self.rstart * c).tolist())
        else:
            self.graph = None
            self._reqs = None

    @property
    def bytes_sent(self) -> int:
        """Bytes this rank sends per exchange."""
        return int(self.sendbuf.nbytes)

    @property
    def bytes_received(self) -> int:
        """Bytes this rank receives per exchange."""
        return int((self.n_local - self.n_owned) * self.c * 8)

    def _bind(self, U):
        MPI = self.MPI
        ghost = U[self.n_owned:]
        reqs = []
        for o, s, c in zip(self.sources, self.rstart, self.rcount):
            reqs.append(self.comm.Recv_init([ghost[s:s + c], MPI.DOUBLE], source=o, tag=77))
        for r, s, c in zip(self.destinations, self.sstart, self.scount):
            reqs.append(self.comm.Send_init([self.sendbuf[s:s + c], MPI.DOUBLE], dest=r, tag=77))
        self._reqs = reqs
        self._bound = U

    def exchange(self, U):
        """Overwrite the ghost rows U[n_owned:] with the owners' values (U: local (nl, c), C-contiguous)."""
        if U.shape != (self.n_local, self.c) or not U.flags.c_contiguous or U.dtype != np.float64:
            raise ValueError(f"U must be a C-contiguous float64 array of shape ({self.n_local}, {self.c}), got "
                             f"{U.dtype} {U.shape}")
        t0 = time.perf_counter()
        np.take(U, self.send_idx, axis=0, out=self.sendbuf)
        if self.method == "neighbor":
            MPI = self.MPI
            self.graph.Neighbor_alltoallv([self.sendbuf, self._s_spec, MPI.DOUBLE],
                                          [U[self.n_owned:], self._r_spec, MPI.DOUBLE])
        else:
            if self._bound is not U:
                if self._reqs:
                    for r in self._reqs:
                        r.Free()
                self._bind(U)
            if self._reqs:
                self.MPI.Prequest.Startall(self._reqs)
                self.MPI.Request.Waitall(self._reqs)
        self.time_s += time.perf_counter() - t0
        self.count += 1
        return U

    def free(self):
        """Release the communicator / persistent requests."""
        if self.graph is not None:
            self.graph.Free()
            self.graph = None
        if self._bound is not None and self._reqs:
            for r in self._reqs:
                r.Free()
            self._reqs = None
            self._bound = None
