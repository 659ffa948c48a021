"""Shared helpers of the problem scripts (problems/*.py). Units: N, mm, s, tonne (stress MPa).

Only thin glue around the library (csl_fem): specimen + model construction, platen boundary conditions,
peak / area-under-curve post-processing, affine (Voigt) elastic estimate, statistics over seeds, CSV/PNG/JSON
writers. Nothing here changes the model.
"""
from __future__ import annotations

import csv
import math
import os
import platform
import shlex
import subprocess
import sys
import time

import numpy as np

from csl_fem.geometry.mesostructure import GenerationOptions, generate
from csl_fem.io import atomic
from csl_fem.io.results import peak_status
from csl_fem.lattice.material import P_E, CSLMaterial
from csl_fem.lattice.model import build_model
from csl_fem.solver.bcs import Fixed, Platen

#: Wave speed of the matrix √(E_m/ρ) (mm/s) for the Section 6 material: the time unit of the loading rates.
def wave_speed(material: CSLMaterial, mass_scale: float = 1.0) -> float:
    return math.sqrt(material.E_m / (material.density * mass_scale))


def build(shape, seed: int, material: CSLMaterial, mass_scale: float = 1.0, confinement: bool = True):
    """(meso, model, build_seconds) of ``shape`` for ``seed`` (paper Section 6 mix)."""
    t0 = time.perf_counter()
    meso = generate(shape, options=GenerationOptions(seed=int(seed)))
    model = build_model(meso, material, mass_scale=mass_scale, use_confinement=confinement)
    return meso, model, time.perf_counter() - t0


def pin_rigid_modes(model, nodes, axis, name="pin"):
    """Supports that remove the in-plane rigid motions of a platen face whose lateral DOFs are free.

    One node near the centroid of ``nodes`` is held in both in-plane directions, a second node far from it
    (along the first in-plane axis) in the second in-plane direction: no in-plane translation and no rotation
    about ``axis``, otherwise statically determinate (does not restrain the lateral expansion).
    """
    b, c = (axis + 1) % 3, (axis + 2) % 3
    x = model.x[nodes]
    ctr = x.mean(axis=0)
    i0 = int(nodes[np.argmin(np.hypot(x[:, b] - ctr[b], x[:, c] - ctr[c]))])
    # far along b, near the centre line in c
    score = -(x[:, b] - ctr[b]) + 2.0 * np.abs(x[:, c] - ctr[c])
    i1 = int(nodes[np.argmin(score)])
    return [Fixed([i0], (b, c), name=f"{name}0"), Fixed([i1], (c,), name=f"{name}1")]


def platen_pair(model, bottom, top, axis, history_top, lateral="fixed", rotation="locked", mu=None):
    """A fixed bottom platen and a displacement-controlled top platen (+ rigid-mode pins if frictionless);
    lateral="friction" with the Coulomb coefficient ``mu``."""
    bcs = [Platen.displacement(bottom, axis, 0.0, lateral=lateral, rotation=rotation, name="bot", mu=mu),
           Platen.displacement(top, axis, history_top, lateral=lateral, rotation=rotation, name="top", mu=mu)]
    if lateral == "free":
        bcs += pin_rigid_modes(model, bottom, axis)
    return bcs


# ------------------------------------------------------------------------------------------------
# post-processing
# ------------------------------------------------------------------------------------------------
def platen_curve(hist):
    """(δ, F): relative platen displacement top − bottom (mm) and the mean of the two platen forces (N),
    both positive in the direction the top platen moves (tension for δ > 0)."""
    d = np.asarray(hist["top_disp"], float) - np.asarray(hist["bot_disp"], float)
    F = 0.5 * (np.asarray(hist["top_force"], float) - np.asarray(hist["bot_force"], float))
    # the t = 0 record holds the reaction impulse that starts the platen from rest (eq. 15 at n = 0,
    # b = Δt/2: R = 2 M δ̇/Δt), not a static force; at δ = 0 the static force is 0.
    if len(F) and d[0] == 0.0:
        F[0] = 0.0
    return d, F


def peak(d, F, sign=1.0):
    """Index, force and displacement of the peak of sign·F (ignores the first record, t = 0)."""
    f = sign * np.asarray(F)
    k = 1 + int(np.argmax(f[1:]))
    return k, float(f[k]), float(sign * d[k])


def work_until_drop(d, F, frac=0.02, sign=1.0):
    """∫F dδ (N·mm) up to the first point after the peak where the force is below ``frac`` × peak and stays
    below it for the rest of the record; returns (work, δ_end, reached, F_end/F_peak).

    The trapezoidal rule on the recorded curve; if the force never drops below the threshold the whole record
    is integrated and ``reached`` is False.
    """
    f = sign * np.asarray(F, float)
    x = sign * np.asarray(d, float)
    k, fp, _ = peak(x, f)
    above = np.nonzero(f[k:] > frac * fp)[0]
    last_above = k + int(above[-1]) if len(above) else k
    reached = last_above + 1 < len(f)
    j = min(last_above + 1, len(f) - 1)
    w = float(np.trapz(f[:j + 1], x[:j + 1]))
    return w, float(x[j]), bool(reached), float(f[-1] / fp)


def affine_elastic(model, volume):
    """Affine (Voigt, uniform strain, no rotations) elastic estimate of the lattice: (E_x, E_y, E_z) MPa and ν.

    Under a uniform strain tensor ε every strut gets ε_N = nᵀεn, ε_L = lᵀεn, ε_M = mᵀεn (the jump at C of
    eqs. 3–6 is ε ℓ n), so C = (1/V) Σ A_p ℓ E (b_N b_Nᵀ + α (b_L b_Lᵀ + b_M b_Mᵀ)) in Voigt notation.
    It is an upper bound of the relaxed lattice stiffness (the rotations and non-affine translations can
    only lower the energy); for a statistically isotropic lattice ν_affine = (1 − α)/(4 + α).
    """
    n = model.frame[:, 0:3]
    l = model.frame[:, 3:6]
    m = model.frame[:, 6:9]

    def b(a, c):
        return np.stack([a[:, 0] * c[:, 0], a[:, 1] * c[:, 1], a[:, 2] * c[:, 2],
                         0.5 * (a[:, 0] * c[:, 1] + a[:, 1] * c[:, 0]),
                         0.5 * (a[:, 0] * c[:, 2] + a[:, 2] * c[:, 0]),
                         0.5 * (a[:, 1] * c[:, 2] + a[:, 2] * c[:, 1])], axis=1)

    w = model.area * model.length * model.P[:, P_E]
    al = model.material.alpha
    C = np.zeros((6, 6))
    for bb, f in ((b(n, n), 1.0), (b(l, n), al), (b(m, n), al)):
        C += f * np.einsum("s,si,sj->ij", w, bb, bb)
    C /= volume
    S = np.linalg.inv(C)
    E = 1.0 / np.diag(S)[:3]
    nu = float(np.mean([-S[0, 1] / S[0, 0], -S[0, 2] / S[2, 2], -S[1, 2] / S[1, 1]]))
    return E, nu


def affine_fit(x, u):
    """Least-squares affine fit u ≈ u_0 + G x over the given nodes; returns the symmetric strain sym(G) (3×3)."""
    X = np.c_[x, np.ones(len(x))]
    coef, *_ = np.linalg.lstsq(X, u, rcond=None)
    G = coef[:3].T
    return 0.5 * (G + G.T)


# ------------------------------------------------------------------------------------------------
# statistics, files
# ------------------------------------------------------------------------------------------------
def stats(values):
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], float)
    if len(v) == 0:
        return None, None
    return float(v.mean()), (float(v.std(ddof=1)) if len(v) > 1 else 0.0)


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


#: a peak counts as reached once the load has dropped by this fraction after it (issue 13)
PEAK_DROP = 0.10


def peak_flags(F, sign=1.0, drop=None):
    """``peak_reached`` (the load sign·F dropped by ``drop`` = PEAK_DROP after its maximum), the drop after the
    peak and ``peak_is_last_point`` (csl_fem.io.results.peak_status), for the per-seed summaries."""
    st = peak_status(F, PEAK_DROP if drop is None else drop, sign=sign)
    return {"peak_reached": st["peak_reached"], "peak_drop_fraction": st["drop_fraction"],
            "drop_after_peak": st["drop_after_peak"], "peak_is_last_point": st["peak_is_last_point"]}
