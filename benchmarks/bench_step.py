"""Throughput of one FULL explicit step of the CSL lattice (issue: explicit step performance).

For each case (100 mm cube / 200 mm cube, Fuller mix 2–10 mm) and each Numba thread count (every pair in its own
process with NUMBA_NUM_THREADS set), in two states of the specimen:

* ``elastic``: a homogeneous uniaxial pre-strain ε_zz = ½ × the strain at which the first strut leaves its
  elastic domain (so every strut is loaded, none damaged), then tension between the two z platens at ε̇;
* ``damaged``: a pre-strain past peak chosen by bisection so that ~half the struts are on their softening
  branch (κ > 0; the exp/atan2/pow path of the law runs for them at every step), then the same tension;

it measures (best of ``--repeat``; the median is stored too):

1. ``ExplicitSolver.run`` over ``--steps`` steps (the full step: tet strains, strut strains, confinement, CSL law,
   forces, central-difference update, platen BCs and reactions, work of the reactions; energies every 100
   steps) — time per loop iteration = wall / (n_steps + 1), since run() evaluates forces n_steps + 1 times;
   the ForceEvaluator calls inside the run are timed in situ, the rest is the integrator/BC/energy glue;
2. the bare ``ForceEvaluator`` call, and its three kernels (tet_strains, strut_step, gather_forces) apart;
3. the plain-NumPy step of ``benchmarks/numpy_step.py`` (forces alone, and the full step loop), verified
   against the Numba code (forces, state, and the full step over ``--verify-steps`` steps);
4. a breakdown of the glue: the solver's integrator kernels, platen steps and energies timed on its own arrays,
   candidate replacements defined here (prange update, one-pass energies), and the NumPy statements the solver
   used before commit 529ff83 (for the record of that change) — the solver itself is not changed;
5. bytes touched per strut step (compulsory: every array the step reads/writes counted once; and as indexed:
   gathers counted per access) and bytes held per strut.

The parent process also runs ``benchmarks/stream.py`` (STREAM triad) and ``benchmarks/yade_peer.sh`` (Yade CPM,
-j1 and -j2) unless told not to, and writes everything to one JSON file.

Run:  .venv/bin/python benchmarks/bench_step.py --json benchmarks/results/step.json
      [--cases cube100,cube200] [--threads 1,2] [--steps 200] [--repeat 3] [--numpy-steps 20] [--no-yade]
      [--no-stream] [--no-numpy] [--states elastic,damaged] [--pair-yade K] [--cache-dir /tmp/csl_fem_bench]
      .venv/bin/python benchmarks/bench_step.py --merge a.json b.json --json benchmarks/results/step.json
      .venv/bin/python benchmarks/bench_step.py --markdown benchmarks/results/step.json   (table rows for the docs)
Units: N, mm, s, tonne.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

CASES = {
    "cube100": (100.0, "100 mm cube, Fuller sizes 2-10 mm (mix sizes=(2.0, 2.8, 4.0, 5.6, 8.0, 10.0), fractions=None)"),
    "cube200": (200.0, "200 mm cube, Fuller sizes 2-10 mm (same mix)"),
}
STRAIN_RATE = 0.1  # 1/s: platen speed = ε̇ L; Δε over 200 steps ≈ 4e-6, ~6 % of the elastic limit strain


# =============================================================================================== helpers
def _git_info():
    def g(*a):
        try:
            return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True).stdout.strip()
        except OSError:
            return ""
    return {"commit": g("rev-parse", "HEAD"),
            "dirty_files_benchmarked": [l[3:] for l in g("status", "--porcelain", "csl_fem").splitlines()]}


def _best(f, repeat, inner=1):
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(inner):
            f()
        ts.append((time.perf_counter() - t0) / inner)
    return min(ts), statistics.median(ts)


def load_meso(case, cache_dir):
    from csl_fem.geometry.mesostructure import GenerationOptions, Mesostructure, generate
    from csl_fem.geometry.shapes import Box
    from csl_fem.geometry.sieve import MixDesign
    # the file name carries the numbering version: a meso-structure cached before the Morton numbering
    # (csl_fem.geometry.ordering) is not reused
    path = os.path.join(cache_dir, f"{case}_seed1_morton.npz")
    if os.path.exists(path):
        return Mesostructure.load(path)
    L = CASES[case][0]
    meso = generate(Box((L, L, L)), MixDesign(sizes=(2.0, 2.8, 4.0, 5.6, 8.0, 10.0), fractions=None),
                    GenerationOptions(seed=1))
    os.makedirs(cache_dir, exist_ok=True)
    meso.save(path)
    return meso


# =============================================================================================== bytes
def bytes_accounting(model, fe, n_tet_pairs):
    """Bytes a full step must move, per strut, counted from the arrays the kernels read and write.

    compulsory: each array touched once per step (reads + writes, no write-allocate), the DRAM lower bound if no
    array stayed in cache between steps and every gather hit cache after the first touch.
    as_indexed: every load/store as the kernels issue it (gathers of U, tet_eps, traction, rel per access).
    The integrator part is the minimum a central-difference update needs (read F, V, U, mass, J⁻¹; write V, U).
    """
    from csl_fem.lattice.constitutive import NS
    ns, n, nt = model.n_struts, model.n_nodes, len(model.tets)
    i8 = model.st_idx.itemsize          # index arrays (int32 since the model keeps int32 indices)
    pb = model.P.shape[1] * 8           # the kernel's per-strut constants
    sb = NS * 8                         # constitutive state row
    k = {}
    gb = model.grads[0].size * 8        # ∇N_1..∇N_3 per tetrahedron (∇N_0 formed in the kernel)
    fb = model.frame_nl.shape[1] * 8    # n, l per strut (m = n × l formed in the kernel)
    lb = 8 if fe.lam.size else 0        # λ written only when the evaluator keeps it
    # tet_strains: tets, grads, U (translations: whole 48-byte rows are in the lines fetched), write tet_eps
    k["tet_strains"] = {"compulsory": nt * (4 * model.tets.itemsize + gb + 6 * 8) + n * 48,
                        "as_indexed": nt * (4 * model.tets.itemsize + gb + 6 * 8 + 4 * 3 * 8)}
    # strut_step: struts, rel, frame, inv_len, area, st_ptr, st_idx, tet_eps gathers, P, S r+w, traction w, lam w, U
    per_strut_direct = 2 * i8 + 48 + fb + 8 + 8 + model.st_ptr.itemsize + pb + 2 * sb + 24 + lb
    k["strut_step"] = {"compulsory": ns * per_strut_direct + n_tet_pairs * i8 + nt * 48 + n * 48,
                       "as_indexed": ns * (per_strut_direct + 2 * 6 * 8 + 8) + n_tet_pairs * (i8 + 6 * 8)}
    # gather_forces: ns_ptr, ns_idx, ns_side, traction + rel (gathered), write F
    pi = model.ns_ptr.itemsize
    k["gather_forces"] = {"compulsory": (n + 1) * pi + 2 * ns * (i8 + 1) + ns * (24 + 48) + n * 48,
                          "as_indexed": (n + 1) * pi + 2 * ns * (i8 + 1 + 24 + 24) + n * 48}
    # integrator: read F, V, U, mass, Jinv; write V, U
    k["integrator_min"] = {"compulsory": n * (48 + 48 + 48 + 8 + 72 + 48 + 48),
                           "as_indexed": n * (48 + 48 + 48 + 8 + 72 + 48 + 48)}
    tot_c = sum(v["compulsory"] for v in k.values())
    tot_i = sum(v["as_indexed"] for v in k.values())
    return {"per_kernel_bytes": k, "compulsory_bytes_per_step": tot_c, "as_indexed_bytes_per_step": tot_i,
            "compulsory_bytes_per_strut_step": tot_c / ns, "as_indexed_bytes_per_strut_step": tot_i / ns,
            "force_only_compulsory_bytes_per_strut_step": (tot_c - k["integrator_min"]["compulsory"]) / ns}


def bytes_held(model, fe, solver_arrays):
    """Bytes held per strut: the LatticeModel's own arrays, the ForceEvaluator buffers, the solver state, and the
    Mesostructure the model keeps a reference to. 'changes_per_step' = what a step overwrites."""
    import numpy as np
    from dataclasses import fields
    ns = model.n_struts
    own = {f.name: getattr(model, f.name).nbytes for f in fields(model)
           if isinstance(getattr(model, f.name), np.ndarray)}
    meso = {f.name: getattr(model.meso, f.name).nbytes for f in fields(model.meso)
            if isinstance(getattr(model.meso, f.name), np.ndarray)}
    buf = {"tet_eps": fe.tet_eps.nbytes, "traction": fe.traction.nbytes, "lam": fe.lam.nbytes, "F": fe.F.nbytes}
    sol = dict(solver_arrays)
    changes = {"S": sol["S"], "U": sol["U"], "V": sol["V"], **buf, "run_temporaries": sol["run_temporaries"]}
    used = ["struts", "rel", "frame_nl", "inv_len", "area", "P", "tets", "grads", "st_ptr", "st_idx", "ns_ptr",
            "ns_idx", "ns_side", "mass", "inertia_inv", "inertia"]
    step_const = sum(own[k] for k in used)
    per = lambda d: sum(d.values()) / ns  # noqa: E731
    return {"model_own_bytes_per_strut": per(own), "model_own": own,
            "model_arrays_used_by_step_bytes_per_strut": step_const / ns,
            "evaluator_buffers_bytes_per_strut": per(buf), "solver_state_bytes_per_strut": per(sol),
            "mesostructure_bytes_per_strut": per(meso),
            "total_held_bytes_per_strut": per(own) + per(buf) + per(sol) + per(meso),
            "total_without_mesostructure_bytes_per_strut": per(own) + per(buf) + per(sol),
            "changes_per_step_bytes_per_strut": per(changes),
            "state_S_bytes_per_strut": sol["S"] / ns}


# =============================================================================================== glue breakdown
def _glue_kernels():
    import numba

    @numba.njit(parallel=True, cache=True, nogil=True)
    def free_update_par(V, Vn, F, Fext, mass, Jinv, a, b):
        """csl_fem.solver.integrator.free_update with prange (same arithmetic), to measure what a parallel
        free-DOF update would give on 2 threads."""
        for i in numba.prange(V.shape[0]):
            im = b / mass[i]
            for d in range(3):
                Vn[i, d] = a * V[i, d] + im * (Fext[i, d] - F[i, d])
            r0 = Fext[i, 3] - F[i, 3]
            r1 = Fext[i, 4] - F[i, 4]
            r2 = Fext[i, 5] - F[i, 5]
            for d in range(3):
                Vn[i, 3 + d] = a * V[i, 3 + d] + b * (Jinv[i, d, 0] * r0 + Jinv[i, d, 1] * r1 + Jinv[i, d, 2] * r2)

    @numba.njit(parallel=True, cache=True, nogil=True)
    def advance_par(U, Vn, dt, dU):
        for i in numba.prange(U.shape[0]):
            for d in range(6):
                x = dt * Vn[i, d]
                dU[i, d] = x
                U[i, d] += x

    @numba.njit(cache=True, nogil=True)
    def energies_one_pass(vol, S, inv_e, alpha):
        """W_N, W_T, D_N, D_T in one pass over the compact state rows (columns of constitutive.py: ε_N, ε_L, ε_M,
        σ, κ, W_N, W_T; D = W − recoverable energy, recomputed as constitutive.state_fields does)."""
        wn = wt = dn = dtt = 0.0
        for s in range(S.shape[0]):
            v = vol[s]
            eN, eL, eM, sig = S[s, 0], S[s, 1], S[s, 2], S[s, 3]
            e = math.sqrt(eN * eN + alpha * (eL * eL + eM * eM))
            fac = sig * (1.0 / e) if e > 1e-150 else 0.0
            sN, sL, sM = fac * eN, fac * alpha * eL, fac * alpha * eM
            wn += v * S[s, 5]
            wt += v * S[s, 6]
            dn += v * (S[s, 5] - 0.5 * sN * sN * inv_e[s])
            dtt += v * (S[s, 6] - 0.5 * (sL * sL + sM * sM) * inv_e[s] / alpha)
        return wn, wt, dn, dtt

    return free_update_par, advance_par, energies_one_pass


def glue_breakdown(sol, F, repeat):
    """Seconds per call (best of ``repeat`` × 20) of the pieces of ExplicitSolver.run outside ForceEvaluator, on the
    solver's own arrays: the current kernels of csl_fem.solver.integrator, the platen steps, the energies (every
    ``output_every`` steps), and candidate replacements defined above. Also the NumPy statements the solver used
    before commit 529ff83 ('legacy', re-created here) for the record of what that change gained."""
    import numpy as np
    from csl_fem.lattice.constitutive import S_WN, S_WT, state_fields
    m = sol.m
    n = m.n_nodes
    mass, Jinv = m.mass, m.inertia_inv
    Jdiag = np.einsum("nii->ni", m.inertia)
    Mdof = np.concatenate([np.repeat(mass[:, None], 3, axis=1), Jdiag], axis=1)
    Fext = np.zeros((n, 6))
    R = np.zeros((n, 6))
    Vn = np.zeros((n, 6))
    acc = np.zeros((n, 6))
    dU = np.zeros((n, 6))
    dU_prev = np.zeros((n, 6))
    V = sol.V.copy() + 1e-3
    U = sol.U.copy()
    con = sol.constrained
    con_idx = np.flatnonzero(con)
    Mdof_con = np.ascontiguousarray(Mdof.ravel()[con_idx])
    load_idx = np.zeros(0, dtype=np.int64)
    a, b, dt = 1.0, sol.dt, sol.dt
    inner = 20
    cur, cand, legacy = {}, {}, {}

    def T(d, name, f):
        f()
        d[name] = _best(f, repeat, inner)[0]

    def plat():
        for ps in sol.platens:
            sol._platen_step(ps, 0.0, F, Fext, a, b, Vn, R)
    try:
        from csl_fem.solver import integrator as integ
        T(cur, "integrator.free_update (serial)", lambda: integ.free_update(V, Vn, F, Fext, mass, Jinv, a, b))
        T(cur, "fixed DOFs (flat index)", lambda: Vn.ravel().__setitem__(con_idx, 0.0))
        T(cur, "platen steps (2 platens, NumPy)", plat)
        T(cur, "integrator.reactions", lambda: integ.reactions(con_idx, Mdof_con, Vn, V, F, Fext, a, b, R))
        T(cur, "integrator.dot_at x4 (work)", lambda: (integ.dot_at(con_idx, R, dU_prev), integ.dot_at(load_idx, Fext, dU_prev),
                                                      integ.dot_at(con_idx, R, dU), integ.dot_at(load_idx, Fext, dU)))
        T(cur, "integrator.advance (serial)", lambda: integ.advance(U, Vn, dt, dU))
        cur["sum_per_step"] = sum(cur.values())
        T(cur, "_energies + mean_kinetic (every output_every steps)",
          lambda: (sol._energies(V, Vn), integ.mean_kinetic(V, Vn, mass, m.inertia)))
        cur["energies_per_step_at_output_every"] = cur["_energies + mean_kinetic (every output_every steps)"] / sol.output_every
        fpar, apar, e1 = _glue_kernels()
        T(cand, "free_update with prange", lambda: fpar(V, Vn, F, Fext, mass, Jinv, a, b))
        T(cand, "advance with prange", lambda: apar(U, Vn, dt, dU))
        T(cand, "W_N, W_T, D_N, D_T in one pass (numba)", lambda: e1(m.volume, sol.S, np.ascontiguousarray(m.P[:, 1]), m.material.alpha))
        T(cand, "W_N, W_T, D_N, D_T as in _energies (4 strided vol @ S[:, c])",
          lambda: [float(m.volume @ v) for v in (sol.S[:, S_WN], sol.S[:, S_WT],
                                                   *(lambda f: (f["DN"], f["DT"]))(state_fields(sol.S, m.P, m.g)))])
    except ImportError:
        cur["error"] = "csl_fem.solver.integrator not found (solver before 529ff83)"

    # legacy NumPy statements (explicit.py before 529ff83), same arrays
    T(legacy, "out[:] = 0 (external)", lambda: Fext.__setitem__(slice(None), 0.0))
    T(legacy, "_reset", lambda: np.subtract(Fext, F, out=acc))
    def div():
        np.subtract(Fext, F, out=acc)
        acc[:, :3] /= mass[:, None]
    T(legacy, "np.subtract + acc[:, :3] /= mass", div)
    def ein():
        np.subtract(Fext, F, out=acc)
        acc[:, 3:] = np.einsum("nij,nj->ni", Jinv, acc[:, 3:])
    T(legacy, "einsum Jinv (n,3,3) x acc", ein)
    legacy["einsum Jinv (n,3,3) x acc"] -= legacy.pop("_reset")   # the subtract is counted in the line above
    T(legacy, "Vn = a V; Vn += b*acc", lambda: (np.multiply(V, a, out=Vn), Vn.__iadd__(b * acc)))
    T(legacy, "R[:] = 0", lambda: R.__setitem__(slice(None), 0.0))
    def rcon():
        R[con] = (Mdof[con] * (Vn[con] - a * V[con]) / b - Fext[con] + F[con])
    T(legacy, "R[con] = ... (boolean masks on (n,6))", rcon)
    T(legacy, "f = Fext + R; vdot(f, dU_prev)", lambda: float(np.vdot(Fext + R, dU_prev)))
    def du():
        d = dt * Vn
        float(np.vdot(Fext + R, d))
        U.__iadd__(d)
    T(legacy, "dU = dt*Vn; vdot; U += dU", du)
    T(legacy, "platen steps (2 platens, NumPy)", plat)
    legacy["sum_per_step"] = sum(legacy.values())
    return {"current_s": cur, "candidates_s": cand, "legacy_numpy_glue_s": legacy}


# =============================================================================================== locality
def _morton(p, bits=10):
    import numpy as np
    q = ((p - p.min(0)) / (np.ptp(p, 0) + 1e-12) * (2**bits - 1)).astype(np.uint64)
    k = np.zeros(len(p), np.uint64)
    for b in range(bits):
        for a in range(3):
            k |= ((q[:, a] >> np.uint64(b)) & np.uint64(1)) << np.uint64(3 * b + a)
    return k


def locality_experiment(model, fe, U, S, repeat):
    """The three force kernels on the model's own numbering and on a Morton (Z-curve) renumbering of the struts
    (by mid-point) and of the tetrahedra (by centroid); nodes keep their numbering. The renumbered run must give the
    permuted result bit for bit. Seconds per call, best of max(repeat, 11) calls each, interleaved."""
    import numpy as np
    from csl_fem.lattice import kinematics as kin
    m = model
    to = np.argsort(_morton(m.x[m.tets].mean(axis=1)), kind="stable")
    new_t = np.empty_like(to)
    new_t[to] = np.arange(len(to))
    so = np.argsort(_morton(0.5 * (m.x[m.struts[:, 0]] + m.x[m.struts[:, 1]])), kind="stable")
    new_s = np.empty_like(so)
    new_s[so] = np.arange(len(so))
    cnt = np.diff(m.st_ptr)
    st_ptr2 = np.zeros(len(so) + 1, np.int64)
    st_ptr2[1:] = np.cumsum(cnt[so])
    rows = np.repeat(so, cnt[so])
    pos = np.arange(st_ptr2[-1]) - np.repeat(st_ptr2[:-1], cnt[so])
    st_idx2 = np.ascontiguousarray(new_t[m.st_idx[m.st_ptr[rows] + pos]])
    P = lambda a: np.ascontiguousarray(a[so])  # noqa: E731
    struts2, rel2, frame2, il2, area2, P2 = P(m.struts), P(m.rel), P(m.frame_nl), P(m.inv_len), P(m.area), P(m.P)
    tets2, grads2 = np.ascontiguousarray(m.tets[to]), np.ascontiguousarray(m.grads[to])
    ns_idx2 = np.ascontiguousarray(new_s[m.ns_idx])
    ns = m.n_struts
    te1, te2 = np.zeros_like(fe.tet_eps), np.zeros_like(fe.tet_eps)
    tr1, tr2 = np.zeros((ns, 3)), np.zeros((ns, 3))
    l1, l2 = np.zeros(ns), np.zeros(ns)
    F1, F2 = np.zeros_like(fe.F), np.zeros_like(fe.F)
    S1, S2 = S.copy(), np.ascontiguousarray(S[so])
    k = {
        "tet_strains": (lambda: kin.tet_strains(U, m.tets, m.grads, te1), lambda: kin.tet_strains(U, tets2, grads2, te2)),
        "strut_step": (lambda: kin.strut_step(U, m.struts, m.rel, m.frame_nl, m.inv_len, m.area, te1, m.st_ptr, m.st_idx,
                                              m.P, m.g, S1, True, tr1, l1),
                       lambda: kin.strut_step(U, struts2, rel2, frame2, il2, area2, te2, st_ptr2, st_idx2, P2, m.g, S2,
                                              True, tr2, l2)),
        "gather_forces": (lambda: kin.gather_forces(tr1, m.rel, m.ns_ptr, m.ns_idx, m.ns_side, F1),
                          lambda: kin.gather_forces(tr2, rel2, m.ns_ptr, ns_idx2, m.ns_side, F2)),
    }
    for a, b in k.values():
        a()
        b()
    same = bool(np.array_equal(tr1[so], tr2) and np.array_equal(l1[so], l2) and np.array_equal(S1[so], S2)
                and np.allclose(F1, F2, rtol=1e-13, atol=1e-13 * np.abs(F1).max()))
    r = max(repeat, 11)
    out = {"permuted_result_identical": same}
    for name, (a, b) in k.items():
        ta, tb = [], []
        for _ in range(r):
            ta.append(_best(a, 1)[0])
            tb.append(_best(b, 1)[0])
        out[name] = {"original_s": min(ta), "morton_s": min(tb)}
    out["sum_original_s"] = sum(v["original_s"] for v in out.values() if isinstance(v, dict))
    out["sum_morton_s"] = sum(v["morton_s"] for v in out.values() if isinstance(v, dict) and "morton_s" in v)
    return out


# =============================================================================================== worker
class _TimedFE:
    def __init__(self, fe):
        self.fe = fe
        self.t = 0.0
        self.calls = 0

    def __call__(self, U, S):
        t0 = time.perf_counter()
        F = self.fe(U, S)
        self.t += time.perf_counter() - t0
        self.calls += 1
        return F

    def __getattr__(self, k):
        return getattr(self.fe, k)


def worker(case, threads, steps, repeat, numpy_steps, verify_steps, cache_dir, numpy=True,
           only_states=("elastic", "damaged")):
    import numba
    import numpy as np
    import numpy_step as nps        # benchmarks/numpy_step.py, beside this script
    from csl_fem.lattice import kinematics as kin
    from csl_fem.lattice.constitutive import S_KAP
    from csl_fem.lattice.model import ForceEvaluator, build_model
    from csl_fem.solver.bcs import Platen
    from csl_fem.solver.explicit import ExplicitSolver
    from csl_fem.solver.loading import PiecewiseLinear

    numba.set_num_threads(threads)
    out = {"case": case, "description": CASES[case][1], "threads": threads, "numba_threads": numba.get_num_threads(),
           "load_start": os.getloadavg()}
    t0 = time.perf_counter()
    meso = load_meso(case, cache_dir)
    model = build_model(meso)
    model_nc = build_model(meso, use_confinement=False)
    out["setup_s"] = time.perf_counter() - t0
    ns, n = model.n_struts, model.n_nodes
    out.update(n_struts=ns, n_nodes=n, n_tets=len(model.tets), n_strut_tet_pairs=int(len(model.st_idx)))
    fe = ForceEvaluator(model)
    z = model.x[:, 2]
    L = float(z.max() - z.min())
    bottom, top = meso.nodes_on("z0"), meso.nodes_on("z1")
    dt = 0.9 * model.critical_time_step()
    out.update(dt_s=dt, strain_rate_per_s=STRAIN_RATE, L_mm=L)

    def prestrained(eps):
        U = np.zeros((n, 6))
        U[:, 2] = eps * (z - z.min())
        S = model.new_state()
        fe(U, S)
        return U, S, float(np.mean(S[:, S_KAP] > 0))

    # strain of the first damaged strut, and the one that damages half of them (bisection on the fraction)
    lo, hi = 0.0, 1e-2
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        (lo, hi) = (lo, mid) if prestrained(mid)[2] > 0 else (mid, hi)
    eps_first = hi
    lo, hi = eps_first, 1e-1
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        (lo, hi) = (lo, mid) if prestrained(mid)[2] >= 0.5 else (mid, hi)
    states = {"elastic": 0.5 * eps_first, "damaged": hi}
    out["prestrain"] = {"eps_first_damage": eps_first, **states}

    def make_solver(U0, S0, nsteps):
        T = nsteps * dt
        v = STRAIN_RATE * L
        bcs = [Platen.displacement(bottom, 2, 0.0, name="bottom"),
               Platen.displacement(top, 2, PiecewiseLinear((0.0, 2 * T), (0.0, 2 * v * T)), name="top")]
        # blowup_tol = inf: the pre-strain energy is not in the balance (E0 counts kinetic energy only)
        sol = ExplicitSolver(model, bcs, t_end=T, dt=dt, output_every=100, blowup_tol=np.inf)
        sol.U[:] = U0
        sol.S[:] = S0
        return sol

    # warm-up (JIT from the on-disk cache, first touch)
    U0, S0, _ = prestrained(states["elastic"])
    make_solver(U0, S0, 3).run()

    out["states"] = {}
    for name, eps in states.items():
        if name not in only_states:
            continue
        U0, S0, frac0 = prestrained(eps)
        st = {"prestrain_eps_zz": eps, "fraction_softening_start": frac0}
        # --- full step: ExplicitSolver.run
        walls, fe_share, cpu_util, loads = [], [], [], []
        for _ in range(repeat):
            sol = make_solver(U0, S0, steps)
            tfe = _TimedFE(sol.fe)
            sol.fe = tfe
            loads.append(os.getloadavg()[0])
            c0 = time.process_time()
            t0 = time.perf_counter()
            res = sol.run()
            w = time.perf_counter() - t0
            cpu_util.append((time.process_time() - c0) / w)
            walls.append(w / (res.n_steps + 1))
            fe_share.append(tfe.t / tfe.calls)
        k = int(np.argmin(walls))
        st["fraction_softening_end"] = float(np.mean(res.S[:, S_KAP] > 0))
        st["solver_steps"] = res.n_steps
        st["full_step_s"] = walls[k]
        st["full_step_s_median"] = statistics.median(walls)
        st["full_step_all_s"] = walls
        st["full_step_cpu_per_wall"] = cpu_util   # ≈ threads when the process had its cores (parallel parts)
        st["full_step_load1"] = loads
        st["in_run_force_s"] = fe_share[k]
        st["glue_s"] = walls[k] - fe_share[k]
        st["glue_fraction"] = (walls[k] - fe_share[k]) / walls[k]
        st["full_strut_steps_per_s"] = ns / walls[k]
        # --- bare ForceEvaluator and its kernels, at the end-of-run displacement (state keeps its history)
        Ub, Sb = res.U.copy(), res.S.copy()
        fe(Ub, Sb)
        inner = max(3, int(0.3 / max(walls[k], 1e-4)))
        st["bare_force_s"], st["bare_force_s_median"] = _best(lambda: fe(Ub, Sb), repeat, inner)
        st["bare_force_strut_steps_per_s"] = ns / st["bare_force_s"]
        # the same evaluation without confinement (no tet strains, λ = 0): the cost of eq. (12)'s λ
        fe0 = ForceEvaluator(model_nc)
        Sc = Sb.copy()
        st["bare_force_no_confinement_s"] = _best(lambda: fe0(Ub, Sc), repeat, inner)[0]
        st["locality"] = locality_experiment(model, fe, Ub, Sb, repeat)
        m = model
        st["kernel_s"] = {
            "tet_strains": _best(lambda: kin.tet_strains(Ub, m.tets, m.grads, fe.tet_eps), repeat, inner)[0],
            "strut_step": _best(lambda: kin.strut_step(Ub, m.struts, m.rel, m.frame_nl, m.inv_len, m.area, fe.tet_eps,
                                                       m.st_ptr, m.st_idx, m.P, m.g, Sb, m.use_confinement,
                                                       fe.traction, fe.lam), repeat, inner)[0],
            "gather_forces": _best(lambda: kin.gather_forces(fe.traction, m.rel, m.ns_ptr, m.ns_idx, m.ns_side, fe.F),
                                   repeat, inner)[0]}
        if not numpy:
            out["states"][name] = st
            print(f"[{case} {threads} thr {name}] full {walls[k] * 1e3:.2f} ms ({ns / walls[k] / 1e6:.2f} M strut-steps/s, "
                  f"glue {st['glue_fraction'] * 100:.0f} %), bare F {st['bare_force_s'] * 1e3:.2f} ms, "
                  f"soft {frac0:.2f}->{st['fraction_softening_end']:.2f}", file=sys.stderr, flush=True)
            continue
        # --- NumPy baseline: forces alone and the full step loop
        nf = nps.NumpyForces(model)
        Sn = Sb.copy()
        st["numpy_force_s"] = _best(lambda: nf(Ub, Sn), repeat)[0]
        npw = []
        for _ in range(repeat):
            ne = nps.NumpyExplicit(model, bottom, top, STRAIN_RATE * L, dt, numpy_steps, 100, U0=U0, S0=S0)
            t0 = time.perf_counter()
            ne.run()
            npw.append((time.perf_counter() - t0) / (numpy_steps + 1))
        st["numpy_full_step_s"] = min(npw)
        st["numpy_full_step_s_median"] = statistics.median(npw)
        st["numpy_full_strut_steps_per_s"] = ns / min(npw)
        st["ratio_numba_over_numpy_full"] = min(npw) / walls[k]
        st["ratio_numba_over_numpy_force"] = st["numpy_force_s"] / st["bare_force_s"]
        # --- verification (forces at the end-of-run state; full step loop from the pre-strained state)
        st["verify_forces"] = nps.verify_forces(model, Ub, res.S)
        st["verify_step"] = nps.verify_step(model, bottom, top, STRAIN_RATE * L, dt, verify_steps, U0=U0, S0=S0)
        out["glue_breakdown_" + name] = glue_breakdown(make_solver(U0, S0, steps), fe(Ub, Sb).copy(), repeat)
        out["states"][name] = st
        print(f"[{case} {threads} thr {name}] full {walls[k] * 1e3:.2f} ms ({ns / walls[k] / 1e6:.2f} M strut-steps/s, "
              f"glue {st['glue_fraction'] * 100:.0f} %), bare F {st['bare_force_s'] * 1e3:.2f} ms, "
              f"NumPy full {min(npw) * 1e3:.1f} ms (x{st['ratio_numba_over_numpy_full']:.1f}), "
              f"soft {frac0:.2f}->{st['fraction_softening_end']:.2f}", file=sys.stderr, flush=True)
    if threads == 1 and numpy:
        out["verify_law"] = nps.verify_law(model.P, model.g)
    out["bytes_touched"] = bytes_accounting(model, fe, len(model.st_idx))
    sol = make_solver(U0, S0, 1)
    # run()'s node work arrays for this scene (ExplicitSolver.work_arrays: no force providers, no damping → Fext, R,
    # Vn, dU, dU_prev)
    work = sum(a.nbytes for a in sol.work_arrays().values() if a is not None)
    solver_arrays = {"U": sol.U.nbytes, "V": sol.V.nbytes, "S": sol.S.nbytes, "run_temporaries": work}
    out["bytes_held"] = bytes_held(model, fe, solver_arrays)
    import resource
    out["peak_rss_MiB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out["load_end"] = os.getloadavg()
    return out


# =============================================================================================== parent
def run_yade(repeat, radius, steps):
    script = os.path.join(HERE, "yade_peer.sh")
    env = dict(os.environ, YADE_RADIUS=str(radius), YADE_STEPS=str(steps), YADE_REPEAT=str(repeat))
    p = subprocess.run(["bash", script], capture_output=True, text=True, env=env)
    rows = [json.loads(l) for l in p.stdout.splitlines() if l.startswith("{")]
    if p.returncode != 0 or not rows:
        return {"error": (p.stderr or p.stdout)[-2000:], "rc": p.returncode}
    best = {}
    for r in rows:
        j = r["threads"]
        if j not in best or r["contact_steps_per_s"] > best[j]["contact_steps_per_s"]:
            best[j] = r
    return {"runs": rows, "best_by_threads": {str(k): v for k, v in best.items()},
            "command": f"YADE_RADIUS={radius} YADE_STEPS={steps} YADE_REPEAT={repeat} bash benchmarks/yade_peer.sh"}


def pair_yade(a, root):
    """Interleaved lattice/Yade runs: per thread count, K × (lattice cube100 quick run, Yade run)."""
    pairs = []
    for t in [int(x) for x in a.threads.split(",")]:
        for k in range(a.pair_yade):
            env = dict(os.environ, NUMBA_NUM_THREADS=str(t), OMP_NUM_THREADS=str(t), OPENBLAS_NUM_THREADS=str(t),
                       PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
            load0 = os.getloadavg()
            p = subprocess.run([sys.executable, __file__, "--one", f"cube100:{t}", "--steps", str(a.steps), "--repeat",
                                "1", "--no-numpy", "--cache-dir", a.cache_dir], stdout=subprocess.PIPE, text=True,
                               env=env, cwd=root)
            lat = json.loads(p.stdout.strip().splitlines()[-1])
            envy = dict(os.environ, YADE_THREADS=str(t))
            script = os.path.join(HERE, "yade_peer.sh")
            q = subprocess.run(["bash", script], capture_output=True, text=True,
                               env=dict(envy, YADE_RADIUS=str(a.yade_radius), YADE_STEPS=str(a.yade_steps),
                                        YADE_REPEAT="1"))
            rows = [json.loads(l) for l in q.stdout.splitlines() if l.startswith("{")]
            if not rows:
                continue
            y = rows[-1]
            rec = {"threads": t, "pair": k, "load_before": load0, "yade_contact_steps_per_s": y["contact_steps_per_s"],
                   "yade_load_before": y.get("load_before")}
            for name, s in lat["states"].items():
                rec[f"{name}_strut_steps_per_s"] = s["full_strut_steps_per_s"]
                rec[f"{name}_ratio_over_yade"] = s["full_strut_steps_per_s"] / y["contact_steps_per_s"]
            pairs.append(rec)
            print(f"pair {t} thr #{k}: " + ", ".join(f"{kk} {v:.3g}" for kk, v in rec.items()
                                                    if isinstance(v, float)), file=sys.stderr, flush=True)
    return pairs


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default="cube100,cube200")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--numpy-steps", type=int, default=20)
    ap.add_argument("--verify-steps", type=int, default=20)
    ap.add_argument("--cache-dir", default="/tmp/csl_fem_bench")
    ap.add_argument("--no-yade", action="store_true")
    ap.add_argument("--yade-radius", type=float, default=1.05e-3)
    ap.add_argument("--yade-steps", type=int, default=300)
    ap.add_argument("--no-stream", action="store_true")
    ap.add_argument("--no-numpy", action="store_true", help="skip the NumPy baseline, its checks and the glue breakdown")
    ap.add_argument("--states", default="elastic,damaged")
    ap.add_argument("--pair-yade", type=int, default=0, metavar="K",
                    help="also K interleaved pairs per thread count: one quick lattice run (cube100, elastic and "
                         "damaged, no NumPy) then one Yade run, so both see the same machine load")
    ap.add_argument("--json")
    ap.add_argument("--merge", nargs="+", metavar="JSON",
                    help="combine result files (cases of all; stream/yade of the first that has them) into --json")
    ap.add_argument("--markdown", nargs="+", metavar="JSON", help="print the docs/performance.md table rows")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.markdown:
        print(render_markdown(a.markdown))
        return
    if a.merge:
        out = {"merged_from": a.merge, "runs": [], "cases": []}
        for p in a.merge:
            with open(p) as f:
                d = json.load(f)
            out["runs"].append({k: d.get(k) for k in ("date", "command", "git", "load_start", "load_end")})
            out["cases"] += d["cases"]
            for k in ("stream", "yade", "yade_pairs"):
                if k in d and k not in out:
                    out[k] = d[k]
        summarize(out)
        if a.json:
            with open(a.json, "w") as f:
                json.dump(out, f, indent=2)
        return
    if a.one:
        case, t = a.one.split(":")
        print(json.dumps(worker(case, int(t), a.steps, a.repeat, a.numpy_steps, a.verify_steps, a.cache_dir,
                                not a.no_numpy, tuple(a.states.split(",")))))
        return
    out = {"date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "host_cpus": os.cpu_count(),
           "command": " ".join([".venv/bin/python", "benchmarks/bench_step.py"] + sys.argv[1:]),
           "git": _git_info(), "load_start": os.getloadavg(), "cases": []}
    for case in a.cases.split(","):
        for t in [int(x) for x in a.threads.split(",")]:
            env = dict(os.environ, NUMBA_NUM_THREADS=str(t), OMP_NUM_THREADS=str(t), OPENBLAS_NUM_THREADS=str(t),
                       PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
            cmd = [sys.executable, __file__, "--one", f"{case}:{t}", "--steps", str(a.steps), "--repeat",
                   str(a.repeat), "--numpy-steps", str(a.numpy_steps), "--verify-steps", str(a.verify_steps),
                   "--cache-dir", a.cache_dir] + (["--no-numpy"] if a.no_numpy else [])
            p = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, env=env, cwd=ROOT)
            if p.returncode != 0:
                out["cases"].append({"case": case, "threads": t, "error": f"rc={p.returncode}"})
                continue
            out["cases"].append(json.loads(p.stdout.strip().splitlines()[-1]))
    if not a.no_stream:
        sj = os.path.join(a.cache_dir, "stream.json")
        subprocess.run([sys.executable, os.path.join(HERE, "stream.py"), "--json", sj], check=True, cwd=ROOT)
        with open(sj) as f:
            out["stream"] = json.load(f)
    if not a.no_yade:
        out["yade"] = run_yade(a.repeat, a.yade_radius, a.yade_steps)
    if a.pair_yade:
        out["yade_pairs"] = pair_yade(a, ROOT)
    out["load_end"] = os.getloadavg()
    summarize(out)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=2)


def summarize(out):
    """Derived figures: targets, Yade ratio, achieved bandwidth vs STREAM (printed and stored)."""
    yb = (out.get("yade") or {}).get("best_by_threads", {})
    st = out.get("stream")
    dram = {}
    cache_bw = {}
    if st:
        big = max(r["array_MiB"] for r in st["rows"])
        for r in st["rows"]:
            if r["array_MiB"] == big:
                dram[r["numba_threads"]] = r["numba_triad_GBps"]
            cache_bw.setdefault(r["numba_threads"], 0.0)
            cache_bw[r["numba_threads"]] = max(cache_bw[r["numba_threads"]], r["numba_triad_GBps"])
    rows = []
    for c in out["cases"]:
        if "error" in c:
            continue
        t = c["threads"]
        bpss = c["bytes_touched"]["compulsory_bytes_per_strut_step"]
        for name, s in c["states"].items():
            r = {"case": c["case"], "state": name, "struts": c["n_struts"], "threads": t,
                 "full_strut_steps_per_s": s["full_strut_steps_per_s"],
                 "bare_force_strut_steps_per_s": s["bare_force_strut_steps_per_s"],
                 "glue_fraction": s["glue_fraction"],
                 "numpy_full_strut_steps_per_s": s.get("numpy_full_strut_steps_per_s", float("nan")),
                 "ratio_numba_over_numpy_full": s.get("ratio_numba_over_numpy_full", float("nan")),
                 "ratio_numba_over_numpy_force": s.get("ratio_numba_over_numpy_force", float("nan")),
                 "bytes_held_per_strut": c["bytes_held"]["total_held_bytes_per_strut"],
                 "bytes_held_per_strut_without_meso": c["bytes_held"]["total_without_mesostructure_bytes_per_strut"],
                 "compulsory_bytes_per_strut_step": bpss,
                 "achieved_GBps_full": bpss * s["full_strut_steps_per_s"] / 1e9,
                 "achieved_GBps_force": c["bytes_touched"]["force_only_compulsory_bytes_per_strut_step"]
                 * s["bare_force_strut_steps_per_s"] / 1e9}
            y = yb.get(str(t))
            if y:
                r["yade_contact_steps_per_s"] = y["contact_steps_per_s"]
                r["ratio_over_yade"] = s["full_strut_steps_per_s"] / y["contact_steps_per_s"]
            if t in dram:
                r["stream_dram_GBps"] = dram[t]
                r["fraction_of_stream_dram"] = r["achieved_GBps_full"] / dram[t]
                r["lower_bound_step_s_dram"] = bpss * c["n_struts"] / (dram[t] * 1e9)
                r["stream_best_cache_GBps"] = cache_bw[t]
                r["fraction_of_stream_cache"] = r["achieved_GBps_full"] / cache_bw[t]
            rows.append(r)
            print(f"{r['case']:8s} {name:8s} {r['struts']:7d} {t} thr  {r['full_strut_steps_per_s'] / 1e6:6.2f} M/s "
                  f"(bare F {r['bare_force_strut_steps_per_s'] / 1e6:6.2f})  NumPy x{r['ratio_numba_over_numpy_full']:.1f}"
                  + (f"  Yade x{r['ratio_over_yade']:.2f}" if "ratio_over_yade" in r else "")
                  + f"  {r['achieved_GBps_full']:.1f} GB/s" + (f" ({r['fraction_of_stream_dram'] * 100:.0f} % STREAM)"
                                                               if "fraction_of_stream_dram" in r else ""))
    out["summary"] = rows
    two = [r for r in rows if r["threads"] == 2]
    out["targets"] = {
        "ge_10M_strut_steps_per_s_on_2_threads": {r["case"] + ":" + r["state"]: r["full_strut_steps_per_s"] >= 1e7
                                                  for r in two},
        "ge_3x_yade": {f"{r['case']}:{r['state']}:{r['threads']}": r.get("ratio_over_yade", 0) >= 3 for r in rows
                       if "ratio_over_yade" in r},
        "le_500_bytes_per_strut_total_held": {r["case"]: r["bytes_held_per_strut"] <= 500 for r in rows},
        "le_500_bytes_per_strut_without_mesostructure": {r["case"]: r["bytes_held_per_strut_without_meso"] <= 500
                                                          for r in rows},
    }


# =============================================================================================== markdown
def render_markdown(paths):
    """Markdown table rows (docs/performance.md) from one or more step*.json files."""
    lines = ["| case | state | struts | threads | full step: strut-steps/s | bare ForceEvaluator: strut-steps/s | "
             "glue share | NumPy full step: strut-steps/s | Numba/NumPy | Yade CPM contact-steps/s | ours/Yade | "
             "bytes held/strut (without meso) | achieved GB/s | % STREAM (DRAM) | % STREAM (best, cache) | load (1 min) |",
             "|" + "---|" * 16]
    for p in paths:
        with open(p) as f:
            d = json.load(f)
        if "summary" not in d:
            summarize(d)
        loads = {(c["case"], c["threads"]): c for c in d["cases"] if "error" not in c}
        for r in d["summary"]:
            c = loads[(r["case"], r["threads"])]
            ld = c["states"][r["state"]]["full_step_load1"]
            lines.append(
                f"| {r['case']} | {r['state']} | {r['struts']:,} | {r['threads']} | "
                f"{r['full_strut_steps_per_s'] / 1e6:.2f} M | {r['bare_force_strut_steps_per_s'] / 1e6:.2f} M | "
                f"{r['glue_fraction'] * 100:.0f} % | {r['numpy_full_strut_steps_per_s'] / 1e6:.3f} M | "
                f"{r['ratio_numba_over_numpy_full']:.1f}× | "
                + (f"{r['yade_contact_steps_per_s'] / 1e6:.2f} M | {r['ratio_over_yade']:.2f}× | "
                   if "ratio_over_yade" in r else "– | – | ")
                + f"{r['bytes_held_per_strut']:.0f} ({r['bytes_held_per_strut_without_meso']:.0f}) | "
                f"{r['achieved_GBps_full']:.1f} | "
                + (f"{r['fraction_of_stream_dram'] * 100:.0f} % | {r['fraction_of_stream_cache'] * 100:.0f} % | "
                   if "fraction_of_stream_dram" in r else "– | – | ")
                + f"{min(ld):.1f}–{max(ld):.1f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
