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

:class:`LatticeSlaveFERegion` is the reverse tie for an FE interface much coarser than the lattice face: the lattice
face nodes follow the FE surface triangles (u_L = N u_FE, P1 shape functions), the FE interface DOFs become DOFs of
the explicit loop with the lumped mass M_FE = Nᵀ m_L of the slaves they carry (plus optionally the FE interface
mass), the lattice forces on the slaves reach them through Nᵀ, and the solver's ``constrain_velocities`` hook
integrates them (docs/fe_coupling.md, "Reverse tie").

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

from csl_fem.fe.master_slave import HAVE_NUMBA as _HAVE_NUMBA
from csl_fem.fe.master_slave import (MasterSlaveTies, build_ties, master_stiffness_bounds, scatter_to_masters,
                                     slave_displacements)
from csl_fem.solver.explicit import ForceProvider

__all__ = ["CondensedFERegion", "Follower", "LatticeSlaveFERegion", "couple", "InterfaceMismatchError", "lattice_stiffness", "lattice_mass_matrix",
           "coupled_static_solution", "frequency_range", "coupled_omega_max", "face_mean", "planar_nodal_weights"]

_COMP = "xyz"

#: ``couple(tie="auto")`` ties the lattice face to the FE interface below this many FE interface nodes per lattice
#: face node (docs/fe_coupling.md, "Reverse tie")
AUTO_TIE_DENSITY = 0.5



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


class CondensedFERegion(ForceProvider):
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
        self.op = op
        self.ties = ties
        self.name = str(name)
        self.n_nodes = int(ties.n_nodes)
        self._setup_followers(op, followers, name)
        self._setup_kinematics(op, kinematic_history, axis, direction, name)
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
        self._groups = [(g, op.interface_slice(g)) for g in op.group_names] if len(op.group_names) > 1 else []
        if model is not None:
            self._follower_weights(model)
        if space == "slave":
            self._u3 = self._xi.reshape(k, 3)                     # view, filled by the tie gather
            self._P3v = self._pxi.reshape(k, 3)
            # compile the tie kernels now, not in the first step
            slave_displacements(ties, np.zeros((self.n_nodes, 6)), out=self._u3)
            scatter_to_masters(ties, self._P3v, self._F, 0.0)
        self.reset()

    def _setup_followers(self, op, followers, name):
        """Split set 1 into follower DOFs (:class:`Follower`) and prescribed DOFs p; the blocks A_11,pp, A_31,p,
        A_3f = A_31 S, A_ff = Sᵀ A_11 S, A_fp = Sᵀ A_11,·p (S: the (n1, n_f) 0/1 map u_1 = S u_f on the followers)."""
        n1 = op.n1
        self.n1, self.n3 = n1, op.n3
        if n1 and hasattr(op, "set1_dofs"):
            self._comp1 = op.set1_dofs()[1]
        else:
            comps = np.asarray(op.kinematic_components, dtype=np.int64)
            self._comp1 = np.tile(comps, n1 // len(comps)) if n1 else np.zeros(0, dtype=np.int64)
        fol = list(followers or [])
        taken = np.zeros(n1, dtype=bool)
        flat = []
        for f in fol:
            if not isinstance(f, Follower):
                raise TypeError(f"FE region '{name}': followers must be Follower objects, got {f!r}")
            if f.dofs.size and (f.dofs.min() < 0 or f.dofs.max() >= n1):
                raise ValueError(f"FE region '{name}': follower '{f.name}' names set-1 DOF {int(f.dofs.max())}, but "
                                 f"set 1 has n1 = {n1} DOFs")
            if np.any(taken[f.dofs]):
                raise ValueError(f"FE region '{name}': a set-1 DOF follows two platens (follower '{f.name}')")
            taken[f.dofs] = True
            flat.append(f.flat_dofs)
        # the followers' lattice DOFs, flattened (CSR over the followers) for the step kernels; weights come later
        self._fw_dofs = np.ascontiguousarray(np.concatenate(flat + [np.zeros(0, np.int64)]), dtype=np.int64)
        if np.unique(self._fw_dofs).size != self._fw_dofs.size:
            raise ValueError(f"FE region '{name}': two followers act on the same lattice DOF")
        self._fw_ptr = np.zeros(len(fol) + 1, dtype=np.int64)
        np.cumsum([f.nodes.size for f in fol], out=self._fw_ptr[1:])
        self.followers = fol
        p = np.flatnonzero(~taken)
        self._p = p
        if fol:
            S = np.zeros((n1, len(fol)))
            for j, f in enumerate(fol):
                S[f.dofs, j] = 1.0
            self._S = S
            self._A11p = op.A11[np.ix_(p, p)]
            self._A31p = op.A31[:, p]
            self._A3f = op.A31 @ S
            self._Aff = S.T @ (op.A11 @ S)
            self._Afp = S.T @ op.A11[:, p]
        else:
            self._S = None
            self._A11p, self._A31p = op.A11, op.A31

    def _follower_weights(self, model) -> None:
        """Mass weights w_i = m_i / Σ m for the followers given without weights."""
        for f in self.followers:
            if f.weights is None:
                if int(f.nodes.max()) >= model.n_nodes:
                    raise ValueError(f"FE region '{self.name}': follower '{f.name}' names lattice node "
                                     f"{int(f.nodes.max())}, the model has {model.n_nodes}")
                f.set_mass_weights(model.mass)
        self._set_fw()

    def _set_fw(self):
        """(flat DOFs, weights) per follower, and the weights flattened in the order of ``_fw_dofs``."""
        self._fw = [(f.flat_dofs, f.weights) for f in self.followers]
        self._fw_w = np.ascontiguousarray(np.concatenate([w for _, w in self._fw] + [np.zeros(0)]), dtype=float)

    def _need_weights(self):
        if any(f.weights is None for f in self.followers):
            raise RuntimeError(f"FE region '{self.name}': the follower weights are not set: give the lattice model "
                               "(couple(model, ...) or attach(model); the solver does it) or explicit weights")
        if len(getattr(self, "_fw", ())) != len(self.followers):
            self._set_fw()

    def attach(self, model) -> None:
        """Take the follower weights (nodal masses) from the lattice model (called by the solver)."""
        if self.followers:
            self._follower_weights(model)

    def _setup_kinematics(self, op, kinematic_history, axis, direction, name):
        """Set-1 history (zero / scalar h(t) d / vector) of the prescribed set-1 DOFs p (all of set 1 without
        followers), its direction and the precomputed b_3 = A_31 d, a_11 = dᵀ A_11 d (on p)."""
        n1 = self._p.size            # prescribed set-1 DOFs
        comps = np.asarray(op.kinematic_components, dtype=np.int64)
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
                                 "set (spec.kinematic_groups is empty) or all of it follows platens")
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
        self._n1p = n1
        comp1p = self._comp1[self._p]
        sel = (comp1p == axis).astype(float) if (axis is not None and n1) else None
        self._selp = sel
        if sel is not None:
            self._sel = np.zeros(self.n1)
            self._sel[self._p] = sel            # Σ P_1 along axis over the prescribed DOFs
        else:
            self._sel = None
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
            self._b3 = self._A31p @ d
            self._bf = self._Afp @ d if self.followers else None
            self._a11 = float(d @ (self._A11p @ d))

    def _setup_matvec(self, A_int, B_int, ni):
        """The per-step matrix [g | A_int] (scalar), [[A11, B_intᵀ], [B_int, A_int]] (vector) or A_int (zero) and
        its buffers [head; x] → [P1 or nothing; P_int]."""
        mode, n1 = self.mode, self._n1p
        self._ni = ni
        if mode == "scalar":
            g = B_int @ self._d
            self._g = g                                          # d·P1 = h a11 + g·x
            self._A = np.ascontiguousarray(np.column_stack([g, A_int]))
            nh = 1
        elif mode == "vector":
            top = np.hstack([self._A11p, B_int.T])
            self._A = np.ascontiguousarray(np.vstack([top, np.hstack([B_int, A_int])]))   # rows [P1; P_int]
            nh = n1
        else:
            self._A = np.ascontiguousarray(A_int)
            nh = 0
        self._n_head = nh
        self._ub = np.zeros(nh + ni)                              # [head; x], x = U3 or u_M [; u_f]
        self._x = self._ub[nh:]
        self._pb = np.zeros(self._A.shape[0])
        self._px = self._pb[-ni:] if ni else self._pb[:0]         # P3 (slave) or Φᵀ P3 (master) [; P_f]
        if not hasattr(self, "_nint"):
            self._nint = ni
        self._xi, self._pxi = self._x, self._px
        self._xf, self._pxf = self._x[:0], self._px[:0]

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
        fol = self.followers
        if fol:
            self._need_weights()
            _fol_gather(U.reshape(-1), self._fw_dofs, self._fw_w, self._fw_ptr, self._xf)   # u_f = Σ w_i U[n_i, c]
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
            _fol_scatter(self._Fflat, self._fw_dofs, self._fw_w, self._fw_ptr, self._pxf)   # w_i P_f to the nodes
        return F

    def _evaluate(self, t, first):
        """P_int = [g | A_int] [h; x] (or the vector / zero forms), E_FE and the trapezoidal W_1 at time t, with the
        interface vector x already in its buffer."""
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
            n1p = self._n1p
            self._ub[:n1p] = U1
            np.dot(self._A, self._ub, out=self._pb)
            P1 = self._pb[:n1p]
            self._E = 0.5 * float(self._ub @ self._pb)
            if not first:
                self._W += 0.5 * float((self._P1_prev + P1) @ (self._ub[:n1p] - self._U1_prev))
                self._P1_prev[:] = P1
                self._U1_prev[:] = self._ub[:n1p]
            else:
                self._P1_prev = P1.copy()
                self._U1_prev = self._ub[:n1p].copy()
        else:
            np.dot(self._A, self._ub, out=self._pb)
            self._E = 0.5 * float(self._ub @ self._pb)
        self._t = t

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
    def U1(self) -> np.ndarray:
        """U_1 at the last ``forces`` call [mm], (n1,) (the prescribed DOFs and the followers' u_f)."""
        u = np.zeros(self.n1)
        if self.mode == "scalar":
            u[self._p] = self._hval * self._d
        elif self.mode == "vector":
            u[self._p] = self._ub[:self._n1p]
        if self.followers:
            u += self._S @ self._xf
        return u

    @property
    def follower_displacements(self) -> np.ndarray:
        """u_f of each follower at the last ``forces`` call [mm], (n_f,)."""
        return self._xf.copy()

    @property
    def follower_forces(self) -> np.ndarray:
        """P_f = Σ P_1 over each follower's set-1 DOFs at the last ``forces`` call [N], (n_f,): the force the
        follower's platen nodes apply to the FE region (they receive −P_f, as internal force +w_i P_f)."""
        return self._pxf.copy()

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

    def P1(self) -> np.ndarray:
        """P_1 = A_11 U_1 + A_13 U_3 at the last ``forces`` call [N], (n1,) (computed on demand)."""
        if self.n1 == 0:
            return np.zeros(0)
        if self.mode == "vector" and not self.followers:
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
        out[f"{nm}_U1"] = self._hval if self.mode == "scalar" else (float(np.abs(self._ub[:self._n1p]).max())
                                                                       if self.mode == "vector" and self._n1p else 0.0)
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
        for f, uf, pf in zip(self.followers, self._xf, self._pxf):
            out[f"{nm}_{f.name}_u"] = float(uf)
            out[f"{nm}_{f.name}_force"] = float(pf)
        out[f"{nm}_energy"] = self._E
        out[f"{nm}_work"] = self._W
        return out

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


def _reverse_step_kernel(offsets, masters, coeffs, ls, F, Fext, P3, Minv, v, a, b, ffe, vn, svn, Vn, fl):  # pragma: no cover
    """One step of the FE interface DOFs (serial, race-free): f_FE = Nᵀ (F_ext − F)_L − P_3, vn = a v + b f_FE/M_FE,
    slaves Vn_L = N vn; fl = Σ_L (F_ext − F)_L."""
    k = v.shape[0]
    for i in range(k):
        for c in range(3):
            ffe[i, c] = -P3[i, c]
    for c in range(3):
        fl[c] = 0.0
    for s in range(offsets.size - 1):
        node = ls[s]
        f0 = Fext[node, 0] - F[node, 0]
        f1 = Fext[node, 1] - F[node, 1]
        f2 = Fext[node, 2] - F[node, 2]
        fl[0] += f0
        fl[1] += f1
        fl[2] += f2
        for e in range(offsets[s], offsets[s + 1]):
            i = masters[e]
            w = coeffs[e]
            ffe[i, 0] += w * f0
            ffe[i, 1] += w * f1
            ffe[i, 2] += w * f2
    for i in range(k):
        bm = b * Minv[i]
        for c in range(3):
            vn[i, c] = a * v[i, c] + bm * ffe[i, c]
    for s in range(offsets.size - 1):
        node = ls[s]
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        for e in range(offsets[s], offsets[s + 1]):
            i = masters[e]
            w = coeffs[e]
            a0 += w * vn[i, 0]
            a1 += w * vn[i, 1]
            a2 += w * vn[i, 2]
        svn[s, 0] = a0
        svn[s, 1] = a1
        svn[s, 2] = a2
        Vn[node, 0] = a0
        Vn[node, 1] = a1
        Vn[node, 2] = a2


def _kin_kernel(M, va, vb, mL, sa, sb):  # pragma: no cover
    """½ Σ_I M_I va_I·vb_I − ½ Σ_L m_L sa_L·sb_L."""
    e = 0.0
    for i in range(M.size):
        e += M[i] * (va[i, 0] * vb[i, 0] + va[i, 1] * vb[i, 1] + va[i, 2] * vb[i, 2])
    for s in range(mL.size):
        e -= mL[s] * (sa[s, 0] * sb[s, 0] + sa[s, 1] * sb[s, 1] + sa[s, 2] * sb[s, 2])
    return 0.5 * e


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
    _reverse_step = _nb.njit(cache=True)(_reverse_step_kernel)
    _kin_fn = _nb.njit(cache=True)(_kin_kernel)
    _fol_gather = _nb.njit(cache=True)(_fol_gather_kernel)
    _fol_scatter = _nb.njit(cache=True)(_fol_scatter_kernel)
else:  # pragma: no cover
    _reverse_step, _kin_fn = _reverse_step_kernel, _kin_kernel
    _fol_gather, _fol_scatter = _fol_gather_kernel, _fol_scatter_kernel


class LatticeSlaveFERegion(CondensedFERegion):
    """The reverse tie: lattice face nodes are slaves of the FE interface (ForceProvider with DOFs of its own).

    For an FE interface much coarser than the lattice face, the master–slave tie of eqs. (18)–(20) (FE nodes as
    slaves of lattice triangles) grips the lattice face at the few masters only.  Here the roles are swapped:

    * every lattice face node L covered by the FE interface lies in an FE surface triangle (the P1 trace of the
      region) and its translations follow the FE interface DOFs, u_L = N u_FE (N: the triangle's barycentric
      coordinates = the P1 shape functions; ``ties`` holds N with slaves = lattice nodes, masters = FE interface
      nodes).  Its rotations stay free (lattice DOFs, integrated by the solver with the lattice moments);
    * the FE interface DOFs u_FE (n_3) are independent DOFs of the explicit system.  Their equation of motion is
      M_FE ü_FE = Nᵀ (F_ext − F)_L − P_3,  P_3 = A_31 U_1 + A_33 u_FE,
      with the row-sum lumped mass M_FE = Nᵀ m_L (the lattice mass of the slaves they carry; = rowsum(Nᵀ M_L N)
      since Σ_I N_LI = 1) plus, with ``fe_mass=True``, the FE region's own lumped interface mass
      (``op.interface_mass``);
    * each step, right after the solver's free update (``constrain_velocities``), V_FE^{n+1/2} = a V_FE^{n−1/2}
      + b M_FE⁻¹ f_FE (the solver's a, b: same scheme and damping) and the slaves' translational velocities are
      set to N V_FE^{n+1/2}; u_FE advances with them.  ``forces()`` adds nothing to the lattice DOFs.

    Energy: ``energy()`` = E_FE + (½ V_FE^{n−1/2}ᵀ M_FE V_FE^{n+1/2} − the slaves' share of the solver's product-form
    kinetic energy, relative to t = 0) + the matching damping-work correction, so that the solver's balance
    closes for the reduced system.  Critical step: ``stiffness_rows()`` puts on each slave the rows that make
    its Gershgorin quotient equal to that of the FE DOFs it follows, ω²_I ≤ (Σ_L N_LI k_L + Σ_J |A33_IJ|)/M_FE,I
    (k_L: the lattice rows), so the solver's Δt_crit covers the new DOFs (the lattice rows of the other nodes
    remain valid bounds of the reduced system).

    Args:
        op: the condensed operator.
        ties: :class:`~csl_fem.fe.master_slave.MasterSlaveTies` with ``n_nodes`` = FE interface nodes (masters) and
            one slave per entry of ``slave_nodes``.
        slave_nodes: (n_s,) lattice node indices of the slaves (slave s ↔ lattice node ``slave_nodes[s]``).
        n_nodes: number of lattice nodes.
        kinematic_history, axis, direction, name: as :class:`CondensedFERegion`.
        fe_mass: add the FE region's lumped interface mass to M_FE.
        model: the lattice model (masses, Gershgorin rows); else given by the solver through :meth:`attach`.

    History columns: those of :class:`CondensedFERegion` (``<name>_u3_*`` and ``<name>_P3_*`` are u_FE and
    P_3) plus ``<name>_lattice_x|y|z`` (Σ_L (F_ext − F)_L: the force the lattice applies to the FE interface,
    = Σ P_3 in equilibrium), ``<name>_kinetic`` (½ V_FE^{n−1/2}ᵀ M_FE V_FE^{n+1/2}) and
    ``<name>_energy_correction`` (what ``energy()`` adds to E_FE).
    """

    tie = "lattice_slaves"

    def __init__(self, op, ties: MasterSlaveTies, slave_nodes, n_nodes: int, kinematic_history=None, *,
                 axis: typing.Optional[int] = None, direction: typing.Optional[np.ndarray] = None, name: str = "fe",
                 fe_mass: bool = False, model=None):
        k = op.n3 // 3
        if ties.n_nodes != k:
            raise ValueError(f"FE region '{name}': the reverse ties have {ties.n_nodes} masters but the condensed "
                             f"operator has {k} interface nodes")
        sl = np.ascontiguousarray(slave_nodes, dtype=np.int64).ravel()
        if sl.size != ties.n_slaves or sl.size == 0:
            raise ValueError(f"FE region '{name}': {sl.size} slave nodes for {ties.n_slaves} tied points")
        if np.unique(sl).size != sl.size:
            raise ValueError(f"FE region '{name}': a lattice node is tied twice")
        self.op = op
        self.ties = ties
        self.name = str(name)
        self.n_nodes = int(n_nodes)
        self.slave_nodes = sl
        self.fe_mass = bool(fe_mass)
        self.rows_method = "reverse"
        self.space = "fe"
        self._rows = None
        self._setup_followers(op, None, name)
        self._setup_kinematics(op, kinematic_history, axis, direction, name)
        self._setup_matvec(op.A33, op.A31, op.n3)
        self._u = self._x.reshape(k, 3)           # u_FE^n (view of the matvec buffer)
        self._P3v = self._px.reshape(k, 3)
        self._v = np.zeros((k, 3))                # V_FE^{n−1/2}
        self._vold = np.zeros((k, 3))             # V_FE^{n−3/2}
        self._vn = np.zeros((k, 3))
        self._ffe = np.zeros((k, 3))
        ns = sl.size
        self._fs = np.zeros((ns, 3))
        self._sv = np.zeros((ns, 3))              # N V_FE^{n−1/2}
        self._svold = np.zeros((ns, 3))
        self._svn = np.zeros((ns, 3))
        self._F = np.zeros((self.n_nodes, 6))     # nothing acts on the lattice DOFs directly
        self._groups = [(g, op.interface_slice(g)) for g in op.group_names] if len(op.group_names) > 1 else []
        # Nᵀ 1: how much of the lattice face each FE node carries (0 → no mass from the lattice)
        self._ncol = np.zeros(k)
        np.add.at(self._ncol, ties.masters, ties.coeffs)
        self._model = None
        self.M = None
        # compile the tie kernels now
        slave_displacements(ties, self._v, out=self._sv)
        scatter_to_masters(ties, self._sv, self._ffe, 0.0)
        self.reset()
        if model is not None:
            self.attach(model)

    # ------------------------------------------------------------------------------------------ set-up
    def attach(self, model) -> None:
        """Take the lattice masses (M_FE = Nᵀ m_L [+ FE interface mass]) and Gershgorin rows from ``model``."""
        if model is self._model:
            return
        if model.n_nodes != self.n_nodes:
            raise ValueError(f"FE region '{self.name}': the model has {model.n_nodes} nodes, the ties {self.n_nodes}")
        mL = np.asarray(model.mass, dtype=float)[self.slave_nodes]
        M = np.zeros(self.op.n3 // 3)
        np.add.at(M, self.ties.masters, self.ties.coeffs * mL[self.ties.slaves])
        if self.fe_mass:
            M = M + np.asarray(self.op.interface_mass, dtype=float)
        bad = np.flatnonzero(~(M > 0))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"FE region '{self.name}': FE interface node {i} at {self.op.interface_coords[i].tolist()} mm "
                             f"carries no lattice node (and no FE mass), so its DOFs have no mass in the explicit loop; "
                             "use tie='fe_slaves' (the FE interface is not coarser than the lattice face there) or "
                             "fe_mass=True with a density")
        self._model = model
        self._mL = mL
        self.M = M
        self._Minv = 1.0 / M
        self._rows = None

    def _need_model(self):
        if self._model is None:
            raise RuntimeError(f"FE region '{self.name}': call attach(model) first (the solver does it), or give the "
                               "lattice model to couple()")

    def controlled_dofs(self):
        """The translational DOFs of the slave lattice nodes (their velocities are N V_FE)."""
        return (6 * self.slave_nodes[:, None] + np.arange(3)[None, :]).ravel()

    def fe_dof_omega2(self) -> np.ndarray:
        """(k, 3) Gershgorin bounds of ω² of the FE interface DOFs in the reduced system [1/s²]."""
        self._need_model()
        t = self.ties
        kr = np.asarray(self._model.k_rows, dtype=float)[self.slave_nodes, :3]
        absc = np.abs(t.coeffs)
        factor = max(1.0, float(np.add.reduceat(absc, t.offsets[:-1]).max()))
        R = np.zeros((self.op.n3 // 3, 3))
        np.add.at(R, t.masters, absc[:, None] * kr[t.slaves])
        R = factor * R + self.op.stiffness_bounds().reshape(-1, 3)
        return R * self._Minv[:, None]

    def stiffness_rows(self):
        """(n_nodes, 6) rows on the slaves' translations such that (k_L + rows_L)/m_L = max ω²_I over the FE nodes I
        that slave L follows (:meth:`fe_dof_omega2`); 0 where the lattice's own quotient is larger."""
        if self._rows is None:
            self._need_model()
            w2 = self.fe_dof_omega2()
            t = self.ties
            per_entry = w2[t.masters]                                         # (3 n_s, 3)
            w2s = np.maximum.reduceat(per_entry, t.offsets[:-1], axis=0)      # (n_s, 3)
            kr = np.asarray(self._model.k_rows, dtype=float)[self.slave_nodes, :3]
            rows = np.zeros((self.n_nodes, 6))
            rows[self.slave_nodes, :3] = np.maximum(0.0, self._mL[:, None] * w2s - kr)
            self._rows = rows
        return self._rows.copy()

    # ------------------------------------------------------------------------------------------ state
    def reset(self) -> None:
        super().reset()
        for a in ("_v", "_vold", "_vn", "_sv", "_svold", "_svn"):
            getattr(self, a)[...] = 0.0
        self._u[...] = 0.0
        self._pending = 0.0
        self._dt_pend = 0.0
        self._dKE = 0.0
        self._dKE0 = 0.0
        self._Wd = 0.0
        self._fl = np.zeros(3)

    _RSTATE = ("_pending", "_dt_pend", "_dKE", "_dKE0", "_Wd")
    _RARRAYS = ("_u", "_v", "_vold", "_sv", "_svold", "_fl")

    def get_state(self) -> dict:
        st = super().get_state()
        for k in self._RSTATE:
            st[k] = float(getattr(self, k))
        for k in self._RARRAYS:
            st[k] = np.copy(getattr(self, k))
        return st

    def set_state(self, state: dict) -> None:
        super().set_state({k: v for k, v in state.items() if k in self._STATE})
        for k in self._RSTATE:
            setattr(self, k, float(state[k]))
        for k in self._RARRAYS:
            np.copyto(getattr(self, k), np.asarray(state[k], dtype=float).reshape(getattr(self, k).shape))

    # -------------------------------------------------------------------------------- ForceProvider
    def forces(self, U, t):
        """Zero on the lattice DOFs; evaluates P_3 = A_31 U_1(t) + A_33 u_FE^n, E_FE and W_1 at t_n (u_FE^n: the
        provider's own DOFs, advanced by Δt V_FE^{n−1/2} when the time moves on)."""
        t = float(t)
        if self._t is None or t < self._t:
            self.reset()
        elif t > self._t and self._pending:
            self._u += self._dt_pend * self._v
            self._pending = 0.0
        first = self._t is None
        self._evaluate(t, first)
        return self._F

    def _kin(self, va, vb, sa, sb):
        """½ va M_FE vb − ½ Σ_L m_L sa·sb (the reduced kinetic energy minus the slaves' share the solver counts)."""
        return float(_kin_fn(self.M, va, vb, self._mL, sa, sb))

    def constrain_velocities(self, step, t, dt, damping, V, Vn, F, Fext, a, b) -> None:
        """V_FE^{n+1/2} = a V_FE^{n−1/2} + b M_FE⁻¹ (Nᵀ (F_ext − F)_L − P_3); slaves: Vn_L = N V_FE^{n+1/2}."""
        self._need_model()
        ls = self.slave_nodes
        ties = self.ties
        if step == 0:
            # V_FE^0: the lattice-mass-weighted mean of the slaves' initial velocities (exact for a rigid motion)
            np.multiply(self._mL[:, None], V[ls, :3], out=self._fs)
            self._ffe[...] = 0.0
            scatter_to_masters(ties, self._fs, self._ffe, 1.0)
            wsum = np.zeros(self._v.shape[0])
            np.add.at(wsum, ties.masters, ties.coeffs * self._mL[ties.slaves])
            np.divide(self._ffe, wsum[:, None], out=self._v)
            slave_displacements(ties, self._v, out=self._sv)
        # f_FE = Nᵀ (F_ext − F)_L − P_3 (the lattice forces on the slaves, external − internal, carried by N);
        # V_FE^{n+1/2} = a V_FE^{n−1/2} + b M_FE⁻¹ f_FE; the slaves' translational velocities N V_FE^{n+1/2}
        vn = self._vn
        _reverse_step(ties.offsets, ties.masters, ties.coeffs, ls, F, Fext, self._P3v, self._Minv, self._v, float(a),
                      float(b), self._ffe, vn, self._svn, Vn, self._fl)
        if step == 0:
            s0 = np.ascontiguousarray(V[ls, :3])
            self._dKE0 = self._kin(self._v, self._v, s0, s0)
            self._dKE = self._dKE0
        else:
            self._dKE = self._kin(self._v, vn, self._sv, self._svn)
            if damping > 0:
                # the solver's damping work of step n, (CΔt/4) V^{n−1/2}ᵀ M (V^{n−3/2} + 2V^{n−1/2} + V^{n+1/2}) (its
                # first step without the V^{n−3/2} term), for the difference of the two mass matrices
                kk = self._kin(self._v, self._v, self._sv, self._sv) + self._kin(self._v, vn, self._sv, self._svn)
                if step > 1:
                    kk += (self._kin(self._v, self._vold, self._sv, self._svold)
                           + self._kin(self._v, self._v, self._sv, self._sv))
                self._Wd += 0.5 * damping * dt * kk
        # rotate the half-step velocities: V^{n−3/2} ← V^{n−1/2} ← V^{n+1/2}
        self._vold, self._v, self._vn = self._v, vn, self._vold
        self._svold, self._sv, self._svn = self._sv, self._svn, self._svold
        self._pending = 1.0
        self._dt_pend = float(dt)

    def energy(self) -> float:
        """E_FE + the kinetic-energy and damping-work corrections of the FE DOFs (see the class docstring) [N·mm]."""
        return self._E + (self._dKE - self._dKE0) + self._Wd

    def stored_energy(self) -> float:
        """E_FE = ½ [U1; u_FE]ᵀ A [U1; u_FE] at the last ``forces`` call [N·mm]."""
        return self._E

    # ------------------------------------------------------------------------------------- queries
    @property
    def U3(self) -> np.ndarray:
        """u_FE^n, the FE interface displacements [mm], (n3_nodes, 3) (a view)."""
        return self._u

    @property
    def P3(self) -> np.ndarray:
        """P_3 = A_31 U_1 + A_33 u_FE at the last ``forces`` call [N], (n3_nodes, 3) (a view)."""
        return self._P3v

    @property
    def V3(self) -> np.ndarray:
        """V_FE^{n+1/2} after the last step [mm/s], (n3_nodes, 3)."""
        return self._v

    def N(self):
        """N (n_s × n3_nodes, scipy CSR): u_L = N u_FE for the slave lattice nodes ``slave_nodes``."""
        import scipy.sparse as sp
        t = self.ties
        return sp.csr_matrix((t.coeffs, t.masters, t.offsets), shape=(t.n_slaves, t.n_nodes))

    def record(self) -> dict:
        out = super().record()
        nm = self.name
        for c in range(3):
            out[f"{nm}_lattice_{_COMP[c]}"] = float(self._fl[c])
        out[f"{nm}_energy"] = self._E
        out[f"{nm}_kinetic"] = (0.5 * float(np.einsum("i,ij,ij->", self.M, self._vold, self._v))
                                 if self.M is not None else 0.0)
        out[f"{nm}_energy_correction"] = (self._dKE - self._dKE0) + self._Wd
        return out

    def static_terms(self, t: float = 0.0, need_f3: bool = True):
        raise TypeError(f"FE region '{self.name}' ties the lattice to the FE interface (tie='lattice_slaves'): its "
                        "static terms are reverse_static_terms(); use coupled_static_solution / frequency_range")

    def reverse_static_terms(self, t: float = 0.0):
        """(N, slave_nodes, A33, f3): u_L = N u_FE (n_s × k per component, CSR), f3 = A_31 U_1(t) [N]."""
        if self.mode == "scalar":
            f3 = float(self._h(t)) * self._b3
        elif self.mode == "vector":
            f3 = self._A31p @ np.asarray(self._h(t), dtype=float)
        else:
            f3 = np.zeros(self.n3)
        return self.N(), self.slave_nodes, self.op.A33, f3


# ------------------------------------------------------------------------------------------- builder
def _bbox(P):
    return P.min(axis=0), P.max(axis=0)


def _fmt_box(lo, hi):
    return "[" + ", ".join(f"{a:.6g}..{b:.6g}" for a, b in zip(lo, hi)) + "] mm"


def couple(meso, spec_or_region, interface_face, *, kinematic_history=None, axis: typing.Optional[int] = None,
           direction=None, name: typing.Optional[str] = None, comm=None, condense_kwargs: typing.Optional[dict] = None,
           match: str = "exact", tol: typing.Optional[float] = None, bary_tol: float = 1e-6,
           dist_tol: typing.Optional[float] = None, rows: str = "auto", space: str = "auto",
           coverage_warn: float = 0.5, tie: str = "auto", fe_mass: bool = False,
           tie_density: float = AUTO_TIE_DENSITY, followers=None) -> CondensedFERegion:
    """Condense an FE region and tie it to a named lattice face; return the provider.

    The provider is a :class:`CondensedFERegion` (FE interface nodes are slaves of lattice surface triangles,
    eqs. (18)–(20)) or, for an FE interface much coarser than the lattice face, a :class:`LatticeSlaveFERegion`
    (the lattice face nodes are slaves of the FE surface triangles, and the FE interface DOFs get mass and become
    DOFs of the explicit loop).  ``provider.tie`` says which.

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
            nodes (``provider.slave_density``) — with the FE-slave tie only.
        tie: ``"fe_slaves"`` — FE interface nodes follow lattice triangles (:class:`CondensedFERegion`);
            ``"lattice_slaves"`` — lattice face nodes follow FE triangles (:class:`LatticeSlaveFERegion`);
            ``"auto"`` (default) — ``"lattice_slaves"`` when the FE interface has fewer than ``tie_density`` nodes per
            lattice face node it covers and every FE interface node carries at least one lattice node, else
            ``"fe_slaves"`` (docs/fe_coupling.md, "Reverse tie").
        fe_mass: with the reverse tie, add the FE region's lumped interface mass to the FE interface DOFs.
        tie_density: the FE-nodes-per-lattice-face-node ratio below which ``"auto"`` takes the reverse tie.
        followers: :class:`Follower` list (set-1 DOFs following rigid lattice platens); FE-slave tie only
            (``"auto"`` then keeps it; ``"lattice_slaves"`` raises).  Pass the LatticeModel as ``meso`` (or let the
            solver attach it) for the default mass weights.

    Raises:
        InterfaceMismatchError: unknown or empty lattice face, an FE interface node outside the lattice face
            (names the region, group, node, its distance to the face and both bounding boxes), or (``match="exact"``)
            a bounding-box mismatch.
    """
    from csl_fem.fe.condensation import CondensedOperator
    if tie not in ("auto", "fe_slaves", "lattice_slaves"):
        raise ValueError(f"tie = {tie!r} is invalid: use 'auto', 'fe_slaves' or 'lattice_slaves'")
    if followers:
        if tie == "lattice_slaves":
            raise ValueError("followers (set-1 DOFs following lattice platens) need the FE-slave tie: use "
                             "tie='fe_slaves' or 'auto'")
        tie = "fe_slaves"
    from csl_fem.lattice.model import LatticeModel
    model = meso if isinstance(meso, LatticeModel) else None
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
    # how much of the lattice face the FE actually grips with the FE-slave tie: only the masters (vertices of the
    # triangles that contain FE nodes) receive force; an FE interface much coarser than the lattice surface spacing
    # samples the face at a few points and makes the coupling locally too compliant (docs/fe_coupling.md)
    face_nodes = np.unique(T_all)
    face_coverage = float(np.isin(face_nodes, ties.master_ids).mean())
    slave_density = float(ties.n_slaves / face_nodes.size)
    rev, why = None, ""
    if tie == "lattice_slaves":
        rev, why = _reverse_ties(op, X, tri_list, faces, fmap, groups, match, dist_tol, bary_tol, label)
    elif tie == "auto":
        try:
            rev, why = _reverse_ties(op, X, tri_list, faces, fmap, groups, match, dist_tol, bary_tol, label)
        except ValueError as e:   # pragma: no cover - auto falls back to the FE-slave tie
            rev, why = None, str(e)
        if rev is None and tie == "lattice_slaves":
            raise InterfaceMismatchError(why)
    use_rev = tie == "lattice_slaves"
    if tie == "auto" and rev is not None:
        ties_r, slaves_r = rev
        carried = np.zeros(ties_r.n_nodes)
        np.add.at(carried, ties_r.masters, ties_r.coeffs)
        use_rev = bool(ties.n_slaves < tie_density * slaves_r.size and np.all(carried > 0))
    if use_rev:
        ties_r, slaves_r = rev
        pv = LatticeSlaveFERegion(op, ties_r, slaves_r, X.shape[0], kinematic_history, axis=axis, direction=direction,
                                  name=name, fe_mass=fe_mass, model=model)
        pv.forward_ties = ties
        pv.face_coverage = float(slaves_r.size / face_nodes.size)
        pv.slave_density = slave_density
        return pv
    pv = CondensedFERegion(op, ties, kinematic_history, axis=axis, direction=direction, name=name, rows=rows,
                           space=space, followers=followers, model=model)
    pv.face_coverage = face_coverage
    pv.slave_density = slave_density
    if match == "exact" and (pv.face_coverage < coverage_warn or pv.slave_density < coverage_warn):
        import warnings
        warnings.warn(f"FE region '{label}': its interface has {ties.n_slaves} nodes for the {face_nodes.size} lattice "
                      f"nodes of face(s) {faces}, of which {100 * pv.face_coverage:.0f} % are tied: the FE interface "
                      "is much coarser than the lattice surface, the face is gripped at a few points and the coupling "
                      "is too compliant (≈ +5 % at 0.5 FE nodes per lattice node, +30 % at 0.1) — refine the FE "
                      "interface (lc_interface ≲ the lattice surface spacing 2ξd_a) or tie the lattice face to the FE "
                      "interface (tie='lattice_slaves' or 'auto')", stacklevel=2)
    return pv


def _planar_triangulation(P):
    """Delaunay triangles of points P (k, 3) lying in one plane, or None if they are not coplanar."""
    from scipy.spatial import Delaunay
    c = P.mean(axis=0)
    _, sv, vt = np.linalg.svd(P - c, full_matrices=False)
    ext = float(sv[0]) if sv.size else 0.0
    if P.shape[0] < 3 or ext <= 0 or sv[2] > 1e-9 * ext:
        return None
    Q = (P - c) @ vt[:2].T
    return Delaunay(Q).simplices.astype(np.int64)


def _reverse_ties(op, X, tri_list, faces, fmap, groups, match, dist_tol, bary_tol, label):
    """Ties of the lattice face nodes (slaves) to the FE interface triangles (masters = FE interface nodes).

    Returns ((ties, slave_nodes), "") or (None, reason)."""
    Y = np.asarray(op.interface_coords, dtype=float)
    if op.interface_triangles is not None:
        T_fe = np.asarray(op.interface_triangles, dtype=np.int64)
        tg_fe = np.asarray(op.interface_triangle_group, dtype=np.int64)
    else:   # an operator without its surface triangles (assembled, or an older npz): planar groups only
        T_list, g_list = [], []
        for gi in range(len(groups)):
            idx = np.flatnonzero(op.interface_group == gi)
            tri = _planar_triangulation(Y[idx])
            if tri is None:
                return None, (f"FE region '{label}': the operator does not hold its interface triangles and group "
                              f"'{groups[gi]}' is not planar; re-condense it from its FERegion")
            T_list.append(idx[tri])
            g_list.append(np.full(len(tri), gi, dtype=np.int64))
        T_fe, tg_fe = np.concatenate(T_list), np.concatenate(g_list)
    ttag = np.array([faces.index(fmap[groups[g]]) for g in tg_fe], dtype=np.int64)
    # each lattice face node once, tagged with the first of its faces
    node_tag = {}
    for fi in range(len(faces)):
        for i in np.unique(tri_list[fi]).tolist():
            node_tag.setdefault(i, fi)
    cand = np.array(sorted(node_tag), dtype=np.int64)
    ctag = np.array([node_tag[i] for i in cand.tolist()], dtype=np.int64)
    tri, _, _ = build_ties(Y, T_fe, X[cand], triangle_tags=ttag, slave_tags=ctag, dist_tol=dist_tol,
                           bary_tol=bary_tol, outside="skip")
    inside = tri >= 0
    if match == "exact" and not inside.all():
        i = int(cand[np.flatnonzero(~inside)[0]])
        return None, (f"FE region '{label}': lattice face node {i} at {X[i].tolist()} mm lies outside every FE "
                      f"interface triangle ({int((~inside).sum())} of {cand.size} face nodes); the reverse tie needs "
                      "the FE interface to cover the lattice face")
    if not inside.any():
        return None, f"FE region '{label}': no lattice face node lies on its interface triangles"
    slaves = cand[inside]
    ties_r = build_ties(Y, T_fe, X[slaves], triangle_tags=ttag, slave_tags=ctag[inside], dist_tol=dist_tol,
                        bary_tol=bary_tol)
    return (ties_r, slaves), ""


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


def _is_reverse(pv) -> bool:
    return getattr(pv, "tie", "fe_slaves") == "lattice_slaves"


def _coupled_K(model, providers, t):
    """K = K_lattice + Σ Φᵀ A_33 Φ (sparse) and f = −Σ Φᵀ A_31 U_1(t) over the lattice DOFs (FE-slave ties only;
    :func:`_reduced_system` handles reverse ties)."""
    import scipy.sparse as sp
    K = lattice_stiffness(model)
    f = np.zeros(6 * model.n_nodes)
    for pv in providers:
        if _is_reverse(pv):
            raise TypeError(f"provider '{pv.name}' ties lattice nodes to the FE interface: use _reduced_system")
        Pm, A33, f3 = pv.static_terms(t)
        cols = np.unique(Pm.tocoo().col)             # master translation DOFs
        sub = Pm.tocsc()[:, cols].toarray()          # (n3, nc)
        Kc = sub.T @ (A33 @ sub)                     # (nc, nc) dense
        nc = len(cols)
        K = K + sp.csr_matrix((Kc.ravel(), (np.repeat(cols, nc), np.tile(cols, nc))), shape=K.shape)
        f -= Pm.T @ f3
    return K.tocsr(), f


def _reduced_system(model, providers, t):
    """The coupled elastic system in the coordinates of the explicit loop.

    Augmented DOFs z = [lattice DOFs (6 n); u_FE of each reverse-tie provider (3 k_p)], K_aug = blockdiag(K_lattice
    + Σ_fwd Φᵀ A_33 Φ, A_33 of each reverse provider), f_aug = [−Σ_fwd Φᵀ A_31 U_1; −A_31 U_1 of each reverse
    provider].  The reduced DOFs q are z without the slave translations of the reverse ties (``keep``, sorted
    indices into z), z = T q with u_L = N u_FE.  Returns (K_r = Tᵀ K_aug T, f_r = Tᵀ f_aug, T, keep, offsets) with
    offsets[p] the first augmented index of reverse provider p's u_FE (None for the others).
    """
    import scipy.sparse as sp
    providers = list(providers)
    fwd = [pv for pv in providers if not _is_reverse(pv)]
    rev = [pv for pv in providers if _is_reverse(pv)]
    K_L, f_L = _coupled_K(model, fwd, t)
    n6 = 6 * model.n_nodes
    offsets, blocks, fs = [], [K_L], [f_L]
    o = n6
    for pv in providers:
        if _is_reverse(pv):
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
    return K_r, f_r, T, keep, offsets


def _reduced_fixed(keep, fixed):
    """Positions in the reduced coordinates of the lattice DOFs ``fixed`` (same order); a tied DOF raises."""
    fixed = np.zeros(0, dtype=np.int64) if fixed is None else np.asarray(fixed, dtype=np.int64).ravel()
    pos = np.searchsorted(keep, fixed)
    bad = (pos >= keep.size) | (keep[np.minimum(pos, keep.size - 1)] != fixed)
    if np.any(bad):
        d = int(fixed[np.flatnonzero(bad)[0]])
        raise ValueError(f"DOF {d % 6} of lattice node {d // 6} is fixed but tied to an FE interface (reverse tie)")
    return pos


def coupled_static_solution(model, providers=(), fixed=None, t: float = 0.0, values=None, return_fe: bool = False):
    """Static elastic solution U (n, 6) of the lattice + condensed FE regions at time t.

    K U = f with K = K_lattice + Σ Φᵀ A_33 Φ, f = −Σ Φᵀ A_31 U_1(t); ``fixed`` (global DOF indices 6 i + d) are
    held at ``values`` (same length, default 0).  The reduced system must be non-singular (pin rigid modes).
    With reverse ties (lattice nodes as slaves of the FE interface) the system is solved in the loop's reduced
    coordinates (:func:`_reduced_system`) and ``return_fe=True`` also returns the list of each provider's u_FE
    (n3_nodes, 3) (None for FE-slave ties).
    """
    import scipy.sparse.linalg as spla
    providers = list(providers)
    if any(_is_reverse(pv) for pv in providers):
        K, f, T, keep, offsets = _reduced_system(model, providers, t)
        n = K.shape[0]
        pos = _reduced_fixed(keep, fixed)
        q = np.zeros(n)
        if values is not None:
            q[pos] = np.broadcast_to(np.asarray(values, dtype=float).ravel(), pos.shape)
        fx = np.unique(pos)
        free = np.setdiff1d(np.arange(n), fx)
        rhs = f[free] - K[free][:, fx] @ q[fx]
        q[free] = spla.spsolve(K[free][:, free].tocsc(), rhs)
        z = T @ q
        U = z[:6 * model.n_nodes].reshape(-1, 6)
        if not return_fe:
            return U
        ufe = [None if o is None else z[o:o + pv.op.n3].reshape(-1, 3) for pv, o in zip(providers, offsets)]
        return U, ufe
    K, f = _coupled_K(model, providers, t)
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
    if return_fe:
        return u.reshape(-1, 6), [None] * len(providers)
    return u.reshape(-1, 6)


def coupled_omega_max(model, providers=(), t: float = 0.0, tol: float = 1e-8, seed=None) -> float:
    """Highest angular frequency [rad/s] of the free elastic lattice + condensed FE regions (FE-slave ties, followers
    included: K = K_lattice + Σ Pmᵀ A Pm of :func:`_coupled_K`; ARPACK, as :func:`frequency_range` without its
    shift-invert solve for ω_min).  No DOF is held, so it bounds the ω_max of the constrained loop from above
    (a constraint only restricts the Rayleigh quotient); damage only lowers the stiffness.  The true critical step
    of the central-difference scheme is 2/ω_max.  ``seed``: a fixed ARPACK start vector (reproducible to the last
    bit, e.g. serial against MPI runs); None: ARPACK's random one."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    K, _ = _coupled_K(model, list(providers), t)
    Linv = np.zeros((model.n_nodes, 6, 6))
    Linv[:, [0, 1, 2], [0, 1, 2]] = 1.0 / np.sqrt(model.mass)[:, None]
    Linv[:, 3:, 3:] = np.linalg.inv(np.linalg.cholesky(model.inertia))
    Li = sp.block_diag(list(Linv), format="csr")
    Kt = (Li @ K @ Li.T).tocsr()
    Kt = 0.5 * (Kt + Kt.T)
    v0 = None if seed is None else np.random.default_rng(seed).standard_normal(Kt.shape[0])
    return float(np.sqrt(spla.eigsh(Kt, k=1, which="LA", return_eigenvectors=False, tol=tol, v0=v0)[0]))


def frequency_range(model, providers=(), fixed=None, t: float = 0.0, rigid_tol: float = 1e-8):
    """(ω_min, ω_max) [rad/s] of the coupled system K − ω² M on the free DOFs (ARPACK).

    ω_min is the lowest *elastic* frequency: up to 6 rigid-body (zero) modes left by ``fixed`` are skipped
    (eigenvalues below ``rigid_tol`` · ω_max²).  The true critical step of the central-difference scheme is
    2/ω_max (the solver's Gershgorin step is a lower bound of it); C = 2 ω_min critically damps the lowest mode."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    providers = list(providers)
    nn = model.n_nodes
    Linv = np.zeros((nn, 6, 6))
    Linv[:, [0, 1, 2], [0, 1, 2]] = 1.0 / np.sqrt(model.mass)[:, None]
    Linv[:, 3:, 3:] = np.linalg.inv(np.linalg.cholesky(model.inertia))
    Li = sp.block_diag(list(Linv), format="csr")
    if any(_is_reverse(pv) for pv in providers):
        # reduced coordinates of the loop: the FE interface DOFs carry the lumped M_FE of the reverse provider
        K, _, _, keep, _ = _reduced_system(model, providers, t)
        fe_inv = []
        for pv in providers:
            if _is_reverse(pv):
                pv.attach(model)
                fe_inv.append(np.repeat(1.0 / np.sqrt(pv.M), 3))
        Li = sp.block_diag([Li, sp.diags(np.concatenate(fe_inv))], format="csr")[keep][:, keep]
        fixed = np.unique(_reduced_fixed(keep, fixed))
    else:
        K, _ = _coupled_K(model, providers, t)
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
