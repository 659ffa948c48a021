"""The lattice model: a meso-structure plus a CSL material, with everything the explicit loop needs precomputed.

Units: N, mm, s, tonne (mass tonne, rotational inertia tonne·mm², stiffness N/mm).

Constant geometry (contact-point offsets, frames, 1/ℓ, tetrahedron shape-function gradients) is computed once
here, never inside the time loop. Masses are lumped from the tessellation's cells (Section 5): m_I = ρ V_cell,
J_I = ρ × (cell inertia tensor about the node).
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from ..geometry.mesostructure import Mesostructure
from . import kinematics as kin
from .constitutive import NS, new_state
from .material import NPK, CSLMaterial, P_E, P_SCALE, P_SS, P_ST, global_constants, snapback_report, strut_constants


@dataclass(frozen=True, eq=False)
class LatticeModel:
    """Precomputed arrays of one lattice (see :func:`build_model`). Units: N, mm, s, tonne."""
    meso: Mesostructure
    material: CSLMaterial
    x: np.ndarray            # (n, 3) node coordinates
    struts: np.ndarray       # (ns, 2) int32 (int64 beyond 2³¹ nodes); also tets, st_idx, ns_idx
    rel: np.ndarray          # (ns, 6) x_C − x_1, x_C − x_2
    frame_nl: np.ndarray     # (ns, 6) n, l (m = n × l; the full (ns, 9) frame is the property ``frame``)
    inv_len: np.ndarray      # 1/ℓ
    area: np.ndarray         # A_p
    P: np.ndarray            # (ns, NPK) the kernel's per-strut constants (columns P_E … P_SCALE of strut_constants)
    g: np.ndarray            # (NG,) global constants
    tets: np.ndarray
    grads: np.ndarray        # (nt, 3, 3) ∇N_1..∇N_3 of each tetrahedron (∇N_0 = −Σ, formed by the kernel)
    st_ptr: np.ndarray       # CSR strut → tetrahedra (int32 pointers when they fit)
    st_idx: np.ndarray
    ns_ptr: np.ndarray       # CSR node → struts
    ns_idx: np.ndarray
    ns_side: np.ndarray
    mass: np.ndarray         # (n,) tonne
    inertia: np.ndarray      # (n, 3, 3) tonne·mm²
    inertia_inv: np.ndarray  # (n, 3, 3)
    snapback: dict
    use_confinement: bool = True

    # ---- derived on demand (not held: the step does not read them)
    @property
    def frame(self):
        """(ns, 9) local frames (n, l, m) of the struts, eqs. (4)–(6) — the meso-structure's, assembled on demand."""
        m = self.meso
        return np.concatenate([m.normal, m.l_dir, m.m_dir], axis=1)

    @property
    def length(self):
        """(ns,) strut lengths ℓ [mm] (the meso-structure's array)."""
        return self.meso.length

    @property
    def volume(self):
        """(ns,) A_p ℓ [mm³], the volume attributed to a strut's constitutive point (computed on demand)."""
        return self.area * self.meso.length

    @property
    def k_rows(self):
        """(n, 6) Gershgorin row sums Σ_j |K_ij| of the elastic lattice stiffness [N/mm, N·mm/rad] (computed on
        demand: the critical step needs it once per solver)."""
        out = np.zeros((self.n_nodes, 6))
        kin.stiffness_row_sums(self.struts, self.rel, self.frame, self.length, self.area,
                               np.ascontiguousarray(self.P[:, P_E]), self.material.alpha, out)
        return out

    @property
    def n_nodes(self):
        return len(self.x)

    @property
    def n_struts(self):
        return len(self.struts)

    def new_state(self):
        return new_state(self.n_struts)

    def strut_table(self):
        """The full per-strut constants (ns, NP) of ``material.strut_constants`` (ℓ, K_s, strengths besides the
        kernel's columns), recomputed on demand — the model keeps only the NPK columns the kernel reads."""
        m = self.meso
        T = strut_constants(self.material, m.length, m.l_a, m.l_m)
        el = np.isinf(self.P[:, P_SCALE])                 # elastic_struts of build_model
        T[el, P_SCALE] = T[el, P_ST] = T[el, P_SS] = np.inf
        return T

    def omega_max_bound(self, extra_rows=None):
        """Upper bound of the highest angular frequency (rad/s) by Gershgorin on M⁻¹K, per node.

        extra_rows: optional (n, 6) additional stiffness row sums (e.g. condensed FE stiffness on masters).
        Returns (ω_max bound, per-node bound array).
        """
        k = self.k_rows if extra_rows is None else self.k_rows + extra_rows
        w_t = k[:, :3].max(axis=1) / self.mass
        w_r = np.einsum("nij,nj->ni", np.abs(self.inertia_inv), k[:, 3:]).max(axis=1)
        w2 = np.maximum(w_t, w_r)
        return float(np.sqrt(w2.max())), np.sqrt(w2)

    def critical_time_step(self, extra_rows=None, method="bound"):
        """Δt_crit = 2/ω_max (s).

        method "bound": ω_max from the Gershgorin bound — safe, conservative (1.5–2× below the true step on our
        lattices). "power": ω_max from a power iteration on M⁻¹K of the elastic lattice (lattice DOFs only,
        ``extra_rows`` must be None) with a 5 % margin — close to the true limit, so runs take fewer steps;
        the solver's instability detector is the safety net.
        """
        if method == "bound":
            w, _ = self.omega_max_bound(extra_rows)
        elif method == "power":
            if extra_rows is not None:
                raise ValueError("method='power' estimates the lattice alone: with condensed FE regions attached "
                                 "use method='bound'")
            w = 1.05 * self.omega_max_power()
        else:
            raise ValueError(f"method = {method!r} is invalid: use 'bound' or 'power'")
        return 2.0 / w

    def omega_max_power(self, n_iter=80, seed=0):
        """Highest angular frequency (rad/s) of the elastic lattice by power iteration on M⁻¹K (Rayleigh quotient,
        converges from below). K v is evaluated as the internal force of a tiny displacement v (elastic law)."""
        cached = getattr(self, "_omega_power", None)
        if cached is not None:
            return cached
        fe = ForceEvaluator(self)
        rng = np.random.default_rng(seed)
        v = rng.standard_normal((self.n_nodes, 6))
        w = np.empty_like(v)
        lam = 0.0
        for _ in range(n_iter):
            v *= 1e-9 / np.abs(v).max()
            f = fe(v, self.new_state())
            w[:, :3] = f[:, :3] / self.mass[:, None]
            w[:, 3:] = np.einsum("nij,nj->ni", self.inertia_inv, f[:, 3:])
            # M-weighted Rayleigh quotient vᵀKv / vᵀMv
            vmv = float(np.sum(self.mass * np.einsum("ij,ij->i", v[:, :3], v[:, :3]))
                        + np.einsum("ni,nij,nj->", v[:, 3:], self.inertia, v[:, 3:]))
            lam = max(lam, float(np.vdot(f, v)) / vmv)
            v, w = w, v
        object.__setattr__(self, "_omega_power", float(np.sqrt(lam)))
        return self._omega_power


def _idx(a):
    """Index array (or CSR pointer array) for the kernels: int32 when every value fits (halves the bytes the step
    gathers through it), int64 otherwise."""
    a = np.asarray(a)
    if a.size == 0 or int(a.max()) < 2 ** 31 - 1:
        return np.ascontiguousarray(a, dtype=np.int32)
    return np.ascontiguousarray(a, dtype=np.int64)


def build_model(meso: Mesostructure, material: CSLMaterial | None = None, mass_scale: float = 1.0,
                use_confinement: bool = True, elastic_struts=None) -> LatticeModel:
    """Precompute the lattice arrays for ``meso`` with ``material`` (default: paper Section 6).

    elastic_struts: optional (ns,) bool mask of struts kept linear elastic (strength scale P_SCALE = +∞: the
    boundary σ_b of eq. (10) is never reached, no damage, no dissipation) — e.g. the skin of a lattice glued to an
    elastic FE region, whose artificial surface layer would otherwise be a weak plane (docs/fe_coupling.md).
    """
    material = material or CSLMaterial()
    if not (np.isfinite(mass_scale) and mass_scale > 0):
        raise ValueError(f"mass_scale = {mass_scale!r} is invalid: it must be > 0")
    if elastic_struts is not None:
        elastic_struts = np.asarray(elastic_struts)
        if elastic_struts.dtype != bool or elastic_struts.shape != (len(meso.struts),):
            raise ValueError(f"elastic_struts must be a bool mask of shape ({len(meso.struts)},) (one entry per "
                             f"strut), got dtype {elastic_struts.dtype} and shape {elastic_struts.shape}")
    x = np.ascontiguousarray(meso.x, dtype=float)
    struts = _idx(meso.struts)
    C = meso.contact_point
    rel = np.ascontiguousarray(np.concatenate([C - x[struts[:, 0]], C - x[struts[:, 1]]], axis=1))
    frame_nl = np.ascontiguousarray(np.concatenate([meso.normal, meso.l_dir], axis=1))
    length = np.ascontiguousarray(meso.length)
    P, report = strut_constants(material, meso.length, meso.l_a, meso.l_m, return_report=True)
    if elastic_struts is not None:
        P[elastic_struts, P_SCALE] = np.inf
        report = dict(report, n_elastic=int(elastic_struts.sum()))
    g = global_constants(material)
    tets = _idx(meso.tets)
    grads = kin.tet_gradients(x, tets)
    rho = material.density * mass_scale
    mass = rho * np.asarray(meso.cell_volume)
    if np.any(mass <= 0):
        bad = int(np.argmin(mass))
        raise ValueError(f"node {bad} has a non-positive cell volume {meso.cell_volume[bad]:g} mm³: the "
                         "tessellation is broken there")
    inertia = rho * np.asarray(meso.cell_inertia)
    inertia_inv = np.linalg.inv(inertia)
    return LatticeModel(meso=meso, material=material, x=x, struts=struts, rel=rel, frame_nl=frame_nl,
                        inv_len=1.0 / length, area=np.ascontiguousarray(meso.area),
                        P=np.ascontiguousarray(P[:, :NPK]), g=np.ascontiguousarray(g), tets=tets, grads=grads,
                        st_ptr=_idx(meso.strut_tet_ptr), st_idx=_idx(meso.strut_tet_idx),
                        ns_ptr=_idx(meso.node_strut_ptr), ns_idx=_idx(meso.node_strut_idx),
                        ns_side=np.ascontiguousarray(meso.node_strut_side), mass=mass, inertia=inertia,
                        inertia_inv=np.ascontiguousarray(inertia_inv), snapback=report,
                        use_confinement=use_confinement)


class ForceEvaluator:
    """Internal forces F(U) of a lattice, with the work buffers allocated once (no allocation per step).

    Lattices below ``serial_below`` struts run the kernels on one thread: there the cost of waking the
    thread team exceeds the work (and on a loaded machine a parallel region can wait a whole time slice).
    """

    serial_below = 20_000

    def __init__(self, model: LatticeModel, lam_all: bool = False, keep_lam: bool = False):
        """lam_all: compute the confinement strain λ (``self.lam``) of every strut, not only of those whose law
        can use it (same forces; slower; for a λ field output). keep_lam: store λ of the struts that use it in
        ``self.lam`` (0 elsewhere) without lam_all. Otherwise ``self.lam`` is empty (8 bytes per strut saved)."""
        self.m = model
        self.lam_all = bool(lam_all)
        self.serial = model.n_struts < self.serial_below
        ns, nt, n = model.n_struts, len(model.tets), model.n_nodes
        self.tet_eps = np.zeros((nt, 6))
        self.traction = np.zeros((ns, 3))
        self.lam = np.zeros(ns if (lam_all or keep_lam) else 0)
        self.F = np.zeros((n, 6))

    def __call__(self, U, S):
        """Internal force vector (n, 6) at displacements U (n, 6); updates the constitutive state S in place."""
        m = self.m
        if self.serial:
            nthreads = numba.get_num_threads()
            numba.set_num_threads(1)
            try:
                return self._evaluate(U, S)
            finally:
                numba.set_num_threads(nthreads)
        return self._evaluate(U, S)

    def _evaluate(self, U, S):
        m = self.m
        if m.use_confinement:
            kin.tet_strains(U, m.tets, m.grads, self.tet_eps)
        kin.strut_step(U, m.struts, m.rel, m.frame_nl, m.inv_len, m.area, self.tet_eps, m.st_ptr, m.st_idx, m.P, m.g, S,
                       m.use_confinement, self.traction, self.lam, self.lam_all)
        kin.gather_forces(self.traction, m.rel, m.ns_ptr, m.ns_idx, m.ns_side, self.F)
        return self.F
