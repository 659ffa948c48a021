"""CSL meso-scale constitutive law (Cusatis, Bažant & Cedolin 2005, §4) as small Numba kernels.

Units everywhere: N, mm, s, tonne.  Stresses in MPa, strains dimensionless, energy densities in
MPa = N·mm/mm³ (multiply by A_p ℓ for N·mm per strut), angles in rad.

The law, equation by equation (paper numbering; [R] = reconstructed, see docs/constitutive.md):

* Elastic: σ_N = E ε_N, σ_L = αE ε_L, σ_M = αE ε_M, E per strut (series coupling, §4).
* Effective quantities (§3): ε_T = √(ε_L² + ε_M²), ε = √(ε_N² + α ε_T²), tan ω = ε_N/(√α ε_T);
  σ_N = σ ε_N/ε, σ_L = σ α ε_L/ε, σ_M = σ α ε_M/ε (τ ≡ 0). sin ω = ε_N/ε and cos ω = √α ε_T/ε are
  computed directly from the strains; ω itself (one atan2) only when the slope K(ω) is needed.
* Boundary, eq. (10): σ_b = σ_0(ω) exp{K_eff(ω)/σ_0(ω) ⟨ε_b − σ_0(ω)/E⟩}.
* σ_0(ω) [R]: hyperbola through (σ_t, 0), (0, σ_s) with asymptote slope μ for ω > ω_0 (or the LDPM
  parabola = its μ → 0 limit), elliptical cap σ_c/√(sin²ω + α cos²ω/β²) for ω ≤ ω_0.
* K(ω), eq. (11), with f(λ) of eq. (12) on the tensile branch and K_t, K_s, n_t of eq. (13).
  [R] K_eff(ω) = K(ω)·(sin²ω + c cos²ω) is the slope in the effective plane of eq. (10): c = 1 for
  ``slope_plane="effective"`` (default, the literal reading; reproduces Table 1's G_F), c = 1/α for
  "euclidean" (K a slope in the (ε_N, ε_T) plane; pure shear dissipates exactly G_s). docs/constitutive.md §2.1.
* History [R] (LDPM-style stress–strain boundary): elastic predictor in the effective plane,
  σ_trial = σ_old + E(ε − ε_old), σ = min(max(σ_trial, 0), σ_b). Softening side (ω > ω_0):
  ε_b − ε_0 is the history variable κ = max over the past of ⟨ε − σ_0(ω)/E⟩ (maximum inelastic
  effective strain), so a crack never heals. Hardening side (ω ≤ ω_0): ε_b = current ε.
  Unloading and reloading therefore follow the ELASTIC slope E in the effective plane (per component
  E for σ_N, αE for σ_L, σ_M along a radial path).
* Energy densities: trapezoidal work per component, W_N = Σ ½(σ_N⁰+σ_N¹)Δε_N, W_T likewise with
  σ_L, σ_M; dissipated D_N = W_N − σ_N²/(2E), D_T = W_T − (σ_L² + σ_M²)/(2αE) (recoverable energy
  for elastic unloading), so D = W at full separation.

Arrays
------
P : (n, ≥ NPK) per-strut constants (``material.strut_constants``; only the first NPK columns are read), g : (NG,) ``material.global_constants``,
S : (n, NS) state, columns S_* below, ``new_state(n)`` gives the virgin state (zeros).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..jit import twins
from . import material as _mat

__all__ = [
    "stress_update", "needs_confinement", "stress_update_all", "stress_update_all_serial", "new_state", "drive_strut",
    "omega_of", "S_EN", "S_EL", "S_EM", "S_SIG", "S_KAP", "S_WN", "S_WT", "NS", "EPS_TINY", "state_fields",
]

# ------------------------------------------------------------------------------ state columns
S_EN = 0    #: ε_N at the last update
S_EL = 1    #: ε_L at the last update
S_EM = 2    #: ε_M at the last update
S_SIG = 3   #: effective stress σ at the last update [MPa]
S_KAP = 4   #: κ = max ⟨ε − σ_0(ω)/E⟩ reached on the softening side (ω > ω_0) — damage history
S_WN = 5    #: work density, normal part ∫σ_N dε_N [MPa]
S_WT = 6    #: work density, tangential part ∫(σ_L dε_L + σ_M dε_M) [MPa]
NS = 7
#: Not stored (functions of the state, bit-identical to what the update computes — ``state_fields``):
#: ε = √(ε_N² + α(ε_L² + ε_M²)); σ_N = σ ε_N/ε, σ_L,M = σ α ε_L,M/ε (τ ≡ 0); D_N = W_N − σ_N²/(2E),
#: D_T = W_T − (σ_L² + σ_M²)/(2αE) (dissipated densities = work − recoverable elastic energy).

#: Effective strains at or below this are treated as exactly zero (stress 0, ω := π/2).
EPS_TINY = 1e-150

_HALF_PI = 0.5 * math.pi
_EXP_MAX = 700.0  # cap of the (hardening) exponent: no overflow in exp

# Local copies of the column layout of material.py. Numba's on-disk cache only watches THIS file, so
# the layout is frozen here and checked against material.py at import (a change there without a
# change here fails loudly instead of running stale machine code).
_P_E, _P_INV_E, _P_KT, _P_NT, _P_SCALE = 0, 1, 2, 3, 4
(_G_ALPHA, _G_INV_ALPHA, _G_SIGS2, _G_HB, _G_MU2, _G_SIGC, _G_CAPA, _G_KC, _G_NC, _G_INV_LAM0,
 _G_SW0, _G_IW0T, _G_IW0C, _G_SLOPEC, _G_SIG0MIN) = 0, 1, 4, 5, 6, 7, 8, 11, 12, 14, 16, 17, 18, 20, 21
assert (_P_E, _P_INV_E, _P_KT, _P_NT, _P_SCALE) == (_mat.P_E, _mat.P_INV_E, _mat.P_KT, _mat.P_NT,
                                                    _mat.P_SCALE), "P_* layout changed in material.py"
assert (_G_ALPHA, _G_INV_ALPHA, _G_SIGS2, _G_HB, _G_MU2, _G_SIGC, _G_CAPA, _G_KC, _G_NC, _G_INV_LAM0,
        _G_SW0, _G_IW0T, _G_IW0C, _G_SLOPEC, _G_SIG0MIN) == (_mat.G_ALPHA, _mat.G_INV_ALPHA, _mat.G_SIGS2, _mat.G_HB, _mat.G_MU2,
                                      _mat.G_SIGC, _mat.G_CAPA, _mat.G_KC, _mat.G_NC, _mat.G_INV_LAM0,
                                      _mat.G_SW0, _mat.G_IW0T, _mat.G_IW0C, _mat.G_SLOPEC, _mat.G_SIG0MIN), "G_* layout changed in material.py"

_JIT = dict(cache=True, error_model="numpy", nogil=True)


def new_state(n_struts: int) -> np.ndarray:
    """Virgin state array, shape (n_struts, NS), float64 zeros (unstrained, undamaged, no energy)."""
    return np.zeros((int(n_struts), NS), dtype=np.float64)


@njit(**_JIT)
def omega_of(eN, eL, eM, alpha):
    """Coupling strain ω = atan2(ε_N, √α ε_T) ∈ [−π/2, π/2] [rad] (§3); ω := π/2 at ε = 0."""
    aeT = math.sqrt(alpha * (eL * eL + eM * eM))
    if math.sqrt(eN * eN + aeT * aeT) <= EPS_TINY:
        return _HALF_PI
    return math.atan2(eN, aeT)


@njit(**_JIT, inline="always")
def needs_confinement(eN, eL, eM, p, g, s):
    """True if this step's update may use f(λ) of eq. (12): the strut has softened before (κ > 0) or its effective
    strain exceeds the smallest elastic limit of the softening side, s·min σ_0/E. Otherwise λ cannot enter
    ``stress_update`` (f multiplies only the post-peak slope), and the caller may pass any λ — the force kernel
    then skips the tetrahedra gather. Conservative: it may say True where λ is not used, never the reverse."""
    if s[S_KAP] > 0.0:
        return True
    eps2 = eN * eN + g[_G_ALPHA] * (eL * eL + eM * eM)
    lim = p[_P_SCALE] * g[_G_SIG0MIN] * p[_P_INV_E]
    return eps2 > lim * lim

@njit(**_JIT)
def stress_update(eN, eL, eM, lam, p, g, s):
    """One strut, one step: new total strains → stresses; state row ``s`` updated in place.

    Parameters
    ----------
    eN, eL, eM : float
        Total normal / shear strains at the end of the step (eqs. 4–6) [-].
    lam : float
        Confinement strain λ of eq. (12) [-] (λ < 0 = confined; λ ≥ 0 gives f = 1).
    p : float64[NP]
        This strut's row of ``material.strut_constants``.
    g : float64[NG]
        ``material.global_constants``.
    s : float64[NS]
        This strut's state row (columns S_*), read and overwritten.

    Returns
    -------
    (σ_N, σ_L, σ_M) [MPa].

    Algorithm: effective strain ε and direction (sin ω, cos ω); elastic predictor
    σ_trial = σ_old + E(ε − ε_old); boundary σ_b of eq. (10) with σ_0(ω) (hyperbola/parabola or cap),
    K_eff(ω) from eqs. (11)–(13) (see module docstring) and the history κ on the softening side;
    σ = min(max(σ_trial, 0), σ_b); components by the τ ≡ 0 rule; trapezoidal energies.
    No allocation; the exp/atan2/pow calls are made only when the strut is beyond its elastic limit.
    """
    alpha = g[_G_ALPHA]
    E = p[_P_E]
    inv_e = p[_P_INV_E]
    ae_t2 = alpha * (eL * eL + eM * eM)
    eps = math.sqrt(eN * eN + ae_t2)
    sae_t = math.sqrt(ae_t2)
    if eps > EPS_TINY:
        inv = 1.0 / eps
        sw = eN * inv          # sin ω
        cw = sae_t * inv       # cos ω ≥ 0
    else:
        eps = 0.0
        inv = 0.0
        sw = 1.0               # ω := π/2 (stress is 0 here anyway)
        cw = 0.0
    scale = p[_P_SCALE]
    kap = s[S_KAP]

    if sw > g[_G_SW0]:
        # ---- ω > ω_0: hyperbola (or parabola) branch of σ_0, softening, eq. (11) second line
        ss2 = g[_G_SIGS2]
        B = g[_G_HB] * sw
        A = alpha * cw * cw - g[_G_MU2] * sw * sw
        disc = B * B + 4.0 * A * ss2
        if disc < 0.0:
            disc = 0.0
        sig0 = scale * (2.0 * ss2 / (B + math.sqrt(disc)))
        x = eps - sig0 * inv_e
        if x > kap:
            kap = x
        if kap > 0.0:
            omega = math.atan2(eN, sae_t) if eps > 0.0 else _HALF_PI
            r = (_HALF_PI - omega) * g[_G_IW0T]        # (ω − π/2)/(ω_0 − π/2) ∈ [0, 1]
            if r > 1.0:
                r = 1.0
            elif r < 0.0:
                r = 0.0
            q = -lam * g[_G_INV_LAM0]
            fl = 1.0 / (1.0 + q) if q > 0.0 else 1.0   # eq. (12)
            K = -p[_P_KT] * fl * (1.0 - r ** p[_P_NT])  # eq. (11), K ≤ 0
            keff = K * (sw * sw + cw * cw * g[_G_SLOPEC])
            sigb = sig0 * math.exp(keff * kap / sig0)  # exponent ≤ 0: no overflow, → 0 at separation
        else:
            sigb = sig0
    else:
        # ---- ω ≤ ω_0: elliptical cap, hardening, eq. (11) first line, boundary at current ε
        sig0 = scale * (g[_G_SIGC] / math.sqrt(sw * sw + g[_G_CAPA] * cw * cw))
        x = eps - sig0 * inv_e
        if x > 0.0:
            omega = math.atan2(eN, sae_t)
            r = (omega + _HALF_PI) * g[_G_IW0C]        # (ω + π/2)/(ω_0 + π/2) ∈ [0, 1]
            if r > 1.0:
                r = 1.0
            elif r < 0.0:
                r = 0.0
            K = g[_G_KC] * (1.0 - r ** g[_G_NC])      # ≥ 0
            keff = K * (sw * sw + cw * cw * g[_G_SLOPEC])
            arg = keff * x / sig0
            if arg > _EXP_MAX:
                arg = _EXP_MAX
            sigb = sig0 * math.exp(arg)
        else:
            sigb = sig0

    # last state: ε and the components of σ are recomputed from the stored strains and σ exactly as they were
    # computed when stored (same expressions, same rounding)
    eN0 = s[S_EN]
    eL0 = s[S_EL]
    eM0 = s[S_EM]
    sig_old = s[S_SIG]
    eps0 = math.sqrt(eN0 * eN0 + alpha * (eL0 * eL0 + eM0 * eM0))
    if eps0 > EPS_TINY:
        fac0 = sig_old * (1.0 / eps0)
    else:
        eps0 = 0.0
        fac0 = sig_old * 0.0
    sN0 = fac0 * eN0
    sL0 = fac0 * alpha * eL0
    sM0 = fac0 * alpha * eM0

    sig = sig_old + E * (eps - eps0)                   # elastic predictor (effective plane)
    if sig < 0.0:
        sig = 0.0
    if sig > sigb:
        sig = sigb

    fac = sig * inv
    sN = fac * eN
    sL = fac * alpha * eL
    sM = fac * alpha * eM

    wn = s[S_WN] + 0.5 * (sN + sN0) * (eN - eN0)
    wt = s[S_WT] + 0.5 * (sL + sL0) * (eL - eL0) + 0.5 * (sM + sM0) * (eM - eM0)
    s[S_EN] = eN
    s[S_EL] = eL
    s[S_EM] = eM
    s[S_SIG] = sig
    s[S_KAP] = kap
    s[S_WN] = wn
    s[S_WT] = wt
    return sN, sL, sM


def _update_all(eN, eL, eM, lam, P, g, S, sN, sL, sM):
    """``stress_update`` for every strut (strut i reads/writes only row i of S and entry i of sN, sL, sM — no
    races, result independent of the thread count).

    eN, eL, eM, lam : float64[n]; P : float64[n, NP]; g : float64[NG]; S : float64[n, NS] (in place);
    sN, sL, sM : float64[n] outputs [MPa]."""
    n = eN.shape[0]
    for i in prange(n):
        a, b, c = stress_update(eN[i], eL[i], eM[i], lam[i], P[i], g, S[i])
        sN[i] = a
        sL[i] = b
        sM[i] = c


# one source, two compilations: prange runs as range in the serial reference
stress_update_all_serial, stress_update_all = twins(_update_all, **_JIT)     # (csl_fem.jit: own cache entries)


@njit(**_JIT)
def _drive(path, p, g, s, out):
    alpha = g[_G_ALPHA]
    for k in range(path.shape[0]):
        eN = path[k, 0]
        eL = path[k, 1]
        eM = path[k, 2]
        sN, sL, sM = stress_update(eN, eL, eM, path[k, 3], p, g, s)
        out[k, 0] = sN
        out[k, 1] = sL
        out[k, 2] = sM
        e = math.sqrt(eN * eN + alpha * (eL * eL + eM * eM))
        out[k, 3] = e if e > EPS_TINY else 0.0
        out[k, 4] = s[S_SIG]
        out[k, 5] = omega_of(eN, eL, eM, alpha)
        out[k, 6] = s[S_KAP]
        out[k, 7] = s[S_WN]
        out[k, 8] = s[S_WT]
        out[k, 9] = s[S_WN] - 0.5 * sN * sN * p[_P_INV_E]
        out[k, 10] = s[S_WT] - 0.5 * (sL * sL + sM * sM) * p[_P_INV_E] * g[_G_INV_ALPHA]


def state_fields(S, P, g) -> dict:
    """The quantities the compact state implies, per strut (numpy; the same expressions as the kernel, so the values
    are bit-identical to what the update computed): eN, eL, eM, eps, sig, kap, sN, sL, sM [MPa], WN, WT, DN, DT
    [MPa = N·mm/mm³] (dissipated = work − recoverable elastic energy). S (n, NS), P (n, ≥ NPK), g (NG,)."""
    S = np.asarray(S)
    alpha = g[_G_ALPHA]
    eN, eL, eM, sig = S[:, S_EN], S[:, S_EL], S[:, S_EM], S[:, S_SIG]
    eps = np.sqrt(eN * eN + alpha * (eL * eL + eM * eM))
    big = eps > EPS_TINY
    with np.errstate(divide="ignore", invalid="ignore"):
        fac = np.where(big, sig * (1.0 / np.where(big, eps, 1.0)), sig * 0.0)
    eps = np.where(big, eps, 0.0)
    sN, sL, sM = fac * eN, fac * alpha * eL, fac * alpha * eM
    inv_e = P[:, _P_INV_E]
    WN, WT = S[:, S_WN], S[:, S_WT]
    return {"eN": eN, "eL": eL, "eM": eM, "eps": eps, "sig": sig, "kap": S[:, S_KAP], "sN": sN, "sL": sL, "sM": sM,
            "WN": WN, "WT": WT, "DN": WN - 0.5 * sN * sN * inv_e,
            "DT": WT - 0.5 * (sL * sL + sM * sM) * inv_e * g[_G_INV_ALPHA]}


def drive_strut(path, p_row, g, state=None) -> dict:
    """Drive one strut along a strain path — the way the law is tested and plotted.

    Parameters
    ----------
    path : array (n_steps, 4)
        Rows (ε_N, ε_L, ε_M, λ): total strains [-] and confinement strain [-] at each step.
    p_row : float64[NP]
        One row of ``material.strut_constants``.
    g : float64[NG]
        ``material.global_constants``.
    state : float64[NS], optional
        Starting state (copied; default virgin).

    Returns
    -------
    dict of float64 arrays (n_steps,): eN, eL, eM, lam, sN, sL, sM, sT [MPa], eps, sig [MPa], omega [rad],
    kappa, W_N, W_T, D_N, D_T, W, D, U_el (= W − D) [MPa = N·mm/mm³], and 'state' (final state row).
    """
    path = np.ascontiguousarray(path, dtype=np.float64)
    if path.ndim != 2 or path.shape[1] != 4:
        raise ValueError(f"drive_strut: path must have shape (n_steps, 4), got {path.shape}")
    p = np.ascontiguousarray(p_row, dtype=np.float64).ravel()
    g = np.ascontiguousarray(g, dtype=np.float64)
    s = np.zeros(NS) if state is None else np.array(state, dtype=np.float64).ravel()
    out = np.empty((path.shape[0], 11))
    _drive(path, p, g, s, out)
    res = {"eN": path[:, 0].copy(), "eL": path[:, 1].copy(), "eM": path[:, 2].copy(), "lam": path[:, 3].copy()}
    for j, name in enumerate(("sN", "sL", "sM", "eps", "sig", "omega", "kappa", "W_N", "W_T", "D_N", "D_T")):
        res[name] = out[:, j].copy()
    res["sT"] = np.hypot(res["sL"], res["sM"])
    res["W"] = res["W_N"] + res["W_T"]
    res["D"] = res["D_N"] + res["D_T"]
    res["U_el"] = res["W"] - res["D"]
    res["state"] = s
    return res
