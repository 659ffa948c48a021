"""STREAM-style triad bandwidth of this machine: NumPy, and a Numba prange kernel on 1 and 2 threads.

    a[i] = b[i] + s * c[i]          (float64)

Bandwidth follows the STREAM convention: 3 × 8 bytes per element moved (read b, read c, write a), no
write-allocate traffic counted, best of ``--repeat`` timings. The NumPy version is the usual
``np.multiply(c, s, out=a); np.add(a, b, out=a)``: two passes (5 × 8 bytes really moved) but reported with the
same 24 bytes/element, i.e. what a NumPy user gets for a triad. The Numba kernel is one pass.

The array size is swept (per-array MiB) because the last-level cache of a VM can be large (lscpu reports it):
the small sizes give the cache bandwidth a step whose working set fits in cache can reach, the largest the
DRAM bandwidth (STREAM rule: each array well above the last-level cache).

Run:  .venv/bin/python benchmarks/stream.py [--sizes-mib 4,32,128,512,1024] [--repeat 10] [--json out.json]
      (threads: each thread count runs in its own process with NUMBA_NUM_THREADS set)
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np


def _kernels():
    import numba

    @numba.njit(parallel=True, cache=True, nogil=True)
    def triad(a, b, c, s):
        for i in numba.prange(a.shape[0]):
            a[i] = b[i] + s * c[i]

    return triad


def measure(sizes_mib, repeat, threads):
    """Best-of-``repeat`` triad bandwidths (GB/s = 1e9 B/s) for each per-array size, on this process."""
    import numba
    numba.set_num_threads(threads)
    triad = _kernels()
    rows = []
    for mib in sizes_mib:
        n = int(mib * 2**20 // 8)
        # reps inside one timing so that small arrays are timed over ≥ ~20 ms
        inner = max(1, int(2**27 // n))
        a = np.zeros(n)
        b = np.full(n, 1.0)
        c = np.full(n, 2.0)
        s = 3.0
        triad(a, b, c, s)  # compile + first touch
        best_nb = best_np = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            for _ in range(inner):
                triad(a, b, c, s)
            best_nb = min(best_nb, (time.perf_counter() - t0) / inner)
        if threads == 1:
            for _ in range(repeat):
                t0 = time.perf_counter()
                for _ in range(inner):
                    np.multiply(c, s, out=a)
                    np.add(a, b, out=a)
                best_np = min(best_np, (time.perf_counter() - t0) / inner)
        assert a[0] == 7.0 and a[-1] == 7.0
        row = {"array_MiB": mib, "n": n, "numba_threads": threads,
               "numba_triad_GBps": 24 * n / best_nb / 1e9, "numba_triad_s": best_nb}
        if threads == 1:
            row.update({"numpy_triad_GBps": 24 * n / best_np / 1e9, "numpy_triad_s": best_np})
        rows.append(row)
        del a, b, c
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes-mib", default="4,32,128,512,1024")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--repeat", type=int, default=10)
    ap.add_argument("--json")
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)
    a = ap.parse_args()
    sizes = [float(x) for x in a.sizes_mib.split(",")]
    if a.one is not None:
        print(json.dumps(measure(sizes, a.repeat, a.one)))
        return
    out = {"date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "load_before": os.getloadavg(),
           "command": " ".join([".venv/bin/python", "benchmarks/stream.py"] + sys.argv[1:]), "rows": []}
    for t in [int(x) for x in a.threads.split(",")]:
        env = dict(os.environ, NUMBA_NUM_THREADS=str(t), OMP_NUM_THREADS=str(t), OPENBLAS_NUM_THREADS=str(t))
        p = subprocess.run([sys.executable, __file__, "--sizes-mib", a.sizes_mib, "--repeat", str(a.repeat),
                            "--one", str(t)], capture_output=True, text=True, env=env, check=True)
        for r in json.loads(p.stdout.strip().splitlines()[-1]):
            out["rows"].append(r)
            extra = f"  numpy {r['numpy_triad_GBps']:6.1f} GB/s" if "numpy_triad_GBps" in r else ""
            print(f"{r['array_MiB']:7.0f} MiB/array  numba {t} thr {r['numba_triad_GBps']:6.1f} GB/s{extra}", flush=True)
    out["load_after"] = os.getloadavg()
    big = max(sizes)
    out["dram"] = {f"numba_{t}": r["numba_triad_GBps"] for r in out["rows"] if r["array_MiB"] == big
                   for t in [r["numba_threads"]]}
    out["dram"].update({"numpy_1": r["numpy_triad_GBps"] for r in out["rows"]
                        if r["array_MiB"] == big and "numpy_triad_GBps" in r})
    print("largest size (DRAM):", out["dram"], " load", out["load_before"], "->", out["load_after"])
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
