"""Four-point-shear problem script (paper Section 6), smoke size. Units: N, mm, s, tonne.

The smoke beam (D = 50 mm, 30 mm thick, c/D = 0.2, full lattice, ≈ 750 nodes) is loaded to failure in-process.
Physics checked: the steel beam is a lever (F_2/F_1 = (x_a − x_1)/(x_2 − x_a) = c/S), equilibrium of the actuator,
the two bearings and the supports, a peak followed by softening with the damage between the notches, the energy
balance; and the JSON keys and output files.
"""
import json

import numpy as np
import pytest

from csl_fem.experiments import four_point_shear as fps


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    d = tmp_path_factory.mktemp("fps")
    js = d / "fps.json"
    assert fps.main(["--smoke", "--json", str(js), "--out", str(d / "o")]) == 0
    s = json.loads(js.read_text())
    run_dir = d / "o" / "D50_c0.2_full_seed1"
    cur = np.genfromtxt(run_dir / "curves.csv", delimiter=",", names=True)
    return s, s["runs"][0], cur, run_dir


def test_json_keys(smoke):
    s, r, _, _ = smoke
    for k in ("peak_loads_kN", "nominal_strength_MPa", "energy_balance_error", "n_struts", "n_steps", "wall_s"):
        assert k in s
    for k in ("F1", "F2", "F"):
        assert s["peak_loads_kN"][k] > 0
    for k in ("peak_F_kN", "peak_F1_kN", "peak_F2_kN", "nominal_strength_MPa", "energy_balance_error", "n_struts",
              "n_steps", "wall_s", "crack_post_peak", "elastic_static"):
        assert k in r


def test_lever_ratio(smoke):
    """F_2/F_1 is the steel beam's lever ratio: exact in the static elastic solution (hinged rocker pads, roller at
    pad 2), within a few % in the dynamic pre-peak record (0.4–0.9 F_peak: horizontal inertia of the specimen held
    by pad 1 is the only deviation)."""
    _, r, cur, _ = smoke
    geo = r["geometry"]
    lever = (geo["x_actuator"] - geo["x_1"]) / (geo["x_2"] - geo["x_actuator"])
    assert lever == pytest.approx(geo["c_over_S"], rel=1e-12)        # F_2/F_1 = c/S = 0.05 for c/D = 0.2
    assert r["elastic_static"]["F2_over_F1"] == pytest.approx(lever, rel=1e-6)
    assert abs(r["elastic_static"]["steel_horizontal_tie_over_F1"]) < 1e-6   # the roller at pad 2 carries no tie
    assert r["F2_over_F1_prepeak"] == pytest.approx(lever, rel=0.05)
    # and the peak forces follow it
    assert r["F2_at_peak_kN"] / r["F1_at_peak_kN"] == pytest.approx(lever, rel=0.1)


def test_equilibrium(smoke):
    """Actuator force = F_1 + F_2 (massless steel beam: round-off) = Σ supports (static: exact; dynamic pre-peak:
    within 1 %, the lattice's inertia)."""
    _, r, cur, _ = smoke
    assert r["steel_self_equilibrium"] < 1e-8
    assert r["elastic_static"]["supports_over_F"] == pytest.approx(1.0, abs=1e-8)
    assert r["equilibrium_error_prepeak"] < 0.01
    F, F1, F2 = cur["F_N"], cur["F1_N"], cur["F2_N"]
    assert np.max(np.abs(F - F1 - F2)) < 1e-6 * F.max()


def test_peak_softening_and_crack(smoke):
    _, r, cur, _ = smoke
    F = cur["F_N"]
    k = int(np.argmax(F))
    assert 0 < k < len(F) - 5
    assert r["F_end_over_peak"] < 0.5                      # softening after the peak
    assert 1.0 < r["nominal_strength_MPa"] < 8.0           # σ_N = F/(bD) of the order of a few f_t
    c = r["crack_post_peak"]
    assert c["dissipation_fraction_within_D/2_of_notches"] > 0.7   # damage localised between the notches
    assert c["connects_notches"]                                    # c/D = 0.2: a crack joins the two notches
    assert r["W_diss_N_end"] > 0 and r["W_diss_T_end"] > 0


def test_energy_balance(smoke):
    s, r, cur, _ = smoke
    assert s["energy_balance_error"] < 1e-3
    assert np.all(np.diff(cur["W_diss_N"] + cur["W_diss_T"]) >= -1e-9)   # dissipation never decreases


def test_outputs(smoke):
    _, _, _, d = smoke
    for f in ("curves.csv", "history.csv", "F1_delta1.png", "F2_delta2.png", "F_delta.png", "energies.png",
              "crack_map.png", "crack_points.csv", "summary.json", "damage_peak/struts.pvd",
              "damage_post_peak/struts.pvd"):
        assert (d / f).exists(), f


def test_partial_static_lever_and_equilibrium():
    """Partial lattice (lattice only around the notches, elastic FE ends): the steel beam and the right end (which
    carries bearing 2) are one assembled operator; the static elastic solution keeps the lever and equilibrium."""
    from csl_fem.fe.coupling import coupled_static_solution
    sc = fps.build_scene(D=50.0, c_over_D=0.4, lattice="partial", seed=2, thickness=30.0)
    st = fps._steel_provider(sc, -1e-3)
    pv = [st] + sc["providers"]
    U = coupled_static_solution(sc["model"], pv)
    for p in pv:
        p.forces(U, 0.0)
    rec = st.record()
    F = -rec["steel_reaction"]
    F1, F2 = rec["steel_bearing_1_P3_y"], rec["steel_end_right_P3_y"]
    R = sum(p.reaction() for p in sc["providers"] if p.name in sc["supports"])
    assert F > 0 and F1 > 0 and F2 > 0
    assert F2 / F1 == pytest.approx(sc["geo"]["c_over_S"], rel=1e-6)       # 0.1 for c/D = 0.4
    assert R == pytest.approx(F, rel=1e-8)
    assert F1 + F2 == pytest.approx(F, rel=1e-8)
