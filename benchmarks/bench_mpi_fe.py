"""The condensed FE product under MPI (issue 12): its per-step matvec split by rows over the ranks
(``fe_matvec="split"``) against whole on every rank (``"replicated"``), on a lattice whose FE region has a large
interface. Units: N, mm, s, tonne (times s, memory MB).

Case: the partially latticed prism of ``problems/partial_prism.py`` (200 × 100 × 100 mm, Section 6 mix, lattice half
x ≤ 100 mm, seed 1) with its FE half tied on the face x = 100 mm, the interface meshed at ``--lc-interface`` and the
product done in the slave basis (``--space slave``: n_3² per step, the case of an FE interface finer than the lattice
face) or the cheaper one (``auto``). A tension ramp on the FE end, ``--steps`` steps after a warm-up run; each time is
the best of ``--repeat``. For each configuration: wall per step (max over the ranks), the provider product's share
(timed around the bridge), the history's equality with the serial run (bit for bit expected: each row is the same BLAS
dot product wherever it is computed; the FE half is condensed once, serially, and every run is coupled to that
operator — a parallel condensation differs from call to call at round-off), and the per-rank peak RSS.

    .venv/bin/python benchmarks/bench_mpi_fe.py measure --lc-interface 2.5 --space slave --steps 200 \\
        --json benchmarks/results/mpi_fe_rows.json
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time

import numpy as np


def build(a):
    """(meso, model, providers()) of the case; the FE half is condensed once (serially, ``--op``: cached as .npz) and
    every run of every process is coupled to that operator — condensations differ from call to call at round-off
    under MPI, which would hide the bit-identity of the row split."""
    from csl_fem.experiments import partial_prism as pp
    from csl_fem.fe.condensation import CondensedOperator
    from csl_fem.fe.coupling import couple
    meso, model = pp.lattice_half(200.0, 100.0, 100.0, seed=1)
    kw = dict(kinematic_history=[(0.0, 0.0), (1.0, 1e-3)], axis=0, name="fe", space=a.space)
    if not os.path.exists(a.op):
        spec = pp.fe_half_spec(200.0, 100.0, 100.0, 3.0e4, 0.19, lc=20.0, lc_interface=a.lc_interface)
        from mpi4py import MPI
        couple(meso, spec, "interface_x1", comm=MPI.COMM_SELF, **kw).op.save_npz(a.op)
    op = CondensedOperator.load_npz(a.op)

    def providers():
        return [couple(meso, op, "interface_x1", **kw)]
    return meso, model, providers


def cmd_worker(a):
    """One configuration under mpirun (or serial with --serial); prints one JSON line on rank 0."""
    from csl_fem.solver.bcs import Fixed
    from csl_fem.solver.explicit import ExplicitSolver
    meso, model, providers = build(a)
    bcs = [Fixed(meso.nodes_on("x0"), (0,), name="x0")]
    pv0 = providers()
    dt = 0.9 * ExplicitSolver(model, bcs, 1.0, providers=pv0).dt_crit
    t_end = a.steps * dt
    kw = dict(dt=dt, output_every=50, damping=0.0)
    out = {"serial": a.serial, "lc_interface": a.lc_interface, "space": a.space, "n_struts": model.n_struts,
           "matvec_rows": pv0[0].matvec_rows}
    walls, prov = [], []
    if a.serial:
        for rep in range(a.repeat + 1):
            pv = providers()
            s = ExplicitSolver(model, bcs, t_end, providers=pv, **kw)
            tp = _time_provider(pv[0])
            t0 = time.perf_counter()
            r = s.run()
            if rep:
                walls.append((time.perf_counter() - t0) / (r.n_steps + 1))
                prov.append(tp["s"] / (r.n_steps + 1))
        np.savez(a.history, **r.history)
        out.update(step_s=min(walls), provider_s=min(prov), max_rss_mb=_rss())
        print("JSON" + json.dumps(out), flush=True)
        return
    from mpi4py import MPI
    from csl_fem.distributed.solver import DistributedExplicitSolver
    comm = MPI.COMM_WORLD
    for rep in range(a.repeat + 1):
        pv = providers()
        d = DistributedExplicitSolver(model, bcs, t_end, providers=pv, energies="exact", fe_matvec=a.fe_matvec, **kw)
        tp = _time_provider(pv[0])
        comm.Barrier()
        t0 = time.perf_counter()
        r = d.run()
        w = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
        p = comm.allreduce(tp["s"], op=MPI.MAX)
        if rep:
            walls.append(w / (r.n_steps + 1))
            prov.append(p / (r.n_steps + 1))
    rep_ = d.mpi_report()
    rss = comm.gather(_rss(), root=0)
    if comm.rank:
        return
    ser = dict(np.load(a.history))
    same = [k for k in ser if np.array_equal(ser[k], r.history[k], equal_nan=True)]
    out.update(ranks=comm.size, fe_matvec=a.fe_matvec, step_s=min(walls), provider_s=min(prov),
               max_rss_mb_per_rank=rss, history_columns=len(ser), bit_identical_columns=len(same),
               fe_matvec_rows_per_rank=rep_["fe_matvec_rows_per_rank"])
    print("JSON" + json.dumps(out), flush=True)


def _time_provider(pv):
    """Wrap ``pv.forces`` to accumulate its wall time (the gather of x, the product, its Allgatherv, the scatter)."""
    acc = {"s": 0.0}
    f = pv.forces

    def timed(U, t):
        t0 = time.perf_counter()
        r = f(U, t)
        acc["s"] += time.perf_counter() - t0
        return r
    pv.forces = timed
    return acc


def _rss():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _git():
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    except OSError:  # pragma: no cover
        return None


def cmd_measure(a):
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", NUMBA_NUM_THREADS="1",
               OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    hist = os.path.abspath(a.json + ".serial_history.npz")
    base = [sys.executable, os.path.abspath(__file__), "worker", "--steps", str(a.steps), "--repeat", str(a.repeat),
            "--lc-interface", str(a.lc_interface), "--space", a.space, "--history", hist, "--op", a.op]
    runs = [("serial", base + ["--serial"])]
    for P in (1, 2):
        for mode in ("replicated", "split"):
            if P == 1 and mode == "split":
                continue                              # one rank: nothing to split
            runs.append((f"mpirun -n {P}, {mode}", ["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", str(P)]
                         + base + ["--fe-matvec", mode]))
    out = {"command": " ".join(sys.argv), "git": _git(), "machine": platform.node(), "date": time.ctime(),
           "load_1min_before": os.getloadavg()[0], "runs": {}}
    for name, cmd in runs:
        p = subprocess.run(cmd, capture_output=True, text=True, env=env)
        line = [s for s in p.stdout.splitlines() if s.startswith("JSON")]
        if p.returncode or not line:
            raise RuntimeError(f"{name} failed:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}")
        out["runs"][name] = json.loads(line[-1][4:])
        r = out["runs"][name]
        print(f"{name}: {1e3 * r['step_s']:.2f} ms/step, provider {1e3 * r['provider_s']:.2f} ms/step"
              + (f", bit-identical columns {r['bit_identical_columns']}/{r['history_columns']}" if "ranks" in r else ""),
              flush=True)
    out["load_1min_after"] = os.getloadavg()[0]
    os.remove(hist)
    s = out["runs"]["serial"]["step_s"]
    out["speedup_vs_serial"] = {k: s / v["step_s"] for k, v in out["runs"].items()}
    with open(a.json, "w") as f:
        json.dump(out, f, indent=1)
    print(json.dumps(out["speedup_vs_serial"], indent=1))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    for nm in ("measure", "worker"):
        q = sub.add_parser(nm)
        q.add_argument("--steps", type=int, default=200)
        q.add_argument("--repeat", type=int, default=2)
        q.add_argument("--lc-interface", type=float, default=2.5, help="FE mesh size on the interface [mm]")
        q.add_argument("--space", choices=("auto", "slave", "master"), default="slave")
        q.add_argument("--op", default=None, help="the condensed operator's .npz (made if missing; default: in "
                       "/tmp/csl_fem_bench, named by --lc-interface)")
        if nm == "measure":
            q.add_argument("--json", required=True)
        else:
            q.add_argument("--serial", action="store_true")
            q.add_argument("--fe-matvec", choices=("split", "replicated"), default="split")
            q.add_argument("--history", required=True)
    a = ap.parse_args(argv)
    if a.op is None:
        os.makedirs("/tmp/csl_fem_bench", exist_ok=True)
        a.op = f"/tmp/csl_fem_bench/prism_fe_half_lci{a.lc_interface:g}.npz"
    if a.steps < 1:
        raise SystemExit(f"--steps = {a.steps} is invalid: it must be ≥ 1")
    (cmd_measure if a.cmd == "measure" else cmd_worker)(a)


if __name__ == "__main__":
    main()
