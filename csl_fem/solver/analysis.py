"""Static and modal analysis of the elastic lattice coupled to condensed FE regions — paper Sect. 5, eqs. (14)–(27).

Units: N, mm, s, tonne (stiffness N/mm, angular frequency rad/s).

One place for the linear-elastic reference problems of a scene (the lattice with the elastic law, eq. (10) with
ω = 0, and any number of condensed FE providers in either tie direction):

* :func:`coupled_stiffness` — K = K_lattice + Σ Pmᵀ A Pm and f = −Σ Pmᵀ A_31 U_1(t) over the lattice DOFs (forward
  ties, followers included);
* :func:`reduced_system` — the same in the coordinates of the explicit loop when reverse ties are present (the FE
  interface DOFs u_FE are unknowns, the slave lattice translations u_L = N u_FE are not): a :class:`ReducedSystem`;
* :func:`coupled_static_solution` — the static solution K U = f with held DOFs; it also puts every reverse-tie
  provider in the static state (:meth:`~csl_fem.fe.providers.LatticeSlaveFERegion.set_static_state`), so that
  ``provider.forces(U, t)``, ``reaction()`` and ``record()`` describe the solution;
* :func:`coupled_omega_max` — ω_max of the free coupled system (the true critical step is 2/ω_max), both tie
  directions (reverse: with the lumped M_FE the loop integrates);
* :func:`frequency_range` — (ω_min, ω_max) with held DOFs.

Providers are used through their public static terms only: ``tie``, ``static_terms(t)`` (forward) and
``reverse_static_terms(t)``, ``attach(model)``, ``dof_mass()`` (reverse).
"""
from __future__ import annotations

import typing

import numpy as np

from csl_fem.lattice.matrices import lattice_stiffness, mass_inverse_sqrt
from csl_fem.threads import interruptible, one_blas_thread

__all__ = ["ReducedSystem", "coupled_stiffness", "reduced_system", "coupled_static_solution", "coupled_omega_max",
           "frequency_range", "is_reverse_tie"]


class ReducedSystem(typing.NamedTuple):
    """The coupled elastic system in the reduced coordinates q of the explicit loop (see :func:`reduced_system`).

    Attributes:
        K: K_r = Tᵀ K_aug T (n_q × n_q, CSR) [N/mm, N, N·mm].
        f: f_r = Tᵀ f_aug (n_q,) [N, N·mm] at the time t it was built for.
        T: z = T q (n_aug × n_q, CSR), z = [lattice DOFs (6 n); u_FE of each reverse provider (3 k_p)].
        keep: (n_q,) sorted indices into z of the reduced DOFs (z without the slave translations).
        offsets: per provider, the first index in z of its u_FE (None for forward ties).
    """

    K: typing.Any
    f: np.ndarray
    T: typing.Any
    keep: np.ndarray
    offsets: list


def is_reverse_tie(pv) -> bool:
    """True for a provider whose lattice nodes follow its FE interface (``pv.tie == "lattice_slaves"``)."""
    return getattr(pv, "tie", "fe_slaves") == "lattice_slaves"


def coupled_stiffness(model, providers, t: float = 0.0):
    """K = K_lattice + Σ Φᵀ A_33 Φ (sparse) and f = −Σ Φᵀ A_31 U_1(t) over the lattice DOFs (FE-slave ties only;
    :func:`reduced_system` handles reverse ties)."""
    import scipy.sparse as sp
    K = lattice_stiffness(model)
    f = np.zeros(6 * model.n_nodes)
    for pv in providers:
        if is_reverse_tie(pv):
            raise TypeError(f"provider '{pv.name}' ties lattice nodes to its FE interface (tie='lattice_slaves'): "
                            "its FE DOFs are unknowns of the system; use reduced_system(model, providers, t) "
                            "(csl_fem.solver.analysis), or coupled_static_solution / coupled_omega_max / "
                            "frequency_range, which handle both tie directions")
        Pm, A33, f3 = pv.static_terms(t)
        cols = np.unique(Pm.tocoo().col)             # master translation DOFs
        sub = Pm.tocsc()[:, cols].toarray()          # (n3, nc)
        Kc = sub.T @ (A33 @ sub)                     # (nc, nc) dense
        nc = len(cols)
        K = K + sp.csr_matrix((Kc.ravel(), (np.repeat(cols, nc), np.tile(cols, nc))), shape=K.shape)
        f -= Pm.T @ f3
    return K.tocsr(), f


def reduced_system(model, providers, t: float = 0.0) -> ReducedSystem:
    """The coupled elastic system in the coordinates of the explicit loop.

    Augmented DOFs z = [lattice DOFs (6 n); u_FE of each reverse-tie provider (3 k_p)], K_aug = blockdiag(K_lattice
    + Σ_fwd Φᵀ A_33 Φ, A_33 of each reverse provider), f_aug = [−Σ_fwd Φᵀ A_31 U_1; −A_31 U_1 of each reverse
    provider].  The reduced DOFs q are z without the slave translations of the reverse ties (``keep``, sorted
    indices into z), z = T q with u_L = N u_FE.  Returns (K_r = Tᵀ K_aug T, f_r = Tᵀ f_aug, T, keep, offsets) with
    offsets[p] the first augmented index of reverse provider p's u_FE (None for the others).
    """
    import scipy.sparse as sp
    providers = list(providers)
    fwd = [pv for pv in providers if not is_reverse_tie(pv)]
    rev = [pv for pv in providers if is_reverse_tie(pv)]
    K_L, f_L = coupled_stiffness(model, fwd, t)
    n6 = 6 * model.n_nodes
    offsets, blocks, fs = [], [K_L], [f_L]
    o = n6
    for pv in providers:
        if is_reverse_tie(pv):
            offsets.append(o)
            _, _, A33, f3 = pv.reverse_static_terms(t)
            blocks.append(sp.csr_matrix(A33))
            fs.append(-f3)
            o += A33.shape[0]
        else:
            offsets.append(None)
    na = o
    K_aug = sp.block_diag(blocks, format="csr")
    f_aug = np.concatenate(fs)
    slave_rows = []
    rows, cols, vals = [], [], []
    for pv, off in zip(providers, offsets):
        if off is None:
            continue
        N, sl, _, _ = pv.reverse_static_terms(t)
        Nc = N.tocoo()
        for c in range(3):
            rows.append(6 * sl[Nc.row] + c)
            cols.append(off + 3 * Nc.col + c)
            vals.append(Nc.data)
        slave_rows.append((6 * sl[:, None] + np.arange(3)[None, :]).ravel())
    srows = np.concatenate(slave_rows) if slave_rows else np.zeros(0, dtype=np.int64)
    if np.unique(srows).size != srows.size:
        raise ValueError("a lattice node is tied to two FE regions")
    keep = np.setdiff1d(np.arange(na), srows)
    red = np.full(na, -1, dtype=np.int64)
    red[keep] = np.arange(keep.size)
    r_all = np.concatenate([keep] + rows)
    c_all = np.concatenate([np.arange(keep.size)] + [red[c] for c in cols])
    v_all = np.concatenate([np.ones(keep.size)] + vals)
    T = sp.csr_matrix((v_all, (r_all, c_all)), shape=(na, keep.size))
    K_r = (T.T @ K_aug @ T).tocsr()
    f_r = T.T @ f_aug
    return ReducedSystem(K_r, f_r, T, keep, offsets)


def _reduced_fixed(keep, fixed):
    """Positions in the reduced coordinates of the lattice DOFs ``fixed`` (same order); a tied DOF raises."""
    fixed = np.zeros(0, dtype=np.int64) if fixed is None else np.asarray(fixed, dtype=np.int64).ravel()
    pos = np.searchsorted(keep, fixed)
    bad = (pos >= keep.size) | (keep[np.minimum(pos, keep.size - 1)] != fixed)
    if np.any(bad):
        d = int(fixed[np.flatnonzero(bad)[0]])
        raise ValueError(f"DOF {d % 6} of lattice node {d // 6} is fixed but tied to an FE interface (reverse tie)")
    return pos


@one_blas_thread
def coupled_static_solution(model, providers=(), fixed=None, t: float = 0.0, values=None, return_fe: bool = False):
    """Static elastic solution U (n, 6) of the lattice + condensed FE regions at time t.

    K U = f with K = K_lattice + Σ Φᵀ A_33 Φ, f = −Σ Φᵀ A_31 U_1(t); ``fixed`` (global DOF indices 6 i + d) are
    held at ``values`` (same length, default 0).  The reduced system must be non-singular (pin rigid modes).
    With reverse ties (lattice nodes as slaves of the FE interface) the system is solved in the loop's reduced
    coordinates (:func:`reduced_system`) and ``return_fe=True`` also returns the list of each provider's u_FE
    (n3_nodes, 3) (None for FE-slave ties).  Each reverse-tie provider is put in that static state
    (``set_static_state(u_FE, t)``): its own FE DOFs are not a function of U, so without it
    ``pv.forces(U, t)`` / ``pv.reaction()`` would describe u_FE = 0.  A run that then starts from rest with the same
    provider starts afresh.
    """
    import scipy.sparse.linalg as spla
    providers = list(providers)
    if any(is_reverse_tie(pv) for pv in providers):
        K, f, T, keep, offsets = reduced_system(model, providers, t)
        n = K.shape[0]
        pos = _reduced_fixed(keep, fixed)
        q = np.zeros(n)
        if values is not None:
            q[pos] = np.broadcast_to(np.asarray(values, dtype=float).ravel(), pos.shape)
        fx = np.unique(pos)
        free = np.setdiff1d(np.arange(n), fx)
        rhs = f[free] - K[free][:, fx] @ q[fx]
        q[free] = interruptible(spla.spsolve, K[free][:, free].tocsc(), rhs)
        z = T @ q
        U = z[:6 * model.n_nodes].reshape(-1, 6)
        ufe = [None if o is None else z[o:o + pv.op.n3].reshape(-1, 3) for pv, o in zip(providers, offsets)]
        for pv, u in zip(providers, ufe):
            if u is not None:
                pv.set_static_state(u, t)      # forces(U, t), reaction(), record() now describe this solution
        if not return_fe:
            return U
        return U, ufe
    K, f = coupled_stiffness(model, providers, t)
    n = K.shape[0]
    fixed = np.zeros(0, dtype=np.int64) if fixed is None else np.asarray(fixed, dtype=np.int64).ravel()
    u = np.zeros(n)
    if values is not None:
        vals = np.broadcast_to(np.asarray(values, dtype=float).ravel(), fixed.shape)
        u[fixed] = vals
    fixed = np.unique(fixed)
    free = np.setdiff1d(np.arange(n), fixed)
    rhs = f[free] - K[free][:, fixed] @ u[fixed]
    u[free] = interruptible(spla.spsolve, K[free][:, free].tocsc(), rhs)
    if return_fe:
        return u.reshape(-1, 6), [None] * len(providers)
    return u.reshape(-1, 6)


def _reduced_mass_inverse_sqrt(model, providers, keep):
    """L⁻¹ of the loop's reduced coordinates: the lattice blocks and, for each reverse provider, 1/√M_FE on its FE
    interface DOFs (its ``dof_mass()``, the lumped mass the explicit loop integrates), restricted to ``keep``."""
    import scipy.sparse as sp
    fe_inv = []
    for pv in providers:
        if is_reverse_tie(pv):
            pv.attach(model)
            fe_inv.append(np.repeat(1.0 / np.sqrt(pv.dof_mass()), 3))
    return sp.block_diag([mass_inverse_sqrt(model), sp.diags(np.concatenate(fe_inv))], format="csr")[keep][:, keep]


def coupled_omega_max(model, providers=(), t: float = 0.0, tol: float = 1e-8, seed=None) -> float:
    """Highest angular frequency [rad/s] of the free elastic lattice + condensed FE regions (ARPACK, as
    :func:`frequency_range` without its shift-invert solve for ω_min).  FE-slave ties (followers included):
    K = K_lattice + Σ Pmᵀ A Pm of :func:`coupled_stiffness` with the lattice mass; reverse ties: the loop's reduced
    coordinates (:func:`reduced_system`) with the lumped M_FE of the FE interface DOFs (``dof_mass()``).  No DOF is
    held, so it bounds the ω_max of the constrained loop from above (a constraint only restricts the Rayleigh
    quotient); damage only lowers the stiffness.  The true critical step of the central-difference scheme is
    2/ω_max.  ``seed``: a fixed ARPACK start vector (reproducible to the last bit, e.g. serial against MPI runs);
    None: ARPACK's random one."""
    import scipy.sparse.linalg as spla
    providers = list(providers)
    if any(is_reverse_tie(pv) for pv in providers):
        K, _, _, keep, _ = reduced_system(model, providers, t)
        Li = _reduced_mass_inverse_sqrt(model, providers, keep)
    else:
        K, _ = coupled_stiffness(model, providers, t)
        Li = mass_inverse_sqrt(model)
    Kt = (Li @ K @ Li.T).tocsr()
    Kt = 0.5 * (Kt + Kt.T)
    v0 = None if seed is None else np.random.default_rng(seed).standard_normal(Kt.shape[0])
    return float(np.sqrt(spla.eigsh(Kt, k=1, which="LA", return_eigenvectors=False, tol=tol, v0=v0)[0]))


def frequency_range(model, providers=(), fixed=None, t: float = 0.0, rigid_tol: float = 1e-8):
    """(ω_min, ω_max) [rad/s] of the coupled system K − ω² M on the free DOFs (ARPACK).

    ω_min is the lowest *elastic* frequency: up to 6 rigid-body (zero) modes left by ``fixed`` are skipped
    (eigenvalues below ``rigid_tol`` · ω_max²).  The true critical step of the central-difference scheme is
    2/ω_max (the solver's Gershgorin step is a lower bound of it); C = 2 ω_min critically damps the lowest mode."""
    import scipy.sparse.linalg as spla
    providers = list(providers)
    if any(is_reverse_tie(pv) for pv in providers):
        # reduced coordinates of the loop: the FE interface DOFs carry the lumped M_FE of the reverse provider
        K, _, _, keep, _ = reduced_system(model, providers, t)
        Li = _reduced_mass_inverse_sqrt(model, providers, keep)
        fixed = np.unique(_reduced_fixed(keep, fixed))
    else:
        K, _ = coupled_stiffness(model, providers, t)
        Li = mass_inverse_sqrt(model)
        fixed = np.zeros(0, dtype=np.int64) if fixed is None else np.unique(np.asarray(fixed, dtype=np.int64))
    n = K.shape[0]
    free = np.setdiff1d(np.arange(n), fixed)
    # M = L Lᵀ blockwise → K̃ = L⁻¹ K L⁻ᵀ (standard symmetric problem)
    Kt = (Li @ K @ Li.T).tocsr()[free][:, free]
    Kt = (0.5 * (Kt + Kt.T)).tocsc()
    wmax2 = float(spla.eigsh(Kt, k=1, which="LA", return_eigenvectors=False, tol=1e-10)[0])
    shift = 1e-6 * wmax2 * 1e-3
    lam = np.sort(spla.eigsh(Kt, k=min(7, Kt.shape[0] - 1), sigma=-shift, which="LM", return_eigenvectors=False,
                             tol=1e-10))
    el = lam[lam > rigid_tol * wmax2]
    wmin2 = float(el[0]) if el.size else 0.0
    return float(np.sqrt(wmin2)), float(np.sqrt(wmax2))
