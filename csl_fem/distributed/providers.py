"""Force providers (condensed FE regions, paper Sect. 5, eqs. (18)–(27)) in the distributed explicit loop.

Units: N, mm, s, tonne (forces N, velocities mm/s, energies N·mm).

A condensed FE region couples only a few lattice nodes — the masters of its interface ties (forward tie,
:class:`~csl_fem.fe.providers.CondensedFERegion`), the lattice slaves of its surface triangles (reverse tie,
:class:`~csl_fem.fe.providers.LatticeSlaveFERegion`) and the platen nodes its set-1 followers read. Its operator is
a small dense matrix that every rank already holds (the condensation is collective, its result identical on every
rank, csl_fem/fe/condensation.py). :class:`ProviderBridge` therefore runs every provider **replicated**: each rank
evaluates the whole provider, with the serial provider code, on a global-numbered view of the lattice arrays whose
rows of the coupled nodes ("provider nodes") are gathered once per step — one ``Allgatherv`` of U (6 doubles per
provider node) before the forces, and for providers that own DOFs (``controlled_dofs``, the reverse tie) one of
V^{n−1/2}, V^{n+1/2}, F, F_ext (24 doubles per node) after the free update — and each rank adds the provider forces
to, or takes the provider's velocities for, the DOFs it owns. The provider sees the serial inputs bit for bit, does
the serial operations, and its state (the FE interface DOFs, the set-1 work, the energies) evolves identically on
every rank: forces, velocities, ``energy()``, ``external_work()`` and ``record()`` are the serial ones bit for bit.

The one O(n_if²) part of a provider's step, its dense product P = A [h; x] (eqs. (26)–(27) on the condensed
operator), is **split by rows** (``split=True``, the default with more than one rank): rank r keeps only rows
c_r:c_{r+1} of the per-step matrix (balanced consecutive blocks, bounds multiples of 16), computes them, and one
``Allgatherv`` of P (n_if doubles) gives every rank the whole product, from which the rest of the provider (forces
on the masters, E_FE, W_1, records) runs replicated as above. Each row is the same BLAS dot product wherever it is
computed, so the forces stay the serial bits (tested, ``tests/test_distributed.py``). Blocks rather than "the rows
of the masters a rank owns": a loading beam's masters lie on one or two ranks' parts, which would leave the product
there; and the replicated remainder needs the whole P anyway (its size is that of the U gather).

Cost per rank and step: rows/P × columns of the product, plus the gathers (O(provider nodes + n_if)); memory: the
row block of the per-step matrix, the condensed operator's blocks (A11, A13, A31, A33 — kept whole on every rank
for the output-step records and the static solve), the global-numbered views, (n, 6) doubles each (U; and V,
V^{n+1/2}, F, F_ext with a DOF-owning provider), of which only the provider nodes' rows are ever written. The
providers need the lattice model (``attach``), i.e. the solver built from a LatticeModel held by every rank.
"""
from __future__ import annotations

import numpy as np

from ..solver.explicit import constraining_providers

__all__ = ["ProviderBridge", "provider_nodes", "row_blocks"]


def provider_nodes(pv, n_nodes) -> np.ndarray:
    """Global lattice nodes a provider reads or acts on (sorted): the nonzero rows of its stiffness rows, the nodes
    of its ``controlled_dofs``, the masters of a forward tie, the slave nodes of a reverse tie, its followers'
    nodes. (The bridge checks on the first step that the provider's forces vanish elsewhere.)"""
    parts = [np.flatnonzero(np.any(np.asarray(pv.stiffness_rows()) != 0, axis=1))]
    dofs = pv.controlled_dofs() if hasattr(pv, "controlled_dofs") else None
    if dofs is not None:
        parts.append(np.asarray(dofs, dtype=np.int64).ravel() // 6)
    ties = getattr(pv, "ties", None)
    if getattr(pv, "tie", None) == "fe_slaves" and ties is not None:
        parts.append(np.asarray(ties.master_ids, dtype=np.int64))
    if getattr(pv, "slave_nodes", None) is not None:
        parts.append(np.asarray(pv.slave_nodes, dtype=np.int64))
    for f in getattr(pv, "followers", None) or ():
        parts.append(np.asarray(f.nodes, dtype=np.int64))
    g = np.unique(np.concatenate([np.asarray(p, dtype=np.int64).ravel() for p in parts]))
    if g.size and (g[0] < 0 or g[-1] >= n_nodes):
        raise ValueError(f"provider {getattr(pv, 'name', pv)!r}: lattice node {int(g[-1])} outside 0 … {n_nodes - 1}")
    return g


def row_blocks(n_rows, n_parts, align=16) -> np.ndarray:
    """Bounds c_0 = 0 ≤ c_1 ≤ … ≤ c_P = n_rows of P balanced consecutive row blocks, the inner ones multiples of
    ``align`` (so a block never cuts a BLAS kernel's group of rows)."""
    n, p, a = int(n_rows), int(n_parts), int(align)
    if p < 1 or a < 1 or n < 0:
        raise ValueError(f"row_blocks: n_rows = {n_rows}, n_parts = {n_parts}, align = {align}: need n_rows ≥ 0, "
                         "n_parts ≥ 1, align ≥ 1")
    c = np.array([min(n, int(round(r * n / p / a)) * a) for r in range(p + 1)], dtype=np.int64)
    c[-1] = n
    return np.maximum.accumulate(c)


class _RowGather:
    """gather(mine, full) of :meth:`CondensedRegionProvider.split_matvec`: Allgatherv of consecutive row blocks."""

    def __init__(self, comm, bounds):
        from mpi4py import MPI
        self.comm, self.MPI = comm, MPI
        self.counts = np.diff(bounds).astype(np.int64)
        self.displs = np.asarray(bounds[:-1], dtype=np.int64)

    def __call__(self, mine, full):
        self.comm.Allgatherv(mine, [full, (self.counts, self.displs), self.MPI.DOUBLE])


class _Gather:
    """Allgatherv of the owned rows (k doubles each) of a global node set onto every rank, in a fixed layout."""

    def __init__(self, comm, local, nodes, width):
        from mpi4py import MPI
        self.comm, self.MPI, self.width = comm, MPI, int(width)
        lk, pos = local.local_of(nodes)
        self.lk = lk                                     # local rows of my owned nodes of the set
        mine = np.asarray(nodes, dtype=np.int64)[pos]
        ids = comm.allgather(mine)
        self.ids = np.concatenate(ids) if ids else np.zeros(0, np.int64)   # global ids in receive order
        if self.ids.size != len(nodes):                  # pragma: no cover - construction invariant
            raise RuntimeError("provider nodes: every node must be owned by exactly one rank")
        self.counts = np.array([len(a) * self.width for a in ids], dtype=np.int64)
        self.displs = np.concatenate([[0], np.cumsum(self.counts)[:-1]]).astype(np.int64)
        self.send = np.zeros((len(lk), self.width))
        self.recv = np.zeros((self.ids.size, self.width))

    def __call__(self):
        """Gather ``self.send`` (filled by the caller) into ``self.recv`` (rows in the order of ``self.ids``)."""
        if self.comm.size > 1:
            self.comm.Allgatherv(self.send, [self.recv, (self.counts, self.displs), self.MPI.DOUBLE])
        else:
            self.recv[...] = self.send
        return self.recv


class ProviderBridge:
    """The providers of a distributed run (replicated, module docstring) on this rank's part ``local``.

    providers : the ForceProvider objects (identical on every rank, already attached to the model).
    n_nodes : number of lattice nodes.
    constrained : (n, 6) bool, the DOFs carrying boundary conditions (a provider's own DOFs may not).
    split : split each condensed provider's per-step product by rows over the ranks (module docstring); False keeps
        it whole on every rank (the earlier behaviour, for comparison).
    """

    def __init__(self, comm, local, providers, n_nodes, constrained, split=True):
        self.providers = list(providers)
        self.local = local
        n = int(n_nodes)
        self.nodes = np.unique(np.concatenate([provider_nodes(pv, n) for pv in self.providers]
                                              + [np.zeros(0, np.int64)]))
        self._constraining = constraining_providers(self.providers, constrained)   # the serial solver's checks
        self.U = np.zeros((n, 6))                          # global-numbered view: rows of self.nodes only
        self._gu = _Gather(comm, local, self.nodes, 6)
        self._uid = self._gu.ids
        own = local.local_of(self.nodes)
        self._own_l = own[0]                               # local rows of the owned provider nodes
        self._own_g = self.nodes[own[1]]                   # their global ids
        self._checked = False
        #: per provider, this rank's rows (lo, hi) of its per-step product and the product's row count
        self.matvec_rows = []
        for pv in self.providers:
            if not (split and comm.size > 1 and hasattr(pv, "split_matvec")):
                nr = int(getattr(pv, "matvec_rows", 0))
                self.matvec_rows.append((0, nr, nr))
                continue
            c = row_blocks(pv.matvec_rows, comm.size)
            pv.split_matvec(c[comm.rank], c[comm.rank + 1], _RowGather(comm, c))
            self.matvec_rows.append((int(c[comm.rank]), int(c[comm.rank + 1]), int(c[-1])))
        if self._constraining:
            self.V, self.Vn, self.F, self.Fext = (np.zeros((n, 6)) for _ in range(4))
            self._gv = _Gather(comm, local, self.nodes, 24)
            ctrl = np.unique(np.concatenate([np.asarray(pv.controlled_dofs(), dtype=np.int64).ravel()
                                             for pv in self._constraining]))
            k, pos = local.local_of(ctrl // 6)
            self._ctrl_l = k * 6 + ctrl[pos] % 6            # my owned controlled DOFs, local flat
            self._ctrl_g = ctrl[pos]                        # the same, global flat

    @property
    def constraining(self):
        return list(self._constraining)

    def forces(self, Uo, t, F, out):
        """``out`` (n_owned, 6) = F (this rank's lattice forces) + Σ providers' forces at U^n, t_n — the serial
        ``F += pv.forces(U, t)`` on the owned rows (N, N·mm). ``Uo``: the owned rows of U (mm, rad)."""
        g = self._gu
        np.take(Uo, g.lk, axis=0, out=g.send)
        self.U[self._uid] = g()
        np.copyto(out, F)
        for pv in self.providers:
            Fp = pv.forces(self.U, t)
            if not self._checked:
                nz = int(np.count_nonzero(np.asarray(Fp)[self.nodes]))
                if nz != int(np.count_nonzero(Fp)):
                    raise RuntimeError(f"provider {getattr(pv, 'name', pv)!r} acts on lattice nodes outside the ones "
                                       "it declares (stiffness rows, ties, followers, controlled DOFs): it cannot be "
                                       "run by the distributed solver")
            out[self._own_l] += Fp[self._own_g]
        self._checked = True
        return out

    def constrain(self, step, t, dt, C, V, Vn, F, Fext, a, b):
        """The DOF-owning providers' ``constrain_velocities`` on the gathered rows (the serial call with the serial
        inputs); this rank then takes the velocities of its owned controlled DOFs into ``Vn`` (mm/s)."""
        if not self._constraining:
            return
        g = self._gv
        lk = g.lk
        s = g.send
        s[:, 0:6], s[:, 6:12], s[:, 12:18], s[:, 18:24] = V[lk], Vn[lk], F[lk], Fext[lk]
        r = g()
        ids = g.ids
        self.V[ids], self.Vn[ids], self.F[ids], self.Fext[ids] = r[:, 0:6], r[:, 6:12], r[:, 12:18], r[:, 18:24]
        for pv in self._constraining:
            pv.constrain_velocities(step, t, dt, C, self.V, self.Vn, self.F, self.Fext, a, b)
        Vn.ravel()[self._ctrl_l] = self.Vn.ravel()[self._ctrl_g]

    def energies(self):
        """(E_extra, W_prov): Σ energy() and Σ external_work() of the providers in the serial order (N·mm)."""
        E = 0.0
        W = 0.0
        for pv in self.providers:
            E += pv.energy()
            W += pv.external_work()
        return E, W
