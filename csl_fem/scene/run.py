"""Run a scene: elastic analysis → loading time scale → explicit integration with stop criteria → typed result.

Units: N, mm, s, tonne (MPa, N·mm).

1. **Elastic analysis** (:func:`elastic_analysis`): the static elastic solution U of the lattice (+ condensed FE
   part) under a unit displacement of the driving fixture (every other fixture held), from which
   K = 2 E_el (the driver's stiffness, N/mm), the Rayleigh frequency of the loading shape
   ω_1 = √(Uᵀ K U / Uᵀ M U) (the 4PS scripts' criterion, now for any scene), T_1 = 2π/ω_1, and the driver
   displacement δ_c at which the first strut reaches its tensile strength σ_t/E (eq. (10) elastic branch).
2. **Quasi-static rate**: the estimated peak δ_p = ``peak_factor`` δ_c is reached after ``periods_to_peak`` T_1
   (plus a soft start of 2 T_1, so no impact wave): v = δ_p / (periods_to_peak T_1). A fixture ``rate`` overrides it.
3. **Explicit run** (csl_fem.solver.explicit, eqs. (14)–(17)): Δt = ``dt_factor`` × the critical step of the
   lattice + FE (Gershgorin bound), mass-proportional damping C = 2 ζ ω_1, records every n_steps/``records``
   steps, stop criteria evaluated on the driver's force (post-peak drop), its displacement or a gauge.
4. **Result** (:class:`SceneResult`): typed channels (name, unit, sign) — ``<fixture>.F`` (N, the force the
   fixture applies on the specimen, positive in its driven direction or, for a fixed fixture, along the inward
   normal), ``<fixture>.u`` (mm), ``<gauge>`` (mm), energies (N·mm) — ``series``, ``peak`` (the t = 0 start-up
   impulse is never a peak), ``summary()``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
import os
import time

import numpy as np

from ..lattice.material import P_E, P_SCALE
from ..solver.bcs import Fixed, Platen, Segment
from ..solver.loading import PiecewiseLinear
from ..threads import one_blas_thread
from ..validate import InputError
from .build import Built, build
from .plan import check_plan, quasi_static
from .csg import axis_index
from .spec import Scene

__all__ = ["Channel", "SceneResult", "run", "elastic_analysis", "ElasticAnalysis"]

_LATERAL = {"glued": "fixed", "free": "free", "friction": "friction"}


@dataclass(frozen=True)
class Channel:
    """An output channel: ``name`` (e.g. "load.F"), ``unit``, what it is (``description``)."""
    name: str
    unit: str
    description: str


@dataclass(frozen=True)
class ElasticAnalysis:
    """The elastic reference of a scene (unit driver displacement): stiffness K [N/mm], ω_1 [rad/s], T_1 [s],
    first-crack driver displacement δ_c [mm], and the estimated peak δ_p, F_p."""
    stiffness: float
    omega_1: float
    period_1: float
    delta_crack: float
    delta_peak_est: float
    force_peak_est: float


def _strut_eN(model, U):
    """Normal strain ε_N = n·[u]_C/ℓ of every strut for the displacement field U (n, 6) (eqs. (3)–(4))."""
    s = model.struts
    rel = model.rel
    nl = model.frame_nl
    n = nl[:, :3]
    ui = U[s[:, 0], :3] + np.cross(U[s[:, 0], 3:], rel[:, :3])
    uj = U[s[:, 1], :3] + np.cross(U[s[:, 1], 3:], rel[:, 3:])
    return np.einsum("ij,ij->i", uj - ui, n) * model.inv_len


def _lattice_dofs(built: Built, drive: str):
    """(fixed DOF indices, values) of the static analysis: every fixture's held DOFs; the driver's axis DOFs = 1·sign."""
    idx, val = [], []
    for nm, fd in built.fixtures.items():
        if len(fd.nodes) == 0:
            continue
        fx = fd.fixture
        ax = fd.axis
        if fx.kind == "line":
            dofs = (0, 1, 2) if fx.hold == "pin" else tuple(sorted({ax, axis_index(fx.along)}))
        else:
            dofs = (0, 1, 2) if fx.lateral == "glued" else tuple(sorted({ax} | {axis_index(a) for a in fx.hold_lateral}))
        for d in dofs:
            idx.append(6 * fd.nodes + d)
            v = fd.sign if (nm == drive and d == ax) else (fd.sign * fx.ratio if (fx.follows == drive and d == ax)
                                                           else 0.0)
            val.append(np.full(len(fd.nodes), v))
    if not idx:
        return np.zeros(0, np.int64), np.zeros(0)
    idx = np.concatenate(idx)
    val = np.concatenate(val)
    u, first = np.unique(idx, return_index=True)
    return u, val[first]


def _fe_direction(op, built: Built, drive: str, region: str):
    """The set-1 direction d of the driver in FE region ``region`` (None if the driver has no DOF there)."""
    fd = built.fixtures[drive]
    if fd.fe_group is None or fd.fe_region != region:
        return None
    return fd.sign * _set1_mask(op, fd.axis, fd.fe_group)


def _set1_mask(op, axis, group):
    """(n1,) 0/1 weights of the set-1 DOFs of component ``axis`` in kinematic group ``group``."""
    m = np.zeros(op.n1)
    m[op.set1_select(component=axis, group=group)] = 1.0
    return m


def _couple(built: Built, op_or_spec, mapping, match, name, history, direction, tie="auto"):
    from ..fe.coupling import couple
    kw = dict(kinematic_history=history, direction=direction, name=name, match=match, tie=tie)
    if history is None:
        kw.pop("direction")
    return couple(built.model, op_or_spec, mapping, **kw)


def _lever_checks(built: Built, regions, provs, log):
    """After the elastic analysis: the force each lever's actuator carries across the face (in its own plane) and
    along the face normal. A share above 5 % means the lever and the supports hold the specimen across twice (a
    pin support with a pinned actuator, a closed frame): the pads then no longer split the load as the lever says —
    warned in the log, recorded in the summary (``levers_check``)."""
    out = {}
    for (rname, *_), pv in zip(regions, provs):
        lev = built.fe_info.get("levers", {}).get(rname[len("lever_"):]) if rname.startswith("lever_") else None
        if lev is None or pv is None:
            continue
        fd = built.fixtures[rname[len("lever_"):]]
        P1 = pv.P1()
        Fn = float(P1[pv.op.set1_select(component=fd.axis)].sum())
        Fh = float(P1[pv.op.set1_select(component=lev["perp_axis"])].sum()) if lev["hold"] == "pin" else 0.0
        share = abs(Fh) / max(abs(Fn), 1e-300)
        out[fd.fixture.name] = {"actuator_across_over_normal": share}
        if share > 0.05:
            log(f"[csl-fem] warning: lever '{fd.fixture.name}': in the elastic analysis its actuator carries "
                f"{100 * share:.0f} % of its load across the face ({'xyz'[lev['perp_axis']]}): the lever (hold = "
                "'pin') and the supports hold the specimen across twice, and the pads no longer split the load as "
                "the lever says; give the lever hold = 'roller' (the default) or make the supports rollers")
    return out


def _fe_regions(built: Built, drive: str):
    """Condense every FE region of the built scene once and tie it to the lattice: a list of (name, op, mapping,
    match, tie, provider of the static analysis); the provider of the region holding the driver ``drive`` carries
    its unit kinematic history (eqs. 21–27)."""
    regions = []
    for rname, spec, mapping, match in built.fe_regions:
        # a pad covers part of a lattice face: its FE base nodes follow the lattice (the reverse tie would enslave
        # every node of the face)
        pv0 = _couple(built, spec, mapping, match, rname, None, None, "fe_slaves" if match == "contained" else "auto")
        d = _fe_direction(pv0.op, built, drive, rname)
        pvs = _couple(built, pv0.op, mapping, match, rname, 1.0, d, pv0.tie) if d is not None else pv0
        regions.append((rname, pv0.op, mapping, match, pv0.tie, pvs))
        if rname == "fe":
            built.fe_info["tie"] = pv0.tie
    return regions


@dataclass
class StaticSolution:
    """The scene's linear-elastic response to a unit displacement of one driving fixture (N, mm): the lattice
    displacement field ``U`` (n_nodes, 6: u [mm], θ [rad]), the FE providers by region name (condensed, tied, with
    their forces evaluated at ``U``), their ``records`` (the FE channels, e.g. a lever's ``…_pad_1_P3_y`` [N]) and the
    held lattice DOFs (``fixed`` indices into U.ravel(), their ``values``)."""
    drive: str
    U: np.ndarray
    providers: dict
    records: dict
    fixed: np.ndarray
    values: np.ndarray


def static_solution(built: Built, drive=None) -> StaticSolution:
    """Solve the built scene statically (lattice linear-elastic, eqs. (3)–(9) with ω = 0; FE regions condensed,
    eqs. 21–27) for a unit displacement of the fixture ``drive`` (default: the scene's driver), every other fixture
    holding its DOFs — the analysis ``run`` starts from (the elastic reference of docs/scenes.md)."""
    from ..fe.coupling import coupled_static_solution
    drive = drive or built.scene.driver.name
    if drive not in built.fixtures:
        raise InputError(f"static_solution: drive = {drive!r} is not a fixture of scene '{built.scene.name}' "
                         f"(fixtures: {sorted(built.fixtures)})")
    regions = _fe_regions(built, drive)
    provs = {r[0]: r[5] for r in regions}
    fixed, values = _lattice_dofs(built, drive)
    U = coupled_static_solution(built.model, list(provs.values()), fixed=fixed, values=values)
    rec = {}
    for pv in provs.values():
        pv.forces(U, 0.0)
        rec.update(pv.record())
    return StaticSolution(drive, U, provs, rec, fixed, values)


def elastic_analysis(built: Built, providers=(), peak_factor=2.5, drive=None) -> ElasticAnalysis:
    """The elastic reference of the built scene (module docstring, step 1) for the driving fixture ``drive``
    (default: the scene's driver)."""
    from ..fe.coupling import coupled_static_solution, lattice_stiffness
    model = built.model
    drive = drive or built.scene.driver.name
    fixed, values = _lattice_dofs(built, drive)
    try:
        with np.errstate(all="raise"):
            U = coupled_static_solution(model, list(providers), fixed=fixed, values=values)
    except Exception as e:  # noqa: BLE001 - singular system: report it as a scene problem
        raise InputError(f"scene '{built.scene.name}': the elastic analysis failed ({type(e).__name__}: {e}); the "
                         "fixtures probably leave a rigid-body motion free: hold the specimen with a glued platen, a "
                         "'pin' line, or add a line support") from None
    if not np.all(np.isfinite(U)) or np.abs(U[:, :3]).max() > 1e6:
        raise InputError(f"scene '{built.scene.name}': the elastic analysis gives a singular or unbounded solution "
                         f"(max |u| = {np.abs(U).max():.3g} mm for a unit driver displacement): the fixtures leave a "
                         "rigid-body motion free (a translation or rotation no fixture resists); add a 'pin' line or "
                         "a glued platen")
    K = lattice_stiffness(model)
    u = U.ravel()
    E = 0.5 * float(u @ (K @ u))
    for pv in providers:
        pv.forces(U, 0.0)
        E += float(pv.energy())
    kin = float(np.sum(model.mass * np.einsum("ij,ij->i", U[:, :3], U[:, :3]))
                + np.einsum("ni,nij,nj->", U[:, 3:], model.inertia, U[:, 3:]))
    k_eff = 2.0 * E
    if not k_eff > 0:
        raise InputError(f"scene '{built.scene.name}': the driving fixture '{drive}' meets no stiffness (elastic energy "
                         f"{E:.3g} N·mm for a unit displacement): is it on the specimen?")
    w1 = math.sqrt(k_eff / kin)
    eN = _strut_eN(model, U)
    et = model.P[:, P_SCALE] * model.material.sigma_t / model.P[:, P_E]
    ok = (eN > 1e-12 * np.abs(eN).max()) & np.isfinite(model.P[:, P_SCALE])
    dc = float(np.min(et[ok] / eN[ok])) if ok.any() else 1.0
    dp = peak_factor * dc
    return ElasticAnalysis(k_eff, w1, 2 * math.pi / w1, dc, dp, k_eff * dp)


@dataclass
class SceneResult:
    """What a scene run returns (N, mm, s): the history, typed channels and the run's statistics."""
    scene: Scene
    seed: int
    history: dict
    channels: dict
    values: dict
    elastic: ElasticAnalysis
    info: dict
    stopped_by: str
    energy_balance_error: float
    n_steps: int
    wall_s: float
    out_dir: str | None = None
    U: np.ndarray | None = None
    S: np.ndarray | None = None
    built: Built | None = None

    def series(self, name) -> np.ndarray:
        """The values of channel ``name`` at every record (e.g. ``res.series("load.F")``)."""
        if name not in self.values:
            from ..validate import suggest
            s = suggest(name, self.values)
            raise KeyError(f"channel {name!r} is unknown{f' (did you mean {s!r}?)' if s else ''}; channels: "
                           f"{sorted(self.values)}")
        return self.values[name]

    def peak(self, name, drop: float = 0.10) -> dict:
        """Peak of a channel: {value, at (time s), index, unit, peak_reached} — the t = 0 record (the start-up impulse
        of the mid-point scheme, not a static force) is skipped; ``peak_reached``: the channel fell by ``drop`` after."""
        from ..io.results import peak_status
        v = self.series(name)
        st = peak_status(v, drop=drop)
        k = st["peak_index"]
        return {"value": st["peak"], "at": float(self.history["time"][k]) if k is not None else None, "index": k,
                "unit": self.channels[name].unit, "peak_reached": st["peak_reached"]}

    def summary(self) -> dict:
        sc = self.scene
        peaks = {}
        for nm, ch in self.channels.items():
            if ch.unit == "N":
                p = self.peak(nm)
                k = p["index"]
                drv = sc.driver.name
                peaks[nm] = dict(p, **({"u_at_peak_mm": float(self.values[f"{drv}.u"][k])} if k is not None else {}))
        from dataclasses import asdict
        from .build import material_of
        src_dir = os.path.dirname(os.path.abspath(sc.source)) if sc.source else None
        return {"scene": sc.name, "source": sc.source, "seed": self.seed, **self.info,
                "material": {"table": dict(sc.material), "parameters": asdict(material_of(sc.material, src_dir))},
                "mix": dict(sc.mix),
                "n_steps": self.n_steps, "wall_s": self.wall_s, "energy_balance_error": self.energy_balance_error,
                "peaks": peaks, "stopped_by": self.stopped_by,
                "elastic": {"stiffness_N_per_mm": self.elastic.stiffness, "omega_1_rad_s": self.elastic.omega_1,
                            "T_1_s": self.elastic.period_1, "delta_first_crack_mm": self.elastic.delta_crack,
                            "delta_peak_estimate_mm": self.elastic.delta_peak_est},
                "channels": {nm: {"unit": ch.unit, "description": ch.description} for nm, ch in self.channels.items()}}


def _history_of(rate, t_soft, t_end, value=None):
    """Soft-started ramp at ``rate`` to ``value`` (then held), or unbounded until t_end."""
    if value is None:    # the ramp goes on past t_end: no deceleration of the driver at the last step
        return PiecewiseLinear.soft_ramp(rate, 1.05 * t_end + t_soft, t_soft)
    t_v = t_soft / 2 + value / rate
    if t_v <= t_soft:
        return PiecewiseLinear((0.0, t_soft), (0.0, value))
    h = PiecewiseLinear.soft_ramp(rate, t_v, t_soft)
    return PiecewiseLinear(h.times + (max(t_end, t_v * 1.0001),), h.values + (value,))


class _StopCriterion:
    """Post-peak drop / maximum displacement / maximum gauge, evaluated on each history record."""

    def __init__(self, stop, F, u, gauge_fn=None, u_min=0.0, t_min=0.0):
        self.stop = stop
        self.t_min = t_min      # the criteria watch the last stage only (its driver's force and displacement)
        self.runaway = None     # load control: (|u| limit [mm], E_kin/W_ext limit, |u| that arms it [mm])
        self.u_min = u_min      # the drop criterion is armed once |u| exceeds this (the elastic first-crack δ_c)
        self.F, self.u, self.g = F, u, gauge_fn
        self.Fmax = -np.inf
        self.u_peak = None
        self.first = True

    def __call__(self, row):
        if self.first:          # t = 0: the start-up impulse is no force
            self.first = False
            return None
        if row["time"] < self.t_min:
            return None
        F, u = self.F(row), self.u(row)
        s = self.stop
        if F > self.Fmax:
            self.Fmax, self.u_peak = F, u
        elif (s.drop is not None and self.Fmax > 0 and F < s.drop * self.Fmax and abs(u) > self.u_min
              and abs(u) > s.after * abs(self.u_peak or 0.0)):
            return f"post-peak drop: F = {F:.4g} N < {s.drop:g} × peak {self.Fmax:.4g} N"
        if self.runaway is not None:
            ek, we = row.get("E_kin", 0.0), row.get("W_ext", 0.0)
            if abs(u) > self.runaway[2] and ((abs(u) > self.runaway[0]) or (we > 0 and ek > self.runaway[1] * we)):
                return (f"load-control runaway: the specimen can no longer carry the load (|u| = {abs(u):.4g} mm, "
                        f"E_kin/W_ext = {ek / max(we, 1e-300):.2g}); the peak is the largest force carried before")
        if s.max_displacement is not None and abs(u) >= s.max_displacement:
            return f"max_displacement: |u| = {abs(u):.4g} mm ≥ {s.max_displacement:g} mm"
        if s.max_gauge is not None and self.g is not None:
            v = self.g(row)
            if v >= s.max_gauge[1]:
                return f"max_gauge: {s.max_gauge[0]} = {v:.4g} mm ≥ {s.max_gauge[1]:g} mm"
        return None


@one_blas_thread
def run(scene, seed=None, out=None, smoke=False, progress=False, log=print, field_every=None,
        checkpoint_every=None, resume=False, lattice_mpi=None, _tried=None, _auto_info=None) -> SceneResult:
    """Build (if needed) and run a scene; write its outputs to ``out`` (rank 0) when given. Returns a SceneResult.

    lattice_mpi : under ``mpirun -n P`` with P > 1, "distributed" (csl_fem.distributed.DistributedExplicitSolver:
        each rank owns a part of the nodes; energies="exact", so the history, U and S are ExplicitSolver's bit for
        bit) or "replicated" (ExplicitSolver on every rank, csl_fem.parallel); None: the scene's
        ``[control] lattice_mpi``. Ignored serially (ExplicitSolver). U and S of the result are global on rank 0
        (None on the other ranks with "distributed")."""
    from .. import parallel
    from ..solver.explicit import ExplicitSolver
    from ..validate import choice
    from .spec import LATTICE_MPI
    t_wall = time.perf_counter()
    if lattice_mpi is not None:                 # checked before anything is built
        choice("lattice_mpi", lattice_mpi, LATTICE_MPI)
    if isinstance(scene, Built):
        built = scene
        scene = built.scene
    else:
        if smoke:
            scene = scene.for_smoke()
        fig = os.path.join(out, "auto_zone.png") if (out and scene.zone.auto is not None and parallel.is_root()) \
            else None
        if fig:
            os.makedirs(out, exist_ok=True)
        built = build(scene, seed, log=log, auto_figure=fig)
        scene = built.scene
    seed = built.seed
    model = built.model
    ctl = scene.control
    drv = scene.driver
    fd_drv = built.fixtures[drv.name]
    # ---- FE regions (the FE part, pads): condense once each, re-tie with each history
    t0 = time.perf_counter()
    regions = _fe_regions(built, drv.name)
    if regions:
        built.fe_info["condense_s"] = time.perf_counter() - t0
    # ---- loading: one stage per driver (a single stage without [[stage]]); each stage's rate from its own elastic
    # analysis; earlier drivers hold their final value, later ones stay at zero
    from .spec import Stage
    stages = scene.stages or (Stage(drv.name, drv.value, drv.rate),)
    hist_of = {}
    t_start = 0.0
    el = None
    for k, st in enumerate(stages):
        fxk = built.fixtures[st.driver].fixture
        last = k == len(stages) - 1
        if len(stages) > 1 and built.fixtures[st.driver].fe_group is not None and not last:
            raise InputError(f"[[stage]] #{k + 1}: driver {st.driver!r} acts on an FE group; only the last stage's "
                             "driver may")
        provs = [r[5] for r in regions] if st.driver == drv.name else [r[1] and _couple(
            built, r[1], r[2], r[3], r[0], None, None, r[4]) for r in regions]
        elk = elastic_analysis(built, provs, ctl.peak_factor, drive=st.driver)
        T1 = elk.period_1
        t_soft = 2.0 * T1
        if fxk.control == "displacement":
            rate = st.rate or fxk.rate or elk.delta_peak_est / (ctl.periods_to_peak * T1)
            span = elk.delta_peak_est
        else:
            rate = st.rate or fxk.rate or elk.force_peak_est / (ctl.periods_to_peak * T1)
            span = elk.force_peak_est
        value = st.value if st.value is not None else (fxk.value if last else None)
        if not last:
            dur = t_soft / 2 + value / rate + 2 * T1        # reach the value, then let the specimen settle
        elif ctl.t_end is not None:
            dur = max(ctl.t_end - t_start, T1)
        elif ctl.stop.max_displacement is not None and fxk.control == "displacement":
            dur = t_soft + 1.05 * ctl.stop.max_displacement / rate
        elif value is not None:
            dur = t_soft / 2 + value / rate + 4 * T1
        else:
            dur = t_soft + 40.0 * span / rate      # a bound: the stop criteria end the run after the peak
        h = _history_of(rate, t_soft, dur, value)
        if t_start > 0:
            h = PiecewiseLinear((0.0,) + tuple(t + t_start for t in h.times), (0.0,) + h.values)
        hist_of[st.driver] = (h, t_start, rate, fxk.control)
        if last:
            el, t_last = elk, t_start
            lever_checks = _lever_checks(built, regions, provs, log)
        t_start += dur
    t_end = t_start
    hist, _, rate, _ = hist_of[drv.name]
    # ---- boundary conditions
    bcs = []
    for nm, fd in built.fixtures.items():
        fx = fd.fixture
        if len(fd.nodes) == 0:
            continue
        lead = fx.follows if fx.follows in hist_of else nm
        h = (PiecewiseLinear(hist_of[lead][0].times, tuple(fd.sign * fx.ratio * v if fx.follows else fd.sign * v
                                                           for v in hist_of[lead][0].values))
             if lead in hist_of else 0.0)
        if fx.kind == "platen":
            kw = dict(lateral=_LATERAL[fx.lateral], rotation=fx.rotation, name=nm, mu=fx.mu)
            mode = "load" if fx.control == "load" else "displacement"
            if nm in hist_of and hist_of[nm][1] > 0 and fx.before == "free":
                # free (zero force) until its stage starts, then driven (continuous: δ(t) = δ(start) + h(t) − h(start))
                sch = (Segment(0.0, "load", 0.0), Segment(hist_of[nm][1], mode, h))
                bcs.append(Platen(fd.nodes, fd.axis, sch, **kw))
            elif mode == "load":
                bcs.append(Platen.load(fd.nodes, fd.axis, h, **kw))
            else:
                bcs.append(Platen.displacement(fd.nodes, fd.axis, h, **kw))
            held = tuple(sorted({axis_index(a) for a in fx.hold_lateral} - {fd.axis}))
            if held:
                bcs.append(Fixed(fd.nodes, held, name=f"{nm}_lateral"))
        else:
            along = axis_index(fx.along)
            if fx.control == "fixed":
                dofs = (0, 1, 2) if fx.hold == "pin" else tuple(sorted({fd.axis, along}))
                bcs.append(Fixed(fd.nodes, dofs, name=nm))
            else:
                mk = Platen.load if fx.control == "load" else Platen.displacement
                bcs.append(mk(fd.nodes, fd.axis, h, lateral="fixed" if fx.hold == "pin" else "free", name=nm))
                if fx.hold == "roller":
                    bcs.append(Fixed(fd.nodes, (along,), name=f"{nm}_line"))
    providers = []
    prov_of = {}
    for rname, op, mapping, match, tie, _ in regions:
        d = _fe_direction(op, built, drv.name, rname)
        pv = _couple(built, op, mapping, match, rname, hist if d is not None else None, d, tie)
        providers.append(pv)
        prov_of[rname] = pv
    # ---- channels (functions of a history record)
    channels, fns = {}, {}
    monitors = {}
    for nm, fd in built.fixtures.items():
        fx = fd.fixture
        parts_F, parts_u = [], []
        if len(fd.nodes):
            if fx.kind == "platen" or fx.control != "fixed":
                parts_F.append(lambda r, nm=nm, s=fd.sign: s * r[f"{nm}_force"])
                parts_u.append(lambda r, nm=nm, s=fd.sign: s * r[f"{nm}_disp"])
            else:
                parts_F.append(lambda r, nm=nm, s=fd.sign, a=fd.axis: s * r[f"{nm}_reaction_{a}"])
        if fd.fe_group is not None and fd.fe_region in prov_of:
            pv = prov_of[fd.fe_region]
            sel = _set1_mask(pv.op, fd.axis, fd.fe_group)
            monitors[f"{nm}.F_fe"] = (lambda U, sel=sel, s=fd.sign, pv=pv: s * float(sel @ pv.P1()))
            monitors[f"{nm}.u_fe"] = (lambda U, sel=sel, s=fd.sign, pv=pv: s * float(sel @ pv.U1) / max(sel.sum(), 1.0))
            parts_F.append(lambda r, nm=nm: r[f"{nm}.F_fe"])
            if not parts_u:
                parts_u.append(lambda r, nm=nm: r[f"{nm}.u_fe"])
        fns[f"{nm}.F"] = (lambda r, ps=tuple(parts_F): float(sum(p(r) for p in ps)))
        fns[f"{nm}.u"] = ((lambda r, p=parts_u[0]: float(p(r))) if parts_u else (lambda r: 0.0))
        what = "driven" if fx.control != "fixed" else "held"
        channels[f"{nm}.F"] = Channel(f"{nm}.F", "N", f"force of fixture '{nm}' ({what}) on the specimen along "
                                      f"{'+' if fd.sign > 0 else '−'}{'xyz'[fd.axis]}")
        channels[f"{nm}.u"] = Channel(f"{nm}.u", "mm", f"displacement of fixture '{nm}' along "
                                      f"{'+' if fd.sign > 0 else '−'}{'xyz'[fd.axis]}")
    for g in scene.gauges:
        na, nb = built.gauges[g.name]
        ax = axis_index(g.axis)
        monitors[g.name] = (lambda U, na=na, nb=nb, ax=ax: float(U[nb, ax].mean() - U[na, ax].mean()))
        fns[g.name] = (lambda r, nm=g.name: float(r[nm]))
        channels[g.name] = Channel(g.name, "mm", f"gauge: relative displacement along {g.axis} of {list(g.b)} "
                                   f"with respect to {list(g.a)}")
    for nm, fd in built.fixtures.items():          # a lever: the force and displacement through each pad
        if fd.fixture.kind != "lever" or fd.fe_region not in prov_of:
            continue
        pv = prov_of[fd.fe_region]
        c = "xyz"[fd.axis]
        for k in (1, 2):
            sl = pv.op.interface_slice(f"pad_{k}")
            # P_3 is the force on the FE part: the pad pushes the specimen with −P_3
            fns[f"{nm}.F{k}"] = (lambda r, col=f"{pv.name}_pad_{k}_P3_{c}", s=fd.sign: -s * float(r[col]))
            monitors[f"{nm}.u{k}"] = (lambda U, pv=pv, sl=sl, a=fd.axis, s=fd.sign: s * float(pv.U3[sl, a].mean()))
            fns[f"{nm}.u{k}"] = (lambda r, key=f"{nm}.u{k}": float(r[key]))
            channels[f"{nm}.F{k}"] = Channel(f"{nm}.F{k}", "N", f"force of lever '{nm}' through pad {k} (at "
                                             f"{fd.fixture.pads[k - 1]:g} mm) on the specimen")
            channels[f"{nm}.u{k}"] = Channel(f"{nm}.u{k}", "mm", f"mean displacement of the specimen's face under "
                                             f"pad {k} of lever '{nm}'")
        if fd.fixture.hold == "pin":     # the actuator's force across (the lever holds the specimen across)
            pa = built.fe_info["levers"][nm]["perp_axis"]
            sel = _set1_mask(pv.op, pa, "actuator")
            monitors[f"{nm}.H"] = (lambda U, sel=sel, pv=pv: float(sel @ pv.P1()))
            fns[f"{nm}.H"] = (lambda r, key=f"{nm}.H": float(r[key]))
            channels[f"{nm}.H"] = Channel(f"{nm}.H", "N", f"force of lever '{nm}''s actuator on the beam across, along "
                                          f"+{'xyz'[pa]} (its hinge holds the beam across: hold = 'pin')")
    if len(stages) > 1:
        info_stages = [{"driver": st.driver, "start_s": hist_of[st.driver][1], "rate": hist_of[st.driver][2],
                        "value": st.value} for st in stages]
    else:
        info_stages = None
    for k, desc in (("W_ext", "external work"), ("W_int", "internal work (elastic + dissipated)"),
                    ("W_diss_N", "dissipated, normal"), ("W_diss_T", "dissipated, tangential"),
                    ("E_kin", "kinetic energy"), ("W_damp", "work of the mass-proportional damping (eq. (14))")):
        fns[k] = (lambda r, k=k: float(r[k]))
        channels[k] = Channel(k, "N·mm", desc)
    gauge_fn = fns[ctl.stop.max_gauge[0]] if ctl.stop.max_gauge else None
    crit = _StopCriterion(ctl.stop, fns[f"{drv.name}.F"], fns[f"{drv.name}.u"], gauge_fn,
                          u_min=el.delta_crack if drv.control == "displacement" else 0.0, t_min=t_last)
    if drv.control == "load":
        crit.runaway = (20.0 * el.delta_peak_est, 0.05, el.delta_crack)   # armed past the first-crack displacement
    holder = {}
    guard = None
    if any(r[0] == "fe" for r in regions):
        guard = _Guard(built, scene.zone, holder)         # guard = "off": watches and reports, never stops
        if guard.narrow and parallel.is_root():
            log(f"[csl-fem] warning: {guard.narrow}")
        monitors["guard_W_band"] = guard.band_dissipation
        crit = _Chain(crit, guard)
    out_dir = parallel.root_only(out)
    mode = ctl.lattice_mpi if lattice_mpi is None else lattice_mpi
    distributed = parallel.size() > 1 and mode == "distributed"
    probe = ExplicitSolver(model, bcs, t_end, dt_factor=ctl.dt_factor, providers=providers, monitors=monitors)
    n_steps = probe.n_steps
    check_plan(scene, probe, el, rate, drv, log if parallel.is_root() else None)
    oe = max(1, n_steps // ctl.records)
    fe_every = None
    if field_every and (out if distributed else out_dir):    # distributed: every rank writes its own piece
        fe_every = max(oe, int(round(field_every / oe)) * oe)
    ck = os.path.join(out, "checkpoint.h5") if (checkpoint_every and out) else None
    from ..distributed.checkpoint import resume_checkpoint
    resume_from = resume_checkpoint(ck, resume, distributed)    # refuses a checkpoint of another kind or P
    common = dict(dt_factor=ctl.dt_factor, damping=2.0 * ctl.damping_ratio * el.omega_1, providers=providers,
                  monitors=monitors, output_every=oe, field_every=fe_every, progress=progress and parallel.is_root(),
                  stop_when=crit, checkpoint_every=checkpoint_every if ck else None, checkpoint_path=ck,
                  run_params=_scene_record(scene, seed, smoke) if ck else None)
    if distributed:
        # issue 12: the lattice split over the ranks (the model every rank built is cut into parts); "exact"
        # energies: the serial history bit for bit; the guard reads the state gathered on rank 0 at each record
        from ..distributed import checkpoint as dck
        from ..distributed.solver import DistributedExplicitSolver
        solver = DistributedExplicitSolver(model, bcs, t_end, out_dir=out, energies="exact",
                                           monitor_state=guard is not None,
                                           partition=dck.checkpoint_partition(ck) if resume_from else "ptscotch",
                                           **common)
        holder["state"] = lambda: solver.S_global
    else:
        solver = ExplicitSolver(model, bcs, t_end, out_dir=out_dir, **common)
        holder["state"] = lambda: solver.S
    res = solver.run(resume_from=resume_from)
    U_end, S_end = res.U, res.S
    if distributed:                             # the outputs (crack map, meso-structure VTU) need them on rank 0
        U_end, S_end = solver.gather(res.U), solver.gather_state()
    h = res.history
    n = len(h["time"])
    rows = [{k: h[k][i] for k in h} for i in range(n)]
    values = {nm: np.array([f(r) for r in rows]) for nm, f in fns.items()}
    ns = int(model.struts.shape[0])
    info = {"n_struts": ns, "n_particles": int(built.meso.n_particles), "n_nodes": int(model.n_nodes),
            "n_fe_nodes": built.n_fe_nodes, "lattice_volume_fraction": built.lattice_volume_fraction,
            "dt_s": res.dt, "dt_critical_s": res.dt_critical, "t_end_s": t_end, "rate": rate,
            "rate_unit": "mm/s" if drv.control == "displacement" else "N/s", "damping_per_s":
            2.0 * ctl.damping_ratio * el.omega_1, "strut_steps": ns * int(h["step"][-1]),
            "fe": {k: v for k, v in built.fe_info.items() if k != "kinematic_groups"},
            "timing_s": dict(built.timing, total=time.perf_counter() - t_wall),
            "resumed_from_step": getattr(solver, "resumed_step", None)}
    info["quasi_static"] = quasi_static(values[f"{drv.name}.F"], h, el.period_1, t_last)
    if not info["quasi_static"]["ok"] and parallel.is_root():
        log(f"[csl-fem] warning: {info['quasi_static']['why']}")
    if built.auto_info is not None:
        info["auto_zone"] = built.auto_info
    elif _auto_info is not None:                    # the guard grew the automatic zone: what it first chose
        info["auto_zone"] = dict(_auto_info, grown_by_guard=True)
    if lever_checks:
        info["levers_check"] = lever_checks
    from ..distributed.report import mpi_summary    # issue 12: the mpi block under mpirun (collective; {} serial)
    info.update(mpi_summary(int(model.n_nodes), ns, solver=solver if distributed else None))
    if info_stages:
        info["stages"] = info_stages
    if guard is not None:
        info["guard"] = guard.report(res.stopped_by)
        if not guard.stops and guard.first_message and parallel.is_root():
            log(f"[csl-fem] warning (guard = 'off', the run went on): {guard.first_message}")
    sr = SceneResult(scene=scene, seed=seed, history=h, channels=channels, values=values, elastic=el, info=info,
                     stopped_by=res.stopped_by, energy_balance_error=res.energy_balance_error,
                     n_steps=int(h["step"][-1]), wall_s=time.perf_counter() - t_wall, out_dir=out_dir,
                     U=U_end, S=S_end, built=built)
    if guard is not None and res.stopped_by.startswith("guard") and scene.zone.guard == "grow":
        tried = list(_tried or []) + [dict(info["guard"], zone_box=_box_of(scene.zone.region),
                                           zone_boxes=_boxes_of(scene.zone.region),
                                           lattice_volume_fraction=built.lattice_volume_fraction)]
        if len(tried) > scene.zone.max_grow and parallel.is_root():
            log(f"[csl-fem] guard: the crack still reaches the lattice–FE interface after {len(tried) - 1} "
                f"enlargements of the zone; stopping (max_grow = {scene.zone.max_grow})")
        else:
            from dataclasses import replace
            from .spec import Zone
            grown = _grow(scene, built)
            glo, ghi = (np.asarray(v, float) for v in grown.bounds())
            blo, bhi = (np.asarray(v, float) for v in scene.body.bounds())
            if parallel.is_root():
                log(f"[csl-fem] {res.stopped_by}; the zone grows to {_boxes_of(grown)} and the run starts again")
            if np.all(glo <= blo) and np.all(ghi >= bhi):      # the whole body: no FE part left
                sc2 = replace(scene, zone=Zone())
            else:
                sc2 = replace(scene, zone=replace(scene.zone, region=grown))
            return run(sc2, seed=seed, out=out, smoke=False, progress=progress, log=log, field_every=field_every,
                       checkpoint_every=checkpoint_every, resume=False, lattice_mpi=mode, _tried=tried,
                       _auto_info=built.auto_info or _auto_info)
        sr.info["guard"]["zones_tried"] = tried
    elif _tried:
        last = dict(info.get("guard", {"tripped": False}),
                    zone_box=_box_of(scene.zone.region) if scene.zone.region is not None else "whole body",
                    zone_boxes=_boxes_of(scene.zone.region) if scene.zone.region is not None else "whole body",
                    lattice_volume_fraction=built.lattice_volume_fraction)
        sr.info.setdefault("guard", dict(last))["zones_tried"] = list(_tried) + [last]
    if out_dir:
        from .output import write_outputs
        write_outputs(sr, out_dir)
    return sr


def _scene_record(scene, seed, smoke) -> dict:
    """What a checkpoint binds a resume to, in the user's words: the scene file's tables (as read), the seed and
    --smoke; a resume that differs in any is refused naming the scene key first (csl_fem.io.checkpoint)."""
    rec = {"seed": int(seed), "smoke": bool(smoke)}
    if scene.source and os.path.isfile(scene.source):
        import tomllib
        with open(scene.source, "rb") as f:
            rec["scene"] = tomllib.load(f)
    return rec


def _box_of(region):
    lo, hi = region.bounds()
    return [np.round(np.asarray(lo, float), 3).tolist(), np.round(np.asarray(hi, float), 3).tolist()]


def _boxes_of(region):
    """[[lo, hi], …] [mm]: the parts of a union (nested), each as its bounding box (a Box: itself)."""
    from .csg import Union
    if isinstance(region, Union):
        return [b for p in region.parts for b in _boxes_of(p)]
    return [_box_of(region)]


def _grow(scene, built):
    """The zone grown by 2 d_a on every side, box by box for a union of boxes (an automatic zone's islands), else
    its bounding box (clipped 1 mm beyond the body; csl_fem.scene.auto.grow_zone). The lattice islands the build
    added under pads (``fe_info["pad_islands"]``) are left out: the zone as written grows, and the next build adds
    the islands a pad still needs."""
    from .auto import grow_zone
    region = scene.zone.region
    if built.fe_info.get("pad_islands"):
        region = region.parts[0]                   # build: Union((the zone as written,) + islands)
    return grow_zone(region, scene.body, 2.0 * built.mix.da)


class _Chain:
    """The first non-empty message of several stop criteria."""

    def __init__(self, *crits):
        self.crits = crits

    def __call__(self, row):
        for c in self.crits:
            m = c(row)
            if m:
                return m
        return None


class _Guard:
    """Watches the dissipated energy in a band beside the lattice–FE interface (the lattice side; the skin, which
    stays elastic, excluded): a crack that reaches the interface would go on in the elastic FE part, where it cannot
    form — the result is then no longer the full-lattice one. Trips when the band holds more than ``guard_fraction``
    of the dissipated energy and more than the floor ``guard_floor``: "crack" (default) G_t × band × t, the energy of
    one crack across the band through the body's thickness t (its smallest bounding-box extent) at the facets'
    fracture energy G_t, never below one facet's worth; "facet" ½ G_t d_a² (one facet's worth: trips on the diffuse
    pre-peak damage of a right zone, docs/speed_accuracy.md §8); or a number [N·mm]. Units: N, mm."""

    def __init__(self, built, zone, holder):
        from .build import interface_skin
        da = built.mix.da
        self.band = zone.guard_band if zone.guard_band is not None else 1.5 * da
        inner = interface_skin(built.meso, zone.skin) if zone.skin > 0 else np.zeros(len(built.meso.struts), bool)
        self.mask = interface_skin(built.meso, zone.skin + self.band) & ~inner
        self.model = built.model
        self.vol = built.model.volume[self.mask]
        self.frac = zone.guard_fraction
        from .spec import guard_floor_of
        fl = guard_floor_of(zone.guard_floor, "Zone.guard_floor")
        facet = 0.5 * built.material.G_t * da * da
        lo, hi = (np.asarray(v, float) for v in built.scene.body.bounds())
        self.thickness = float(np.min(hi - lo))
        self.floor = (max(facet, built.material.G_t * self.band * self.thickness) if fl == "crack" else
                      facet if fl == "facet" else float(fl))
        self.floor_rule = fl
        # a zone hardly wider than twice (skin + band): (nearly) every lattice strut is in the band, so any damage
        # trips the guard — it cannot tell a crack reaching the interface from one in the middle of the zone
        lat = ~inner
        self.band_share = float(self.mask.sum() / max(int(lat.sum()), 1))
        self.narrow = (f"guard: {100 * self.band_share:.0f} % of the lattice struts (outside the elastic skin) lie in "
                       f"the {self.band:g} mm band beside the lattice–FE interface: the zone is too narrow for the "
                       f"guard to tell a crack reaching the interface from any damage — make it wider than "
                       f"2 × (skin + guard_band) = {2 * (zone.skin + self.band):g} mm where the crack goes, or set "
                       "guard_band") if self.band_share > 0.5 else None
        self.holder = holder
        self.C = built.meso.contact_point[self.mask]
        self.tripped_at = None
        self.last = 0.0
        self.stops = zone.guard != "off"
        self.mode = zone.guard
        self.first_message = None

    def band_dissipation(self, U):
        from ..lattice.constitutive import state_fields
        S = self.holder["state"]()       # the global state (rank 0's gathered copy in a distributed run)
        f = state_fields(S[self.mask], self.model.P[self.mask], self.model.g)
        d = (f["DN"] + f["DT"]) * self.vol
        self.last = float(d.sum())
        self._d = d
        return self.last

    def __call__(self, row):
        wb = row.get("guard_W_band", 0.0)
        wt = row["W_diss_N"] + row["W_diss_T"]
        if wb > self.floor and wb > self.frac * max(wt, 1e-300):
            w = np.maximum(self._d, 0.0)
            # where the band dissipates most (an energy-weighted mean over every interface would fall between two
            # islands or two interfaces): the centroid of the band struts within one band width of the largest
            near = np.linalg.norm(self.C - self.C[int(np.argmax(w))], axis=1) <= self.band
            c = (self.C[near] * w[near, None]).sum(axis=0) / max(w[near].sum(), 1e-300)
            if self.first_message is not None and not self.stops:
                return None
            self.tripped_at = c
            todo = {"stop": "enlarge the lattice zone (or guard = 'grow')", "grow": "the zone is enlarged",
                    "off": "enlarge the lattice zone"}[self.mode]
            msg = (f"guard: {wb:.3g} N·mm ({100 * wb / wt:.0f} % of the dissipated energy) dissipated within "
                   f"{self.band:g} mm of the lattice–FE interface, centred at ({c[0]:.1f}, {c[1]:.1f}, {c[2]:.1f}) mm "
                   f"(floor {self.floor:.3g} N·mm, {self.floor_rule}): the crack reaches the elastic FE part — {todo}"
                   + (" (the zone is narrower than 2 × (skin + band): see the warning at the start)"
                      if self.narrow else ""))
            self.first_message = self.first_message or msg
            return msg if self.stops else None
        return None

    def report(self, stopped_by):
        return {"mode": self.mode if self.stops else "off (reports only)", "band_mm": self.band,
                "fraction": self.frac, "floor_N_mm": self.floor, "floor_rule": self.floor_rule,
                "band_share_of_lattice_struts": self.band_share, "narrow_zone": self.narrow,
                "struts_in_band": int(self.mask.sum()),
                "tripped": bool(stopped_by.startswith("guard")), "crack_reached_interface": self.first_message is not None,
                "message": self.first_message, "W_band_end": self.last,
                "at": None if self.tripped_at is None else self.tripped_at.tolist()}
