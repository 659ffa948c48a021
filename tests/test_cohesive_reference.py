"""Verification of the cohesive-crack references (csl_fem.reference.cohesive). Units: N, mm, MPa, N/mm.

(a) elastic CMOD compliance of the FE notched beam vs Tada's handbook formula (S/D = 4);
(b) LEFM limit: the size-effect slope of the cohesive FE peak vs Tada/Srawley's K_I with K_Ic = √(E G_F);
(c) small-size limit: the peak vs the rigid-plastic limit F_pl = 2 f_t b (D − a0)²/S;
(d) cracked-hinge model vs FE for a medium beam; plus energy balance, softening-law algebra, bad input.
Each limit within 2 %.
"""
import math

import numpy as np
import pytest

from csl_fem.reference.cohesive import (SofteningLaw, cracked_hinge_curve, lefm_peak_load, notched_beam_curve,
                                        notched_beam_elastic, plastic_limit_load, tada_cmod_compliance,
                                        tada_k_geometry_factor)

E, NU = 30000.0, 0.2


# ----------------------------------------------------------------------------------------- laws
def test_softening_laws_area_and_shape():
    lin = SofteningLaw.linear(3.0, 0.1)
    assert lin.f_t == 3.0 and lin.w_c == pytest.approx(2 * 0.1 / 3.0) and lin.G_F == pytest.approx(0.1, rel=1e-14)
    bil = SofteningLaw.bilinear_petersson(3.0, 0.1)
    assert bil.G_F == pytest.approx(0.1, rel=1e-14)
    assert bil.stress(0.8 * 0.1 / 3.0) == pytest.approx(1.0)  # the kink at f_t/3
    assert bil.w_c == pytest.approx(3.6 * 0.1 / 3.0)
    assert bil.characteristic_length(E) == pytest.approx(E * 0.1 / 9.0)
    tab = SofteningLaw.tabulated([0, 0.01, 0.03], [2.0, 1.0, 0.0])
    assert tab.G_F == pytest.approx(0.5 * 3 * 0.01 + 0.5 * 1.0 * 0.02)
    assert tab.stress(0.05) == 0.0 and tab.stress(0.005) == pytest.approx(1.5)


@pytest.mark.parametrize("w, s, msg", [
    ([0.001, 0.02], [2.0, 0.0], "w\\[0\\] must be 0"),
    ([0.0, 0.02, 0.02], [2.0, 1.0, 0.0], "increase strictly"),
    ([0.0, 0.02], [2.0, 0.5], "last sigma must be 0"),
    ([0.0, 0.01, 0.02], [2.0, -1.0, 0.0], ">= 0"),
    ([0.0, 0.02], [0.0, 0.0], "f_t"),
    ([0.0, float("nan")], [2.0, 0.0], "finite"),
])
def test_softening_law_rejects_bad_tables(w, s, msg):
    with pytest.raises(ValueError, match=msg):
        SofteningLaw.tabulated(w, s)


def test_bad_geometry_is_named():
    with pytest.raises(ValueError, match="a0_over_D"):
        notched_beam_elastic(100, 1.2, 400, 50, E, NU)
    with pytest.raises(ValueError, match="thickness"):
        notched_beam_elastic(100, 0.5, 400, -1, E, NU)
    with pytest.raises(ValueError, match="mesh_size"):
        notched_beam_elastic(100, 0.5, 400, 50, E, NU, mesh_size=30.0)
    with pytest.raises(ValueError, match="span/D = 4"):
        tada_cmod_compliance(100, 0.5, 250, 50, E)
    with pytest.raises(TypeError, match="SofteningLaw"):
        notched_beam_curve(100, 0.5, 400, 50, E, NU, law=(3.0, 0.1))


# ------------------------------------------------------------------------------- (a) compliance
@pytest.mark.parametrize("alpha", [0.3, 0.5])
def test_a_elastic_cmod_compliance_matches_tada(alpha):
    """Tada's V1 (1 % accurate) vs the Q2 FE, S/D = 4: the default mesh and the first-order (crack-tip
    singularity) Richardson extrapolation of two meshes both within 2 %."""
    D, S, b = 100.0, 400.0, 50.0
    tada = tada_cmod_compliance(D, alpha, S, b, E)
    coarse = notched_beam_elastic(D, alpha, S, b, E, NU, mesh_size=D * (1 - alpha) / 30).cmod_compliance
    fine = notched_beam_elastic(D, alpha, S, b, E, NU, mesh_size=D * (1 - alpha) / 60).cmod_compliance
    assert abs(fine / tada - 1) < 0.02
    assert abs((2 * fine - coarse) / tada - 1) < 0.02
    assert abs(fine / coarse - 1) < 0.01   # converged to 1 %


# ------------------------------------------------------------------------------- (b) LEFM limit
def test_b_lefm_limit_size_effect_slope():
    """For l_ch ≪ D, (E G_F)(b D/F_peak)² = k(α)² D + const (Bažant's size effect: σ_N ∝ (D + D₀)^-½);
    the slope from D = 10 and 20 l_ch gives the LEFM geometry factor k(α) of Tada within 2 %."""
    law = SofteningLaw.linear(3.0, 0.1)
    lch = law.characteristic_length(E)
    b, alpha = 10.0, 0.5
    Z, ratio = [], []
    for r in (10.0, 20.0):
        D = r * lch
        P_lefm = lefm_peak_load(D, alpha, 4 * D, b, E, law.G_F)
        c = notched_beam_curve(D, alpha, 4 * D, b, E, NU, law, mesh_size=lch / 10, n_steps=60,
                               max_cmod=0.5 * law.w_c + 1.2 * tada_cmod_compliance(D, alpha, 4 * D, b, E) * P_lefm)
        Fp = c.peak()[0]
        Z.append(E * law.G_F * (b * D / Fp) ** 2)
        ratio.append(Fp / P_lefm)
    slope = (Z[1] - Z[0]) / (10.0 * lch)
    assert math.sqrt(slope) / tada_k_geometry_factor(alpha, 4.0) == pytest.approx(1.0, abs=0.02)
    assert ratio[0] < ratio[1] < 1.0 and ratio[1] > 0.93   # approaches the LEFM load from below


# ------------------------------------------------------------------------------- (c) plastic limit
def test_c_small_size_plastic_limit():
    """l_ch ≫ D: the peak → F_pl = 2 f_t b (D − a0)²/S (σ_N = 3FS/(2bh²) → 3 f_t); 1 − F/F_pl ∝ √(D/l_ch)."""
    law = SofteningLaw.linear(3.0, 0.1)
    lch = law.characteristic_length(E)
    D, b, alpha = 1e-5 * lch, 10.0, 0.5
    c = notched_beam_curve(D, alpha, 4 * D, b, E, NU, law, mesh_size=D * (1 - alpha) / 30, n_steps=60,
                           max_cmod=0.05 * law.w_c)
    Fp = c.peak()[0]
    F_pl = plastic_limit_load(D, alpha, 4 * D, b, law.f_t)
    assert Fp / F_pl == pytest.approx(1.0, abs=0.02)
    assert Fp <= F_pl * 1.001
    h = D * (1 - alpha)
    assert 3 * Fp * 4 * D / (2 * b * h * h) == pytest.approx(3 * law.f_t, rel=0.02)


# ------------------------------------------------------------------------------- (d) hinge vs FE
@pytest.mark.parametrize("kind", ["linear", "bilinear_petersson"])
def test_d_cracked_hinge_agrees_with_fe(kind):
    """Medium beam (D = 100, a0/D = 0.5, S = 2.5 D, b = 50; E 38.2 GPa, f_t 1.98 MPa, G_F 0.088 N/mm,
    D/l_ch ≈ 0.12): the hinge (s = h/2) and the FE peaks agree within 2 %."""
    Ec, D = 38200.0, 100.0
    law = getattr(SofteningLaw, kind)(1.98, 0.088)
    eb = notched_beam_elastic(D, 0.5, 2.5 * D, 50.0, Ec, NU)
    fe = notched_beam_curve(D, 0.5, 2.5 * D, 50.0, Ec, NU, law, beam=eb, n_steps=120)
    hinge = cracked_hinge_curve(D, 0.5, 2.5 * D, 50.0, Ec, law, elastic=(eb.c_F, eb.d_F))
    assert fe.peak()[0] / hinge.peak()[0] == pytest.approx(1.0, abs=0.02)
    # both below the plastic limit and above the elastic first-cracking load f_t b h²/6 · 4/S
    h = D / 2
    F_el = 4 * law.f_t * 50.0 * h * h / 6 / (2.5 * D)
    for c in (fe, hinge):
        assert F_el < c.peak()[0] < plastic_limit_load(D, 0.5, 2.5 * D, 50.0, law.f_t)


def test_hinge_elastic_branch_is_beam_theory():
    """Before cracking the hinge's moment is E I 2φ/s: the first-cracking load is 4 f_t b h²/(6 S)."""
    law = SofteningLaw.linear(2.0, 0.1)
    hinge = cracked_hinge_curve(100.0, 0.5, 250.0, 50.0, E, law, elastic=(1e-6, 2e-6))
    F_el = 4 * 2.0 * 50.0 * 50.0 ** 2 / 6 / 250.0
    assert hinge.F[10] == pytest.approx(F_el, rel=1e-6)        # φ = φ_el exactly (10th point)
    assert hinge.cmod[10] == pytest.approx(1e-6 * F_el, rel=1e-5)


# ------------------------------------------------------------------------------- energy, curve shape
def test_fe_energy_balance_and_fracture_energy():
    """∫F dδ = cohesive work + bulk strain energy along the whole curve; far past the peak the cohesive work
    approaches G_F b (D − a0) and the load has dropped."""
    law = SofteningLaw.bilinear_petersson(2.0, 0.08)
    D, b = 100.0, 50.0
    c = notched_beam_curve(D, 0.5, 4 * D, b, E, NU, law, n_steps=150, max_cmod=2.5 * law.w_c)
    W = np.concatenate([[0.0], np.cumsum(0.5 * (c.F[1:] + c.F[:-1]) * np.diff(c.deflection))])
    bal = W - c.cohesive_work - c.elastic_energy
    assert np.max(np.abs(bal)) < 0.01 * W[-1]
    assert np.all(np.diff(c.cmod) > 0) and c.F[0] == 0.0
    Fp, cp = c.peak()
    assert c.F[-1] < 0.25 * Fp and c.cmod[0] < cp < c.cmod[-1]
    assert 0.6 * law.G_F * b * D / 2 < c.cohesive_work[-1] <= law.G_F * b * D / 2 * (1 + 1e-9)


# ------------------------------------------------------------------------------- the other specimens
def test_tension_cylinder_uniform_limit_and_compliance():
    """Unnotched cylinder between glued platens (axisymmetric): compliance ≈ (H/2)/(E A) (the glued ends
    stiffen it by ~1 %), and the peak is f_t A (uniform stress; never above it)."""
    from csl_fem.reference.cohesive import cohesive_curve, tension_specimen_elastic
    law = SofteningLaw.bilinear_petersson(2.0, 0.09)
    body = tension_specimen_elastic(100.0, 200.0, 0.0, E, NU, kind="axisymmetric", mesh_size=50 / 30)
    A = math.pi * 50.0 ** 2
    assert body.deflection_compliance * E * A / 100.0 == pytest.approx(1.0, abs=0.02)
    c = cohesive_curve(body, law, n_steps=60)
    assert c.peak()[0] / (law.f_t * A) == pytest.approx(1.0, abs=0.02)
    assert c.peak()[0] <= law.f_t * A * (1 + 1e-9)
    # a notch lowers the net-section strength (stress concentration), but l_ch ≫ ligament keeps it near f_t
    notched = tension_specimen_elastic(100.0, 200.0, 10.0, E, NU, kind="axisymmetric", mesh_size=40 / 30)
    cn = cohesive_curve(notched, law, n_steps=60)
    s_n = cn.peak()[0] / notched.info["net_area_mm2"]
    assert 0.9 * law.f_t < s_n < law.f_t


def test_splitting_disc_centre_stress_matches_hondros():
    """Elastic splitting disc: the tensile stress at the centre under a strip of half-angle α is
    2F/(π D L) (sin 2α − α)/α (Hondros 1959) — read off the ligament reaction of the centre node."""
    from csl_fem.reference.cohesive import splitting_disc_elastic
    Dd, Lt, s = 100.0, 50.0, 15.0
    body = splitting_disc_elastic(Dd, Lt, s, E, NU)
    t_centre = -body.r_F[0] / body.area[0]
    al = math.asin(s / Dd)
    hondros = 2.0 / (math.pi * Dd * Lt) * (math.sin(2 * al) - al) / al
    assert t_centre / hondros == pytest.approx(1.0, abs=0.02)


def test_unnotched_beam_plastic_limit_and_rocker_supports():
    """Modulus of rupture for l_ch ≫ D → 3 f_t (rigid-plastic); rocker support plates shorten the lever arm
    by exactly pad/8 (moment S/4 − pad/8 per unit load) and do not clamp the beam."""
    law = SofteningLaw.linear(3.0, 0.1)
    D = 1e-5 * law.characteristic_length(E)
    c = notched_beam_curve(D, 0.0, 2.5 * D, 10.0, E, NU, law, mesh_size=D / 40, n_steps=60, max_cmod=0.02 * law.w_c)
    mor = 3 * c.peak()[0] * 2.5 * D / (2 * 10.0 * D * D)
    assert mor / law.f_t == pytest.approx(3.0, rel=0.02)
    eb = notched_beam_elastic(50.0, 0.0, 125.0, 50.0, E, NU, load_pad=15.0, support_pad=15.0)
    assert float(np.sum(eb.r_F * eb.y)) == pytest.approx(125.0 / 4 - 15.0 / 8, rel=1e-9)
