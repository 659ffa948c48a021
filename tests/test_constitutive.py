"""Physics tests of the CSL meso-scale law (paper §4, eqs. 10–13) and of its material constants.

Units: N, mm, s, tonne; stresses MPa, energy densities MPa (= N·mm/mm³), fracture energies N/mm.
Every test asserts a physical or numerical property that a wrong implementation would violate.
"""
import math

import numba
import numpy as np
import pytest

from csl_fem.lattice import constitutive as C
from csl_fem.lattice import material as M
from csl_fem.lattice.constitutive import drive_strut, new_state, stress_update_all, stress_update_all_serial
from csl_fem.lattice.material import CSLMaterial, global_constants, snapback_report, strut_constants

HALF_PI = 0.5 * math.pi
MAT = CSLMaterial.paper_section6()
G = global_constants(MAT)


def strut(mat=MAT, length=10.0, l_a=0.0, **kw):
    """One strut's P row; l_a = 0 gives E = E_m = E_c."""
    return strut_constants(mat, [length], [l_a], [length - l_a], **kw)[0]


def radial_path(omega, eps_max, n=20000, lam=0.0, phi=0.0):
    """Monotonic radial path in direction ω (effective strain 0 → eps_max); shear split on L/M by φ."""
    eps = np.linspace(0.0, eps_max, n + 1)
    c = 0.0 if abs(abs(omega) - HALF_PI) < 1e-15 else math.cos(omega)
    eN = eps * math.sin(omega)
    eT = eps * c / math.sqrt(MAT.alpha)
    path = np.zeros((n + 1, 4))
    path[:, 0] = eN
    path[:, 1] = eT * math.cos(phi)
    path[:, 2] = eT * math.sin(phi)
    path[:, 3] = lam
    return path


def slope_c(mat):
    """c of K_eff = K(sin²ω + c cos²ω): 1/α for slope_plane "euclidean", 1 for "effective" (docs/constitutive.md §2.1)."""
    return 1.0 / mat.alpha if mat.slope_plane == "euclidean" else 1.0


def ref_boundary(mat, p, eps, omega, lam):
    """Independent numpy reading of eq. (10)–(12) at the CURRENT strain (the non-cyclic boundary),
    with K_eff(ω) = K(ω)(sin²ω + c cos²ω) as documented in docs/constitutive.md §2.1."""
    E = p[M.P_E]
    s0 = p[M.P_SCALE] * mat.sigma0(omega)
    w0 = mat.omega_0
    if omega > w0:
        r = (omega - HALF_PI) / (w0 - HALF_PI)
        f = 1.0 / (1.0 + max(-lam / mat.lambda0, 0.0))
        K = -p[M.P_KT] * f * (1.0 - r ** p[M.P_NT])
    else:
        r = (omega + HALF_PI) / (w0 + HALF_PI)
        K = mat.K_c * (1.0 - r ** mat.n_c)
    keff = K * (math.sin(omega) ** 2 + math.cos(omega) ** 2 * slope_c(mat))
    return s0 * math.exp(min(keff / s0 * max(eps - s0 / E, 0.0), 700.0))


# ---------------------------------------------------------------------------------------------
# σ_0(ω), ω_0, eq. (13) sanity values of the spec
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("sf", ["hyperbola_cap", "ldpm_parabola"])
def test_sigma0_anchor_points_and_continuity(sf):
    m = MAT.replace(strength_function=sf)
    assert m.sigma0(HALF_PI) == pytest.approx(m.sigma_t, rel=1e-12)              # (σ_t, 0)
    # ω = 0: effective σ_0 = σ_s/√α, i.e. shear component σ_T = √α σ_0 = σ_s
    assert math.sqrt(m.alpha) * m.sigma0(0.0) == pytest.approx(m.sigma_s, rel=1e-12)
    w0 = m.omega_0
    assert -HALF_PI < w0 < 0.0
    hi = m.sigma0_tension_branch(w0)
    lo = m.sigma0_cap(w0)
    assert hi == pytest.approx(lo, rel=1e-10)
    assert m.sigma0(w0 + 1e-9) == pytest.approx(m.sigma0(w0 - 1e-9), rel=1e-6)  # continuous at ω_0
    assert m.sigma0(-HALF_PI) == pytest.approx(m.sigma_c, rel=1e-12)            # cap apex (−σ_c, 0)


def test_hyperbola_shape_friction_and_cap():
    """Points of σ_0 for ω > ω_0 lie on σ_T² = μ²[(σ_N − σ_a)² − (σ_a − σ_t)²]; shear strength grows
    with compression (friction) with a local slope > μ that decreases towards μ; cap is the ellipse."""
    m = MAT
    w = np.linspace(m.omega_0 + 1e-6, HALF_PI, 400)
    s0 = m.sigma0(w)
    sN, sT = s0 * np.sin(w), math.sqrt(m.alpha) * s0 * np.cos(w)
    sa = m.sigma_a
    np.testing.assert_allclose(sT ** 2, m.mu ** 2 * ((sN - sa) ** 2 - (sa - m.sigma_t) ** 2),
                               rtol=1e-9, atol=1e-9)
    comp = sN < 0
    fric = np.diff(sT[comp]) / np.diff(-sN[comp])      # dσ_T/d(−σ_N), ordered from high to low pressure
    assert np.all(fric > m.mu) and np.all(np.diff(fric) > 0)   # friction slope > μ, → μ with pressure
    assert sT[comp].max() > 3.0 * m.sigma_s                     # strong pressure sensitivity
    wc = np.linspace(-HALF_PI, m.omega_0, 50)
    sc = m.sigma0(wc)
    np.testing.assert_allclose((sc * np.sin(wc) / m.sigma_c) ** 2
                               + (math.sqrt(m.alpha) * sc * np.cos(wc) / (m.beta * m.sigma_c)) ** 2, 1.0,
                               rtol=1e-12)


def test_spec_sanity_values_section6():
    """Spec §4 sanity values with the Section 6 parameters. The spec's numbers use E = E_c = E_m
    (ℓ_t^cr = 2·37000·0.03/2.2² = 458.7 mm), i.e. a strut of pure matrix (ℓ_a = 0)."""
    m = MAT
    assert m.omega_0 == pytest.approx(-0.735, abs=5e-4)
    assert math.degrees(m.omega_0) == pytest.approx(-42.1, abs=0.05)
    assert m.sigma0_at_omega0 == pytest.approx(114.8, abs=0.05)
    assert m.sigma0(0.0) == pytest.approx(13.2, rel=1e-12)
    assert m.lt_cr() == pytest.approx(458.7, abs=0.05)
    assert m.ls_cr() == pytest.approx(203.9, abs=0.05)
    np.testing.assert_allclose(m.n_t([5.0, 10.0, 15.0]), [2.20, 2.25, 2.31], atol=5e-3)
    P = strut_constants(m, [5.0, 10.0, 15.0], [0.0, 0.0, 0.0], [5.0, 10.0, 15.0])
    np.testing.assert_allclose(P[:, M.P_E], m.E_m)
    np.testing.assert_allclose(P[:, M.P_NT], [2.20, 2.25, 2.31], atol=5e-3)
    np.testing.assert_allclose(P[:, M.P_KT], 2 * m.E_m / (m.lt_cr() / np.array([5.0, 10, 15]) - 1), rtol=1e-13)
    np.testing.assert_allclose(P[:, M.P_KS], 2 * m.alpha * m.E_m / (m.ls_cr() / np.array([5.0, 10, 15]) - 1),
                               rtol=1e-13)
    g = global_constants(m)
    assert g[M.G_W0] == m.omega_0 and g[M.G_SW0] == pytest.approx(math.sin(m.omega_0))


def test_series_modulus_and_per_strut_eq13():
    """E = ℓ/(ℓ_a/E_a + ℓ_m/E_m) per strut, and K_t, K_s, n_t of eq. (13) use that strut's E and ℓ."""
    m = MAT
    L = np.array([4.0, 8.0, 12.0, 16.0])
    la = np.array([3.0, 2.0, 9.0, 0.0])
    P = strut_constants(m, L, la, L - la)
    E = L / (la / m.E_a + (L - la) / m.E_m)
    np.testing.assert_allclose(P[:, M.P_E], E, rtol=1e-14)
    assert P[0, M.P_E] > P[1, M.P_E] > m.E_m and P[3, M.P_E] == pytest.approx(m.E_m)
    np.testing.assert_allclose(P[:, M.P_NT], [m.n_t(Li, Ei) for Li, Ei in zip(L, E)], rtol=1e-12)
    assert len(set(np.round(P[:, M.P_NT], 12))) == 4   # genuinely per strut


# ---------------------------------------------------------------------------------------------
# kernel: strengths, fracture energies, hardening, unloading, confinement
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("sf", ["hyperbola_cap", "ldpm_parabola"])
@pytest.mark.parametrize("length,l_a", [(10.0, 0.0), (5.0, 2.0), (15.0, 6.0)])
def test_pure_tension_energy_and_peak(sf, length, l_a):
    m = MAT.replace(strength_function=sf)
    g = global_constants(m)
    p = strut(m, length, l_a)
    eps_f = 40 * m.sigma_t / p[M.P_KT]               # exp(−40): full separation
    r = drive_strut(radial_path(HALF_PI, eps_f, n=40000), p, g)
    assert r["sN"].max() == pytest.approx(m.sigma_t, rel=2e-3)
    assert np.all(r["sL"] == 0) and np.all(r["sM"] == 0)
    assert abs(r["sN"][-1]) < 1e-12 * m.sigma_t
    assert r["D"][-1] * length == pytest.approx(m.G_t, rel=1e-2)
    assert r["D_T"][-1] == 0.0
    assert r["D"][-1] == pytest.approx(r["W"][-1], rel=1e-12)    # full separation: dissipated = work


@pytest.mark.parametrize("sf", ["hyperbola_cap", "ldpm_parabola"])
@pytest.mark.parametrize("phi", [0.0, 0.7, HALF_PI])
def test_pure_shear_energy_and_peak(sf, phi):
    """slope_plane="euclidean": pure shear to full separation dissipates G_s (the paper's §4 statement)."""
    m = MAT.replace(strength_function=sf, slope_plane="euclidean")
    g = global_constants(m)
    length = 10.0
    p = strut(m, length, 3.0)
    # effective softening slope at ω = 0 is K_s/α; σ_0(0) = σ_s/√α
    eps_f = 40 * (m.sigma_s / math.sqrt(m.alpha)) / (p[M.P_KS] / m.alpha)
    r = drive_strut(radial_path(0.0, eps_f, n=40000, phi=phi), p, g)
    assert np.all(r["sN"] == 0)
    assert r["sT"].max() == pytest.approx(m.sigma_s, rel=2e-3)
    assert r["D"][-1] * length == pytest.approx(m.G_s, rel=1e-2)
    assert r["D_N"][-1] == 0.0
    assert r["sT"][-1] < 1e-12 * m.sigma_s


@pytest.mark.parametrize("length,l_a", [(5.0, 2.0), (10.0, 3.0), (15.0, 6.0)])
def test_slope_plane_effective_literal_reading(length, l_a):
    """slope_plane="effective" (the literal reading of eq. 11, docs/constitutive.md §2.1): K(0) = −K_s is the
    slope of the effective curve, so pure shear dissipates ℓ[σ_s²/(2αE) + σ_s²/(αK_s)] per unit area
    (≈ 3.8–3.9 G_s), while pure tension still dissipates G_t and the peaks are unchanged."""
    m = MAT.replace(slope_plane="effective")
    g = global_constants(m)
    p = strut(m, length, l_a)
    E, Ks = p[M.P_E], p[M.P_KS]
    eps_f = 40 * (m.sigma_s / math.sqrt(m.alpha)) / Ks
    r = drive_strut(radial_path(0.0, eps_f, n=40000), p, g)
    closed = length * (m.sigma_s ** 2 / (2 * m.alpha * E) + m.sigma_s ** 2 / (m.alpha * Ks))
    assert r["sT"].max() == pytest.approx(m.sigma_s, rel=2e-3)
    assert r["D"][-1] * length == pytest.approx(closed, rel=1e-2)
    assert 3.5 < r["D"][-1] * length / m.G_s < 4.0
    rt = drive_strut(radial_path(HALF_PI, 40 * m.sigma_t / p[M.P_KT], n=40000), p, g)
    assert rt["D"][-1] * length == pytest.approx(m.G_t, rel=1e-2)
    with pytest.raises(ValueError, match="slope_plane"):
        MAT.replace(slope_plane="diagonal")


@pytest.mark.parametrize("omega", [1.3, 0.9, 0.4, 0.0, -0.3, -0.6, -0.734, -0.74, -1.0, -1.4, -HALF_PI])
def test_kernel_yields_on_sigma0_and_follows_eq10(omega):
    """Along any radial path the stress is elastic up to σ_0(ω) and then equals eq. (10)."""
    p = strut(MAT, 10.0, 4.0)
    E = p[M.P_E]
    s0 = MAT.sigma0(omega)
    r = drive_strut(radial_path(omega, 3.0 * s0 / E, n=3000, lam=-4e-4), p, G)
    el = r["eps"] < s0 / E
    np.testing.assert_allclose(r["sig"][el], E * r["eps"][el], rtol=1e-12)
    ref = np.array([ref_boundary(MAT, p, e, omega, -4e-4) for e in r["eps"][~el]])
    np.testing.assert_allclose(r["sig"][~el], ref, rtol=1e-9)
    np.testing.assert_allclose(r["omega"][1:], omega, atol=1e-12)
    # τ ≡ 0 rule: σ_N = σ sin ω, σ_T = √α σ cos ω
    np.testing.assert_allclose(r["sN"], r["sig"] * math.sin(omega), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(r["sT"], math.sqrt(MAT.alpha) * r["sig"] * math.cos(omega), rtol=1e-12, atol=1e-12)
    # softening for ω > ω_0, hardening for ω ≤ ω_0 (eq. 11)
    if omega > MAT.omega_0 + 1e-3:
        assert r["sig"][-1] < s0
    elif omega < MAT.omega_0 - 1e-3:
        assert r["sig"][-1] > s0


def test_compression_hardening_slope_is_Kc():
    """ω = −π/2: yield at σ_c, initial hardening slope dσ/dε = K(−π/2) = K_c (eq. 11), no softening."""
    p = strut(MAT, 10.0, 4.0)
    E = p[M.P_E]
    e0 = MAT.sigma_c / E
    n = 4000
    r = drive_strut(radial_path(-HALF_PI, 4 * e0, n=n), p, G)
    sig, eps = r["sig"], r["eps"]
    j = np.searchsorted(eps, e0 * (1 + 1e-9))         # first post-yield step
    slope = (sig[j + 1] - sig[j]) / (eps[j + 1] - eps[j])
    assert slope == pytest.approx(MAT.K_c, rel=2e-3)
    assert np.all(np.diff(sig) > 0)                  # hardening all the way
    assert sig[j - 1] <= MAT.sigma_c * (1 + 1e-12) and r["sN"][j - 1] < 0
    # confinement does not touch the compressive branch
    r2 = drive_strut(radial_path(-HALF_PI, 4 * e0, n=n, lam=-5e-3), p, G)
    assert np.array_equal(r2["sig"], sig)


def test_shear_strength_increases_with_precompression():
    """Friction/cohesion: pre-compress (elastic) then shear; the yield point lies on the hyperbola and
    the shear stress at yield grows with the compression."""
    p = strut(MAT, 10.0, 0.0)
    E = p[M.P_E]
    yields = []
    for pre in [0.0, 2.0, 10.0, 30.0]:                 # MPa of pre-compression
        eN = -pre / E
        n = 4000
        eT = np.linspace(0, 6 * MAT.sigma_s / (MAT.alpha * E), n)
        path = np.zeros((n + 50, 4))
        path[:50, 0] = np.linspace(0, eN, 50)
        path[50:, 0] = eN
        path[50:, 1] = eT
        r = drive_strut(path, p, G)
        k = np.nonzero(r["sig"] < E * r["eps"] * (1 - 1e-12))[0][0] - 1   # last elastic step
        sN, sT = r["sN"][k], r["sT"][k]
        assert sN == pytest.approx(-pre, abs=1e-9)
        hyp = MAT.mu ** 2 * ((sN - MAT.sigma_a) ** 2 - (MAT.sigma_a - MAT.sigma_t) ** 2)
        assert sT == pytest.approx(math.sqrt(hyp), rel=2e-3)
        yields.append(sT)
    assert yields[0] == pytest.approx(MAT.sigma_s, rel=2e-3)
    assert np.all(np.diff(yields) > 0)


@pytest.mark.parametrize("omega", [HALF_PI, 0.0, -HALF_PI])
def test_unloading_reloading_elastic_slope_and_rejoin(omega):
    """Documented scheme: unloading/reloading with the ELASTIC slope E in the effective plane (E for σ_N,
    αE for σ_T along a radial path); reloading returns to the same point and then follows eq. (10)."""
    p = strut(MAT, 10.0, 4.0)
    E = p[M.P_E]
    s0 = MAT.sigma0(omega)
    e_peak = s0 / E
    e1 = (1.6 if omega > MAT.omega_0 else 2.0) * e_peak
    n = 2000
    up = np.linspace(0, e1, n + 1)
    r_mono = drive_strut(radial_path(omega, 1.5 * e1, n=3 * n // 2 * 1), p, G)
    sig1 = np.interp(e1, r_mono["eps"], r_mono["sig"])
    drop = 0.5 * sig1 / E                              # partial unloading: stress stays > 0
    eps_path = np.concatenate([up, np.linspace(e1, e1 - drop, 501)[1:], np.linspace(e1 - drop, e1, 501)[1:],
                               np.linspace(e1, 1.5 * e1, n // 2 + 1)[1:]])
    path = np.zeros((eps_path.size, 4))
    path[:, 0] = eps_path * math.sin(omega)
    path[:, 1] = eps_path * (0.0 if omega != 0.0 else 1.0) / math.sqrt(MAT.alpha)
    r = drive_strut(path, p, G)
    iu = slice(n, n + 501)                             # unloading branch incl. its start
    d_sig = np.diff(r["sig"][iu])
    d_eps = np.diff(r["eps"][iu])
    np.testing.assert_allclose(d_sig / d_eps, E, rtol=1e-8)
    if math.cos(omega) > 0.5:
        np.testing.assert_allclose(np.diff(r["sT"][iu]) / np.diff(path[iu, 1]), MAT.alpha * E, rtol=1e-8)
    else:
        np.testing.assert_allclose(np.diff(r["sN"][iu]) / np.diff(path[iu, 0]), E, rtol=1e-8)
    ir = slice(n + 500, n + 1001)                      # reloading branch
    np.testing.assert_allclose(np.diff(r["sig"][ir]) / np.diff(r["eps"][ir]), E, rtol=1e-8)
    assert r["sig"][n + 1000] == pytest.approx(r["sig"][n], rel=1e-10)          # rejoins the boundary
    tail = slice(n + 1001, None)
    ref = np.array([ref_boundary(MAT, p, e, omega, 0.0) for e in r["eps"][tail]])
    np.testing.assert_allclose(r["sig"][tail], ref, rtol=1e-9)                 # then follows eq. (10)
    # the unload–reload loop dissipates nothing (elastic): same D before unloading and after reloading
    assert r["D"][n + 1000] == pytest.approx(r["D"][n], rel=1e-6, abs=1e-15)


def test_no_healing_after_full_unloading():
    """Tension past peak, unload to zero stress and beyond (into compression and back): reloading in
    tension never exceeds the softened stress reached before unloading (history κ)."""
    p = strut(MAT, 10.0, 4.0)
    E = p[M.P_E]
    e1 = 5 * MAT.sigma_t / E
    eps_path = np.concatenate([np.linspace(0, e1, 2001), np.linspace(e1, -e1, 4001)[1:],
                               np.linspace(-e1, 2 * e1, 6001)[1:]])
    path = np.zeros((eps_path.size, 4))
    path[:, 0] = eps_path
    r = drive_strut(path, p, G)
    sig1 = r["sig"][2000]
    assert sig1 < 0.9 * MAT.sigma_t
    back = r["sN"][6001:]
    assert back.max() <= sig1 * (1 + 1e-12)
    comp = r["sN"][2000:6001]
    assert comp.min() == pytest.approx(-E * e1, rel=1e-9)   # crack closes: elastic compression
    # dissipation never decreases (beyond the O(σ Δε) trapezoid error of a step that hits σ = 0)
    assert np.all(np.diff(r["D"]) > -1e-6 * r["D"].max())
    assert r["D"][-1] > r["D"][2000] > 0


def test_confinement_scales_post_peak_slope_by_f():
    """eq. (12): λ < 0 multiplies the softening slope by f(λ) = 1/(1 + ⟨−λ/λ_0⟩); λ ≥ 0 gives f = 1."""
    p = strut(MAT, 10.0, 4.0)
    E = p[M.P_E]
    e0 = MAT.sigma_t / E

    def log_slope(lam, omega=HALF_PI):
        s0 = MAT.sigma0(omega)
        e0w = s0 / E
        r = drive_strut(radial_path(omega, 1.2 * e0w, n=6000, lam=lam), p, G)
        k = np.nonzero(r["eps"] > e0w * 1.05)[0][:2]
        # ln σ_b is exactly linear in ε after the peak: slope K_eff/σ_0
        return s0 * (math.log(r["sig"][k[1]]) - math.log(r["sig"][k[0]])) / (r["eps"][k[1]] - r["eps"][k[0]])

    k0 = log_slope(0.0)
    assert k0 == pytest.approx(-p[M.P_KT], rel=1e-9)
    for lam in [-0.5e-3, -1e-3, -4e-3]:
        f = 1.0 / (1.0 + (-lam / MAT.lambda0))
        assert log_slope(lam) / k0 == pytest.approx(f, rel=1e-9)
    # shear: same factor, unconfined slope c K_s in the effective plane (c = 1 for the default reading)
    ks0 = log_slope(0.0, 0.0)
    assert ks0 == pytest.approx(-p[M.P_KS] * slope_c(MAT), rel=1e-9)
    assert log_slope(-2e-3, 0.0) / ks0 == pytest.approx(1.0 / 3.0, rel=1e-9)
    # λ ≥ 0: bit-identical to λ = 0
    base = drive_strut(radial_path(HALF_PI, 20 * e0, n=2000, lam=0.0), p, G)
    for lam in [1e-6, 1e-3, 0.5]:
        rr = drive_strut(radial_path(HALF_PI, 20 * e0, n=2000, lam=lam), p, G)
        assert np.array_equal(rr["sig"], base["sig"])


# ---------------------------------------------------------------------------------------------
# robustness and random paths
# ---------------------------------------------------------------------------------------------
def _finite(r):
    return all(np.all(np.isfinite(r[k])) for k in ("sN", "sL", "sM", "sig", "omega", "W", "D", "kappa"))


@pytest.mark.parametrize("vec", [(0, 0, 0), (1e-300, 0, 0), (0, 1e-300, -1e-300), (1e-30, 2e-30, -1e-30),
                                 (-3e-20, 1e-21, 0)])
def test_zero_and_tiny_strains(vec):
    p = strut(MAT, 10.0, 4.0)
    E = p[M.P_E]
    path = np.array([[*vec, 0.0], [*vec, -1e-3], [0.0, 0.0, 0.0, 0.0], [*vec, 0.0]])
    r = drive_strut(path, p, G)
    assert _finite(r)
    assert -HALF_PI <= r["omega"].min() and r["omega"].max() <= HALF_PI
    # exact elastic response (strains below ~1e-154, whose square underflows, give exactly 0)
    np.testing.assert_allclose(r["sN"], E * path[:, 0], rtol=1e-12, atol=1e-140)
    np.testing.assert_allclose(r["sL"], MAT.alpha * E * path[:, 1], rtol=1e-12, atol=1e-140)
    assert np.all(r["D"] == 0) or np.abs(r["D"]).max() < 1e-40
    assert r["sig"][2] == 0.0 and r["omega"][2] == HALF_PI


@pytest.mark.parametrize("vec,expect_zero", [((1e3, 0, 0), True), ((0, 1e3, 0), True), ((0, 7e2, -7e2), True),
                                            ((-1e3, 0, 0), False), ((-1e3, 1e3, 1e3), False),
                                            ((1e3, -1e3, 5e2), True)])
def test_huge_strains_no_overflow(vec, expect_zero):
    """Full separation (stress → 0) in tension/shear; compression stays finite (exp argument capped)."""
    p = strut(MAT, 10.0, 4.0)
    n = 200
    path = np.zeros((n, 4))
    path[:, :3] = np.outer(np.linspace(0, 1, n) ** 3, vec)
    r = drive_strut(path, p, G)
    assert _finite(r)
    if expect_zero:
        assert abs(r["sN"][-1]) + r["sT"][-1] < 1e-12
        assert r["D"][-1] == pytest.approx(r["W"][-1], rel=1e-12)
    # jump straight to the huge strain and back
    r2 = drive_strut(np.array([[0, 0, 0, 0.0], [*vec, -1.0], [0, 0, 0, 0], [*vec, 0]]), p, G)
    assert _finite(r2)


def test_random_paths_stay_inside_boundary_and_dissipate():
    """Seeded random smooth strain paths with random confinement: finite, σ ≥ 0, σ ≤ σ_b of eq. (10) at
    the current strain, τ ≡ 0 direction rule, and total dissipation never negative."""
    rng = np.random.default_rng(20050425)
    p = strut(MAT, 10.0, 4.0)
    E = p[M.P_E]
    a = MAT.alpha
    n_checked = 0
    for it in range(60):
        n = 1500
        d = 10 ** rng.uniform(-7, -5.3)
        vel = np.cumsum(rng.normal(size=(n, 3)) * 0.15, 0) + rng.normal(size=3) * 2
        vel /= np.linalg.norm(vel, axis=1)[:, None]
        path = np.zeros((n, 4))
        path[:, :3] = np.cumsum(vel * d, 0)
        path[:, 3] = rng.normal() * 1e-3 + rng.normal(size=n) * 1e-4
        r = drive_strut(path, p, G)
        assert _finite(r)
        assert r["sig"].min() >= 0.0
        sig = r["sig"]
        for k in range(0, n, 7):
            sb = ref_boundary(MAT, p, r["eps"][k], r["omega"][k], path[k, 3])
            assert sig[k] <= sb * (1 + 1e-9) + 1e-12
            n_checked += 1
        eps = r["eps"]
        nz = eps > 0
        np.testing.assert_allclose(r["sN"][nz], sig[nz] * path[nz, 0] / eps[nz], rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(r["sL"][nz], sig[nz] * a * path[nz, 1] / eps[nz], rtol=1e-12, atol=1e-13)
        assert np.all(sig <= E * eps * (1 + 1e-12) + 1e-14)            # never above the elastic line
        w_ref = np.maximum.accumulate(np.abs(r["W"])) + 1e-30
        assert np.all(r["D"] >= -1e-9 * w_ref)
    assert n_checked > 10000


def test_elastic_cycles_store_no_dissipation():
    rng = np.random.default_rng(7)
    p = strut(MAT, 10.0, 4.0)
    path = np.zeros((3000, 4))
    path[:, :3] = np.cumsum(rng.normal(size=(3000, 3)), 0)
    path[:, :3] *= 0.5e-5 / np.abs(path[:, :3]).max()
    r = drive_strut(path, p, G)
    U = 0.5 * (r["sN"] * path[:, 0] + r["sL"] * path[:, 1] + r["sM"] * path[:, 2])
    np.testing.assert_allclose(r["W"], U, rtol=1e-9, atol=1e-18)
    assert np.abs(r["D"]).max() < 1e-12 * U.max()


# ---------------------------------------------------------------------------------------------
# prange version
# ---------------------------------------------------------------------------------------------
def test_prange_equals_serial_bit_for_bit_any_thread_count():
    rng = np.random.default_rng(3)
    n = 4000
    L = rng.uniform(3, 20, n)
    la = L * rng.uniform(0, 0.8, n)
    P = strut_constants(MAT, L, la, L - la)
    steps = [rng.normal(size=(4, n)) * np.array([[3e-4], [3e-4], [3e-4], [1e-3]]) for _ in range(12)]
    cum = np.cumsum(np.array(steps), axis=0)          # (12, 4, n) total strains and λ per step
    results = []
    nthreads = [1, 2] if numba.config.NUMBA_NUM_THREADS >= 2 else [1]
    old = numba.get_num_threads()
    try:
        for mode in ["serial"] + [f"par{t}" for t in nthreads]:
            S = new_state(n)
            out = [np.empty(n) for _ in range(3)]
            hist = []
            for e in cum:
                args = (np.ascontiguousarray(e[0]), np.ascontiguousarray(e[1]), np.ascontiguousarray(e[2]),
                        np.ascontiguousarray(e[3]), P, G, S, *out)
                if mode == "serial":
                    stress_update_all_serial(*args)
                else:
                    numba.set_num_threads(int(mode[3:]))
                    stress_update_all(*args)
                hist.append(np.stack(out).copy())
            results.append((np.array(hist), S.copy()))
    finally:
        numba.set_num_threads(old)
    ref_h, ref_S = results[0]
    assert np.any(ref_S[:, C.S_KAP] > 0)              # the test exercises inelastic struts
    for h, S in results[1:]:
        assert np.array_equal(h, ref_h) and np.array_equal(S, ref_S)
    # and equals the single-strut kernel driven from Python's point of view
    r = drive_strut(np.ascontiguousarray(cum[:, :, 17]), P[17], G)
    assert np.array_equal(r["sN"], ref_h[:, 0, 17])


# ---------------------------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------------------------
BAD = [
    ("E_m", 0.0), ("E_m", -1.0), ("E_m", float("nan")), ("E_a", 0.0), ("E_a", float("inf")),
    ("alpha", 0.0), ("alpha", 1.5), ("alpha", -0.1), ("sigma_t", 0.0), ("sigma_t", -2.0),
    ("sigma_s", 0.0), ("sigma_s", 0.3), ("sigma_s", 100.0), ("G_t", 0.0), ("G_s", -1.0),
    ("lambda0", 0.0), ("sigma_c", 0.0), ("sigma_c", 5.0), ("K_c", -1.0), ("beta", 0.0), ("mu", -0.1),
    ("n_c", 0.0), ("density", 0.0), ("strength_function", "parabola"), ("alpha", "0.25"), ("mu", True),
]


@pytest.mark.parametrize("name,value", BAD)
def test_bad_material_raises_with_parameter_name(name, value):
    with pytest.raises(ValueError) as ei:
        CSLMaterial(**{name: value})
    msg = str(ei.value)
    assert name in msg and "valid" in msg
    assert repr(value) in msg


def test_replace_validates_and_paper_defaults():
    m = MAT.replace(sigma_t=3.0, sigma_s=9.0)
    assert m.sigma_t == 3.0 and m.G_t == MAT.G_t
    with pytest.raises(ValueError, match="lambda0"):
        MAT.replace(lambda0=-1e-3)
    assert CSLMaterial.paper_section6() == CSLMaterial()
    d = CSLMaterial()
    assert (d.E_m, d.E_a, d.alpha, d.sigma_t, d.sigma_s, d.G_t, d.G_s, d.lambda0, d.sigma_c, d.K_c, d.beta,
            d.mu, d.n_c, d.density) == pytest.approx((37000, 111000, 0.25, 2.2, 6.6, 0.03, 0.48, 1e-3, 88.0,
                                                      9620.0, 1.0, 0.2, 2.0, 2.4e-9))


def test_ks_ge_kt_raises_with_count_and_range():
    # G_s = 12 G_t: ℓ_s^cr = 152.9 mm; K_s ≥ K_t for ℓ > (ℓ_s^cr − αℓ_t^cr)/(1 − α) = 51.0 mm
    m = MAT.replace(G_s=12 * MAT.G_t)
    P = strut_constants(m, [10.0, 50.0], [0.0, 0.0], [10.0, 50.0])
    assert np.all(P[:, M.P_KS] < P[:, M.P_KT])
    with pytest.raises(ValueError) as ei:
        strut_constants(m, [10.0, 60.0, 70.0], [0.0, 0.0, 0.0], [10.0, 60.0, 70.0])
    msg = str(ei.value)
    assert "K_s >= K_t" in msg and "2 of 3 struts" in msg and "[60, 70] mm" in msg
    with pytest.raises(ValueError, match="n_t"):
        m.n_t(60.0)
    assert m.n_t(50.0) > 0
    # a material with α ℓ_t^cr > ℓ_s^cr cannot represent any strut
    with pytest.raises(ValueError, match="K_s >= K_t"):
        strut_constants(MAT.replace(G_s=MAT.G_t), [5.0], [0.0], [5.0])


def test_bad_lengths_raise():
    for L, la, lm in [([0.0], [0.0], [0.0]), ([5.0], [-1.0], [6.0]), ([5.0], [2.0], [2.0]),
                      ([5.0], [6.0], [-1.0]), ([np.nan], [0.0], [1.0])]:
        with pytest.raises(ValueError):
            strut_constants(MAT, L, la, lm)
    with pytest.raises(ValueError, match="lcr_ratio_min"):
        strut_constants(MAT, [5.0], [0.0], [5.0], lcr_ratio_min=1.0)


# ---------------------------------------------------------------------------------------------
# snap-back guard
# ---------------------------------------------------------------------------------------------
def test_snapback_guard_counts_and_keeps_fracture_energy():
    L = np.array([10.0, 600.0, 300.0, 12.0])            # 600 > ℓ_t^cr = 458.7; 300 > ℓ_s^cr = 203.9
    P, rep = strut_constants(MAT, L, np.zeros(4), L, return_report=True)
    assert rep["n_treated"] == 2 and list(rep["indices"]) == [1, 2]
    assert rep["length_min"] == 300.0 and rep["length_max"] == 600.0 and rep["scale_min"] < 1.0
    assert snapback_report(P)["n_treated"] == 2
    assert np.all(P[[0, 3], M.P_SCALE] == 1.0)
    assert np.all(P[:, M.P_KT] > 0) and np.all(P[:, M.P_KS] > 0) and np.all(P[:, M.P_KS] < P[:, M.P_KT])
    E = P[:, M.P_E]
    assert np.all(MAT.lt_cr(E) / P[:, M.P_SCALE] ** 2 >= M.DEFAULT_LCR_RATIO_MIN * L * (1 - 1e-12))
    for i in (1, 2):
        p = P[i]
        st = p[M.P_ST]
        assert st < MAT.sigma_t
        r = drive_strut(radial_path(HALF_PI, 40 * st / p[M.P_KT], n=40000), p, G)
        assert r["sN"].max() == pytest.approx(st, rel=2e-3)
        assert r["D"][-1] * L[i] == pytest.approx(MAT.G_t, rel=1e-2)     # G_t per unit area kept
        ss0 = p[M.P_SS] / math.sqrt(MAT.alpha)
        r = drive_strut(radial_path(0.0, 40 * ss0 / (p[M.P_KS] * slope_c(MAT)), n=40000), p, G)
        ss = p[M.P_SS]                                                       # and the shear energy
        closed = L[i] * (ss ** 2 / (2 * MAT.alpha * p[M.P_E]) + ss ** 2 / (MAT.alpha * slope_c(MAT) * p[M.P_KS]))
        assert r["D"][-1] * L[i] == pytest.approx(closed, rel=1e-2)
        if MAT.slope_plane == "euclidean":
            assert closed == pytest.approx(MAT.G_s, rel=1e-9)
    # the guard scales the whole σ_0 (also the cap), so ω_0 is unchanged
    p = P[1]
    e0c = p[M.P_SCALE] * MAT.sigma_c / p[M.P_E]
    r = drive_strut(radial_path(-HALF_PI, 1.5 * e0c, n=300), p, G)
    assert r["sig"][-1] < 0.99 * p[M.P_E] * r["eps"][-1]                       # yielded at s·σ_c
    assert r["sig"][-1] == pytest.approx(ref_boundary(MAT, p, r["eps"][-1], -HALF_PI, 0.0), rel=1e-9)
    assert p[M.P_SCALE] * MAT.sigma0(MAT.omega_0) == pytest.approx(
        p[M.P_SCALE] * MAT.sigma0_tension_branch(MAT.omega_0), rel=1e-10)
