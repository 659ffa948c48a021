"""Plain-NumPy vectorised implementation of ONE full explicit step of the CSL lattice — the baseline the Numba
step (``csl_fem.lattice.model.ForceEvaluator`` + ``csl_fem.solver.explicit.ExplicitSolver``) is compared with.

Units: N, mm, s, tonne.

What it computes, per step, exactly what the Numba code computes:

1. tetrahedron strain tensors from the vertex translations (``kinematics.tet_strains``);
2. per strut: the displacement jump at the contact point C with the node rotations, eqs. (1)–(3), the strains
   ε_N, ε_L, ε_M, eqs. (4)–(6); the confinement strain λ = ½(tr ε̄ − nᵀε̄n) from the tetrahedron strains averaged
   over the strut's tetrahedra (eq. 12); the CSL law (``constitutive.stress_update``, reimplemented below line by
   line with boolean-mask branches, the same floating-point operation order); the strut force A_p·t;
3. nodal forces and moments, eqs. (8)–(9), by ``np.bincount`` (same summation order as the Numba gather is not
   needed: the comparison tolerance is 1e-10 relative);
4. the central-difference update of ``ExplicitSolver.run`` for the benchmark's boundary conditions (two rigid
   platens on the z faces, displacement control, locked rotation, glued lateral DOFs, no loads, no damping):
   eq. (14) with the full cell inertia tensor for the rotations, eq. (15) for the constrained DOFs and their
   reactions, the platen force, the work of the reactions, and the energy record every ``output_every`` steps.

Public functions
----------------
``stress_update_np(eN, eL, eM, lam, P, g, S)`` → (σ_N, σ_L, σ_M), S updated in place.
``NumpyForces(model)(U, S)`` → F (n, 6), S updated in place.
``NumpyExplicit(model, bottom, top, velocity, dt, n_steps, output_every)``: the step loop; ``.run()``.
``verify_law(...)``, ``verify_forces(...)``, ``verify_step(...)``: comparisons with the Numba code
(max |difference| / max |value|, per quantity).

Run its self-check: .venv/bin/python benchmarks/numpy_step.py [--npz cube.npz]
"""
from __future__ import annotations

import math

import numpy as np

from csl_fem.lattice import constitutive as C
from csl_fem.lattice import material as M

_HALF_PI = 0.5 * math.pi


# ------------------------------------------------------------------------------------------ the CSL law
def stress_update_np(eN, eL, eM, lam, P, g, S, stats=None):
    """Vectorised ``constitutive.stress_update`` for all struts: same branches, same operation order.

    eN, eL, eM, lam: (ns,) strains and confinement strain; P (ns, NP); g (NG,); S (ns, NS), updated in place.
    Returns (sN, sL, sM) in MPa. exp/atan2/pow are evaluated only on the struts whose branch needs them
    (boolean-index subsets), as the scalar kernel does. ``stats`` (dict, optional) accumulates branch counts.
    """
    alpha = g[M.G_ALPHA]
    E = P[:, M.P_E]
    inv_e = P[:, M.P_INV_E]
    ae_t2 = alpha * (eL * eL + eM * eM)
    eps = np.sqrt(eN * eN + ae_t2)
    sae_t = np.sqrt(ae_t2)
    pos = eps > C.EPS_TINY
    inv = np.zeros_like(eps)
    np.divide(1.0, eps, out=inv, where=pos)
    eps = np.where(pos, eps, 0.0)
    sw = np.where(pos, eN * inv, 1.0)      # sin ω (ω := π/2 at ε = 0)
    cw = np.where(pos, sae_t * inv, 0.0)   # cos ω
    scale = P[:, M.P_SCALE]
    kap = S[:, C.S_KAP].copy()
    sigb = np.empty_like(eps)

    # ---- ω > ω_0: hyperbola branch, softening with the history κ
    so = np.nonzero(sw > g[M.G_SW0])[0]
    ss2 = g[M.G_SIGS2]
    sws, cws = sw[so], cw[so]
    B = g[M.G_HB] * sws
    A = alpha * cws * cws - g[M.G_MU2] * sws * sws
    disc = np.maximum(B * B + 4.0 * A * ss2, 0.0)
    sig0 = scale[so] * (2.0 * ss2 / (B + np.sqrt(disc)))
    x = eps[so] - sig0 * inv_e[so]
    k = np.maximum(kap[so], x)   # "if x > kap: kap = x"
    kap[so] = k
    sigb[so] = sig0
    d = np.nonzero(k > 0.0)[0]   # damaged: boundary below σ_0
    if d.size:
        sd = so[d]
        es = eps[sd]
        omega = np.where(es > 0.0, np.arctan2(eN[sd], sae_t[sd]), _HALF_PI)
        r = np.clip((_HALF_PI - omega) * g[M.G_IW0T], 0.0, 1.0)
        q = -lam[sd] * g[M.G_INV_LAM0]
        qp = q > 0.0
        fl = np.ones_like(q)
        np.divide(1.0, 1.0 + q, out=fl, where=qp)              # eq. (12)
        K = -P[sd, M.P_KT] * fl * (1.0 - r ** P[sd, M.P_NT])   # eq. (11)
        keff = K * (sws[d] * sws[d] + cws[d] * cws[d] * g[M.G_SLOPEC])
        s0 = sig0[d]
        sigb[sd] = s0 * np.exp(keff * k[d] / s0)

    # ---- ω ≤ ω_0: elliptical cap, hardening, boundary at the current ε
    ha = np.nonzero(~(sw > g[M.G_SW0]))[0]
    h = ha[:0]
    if ha.size:
        swh, cwh = sw[ha], cw[ha]
        sig0 = scale[ha] * (g[M.G_SIGC] / np.sqrt(swh * swh + g[M.G_CAPA] * cwh * cwh))
        x = eps[ha] - sig0 * inv_e[ha]
        sigb[ha] = sig0
        h = np.nonzero(x > 0.0)[0]
        if h.size:
            sh = ha[h]
            omega = np.arctan2(eN[sh], sae_t[sh])
            r = np.clip((omega + _HALF_PI) * g[M.G_IW0C], 0.0, 1.0)
            K = g[M.G_KC] * (1.0 - r ** g[M.G_NC])
            keff = K * (swh[h] * swh[h] + cwh[h] * cwh[h] * g[M.G_SLOPEC])
            s0 = sig0[h]
            arg = np.minimum(keff * x[h] / s0, 700.0)
            sigb[sh] = s0 * np.exp(arg)

    if stats is not None:
        for key, v in (("softening_side", so.size), ("softening_damaged", d.size), ("cap_side", ha.size),
                       ("cap_hardening", h.size if ha.size else 0)):
            stats[key] = stats.get(key, 0) + int(v)
    # last state, recomputed from the compact state as the kernel does (constitutive.state_fields)
    last = C.state_fields(S, P, g)
    sig = S[:, C.S_SIG] + E * (eps - last["eps"])   # elastic predictor
    sig = np.minimum(np.maximum(sig, 0.0), sigb)
    fac = sig * inv
    sN = fac * eN
    sL = fac * alpha * eL
    sM = fac * alpha * eM
    wn = S[:, C.S_WN] + 0.5 * (sN + last["sN"]) * (eN - last["eN"])
    wt = (S[:, C.S_WT] + 0.5 * (sL + last["sL"]) * (eL - last["eL"])
          + 0.5 * (sM + last["sM"]) * (eM - last["eM"]))
    S[:, C.S_EN] = eN
    S[:, C.S_EL] = eL
    S[:, C.S_EM] = eM
    S[:, C.S_SIG] = sig
    S[:, C.S_KAP] = kap
    S[:, C.S_WN] = wn
    S[:, C.S_WT] = wt
    return sN, sL, sM


# ------------------------------------------------------------------------------------------ forces
class NumpyForces:
    """F(U) of a ``LatticeModel`` in plain NumPy (constant index arrays precomputed once, as the model does)."""

    def __init__(self, model):
        m = self.m = model
        ns = m.n_struts
        self.i = np.ascontiguousarray(m.struts[:, 0])
        self.j = np.ascontiguousarray(m.struts[:, 1])
        self.r1 = np.ascontiguousarray(m.rel[:, 0:3])
        self.r2 = np.ascontiguousarray(m.rel[:, 3:6])
        self.n = np.ascontiguousarray(m.frame[:, 0:3])
        self.l = np.ascontiguousarray(m.frame[:, 3:6])
        self.mm = np.ascontiguousarray(m.frame[:, 6:9])
        cnt = np.diff(m.st_ptr)
        self.pair_strut = np.repeat(np.arange(ns), cnt)          # strut of each (strut, tet) pair, CSR order
        self.inv_cnt = 1.0 / np.maximum(cnt, 1)
        self.node2 = np.concatenate([self.i, self.j])             # bincount index: side 0 then side 1
        self.nn = m.n_nodes
        g = m.grads                                               # ∇N_1..∇N_3; ∇N_0 = −Σ
        self.grads4 = np.ascontiguousarray(np.concatenate([-(g[:, 0] + g[:, 1] + g[:, 2])[:, None], g], axis=1))
        self.traction = None
        self.lam = None

    def tet_strains(self, U):
        m = self.m
        Ut = U[m.tets, :3]                                        # (nt, 4, 3)
        G = np.einsum("tva,tvb->tab", Ut, self.grads4)                # (nt, 3, 3) displacement gradient
        return (G[:, 0, 0], G[:, 1, 1], G[:, 2, 2], 0.5 * (G[:, 0, 1] + G[:, 1, 0]),
                0.5 * (G[:, 0, 2] + G[:, 2, 0]), 0.5 * (G[:, 1, 2] + G[:, 2, 1]))

    def confinement(self, U):
        m = self.m
        ns = m.n_struts
        te = self.tet_strains(U)
        idx = m.st_idx
        a = [np.bincount(self.pair_strut, weights=c[idx], minlength=ns) for c in te]  # Σ over the strut's tets
        nx, ny, nz = self.n[:, 0], self.n[:, 1], self.n[:, 2]
        tr = a[0] + a[1] + a[2]
        nen = a[0] * nx * nx + a[1] * ny * ny + a[2] * nz * nz + 2.0 * (a[3] * nx * ny + a[4] * nx * nz + a[5] * ny * nz)
        return 0.5 * (tr - nen) * self.inv_cnt

    def strains(self, U):
        m = self.m
        Ui = U[self.i]
        Uj = U[self.j]
        r1, r2 = self.r1, self.r2
        jx = Uj[:, 0] + Uj[:, 4] * r2[:, 2] - Uj[:, 5] * r2[:, 1] - (Ui[:, 0] + Ui[:, 4] * r1[:, 2] - Ui[:, 5] * r1[:, 1])
        jy = Uj[:, 1] + Uj[:, 5] * r2[:, 0] - Uj[:, 3] * r2[:, 2] - (Ui[:, 1] + Ui[:, 5] * r1[:, 0] - Ui[:, 3] * r1[:, 2])
        jz = Uj[:, 2] + Uj[:, 3] * r2[:, 1] - Uj[:, 4] * r2[:, 0] - (Ui[:, 2] + Ui[:, 3] * r1[:, 1] - Ui[:, 4] * r1[:, 0])
        il = m.inv_len
        n, l, mm = self.n, self.l, self.mm
        eN = (n[:, 0] * jx + n[:, 1] * jy + n[:, 2] * jz) * il
        eL = (l[:, 0] * jx + l[:, 1] * jy + l[:, 2] * jz) * il
        eM = (mm[:, 0] * jx + mm[:, 1] * jy + mm[:, 2] * jz) * il
        return eN, eL, eM

    def __call__(self, U, S):
        m = self.m
        eN, eL, eM = self.strains(U)
        lam = self.confinement(U) if m.use_confinement else np.zeros(m.n_struts)
        # as the Numba kernel (constitutive.needs_confinement): λ only where the law can use it
        lim = m.P[:, M.P_SCALE] * m.g[M.G_SIG0MIN] * m.P[:, M.P_INV_E]
        need = (S[:, C.S_KAP] > 0.0) | (eN * eN + m.g[M.G_ALPHA] * (eL * eL + eM * eM) > lim * lim)
        lam = np.where(need, lam, 0.0)
        sN, sL, sM = stress_update_np(eN, eL, eM, lam, m.P, m.g, S)
        a = m.area
        n, l, mm = self.n, self.l, self.mm
        tx = a * (sN * n[:, 0] + sL * l[:, 0] + sM * mm[:, 0])
        ty = a * (sN * n[:, 1] + sL * l[:, 1] + sM * mm[:, 1])
        tz = a * (sN * n[:, 2] + sL * l[:, 2] + sM * mm[:, 2])
        self.traction = np.stack([tx, ty, tz], axis=1)
        self.lam = lam
        r1, r2 = self.r1, self.r2
        # side 0 (node i): −t, −r1 × t ; side 1 (node j): +t, +r2 × t
        w = [np.concatenate([-tx, tx]), np.concatenate([-ty, ty]), np.concatenate([-tz, tz])]
        mx = np.concatenate([-(r1[:, 1] * tz - r1[:, 2] * ty), r2[:, 1] * tz - r2[:, 2] * ty])
        my = np.concatenate([-(r1[:, 2] * tx - r1[:, 0] * tz), r2[:, 2] * tx - r2[:, 0] * tz])
        mz = np.concatenate([-(r1[:, 0] * ty - r1[:, 1] * tx), r2[:, 0] * ty - r2[:, 1] * tx])
        F = np.empty((self.nn, 6))
        for c, wc in enumerate(w + [mx, my, mz]):
            F[:, c] = np.bincount(self.node2, weights=wc, minlength=self.nn)
        return F


# ------------------------------------------------------------------------------------------ the step loop
class NumpyExplicit:
    """``ExplicitSolver.run`` for two displacement-controlled rigid platens (locked rotation, glued lateral DOFs)
    on ``bottom`` (velocity 0) and ``top`` (velocity ``velocity`` mm/s along ``axis``); no loads, no damping.

    Reproduces the solver's arithmetic: V^{1/2} = V^0 + Δt/2 M⁻¹(−F) at step 0, then V^{n+1/2} = V^{n−1/2} +
    Δt M⁻¹(−F) on free DOFs, constrained velocities imposed, reactions R = M(V^{n+1/2} − V^{n−1/2})/b + F on the
    constrained DOFs, platen force Σ R, trapezoidal work of the reactions, energies every ``output_every`` steps.
    """

    def __init__(self, model, bottom, top, velocity, dt, n_steps, output_every=100, axis=2, U0=None, S0=None):
        m = self.m = model
        n = m.n_nodes
        self.f = NumpyForces(model)
        self.dt, self.n_steps, self.output_every = float(dt), int(n_steps), int(output_every)
        self.U = np.zeros((n, 6)) if U0 is None else np.array(U0, float)
        self.V = np.zeros((n, 6))
        self.S = m.new_state() if S0 is None else np.array(S0, float)
        self.con = np.zeros((n, 6), dtype=bool)
        self.vcon = np.zeros((n, 6))               # imposed velocities of the constrained DOFs
        for nodes, v in ((bottom, 0.0), (top, velocity)):
            self.con[nodes, 0:3] = True
            self.vcon[nodes, axis] = v
        self.top = np.asarray(top)
        self.bottom = np.asarray(bottom)
        self.axis = axis
        self.history = []

    def run(self):
        m = self.m
        dt = self.dt
        mass = m.mass
        Jinv = m.inertia_inv
        Mdof = np.concatenate([np.repeat(mass[:, None], 3, axis=1), np.einsum("nii->ni", m.inertia)], axis=1)
        con = self.con
        ci = np.nonzero(con.ravel())[0]           # flat indices of the constrained DOFs
        vci = self.vcon.ravel()[ci]
        Mci = Mdof.ravel()[ci]
        W_ext = 0.0
        dU_prev = np.zeros_like(self.U)
        ax = self.axis
        for step in range(self.n_steps + 1):
            F = self.f(self.U, self.S)
            b = dt / 2 if step == 0 else dt
            acc = -F
            acc[:, :3] /= mass[:, None]
            acc[:, 3:] = np.einsum("nij,nj->ni", Jinv, acc[:, 3:])
            Vn = self.V + b * acc
            Vf = Vn.reshape(-1)
            Vf[ci] = vci
            R = np.zeros_like(F)
            Rf = R.reshape(-1)
            Rf[ci] = Mci * (vci - self.V.reshape(-1)[ci]) / b + F.reshape(-1)[ci]
            force_top = float(R[self.top, ax].sum())
            force_bot = float(R[self.bottom, ax].sum())
            W_ext += 0.5 * float(np.vdot(R, dU_prev))
            last = step == self.n_steps
            if step % self.output_every == 0 or last:
                Vavg = self.V if step == 0 else 0.5 * (self.V + Vn)
                vol = m.volume
                W_int = float(vol @ self.S[:, C.S_WN]) + float(vol @ self.S[:, C.S_WT])
                Ek = 0.5 * float(np.sum(mass * np.einsum("ij,ij->i", Vavg[:, :3], Vavg[:, :3]))) + \
                    0.5 * float(np.einsum("ni,nij,nj->", Vavg[:, 3:], m.inertia, Vavg[:, 3:]))
                self.history.append({"step": step, "W_ext": W_ext, "W_int": W_int, "E_kin": Ek,
                                     "top_force": force_top, "bottom_force": force_bot})
            if last:
                break
            dU = dt * Vn
            W_ext += 0.5 * float(np.vdot(R, dU))
            self.U += dU
            dU_prev = dU
            self.V = Vn
        return self


# ------------------------------------------------------------------------------------------ verification
def _rel(a, b):
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    den = np.max(np.abs(b))
    return float(np.max(np.abs(a - b)) / den) if den > 0 else float(np.max(np.abs(a - b)))


def _state_rel(Sa, Sb):
    """max over state columns of max|ΔS_c| / max|S_c|; κ is scaled by the largest strain (it is 0 while elastic)."""
    escale = np.max(np.abs(Sb[:, [C.S_EN, C.S_EL, C.S_EM]]))
    out = 0.0
    for c in range(C.NS):
        den = escale if c == C.S_KAP else np.max(np.abs(Sb[:, c]))
        d = np.max(np.abs(Sa[:, c] - Sb[:, c]))
        out = max(out, d / den if den > 0 else d)
    return float(out)


def verify_law(P, g, n_struts=20000, n_steps=60, seed=0):
    """Random strain paths (ε_N, ε_L, ε_M, λ) for ``n_struts`` struts (rows of P, cycled) over ``n_steps``:
    tension, shear, compression, unloading and reloading past peak. Compares σ and the whole state with
    ``constitutive.stress_update_all_serial``. Returns {quantity: max|Δ|/max|value|} and branch coverage."""
    rng = np.random.default_rng(seed)
    P = np.ascontiguousarray(P[np.arange(n_struts) % len(P)])
    e0 = g[M.G_SIGS] / P[:, M.P_E]          # order of the elastic limit strain
    # random walk in strain space with steps of ~0.5 elastic-limit strain: reaches softening, separation,
    # unloading, the compressive cap, and sign changes
    inc = rng.normal(size=(n_steps, n_struts, 3)) * 0.6 * e0[None, :, None]
    inc[:, :, 0] += 0.15 * e0 * rng.choice([-1.0, 1.0, 3.0], size=n_struts)[None, :]   # drift: tension/compression
    path = np.cumsum(inc, axis=0)
    lam = rng.normal(size=(n_steps, n_struts)) * 2e-3 * rng.random(n_struts)[None, :] - 5e-4
    S_nb = C.new_state(n_struts)
    S_np = C.new_state(n_struts)
    err = {"sN": 0.0, "sL": 0.0, "sM": 0.0, "state": 0.0}
    out = [np.empty(n_struts) for _ in range(3)]
    stats = {}
    for k in range(n_steps):
        eN, eL, eM = (np.ascontiguousarray(path[k, :, c]) for c in range(3))
        lk = np.ascontiguousarray(lam[k])
        C.stress_update_all_serial(eN, eL, eM, lk, P, g, S_nb, *out)
        r = stress_update_np(eN, eL, eM, lk, P, g, S_np, stats)
        for name, a, b in zip(("sN", "sL", "sM"), r, out):
            err[name] = max(err[name], _rel(a, b))
        err["state"] = max(err["state"], _state_rel(S_np, S_nb))
    err["strut_updates"] = n_struts * n_steps
    err["branches"] = stats
    err["final_fraction_damaged"] = float(np.mean(S_nb[:, C.S_KAP] > 0))
    return err


def verify_forces(model, U, S0):
    """F and the updated state from NumpyForces vs ForceEvaluator at displacement U from state S0."""
    from csl_fem.lattice.model import ForceEvaluator
    fe = ForceEvaluator(model, keep_lam=True)
    S1 = np.array(S0)
    S2 = np.array(S0)
    F_nb = fe(U, S1).copy()
    nf = NumpyForces(model)
    F_np = nf(U, S2)
    return {"F": _rel(F_np, F_nb), "state": _state_rel(S2, S1),
            "lambda": _rel(nf.lam, fe.lam), "traction": _rel(nf.traction, fe.traction),
            "fraction_damaged": float(np.mean(S1[:, C.S_KAP] > 0))}


def verify_step(model, bottom, top, velocity, dt, n_steps, U0=None, S0=None):
    """NumpyExplicit vs ExplicitSolver over n_steps from (U0, S0): U, V, S and the top platen force."""
    from csl_fem.solver.bcs import Platen
    from csl_fem.solver.explicit import ExplicitSolver
    from csl_fem.solver.loading import PiecewiseLinear
    L = n_steps * dt
    bcs = [Platen.displacement(bottom, 2, 0.0, name="bottom"),
           Platen.displacement(top, 2, PiecewiseLinear((0.0, 2 * L), (0.0, 2 * velocity * L)), name="top")]
    sol = ExplicitSolver(model, bcs, t_end=n_steps * dt, dt=dt, output_every=max(1, n_steps // 4),
                         blowup_tol=np.inf)
    if U0 is not None:
        sol.U[:] = U0
    if S0 is not None:
        sol.S[:] = S0
    res = sol.run()
    ne = NumpyExplicit(model, bottom, top, velocity, dt, sol.n_steps, output_every=max(1, n_steps // 4),
                       U0=U0, S0=S0).run()
    ftop_nb = res.history["top_force"][-1]
    ftop_np = ne.history[-1]["top_force"]
    return {"U": _rel(ne.U, res.U), "V": _rel(ne.V, res.V),
            "state": _state_rel(ne.S, res.S),
            "top_force": abs(ftop_np - ftop_nb) / max(abs(ftop_nb), 1e-300),
            "W_ext": abs(ne.history[-1]["W_ext"] - res.history["W_ext"][-1]) / max(abs(res.history["W_ext"][-1]), 1e-300),
            "n_steps": sol.n_steps}


if __name__ == "__main__":
    import argparse
    import json
    from csl_fem.geometry.mesostructure import GenerationOptions, Mesostructure, generate
    from csl_fem.geometry.shapes import Box
    from csl_fem.lattice.model import build_model
    ap = argparse.ArgumentParser()
    ap.add_argument("--npz", help="a saved Mesostructure (default: generate a 40 mm cube)")
    a = ap.parse_args()
    meso = Mesostructure.load(a.npz) if a.npz else generate(Box((40.0, 40.0, 40.0)), None, GenerationOptions(seed=1))
    model = build_model(meso)
    print("law:", json.dumps(verify_law(model.P, model.g)))
    rng = np.random.default_rng(1)
    U = rng.normal(size=(model.n_nodes, 6)) * 1e-3
    print("forces:", json.dumps(verify_forces(model, U, model.new_state())))
