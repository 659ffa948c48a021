"""Smoke runs of the four calibration problems (problems/calibration.py --smoke), in-process.

Tiny specimens (40 mm cubes, a 40 × 40 × 60 prism, a Ø40 × 60 notched cylinder), so the numbers are not the
paper's Table 1 values; the assertions check physics that a broken solver, boundary condition or
post-processing would violate. Units: N, mm, s, tonne (MPa, GPa, N/m as in the JSON keys).
"""
import json
import math
import os

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


from csl_fem.experiments import calibration as cal  # noqa: E402


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    d = tmp_path_factory.mktemp("calibration")
    out = {}
    for t in cal.TESTS:
        js = d / f"{t}.json"
        out[t] = cal.run(t, seeds=[1], smoke=True, json_path=str(js), out=str(d / "out"), verbose=False)
        out[t + "_file"] = json.loads(js.read_text())
    out["dir"] = d
    return out


COMMON_KEYS = ("test", "mean", "std", "per_seed", "wall_s", "n_steps", "n_struts", "energy_balance_error",
               "paper", "deviation", "command", "specimen", "material")


@pytest.mark.parametrize("test,key", [("elastic", "E_GPa"), ("compression", "f_c_MPa"), ("tension", "f_t_MPa"),
                                      ("fracture", "G_F_N_per_m")])
def test_json_keys_present(smoke, test, key):
    js = smoke[test + "_file"]
    for k in COMMON_KEYS:
        assert k in js, f"{test}: key {k!r} missing from the JSON summary"
    assert key in js and key in js["mean"] and key in js["std"]
    assert math.isfinite(js[key])
    for r in js["per_seed"]:
        for k in ("seed", key, "wall_s", "n_steps", "n_struts", "energy_balance_error"):
            assert k in r, f"{test}: per-seed key {k!r} missing"
        assert r["n_steps"] > 0 and r["n_struts"] > 100
    assert js["wall_s"] > 0


@pytest.mark.parametrize("test", cal.TESTS)
def test_energy_balance(smoke, test):
    # explicit dynamics with trapezoidal energy bookkeeping: the balance must close to a few per cent
    assert smoke[test]["energy_balance_error"] < 0.03


def test_outputs_written(smoke):
    out = smoke["dir"] / "out"
    for t in cal.TESTS:
        assert (out / f"calibration_{t}_smoke.png").stat().st_size > 5000
    csv = (out / "tension_seed1.csv").read_text().splitlines()
    assert csv[0].startswith("time,") and len(csv) > 20


def test_elastic(smoke):
    r = smoke["elastic"]["per_seed"][0]
    # static state reached (damped relaxation): top and bottom platen forces balance, no kinetic energy left
    assert r["force_unbalance_top_bottom"] < 1e-3
    assert r["E_kin_over_W_int_end"] < 1e-3
    # the interior modulus lies in a broad band around the affine (Voigt) estimate of the same lattice
    assert 0.7 * r["E_affine_GPa"] < r["E_GPa"] < 1.3 * r["E_affine_GPa"]
    # surface layer of zero-radius nodes (all-matrix struts): the platen-based modulus is the softer one
    assert r["E_platen_GPa"] < r["E_GPa"]
    # α = 0.25 gives ν ≈ 0.18; affine ν = (1 − α)/(4 + α) = 0.176 for an isotropic lattice
    assert 0.10 < r["nu"] < 0.28
    assert abs(r["nu_affine"] - 0.75 / 4.25) < 0.03
    # order of magnitude of concrete: 20–60 GPa
    assert 20.0 < r["E_GPa"] < 60.0


def test_compression(smoke):
    c = smoke["compression"]
    glued = [r for r in c["per_seed"] if r["lateral"] == "fixed"][0]
    free = [r for r in c["per_seed"] if r["lateral"] == "free"][0]
    ft = smoke["tension"]["f_t_MPa"]
    # compression is much stronger than tension, and platen friction (glued) confines the cube
    assert glued["f_c_MPa"] > 5 * ft
    assert glued["f_c_MPa"] > free["f_c_MPa"]
    assert free["f_c_MPa"] > ft
    # a peak inside the record, then the force drops
    assert free["F_end_over_peak"] < 0.9
    # loading slow compared with the wave transit time
    assert glued["transits_to_peak"] > 20 and glued["Ek_over_Wint_at_peak"] < 0.02


def test_compression_with_coulomb_friction_platens(smoke):
    """Coulomb-friction platens bracket f_c between the frictionless and the glued platens and it grows with μ;
    the friction dissipates (negative work), the energy balance stays closed."""
    c = smoke["compression"]
    glued = [r for r in c["per_seed"] if r["lateral"] == "fixed"][0]["f_c_MPa"]
    free = [r for r in c["per_seed"] if r["lateral"] == "free"][0]["f_c_MPa"]
    runs = [cal.run("compression", seeds=[1], smoke=True, lateral="friction", mu=mu, verbose=False)
            for mu in (0.1, 0.4)]
    fc = [r["mean"]["f_c_friction_MPa"] for r in runs]
    assert free < fc[0] < fc[1] < glued
    for r, mu in zip(runs, (0.1, 0.4)):
        row = r["per_seed"][0]
        assert row["lateral"] == "friction" and row["mu"] == mu and row["friction_work_Nmm"] < 0
        assert r["energy_balance_error"] < 1e-6


def test_friction_option_needs_mu(capsys):
    with pytest.raises(SystemExit, match="--lateral friction needs --mu"):
        cal.main(["--test", "compression", "--smoke", "--lateral", "friction"])
    with pytest.raises(SystemExit, match="friction coefficient must be ≥ 0"):
        cal.main(["--test", "compression", "--smoke", "--lateral", "friction", "--mu", "-1"])


def test_tension(smoke):
    r = smoke["tension"]["per_seed"][0]
    assert 0.8 < r["f_t_MPa"] < 4.0
    # peak followed by softening (not a monotonic curve cut off at d_max)
    assert r["peak_disp_mm"] < 0.6 * r["d_max_mm"]
    assert r["softening"] and r["F_end_over_peak"] < 0.7
    assert r["Ek_over_Wint_at_peak"] < 0.02
    assert r["W_diss_end_Nmm"] > 0


def test_tension_curve_has_peak_then_softening(smoke):
    import csv
    rows = list(csv.DictReader(open(smoke["dir"] / "out" / "tension_seed1.csv")))
    d = np.array([float(x["top_disp"]) - float(x["bot_disp"]) for x in rows])
    F = np.array([0.5 * (float(x["top_force"]) - float(x["bot_force"])) for x in rows])
    k = 1 + int(np.argmax(F[1:]))
    assert 0 < k < len(F) - 5
    assert F[-5:].mean() < 0.7 * F[k]
    # pre-peak branch: positive stiffness
    assert np.polyfit(d[1:k // 2 + 2], F[1:k // 2 + 2], 1)[0] > 0


def test_fracture(smoke):
    r = smoke["fracture"]["per_seed"][0]
    G = r["G_F_N_per_m"]
    # right order of magnitude for concrete (tens to hundreds of N/m) and positive
    assert 10.0 < G < 400.0
    # external work ≈ dissipated energy (what is not dissipated is recoverable elastic + kinetic energy)
    assert r["G_F_dissipated_N_per_m"] == pytest.approx(r["G_F_whole_record_N_per_m"], rel=0.15)
    assert r["F_end_over_peak"] < 0.2
    assert 0.5 < r["f_t_net_MPa"] < 5.0
    assert r["ligament_area_mm2"] == pytest.approx(math.pi * (20.0 - 5.0) ** 2)
