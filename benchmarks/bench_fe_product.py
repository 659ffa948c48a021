#!/usr/bin/env python3
"""The condensed FE product P = A x of one explicit step: csl-fem's ``row_dots`` (each row in a fixed order, the
same bits whichever rows an MPI rank holds) against the BLAS ``dgemv`` it replaces, side by side in one run.

    .venv/bin/python benchmarks/bench_fe_product.py [--sizes 237x300 2000x2000 5790x5790] [--repeat 30]

Prints, per matrix size, the time of one product (ms, best of --repeat) and the bandwidth it reaches (GB/s, the
matrix's bytes / time): dgemv on 1 and 2 BLAS threads (threadpoolctl), row_dots serial and parallel (Numba
threads), and the largest relative difference to dgemv's result (round-off). Units: ms, GB/s.
"""
import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

from csl_fem.fe.providers.base import _row_dots_parallel, _row_dots_serial


def best(f, repeat):
    f()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return min(ts)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", nargs="+", default=["237x300", "2000x2000", "5790x5790"])
    ap.add_argument("--repeat", type=int, default=30)
    a = ap.parse_args(argv)
    print("| rows × columns | dgemv 1 thread | dgemv 2 threads | row_dots serial | row_dots parallel | max rel. diff |")
    print("|---|---|---|---|---|---|")
    for sz in a.sizes:
        m, n = (int(v) for v in sz.split("x"))
        rng = np.random.default_rng(0)
        A, x, out = rng.standard_normal((m, n)), rng.standard_normal(n), np.zeros(m)
        res = {}
        for k in (1, 2):
            with threadpool_limits(limits=k, user_api="blas"):
                res[f"dgemv{k}"] = best(lambda: np.dot(A, x, out=out), a.repeat)
        ref = A @ x
        res["serial"] = best(lambda: _row_dots_serial(A, x, out), a.repeat)
        res["parallel"] = best(lambda: _row_dots_parallel(A, x, out), a.repeat)
        diff = np.abs(out - ref).max() / np.abs(ref).max()
        cell = {k: f"{v * 1e3:.3f} ms ({A.nbytes / v / 1e9:.1f} GB/s)" for k, v in res.items()}
        print(f"| {m} × {n} | {cell['dgemv1']} | {cell['dgemv2']} | {cell['serial']} | {cell['parallel']} | "
              f"{diff:.1e} |")


if __name__ == "__main__":
    main()
