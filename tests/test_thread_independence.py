"""A run's bits do not depend on the thread settings of BLAS, OpenMP or Numba (csl_fem.threads, docs/solver.md).

The serial tension-prism smoke scene (lattice only, platen-driven, rate from the elastic analysis: SuperLU's
dense kernels, the energy records' dot products) is run in fresh processes with the thread variables unset, all
1 and all 2; its records (history.csv, curves.csv) and peaks must be the same bits. With a threaded BLAS
(OpenBLAS, which scripts/setup.sh installs) and no limit, ``OPENBLAS_NUM_THREADS=1`` and ``=2`` give peaks that
differ in the 13th digit.
"""
import hashlib
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


def _env(n):
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARS}
    if n is not None:
        env.update({k: str(n) for k in THREAD_VARS})
    return env


def _run(n, tmp):
    out = tmp / f"threads_{n}"
    cmd = [sys.executable, "-m", "csl_fem.cli", "run", str(ROOT / "examples/paper/tension_prism.toml"), "--smoke",
           "--out", str(out)]
    p = subprocess.run(cmd, capture_output=True, text=True, env=_env(n), timeout=900, cwd=str(tmp))
    assert p.returncode == 0, f"threads={n}: rc {p.returncode}\n{p.stdout[-2000:]}\n{p.stderr[-3000:]}"
    s = json.loads((out / "summary.json").read_text())
    digest = {f: hashlib.sha256((out / f).read_bytes()).hexdigest() for f in ("history.csv", "curves.csv")}
    return {"peaks": {k: (v["value"], v["index"]) for k, v in s["peaks"].items()}, "dt": s["dt_s"],
            "rate": s["rate"], "n_steps": s["n_steps"], "energy_balance_error": s["energy_balance_error"], **digest}


def test_blas_is_limited_to_one_thread_and_the_limit_is_restored_on_entry():
    from threadpoolctl import threadpool_limits

    from csl_fem.threads import blas_threads, one_blas_thread
    assert all(n == 1 for n in blas_threads().values()), blas_threads()

    @one_blas_thread
    def inside():
        return blas_threads()

    with threadpool_limits(limits=2, user_api="blas"):          # e.g. a user's script raised it again
        assert all(n == 1 for n in inside().values())
        if blas_threads():                                       # a BLAS with a thread pool (OpenBLAS, MKL, BLIS)
            assert set(blas_threads().values()) == {2}, "the decorator must restore the caller's setting"


def test_serial_smoke_run_is_bit_identical_whatever_the_thread_variables(tmp_path):
    with ThreadPoolExecutor(max_workers=2) as ex:
        res = dict(zip((None, 1, 2), ex.map(lambda n: _run(n, tmp_path), (None, 1, 2))))
    ref = res[None]
    for n in (1, 2):
        assert res[n] == ref, f"thread variables = {n} differ from the default environment:\n{res[n]}\n{ref}"


def test_the_fe_product_is_the_same_bits_for_any_block_of_rows():
    """The condensed FE product (csl_fem.fe.providers.base.row_dots): a row's value does not depend on which rows
    are computed with it (an MPI rank's block) nor on the thread count; it equals A @ x to round-off."""
    import numba
    import numpy as np

    from csl_fem.fe.providers.base import _row_dots_parallel, _row_dots_serial, row_dots
    rng = np.random.default_rng(3)
    A, x = rng.standard_normal((1003, 1201)), rng.standard_normal(1201)
    full = row_dots(A, x, np.zeros(1003))
    assert np.allclose(full, A @ x, rtol=1e-12, atol=1e-12 * np.abs(A @ x).max())
    for lo, hi in ((0, 1003), (1, 1003), (5, 17), (998, 1003), (333, 334)):
        for f in (_row_dots_serial, _row_dots_parallel):
            part = np.zeros(hi - lo)
            f(np.ascontiguousarray(A[lo:hi]), x, part)
            assert np.array_equal(part, full[lo:hi]), (lo, hi, f)
    n0 = numba.get_num_threads()
    out1 = np.zeros(1003)
    numba.set_num_threads(1)
    try:
        _row_dots_parallel(A, x, out1)
    finally:
        numba.set_num_threads(n0)
    assert np.array_equal(out1, full)


def test_a_long_native_call_is_interrupted_within_a_second():
    """A solve that releases the GIL (SuperLU, here time.sleep) runs in a worker: Ctrl-C / SIGTERM reach the main
    thread at once (they used to wait for the end of a minutes-long elastic analysis); the worker is reported as
    abandoned so the command line can end with os._exit. Run in a fresh process: signals go to its main thread."""
    code = """
import os, signal, threading, time
from csl_fem.threads import abandoned, interruptible
signal.signal(signal.SIGINT, signal.default_int_handler)   # a background job inherits SIGINT ignored
assert interruptible(sum, [1, 2, 3]) == 6 and not abandoned()
try:
    interruptible(lambda: 1 / 0)
    raise SystemExit("no ZeroDivisionError")
except ZeroDivisionError:
    pass
threading.Timer(0.3, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
t0 = time.perf_counter()
try:
    interruptible(time.sleep, 3.0)
    raise SystemExit("not interrupted")
except KeyboardInterrupt:
    pass
print("interrupted after", time.perf_counter() - t0, "abandoned", abandoned())
time.sleep(3.0)
print("later abandoned", abandoned())
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stdout + p.stderr
    words = p.stdout.split()
    assert float(words[2]) < 1.5 and words[4] == "True" and words[-1] == "False", p.stdout
