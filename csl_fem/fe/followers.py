"""Follower DOFs: set-1 DOFs of a condensed FE region that follow a rigid lattice platen — docs/fe_coupling.md,
"Follower DOFs" (paper Sect. 5, eqs. (21)–(27): the kinematic set 1 of the condensation).

Units: displacements mm, forces N.

* :class:`Follower` — which set-1 DOFs follow which lattice nodes along which component, with which weights;
* :func:`follower_gather` / :func:`follower_scatter` — the per-step Numba kernels over the followers' flattened
  lattice DOFs (CSR pointers over the followers): u_f = Σ_i w_i U.flat[dof_i] and F.flat[dof_i] += w_i P_f (the
  transpose, so the coupled operator stays symmetric and the energy consistent).
"""
from __future__ import annotations

import numpy as np

from csl_fem.fe.master_slave import HAVE_NUMBA as _HAVE_NUMBA

__all__ = ["Follower", "follower_gather", "follower_scatter"]


class Follower:
    """Set-1 DOFs of an FE region that follow a rigid lattice platen (docs/fe_coupling.md, "Follower DOFs").

    The FE kinematic DOFs ``dofs`` (indices into set 1 of the condensed operator, eqs. (21)–(27)) all take the value
    u_f = Σ_i w_i U[n_i, c] of the lattice nodes n_i = ``nodes`` along ``component`` c (weights w_i summing to 1;
    default w_i = m_i / Σ m, the nodal masses, set when the provider is attached to the lattice model).  Under a
    rotation-locked :class:`~csl_fem.solver.bcs.Platen` on those nodes along c every U[n_i, c] is the platen
    displacement δ, so u_f = δ.  The FE force on them, P_f = Σ_{k ∈ dofs} P_1,k [N], goes back to the same lattice
    DOFs as w_i P_f (internal force; the transpose of the tie, so the coupled operator stays symmetric and the
    energy consistent).  The platen's reaction and, under load control, its motion then include the FE part with
    no solver change; mass weights give every platen node the same Gershgorin quotient.

    Units: displacements mm, forces N.
    """

    def __init__(self, dofs, nodes, component: int, weights=None, name: str = "follower"):
        self.dofs = np.unique(np.asarray(dofs, dtype=np.int64).ravel())
        self.nodes = np.asarray(nodes, dtype=np.int64).ravel()
        if self.dofs.size == 0:
            raise ValueError(f"follower '{name}': no set-1 DOFs")
        if self.nodes.size == 0 or np.unique(self.nodes).size != self.nodes.size:
            raise ValueError(f"follower '{name}': the lattice nodes must be a non-empty set without repeats")
        if int(component) not in (0, 1, 2):
            raise ValueError(f"follower '{name}': component = {component!r} is invalid: use 0, 1 or 2")
        self.component = int(component)
        self.name = str(name)
        self.weights = None
        if weights is not None:
            self.set_weights(weights)

    def set_weights(self, weights) -> None:
        w = np.asarray(weights, dtype=float).ravel()
        if w.shape != self.nodes.shape or not np.all(np.isfinite(w)) or abs(w.sum() - 1.0) > 1e-9:
            raise ValueError(f"follower '{self.name}': weights must have one finite entry per node and sum to 1")
        self.weights = w

    def set_mass_weights(self, mass) -> None:
        m = np.asarray(mass, dtype=float)[self.nodes]
        self.set_weights(m / m.sum())

    @property
    def flat_dofs(self) -> np.ndarray:
        """The lattice DOFs 6 n_i + c (into U.ravel())."""
        return 6 * self.nodes + self.component



def _fol_gather_kernel(Uf, dofs, w, ptr, xf):
    """u_f = Σ_i w_i U.flat[dof_i] for each follower f (CSR ptr over followers)."""
    for j in range(ptr.size - 1):
        a = 0.0
        for k in range(ptr[j], ptr[j + 1]):
            a += w[k] * Uf[dofs[k]]
        xf[j] = a


def _fol_scatter_kernel(Ff, dofs, w, ptr, pf):
    """F.flat[dof_i] += w_i P_f: the follower force back to its platen nodes (the transpose of the gather)."""
    for j in range(ptr.size - 1):
        p = pf[j]
        for k in range(ptr[j], ptr[j + 1]):
            Ff[dofs[k]] += w[k] * p




if _HAVE_NUMBA:  # pragma: no branch
    import numba as _nb
    follower_gather = _nb.njit(cache=True)(_fol_gather_kernel)
    follower_scatter = _nb.njit(cache=True)(_fol_scatter_kernel)
else:  # pragma: no cover
    follower_gather, follower_scatter = _fol_gather_kernel, _fol_scatter_kernel
