"""Explicit central-difference (mid-point) integration of the lattice, paper Section 5, eqs. (14)–(17).

Units: N, mm, s, tonne (energies N·mm).

Per step n (time t_n):
1. internal forces F^n = F(U^n) (strains → CSL law with confinement → forces, kinematics.py);
2. free DOFs, eq. (14): V^{n+1/2} = a V^{n−1/2} + b M⁻¹ (F_ext^n − F^n), with a = (1 − ν)/(1 + ν),
   b = Δt/(1 + ν), ν = CΔt/2 (C = mass-proportional damping); at n = 0, V^{1/2} = V^0 + (Δt/2) M⁻¹(F_ext − F)
   (the paper's a = 0, b = Δt/2 with V^0 = 0). Rotational DOFs use the full cell inertia tensor J.
3. constrained DOFs, eq. (15): V^{n+1/2} = δ̇^{n+1/2} and the reaction R^n = M (δ̇^{n+1/2} − a V^{n−1/2})/b − F_ext^n + F^n
   (the force the support applies on the node; the paper writes the same with its sign convention);
4. rigid platens, eqs. (16)–(17) generalised: the platen's velocity q = (δ̇, ω_b, ω_c) gives node velocities
   φ_J·q along the axis; unknown components (δ̇ under load control, ω under free rotation) follow from
   Σ_J φ_J R_J = (F(t), 0, 0), a 3×3 (or smaller) linear system per platen and step;
5. U^{n+1} = U^n + Δt V^{n+1/2}.

Energy bookkeeping (trapezoidal, consistent with the law's ∫σ dε): external work of loads and reactions,
internal work = elastic + dissipated (normal / tangential), kinetic energy at t_n as ½ V^{n−1/2}ᵀ M V^{n+1/2} (the
form the scheme conserves exactly in linear undamped motion),
damping work; balance error = (E_0 + W_ext − W_int − E_kin − W_damp) / (running maximum of E_0 + W_ext and
W_int + E_kin).

Stability: Δt defaults to ``dt_factor`` × the model's critical step (Gershgorin bound of ω_max). An explicit Δt
above it is refused. During the run a NaN, or an energy balance error above ``blowup_tol``, stops the run with
:class:`InstabilityError` naming Δt and the critical step; the history written so far stays on disk.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from ..lattice.constitutive import state_fields
from ..io import checkpoint as ckpt
from ..lattice.model import ForceEvaluator, LatticeModel
from ..threads import one_blas_thread
from . import integrator as integ
from .bcs import Fixed, Load, Platen, Prescribed
from .provider import ForceProvider  # noqa: F401  (re-exported: the protocol lives in solver/provider.py)


class InstabilityError(RuntimeError):
    """The explicit integration became unstable (NaN or energy blow-up)."""


@dataclass
class PlatenState:
    platen: Platen
    nodes: np.ndarray
    phi: np.ndarray        # (nJ, 3)
    mass: np.ndarray       # (nJ,)
    delta: float = 0.0
    theta: np.ndarray = field(default_factory=lambda: np.zeros(2))
    force: float = 0.0
    moment: np.ndarray = field(default_factory=lambda: np.zeros(2))
    seg_index: int = 0
    seg_offset: float = 0.0  # δ at the start of the current displacement segment
    _qd: float = 0.0         # platen velocity δ̇^{n+1/2}
    _qw: np.ndarray = field(default_factory=lambda: np.zeros(2))  # platen angular velocity
    # Coulomb friction (lateral="friction"): flat indices of the lateral DOFs, face side (+1: the specimen's
    # max-coordinate face along the axis, −1: its min face), and the friction work so far (≤ 0; part of W_ext)
    fric_idx: np.ndarray | None = None
    fric_side: float = 0.0
    friction_work: float = 0.0

    def checkpoint_state(self) -> dict:
        """The platen's history between steps (for csl_fem.io.checkpoint): scalars and small arrays."""
        return {"delta": self.delta, "force": self.force, "seg_index": self.seg_index, "seg_offset": self.seg_offset,
                "qd": self._qd, "friction_work": self.friction_work, "theta": self.theta, "moment": self.moment,
                "qw": self._qw}

    def restore_state(self, st: dict) -> None:
        """Restore what :meth:`checkpoint_state` returned."""
        self.delta, self.force = float(st["delta"]), float(st["force"])
        self.seg_index, self.seg_offset = int(st["seg_index"]), float(st["seg_offset"])
        self._qd, self.friction_work = float(st["qd"]), float(st["friction_work"])
        self.theta, self.moment, self._qw = st["theta"], st["moment"], st["qw"]

    def advance(self, dt) -> None:
        """δ += δ̇^{n+1/2} Δt, θ += ω^{n+1/2} Δt (mm, rad) — the platen's U^{n+1} = U^n + Δt V^{n+1/2}."""
        self.delta += self._qd * dt
        self.theta = self.theta + self._qw * dt


@dataclass
class Result:
    """What a run returns: the history arrays, final state and run statistics."""
    history: dict
    U: np.ndarray
    V: np.ndarray
    S: np.ndarray
    dt: float
    dt_critical: float
    n_steps: int
    wall_s: float
    out_dir: str | None = None
    completed: bool = True
    #: why the run ended: "t_end", "max_steps", or the message of the ``stop_when`` criterion that ended it
    stopped_by: str = "t_end"

    @property
    def energy_balance_error(self) -> float:
        """Largest |balance error| over the records once the energy put in exceeds 1 % of its maximum (the
        first few steps, where all energies are ~0, only measure the start-up of the mid-point scheme)."""
        e = self.history.get("energy_error")
        if e is None or not len(e):
            return 0.0
        ref = np.maximum(np.abs(self.history["W_ext"]), self.history["W_int"] + self.history["E_kin"])
        mask = ref >= 0.01 * ref.max() if ref.max() > 0 else np.ones(len(e), bool)
        return float(np.max(np.abs(e[mask])))


@dataclass
class BCSetup:
    """The validated boundary conditions of a scene (:func:`setup_bcs`): Fixed sets (with the platens' fixed lateral
    DOFs), Prescribed sets, Loads, PlatenStates, and ``constrained`` (n, 6) bool (the kinematically controlled
    DOFs)."""
    fixed: list
    prescribed: list
    loads: list
    platens: list
    constrained: np.ndarray


def setup_bcs(bcs, n_nodes, node_rows, axis_mean) -> BCSetup:
    """Validate ``bcs`` (Fixed, Prescribed, Load, Platen) of a lattice of ``n_nodes`` nodes and set up the platens
    (eqs. 15–17: φ_J about the mass centre or the pivot, mm). A DOF carries one kinematic condition or platen only;
    a loaded DOF cannot be prescribed. ``node_rows(nodes)`` → (masses tonne, positions mm) of those nodes;
    ``axis_mean(a)`` → the mean coordinate of all nodes along axis a (mm; which face a friction platen presses).
    Shared by ExplicitSolver and the distributed solver (which reads only the platens' rows)."""
    n = n_nodes
    owner = np.full((n, 6), -1, dtype=np.int64)
    names = []

    def claim(nodes, dofs, k, what):
        for d in dofs:
            prev = owner[nodes, d]
            if np.any(prev >= 0):
                i = int(nodes[np.nonzero(prev >= 0)[0][0]])
                raise ValueError(f"{what}: DOF {d} of node {i} is already constrained by '{names[prev[prev >= 0][0]]}'"
                                 " — a DOF can carry one kinematic condition or platen only")
            owner[nodes, d] = k

    fixed, prescribed, loads, platens = [], [], [], []
    for bc in bcs:
        if isinstance(bc, Platen):
            if bc.nodes.max() >= n:
                raise ValueError(f"Platen '{bc.name}': node index {bc.nodes.max()} ≥ number of nodes {n}")
            names.append(bc.name)
            claim(bc.nodes, (bc.axis,), len(names) - 1, f"Platen '{bc.name}'")
            lat = [d for d in range(3) if d != bc.axis]
            if bc.lateral in ("fixed", "friction"):
                names.append(bc.name + ":lateral")
                claim(bc.nodes, lat, len(names) - 1, f"Platen '{bc.name}'")
            if bc.lateral == "fixed":
                fixed.append(Fixed(bc.nodes, lat, name=bc.name + ":lateral"))
            a = bc.axis
            b, c = (a + 1) % 3, (a + 2) % 3
            mJ, xJ = node_rows(bc.nodes)
            piv = (np.average(xJ, axis=0, weights=mJ) if bc.pivot is None
                   else np.insert(np.asarray(bc.pivot, float), a, 0.0))
            r = xJ - piv
            phi = np.stack([np.ones(len(mJ)), r[:, c], -r[:, b]], axis=1)
            if bc.rotation == "free":
                G = phi[:, 1:].T @ (mJ[:, None] * phi[:, 1:])
                if np.linalg.cond(G) > 1e12:
                    raise ValueError(f"Platen '{bc.name}': its nodes are (nearly) collinear, a free rotation is "
                                     "undetermined; use rotation='locked'")
            ps = PlatenState(bc, bc.nodes, phi, mJ)
            if bc.lateral == "friction":
                # which face: the platen's nodes lie on the specimen's max (+1) or min (−1) side along the axis
                side = 1.0 if xJ[:, a].mean() > axis_mean(a) else -1.0
                ps.fric_idx = integ.dofs_flat(bc.nodes, lat)
                ps.fric_side = side
            platens.append(ps)
        elif isinstance(bc, (Fixed, Prescribed)):
            if bc.nodes.max() >= n:
                raise ValueError(f"'{bc.name}': node index {bc.nodes.max()} ≥ number of nodes {n}")
            names.append(bc.name)
            claim(bc.nodes, bc.dofs, len(names) - 1, f"'{bc.name}'")
            (fixed if isinstance(bc, Fixed) else prescribed).append(bc)
        elif isinstance(bc, Load):
            loads.append(bc)
        else:
            raise TypeError(f"unknown boundary condition {bc!r}")
    for ld in loads:
        if np.any(owner[ld.nodes, ld.dof] >= 0):
            i = int(ld.nodes[np.nonzero(owner[ld.nodes, ld.dof] >= 0)[0][0]])
            raise ValueError(f"Load '{ld.name}': DOF {ld.dof} of node {i} is also kinematically prescribed "
                             f"by '{names[owner[i, ld.dof]]}': a DOF is either load- or displacement-controlled")
    return BCSetup(fixed, prescribed, loads, platens, owner >= 0)


def plan_steps(dt_crit, t_end, dt=None, dt_factor=0.9, damping=0.0, output_every=100, allow_supercritical=False):
    """Check the run parameters (t_end s, dt s, dt_factor, damping 1/s, output_every steps) against the critical
    step ``dt_crit`` (s) and return (Δt, number of steps): Δt = dt_factor × dt_crit unless dt is given; a dt above
    dt_crit is refused unless ``allow_supercritical``. Shared by ExplicitSolver and the distributed solver."""
    if not (np.isfinite(t_end) and t_end > 0):
        raise ValueError(f"t_end = {t_end!r} is invalid: it must be > 0 s")
    if dt is None:
        if not (0 < dt_factor <= 1.0):
            raise ValueError(f"dt_factor = {dt_factor!r} is invalid: it must be in (0, 1] (fraction of the "
                             f"critical step {dt_crit:.4g} s)")
        dt = dt_factor * dt_crit
    elif not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt = {dt!r} is invalid: it must be > 0 s")
    elif dt > dt_crit and not allow_supercritical:
        raise ValueError(f"dt = {dt:.4g} s is above the critical time step {dt_crit:.4g} s "
                         f"(ratio {dt / dt_crit:.3f}): the central-difference scheme would be unstable; "
                         f"use dt ≤ {dt_crit:.4g} s or dt_factor ≤ 1")
    if damping < 0 or not np.isfinite(damping):
        raise ValueError(f"damping = {damping!r} is invalid: it must be ≥ 0 (1/s)")
    if output_every < 1:
        raise ValueError(f"output_every = {output_every!r} is invalid: it must be ≥ 1")
    dt = float(dt)
    return dt, int(math.ceil(float(t_end) / dt - 1e-9))


def work_weight(step) -> float:
    """Trapezoidal weight of the half-step work terms R·ΔU, F_ext·ΔU of step n (W_ext, friction work): ½, and ¼ for
    the start-up step n = 0, a half step V^0 → V^{1/2} that acts over [0, Δt/2] only (its work is the impulse
    (Δt/2)(F + R) times the mean velocity ½(V^0 + V^{1/2}); the full weight counted ½ ΔV M ΔV too much). Shared by
    ExplicitSolver.run and the distributed solver."""
    return 0.25 if step == 0 else 0.5


def damping_work(step, C, dt, V, Vn, Vold, mass, inertia) -> float:
    """Damping work over t_{n−1} → t_n (N·mm) consistent with the product-form kinetic energy, eq. (14):
    (CΔt/4) V^{n−1/2}ᵀ M (V^{n−3/2} + 2 V^{n−1/2} + V^{n+1/2}); the start-up half step (n = 1) is undamped, so only
    its second half counts, (CΔt/4) V^{1/2}ᵀ M (V^{1/2} + V^{3/2}); 0 at n = 0 or without damping (C 1/s, Δt s,
    V = V^{n−1/2}, Vn = V^{n+1/2}, Vold = V^{n−3/2} in mm/s, rad/s; mass tonne, inertia tonne·mm²). Shared by
    ExplicitSolver.run and the distributed solver (on the global or the owned rows)."""
    if not (C > 0 and step > 0):
        return 0.0
    kk = integ.kinetic(V, V, mass, inertia) + integ.kinetic(V, Vn, mass, inertia)
    if step > 1:
        kk += integ.kinetic(V, Vold, mass, inertia) + integ.kinetic(V, V, mass, inertia)
    return 0.5 * C * dt * kk


def energy_row(step, t, E0, W_ext, W_prov, W_N, W_T, D_N, D_T, Ek, E_extra, W_damp, e_scale):
    """The energy columns of a history record (N·mm) and the balance error: W_int = W_N + W_T + E_extra (the
    providers' energy), input W_in = W_ext + W_prov (their own kinematic work), error = (E_0 + W_in − W_int − E_kin
    − W_damp) / the running maximum ``e_scale`` of E_0 + W_ext, E_0 + W_in and W_int + E_kin. Returns (row,
    e_scale, W_in, W_int, err). Shared by ExplicitSolver.run and the distributed solver."""
    W_int = W_N + W_T + E_extra
    e_scale = max(e_scale, abs(E0 + W_ext), W_int + Ek)
    W_in = W_ext + W_prov
    e_scale = max(e_scale, abs(E0 + W_in))
    err = (E0 + W_in - W_int - Ek - W_damp) / e_scale if e_scale > 1e-12 else 0.0
    row = {"step": step, "time": t, "W_ext": W_in, "E_kin": Ek, "W_int": W_int,
           "W_int_N": W_N, "W_int_T": W_T, "W_diss_N": D_N, "W_diss_T": D_T,
           "W_elastic": W_int - D_N - D_T, "W_damp": W_damp, "E_fe": E_extra, "energy_error": err}
    return row, e_scale, W_in, W_int, err


def platen_columns(row, ps: PlatenState) -> None:
    """Add a platen's kinematic history columns to ``row``: ``<name>_disp`` (mm), ``_force`` (N), ``_moment_b``,
    ``_moment_c`` (N·mm), ``_rot_b``, ``_rot_c`` (rad). Shared by ExplicitSolver.run and the distributed solver."""
    nm = ps.platen.name
    row[f"{nm}_disp"] = ps.delta
    row[f"{nm}_force"] = ps.force
    row[f"{nm}_moment_b"] = ps.moment[0]
    row[f"{nm}_moment_c"] = ps.moment[1]
    row[f"{nm}_rot_b"] = ps.theta[0]
    row[f"{nm}_rot_c"] = ps.theta[1]


def instability_message(step, t, err, E0, W_in, W_int, D_N, D_T, Ek_bar, blowup_tol, dt, dt_crit, dt_crit_kind,
                        history, nan_note=None):
    """None if the record of step n is stable, else the message of the :class:`InstabilityError`. Unstable: a
    non-finite balance error or velocities (``nan_note``: None when all velocities are finite, else the text
    appended to the message, e.g. ", NaN in the velocities"); or physical energy (kinetic from the mean velocity +
    elastic) above (1 + blowup_tol) × the input; or negative dissipation below −blowup_tol × the input (the
    trapezoidal work of an unstable, sign-alternating mode goes below the elastic energy); or |error| > blowup_tol.
    Energies N·mm, times s; ``history``: where the history so far is. Shared by ExplicitSolver.run and the
    distributed solver."""
    e_in = max(E0 + W_in, 0.0)
    phys = Ek_bar + (W_int - D_N - D_T)
    unstable = (not (np.isfinite(err) and nan_note is None)
                or phys > (1 + blowup_tol) * e_in + 1e-12
                or (D_N + D_T) < -blowup_tol * max(e_in, 1e-12) - 1e-12
                or abs(err) > blowup_tol)
    if not unstable:
        return None
    return (f"the simulation became unstable at step {step} (t = {t:.6g} s): energy balance error "
            f"{err:.3g}, kinetic + elastic = {phys:.6g} N·mm vs input = {E0 + W_in:.6g} N·mm, "
            f"dissipated = {D_N + D_T:.6g} N·mm"
            f"{nan_note or ''}. Δt = {dt:.4g} s, "
            f"critical Δt = {dt_crit:.4g} s ({dt_crit_kind}; ratio {dt / dt_crit:.3f})"
            f": the likely cause is a time step above the critical one; reduce dt or dt_factor. "
            f"History so far: {history}")


def replay_stop_when(stop_when, rows):
    """Feed the records restored from a checkpoint to ``stop_when`` before a resumed run goes on, so that a criterion
    with memory (the scene's post-peak drop tracks the peak; the interface guard its first warning) is in the state
    the interrupted run left it in. Returns the first message it gives (None: the interrupted run had not stopped)."""
    msg = None
    if stop_when is not None:
        for r in rows:
            m = stop_when(r)
            msg = msg or m
    return msg


def constraining_providers(providers, constrained):
    """The providers that set lattice velocities (``controlled_dofs``), checked: none on a DOF that carries a
    boundary condition (``constrained``, (n, 6) bool), no DOF set by two providers. Raises ValueError naming the
    provider, the node and the DOF."""
    out = []
    taken = np.zeros(constrained.size, dtype=bool)
    for pv in providers:
        dofs = pv.controlled_dofs() if hasattr(pv, "controlled_dofs") else None
        if dofs is None:
            continue
        dofs = np.asarray(dofs, dtype=np.int64).ravel()
        clash = dofs[constrained.ravel()[dofs]]
        if clash.size:
            raise ValueError(f"provider {getattr(pv, 'name', pv)!r} sets the velocities of DOF {int(clash[0]) % 6} "
                             f"of node {int(clash[0]) // 6}, which also carries a boundary condition: a lattice "
                             "node tied to an FE region cannot be supported or prescribed")
        if np.any(taken[dofs]):
            raise ValueError(f"provider {getattr(pv, 'name', pv)!r} sets velocities that another provider sets")
        taken[dofs] = True
        out.append(pv)
    return out


class ExplicitSolver:
    """Central-difference solver for a :class:`LatticeModel` with boundary conditions.

    Parameters (N, mm, s, tonne)
    ----------
    model : LatticeModel
    bcs : list of Fixed, Prescribed, Load, Platen
    t_end : end time (s)
    dt : time step (s); default dt_factor × critical. Above the critical step → ValueError.
    dt_factor : fraction of the critical step when dt is not given, in (0, 1].
    dt_estimate : "bound" (Gershgorin, safe, default) or "power" (power iteration, lattice-only scenes: larger Δt).
    damping : mass-proportional damping coefficient C (1/s), eq. (14).
    output_every : steps between history records (and instability checks).
    field_every : steps between strut-field VTU files (None: none; needs out_dir).
    initial_velocity : (n, 6) initial velocities (mm/s, rad/s).
    providers : optional :class:`ForceProvider` objects adding internal forces on lattice DOFs every step
        (e.g. condensed FE regions, issue "FE coupling"); their stiffness row sums enter the critical step,
        their stored energy W_int, their own kinematic work W_ext, their ``record()`` the history.
    monitors : dict name → callable(U) → float, evaluated at every history record (e.g. an extensometer:
        the relative displacement of two node sets).
    out_dir : directory for history.csv / history.npz / fields (None: in memory only).
    checkpoint_every, checkpoint_path : write an HDF5 checkpoint (h5py, csl_fem.io.checkpoint; the previous one is
        kept as ``*.prev.h5``) every so many steps; ``run(resume_from=…)`` continues from it to the same result as an
        uninterrupted run. Under MPI only rank 0 writes it; every rank resumes from it.
    run_params : the caller's complete parameter set (a JSON-able mapping, e.g. a problem script's options). It is
        stored in the checkpoint together with everything the solver knows (Δt, C, t_end, boundary conditions and
        their histories, material, providers, digests of the model arrays); a resume with any difference is refused
        with the list of differing parameters (csl_fem.io.checkpoint.CheckpointMismatch).
    stop_when : optional callable(row) → str or None, evaluated at every history record with the record (a dict of
        the history columns); a non-empty string ends the run after that record (``Result.stopped_by`` holds it),
        e.g. a post-peak drop criterion (csl_fem.scene).
    blowup_tol : energy-balance error that counts as an instability.
    allow_supercritical : skip the Δt check (only for testing the runtime detector).
    """

    @one_blas_thread
    def __init__(self, model: LatticeModel, bcs, t_end, dt=None, dt_factor=0.9, damping=0.0, output_every=100,
                 field_every=None, initial_velocity=None, providers=(), monitors=None, dt_estimate="bound", out_dir=None,
                 checkpoint_every=None, checkpoint_path=None,
                 blowup_tol=0.5, allow_supercritical=False, progress=False, stop_when=None, run_params=None):
        self.m = model
        self.run_params = dict(run_params or {})
        self.stop_when = stop_when
        self.resumed_step = None       # the checkpoint step a run(resume_from=…) started after
        self.providers = list(providers)
        self.monitors = dict(monitors or {})
        if checkpoint_every is not None and (int(checkpoint_every) < 1 or not checkpoint_path):
            raise ValueError(f"checkpoint_every = {checkpoint_every!r} needs checkpoint_path and must be ≥ 1 step")
        self.checkpoint_every = int(checkpoint_every) if checkpoint_every else None
        self.checkpoint_path = checkpoint_path
        rows = None
        for pv in self.providers:
            if hasattr(pv, "attach"):
                pv.attach(model)
        for pv in self.providers:
            r = pv.stiffness_rows()
            rows = r if rows is None else rows + r
        self.stiffness_rows = rows   # the providers' |K| row sums (None without providers): in the checkpoint record
        self.dt_crit = model.critical_time_step(rows, method=dt_estimate)
        self._dt_crit_kind = ("Gershgorin bound, conservative: the true limit is larger" if dt_estimate == "bound"
                              else "power-iteration estimate with a 5 % margin")
        self.dt, self.n_steps = plan_steps(self.dt_crit, t_end, dt, dt_factor, damping, output_every,
                                           allow_supercritical)
        self.t_end = float(t_end)
        self.C = float(damping)
        self.output_every = int(output_every)
        self.field_every = field_every
        self.out_dir = out_dir
        self.blowup_tol = blowup_tol
        self.progress = progress
        n = model.n_nodes
        self.U = np.zeros((n, 6))
        self.V = np.zeros((n, 6)) if initial_velocity is None else np.array(initial_velocity, float, copy=True)
        if self.V.shape != (n, 6):
            raise ValueError(f"initial_velocity has shape {self.V.shape}, expected ({n}, 6)")
        self.initial_velocity = None if initial_velocity is None else self.V.copy()
        self.S = model.new_state()
        self.fe = ForceEvaluator(model)
        self._setup_bcs(list(bcs))
        self._constraining = constraining_providers(self.providers, self.constrained)

    # ------------------------------------------------------------------------------------------
    def _setup_bcs(self, bcs):
        m = self.m
        b = setup_bcs(bcs, m.n_nodes, lambda J: (m.mass[J], m.x[J]), lambda a: m.x[:, a].mean())
        self.fixed, self.prescribed, self.loads, self.platens = b.fixed, b.prescribed, b.loads, b.platens
        self.constrained = b.constrained
        self._friction = [ps for ps in self.platens if ps.fric_idx is not None]

    # ------------------------------------------------------------------------------------------
    def _external(self, t, out):
        out[:] = 0.0
        for ld in self.loads:
            out[ld.nodes, ld.dof] += ld.weights * float(ld.history(t))
        return out

    def _energies(self, Va, Vb=None):
        """Internal energies from the law's state and the kinetic energy ½ V_aᵀ M V_b (N·mm).

        With V_a = V^{n−1/2}, V_b = V^{n+1/2} this is the kinetic energy the central-difference scheme
        conserves exactly for a linear undamped system (the ½(V^{n−1/2}+V^{n+1/2}) average would show a spurious
        O(ω²Δt²) oscillation of the high modes)."""
        m = self.m
        vol = m.volume
        f = state_fields(self.S, m.P, m.g)
        W_N = integ.dot(vol, f["WN"])
        W_T = integ.dot(vol, f["WT"])
        D_N = integ.dot(vol, f["DN"])
        D_T = integ.dot(vol, f["DT"])
        Ek = integ.kinetic(Va, Va if Vb is None else Vb, m.mass, m.inertia)
        return W_N, W_T, D_N, D_T, Ek

    def work_arrays(self) -> dict:
        """The node work arrays ``run()`` holds during the loop (fresh, zeroed; V^{n−3/2} = a copy of V), only those
        the scene uses: F_ext, R (reactions), V^{n+1/2}, ΔU and its previous value always; the total force with
        force providers; V^{n−3/2} with damping (its work). ``None`` / empty for the others."""
        n = self.m.n_nodes
        z = lambda: np.zeros((n, 6))  # noqa: E731
        return {"Fext": z(), "Ftot": z() if self.providers else None, "R": z(), "Vn": z(), "dU": z(),
                "dU_prev": z(), "Vold": self.V.copy() if self.C > 0 else np.zeros((0, 6))}

    @one_blas_thread
    def run(self, resume_from=None, max_steps=None) -> Result:
        """Integrate to t_end (or for at most ``max_steps`` steps of this call) and return the :class:`Result`.

        resume_from : a checkpoint file written by this solver (``checkpoint_every``/``checkpoint_path``) of the
            same scene: the run continues from it and gives the same result as an uninterrupted run.
        max_steps : stop after this many steps (a checkpoint is written if ``checkpoint_path`` is set);
            ``Result.completed`` is False then.
        """
        m = self.m
        dt = self.dt
        n = m.n_nodes
        mass = m.mass
        Jinv = m.inertia_inv
        con_idx = np.flatnonzero(self.constrained)
        # mass / diagonal inertia of each constrained DOF, for the reactions
        cn, cd = np.divmod(con_idx, 6)
        rd = np.clip(cd - 3, 0, 2)
        Mdof_con = np.ascontiguousarray(np.where(cd < 3, mass[cn], m.inertia[cn, rd, rd]))
        fixed_idx = (np.concatenate([integ.dofs_flat(bc.nodes, bc.dofs) for bc in self.fixed])
                     if self.fixed else np.zeros(0, dtype=np.int64))
        pres_idx = [integ.dofs_flat(bc.nodes, bc.dofs) for bc in self.prescribed]
        load_idx = (np.unique(np.concatenate([integ.dofs_flat(ld.nodes, (ld.dof,)) for ld in self.loads]))
                    if self.loads else np.zeros(0, dtype=np.int64))
        wa = self.work_arrays()
        Fext, Ftot, R, Vn, dU, dU_prev, Vold = (wa[k] for k in ("Fext", "Ftot", "R", "Vn", "dU", "dU_prev", "Vold"))
        E0 = integ.kinetic(self.V, self.V, mass, m.inertia)
        W_ext = 0.0
        W_damp = 0.0
        E_extra = 0.0
        e_scale = 0.0  # running maximum of the energies, the reference of the balance error
        from ..io.results import FieldWriter, HistoryWriter
        hist = HistoryWriter(os.path.join(self.out_dir, "history.csv") if self.out_dir else None)
        fields = FieldWriter(self.out_dir, m) if (self.out_dir and self.field_every) else None
        first_step = 0
        record = ckpt.scene_record(self, self.run_params) if (resume_from is not None or self.checkpoint_path) \
            else None
        if resume_from is not None:
            ck = ckpt.load(resume_from, self, record)
            first_step = ck["step"] + 1
            self.resumed_step = int(ck["step"])
            W_ext, W_damp, e_scale, E0 = ck["W_ext"], ck["W_damp"], ck["e_scale"], ck["E0"]
            np.copyto(dU_prev, ck["dU_prev"])
            if self.C > 0:
                np.copyto(Vold, ck["Vold"])
            hist.restore(ck["history"])
            replay_stop_when(self.stop_when, hist.rows)
            if fields is not None:
                fields.entries = list(ck["fields"])
        nu = self.C * dt / 2
        t0 = time.perf_counter()
        bar = None
        if self.progress:
            from tqdm import tqdm
            bar = tqdm(total=self.n_steps, initial=first_step, unit="step", mininterval=1.0)
        t = 0.0
        completed = True
        stopped_by = None
        try:
            for step in range(first_step, self.n_steps + 1):
                t = step * dt
                F = self.fe(self.U, self.S)
                E_extra = 0.0
                W_prov = 0.0
                if self.providers:
                    np.copyto(Ftot, F)
                    F = Ftot
                    for pv in self.providers:
                        F += pv.forces(self.U, t)
                if self.loads:
                    self._external(t, Fext)
                if step == 0:
                    a, b = 1.0, dt / 2
                else:
                    a, b = (1 - nu) / (1 + nu), dt / (1 + nu)
                # free DOFs, eq. (14)
                integ.free_update(self.V, Vn, F, Fext, mass, Jinv, a, b)
                for pv in self._constraining:
                    pv.constrain_velocities(step, t, dt, self.C, self.V, Vn, F, Fext, a, b)
                for pv in self.providers:
                    E_extra += pv.energy()
                    W_prov += pv.external_work()
                # kinematic conditions, eq. (15)
                Vflat = Vn.ravel()
                Vflat[fixed_idx] = 0.0
                for bc, idx in zip(self.prescribed, pres_idx):
                    Vflat[idx] = (float(bc.history(t + dt)) - float(bc.history(t))) / dt
                for ps in self.platens:
                    self._platen_step(ps, t, F, Fext, a, b, Vn, R)
                    if ps.fric_idx is not None:
                        integ.friction_update(ps.nodes, ps.platen.axis, ps.fric_side, float(ps.platen.mu), mass,
                                              self.V, Vn, F, Fext, a, b)
                integ.reactions(con_idx, Mdof_con, Vn, self.V, F, Fext, a, b, R)
                # work of loads and reactions: first half with the previous increment. The start-up step (n = 0,
                # a half step V^0 → V^{1/2}) acts over [0, Δt/2] only: its work is the impulse (Δt/2)(F + R) times
                # the mean velocity ½(V^0 + V^{1/2}), i.e. a quarter weight on Δt V^0 and on ΔU_0 (the full weight
                # counted ½ ΔV M ΔV too much: the residue of a lattice platen driven from the first step)
                w0 = work_weight(step)
                if step == 0:
                    w_half = dt * (integ.dot_at(con_idx, R, self.V) + integ.dot_at(load_idx, Fext, self.V))
                    W_ext += w0 * w_half
                    for ps in self._friction:
                        ps.friction_work += w0 * dt * integ.dot_at(ps.fric_idx, R, self.V)
                else:
                    w_half = integ.dot_at(con_idx, R, dU_prev) + integ.dot_at(load_idx, Fext, dU_prev)
                    W_ext += w0 * w_half
                    for ps in self._friction:
                        ps.friction_work += w0 * integ.dot_at(ps.fric_idx, R, dU_prev)
                if self.C > 0 and step > 0:
                    W_damp += damping_work(step, self.C, dt, self.V, Vn, Vold, mass, m.inertia)
                last = step == self.n_steps
                if step % self.output_every == 0 or last:
                    W_N, W_T, D_N, D_T, Ek = self._energies(self.V, self.V if step == 0 else Vn)
                    Ek_bar = Ek if step == 0 else integ.mean_kinetic(self.V, Vn, mass, m.inertia)
                    row, e_scale, W_in, W_int, err = energy_row(step, t, E0, W_ext, W_prov, W_N, W_T, D_N, D_T, Ek,
                                                                E_extra, W_damp, e_scale)
                    for ps in self.platens:
                        nm = ps.platen.name
                        platen_columns(row, ps)
                        if ps.fric_idx is not None:
                            lat = [d for d in range(3) if d != ps.platen.axis]
                            for d in lat:
                                row[f"{nm}_lateral_force_{d}"] = float(R[ps.nodes, d].sum())
                            row[f"{nm}_friction_work"] = ps.friction_work
                    for pv in self.providers:
                        row.update(pv.record())
                    for nm, fn in self.monitors.items():
                        row[nm] = float(fn(self.U))
                    for bc in self.fixed + self.prescribed:
                        for d in bc.dofs:
                            row[f"{bc.name}_reaction_{d}"] = float(R[bc.nodes, d].sum())
                    hist.append(row)
                    if self.stop_when is not None and stopped_by is None:
                        stopped_by = self.stop_when(row)
                        if stopped_by:
                            last = True
                    if fields is not None and (step % self.field_every == 0 or last):
                        fields.write(t, self.U, self.S)
                    # instability: NaN, energy blow-up or negative dissipation (instability_message)
                    msg = instability_message(step, t, err, E0, W_in, W_int, D_N, D_T, Ek_bar, self.blowup_tol, dt,
                                              self.dt_crit, self._dt_crit_kind, hist.path or "in memory",
                                              None if np.all(np.isfinite(Vn)) else ", NaN in the velocities")
                    if msg is not None:
                        raise InstabilityError(msg)
                if last:
                    break
                integ.advance(self.U, Vn, dt, dU)
                wt = work_weight(step)
                W_ext += wt * (integ.dot_at(con_idx, R, dU) + integ.dot_at(load_idx, Fext, dU))
                for ps in self._friction:
                    ps.friction_work += wt * integ.dot_at(ps.fric_idx, R, dU)
                dU_prev, dU = dU, dU_prev
                if self.C > 0:
                    np.copyto(Vold, self.V)
                self.V, Vn = Vn, self.V
                for ps in self.platens:
                    ps.advance(dt)
                if bar is not None:
                    bar.update(1)
                stop = max_steps is not None and step + 1 - first_step >= max_steps
                if self.checkpoint_path and ((self.checkpoint_every and (step + 1) % self.checkpoint_every == 0)
                                             or stop):
                    if _is_root():   # under MPI the run is replicated: rank 0 writes, every rank resumes
                        ckpt.save(self.checkpoint_path, self, step, dict(
                            W_ext=W_ext, W_damp=W_damp, e_scale=e_scale, E0=E0, dU_prev=dU_prev, Vold=Vold),
                            hist, fields, record)
                if stop:
                    completed = False
                    break
        finally:
            if bar is not None:
                bar.close()
            if self.out_dir:
                hist.close(os.path.join(self.out_dir, "history.npz"))
            else:
                hist.close()
        wall = time.perf_counter() - t0
        return Result(history=hist.arrays(), U=self.U, V=self.V, S=self.S, dt=dt, dt_critical=self.dt_crit,
                      n_steps=self.n_steps, wall_s=wall, out_dir=self.out_dir, completed=completed,
                      stopped_by=stopped_by or ("t_end" if completed else "max_steps"))

    # ------------------------------------------------------------------------------------------
    def _platen_step(self, ps: PlatenState, t, F, Fext, a, b, Vn, R):
        """Eqs. (15)–(17) for a rigid platen: solve for its unknown velocity components, set V, reactions."""
        J = ps.nodes
        ax = ps.platen.axis
        cJ = F[J, ax] - Fext[J, ax] - ps.mass * a * self.V[J, ax] / b
        vJ, _ = platen_solve(ps, cJ, t, self.dt, b)
        Vn[J, ax] = vJ


def platen_solve(ps: PlatenState, cJ, t, dt, b):
    """Eqs. (15)–(17) of a rigid platen at time t (s) from its assembled c_J = F − F_ext − M a V^{n−1/2}/b on its
    nodes (N, in the order of ``ps.nodes``; b of eq. 14 in s): solves for the unknown velocity components
    q = (δ̇, ω_b, ω_c) (mm/s, rad/s), updates ``ps`` (load segment, force N, moments N·mm, q) and returns (v_J, R_J),
    the nodes' velocities along the axis (mm/s) and their reactions (N). Shared by :class:`ExplicitSolver` and
    :class:`~csl_fem.distributed.solver.DistributedExplicitSolver` (which assembles c_J over the ranks): the same
    operations on the same arrays, hence the same bits."""
    p = ps.platen
    k, seg = p.segment_at(t)
    if k != ps.seg_index:
        ps.seg_index = k
        ps.seg_offset = ps.delta
    w = ps.mass / b
    A = ps.phi.T @ (w[:, None] * ps.phi)
    rhs = -ps.phi.T @ cJ
    q = np.zeros(3)
    known = np.zeros(3, dtype=bool)
    if seg.mode == "displacement":
        h = seg.history
        # δ(t) = δ(start) + h(t) − h(start): continuous when switching from load control; aiming at the
        # target of t + Δt from the current δ keeps the imposed displacement exact at every step
        target = ps.seg_offset + float(h(t + dt)) - float(h(seg.start))
        q[0] = (target - ps.delta) / dt
        known[0] = True
    else:
        rhs[0] += float(seg.history(t))
    if p.rotation == "locked":
        known[1:] = True
    u = ~known
    if np.any(u):
        q[u] = np.linalg.solve(A[np.ix_(u, u)], rhs[u] - A[np.ix_(u, known)] @ q[known])
    vJ = ps.phi @ q
    RJ = w * vJ + cJ
    ps.force = float(RJ.sum())
    ps.moment = ps.phi[:, 1:].T @ RJ
    ps._qd = q[0]
    ps._qw = q[1:].copy()
    return vJ, RJ


# ----------------------------------------------------------------------------------------------
# checkpoints: csl_fem.io.checkpoint
# ----------------------------------------------------------------------------------------------
def _is_root() -> bool:
    """Rank 0 (or a serial run); mpi4py is only asked if something imported it already."""
    import sys
    mpi = sys.modules.get("mpi4py.MPI")
    return mpi is None or mpi.COMM_WORLD.rank == 0
