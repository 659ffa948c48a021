"""The smoke four-point-shear beam (D = 50 mm, b = 30 mm, paper Section 7's specimen family; steel loading beam and
two supports as condensed FE regions) run by ExplicitSolver and by DistributedExplicitSolver on every rank, the
first N steps of a ramp of the actuator; prints one JSON line (rank 0): how many history columns are bit-identical,
the largest relative difference of the others, U equal, the timings and the mpi block. Units: N, mm, s, tonne.

    mpirun -n 2 python -m csl_fem.distributed.compare_fps --steps 600 --energies exact [--fe-matvec replicated]
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=600, help="number of explicit steps (≥ 1)")
    ap.add_argument("--energies", choices=("exact", "reduce"), default="exact")
    ap.add_argument("--partition", choices=("ptscotch", "morton"), default="ptscotch")
    ap.add_argument("--D", type=float, default=None, help="beam depth [mm] (default: the smoke beam, D = 50)")
    ap.add_argument("--c-over-D", type=float, default=0.2)
    ap.add_argument("--lattice", choices=("full", "partial"), default="full",
                    help="partial: lattice in the central zone, elastic FE ends (large condensed interfaces)")
    ap.add_argument("--thickness", type=float, default=None, help="[mm] (default: the smoke beam's 30)")
    ap.add_argument("--fe-matvec", choices=("split", "replicated"), default="split",
                    help="the condensed providers' per-step product: row blocks over the ranks, or whole on each")
    a = ap.parse_args(argv)
    if a.steps < 1:
        raise SystemExit(f"--steps = {a.steps} is invalid: it must be ≥ 1")
    from mpi4py import MPI
    from csl_fem.distributed.solver import DistributedExplicitSolver
    from csl_fem.experiments import four_point_shear as fps
    from csl_fem.fe.coupling import couple
    from csl_fem.solver.explicit import ExplicitSolver
    from csl_fem.solver.loading import PiecewiseLinear
    comm = MPI.COMM_WORLD
    t0 = time.perf_counter()
    sc = fps.build_scene(a.D or fps.SMOKE["D"], a.c_over_D, a.lattice, 1, a.thickness or fps.SMOKE["thickness"])
    model = sc["model"]

    def providers():
        steel = couple(sc["meso"], sc["op"], sc["fmap"], kinematic_history=PiecewiseLinear((0.0, 1e-4), (0.0, -0.2)),
                       axis=1, match="contained", name="steel")
        return [steel] + sc["providers"]
    dt = 0.9 * ExplicitSolver(model, [], 1.0, providers=providers()).dt_crit
    t_end = a.steps * dt
    setup = time.perf_counter() - t0
    kw = dict(dt=dt, damping=2e4, output_every=50)
    t0 = time.perf_counter()
    ser = ExplicitSolver(model, sc["bcs"], t_end, providers=providers(), **kw).run()
    ts = time.perf_counter() - t0
    t0 = time.perf_counter()
    d = DistributedExplicitSolver(model, sc["bcs"], t_end, providers=providers(), energies=a.energies,
                                  partition=a.partition, fe_matvec=a.fe_matvec, **kw)
    r = d.run()
    td = time.perf_counter() - t0
    hs, hd = ser.history, r.history
    same = [k for k in hs if np.array_equal(hs[k], hd[k], equal_nan=True)]
    rel = max([float(np.max(np.abs(hd[k] - hs[k])) / max(np.abs(hs[k]).max(), 1e-300)) for k in hs
               if k not in same and k != "energy_error"] + [0.0])
    Ug = d.gather(r.U)
    rep = d.mpi_report()
    if comm.rank == 0:
        print(json.dumps({
            "ranks": comm.size, "energies": a.energies, "n_nodes": model.n_nodes, "n_struts": model.n_struts,
            "providers": [getattr(p, "name", None) for p in providers()], "fe_coupled_nodes": int(d.bridge.nodes.size),
            "matvec_rows": [r[2] for r in d.bridge.matvec_rows], "fe_matvec": a.fe_matvec,
            "D": a.D or fps.SMOKE["D"], "lattice": a.lattice,
            "steps": r.n_steps, "columns": len(hs), "bit_identical_columns": len(same),
            "differing_columns": [k for k in hs if k not in same], "max_rel_diff_of_differing": rel,
            "energy_error_abs_diff": float(np.max(np.abs(hd["energy_error"] - hs["energy_error"]))),
            "U_equal": bool(np.array_equal(Ug, ser.U)), "energy_error_max": float(np.abs(hs["energy_error"]).max()),
            "steel_reaction_end_N": float(hs["steel_reaction"][-1]),
            "W_diss_end_Nmm": float(hs["W_diss_N"][-1] + hs["W_diss_T"][-1]),
            "setup_s": round(setup, 2), "serial_s": round(ts, 2), "distributed_s": round(td, 2), "mpi": rep},
            default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
