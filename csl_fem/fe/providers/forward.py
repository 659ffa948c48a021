"""The forward tie: a condensed elastic FE region whose interface nodes follow lattice triangles — paper Sect. 5,
eqs. (18)–(27).

Units: N, mm, s, tonne (stiffness N/mm, energy N·mm).

:class:`CondensedFERegion` is a :class:`csl_fem.solver.provider.ForceProvider`, a sibling of the reverse tie
:class:`csl_fem.fe.providers.reverse.LatticeSlaveFERegion` (their common part:
:class:`csl_fem.fe.providers.base.CondensedRegionProvider`).  Every step n, at the lattice displacements U^n:

* U_3 = Φ u_M — the FE interface (slave) displacements from the translations of the lattice masters
  (eq. (18); lattice rotations are not tied);
* U_1 = U_1(t_n) — the prescribed displacements of the FE kinematic set (set 1): zero, a scalar history
  h(t) times a fixed direction d (e.g. the actuator patch of the steel beam moving along z), or a general
  callable t → (n1,);
* P_3 = A_31 U_1 + A_33 U_3 (eq. (27)) — the FE internal force at its interface; the masters receive
  Φᵀ P_3 as *internal* force (eq. (20)), i.e. ``forces()`` returns Φᵀ P_3 on the master translations;
* P_1 = A_11 U_1 + A_13 U_3 (eq. (26)) — the reactions of the kinematic set (the force the actuator applies
  to the FE region), recorded as ``<name>_reaction`` (summed along the loading axis) in ``record()``;
* E_FE = ½ [U_1; U_3]ᵀ A [U_1; U_3] — the stored energy (``energy()``), and
  W_1 = Σ ½ (P_1^{m} + P_1^{m+1})·(U_1^{m+1} − U_1^{m}) — the work of the kinematic set (``external_work()``),
  trapezoidal like the solver's own external work.  For a linear region the trapezoidal work of P_1 on U_1
  plus that of P_3 on U_3 is exactly ΔE_FE, so the solver's energy balance closes with the FE region in it.

With U_1 = h(t) d (the common case) everything except one dense matvec is O(n_3): b_3 = A_31 d and
a_11 = dᵀA_11 d are precomputed, so d·P_1 = h a_11 + b_3·U_3 and E_FE = ½ (U_3·P_3 + h d·P_1).  The matvec
is one ``np.dot`` of [b_3 | A_33] with the buffer [h; U_3] (no allocation per step, tested).  When the FE
interface is finer than the lattice face (n_3 > 3 n_M masters), the same product is reassociated once:
Φᵀ(A_33 Φ u_M + A_31 U_1) = K_M u_M + (Φᵀ A_31) U_1 with K_M = Φᵀ A_33 Φ, and the step costs (3 n_M)² instead
of n_3² (``space="master"``; ``"auto"`` picks the cheaper basis).
"""
from __future__ import annotations

import typing

import numpy as np

from csl_fem.fe.followers import follower_gather, follower_scatter
from csl_fem.fe.master_slave import (MasterSlaveTies, master_stiffness_bounds, scatter_to_masters,
                                     slave_displacements)
from csl_fem.fe.providers.base import CondensedRegionProvider

__all__ = ["CondensedFERegion"]


class CondensedFERegion(CondensedRegionProvider):
    """A statically condensed linear-elastic FE region tied to lattice masters (ForceProvider).

    (The FE-slave tie, ``tie = "fe_slaves"``; see :class:`LatticeSlaveFERegion` for the reverse one.)

    Args:
        op: the :class:`~csl_fem.fe.condensation.CondensedOperator` of the region.
        ties: master–slave ties whose slaves are the interface nodes of ``op`` in its order (slave s ↔
            interface node s, i.e. built from ``op.interface_coords``), masters = lattice nodes.
        kinematic_history: prescribed displacement of set 1 [mm]:
            ``None`` → U_1 ≡ 0 (a fixed support, or no set 1);
            a :class:`~csl_fem.solver.loading.PiecewiseLinear`, a number, (t, value) pairs or a callable
            t → float → U_1(t) = h(t) d (scalar mode);
            a callable t → (n1,) array → U_1(t) given in full (vector mode; one (n1+n)² matvec per step).
        axis: loading axis (0, 1, 2) of the scalar mode: d_k = 1 for the set-1 DOFs of component ``axis``,
            0 for the others (held at zero).  Default: the only kinematic component if there is one.  Also the
            axis along which ``<name>_reaction`` sums P_1.
        direction: (n1,) explicit direction d instead of ``axis`` (scalar mode).
        name: prefix of the history columns.
        rows: how :meth:`stiffness_rows` bounds the FE stiffness on the masters ("auto", "exact", "bound").
        followers: optional list of :class:`Follower`: set-1 DOFs that follow rigid lattice platens instead of a
            prescribed history (their work is the platen's, booked by the solver; ``external_work()`` counts the
            prescribed DOFs only).  The other set-1 DOFs follow ``kinematic_history`` (vector mode: an (n1_p,) array
            over those DOFs, in set-1 order).
        model: the lattice model (nodal masses for the default follower weights; else taken in :meth:`attach`).
        space: where the per-step matvec is done.  ``"slave"``: U_3 = Φ u_M, P_3 = A_31 U_1 + A_33 U_3, Φᵀ P_3
            (n_3² per step).  ``"master"``: the same product reassociated once, K_M = Φᵀ A_33 Φ and Φᵀ A_31 on the
            3 n_M master translations, so a step costs (3 n_M)² — the cheaper one when the FE interface is finer
            than the lattice face (n_3 > 3 n_M, e.g. a far-field block meshed finer than the lattice); P_3, U_3
            are then rebuilt on demand (output steps).  ``"auto"`` (default): the smaller of the two.

    History columns (``record()``): ``<name>_U1`` (h(t), or max |U_1| in vector mode), ``<name>_reaction``
    (Σ P_1 over the set-1 DOFs of ``axis``; d·P_1 if only ``direction`` is given), ``<name>_reaction_x|y|z``,
    ``<name>_P3_x|y|z`` (Σ P_3 over all interface nodes; per interface group ``<name>_<group>_P3_x|y|z`` when
    the region has several), ``<name>_u3_x|y|z`` (mean interface displacement, unweighted),
    ``<name>_energy`` (E_FE) and ``<name>_work`` (W_1).
    Sign convention: P_1, P_3 are forces applied *to* the FE region; in equilibrium Σ P_1 + Σ P_3 = 0.
    """

    tie = "fe_slaves"

    def __init__(self, op, ties: MasterSlaveTies, kinematic_history=None, *, axis: typing.Optional[int] = None,
                 direction: typing.Optional[np.ndarray] = None, name: str = "fe", rows: str = "auto",
                 space: str = "auto", followers=None, model=None):
        k = op.n3 // 3
        if rows not in ("auto", "exact", "bound"):
            raise ValueError(f"rows = {rows!r} is invalid: use 'auto', 'exact' or 'bound'")
        if space not in ("auto", "slave", "master"):
            raise ValueError(f"space = {space!r} is invalid: use 'auto', 'slave' or 'master'")
        self.rows_method = rows
        self._rows = None
        if ties.n_slaves != k:
            raise ValueError(f"FE region '{name}': the ties have {ties.n_slaves} slaves but the condensed operator "
                             f"has {k} interface nodes; build the ties from op.interface_coords")
        super().__init__(op, ties, ties.n_nodes, kinematic_history, axis=axis, direction=direction, name=name,
                         followers=followers)
        n1, n3 = op.n1, op.n3
        nf = len(self.followers)

        # ---- interface basis: slave DOFs (U3) or master translation DOFs (u_M); then the follower scalars u_f
        self._mids = np.ascontiguousarray(ties.master_ids)
        self._cols = (6 * self._mids[:, None] + np.arange(3)[None, :]).ravel()   # master DOFs in U.ravel()
        nm3 = self._cols.size
        if space == "auto":
            space = "master" if nm3 < n3 else "slave"
        self.space = space
        A31p = self._A31p
        if space == "master":
            sub = self._tie_matrix().tocsc()[:, self._cols].toarray()   # Φ on the master DOFs, (n3, 3 n_M)
            self._Phi = sub
            A_int = sub.T @ (op.A33 @ sub)                     # K_M = Φᵀ A33 Φ
            A_int = 0.5 * (A_int + A_int.T)
            B_int = sub.T @ A31p if A31p.shape[1] else np.zeros((nm3, 0))   # Φᵀ A31
            B_f = sub.T @ self._A3f if nf else None
            ni = nm3
        else:
            A_int, B_int, ni = op.A33, A31p, n3
            B_f = self._A3f if nf else None
        if nf:
            # x = [interface; u_f]: [[A_int, B_f], [B_fᵀ, A_ff]], history coupling [B_int; A_fp]
            A_int = np.block([[A_int, B_f], [B_f.T, self._Aff]])
            B_int = np.vstack([B_int, self._Afp])
        self._nint = ni
        self._setup_matvec(A_int, B_int, ni + nf)
        self._xi, self._xf = self._x[:ni], self._x[ni:]
        self._pxi, self._pxf = self._px[:ni], self._px[ni:]
        self._F = np.zeros((self.n_nodes, 6))
        self._Fflat = self._F.reshape(-1)
        if model is not None:
            self._follower_weights(model)
        if space == "slave":
            self._u3 = self._xi.reshape(k, 3)                     # view, filled by the tie gather
            self._P3v = self._pxi.reshape(k, 3)
            # compile the tie kernels now, not in the first step
            slave_displacements(ties, np.zeros((self.n_nodes, 6)), out=self._u3)
            scatter_to_masters(ties, self._P3v, self._F, 0.0)
        self.reset()

    def attach(self, model) -> None:
        """Take the follower weights (nodal masses) from the lattice model (called by the solver)."""
        if self.followers:
            self._follower_weights(model)

    # -------------------------------------------------------------------------------- ForceProvider
    def forces(self, U, t):
        """Φᵀ P_3 (n_nodes, 6) at the lattice displacements U^n and time t_n [N] (a buffer reused every step)."""
        t = float(t)
        if self._t is not None and t < self._t:
            self.reset()
        first = self._t is None
        ties = self.ties
        slave = self.space == "slave"
        fol = self.followers
        if fol:
            self._need_weights()
            follower_gather(U.reshape(-1), self._fw_dofs, self._fw_w, self._fw_ptr, self._xf)   # u_f = Σ w_i U[n_i, c]
        if slave:
            slave_displacements(ties, U, out=self._u3)
        else:
            np.take(U.reshape(-1), self._cols, out=self._xi)
        self._evaluate(t, first)
        F = self._F
        if fol:
            self._Fflat[self._fw_dofs] = 0.0
        if slave:
            F[self._mids, :3] = 0.0
            scatter_to_masters(ties, self._P3v, F, 1.0)
        else:
            self._Fflat[self._cols] = self._pxi
        if fol:
            follower_scatter(self._Fflat, self._fw_dofs, self._fw_w, self._fw_ptr, self._pxf)   # w_i P_f to the nodes
        return F

    def stiffness_rows(self):
        """(n_nodes, 6) Gershgorin row sums of Φᵀ A_33 Φ on the master translations [N/mm] (rotations: 0).

        ``rows="exact"``: Σ_J |(Φᵀ A_33 Φ)_IJ| of the assembled master block (3 n_M × 3 n_M, dense); ``"bound"``:
        :func:`~csl_fem.fe.master_slave.master_stiffness_bounds` (Σ_s |φ_sI| Σ_t |A33_st|, no master block, but
        it ignores the cancellation between the positive diagonal and the negative off-diagonal terms of A_33 and
        gives a ~1.7× smaller critical step for the steel beam); ``"auto"``: exact up to 3 n_M = 6000.
        Either is a valid Gershgorin bound when added to the lattice's own row sums."""
        if self._rows is None and self.followers:
            self._rows = self._follower_rows()
        if self._rows is None:
            rows = np.zeros((self.n_nodes, 6))
            if self.rows_method == "exact" or (self.rows_method == "auto" and self._cols.size <= 6000):
                if self.space == "master":
                    sub = self._Phi
                else:
                    sub = self._tie_matrix().tocsc()[:, self._cols].toarray()
                Kc = sub.T @ (self.op.A33 @ sub)
                rows.reshape(-1)[self._cols] = np.abs(Kc).sum(axis=1)
            else:
                rows[:, :3] = master_stiffness_bounds(self.ties, self.op.stiffness_bounds())
            self._rows = rows
        return self._rows.copy()

    def _follower_rows(self):
        """Gershgorin rows (n_nodes, 6) of the lattice-level stiffness Tᵀ A_e T with x_e = [U_3; u_f] = T U (masters
        through Φ, followers through their weights), A_e = [[A_33, A_3f], [A_f3, A_ff]]: exact (dense, up to 6000
        lattice DOFs) or, with rows="bound", Σ_s |φ_sI| Σ_t |A_e,st| on the masters and w_i Σ_t |A_e,ft| on the
        follower DOFs (each w_i row quotient is the same: w_i/m_i = 1/Σm with mass weights)."""
        self._need_weights()
        rows = np.zeros((self.n_nodes, 6))
        flat = rows.reshape(-1)
        Pm, Ae, _ = self.static_terms(0.0, need_f3=False)
        Pc = Pm.tocoo()
        cols = np.unique(Pc.col)
        if self.rows_method == "exact" or (self.rows_method == "auto" and cols.size <= 6000):
            sub = Pm.tocsc()[:, cols].toarray()
            Kc = sub.T @ (Ae @ sub)
            flat[cols] = np.abs(Kc).sum(axis=1)
            return rows
        absr = np.abs(Ae).sum(axis=1)
        n3 = self.n3
        rows[:, :3] = master_stiffness_bounds(self.ties, absr[:n3])
        for j, (fd, w) in enumerate(self._fw):
            np.add.at(flat, fd, np.abs(w) * absr[n3 + j])
        return rows

    def _tie_matrix(self):
        """Φ (n3 × 6 n_nodes, CSR): U_3 = Φ U over the lattice DOFs (master translations)."""
        import scipy.sparse as sp
        ties = self.ties
        k = ties.n_slaves
        rows = (3 * ties.slaves[:, None] + np.arange(3)[None, :]).ravel()
        cols = (6 * ties.masters[:, None] + np.arange(3)[None, :]).ravel()
        vals = np.repeat(ties.coeffs, 3)
        return sp.csr_matrix((vals, (rows, cols)), shape=(3 * k, 6 * self.n_nodes))

    # ------------------------------------------------------------------------------------- queries
    @property
    def U3(self) -> np.ndarray:
        """U_3 = Φ u_M at the last ``forces`` call [mm], (n3_nodes, 3) (slave space: a view of the buffer)."""
        if self.space == "slave":
            return self._u3
        return (self._Phi @ self._xi).reshape(-1, 3)

    @property
    def P3(self) -> np.ndarray:
        """P_3 = A_31 U_1 + A_33 U_3 at the last ``forces`` call [N], (n3_nodes, 3) (slave space: a view)."""
        if self.space == "slave":
            return self._P3v
        return self.op.interface_forces(self.U1, self.U3)
    # --------------------------------------------------------------------------------- static terms
    def static_terms(self, t: float = 0.0, need_f3: bool = True):
        """(Pm, A33, f3) for a static solve at time t: Pm (n3 × 6 n_nodes) sparse maps lattice DOFs to U_3
        (canonical DOF 3 s + c), f3 = A_31 U_1(t) [N] (the FE interface force at U_3 = 0).

        With followers the interface is extended by the follower scalars: Pm is (n3 + n_f) × 6 n_nodes (the follower
        rows carry the weights w_i at the lattice DOFs 6 n_i + c), A33 is A_e = [[A_33, A_3f], [A_f3, A_ff]] and f3
        = [A_31,p U_1,p; A_fp U_1,p] (prescribed DOFs p only), so K = K_lattice + Pmᵀ A_e Pm is the coupled stiffness
        the explicit loop integrates."""
        import scipy.sparse as sp
        Pm = self._tie_matrix()
        if not need_f3:
            f3 = None
        elif self.mode == "scalar":
            h = float(self._h(t))
            f3 = h * self._b3
            if self.followers:
                f3 = np.concatenate([f3, h * self._bf])
        elif self.mode == "vector":
            u1 = np.asarray(self._h(t), dtype=float)
            f3 = self._A31p @ u1
            if self.followers:
                f3 = np.concatenate([f3, self._Afp @ u1])
        else:
            f3 = np.zeros(self.n3 + len(self.followers))
        if not self.followers:
            return Pm, self.op.A33, f3
        self._need_weights()
        r, c, v = [], [], []
        for j, (fd, w) in enumerate(self._fw):
            r.append(np.full(fd.size, self.n3 + j))
            c.append(fd)
            v.append(w)
        Pf = sp.csr_matrix((np.concatenate(v), (np.concatenate(r) - self.n3, np.concatenate(c))),
                           shape=(len(self.followers), 6 * self.n_nodes))
        Ae = np.block([[self.op.A33, self._A3f], [self._A3f.T, self._Aff]])
        return sp.vstack([Pm, Pf]).tocsr(), Ae, f3
