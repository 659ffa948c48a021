"""Per-step cost of condensed FE regions in the explicit loop, as a fraction of the lattice step.

Units: N, mm, s, tonne; times in µs.

Cases
-----
* ``steel``: the partially latticed notched beam of ``problems/partial_notched_beam.py`` (FULL size, D = 100 mm,
  lattice zone 160 mm) with its steel spreader beam (two bearing strips + actuator patch) and the two FE ends.
* ``farfield``: the partially latticed prism of ``problems/partial_prism.py`` (200 × 100 × 100 mm, lattice half
  100 mm), its FE half with the interface meshed at ``--lc-interface`` (default 10 and 5 mm).

For each provider: ``forces()`` per call (minimum over repeats of the mean of ``--calls`` calls: gather, one
dense matvec, d·P_1 and E_FE, scatter), in the basis ``space="auto"`` picks and in the other one (slave:
Φ u_M → A_33 → Φᵀ P_3, n_3²; master: Φᵀ A_33 Φ folded once, (3 n_M)²), and the solver step with and without the providers (the solver also adds
each provider's (n, 6) array into F, timed separately as ``solver_copy_us`` and ``solver_add_us``; the
solver-step difference is noisy on a shared machine, ``coupling_fraction_of_lattice_step`` = (Σ forces + copy +
adds) / lattice step is the robust figure).  The lattice step is ``ExplicitSolver`` on the same lattice without
providers (elastic, small random initial velocities).

Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_coupling.py --json bench_coupling.json
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np


def _time_calls(fn, calls, repeats):
    fn()
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / calls)
    return best * 1e6


def _solver_step_us(model, providers, steps, repeats, dt):
    from csl_fem.solver.explicit import ExplicitSolver
    rng = np.random.default_rng(0)
    V0 = np.zeros((model.n_nodes, 6))
    V0[:, :3] = rng.standard_normal((model.n_nodes, 3)) * 1e-3
    best = np.inf
    for _ in range(repeats):
        for pv in providers:
            pv.reset()
        s = ExplicitSolver(model, [], steps * dt, dt=dt, output_every=10 * steps, initial_velocity=V0,
                           providers=providers, allow_supercritical=True)
        r = s.run()
        best = min(best, r.wall_s / (r.n_steps + 1))
    return best * 1e6


def bench(model, providers, steps, calls, repeats):
    dt = 0.5 * model.critical_time_step(sum(pv.stiffness_rows() for pv in providers))
    U = np.zeros((model.n_nodes, 6))
    U[:, :3] = np.random.default_rng(1).standard_normal((model.n_nodes, 3)) * 1e-6
    out = {"n_nodes": int(model.n_nodes), "n_struts": int(model.n_struts), "providers": {}}
    tot = 0.0
    for pv in providers:
        k = [0]

        def f(pv=pv):
            k[0] += 1
            pv.forces(U, k[0] * dt)
        us = _time_calls(f, calls, repeats)
        tot += us
        # the other per-step basis, for comparison
        from csl_fem.fe.coupling import CondensedFERegion
        other = "slave" if pv.space == "master" else "master"
        po = CondensedFERegion(pv.op, pv.ties, pv._h, axis=pv.axis, name=pv.name, space=other)
        ko = [0]

        def fo(po=po):
            ko[0] += 1
            po.forces(U, ko[0] * dt)
        out["providers"][pv.name] = {"n1": pv.op.n1, "n3": pv.op.n3, "n_masters": int(len(pv.ties.master_ids)),
                                     "mode": pv.mode, "space": pv.space, "forces_us": us,
                                     f"forces_us_{other}_space": _time_calls(fo, calls, repeats)}
    # what the solver adds per step around the providers: one F.copy() and one (n, 6) F += per provider
    Fa = np.zeros((model.n_nodes, 6))
    Fb = np.ones((model.n_nodes, 6))
    t_copy = _time_calls(lambda: Fa.copy(), calls, repeats)
    t_add = _time_calls(lambda: np.add(Fa, Fb, out=Fa), calls, repeats)
    # alternate the two solver variants and keep each one's minimum (the machine is shared)
    t_lat, t_all = np.inf, np.inf
    for _ in range(repeats):
        t_lat = min(t_lat, _solver_step_us(model, [], steps, 1, dt))
        t_all = min(t_all, _solver_step_us(model, providers, steps, 1, dt))
    out.update({"lattice_step_us": t_lat, "coupled_step_us": t_all, "forces_total_us": tot,
                "forces_fraction_of_lattice_step": tot / t_lat,
                "solver_copy_us": t_copy, "solver_add_us": t_add,
                "coupling_fraction_of_lattice_step": (tot + t_copy + len(providers) * t_add) / t_lat,
                "step_overhead_fraction": (t_all - t_lat) / t_lat})
    for nm, d in out["providers"].items():
        d["fraction_of_lattice_step"] = d["forces_us"] / t_lat
    return out


def case_steel(steps, calls, repeats):
    from csl_fem.experiments import partial_notched_beam as nb
    from csl_fem.fe.coupling import couple
    meso, model, ends, steel = nb.build_scene(**nb.FULL)
    pl = couple(meso, ends[0], "interface_x0", name="end_left")
    pr = couple(meso, ends[1], "interface_x1", name="end_right")
    ps = couple(meso, steel, "z1", kinematic_history=[(0.0, 0.0), (1.0, -1e-3)], axis=2, match="contained",
                name="steel")
    r = {"steel_only": bench(model, [ps], steps, calls, repeats),
         "steel_and_ends": bench(model, [ps, pl, pr], steps, calls, repeats)}
    return r


def case_farfield(steps, calls, repeats, lcis):
    from csl_fem.experiments import partial_prism as pp
    from csl_fem.fe.coupling import couple
    meso, model = pp.lattice_half(200.0, 100.0, 100.0, seed=1)
    out = {}
    for lci in lcis:
        spec = pp.fe_half_spec(200.0, 100.0, 100.0, 3.0e4, 0.19, lc=20.0, lc_interface=lci)
        pv = couple(meso, spec, "interface_x1", kinematic_history=[(0.0, 0.0), (1.0, 1e-3)], axis=0, name="fe")
        out[f"lc_interface_{lci:g}"] = bench(model, [pv], steps, calls, repeats)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=("steel", "farfield", "all"), default="all")
    ap.add_argument("--steps", type=int, default=400, help="solver steps per timing")
    ap.add_argument("--calls", type=int, default=500, help="forces() calls per timing")
    ap.add_argument("--repeats", type=int, default=7, help="timings; the minimum is kept (shared machine)")
    ap.add_argument("--lc-interface", type=float, nargs="+", default=[10.0, 5.0])
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    import numba
    res = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                       "load_avg": os.getloadavg(), "numba_threads": numba.config.NUMBA_NUM_THREADS,
                       "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS")},
           "args": vars(a)}
    if a.case in ("steel", "all"):
        res["steel"] = case_steel(a.steps, a.calls, a.repeats)
    if a.case in ("farfield", "all"):
        res["farfield"] = case_farfield(a.steps, a.calls, a.repeats, a.lc_interface)
    res["machine"]["load_avg_end"] = os.getloadavg()
    txt = json.dumps(res, indent=1, default=float)
    print(txt)
    if a.json:
        with open(a.json, "w") as f:
            f.write(txt)
    return 0


if __name__ == "__main__":
    sys.exit(main())
