"""The reverse tie: lattice face nodes follow the surface triangles of a condensed FE region whose interface DOFs
are DOFs of the explicit loop — paper Sect. 5, eqs. (18)–(27) with the roles of master and slave swapped
(docs/fe_coupling.md, "Reverse tie").

Units: N, mm, s, tonne (stiffness N/mm, mass tonne, energy N·mm).

:class:`LatticeSlaveFERegion` is for an FE interface much coarser than the lattice face: the lattice face nodes
follow the FE surface triangles (u_L = N u_FE, P1 shape functions), the FE interface DOFs become DOFs of the
explicit loop with the lumped mass M_FE = Nᵀ m_L of the slaves they carry (plus optionally the FE interface mass),
the lattice forces on the slaves reach them through Nᵀ, and the solver's ``constrain_velocities`` hook integrates
them.  It is a sibling of the forward tie :class:`csl_fem.fe.providers.forward.CondensedFERegion` (their common
part: :class:`csl_fem.fe.providers.base.CondensedRegionProvider`) and exposes its DOFs to the solver through
``dof_mass()`` / ``dof_velocities()`` (:mod:`csl_fem.solver.provider`).
"""
from __future__ import annotations

import typing

import numpy as np

from csl_fem.fe.master_slave import HAVE_NUMBA as _HAVE_NUMBA
from csl_fem.fe.master_slave import MasterSlaveTies, scatter_to_masters, slave_displacements
from csl_fem.fe.providers.base import COMPONENTS as _COMP
from csl_fem.fe.providers.base import CondensedRegionProvider
from csl_fem.solver.provider import StepContext

__all__ = ["LatticeSlaveFERegion"]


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


if _HAVE_NUMBA:  # pragma: no branch
    import numba as _nb
    _reverse_step = _nb.njit(cache=True)(_reverse_step_kernel)
    _kin_fn = _nb.njit(cache=True)(_kin_kernel)
else:  # pragma: no cover
    _reverse_step, _kin_fn = _reverse_step_kernel, _kin_kernel


class LatticeSlaveFERegion(CondensedRegionProvider):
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
        self.slave_nodes = sl
        self.fe_mass = bool(fe_mass)
        self.rows_method = "reverse"
        self.space = "fe"
        self._rows = None
        super().__init__(op, ties, n_nodes, kinematic_history, axis=axis, direction=direction, name=name,
                         followers=None)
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
        self._static_t = None     # the time of a static state set by set_static_state (None: none)

    def set_static_state(self, u_fe, t: float = 0.0) -> None:
        """Put the provider in a static state: FE interface displacements u_FE = ``u_fe`` (k, 3) [mm] at rest at time
        t [s] (e.g. the static solution, :func:`csl_fem.solver.analysis.coupled_static_solution` calls it), with P_3,
        E_FE, ``reaction()`` and ``record()`` evaluated there.  ``forces(U, t)`` at the same t with the slaves at N u_FE
        keeps that state; any other call (e.g. a run that starts from rest) forgets it and starts afresh."""
        u = np.asarray(u_fe, dtype=float)
        if u.shape != self._u.shape or not np.all(np.isfinite(u)):
            raise ValueError(f"FE region '{self.name}': u_fe must be a finite ({self._u.shape[0]}, 3) array of FE "
                             f"interface displacements [mm], got shape {u.shape}")
        self.reset()
        self._u[...] = u
        self._evaluate(float(t), True)
        self._static_t = float(t)

    def _slaves_follow(self, U) -> bool:
        """Whether the slave lattice nodes of U are at N u_FE (to 1e-9 of the displacements)."""
        Nu = np.empty((self.slave_nodes.size, 3))
        slave_displacements(self.ties, self._u, out=Nu)
        Us = np.asarray(U)[self.slave_nodes, :3]
        scale = max(float(np.abs(Us).max(initial=0.0)), float(np.abs(Nu).max(initial=0.0)))
        return bool(np.abs(Us - Nu).max(initial=0.0) <= 1e-9 * scale)

    def _refuse_stale(self, U) -> None:
        """A fresh state (u_FE = 0) only matches lattice displacements whose slave nodes are at rest."""
        Us = np.asarray(U)[self.slave_nodes, :3]
        if np.any(Us != 0.0):
            raise RuntimeError(
                f"FE region '{self.name}' (reverse tie): forces(U, t) at lattice displacements that move its slave "
                f"lattice nodes (max |U| = {float(np.abs(Us).max()):.4g} mm) while its own FE interface DOFs u_FE are "
                "at rest: u_FE is a state of the provider, advanced only by the explicit loop, so its P_3, reaction() "
                "and record() would be those of u_FE = 0.  For a static state solve with "
                "coupled_static_solution(model, providers, ...) (it sets u_FE) or call set_static_state(u_fe, t)")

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
        self._static_t = None
        super().set_state({k: v for k, v in state.items() if k in self._STATE})
        for k in self._RSTATE:
            setattr(self, k, float(state[k]))
        for k in self._RARRAYS:
            np.copyto(getattr(self, k), np.asarray(state[k], dtype=float).reshape(getattr(self, k).shape))

    # -------------------------------------------------------------------------------- ForceProvider
    def forces(self, U, t):
        """Zero on the lattice DOFs; evaluates P_3 = A_31 U_1(t) + A_33 u_FE^n, E_FE and W_1 at t_n (u_FE^n: the
        provider's own DOFs, advanced by Δt V_FE^{n−1/2} when the time moves on).

        A static state (:meth:`set_static_state`) is kept for a call at its time with the slaves at N u_FE, else
        forgotten.  A fresh state (u_FE = 0: a new run, or the time going back) refuses lattice displacements that
        move the slave nodes (RuntimeError): u_FE would not follow them."""
        t = float(t)
        if self._static_t is not None:
            if t == self._static_t and self._slaves_follow(U):
                return self._F
            self.reset()
        if self._t is None or t < self._t:
            self.reset()
        elif t > self._t and self._pending:
            self._u += self._dt_pend * self._v
            self._pending = 0.0
        first = self._t is None
        if first:
            self._refuse_stale(U)
        self._evaluate(t, first)
        return self._F

    def _kin(self, va, vb, sa, sb):
        """½ va M_FE vb − ½ Σ_L m_L sa·sb (the reduced kinetic energy minus the slaves' share the solver counts)."""
        return float(_kin_fn(self.M, va, vb, self._mL, sa, sb))

    def constrain_velocities(self, step, t, dt, damping, V, Vn, F, Fext, a, b) -> None:
        """V_FE^{n+1/2} = a V_FE^{n−1/2} + b M_FE⁻¹ (Nᵀ (F_ext − F)_L − P_3); slaves: Vn_L = N V_FE^{n+1/2}
        (the solver's positional call; :meth:`constrain` is the typed one, same update)."""
        self._step(step, t, dt, damping, V, Vn, F, Fext, a, b)

    def constrain(self, ctx: StepContext) -> None:
        """The typed form of :meth:`constrain_velocities` (same update)."""
        self._step(ctx.step, ctx.t, ctx.dt, ctx.damping, ctx.V, ctx.Vn, ctx.F, ctx.Fext, ctx.a, ctx.b)

    def _step(self, step, t, dt, damping, V, Vn, F, Fext, a, b) -> None:
        """The FE interface DOFs' update of step n (see :meth:`constrain_velocities`)."""
        self._need_model()
        self._static_t = None                     # a step: the state is a dynamic one from now on
        ls = self.slave_nodes
        ties = self.ties
        if step == 0:
            # V_FE^0: the lattice-mass-weighted mean of the slaves' initial velocities (exact for a rigid motion)
            np.multiply(self._mL[:, None], V[ls, :3], out=self._fs)
            self._ffe[...] = 0.0
            scatter_to_masters(ties, self._fs, self._ffe, 1.0)
            wsum = np.zeros(self._v.shape[0])
            np.add.at(wsum, ties.masters, ties.coeffs * self._mL[ties.slaves])
            # (an FE node that carries no slave — possible with fe_mass — starts at rest, not at 0/0)
            self._v[...] = 0.0
            np.divide(self._ffe, wsum[:, None], out=self._v, where=wsum[:, None] > 0)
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

    def dof_mass(self) -> np.ndarray:
        """(k,) the lumped mass M_FE [tonne] of each FE interface node (Nᵀ m_L [+ the FE interface mass]), the mass of
        the provider's own DOFs (3 translations per node); needs the lattice model (:meth:`attach`)."""
        self._need_model()
        return self.M.copy()

    def dof_velocities(self) -> np.ndarray:
        """(k, 3) V_FE^{n+1/2} [mm/s] of the FE interface DOFs after the last step (a copy of :attr:`V3`)."""
        return self._v.copy()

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
