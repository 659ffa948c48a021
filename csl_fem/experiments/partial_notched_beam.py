"""Partially latticed single-notch beam loaded through a steel spreader beam (paper Sect. 5–6 set-up, simplified).

Units: N, mm, s, tonne (stress MPa, energy N·mm).

Geometry (z up, so that the steel beam of ``build_steel_beam`` sits on the specimen's top face z = D):
beam x ∈ [0, L], y ∈ [0, T] (thickness), z ∈ [0, D] (depth).  The central zone x ∈ [L/2 − Lz/2, L/2 + Lz/2]
is CSL lattice (``SubRegion(NotchedPrism)``, one notch of depth a0 and width w cut from the bottom at mid-span;
its faces x0/x1 toward the FE ends are "interface_x0"/"interface_x1").  The two ends are condensed elastic FE
blocks (E, ν = the lattice's macroscopic values, given or estimated) supported on their outer end faces
(u_z = 0, kinematic set "support", components (2,)).  A steel loading beam (E = 200 GPa) bears on the
lattice's top face through two strips at x = L/2 ± s/2 ("interface_1", "interface_2", tied with
``match="contained"``); its actuator patch on top is displaced by U_1 = (0, 0, −δ(t)) (ramp + hold), which
also holds the assembly horizontally.

Reported: actuator force (Σ P_1,z of the steel beam), the two bearing loads (Σ P_3,z per bearing group), the
support reactions (Σ P_1,z of each end block), the equilibrium error, the energy balance and, in the elastic
range, the static coupled solution for comparison.  ``--smoke`` runs a small beam end-to-end in well under a
minute; the validation against the paper's four-point-shear results belongs to a later issue.

Usage::

    .venv/bin/python problems/partial_notched_beam.py --smoke --json out.json

Installed module ``csl_fem.experiments.partial_notched_beam``
(``python -m csl_fem.experiments.partial_notched_beam`` runs the same); ``problems/partial_notched_beam.py`` is its thin
command-line wrapper.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from csl_fem.experiments import lattice_mpi as lm
from csl_fem.fe.coupling import coupled_static_solution, couple, frequency_range

__all__ = ["SMOKE", "FULL", "build_scene", "run", "main"]

#: small beam for --smoke (≈ 450 lattice nodes)
SMOKE = dict(L=240.0, D=60.0, T=40.0, Lz=80.0, a0=12.0, w=3.0, s=40.0, steel_height=20.0, lc_end=15.0,
             lc_steel=10.0, lc_patch=5.0, delta=2e-4)
#: D = 100 mm beam, lattice zone 160 mm (≈ 3 000 lattice nodes)
FULL = dict(L=420.0, D=100.0, T=100.0, Lz=160.0, a0=20.0, w=3.0, s=100.0, steel_height=40.0, lc_end=20.0,
            lc_steel=15.0, lc_patch=5.0, delta=3e-4)

#: FE ends' modulus [MPa] when none is given (partial_prism measures 27–32 GPa on 50–100 mm lattices)
E_CONCRETE_DEFAULT = 30000.0
NU_CONCRETE_DEFAULT = 0.19


def build_scene(L, D, T, Lz, a0, w, s, steel_height, lc_end, lc_steel, lc_patch, seed=1, E=None, nu=None,
                material=None, comm=None, **_):
    """Lattice zone, its model, and the specs of the two FE ends and of the steel beam."""
    from csl_fem.fe.gmsh_builders import build_elastic_block, build_steel_beam
    from csl_fem.fe.region import STEEL, ElasticRegionSpec
    from csl_fem.geometry.mesostructure import GenerationOptions, generate
    from csl_fem.geometry.shapes import Notch, NotchedPrism, SubRegion
    from csl_fem.lattice.model import build_model
    E = E_CONCRETE_DEFAULT if E is None else float(E)
    nu = NU_CONCRETE_DEFAULT if nu is None else float(nu)
    x_lo, x_hi = L / 2 - Lz / 2, L / 2 + Lz / 2
    if not (s / 2 + 10.0 < Lz / 2):
        raise ValueError(f"the bearings at L/2 ± {s / 2:g} mm must lie on the lattice zone (half width {Lz / 2:g} mm)")
    base = NotchedPrism((Lz, T, D), [Notch("z0", a0, Lz / 2, w, along="x")])
    meso = generate(SubRegion(base, interfaces=("x0", "x1"), offset=(x_lo, 0.0, 0.0)), None,
                    GenerationOptions(seed=int(seed)))
    model = build_model(meso, material)
    ends = []
    for nm, origin, iface, sup in (("end_left", (0.0, 0.0, 0.0), "xmax", "xmin"),
                                   ("end_right", (x_hi, 0.0, 0.0), "xmin", "xmax")):
        ends.append(ElasticRegionSpec(nm, build_elastic_block, E=E, nu=nu, density=2.4e-9,
                                      interface_groups=("interface",), kinematic_groups=("support",),
                                      kinematic_components=(2,),
                                      builder_kwargs={"size": (x_lo, T, D), "origin": origin, "interface": iface,
                                                      "loaded": None, "support": sup, "lc": lc_end,
                                                      "model_name": nm}))
    xb = (L / 2 - s / 2, L / 2 + s / 2)
    steel = ElasticRegionSpec("steel", build_steel_beam, E=STEEL["E"], nu=STEEL["nu"], density=STEEL["density"],
                              interface_groups=("interface_1", "interface_2"), kinematic_groups=("actuator",),
                              kinematic_components=(0, 1, 2),
                              builder_kwargs={"length": s + 30.0, "height": steel_height, "thickness": T,
                                              "x_bearings": xb, "bearing_width": 10.0, "x_actuator": L / 2,
                                              "actuator_width": 10.0, "origin": (xb[0] - 15.0, 0.0, D),
                                              "lc": lc_steel, "lc_patch": lc_patch})
    return meso, model, ends, steel


def run(size=None, seed=1, E=None, nu=None, ramp_periods=3.0, hold_periods=3.0, damping_factor=1.0,
        dt_factor=0.9, output_every=50, out=None, static_check=True, verbose=False, lattice_mpi="distributed"):
    """Run the scene ``size`` (SMOKE or FULL, possibly modified); returns a dict of results. ``lattice_mpi``: the
    lattice solver under ``mpirun -n P > 1`` ("distributed", default: DistributedExplicitSolver, or "replicated";
    ignored serially; csl_fem.experiments.lattice_mpi)."""
    from csl_fem.solver.loading import PiecewiseLinear
    p = dict(SMOKE if size is None else size)
    t0 = time.perf_counter()
    meso, model, ends, steel = build_scene(seed=seed, E=E, nu=nu, **p)
    timing = {"lattice_s": time.perf_counter() - t0}
    t1 = time.perf_counter()
    delta = float(p["delta"])
    # condense once; the same operators serve the static check (U1 at its final value) and the run
    pl, pr = (couple(meso, spec, f, name=nm) for spec, f, nm in
              ((ends[0], "interface_x0", "end_left"), (ends[1], "interface_x1", "end_right")))
    ps0 = couple(meso, steel, "z1", kinematic_history=-delta, axis=2, match="contained", name="steel")
    timing["condense_s"] = time.perf_counter() - t1
    w_min, w_max = frequency_range(model, [pl, pr, ps0])
    T1 = 2 * math.pi / w_min
    t_ramp = ramp_periods * T1
    t_end = t_ramp + hold_periods * T1
    ps = couple(meso, ps0.op, "z1", kinematic_history=PiecewiseLinear((0.0, t_ramp), (0.0, -delta)), axis=2,
                match="contained", name="steel")
    providers = [pl, pr, ps]
    solver = lm.solver(model, [], t_end, lattice_mpi, dt_factor=dt_factor, damping=2.0 * w_min * damping_factor,
                       output_every=output_every, providers=providers, out_dir=out)
    t2 = time.perf_counter()
    res = lm.run(solver)
    timing["explicit_s"] = time.perf_counter() - t2
    h = res.history
    F_act = -float(h["steel_reaction"][-1])              # downward actuator force, > 0
    F1 = float(h["steel_interface_1_P3_z"][-1])          # load transmitted by bearing 1 (down on the specimen)
    F2 = float(h["steel_interface_2_P3_z"][-1])
    R_l = float(h["end_left_reaction"][-1])              # support reactions (up), > 0
    R_r = float(h["end_right_reaction"][-1])
    d = {
        "params": {**p, "seed": seed, "ramp_periods": ramp_periods, "hold_periods": hold_periods,
                   "damping_factor": damping_factor, "dt_factor": dt_factor},
        "lattice": {"n_nodes": int(model.n_nodes), "n_struts": int(model.n_struts)},
        "fe": {nm: {"n1": pv.op.n1, "n3": pv.op.n3, "n_masters": int(len(pv.ties.master_ids))}
               for nm, pv in (("end_left", pl), ("end_right", pr), ("steel", ps))},
        "omega_min": w_min, "omega_max_exact": w_max, "dt": res.dt, "dt_critical": res.dt_critical,
        "dt_critical_lattice_only": float(model.critical_time_step()), "dt_exact": 2.0 / w_max,
        "n_steps": res.n_steps, "t_end": t_end,
        "actuator_force_N": F_act, "bearing_1_N": F1, "bearing_2_N": F2, "support_left_N": R_l,
        "support_right_N": R_r,
        "equilibrium_error": float(abs(F_act - R_l - R_r) / max(abs(F_act), 1e-300)),
        "steel_self_equilibrium": float(abs(F_act - F1 - F2) / max(abs(F_act), 1e-300)),
        "energy_error_max": float(np.max(np.abs(h["energy_error"]))),
        "E_fe_total": float(sum(h[f"{nm}_energy"][-1] for nm in ("end_left", "end_right", "steel"))),
        "W_ext_total": float(h["W_ext"][-1]), "W_int_total": float(h["W_int"][-1]),
        "timing": timing,
    }
    if static_check:
        U = coupled_static_solution(model, [pl, pr, ps0])
        for pv in (pl, pr, ps0):
            pv.forces(U, 0.0)
        Fs = -ps0.reaction()
        d["static_actuator_force_N"] = float(Fs)
        d["actuator_force_vs_static"] = float(F_act / Fs - 1.0)
        d["static_supports_N"] = [float(pl.reaction()), float(pr.reaction())]
    d["_history"] = h
    if verbose:
        print(json.dumps({k: v for k, v in d.items() if not k.startswith("_")}, indent=1, default=float))
    return d


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="small beam (default: D = 100 mm)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", default=None)
    ap.add_argument("--out", default=None, help="directory for history.csv / history.npz")
    ap.add_argument("--delta", type=float, default=None, help="actuator displacement [mm] (elastic default)")
    ap.add_argument("--E", type=float, default=None, help=f"FE ends' modulus [MPa] (default {E_CONCRETE_DEFAULT})")
    ap.add_argument("--nu", type=float, default=None, help=f"FE ends' Poisson ratio (default {NU_CONCRETE_DEFAULT})")
    ap.add_argument("--hold-periods", type=float, default=3.0)
    ap.add_argument("--overwrite", action="store_true", help="empty a non-empty --out first")
    lm.add_argument(ap)
    a = ap.parse_args(argv)
    from csl_fem.io.atomic import write_text
    from csl_fem.io.manifest import RunManifest
    from csl_fem.parallel import is_root, root_only
    from csl_fem.validate import number, on_root, positive, prepare_output_dir, prepare_output_file
    # every option checked before anything is computed (issue 13)
    number("--seed", a.seed, lo=0, integer=True)
    if a.delta is not None:
        number("--delta", a.delta, lo=0, lo_open=True, unit="mm (actuator displacement)")
    if a.E is not None:
        positive("--E", a.E, "MPa")
    if a.nu is not None:
        number("--nu", a.nu, lo=-1, hi=0.5, lo_open=True, hi_open=True)
    positive("--hold-periods", a.hold_periods)
    lm.check_lattice_mpi(a.lattice_mpi)
    out = on_root(prepare_output_dir, a.out, overwrite=a.overwrite, name="--out") if a.out else None
    js = on_root(prepare_output_file, a.json, name="--json") if a.json else None
    size = dict(SMOKE if a.smoke else FULL)
    if a.delta is not None:
        size["delta"] = a.delta
    with RunManifest(root_only(out), {k: v for k, v in vars(a).items()}, kind="partial-notched-beam"):
        r = run(size, seed=a.seed, E=a.E, nu=a.nu, hold_periods=a.hold_periods, out=root_only(out),
                lattice_mpi=a.lattice_mpi)
        # issue 12: the mpi block under mpirun (collective; {} serially: the serial JSON is unchanged)
        r.update(lm.mpi_block(r["lattice"]["n_nodes"], r["lattice"]["n_struts"]))
        txt = json.dumps({k: v for k, v in r.items() if not k.startswith("_")}, indent=1, default=float)
        if is_root():
            print(txt)
        if root_only(js):
            write_text(js, txt)
    return 0


if __name__ == "__main__":
    from csl_fem.validate import guarded_main
    sys.exit(guarded_main(main, prog="partial_notched_beam.py"))
