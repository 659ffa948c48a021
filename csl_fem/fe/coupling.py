"""A condensed elastic FE region in the explicit lattice loop — paper Sect. 5, eqs. (18)–(27).

Units: N, mm, s, tonne (stiffness N/mm, energy N·mm).

:class:`CondensedFERegion` is a :class:`csl_fem.solver.explicit.ForceProvider`.  Every step n, at the
lattice displacements U^n:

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

:func:`couple` builds the provider from a meso-structure, an FE region (spec, region or condensed operator)
and the name of the lattice face it is glued to; it checks that the FE interface and the lattice face match
and raises :class:`InterfaceMismatchError` otherwise.

Static reference (validation): :func:`lattice_stiffness` assembles the elastic lattice stiffness (the same
B, D as the solver's Gershgorin rows), :func:`coupled_static_solution` solves the static coupled elastic
problem (lattice + condensed FE regions) directly, and :func:`frequency_range` gives the exact lowest and
highest angular frequencies of the coupled system (the true critical step is 2/ω_max).
"""
from __future__ import annotations

import typing

import numpy as np

from csl_fem.fe.master_slave import (MasterSlaveTies, build_ties, master_stiffness_bounds, scatter_to_masters,
                                     slave_displacements)
from csl_fem.solver.explicit import ForceProvider

__all__ = ["CondensedFERegion", "couple", "InterfaceMismatchError", "lattice_stiffness", "lattice_mass_matrix",
           "coupled_static_solution", "frequency_range", "face_mean", "planar_nodal_weights"]

_COMP = "xyz"



class InterfaceMismatchError(ValueError):
    """The FE interface and the lattice face it is glued to do not match."""


class _FastPiecewiseLinear:
    """f(t) of a PiecewiseLinear (constant beyond its ends) by bisection on Python floats: no NumPy call and no
    allocation per step (``PiecewiseLinear.__call__`` converts its tuples to arrays on every call)."""

    def __init__(self, times, values):
        self.t = [float(v) for v in times]
        self.v = [float(v) for v in values]

    def __call__(self, t):
        import bisect
        tt, vv = self.t, self.v
        if t <= tt[0]:
            return vv[0]
        if t >= tt[-1]:
            return vv[-1]
        j = bisect.bisect_right(tt, t)
        t0, t1 = tt[j - 1], tt[j]
        return vv[j - 1] + (vv[j] - vv[j - 1]) * (t - t0) / (t1 - t0)


def _as_scalar_history(h):
    """A callable t → float from a PiecewiseLinear, a number, (t, value) pairs or a callable; None if h is None."""
    if h is None:
        return None
    from csl_fem.solver.loading import PiecewiseLinear, as_history
    if not isinstance(h, PiecewiseLinear):
        if callable(h):
            return h
        h = as_history(h)
    return _FastPiecewiseLinear(h.times, h.values)


class CondensedFERegion(ForceProvider):
    """A statically condensed linear-elastic FE region tied to lattice masters (ForceProvider).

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

    def __init__(self, op, ties: MasterSlaveTies, kinematic_history=None, *, axis: typing.Optional[int] = None,
                 direction: typing.Optional[np.ndarray] = None, name: str = "fe", rows: str = "auto",
                 space: str = "auto"):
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
        self.op = op
        self.ties = ties
        self.name = str(name)
        self.n_nodes = int(ties.n_nodes)
        n1, n3 = op.n1, op.n3
        self.n1, self.n3 = n1, n3
        comps = np.asarray(op.kinematic_components, dtype=np.int64)
        self._comp1 = np.tile(comps, n1 // len(comps)) if n1 else np.zeros(0, dtype=np.int64)
        if axis is not None and axis not in (0, 1, 2):
            raise ValueError(f"FE region '{name}': axis = {axis!r} is invalid: use 0, 1 or 2")
        if axis is None and len(comps) == 1:
            axis = int(comps[0])
        self.axis = axis

        h = kinematic_history
        mode = "zero"
        if h is not None:
            if n1 == 0:
                raise ValueError(f"FE region '{name}': a kinematic history is given but the region has no kinematic "
                                 "set (spec.kinematic_groups is empty)")
            h = _as_scalar_history(h)
            v0 = np.asarray(h(0.0), dtype=float)
            if v0.ndim == 0:
                mode = "scalar"
            elif v0.shape == (n1,):
                mode = "vector"
            else:
                raise ValueError(f"FE region '{name}': kinematic_history(t) must return a number or an array of "
                                 f"n1 = {n1} values, got shape {v0.shape}")
        self.mode = mode
        self._h = h
        sel = (self._comp1 == axis).astype(float) if (axis is not None and n1) else None
        self._sel = sel
        self._d = None
        if mode == "scalar":
            if direction is not None:
                d = np.asarray(direction, dtype=float).ravel()
                if d.size != n1:
                    raise ValueError(f"FE region '{name}': direction has {d.size} entries, expected n1 = {n1}")
            else:
                if axis is None:
                    raise ValueError(f"FE region '{name}': the kinematic set prescribes components "
                                     f"{tuple(int(c) for c in comps)}; give axis= (or direction=) for a scalar "
                                     "kinematic history")
                d = sel
            self._d = d
            self._b3 = op.A31 @ d
            self._a11 = float(d @ (op.A11 @ d))

        # ---- interface basis: slave DOFs (U3) or master translation DOFs (u_M)
        self._mids = np.ascontiguousarray(ties.master_ids)
        self._cols = (6 * self._mids[:, None] + np.arange(3)[None, :]).ravel()   # master DOFs in U.ravel()
        nm3 = self._cols.size
        if space == "auto":
            space = "master" if nm3 < n3 else "slave"
        self.space = space
        if space == "master":
            Pm, _, _ = self.static_terms(0.0, need_f3=False)
            sub = Pm.tocsc()[:, self._cols].toarray()          # Φ on the master DOFs, (n3, 3 n_M)
            self._Phi = sub
            A_int = sub.T @ (op.A33 @ sub)                     # K_M = Φᵀ A33 Φ
            A_int = 0.5 * (A_int + A_int.T)
            B_int = sub.T @ op.A31 if n1 else np.zeros((nm3, 0))   # Φᵀ A31
            ni = nm3
        else:
            A_int, B_int, ni = op.A33, op.A31, n3
        self._ni = ni
        if mode == "scalar":
            g = B_int @ self._d
            self._g = g                                          # d·P1 = h a11 + g·x
            self._A = np.ascontiguousarray(np.column_stack([g, A_int]))
            nh = 1
        elif mode == "vector":
            top = np.hstack([op.A11, B_int.T])
            self._A = np.ascontiguousarray(np.vstack([top, np.hstack([B_int, A_int])]))   # rows [P1; P_int]
            nh = n1
        else:
            self._A = np.ascontiguousarray(A_int)
            nh = 0
        self._n_head = nh
        self._ub = np.zeros(nh + ni)                              # [head; x], x = U3 or u_M
        self._x = self._ub[nh:]
        self._pb = np.zeros(self._A.shape[0])
        self._px = self._pb[-ni:] if ni else self._pb[:0]         # P3 (slave) or Φᵀ P3 (master)
        self._F = np.zeros((self.n_nodes, 6))
        self._Fflat = self._F.reshape(-1)
        self._groups = [(g, op.interface_slice(g)) for g in op.group_names] if len(op.group_names) > 1 else []
        if space == "slave":
            self._u3 = self._x.reshape(k, 3)                      # view, filled by the tie gather
            self._P3v = self._px.reshape(k, 3)
            # compile the tie kernels now, not in the first step
            slave_displacements(ties, np.zeros((self.n_nodes, 6)), out=self._u3)
            scatter_to_masters(ties, self._P3v, self._F, 0.0)
        self.reset()

    # ------------------------------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the work accumulated so far (done automatically when the time goes back, e.g. a new run)."""
        self._t = None
        self._W = 0.0
        self._E = 0.0
        self._q_prev = 0.0        # d·P1 (scalar mode) at the previous step
        self._h_prev = 0.0
        self._P1_prev = None      # vector mode
        self._U1_prev = None
        self._hval = 0.0

    _STATE = ("_t", "_W", "_E", "_q_prev", "_h_prev", "_hval", "_P1_prev", "_U1_prev")

    def get_state(self) -> dict:
        """The accumulators carried between steps (for solver checkpoints)."""
        return {k: (None if getattr(self, k) is None else np.copy(getattr(self, k)) if isinstance(getattr(self, k), np.ndarray)
                    else getattr(self, k)) for k in self._STATE}

    def set_state(self, state: dict) -> None:
        for k in self._STATE:
            v = state.get(k)
            setattr(self, k, None if v is None else (np.array(v, dtype=float) if np.ndim(v) else float(v)))

    # -------------------------------------------------------------------------------- ForceProvider
    def forces(self, U, t):
        """Φᵀ P_3 (n_nodes, 6) at the lattice displacements U^n and time t_n [N] (a buffer reused every step)."""
        t = float(t)
        if self._t is not None and t < self._t:
            self.reset()
        first = self._t is None
        ties = self.ties
        slave = self.space == "slave"
        if slave:
            slave_displacements(ties, U, out=self._u3)
        else:
            np.take(U.reshape(-1), self._cols, out=self._x)
        mode = self.mode
        if mode == "scalar":
            h = float(self._h(t))
            self._ub[0] = h
            np.dot(self._A, self._ub, out=self._pb)
            q = h * self._a11 + float(self._g @ self._x)          # d·P1
            self._E = 0.5 * (float(self._x @ self._px) + h * q)
            if not first:
                self._W += 0.5 * (self._q_prev + q) * (h - self._h_prev)
            self._q_prev, self._h_prev, self._hval = q, h, h
        elif mode == "vector":
            U1 = np.asarray(self._h(t), dtype=float)
            self._ub[:self.n1] = U1
            np.dot(self._A, self._ub, out=self._pb)
            P1 = self._pb[:self.n1]
            self._E = 0.5 * float(self._ub @ self._pb)
            if not first:
                self._W += 0.5 * float((self._P1_prev + P1) @ (self._ub[:self.n1] - self._U1_prev))
                self._P1_prev[:] = P1
                self._U1_prev[:] = self._ub[:self.n1]
            else:
                self._P1_prev = P1.copy()
                self._U1_prev = self._ub[:self.n1].copy()
        else:
            np.dot(self._A, self._ub, out=self._pb)
            self._E = 0.5 * float(self._ub @ self._pb)
        self._t = t
        F = self._F
        if slave:
            F[self._mids, :3] = 0.0
            scatter_to_masters(ties, self._P3v, F, 1.0)
        else:
            self._Fflat[self._cols] = self._px
        return F

    def energy(self) -> float:
        """E_FE = ½ [U1; U3]ᵀ A [U1; U3] at the last ``forces`` call [N·mm]."""
        return self._E

    def external_work(self) -> float:
        """W_1: cumulative (trapezoidal) work of P_1 on U_1 up to the last ``forces`` call [N·mm]."""
        return self._W

    def stiffness_rows(self):
        """(n_nodes, 6) Gershgorin row sums of Φᵀ A_33 Φ on the master translations [N/mm] (rotations: 0).

        ``rows="exact"``: Σ_J |(Φᵀ A_33 Φ)_IJ| of the assembled master block (3 n_M × 3 n_M, dense); ``"bound"``:
        :func:`~csl_fem.fe.master_slave.master_stiffness_bounds` (Σ_s |φ_sI| Σ_t |A33_st|, no master block, but
        it ignores the cancellation between the positive diagonal and the negative off-diagonal terms of A_33 and
        gives a ~1.7× smaller critical step for the steel beam); ``"auto"``: exact up to 3 n_M = 6000.
        Either is a valid Gershgorin bound when added to the lattice's own row sums."""
        if self._rows is None:
            rows = np.zeros((self.n_nodes, 6))
            if self.rows_method == "exact" or (self.rows_method == "auto" and self._cols.size <= 6000):
                if self.space == "master":
                    sub = self._Phi
                else:
                    Pm, _, _ = self.static_terms(0.0, need_f3=False)
                    sub = Pm.tocsc()[:, self._cols].toarray()
                Kc = sub.T @ (self.op.A33 @ sub)
                rows.reshape(-1)[self._cols] = np.abs(Kc).sum(axis=1)
            else:
                rows[:, :3] = master_stiffness_bounds(self.ties, self.op.stiffness_bounds())
            self._rows = rows
        return self._rows.copy()

    # ------------------------------------------------------------------------------------- queries
    @property
    def U1(self) -> np.ndarray:
        """U_1 at the last ``forces`` call [mm], (n1,)."""
        if self.mode == "scalar":
            return self._hval * self._d
        if self.mode == "vector":
            return self._ub[:self.n1].copy()
        return np.zeros(self.n1)

    @property
    def U3(self) -> np.ndarray:
        """U_3 = Φ u_M at the last ``forces`` call [mm], (n3_nodes, 3) (slave space: a view of the buffer)."""
        if self.space == "slave":
            return self._u3
        return (self._Phi @ self._x).reshape(-1, 3)

    @property
    def P3(self) -> np.ndarray:
        """P_3 = A_31 U_1 + A_33 U_3 at the last ``forces`` call [N], (n3_nodes, 3) (slave space: a view)."""
        if self.space == "slave":
            return self._P3v
        return self.op.interface_forces(self.U1, self.U3)

    def P1(self) -> np.ndarray:
        """P_1 = A_11 U_1 + A_13 U_3 at the last ``forces`` call [N], (n1,) (computed on demand)."""
        if self.n1 == 0:
            return np.zeros(0)
        if self.mode == "vector":
            return self._pb[:self.n1].copy()
        return self.op.reactions(self.U1, self.U3)

    def reaction(self) -> float:
        """Σ P_1 along ``axis`` (or d·P_1 when only a direction is known) [N]."""
        if self.n1 == 0:
            return 0.0
        if self._sel is not None:
            return float(self._sel @ self.P1())
        if self.mode == "scalar":
            return float(self._q_prev)
        return float("nan")

    def record(self) -> dict:
        nm = self.name
        out = {}
        P1 = self.P1()
        out[f"{nm}_U1"] = self._hval if self.mode == "scalar" else (float(np.abs(self._ub[:self.n1]).max())
                                                                       if self.mode == "vector" and self.n1 else 0.0)
        out[f"{nm}_reaction"] = float(self._sel @ P1) if (self._sel is not None and self.n1) else self.reaction()
        for c in range(3):
            out[f"{nm}_reaction_{_COMP[c]}"] = float(P1[self._comp1 == c].sum()) if self.n1 else 0.0
        u3 = self.U3
        P3 = self.P3
        s = P3.sum(axis=0)
        m = u3.mean(axis=0) if len(u3) else np.zeros(3)
        for c in range(3):
            out[f"{nm}_P3_{_COMP[c]}"] = float(s[c])
            out[f"{nm}_u3_{_COMP[c]}"] = float(m[c])
        for g, sl in self._groups:
            sg = P3[sl].sum(axis=0)
            for c in range(3):
                out[f"{nm}_{g}_P3_{_COMP[c]}"] = float(sg[c])
        out[f"{nm}_energy"] = self._E
        out[f"{nm}_work"] = self._W
        return out

    # --------------------------------------------------------------------------------- static terms
    def static_terms(self, t: float = 0.0, need_f3: bool = True):
        """(Pm, A33, f3) for a static solve at time t: Pm (n3 × 6 n_nodes) sparse maps lattice DOFs to U_3
        (canonical DOF 3 s + c), f3 = A_31 U_1(t) [N] (the FE interface force at U_3 = 0)."""
        import scipy.sparse as sp
        ties = self.ties
        k = ties.n_slaves
        rows = (3 * ties.slaves[:, None] + np.arange(3)[None, :]).ravel()
        cols = (6 * ties.masters[:, None] + np.arange(3)[None, :]).ravel()
        vals = np.repeat(ties.coeffs, 3)
        Pm = sp.csr_matrix((vals, (rows, cols)), shape=(3 * k, 6 * self.n_nodes))
        if not need_f3:
            f3 = None
        elif self.mode == "scalar":
            f3 = float(self._h(t)) * self._b3
        elif self.mode == "vector":
            f3 = self.op.A31 @ np.asarray(self._h(t), dtype=float)
        else:
            f3 = np.zeros(self.n3)
        return Pm, self.op.A33, f3


# ------------------------------------------------------------------------------------------- builder
def _bbox(P):
    return P.min(axis=0), P.max(axis=0)


def _fmt_box(lo, hi):
    return "[" + ", ".join(f"{a:.6g}..{b:.6g}" for a, b in zip(lo, hi)) + "] mm"


def couple(meso, spec_or_region, interface_face, *, kinematic_history=None, axis: typing.Optional[int] = None,
           direction=None, name: typing.Optional[str] = None, comm=None, condense_kwargs: typing.Optional[dict] = None,
           match: str = "exact", tol: typing.Optional[float] = None, bary_tol: float = 1e-6,
           dist_tol: typing.Optional[float] = None, rows: str = "auto", space: str = "auto",
           coverage_warn: float = 0.5) -> CondensedFERegion:
    """Condense an FE region and tie it to a named lattice face; return the :class:`CondensedFERegion`.

    Args:
        meso: the lattice :class:`~csl_fem.geometry.mesostructure.Mesostructure` (or a LatticeModel).
        spec_or_region: an :class:`~csl_fem.fe.region.ElasticRegionSpec` (read and condensed on ``comm``),
            an :class:`~csl_fem.fe.region.FERegion`, or an already condensed
            :class:`~csl_fem.fe.condensation.CondensedOperator` (e.g. condensed under MPI and loaded from npz).
        interface_face: lattice face name (e.g. ``"interface_x1"``, see ``meso.face_names``) for all FE interface
            groups, or a mapping {FE interface group: lattice face}.
        kinematic_history, axis, direction: see :class:`CondensedFERegion`.
        name: history prefix (default: the region's name, spaces → "_"; "fe" for an operator).
        comm: MPI communicator of the condensation (default COMM_WORLD).
        condense_kwargs: keyword arguments of :func:`~csl_fem.fe.condensation.condense`.
        match: ``"exact"`` — each FE interface group and its lattice face cover the same bounding box (within
            ``tol``), e.g. a far-field block continuing a lattice zone; ``"contained"`` — the FE interface only has
            to lie on the lattice face (e.g. the bearing strips of the steel beam on the specimen's top face).
        tol: bounding-box tolerance [mm] (default 1e-6 × the lattice diagonal + 1e-9).
        bary_tol, dist_tol: containment tolerances of :func:`~csl_fem.fe.master_slave.build_ties`.
        rows, space: see :class:`CondensedFERegion` and :meth:`CondensedFERegion.stiffness_rows`.
        coverage_warn: with ``match="exact"``, warn when less than this fraction of the lattice face nodes are masters
            (``provider.face_coverage``) or the FE interface has fewer nodes than this fraction of the lattice face
            nodes (``provider.slave_density``).

    Raises:
        InterfaceMismatchError: unknown or empty lattice face, an FE interface node outside the lattice face
            (names the region, group, node, its distance to the face and both bounding boxes), or (``match="exact"``)
            a bounding-box mismatch.
    """
    from csl_fem.fe.condensation import CondensedOperator
    meso = getattr(meso, "meso", meso)
    if isinstance(spec_or_region, CondensedOperator):
        op = spec_or_region
        label = name or "fe"
    else:
        from csl_fem.fe.condensation import condense
        from csl_fem.fe.region import ElasticRegionSpec, FERegion
        if isinstance(spec_or_region, ElasticRegionSpec):
            if comm is None:
                from mpi4py import MPI
                comm = MPI.COMM_WORLD
            region = FERegion(spec_or_region, comm)
        elif isinstance(spec_or_region, FERegion):
            region = spec_or_region
        else:
            raise TypeError("spec_or_region must be an ElasticRegionSpec, an FERegion or a CondensedOperator")
        label = region.spec.name
        op = condense(region, **(condense_kwargs or {}))
    if match not in ("exact", "contained"):
        raise ValueError(f"match = {match!r} is invalid: use 'exact' or 'contained'")
    if name is None:
        name = label.replace(" ", "_")
    groups = tuple(op.group_names)
    if isinstance(interface_face, str):
        fmap = {g: interface_face for g in groups}
    else:
        fmap = dict(interface_face)
        missing = [g for g in groups if g not in fmap]
        extra = [g for g in fmap if g not in groups]
        if missing or extra:
            raise InterfaceMismatchError(f"FE region '{label}': interface_face must map every FE interface group "
                                         f"{list(groups)} to a lattice face (missing {missing}, unknown {extra})")
    X = np.asarray(meso.x, dtype=float)
    lo_all, hi_all = _bbox(X)
    if tol is None:
        tol = 1e-6 * float(np.linalg.norm(hi_all - lo_all)) + 1e-9
    faces = sorted(set(fmap.values()))
    tri_list, ttag_list = [], []
    for fi, f in enumerate(faces):
        if f not in meso.face_names:
            raise InterfaceMismatchError(f"FE region '{label}': lattice face '{f}' is unknown; the lattice faces are "
                                         f"{list(meso.face_names)} (a lattice zone's face toward an FE region is named "
                                         "'interface_<face>' by shapes.SubRegion)")
        T = meso.boundary_tris[meso.boundary_tag == meso.face_names.index(f)]
        if len(T) == 0:
            raise InterfaceMismatchError(f"FE region '{label}': lattice face '{f}' has no boundary triangles")
        tri_list.append(T)
        ttag_list.append(np.full(len(T), fi, dtype=np.int64))
    T_all = np.concatenate(tri_list)
    ttag = np.concatenate(ttag_list)
    Y = np.asarray(op.interface_coords, dtype=float)
    stag = np.array([faces.index(fmap[groups[g]]) for g in op.interface_group], dtype=np.int64)
    # bounding boxes, per FE interface group
    for gi, g in enumerate(groups):
        f = fmap[g]
        Yg = Y[op.interface_group == gi]
        Xf = X[np.unique(tri_list[faces.index(f)])]
        flo, fhi = _bbox(Xf)
        glo, ghi = _bbox(Yg)
        msg = (f"FE region '{label}': interface group '{g}' ({len(Yg)} nodes, bounding box {_fmt_box(glo, ghi)}) "
               f"and lattice face '{f}' ({int(np.sum(ttag == faces.index(f)))} triangles, bounding box "
               f"{_fmt_box(flo, fhi)})")
        if np.any(glo < flo - tol) or np.any(ghi > fhi + tol):
            raise InterfaceMismatchError(msg + f" do not match: the FE interface extends beyond the lattice face "
                                         f"(tolerance {tol:.3g} mm); check the FE mesh origin/size against the "
                                         "lattice zone (SubRegion offset)")
        if match == "exact" and (np.any(np.abs(glo - flo) > tol) or np.any(np.abs(ghi - fhi) > tol)):
            raise InterfaceMismatchError(msg + f" do not cover the same area (tolerance {tol:.3g} mm); use "
                                         "match='contained' if the FE interface is meant to cover only part of "
                                         "the face")
    try:
        ties = build_ties(X, T_all, Y, triangle_tags=ttag, slave_tags=stag, dist_tol=dist_tol, bary_tol=bary_tol)
    except ValueError as e:
        raise InterfaceMismatchError(f"FE region '{label}': its interface does not match the lattice face(s) "
                                     f"{[fmap[g] for g in groups]}: {e}") from e
    pv = CondensedFERegion(op, ties, kinematic_history, axis=axis, direction=direction, name=name, rows=rows,
                           space=space)
    # how much of the lattice face the FE actually grips: only the masters (vertices of the triangles that contain
    # FE nodes) receive force; an FE interface much coarser than the lattice surface spacing samples the face at a
    # few points and makes the coupling locally too compliant (docs/fe_coupling.md, "Coupling in the explicit loop")
    face_nodes = np.unique(T_all)
    pv.face_coverage = float(np.isin(face_nodes, ties.master_ids).mean())
    pv.slave_density = float(ties.n_slaves / face_nodes.size)
    if match == "exact" and (pv.face_coverage < coverage_warn or pv.slave_density < coverage_warn):
        import warnings
        warnings.warn(f"FE region '{label}': its interface has {ties.n_slaves} nodes for the {face_nodes.size} lattice "
                      f"nodes of face(s) {faces}, of which {100 * pv.face_coverage:.0f} % are tied: the FE interface "
                      "is much coarser than the lattice surface, the face is gripped at a few points and the coupling "
                      "is too compliant (≈ +5 % at 0.5 FE nodes per lattice node, +30 % at 0.1) — refine the FE "
                      "interface (lc_interface ≲ the lattice surface spacing 2ξd_a)", stacklevel=2)
    return pv


# ------------------------------------------------------------------------------- static reference
def _strut_B(model):
    """(ns, 3, 12) B of eqs. (4)–(6) (ε = B [u_i θ_i u_j θ_j]) — same as kinematics.stiffness_row_sums."""
    fr = model.frame.reshape(-1, 3, 3)          # rows n, l, m
    il = model.inv_len
    B = np.zeros((model.n_struts, 3, 12))
    for side, sg in ((0, -1.0), (1, 1.0)):
        r = model.rel[:, 3 * side:3 * side + 3]
        o = 6 * side
        B[:, :, o:o + 3] = sg * fr * il[:, None, None]
        B[:, :, o + 3:o + 6] = sg * np.cross(r[:, None, :], fr) * il[:, None, None]   # eᵀ(θ×r) = θ·(r×e)
    return B


def lattice_stiffness(model):
    """Elastic lattice stiffness K (6n × 6n, scipy CSR) [N/mm, N, N·mm]: Σ_struts A_p ℓ Bᵀ D B, D = diag(E, αE, αE).

    DOF 6 i + d (d = 0..2 translations, 3..5 rotations).  F(U) = K U for the elastic law (tested).
    """
    import scipy.sparse as sp
    B = _strut_B(model)
    E = model.P[:, 0]
    D = model.area * model.length * E
    w = np.stack([D, model.material.alpha * D, model.material.alpha * D], axis=1)
    Ks = np.einsum("ska,sk,skb->sab", B, w, B)
    dofs = np.concatenate([6 * model.struts[:, :1] + np.arange(6), 6 * model.struts[:, 1:] + np.arange(6)], axis=1)
    rows = np.repeat(dofs, 12, axis=1).ravel()
    cols = np.tile(dofs, (1, 12)).ravel()
    n = 6 * model.n_nodes
    return sp.csr_matrix((Ks.ravel(), (rows, cols)), shape=(n, n))


def lattice_mass_matrix(model):
    """Block-diagonal lattice mass matrix (6n × 6n, CSR): m_i I_3 for translations, J_i for rotations."""
    import scipy.sparse as sp
    n = model.n_nodes
    blocks = np.zeros((n, 6, 6))
    blocks[:, 0, 0] = blocks[:, 1, 1] = blocks[:, 2, 2] = model.mass
    blocks[:, 3:, 3:] = model.inertia
    return sp.block_diag(list(blocks), format="csr")


def _coupled_K(model, providers, t):
    """K = K_lattice + Σ Φᵀ A_33 Φ (sparse) and f = −Σ Φᵀ A_31 U_1(t) over the lattice DOFs."""
    import scipy.sparse as sp
    K = lattice_stiffness(model)
    f = np.zeros(6 * model.n_nodes)
    for pv in providers:
        Pm, A33, f3 = pv.static_terms(t)
        cols = np.unique(Pm.tocoo().col)             # master translation DOFs
        sub = Pm.tocsc()[:, cols].toarray()          # (n3, nc)
        Kc = sub.T @ (A33 @ sub)                     # (nc, nc) dense
        nc = len(cols)
        K = K + sp.csr_matrix((Kc.ravel(), (np.repeat(cols, nc), np.tile(cols, nc))), shape=K.shape)
        f -= Pm.T @ f3
    return K.tocsr(), f


def coupled_static_solution(model, providers=(), fixed=None, t: float = 0.0, values=None):
    """Static elastic solution U (n, 6) of the lattice + condensed FE regions at time t.

    K U = f with K = K_lattice + Σ Φᵀ A_33 Φ, f = −Σ Φᵀ A_31 U_1(t); ``fixed`` (global DOF indices 6 i + d) are
    held at ``values`` (same length, default 0).  The reduced system must be non-singular (pin rigid modes).
    """
    import scipy.sparse.linalg as spla
    K, f = _coupled_K(model, list(providers), t)
    n = K.shape[0]
    fixed = np.zeros(0, dtype=np.int64) if fixed is None else np.asarray(fixed, dtype=np.int64).ravel()
    u = np.zeros(n)
    if values is not None:
        vals = np.broadcast_to(np.asarray(values, dtype=float).ravel(), fixed.shape)
        u[fixed] = vals
    fixed = np.unique(fixed)
    free = np.setdiff1d(np.arange(n), fixed)
    rhs = f[free] - K[free][:, fixed] @ u[fixed]
    u[free] = spla.spsolve(K[free][:, free].tocsc(), rhs)
    return u.reshape(-1, 6)


def frequency_range(model, providers=(), fixed=None, t: float = 0.0, rigid_tol: float = 1e-8):
    """(ω_min, ω_max) [rad/s] of the coupled system K − ω² M on the free DOFs (ARPACK).

    ω_min is the lowest *elastic* frequency: up to 6 rigid-body (zero) modes left by ``fixed`` are skipped
    (eigenvalues below ``rigid_tol`` · ω_max²).  The true critical step of the central-difference scheme is
    2/ω_max (the solver's Gershgorin step is a lower bound of it); C = 2 ω_min critically damps the lowest mode."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    K, _ = _coupled_K(model, list(providers), t)
    n = K.shape[0]
    fixed = np.zeros(0, dtype=np.int64) if fixed is None else np.unique(np.asarray(fixed, dtype=np.int64))
    free = np.setdiff1d(np.arange(n), fixed)
    # M = L Lᵀ blockwise → K̃ = L⁻¹ K L⁻ᵀ (standard symmetric problem)
    nn = model.n_nodes
    Linv = np.zeros((nn, 6, 6))
    Linv[:, [0, 1, 2], [0, 1, 2]] = 1.0 / np.sqrt(model.mass)[:, None]
    Linv[:, 3:, 3:] = np.linalg.inv(np.linalg.cholesky(model.inertia))
    Li = sp.block_diag(list(Linv), format="csr")
    Kt = (Li @ K @ Li.T).tocsr()[free][:, free]
    Kt = (0.5 * (Kt + Kt.T)).tocsc()
    wmax2 = float(spla.eigsh(Kt, k=1, which="LA", return_eigenvectors=False, tol=1e-10)[0])
    shift = 1e-6 * wmax2 * 1e-3
    lam = np.sort(spla.eigsh(Kt, k=min(7, Kt.shape[0] - 1), sigma=-shift, which="LM", return_eigenvectors=False,
                             tol=1e-10))
    el = lam[lam > rigid_tol * wmax2]
    wmin2 = float(el[0]) if el.size else 0.0
    return float(np.sqrt(wmin2)), float(np.sqrt(wmax2))


# ------------------------------------------------------------------------------------------- helpers
def face_mean(X, T, values):
    """Area-weighted mean over the triangles T (m, 3) of X (n, 3) of nodal ``values`` (n,) or (n, k), linear
    interpolation inside each triangle."""
    a = np.linalg.norm(np.cross(X[T[:, 1]] - X[T[:, 0]], X[T[:, 2]] - X[T[:, 0]]), axis=1) / 2
    v = np.asarray(values, dtype=float)
    tv = v[T].mean(axis=1)
    return np.tensordot(a, tv, axes=(0, 0)) / a.sum()


def planar_nodal_weights(Y, axis: int):
    """Nodal area weights (k,) of points Y (k, 3) on a convex planar face normal to ``axis`` (Delaunay of the
    in-plane coordinates; weights = one third of the adjacent triangle areas, summing to the face area)."""
    from scipy.spatial import Delaunay
    P = np.delete(np.asarray(Y, dtype=float), axis, axis=1)
    tri = Delaunay(P).simplices
    e1 = P[tri[:, 1]] - P[tri[:, 0]]
    e2 = P[tri[:, 2]] - P[tri[:, 0]]
    a = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    w = np.zeros(len(P))
    np.add.at(w, tri.ravel(), np.repeat(a / 3.0, 3))
    return w
