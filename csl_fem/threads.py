"""Threads of a csl-fem process: one BLAS thread while it computes (results that do not depend on the machine's
thread settings), and long native solves in a worker thread so that signals end a run at once (:func:`interruptible`).

A threaded BLAS (OpenBLAS, MKL, BLIS) splits a dot product, a matrix product or a sparse direct solver's dense
blocks over its threads and adds the partial sums in an order that depends on how many threads it uses. On the
paths of a run that happens in

* the elastic analysis that derives the loading rate (``scipy.sparse.linalg.spsolve``: SuperLU's dense kernels),
* the static condensation of the FE regions (MUMPS's frontal matrices),
* the small platen systems and moments (the records' energy sums and the condensed FE product are summed in a
  fixed order by csl-fem's own kernels, ``integrator.dot`` and ``row_dots``, whatever the BLAS),

so without a limit, ``OPENBLAS_NUM_THREADS=1`` and ``=2`` give results that differ in the last bits, and a run
under ``mpirun`` (whose ranks use one BLAS thread each) or a resume in another environment does not reproduce the
serial bits. csl-fem therefore limits every BLAS it finds loaded to **one thread**:

* for the whole process when ``csl_fem`` is imported (:func:`pin_blas`, called by ``csl_fem/__init__.py``), and
* again on entry to each computation (:func:`one_blas_thread`, a decorator on ``scene.run``, the solvers and the
  calibration), which also catches a BLAS library loaded after the import.

The lattice kernels (Numba) are race-free gathers (every output is written by one thread, in a fixed order), so
their result does not depend on ``NUMBA_NUM_THREADS`` either; the MPI reductions are done in rank order. The cost
of one BLAS thread is small: no BLAS call is on the step itself (its dense FE product is ``row_dots``, as fast as
a one-thread ``dgemv``: docs/performance.md). OpenMP thread pools are left alone: Numba's ``omp`` threading layer,
where it is the one in use, runs the lattice kernels on such a pool.

Needs ``threadpoolctl`` (Debian's ``python3-threadpoolctl``, installed by ``scripts/setup.sh``); without it a
warning says that results may depend on the BLAS thread count.
"""
from __future__ import annotations

import functools
import threading
import warnings

_missing_warned = False


def _controller():
    global _missing_warned
    try:
        import threadpoolctl
    except ImportError:
        if not _missing_warned:
            _missing_warned = True
            warnings.warn("threadpoolctl is not installed (Debian: apt-get install python3-threadpoolctl): BLAS is "
                          "not limited to one thread, so results may differ in the last bits with the BLAS thread "
                          "count (OPENBLAS_NUM_THREADS, OMP_NUM_THREADS)", RuntimeWarning, stacklevel=3)
        return None
    return threadpoolctl


def pin_blas() -> None:
    """Limit every BLAS library loaded in this process to one thread, from now on (numpy's is loaded first)."""
    import numpy  # noqa: F401  - loads the BLAS numpy links, so the limit applies to it
    tc = _controller()
    if tc is not None:
        tc.threadpool_limits(limits=1, user_api="blas")


def blas_threads() -> dict:
    """{library file: number of threads} of every BLAS library loaded in this process (empty without
    threadpoolctl or when the BLAS has no thread pool, e.g. the reference BLAS)."""
    tc = _controller()
    if tc is None:
        return {}
    return {d["filepath"]: int(d["num_threads"]) for d in tc.threadpool_info() if d.get("user_api") == "blas"}


def one_blas_thread(fn):
    """Decorator: run ``fn`` with every BLAS loaded at the call limited to one thread (see the module docstring);
    nested calls are cheap (the limit is already in force)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        tc = _controller()
        if tc is None or all(n == 1 for n in blas_threads().values()):
            return fn(*args, **kwargs)
        with tc.threadpool_limits(limits=1, user_api="blas"):
            return fn(*args, **kwargs)
    return wrapper


_WORKER = "csl-fem worker"
_running = set()          # ids of the interruptible() calls whose worker has not returned yet


def abandoned() -> bool:
    """Whether an interrupted :func:`interruptible` call is still running in its worker thread (then the process
    should end with ``os._exit``: the interpreter's clean-up would free BLAS buffers the worker still uses)."""
    return bool(_running)      # (not Thread.is_alive(): a join interrupted by Ctrl-C can leave it False)


def interruptible(fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` in a worker thread while the main thread waits in short joins, so that Ctrl-C and
    SIGTERM — which Python delivers to the main thread between bytecodes — end the run within a fraction of a second
    even during a long native call that releases the GIL (SciPy's SuperLU factorisation of a large elastic analysis
    takes minutes). The same computation on the same data: the same bits. The worker inherits the caller's numpy
    floating-point error settings; it is a daemon thread, abandoned if the main thread is interrupted."""
    if threading.current_thread() is not threading.main_thread():
        return fn(*args, **kwargs)
    import numpy as np
    err = np.geterr()
    box = {}

    def work():
        try:
            with np.errstate(**err):
                box["value"] = fn(*args, **kwargs)
        except BaseException as e:  # noqa: BLE001 - handed to the caller unchanged
            box["error"] = e
        finally:
            _running.discard(id(box))

    _running.add(id(box))

    th = threading.Thread(target=work, daemon=True, name=f"{_WORKER} {getattr(fn, '__name__', 'call')}")
    th.start()
    while th.is_alive():
        th.join(0.1)
    if "error" in box:
        raise box["error"]
    return box["value"]
