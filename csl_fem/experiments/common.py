"""Shared helpers of the installed experiment command lines (was problems/_setup.py). Units: N, mm, s, tonne
(stress MPa).

Only thin glue around the library (csl_fem): CSV/JSON writers, the command line and environment records; the
specimen + model construction, platen boundary conditions, peak / area-under-curve post-processing, affine
(Voigt) elastic estimate and statistics over seeds are csl_fem.experiments.material_tests' (re-exported here).
Nothing here changes the model.
"""
from __future__ import annotations

import csv
import os
import platform
import shlex
import subprocess
import sys

import numpy as np

from csl_fem.io import atomic
# the model construction, platen and post-processing helpers live in the library (csl_fem.experiments);
# re-exported here for the problem scripts
from csl_fem.experiments.material_tests import (PEAK_DROP, affine_elastic, affine_fit, build,  # noqa: F401
                                                peak, peak_flags, pin_rigid_modes, platen_curve, platen_pair,
                                                stats, wave_speed, work_until_drop)

# ------------------------------------------------------------------------------------------------
# files
# ------------------------------------------------------------------------------------------------
def write_history_csv(path, hist, keys=None):
    """The history columns ``keys`` as a CSV, written atomically (csl_fem.io.atomic)."""
    keys = list(hist.keys()) if keys is None else [k for k in keys if k in hist]
    with atomic.atomic_open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(keys)
        for row in zip(*(np.asarray(hist[k]) for k in keys)):
            w.writerow([f"{float(v):.10g}" for v in row])


def git_revision():
    try:
        here = os.path.dirname(os.path.abspath(__file__))
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=here, capture_output=True, text=True,
                              timeout=10).stdout.strip() or None
    except Exception:  # noqa: BLE001 - informational only
        return None


def command_line(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    return ".venv/bin/python problems/" + os.path.basename(sys.argv[0] or "calibration.py") + " " + \
        " ".join(shlex.quote(a) for a in argv)


def environment():
    import numba
    return {"python": platform.python_version(), "numpy": np.__version__, "numba": numba.__version__,
            "machine": platform.machine(), "cpu_count": os.cpu_count(),
            "numba_threads": int(numba.get_num_threads()), "git": git_revision()}


def write_json(path, obj):
    """``obj`` as JSON (numpy scalars/arrays converted), written atomically (csl_fem.io.atomic)."""
    atomic.write_json(path, obj)


def peak_flags(F, sign=1.0, drop=None):
    """``peak_reached`` (the load sign·F dropped by ``drop`` = PEAK_DROP after its maximum), the drop after the
    peak and ``peak_is_last_point`` (csl_fem.io.results.peak_status), for the per-seed summaries."""
    st = peak_status(F, PEAK_DROP if drop is None else drop, sign=sign)
    return {"peak_reached": st["peak_reached"], "peak_drop_fraction": st["drop_fraction"],
            "drop_after_peak": st["drop_after_peak"], "peak_is_last_point": st["peak_is_last_point"]}
