"""The model's own material tests: elastic cube, tension prism, notched-cylinder fracture, compression cube.

Units: N, mm, s, tonne (stress MPa, energy N·mm; G_F in N/m = 1e-3 N/mm where a key says ``_N_per_m``).

These are the calibration experiments of the paper (Cusatis, Bažant & Cedolin 2005, Section 6, Table 1) as
library functions, moved from ``problems/calibration.py`` / ``problems/_setup.py`` bit for bit (the same
histories and numbers with the same arguments); ``problems/calibration.py`` is a thin CLI over them and
``csl_fem.calibrate`` drives them to identify meso parameters.

=============  ====================================================================================================
``run_elastic``      E and ν of a cube in uniaxial compression at a strain of 1e-6, frictionless platens, damped
                     relaxation to the static state; E from the interior (affine fit of the nodes ≥ 0.2 L from
                     every face), ν from its lateral contraction; the affine (Voigt) estimate beside it.
``run_tension``      prism (length along z) between glued platens with locked rotation: f_t = peak force / A.
``run_dogbone``      the same prism with the struts within ``elastic_ends`` (default d_a) of each platen kept
                     elastic (a numerical dogbone): the interior tensile strength, the material's f_t of
                     ``csl-fem calibrate`` (issue 15; the glued prism cracks in the platen layer).
``run_fracture``     notched cylinder, circumferential notch at mid-height, glued platens, direct tension:
                     G_F = ∫F dδ (until the force stays below ``drop`` × peak) / π(R − a)²; the net-section
                     stress at the peak is ``f_t_net_MPa``.
``run_compression``  cube between rigid platens (glued, frictionless or Coulomb friction): f_c = peak force / A.
=============  ====================================================================================================

Every runner has the signature ``run_X(seed, cfg, material, mass_scale=1.0, rate=None, ..., mix=None,
soften_to=None)`` and returns ``(summary dict, curve dict)``. ``cfg`` is one entry of ``FULL`` (the standard
specimens of docs/validation.md), ``SMALL`` (half size) or ``SMOKE`` (tiny specimens, seconds). ``mix`` is a
:class:`csl_fem.geometry.sieve.MixDesign` (default: the Section 6 mix). ``soften_to`` (a fraction in (0, 1)):
run until softening is established — the run stops once the load has dropped below ``soften_to`` × its peak
(after at least a quarter of the first loading phase), and if the programmed final displacement ``d_max`` is
reached before that, ``d_max`` grows by ``SOFTEN_GROWTH`` and the test is rerun (the loading programme up to the
old ``d_max`` is the same, so is the history), at most ``SOFTEN_MAX_EXTENSIONS`` times; the summary then reports
``soften_to``, ``softening_established``, ``d_final_mm`` (displacement at the last record), ``d_max_mm`` (the last
programmed ceiling) and ``n_extensions``. ``soften_to=None`` (default) runs the fixed programme of ``cfg``.
``lattice_mpi`` ("distributed", default, or "replicated"): the lattice solver under ``mpirun -n P > 1``
(csl_fem.experiments.lattice_mpi: the distributed lattice gives the serial history bit for bit); ignored serially.
"""
from __future__ import annotations

import math
import time

import numpy as np

from ..geometry.mesostructure import GenerationOptions, generate
from ..geometry.shapes import Box, NotchedCylinder
from ..geometry.sieve import MixDesign
from ..io.results import peak_status
from ..lattice.material import P_E, CSLMaterial
from ..lattice.model import build_model
from ..solver.bcs import Fixed, Platen
from ..solver.loading import PiecewiseLinear
from . import lattice_mpi as lm

__all__ = [
    "FULL", "SMALL", "SMOKE", "SPECIMEN_SETS", "HIST_KEYS", "RUNNERS", "TESTS", "PEAK_DROP", "SOFTEN_GROWTH",
    "SOFTEN_MAX_EXTENSIONS",
    "run_elastic", "run_tension", "run_dogbone", "run_fracture", "run_compression", "end_struts", "crack_location",
    "specimen_cfg",
    "velocity_programme", "wave_speed", "build", "pin_rigid_modes", "platen_pair",
    "platen_curve", "peak", "work_until_drop", "affine_elastic", "affine_fit", "stats", "peak_flags",
]

TESTS = ("elastic", "compression", "tension", "dogbone", "fracture")

#: ``soften_to``: factor by which the final displacement grows when the load has not dropped enough
SOFTEN_GROWTH = 1.6
#: ``soften_to``: at most this many reruns with a larger final displacement
SOFTEN_MAX_EXTENSIONS = 6

# Specimens and loading programmes. Rates are platen speeds (mm/s) at mass_scale = 1.
FULL = {
    "elastic": dict(size=(100.0, 100.0, 100.0), strain=1e-6, ramp_transits=10.0, hold_transits=30.0),
    "compression": dict(size=(100.0, 100.0, 100.0), rate=40.0, d_max=0.28, ramp_transits=10.0),
    "tension": dict(size=(100.0, 100.0, 200.0), rate=4.0, d_max=0.035, ramp_transits=5.0),
    "fracture": dict(diameter=100.0, height=200.0, notch_depth=10.0, notch_width=3.0, rate=8.0,
                     d_slow=0.04, tail_factor=4.0, ramp_transits=5.0, d_max=0.30),
}

SMOKE = {
    "elastic": dict(size=(40.0, 40.0, 40.0), strain=1e-6, ramp_transits=8.0, hold_transits=16.0),
    "compression": dict(size=(40.0, 40.0, 40.0), rate=150.0, d_max=0.20, ramp_transits=5.0),
    "tension": dict(size=(40.0, 40.0, 60.0), rate=20.0, d_max=0.03, ramp_transits=3.0),
    "fracture": dict(diameter=40.0, height=60.0, notch_depth=5.0, notch_width=3.0, rate=20.0,
                     d_slow=0.012, tail_factor=4.0, ramp_transits=3.0, d_max=0.05),
}

#: half-size specimens (1/8 of the volume), the platen speeds of FULL — so the same number of wave transits to
#: the peak (the same quasi-static quality) at about 1/16 of the cost of FULL: calibration iterations and round
#: trips; their properties are those of these specimens (size effect), not of the standard ones
SMALL = {
    "elastic": dict(size=(50.0, 50.0, 50.0), strain=1e-6, ramp_transits=10.0, hold_transits=30.0),
    "compression": dict(size=(50.0, 50.0, 50.0), rate=40.0, d_max=0.14, ramp_transits=10.0),
    "tension": dict(size=(50.0, 50.0, 100.0), rate=4.0, d_max=0.0175, ramp_transits=5.0),
    "fracture": dict(diameter=50.0, height=100.0, notch_depth=5.0, notch_width=3.0, rate=8.0,
                     d_slow=0.02, tail_factor=4.0, ramp_transits=5.0, d_max=0.15),
}
HIST_KEYS = ("time", "bot_disp", "top_disp", "bot_force", "top_force", "W_ext", "E_kin", "W_int", "W_diss_N",
             "W_diss_T", "energy_error")


# =================================================================================================
# helpers: model construction, platens, loading programme
# =================================================================================================
def wave_speed(material: CSLMaterial, mass_scale: float = 1.0) -> float:
    """Wave speed of the matrix √(E_m/ρ) [mm/s]: the time unit of the loading rates."""
    return math.sqrt(material.E_m / (material.density * mass_scale))


def build(shape, seed: int, material: CSLMaterial, mass_scale: float = 1.0, confinement: bool = True,
          mix: MixDesign | None = None, elastic_ends: float | None = None, axis: int = 2):
    """(meso, model, build_seconds) of ``shape`` for ``seed`` and ``mix`` (default: the paper's Section 6 mix).
    ``elastic_ends`` [mm]: the struts within that distance of the two end faces along ``axis`` are kept linear
    elastic (:func:`end_struts`, ``build_model(elastic_struts=…)``); None (default): none."""
    t0 = time.perf_counter()
    meso = generate(shape, mix=mix, options=GenerationOptions(seed=int(seed)))
    elastic = None if elastic_ends is None else end_struts(meso, elastic_ends, axis)
    model = build_model(meso, material, mass_scale=mass_scale, use_confinement=confinement, elastic_struts=elastic)
    return meso, model, time.perf_counter() - t0


def end_struts(meso, depth: float, axis: int = 2):
    """Bool mask (one entry per strut) of the struts whose mid-points lie within ``depth`` [mm] of the two end
    faces of ``meso`` along ``axis`` (the smallest and largest node coordinate): the layers next to glued platens
    that the dogbone keeps elastic (docs/cohesive_reference.md §4)."""
    zm = np.asarray(meso.mid_point)[:, axis]
    z = meso.x[:, axis]
    return (zm < z.min() + depth) | (zm > z.max() - depth)


def crack_location(res, model, meso, axis: int = 2, near: float = 5.0, bin_mm: float = 5.0) -> dict:
    """Where a specimen cracked: the work of the damaged struts (κ > 0, eq. 10) per ``bin_mm`` bin of their
    mid-points along ``axis``. Returns ``crack_band_center_mm`` (the bin holding the most work),
    ``crack_band_work_fraction`` (its share), ``damage_work_near_ends_fraction`` (the share within ``near`` mm of
    the two end faces) and ``near_ends_mm`` = ``near``. Units: mm."""
    from ..lattice.constitutive import S_KAP, S_WN, S_WT
    dam = res.S[:, S_KAP] > 0
    wrk = (res.S[:, S_WN] + res.S[:, S_WT]) * model.area * model.length * dam
    zc = np.asarray(meso.mid_point)[:, axis]
    lo, hi = float(meso.x[:, axis].min()), float(meso.x[:, axis].max())
    bins = np.arange(lo, hi + bin_mm, bin_mm)
    hw, _ = np.histogram(zc, bins=bins, weights=wrk)
    jb = int(np.argmax(hw))
    tot = max(float(wrk.sum()), 1e-300)
    return {"crack_band_center_mm": float(0.5 * (bins[jb] + bins[jb + 1])),
            "crack_band_work_fraction": float(hw[jb] / tot),
            "damage_work_near_ends_fraction": float(wrk[(zc < lo + near) | (zc > hi - near)].sum() / tot),
            "near_ends_mm": float(near)}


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


def velocity_programme(levels, transit, ramp_transits, knots_per_transit=8):
    """Displacement history δ(t) (PiecewiseLinear) of a platen whose speed changes smoothly.

    levels : [(v_1, d_1), (v_2, d_2), ...] — speed v_k (mm/s, signed) until the displacement reaches d_k.
    The speed starts from 0 and every change (0 → v_1, v_1 → v_2, ...) is a half-cosine ramp lasting
    ramp_transits wave transit times, sampled with knots_per_transit knots per transit: a sudden speed
    change Δv would send a stress wave ρcΔv through the specimen (0.05 MPa for 5 mm/s, i.e. ±4 % of the
    peak force of the notched cylinder) that rings undamped; a ramp over n transits reduces it ~n-fold.
    The history continues at the last speed for 10 % beyond t_end, so the solver's last record does not
    carry the reaction impulse of a platen stopping after t_end (eq. 15 uses the speed of the half step
    after t_n). Returns (PiecewiseLinear, t_end).
    """
    T_r = ramp_transits * transit
    ts, ds = [0.0], [0.0]
    v_prev = 0.0
    for v, d_until in levels:
        # ramp v_prev → v over T_r: δ(τ) = v_prev τ + (v − v_prev)/2 (τ − T_r/π sin(πτ/T_r))
        n = max(2, int(math.ceil(ramp_transits * knots_per_transit)))
        t0, d0 = ts[-1], ds[-1]
        for k in range(1, n + 1):
            tau = T_r * k / n
            ts.append(t0 + tau)
            ds.append(d0 + v_prev * tau + 0.5 * (v - v_prev) * (tau - T_r / math.pi * math.sin(math.pi * tau / T_r)))
        if (d_until - ds[-1]) * v <= 0:
            raise ValueError(f"velocity programme: the ramp to {v} mm/s already passes d = {d_until} mm; "
                             "use a longer phase or a shorter ramp")
        ts.append(ts[-1] + (d_until - ds[-1]) / v)
        ds.append(float(d_until))
        v_prev = v
    t_end = ts[-1]
    ts.append(t_end + 0.1 * t_end)
    ds.append(ds[-1] + v_prev * 0.1 * t_end)
    return PiecewiseLinear(tuple(ts), tuple(ds)), t_end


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


def stats(values):
    """(mean, sample sd (n − 1; 0 for one value)) of the finite values, or (None, None) if there are none."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], float)
    if len(v) == 0:
        return None, None
    return float(v.mean()), (float(v.std(ddof=1)) if len(v) > 1 else 0.0)


#: a peak counts as reached once the load has dropped by this fraction after it (issue 13)
PEAK_DROP = 0.10


def peak_flags(F, sign=1.0, drop=None):
    """``peak_reached`` (the load sign·F dropped by ``drop`` = PEAK_DROP after its maximum), the drop after the
    peak and ``peak_is_last_point`` (csl_fem.io.results.peak_status), for the per-seed summaries."""
    st = peak_status(F, PEAK_DROP if drop is None else drop, sign=sign)
    return {"peak_reached": st["peak_reached"], "peak_drop_fraction": st["drop_fraction"],
            "drop_after_peak": st["drop_after_peak"], "peak_is_last_point": st["peak_is_last_point"]}


def _drop_stopper(frac, d_min, sign=1.0):
    """``stop_when`` of the solver: True once sign·F (the mean platen force, as :func:`platen_curve`) has fallen
    below ``frac`` × its running maximum, at a relative platen displacement |δ| ≥ ``d_min`` (mm)."""
    state = {"max": 0.0}

    def stop(row):
        f = sign * 0.5 * (float(row["top_force"]) - float(row["bot_force"]))
        d = abs(float(row["top_disp"]) - float(row["bot_disp"]))
        if f > state["max"]:
            state["max"] = f
        elif state["max"] > 0.0 and d >= d_min and f < frac * state["max"]:
            return f"softening: load below {frac:g} of its peak"
        return None
    return stop


def _until_softening(attempt, d_max, soften_to, d_min, sign=1.0):
    """Run ``attempt(d_max, stop_when)`` (→ solver Result); with ``soften_to`` grow ``d_max`` by SOFTEN_GROWTH
    until the load has dropped below ``soften_to`` × its peak. Returns (result, d_max used, info dict or {})."""
    if soften_to is None:
        return attempt(d_max, None), d_max, {}
    if not (0.0 < soften_to < 1.0):
        raise ValueError(f"soften_to = {soften_to!r} is invalid: it must be a fraction of the peak in (0, 1)")
    n = 0
    while True:
        res = attempt(d_max, _drop_stopper(soften_to, d_min, sign))
        done = res.stopped_by not in ("t_end", "max_steps")
        if done or n >= SOFTEN_MAX_EXTENSIONS:
            break
        d_max *= SOFTEN_GROWTH
        n += 1
    h = res.history
    d_fin = float(h["top_disp"][-1] - h["bot_disp"][-1])
    return res, d_max, {"soften_to": float(soften_to), "softening_established": bool(done),
                        "d_final_mm": d_fin, "n_extensions": int(n)}


# =================================================================================================
# the four tests (one seed each); every function returns (summary dict, curve dict for plots/CSV)
# =================================================================================================
def _common(res, model, meso, wall_build):
    return {"n_struts": int(model.n_struts), "n_nodes": int(model.n_nodes), "n_particles": int(meso.n_particles),
            "n_steps": int(res.n_steps), "dt_s": float(res.dt), "dt_critical_s": float(res.dt_critical),
            "energy_balance_error": float(res.energy_balance_error), "wall_s": float(res.wall_s),
            "build_s": float(wall_build)}


def _quasi_static(hist, k, t_peak, transit):
    Ek = float(hist["E_kin"][k])
    Wi = float(hist["W_int"][k])
    return {"Ek_over_Wint_at_peak": Ek / Wi if Wi > 0 else None, "time_to_peak_s": float(t_peak),
            "transits_to_peak": float(t_peak / transit)}


def run_elastic(seed, cfg, material, mass_scale=1.0, rate=None, confinement=True, solver_dir=None, mix=None,
                lattice_mpi="distributed", **_):
    """E [GPa] and ν of a cube (``cfg["size"]`` mm) compressed to ``cfg["strain"]`` between frictionless platens
    and relaxed (mass-proportional damping) to the static state. Keys: ``E_GPa``, ``nu`` (interior affine fit),
    ``E_layers_GPa``, ``E_platen_GPa``, ``E_affine_GPa``, ``nu_affine``, … Units: N, mm, s, tonne."""
    Lx, Ly, Lz = cfg["size"]
    shape = Box((Lx, Ly, Lz))
    meso, model, tb = build(shape, seed, material, mass_scale, confinement, mix=mix)
    c = wave_speed(material, mass_scale)
    transit = Lz / c
    t_ramp = cfg["ramp_transits"] * transit
    t_end = t_ramp + cfg["hold_transits"] * transit
    d = -cfg["strain"] * Lz  # compression
    # smooth ramp δ(t) = d (1 − cos(π t/t_ramp))/2 (zero speed at both ends: no start/stop impulse, no
    # ringing), then hold; 8 knots per transit time
    nk = max(8, int(8 * cfg["ramp_transits"]))
    tk = np.linspace(0.0, t_ramp, nk + 1)
    hist_top = PiecewiseLinear(tuple(tk) + (t_end,), tuple(d * 0.5 * (1 - np.cos(np.pi * tk / t_ramp))) + (d,))
    bcs = platen_pair(model, meso.nodes_on("z0"), meso.nodes_on("z1"), 2, hist_top, lateral="free")
    # mass-proportional damping ≈ half-critical for the fundamental axial mode (ω_1 = π c / L):
    # the hold phase relaxes to the static solution (damping does no work at rest).
    damping = math.pi * c / Lz
    res = lm.run(lm.solver(model, bcs, t_end, lattice_mpi, damping=damping, output_every=50, out_dir=solver_dir))
    h = res.history
    delta, F = platen_curve(h)
    A = Lx * Ly
    sigma = -F[-1] / A                    # compressive stress > 0
    eps_pl = -delta[-1] / Lz
    U = res.U
    x = model.x
    lo, hi = np.zeros(3), np.array(cfg["size"])
    margin = 0.2 * hi
    inner = np.all((x > lo + margin) & (x < hi - margin), axis=1)
    eps = affine_fit(x[inner], U[inner, :3])
    ezz = -eps[2, 2]
    E_int = sigma / ezz
    nu_int = float(0.5 * (eps[0, 0] + eps[1, 1]) / ezz)
    # two node layers at z = L/4 and 3L/4 (± d_a/2), interior in x and y
    da = (mix if mix is not None else MixDesign()).da
    lat = np.all((x[:, :2] > margin[:2]) & (x[:, :2] < hi[:2] - margin[:2]), axis=1)
    z1, z2 = 0.25 * Lz, 0.75 * Lz
    s1 = lat & (np.abs(x[:, 2] - z1) < da / 2)
    s2 = lat & (np.abs(x[:, 2] - z2) < da / 2)
    eps_layers = -(U[s2, 2].mean() - U[s1, 2].mean()) / (x[s2, 2].mean() - x[s1, 2].mean())
    E_aff, nu_aff = affine_elastic(model, meso.specimen_volume)
    unbalance = abs(h["top_force"][-1] + h["bot_force"][-1]) / abs(h["top_force"][-1])
    out = {
        "seed": seed,
        "E_GPa": E_int / 1e3,
        "nu": nu_int,
        "E_layers_GPa": sigma / eps_layers / 1e3,
        "E_platen_GPa": sigma / eps_pl / 1e3,
        "E_affine_GPa": float(E_aff[2]) / 1e3,
        "nu_affine": nu_aff,
        "stress_MPa": sigma,
        "strain_platen": eps_pl,
        "strain_interior": ezz,
        "n_interior_nodes": int(inner.sum()),
        "interior_margin_mm": float(margin[2]),
        "force_unbalance_top_bottom": float(unbalance),
        "E_kin_over_W_int_end": float(h["E_kin"][-1] / h["W_int"][-1]),
        "damping_per_s": damping,
        "transit_time_s": transit,
        **_common(res, model, meso, tb),
    }
    # displacement profile u_z(z) (bins of d_a/2 over the whole cross-section): steeper near the platens
    bins = np.linspace(0.0, Lz, max(4, int(round(Lz / (da / 2)))) + 1)
    idx = np.clip(np.digitize(x[:, 2], bins) - 1, 0, len(bins) - 2)
    zc = np.array([x[idx == b, 2].mean() if np.any(idx == b) else np.nan for b in range(len(bins) - 1)])
    uz = np.array([U[idx == b, 2].mean() if np.any(idx == b) else np.nan for b in range(len(bins) - 1)])
    curve = {"x": -delta / Lz, "y": -F / A, "xlabel": "platen strain δ/L [-]", "ylabel": "σ = F/A [MPa]",
             "hist": h, "profile": (zc, uz / cfg["strain"] / Lz, eps[2, 2] / cfg["strain"], Lz),
             "final": (eps_pl, ezz, sigma)}
    return out, curve


def run_compression(seed, cfg, material, mass_scale=1.0, rate=None, lateral="fixed", confinement=True,
                    solver_dir=None, mu=None, mix=None, soften_to=None, lattice_mpi="distributed", **_):
    """f_c [MPa] of a cube (``cfg["size"]`` mm) between rigid platens under displacement control (speed
    ``cfg["rate"]`` mm/s to ``cfg["d_max"]`` mm); ``lateral`` "fixed" (glued), "free" or "friction" (``mu``).
    Units: N, mm, s, tonne."""
    Lx, Ly, Lz = cfg["size"]
    meso, model, tb = build(Box((Lx, Ly, Lz)), seed, material, mass_scale, confinement, mix=mix)
    v = float(rate if rate is not None else cfg["rate"])
    transit = Lz / wave_speed(material, mass_scale)

    def attempt(d_max, stop_when):
        hist_top, t_end = velocity_programme([(-v, -d_max)], transit, cfg["ramp_transits"])
        bcs = platen_pair(model, meso.nodes_on("z0"), meso.nodes_on("z1"), 2, hist_top, lateral=lateral,
                          mu=mu if lateral == "friction" else None)
        return lm.run(lm.solver(model, bcs, t_end, lattice_mpi, output_every=100, out_dir=solver_dir,
                                stop_when=stop_when))

    res, d_max, soft = _until_softening(attempt, cfg["d_max"], soften_to, 0.25 * cfg["d_max"], sign=-1.0)
    h = res.history
    delta, F = platen_curve(h)
    A = Lx * Ly
    k, Fp, dp = peak(delta, F, sign=-1.0)
    fric = {}
    if lateral == "friction":
        fric = {"mu": float(mu), "friction_work_Nmm": float(h["bot_friction_work"][-1] + h["top_friction_work"][-1])}
    out = {"seed": seed, "lateral": lateral, **fric, "f_c_MPa": Fp / A, **peak_flags(F, sign=-1.0),
           "peak_force_N": Fp, "peak_disp_mm": dp,
           "peak_strain": dp / Lz, "rate_mm_per_s": v, "strain_rate_per_s": v / Lz,
           "F_end_over_peak": float(-F[-1] / Fp), "d_max_mm": d_max,
           **_quasi_static(h, k, h["time"][k], transit), **_common(res, model, meso, tb), **soft}
    curve = {"x": -delta / Lz, "y": -F / A, "xlabel": "platen strain δ/L [-]", "ylabel": "σ = F/A [MPa]",
             "hist": h, "peak": (dp / Lz, Fp / A)}
    return out, curve


def run_tension(seed, cfg, material, mass_scale=1.0, rate=None, confinement=True, solver_dir=None, mix=None,
                soften_to=None, elastic_ends=None, lattice_mpi="distributed", **_):
    """f_t [MPa] of a prism (``cfg["size"]`` mm, length along z) between glued platens with locked rotation
    (speed ``cfg["rate"]`` mm/s to ``cfg["d_max"]`` mm): f_t = peak force / cross-section. Units: N, mm, s, tonne.

    ``elastic_ends`` [mm] (default None: none): the struts within that distance of each platen are kept elastic
    (a numerical dogbone, :func:`run_dogbone`); the summary then adds ``elastic_ends_mm``, ``n_elastic_struts``
    and where it cracked (:func:`crack_location`, ``near`` = elastic_ends + 5 mm)."""
    Lx, Ly, Lz = cfg["size"]
    if elastic_ends is not None:
        e = float(elastic_ends)
        if not (math.isfinite(e) and 0.0 < e <= Lz / 4):
            raise ValueError(f"elastic_ends = {elastic_ends!r} mm is invalid: it must be > 0 and at most a quarter "
                             f"of the prism's length ({Lz / 4:g} mm), so that half the prism can crack")
    meso, model, tb = build(Box((Lx, Ly, Lz)), seed, material, mass_scale, confinement, mix=mix,
                            elastic_ends=elastic_ends)
    v = float(rate if rate is not None else cfg["rate"])
    transit = Lz / wave_speed(material, mass_scale)

    def attempt(d_max, stop_when):
        hist_top, t_end = velocity_programme([(v, d_max)], transit, cfg["ramp_transits"])
        bcs = platen_pair(model, meso.nodes_on("z0"), meso.nodes_on("z1"), 2, hist_top, lateral="fixed")
        return lm.run(lm.solver(model, bcs, t_end, lattice_mpi, output_every=50, out_dir=solver_dir,
                                stop_when=stop_when))

    res, d_max, soft = _until_softening(attempt, cfg["d_max"], soften_to, 0.25 * cfg["d_max"])
    h = res.history
    delta, F = platen_curve(h)
    A = Lx * Ly
    k, Fp, dp = peak(delta, F)
    # initial (platen) modulus from the first 40 % of the peak force, and the post-peak drop
    pre = (F > 0.05 * Fp) & (F < 0.4 * Fp) & (np.arange(len(F)) < k)
    E_init = float(np.polyfit(delta[pre] / Lz, F[pre] / A, 1)[0]) if pre.sum() >= 3 else None
    out = {"seed": seed, "length_mm": Lz, "f_t_MPa": Fp / A, **peak_flags(F), "peak_force_N": Fp,
           "peak_disp_mm": dp,
           "rate_mm_per_s": v, "strain_rate_per_s": v / Lz, "F_end_over_peak": float(F[-1] / Fp),
           "d_max_mm": d_max, "softening": bool(F[-1] < 0.7 * Fp), "E_platen_initial_GPa": None if E_init is None else E_init / 1e3,
           "W_diss_end_Nmm": float(h["W_diss_N"][-1] + h["W_diss_T"][-1]),
           **_quasi_static(h, k, h["time"][k], transit), **_common(res, model, meso, tb), **soft}
    if elastic_ends is not None:
        out.update({"elastic_ends_mm": float(elastic_ends),
                    "n_elastic_struts": int(end_struts(meso, elastic_ends).sum()),
                    **crack_location(res, model, meso, 2, near=float(elastic_ends) + 5.0)})
    curve = {"x": delta, "y": F / 1e3, "xlabel": "platen displacement δ [mm]", "ylabel": "F [kN]", "hist": h,
             "peak": (dp, Fp / 1e3)}
    return out, curve


def run_dogbone(seed, cfg, material, mass_scale=1.0, rate=None, confinement=True, solver_dir=None, mix=None,
                soften_to=None, elastic_ends=None, lattice_mpi="distributed", **_):
    """Interior tensile strength f_t [MPa] of the tension prism (``cfg``: the ``"tension"`` entry of FULL / SMALL /
    SMOKE) between glued platens with locked rotation, the struts within ``elastic_ends`` mm of each platen kept
    linear elastic — a numerical dogbone: the layer between the rigidly moved surface nodes and the first
    particles cannot crack, so the prism fails in its interior under uniform stress (issue 15; the glued prism of
    :func:`run_tension` cracks in that layer at ≈ 0.77 × this strength, docs/cohesive_reference.md §4).
    f_t = peak force / cross-section. ``elastic_ends`` default: ``cfg["elastic_ends"]`` if given, else the
    maximum aggregate size d_a of ``mix`` (10 mm for the Section 6 mix). Summary: that of :func:`run_tension`
    plus ``test`` = "dogbone", ``elastic_ends_mm``, ``n_elastic_struts``, ``crack_band_center_mm``,
    ``crack_band_work_fraction``, ``damage_work_near_ends_fraction`` (within elastic_ends + 5 mm of the ends).
    Units: N, mm, s, tonne."""
    e = elastic_ends if elastic_ends is not None else \
        cfg.get("elastic_ends", (mix if mix is not None else MixDesign()).da)
    run_cfg = {k: v for k, v in cfg.items() if k != "elastic_ends"}
    out, curve = run_tension(seed, run_cfg, material, mass_scale=mass_scale, rate=rate, confinement=confinement,
                             solver_dir=solver_dir, mix=mix, soften_to=soften_to, elastic_ends=e,
                             lattice_mpi=lattice_mpi)
    return {"test": "dogbone", **out}, curve


def run_fracture(seed, cfg, material, mass_scale=1.0, rate=None, drop=0.02, confinement=True, solver_dir=None,
                 mix=None, soften_to=None, lattice_mpi="distributed", **_):
    """G_F [N/m] of a notched cylinder (``cfg``: diameter, height, notch_depth, notch_width mm) in direct tension
    between glued platens: ``cfg["rate"]`` mm/s to ``cfg["d_slow"]``, then ``tail_factor`` × faster to
    ``cfg["d_max"]``; G_F = ∫F dδ up to the force staying below ``drop`` × peak, over the ligament π(R − a)².
    With ``soften_to`` the run stops at min(soften_to, drop) × peak (the end of the G_F integral).
    Units: N, mm, s, tonne."""
    shape = NotchedCylinder(diameter=cfg["diameter"], height=cfg["height"], notch_depth=cfg["notch_depth"],
                            notch_width=cfg["notch_width"])
    meso, model, tb = build(shape, seed, material, mass_scale, confinement, mix=mix)
    H = cfg["height"]
    transit = H / wave_speed(material, mass_scale)
    v0 = float(rate if rate is not None else cfg["rate"])

    def attempt(d_max, stop_when):
        # v0 through the peak and the steep part of the softening (to d_slow), then tail_factor·v0 in the tail
        hist_top, t_end = velocity_programme([(v0, cfg["d_slow"]), (v0 * cfg["tail_factor"], d_max)],
                                             transit, cfg["ramp_transits"])
        bcs = platen_pair(model, meso.nodes_on("bottom"), meso.nodes_on("top"), 2, hist_top, lateral="fixed")
        return lm.run(lm.solver(model, bcs, t_end, lattice_mpi, output_every=50, out_dir=solver_dir,
                                stop_when=stop_when))

    res, d_max, soft = _until_softening(attempt, cfg["d_max"], None if soften_to is None else min(soften_to, drop),
                                        0.25 * cfg["d_slow"])
    h = res.history
    delta, F = platen_curve(h)
    R = cfg["diameter"] / 2
    A_lig = math.pi * (R - cfg["notch_depth"]) ** 2
    k, Fp, dp = peak(delta, F)
    W, d_end, reached, f_end = work_until_drop(delta, F, frac=drop)
    W_all = float(np.trapz(F, delta))
    D_end = float(h["W_diss_N"][-1] + h["W_diss_T"][-1])
    out = {"seed": seed, "G_F_N_per_m": W / A_lig * 1e3, **peak_flags(F), "ligament_area_mm2": A_lig,
           "work_to_drop_Nmm": W, "d_end_mm": d_end, "drop_fraction": drop, "drop_reached": reached,
           "F_end_over_peak": f_end, "G_F_whole_record_N_per_m": W_all / A_lig * 1e3,
           "G_F_dissipated_N_per_m": D_end / A_lig * 1e3,
           "dissipated_normal_fraction": float(h["W_diss_N"][-1] / D_end) if D_end > 0 else None,
           "peak_force_N": Fp, "peak_disp_mm": dp, "f_t_net_MPa": Fp / A_lig,
           "rate_mm_per_s": v0, "tail_rate_mm_per_s": v0 * cfg["tail_factor"], "d_slow_mm": cfg["d_slow"],
           "d_max_mm": d_max, "notch_depth_mm": cfg["notch_depth"], "notch_width_mm": cfg["notch_width"],
           **_quasi_static(h, k, h["time"][k], transit), **_common(res, model, meso, tb), **soft}
    curve = {"x": delta, "y": F / 1e3, "xlabel": "platen displacement δ [mm]", "ylabel": "F [kN]", "hist": h,
             "peak": (dp, Fp / 1e3), "d_end": d_end, "drop": drop}
    return out, curve


#: the specimen tables by name (``csl-fem calibrate --specimens``)
SPECIMEN_SETS = {"standard": FULL, "small": SMALL, "smoke": SMOKE}


def specimen_cfg(specimens: dict, test: str) -> dict:
    """A copy of the configuration of ``test`` in a specimen table (FULL, SMALL, SMOKE or one like them): its own
    entry, or for "dogbone" without one the table's "tension" prism (the dogbone is that prism with elastic ends)."""
    if test == "dogbone" and "dogbone" not in specimens:
        return dict(specimens["tension"])
    return dict(specimens[test])

RUNNERS = {"elastic": run_elastic, "compression": run_compression, "tension": run_tension,
           "dogbone": run_dogbone, "fracture": run_fracture}
