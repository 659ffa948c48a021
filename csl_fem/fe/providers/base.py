"""The common part of the condensed FE-region providers (paper Sect. 5, eqs. (18)–(27)).

Units: N, mm, s, tonne (stiffness N/mm, energy N·mm).

:class:`CondensedRegionProvider` holds what both tie directions share — the condensed operator, the kinematic set 1
(zero, a scalar history h(t) d or a full vector history, :meth:`CondensedRegionProvider.U1`), the set-1 followers
(:class:`~csl_fem.fe.followers.Follower`), the per-step matvec P = A x in one dense row-by-row product (``row_dots``, fixed order) without allocation,
the stored energy E_FE = ½ [U_1; U_3]ᵀ A [U_1; U_3], the trapezoidal work W_1 of the kinematic set, the reactions
P_1 = A_11 U_1 + A_13 U_3 (eq. (26)) and the history columns.  The two providers are siblings of it:

* :class:`csl_fem.fe.providers.forward.CondensedFERegion` — FE interface nodes are slaves of lattice triangles
  (eqs. (18)–(20), ``tie = "fe_slaves"``);
* :class:`csl_fem.fe.providers.reverse.LatticeSlaveFERegion` — lattice face nodes are slaves of the FE surface
  triangles and the FE interface DOFs are DOFs of the explicit loop (``tie = "lattice_slaves"``).

A subclass sets the interface vector x (U_3, or u_M / u_f) in ``self._x`` and calls :meth:`_evaluate`; it provides
``U3``, ``P3``, ``forces``, ``stiffness_rows``.
"""
from __future__ import annotations

import bisect
import typing

import numpy as np

import numba

from csl_fem.fe.followers import Follower
from csl_fem.jit import twins
from csl_fem.fe.master_slave import MasterSlaveTies
from csl_fem.solver.provider import ForceProvider


def _row_dots_source(A, x, out):
    """out_i = Σ_j A_ij x_j for every row i, each row in one fixed order — four interleaved partial sums over j,
    added as (s0 + s1) + (s2 + s3), then the remainder — whichever rows a process holds and whatever BLAS the
    machine has: a BLAS ``dgemv`` kernel sums a row in an order that depends on where the row falls in its block of
    rows, so split products under MPI would differ from the serial one. Four rows at a time (x read once for them);
    memory-bound like ``dgemv`` (docs/performance.md)."""
    m, n = A.shape
    n4 = n - n % 4
    for b in numba.prange((m + 3) // 4):
        i0 = 4 * b
        if i0 + 4 <= m:
            r0, r1, r2, r3 = A[i0], A[i0 + 1], A[i0 + 2], A[i0 + 3]
            a00 = a01 = a02 = a03 = a10 = a11 = a12 = a13 = 0.0
            a20 = a21 = a22 = a23 = a30 = a31 = a32 = a33 = 0.0
            for j in range(0, n4, 4):
                x0, x1, x2, x3 = x[j], x[j + 1], x[j + 2], x[j + 3]
                a00 += r0[j] * x0
                a01 += r0[j + 1] * x1
                a02 += r0[j + 2] * x2
                a03 += r0[j + 3] * x3
                a10 += r1[j] * x0
                a11 += r1[j + 1] * x1
                a12 += r1[j + 2] * x2
                a13 += r1[j + 3] * x3
                a20 += r2[j] * x0
                a21 += r2[j + 1] * x1
                a22 += r2[j + 2] * x2
                a23 += r2[j + 3] * x3
                a30 += r3[j] * x0
                a31 += r3[j + 1] * x1
                a32 += r3[j + 2] * x2
                a33 += r3[j + 3] * x3
            s0 = (a00 + a01) + (a02 + a03)
            s1 = (a10 + a11) + (a12 + a13)
            s2 = (a20 + a21) + (a22 + a23)
            s3 = (a30 + a31) + (a32 + a33)
            for j in range(n4, n):
                s0 += r0[j] * x[j]
                s1 += r1[j] * x[j]
                s2 += r2[j] * x[j]
                s3 += r3[j] * x[j]
            out[i0] = s0
            out[i0 + 1] = s1
            out[i0 + 2] = s2
            out[i0 + 3] = s3
        else:                       # the last rows: the same order, one row at a time
            for i in range(i0, m):
                r = A[i]
                a0 = a1 = a2 = a3 = 0.0
                for j in range(0, n4, 4):
                    a0 += r[j] * x[j]
                    a1 += r[j + 1] * x[j + 1]
                    a2 += r[j + 2] * x[j + 2]
                    a3 += r[j + 3] * x[j + 3]
                s = (a0 + a1) + (a2 + a3)
                for j in range(n4, n):
                    s += r[j] * x[j]
                out[i] = s


# one source, two compilations (csl_fem.jit.twins): the same bits, the parallel one for matrices large enough to
# pay for waking the thread team
_row_dots_serial, _row_dots_parallel = twins(_row_dots_source, cache=True, nogil=True)
_PARALLEL_ENTRIES = 1_000_000


def row_dots(A, x, out):
    """``out = A @ x`` for a C-ordered (m, n) float64 matrix, row by row in a fixed order (see the kernel)."""
    if A.shape[0] * A.shape[1] >= _PARALLEL_ENTRIES:
        _row_dots_parallel(A, x, out)
    else:
        _row_dots_serial(A, x, out)
    return out

__all__ = ["CondensedRegionProvider", "COMPONENTS", "as_scalar_history"]

#: component letters of the history columns (``<name>_P3_x`` …)
COMPONENTS = "xyz"
_COMP = COMPONENTS


class _FastPiecewiseLinear:
    """f(t) of a PiecewiseLinear (constant beyond its ends) by bisection on Python floats: no NumPy call and no
    allocation per step (``PiecewiseLinear.__call__`` converts its tuples to arrays on every call)."""

    def __init__(self, times, values):
        self.t = [float(v) for v in times]
        self.v = [float(v) for v in values]

    def __call__(self, t):
        tt, vv = self.t, self.v
        if t <= tt[0]:
            return vv[0]
        if t >= tt[-1]:
            return vv[-1]
        j = bisect.bisect_right(tt, t)
        t0, t1 = tt[j - 1], tt[j]
        return vv[j - 1] + (vv[j] - vv[j - 1]) * (t - t0) / (t1 - t0)


def as_scalar_history(h):
    """A callable t [s] → U_1 [mm] from a PiecewiseLinear, a number, (t, value) pairs or a callable; None if h is
    None.  A PiecewiseLinear (or what :func:`csl_fem.solver.loading.as_history` makes of a number or pairs) is
    evaluated without NumPy calls (no allocation per step)."""
    if h is None:
        return None
    from csl_fem.solver.loading import PiecewiseLinear, as_history
    if not isinstance(h, PiecewiseLinear):
        if callable(h):
            return h
        h = as_history(h)
    return _FastPiecewiseLinear(h.times, h.values)


class CondensedRegionProvider(ForceProvider):
    """Base of the condensed FE-region providers (not used directly): operator, set 1, followers, matvec, energy,
    work, reactions, history columns.

    Args:
        op: the :class:`~csl_fem.fe.condensation.CondensedOperator` of the region.
        ties: the :class:`~csl_fem.fe.master_slave.MasterSlaveTies` of the interface (their meaning depends on the
            tie direction).
        n_nodes: number of lattice nodes.
        kinematic_history, axis, direction: the set-1 history, see :class:`~csl_fem.fe.providers.CondensedFERegion`.
        name: prefix of the history columns.
        followers: :class:`~csl_fem.fe.followers.Follower` list (set-1 DOFs following lattice platens).

    Sign convention: P_1, P_3 are forces applied *to* the FE region [N]; in equilibrium Σ P_1 + Σ P_3 = 0.
    """

    tie = None

    def __init__(self, op, ties: MasterSlaveTies, n_nodes: int, kinematic_history=None, *,
                 axis: typing.Optional[int] = None, direction: typing.Optional[np.ndarray] = None, name: str = "fe",
                 followers=None):
        self.op = op
        self.ties = ties
        self.name = str(name)
        self.n_nodes = int(n_nodes)
        self._setup_followers(op, followers, name)
        self._setup_kinematics(op, kinematic_history, axis, direction, name)
        self._groups = [(g, op.interface_slice(g)) for g in op.group_names] if len(op.group_names) > 1 else []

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
            h = as_scalar_history(h)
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
        self._split = None

    # ---------------------------------------------------------------------- the step's dense product
    @property
    def matvec_rows(self) -> int:
        """Rows of the per-step dense matrix ([P1;] P_int): the length of the product :meth:`split_matvec` splits."""
        return int(self._pb.size)

    def split_matvec(self, lo: int, hi: int, gather) -> None:
        """Keep only rows ``lo:hi`` of the per-step matrix (the others are freed) and compute the product's other
        rows through ``gather(mine, full)``: it must fill ``full`` (all :attr:`matvec_rows` rows of P) from every
        part's ``mine`` (rows lo:hi here) — e.g. an MPI ``Allgatherv`` over ranks that hold consecutive row blocks
        (:class:`csl_fem.distributed.providers.ProviderBridge`).  Forces, E_FE, W_1 and the records are then formed
        from the gathered P as before, so they are unchanged as long as each row's dot product is (a row of a
        C-ordered matrix times a vector, :func:`row_dots`: the same reduction whichever block the row lies in).  Per-step cost
        (hi − lo) × columns; memory of the matrix likewise.  Irreversible; call it before the first step."""
        lo, hi = int(lo), int(hi)
        if not (0 <= lo <= hi <= self.matvec_rows):
            raise ValueError(f"FE region '{self.name}': split_matvec rows {lo}:{hi} outside 0:{self.matvec_rows}")
        if not callable(gather):
            raise TypeError(f"FE region '{self.name}': gather must be callable (mine, full), got {gather!r}")
        self._A = np.ascontiguousarray(self._A[lo:hi])      # a copy: the full matrix is freed with its last reference
        self._split = (np.zeros(hi - lo), gather)

    def _matvec(self) -> None:
        """P = A [head; x] into the buffer ``_pb`` (the step's one dense product; split: this part's rows, gathered)."""
        if self._split is None:
            row_dots(self._A, self._ub, self._pb)
        else:
            mine, gather = self._split
            row_dots(self._A, self._ub, mine)
            gather(mine, self._pb)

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

    def _evaluate(self, t, first):
        """P_int = [g | A_int] [h; x] (or the vector / zero forms), E_FE and the trapezoidal W_1 at time t, with the
        interface vector x already in its buffer."""
        mode = self.mode
        if mode == "scalar":
            h = float(self._h(t))
            self._ub[0] = h
            self._matvec()
            q = h * self._a11 + float(self._g @ self._x)          # d·P1
            self._E = 0.5 * (float(self._x @ self._px) + h * q)
            if not first:
                self._W += 0.5 * (self._q_prev + q) * (h - self._h_prev)
            self._q_prev, self._h_prev, self._hval = q, h, h
        elif mode == "vector":
            U1 = np.asarray(self._h(t), dtype=float)
            n1p = self._n1p
            self._ub[:n1p] = U1
            self._matvec()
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
            self._matvec()
            self._E = 0.5 * float(self._ub @ self._pb)
        self._t = t

    def energy(self) -> float:
        """E_FE = ½ [U1; U3]ᵀ A [U1; U3] at the last ``forces`` call [N·mm]."""
        return self._E

    def external_work(self) -> float:
        """W_1: cumulative (trapezoidal) work of P_1 on U_1 up to the last ``forces`` call [N·mm]."""
        return self._W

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
    def set1_components(self) -> np.ndarray:
        """(n1,) the component (0, 1, 2 = x, y, z) of each set-1 DOF, in the order of :attr:`U1` and :meth:`P1`."""
        return self._comp1.copy()

    def set1_mean_displacement(self, component: int) -> float:
        """Mean of U_1 over the set-1 DOFs of ``component`` (0, 1, 2) at the last ``forces`` call [mm], e.g. the
        actuator displacement of a scalar history along that axis; 0.0 for a region without set 1 (U_1 ≡ 0)."""
        if component not in (0, 1, 2):
            raise ValueError(f"FE region '{self.name}': component = {component!r} is invalid: use 0, 1 or 2")
        if not self.n1:
            return 0.0
        sel = self._comp1 == int(component)
        if not sel.any():
            raise ValueError(f"FE region '{self.name}': set 1 has no DOF of component {component} (its components "
                             f"are {sorted(set(int(c) for c in self._comp1))})")
        return float(self.U1[sel].mean())

    @property
    def follower_displacements(self) -> np.ndarray:
        """u_f of each follower at the last ``forces`` call [mm], (n_f,)."""
        return self._xf.copy()

    @property
    def follower_forces(self) -> np.ndarray:
        """P_f = Σ P_1 over each follower's set-1 DOFs at the last ``forces`` call [N], (n_f,): the force the
        follower's platen nodes apply to the FE region (they receive −P_f, as internal force +w_i P_f)."""
        return self._pxf.copy()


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

