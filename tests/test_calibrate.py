"""csl-fem calibrate (csl_fem.calibrate), the linked parameters of CSLMaterial and the library material tests.

Units: N, mm, s, tonne (E, f_t, f_c, σ in MPa; G_F, G_t in N/mm).

The round trip runs the --smoke specimens (40 mm cube, 40 × 40 × 60 prism, Ø40 × 60 notched cylinder) on one
seed: a parameter set away from Section 6 (E_m × 1.15, σ_t × 1.2, G_t × 1.3, the linked ones following) is
measured, then calibrated back from Section 6; every target must be recovered within 3 % and E_m, σ_t, G_t within
5 % (about a minute on one thread).
"""
import dataclasses
import json
import math
import tomllib
import warnings

import pytest

from csl_fem import calibrate as cal_mod
from csl_fem.calibrate import CalibrationError, calibrate, measure, read_material_file
from csl_fem.calibrate_cli import parse_mix
from csl_fem.experiments import material_tests as mt
from csl_fem.geometry.shapes import Box
from csl_fem.lattice.material import F_C_PER_SIGMA_S, F_C_PER_SIGMA_T, LINKS, SECTION6_PROPERTIES, CSLMaterial
from csl_fem.validate import InputError


# ------------------------------------------------------------------------------------------------ linked parameters
def test_links_are_the_section6_defaults_exactly():
    d = CSLMaterial()
    assert set(LINKS) == {"E_a", "K_c", "sigma_s", "sigma_c", "G_s"}
    for lk, (src, f) in LINKS.items():
        assert getattr(d, lk) == f * getattr(d, src), lk
    assert all(v["follows"] for v in d.links().values())
    assert d.links()["sigma_c"]["ratio"] == pytest.approx(40.0)


def test_rederived_equals_the_explicit_construction_bit_for_bit():
    a = CSLMaterial().rederived(sigma_t=2.5, E_m=30000.0, G_t=0.05)
    b = CSLMaterial(sigma_t=2.5, sigma_s=3.0 * 2.5, sigma_c=40.0 * 2.5, E_m=30000.0, E_a=3.0 * 30000.0,
                    K_c=0.26 * 30000.0, G_t=0.05, G_s=16.0 * 0.05)
    assert a == b
    # a linked field that is given is taken literally
    c = CSLMaterial().rederived(sigma_t=2.5, sigma_c=70.0)
    assert c.sigma_c == 70.0 and c.sigma_s == 7.5


def test_rederived_keeps_a_custom_ratio():
    m = CSLMaterial(sigma_s=2.5 * 2.2)          # σ_s/σ_t = 2.5, not the Section 6 link
    n = m.rederived(sigma_t=3.0)
    assert n.sigma_s == pytest.approx(7.5, rel=1e-14)     # ratio 2.5 kept
    assert n.sigma_c == 120.0                              # link held: exactly 40 σ_t
    assert not n.links()["sigma_s"]["follows"] and n.links()["sigma_c"]["follows"]


def test_replace_is_unchanged_and_warns_on_a_broken_link():
    d = CSLMaterial()
    with pytest.warns(UserWarning, match=r"sigma_c = 88\.0 .*40 sigma_t"):
        m = d.replace(sigma_t=3.0, sigma_s=9.0)
    assert m == dataclasses.replace(d, sigma_t=3.0, sigma_s=9.0)     # the old behaviour, bit for bit
    assert m.sigma_c == 88.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        d.replace(strength_function="ldpm_parabola")                  # no source changed: no warning
        d.replace(sigma_t=3.0, rederive=False)                        # silenced
        d.replace(G_t=0.04, G_s=0.5)                                  # the linked field given
    assert d.replace(sigma_t=3.0, rederive=True) == d.rederived(sigma_t=3.0)
    with pytest.warns(UserWarning, match="E_a.*K_c"):
        d.replace(E_m=30000.0)


def test_scaled_follows_the_links_and_checks_the_factors():
    d = CSLMaterial()
    m = d.scaled(E_m=1.2, sigma_t=0.9, G_t=1.5)
    assert m.E_m == 37000.0 * 1.2 and m.E_a == 3.0 * m.E_m and m.K_c == 0.26 * m.E_m
    assert m.sigma_s == 3.0 * m.sigma_t and m.sigma_c == 40.0 * m.sigma_t and m.G_s == 16.0 * m.G_t
    assert m.alpha == d.alpha and m.lambda0 == d.lambda0
    # a factor of a linked field overrides the link
    n = d.scaled(sigma_t=2.0, sigma_c=1.5)
    assert n.sigma_c == pytest.approx(88.0 * 1.5) and n.sigma_s == 3.0 * n.sigma_t
    with pytest.raises(ValueError, match=r"factor of G_t = -1"):
        d.scaled(G_t=-1)
    with pytest.raises(ValueError, match="'sigma_x' is not a numeric CSLMaterial field"):
        d.scaled(sigma_x=2.0)


def test_for_targets_uses_the_scalings():
    m = CSLMaterial.for_targets(E=SECTION6_PROPERTIES["E"] * 1.1, f_t=SECTION6_PROPERTIES["f_t"] * 0.8,
                                G_F=SECTION6_PROPERTIES["G_F"] * 2.0, f_c=SECTION6_PROPERTIES["f_c"] * 1.25)
    assert m.E_m == pytest.approx(37000 * 1.1, rel=1e-13) and m.E_a == pytest.approx(3 * m.E_m, rel=1e-13)
    assert m.sigma_t == pytest.approx(2.2 * 0.8, rel=1e-13) and m.sigma_c == pytest.approx(40 * m.sigma_t, rel=1e-13)
    assert m.G_t == pytest.approx(0.06, rel=1e-13)
    # f_c sets σ_s on its own (f_c ∝ σ_s^0.84 σ_t^0.75), G_s ∝ σ_s² (ℓ_s^cr kept, calibrate.with_sigma_s)
    k = (1.25 / 0.8 ** F_C_PER_SIGMA_T) ** (1 / F_C_PER_SIGMA_S)
    assert m.sigma_s == pytest.approx(3 * m.sigma_t * k, rel=1e-13)
    assert m.G_s == pytest.approx(16 * m.G_t * k * k, rel=1e-13)
    assert m.G_s / m.sigma_s ** 2 == pytest.approx(16 * 0.03 / 6.6 ** 2 * 2.0 / 0.8 ** 2, rel=1e-12)
    # the f_t reference follows the definition of f_t: the interior (dogbone) strength by default, the glued prism's
    # with f_t_test="prism" (docs/validation.md §7: 2.574 vs 1.979 MPa for Section 6)
    assert CSLMaterial.for_targets(f_t=2.574).sigma_t == pytest.approx(2.2, rel=1e-12)
    assert CSLMaterial.for_targets(f_t=1.979, f_t_test="prism").sigma_t == pytest.approx(2.2, rel=1e-12)
    with pytest.raises(ValueError, match="f_t_test = 'glued'"):
        CSLMaterial.for_targets(f_t=2.0, f_t_test="glued")
    assert CSLMaterial.for_targets() == CSLMaterial()
    with pytest.raises(ValueError, match="G_F = 0"):
        CSLMaterial.for_targets(G_F=0)


# ------------------------------------------------------------------------------------------------ bad targets
@pytest.mark.parametrize("kw,match", [
    (dict(E=-3.0), r"--E = -3.0 is invalid: it must be > 0 MPa"),
    (dict(f_t=float("nan")), r"--f-t = nan is invalid"),
    (dict(G_F=0.0), r"--G-F = 0.0 is invalid: it must be > 0 N/mm"),
    (dict(f_c=-1.0), r"--f-c = -1.0 is invalid"),
    (dict(nu=0.3), r"--nu = 0.3 cannot be reached.*α"),
    (dict(nu=-0.1), r"--nu = -0.1 cannot be reached.*α"),
    (dict(f_t_test="beam"), r"--f-t-test"),
    (dict(seeds=(1, 1)), r"seeds"),
    (dict(specimens="medium"), r"--specimens"),
])
def test_bad_targets_refused_before_computing(kw, match):
    args = dict(E=38000.0, f_t=2.0, G_F=0.085, smoke=True, seeds=(1,), progress=False)
    args.update(kw)
    with pytest.raises(InputError, match=match):
        calibrate(**args)


def test_snapback_limit_of_G_F_is_named():
    # 3 N/m with f_t = 2 MPa: ℓ_t^cr ≈ 16 mm, below twice most strut lengths of the Section 6 mix
    with pytest.raises(CalibrationError, match=r"--G-F = 0.003 N/mm .* cannot be reached.*snap-back.*smallest "
                                               r"reachable"):
        calibrate(E=38000.0, f_t=2.0, G_F=0.003, smoke=True, seeds=(1,), progress=False)


def test_mix_option():
    assert parse_mix([]) is None
    m = parse_mix(["d_a=8", "d_0=4.75"])
    assert m.sizes == (4.75, 8.0) and m.da == 8.0
    m = parse_mix(["sizes=4.75,6.35,10", "water_cement_ratio=0.5"])
    assert m.sizes == (4.75, 6.35, 10.0) and m.water_cement_ratio == 0.5
    with pytest.raises(InputError, match="did you mean 'd_a'"):
        parse_mix(["d_x=8"])
    with pytest.raises(InputError, match="KEY=VALUE"):
        parse_mix(["d_a"])


# ------------------------------------------------------------------------------------------------ library tests
def test_tension_runs_until_softening_is_established():
    """A final displacement far too short (the peak is at ≈ 0.0055 mm): the test grows it until the load has
    dropped below 80 % of its peak, and the peak equals that of a run programmed long enough from the start."""
    mat = CSLMaterial()
    cfg = dict(mt.SMOKE["tension"], d_max=0.003)
    o, cv = mt.run_tension(1, cfg, mat, soften_to=0.8)
    assert o["softening_established"] and o["n_extensions"] >= 1
    assert o["d_max_mm"] == pytest.approx(0.003 * mt.SOFTEN_GROWTH ** o["n_extensions"])
    assert o["F_end_over_peak"] < 0.8 and o["peak_reached"]
    ref, _ = mt.run_tension(1, dict(mt.SMOKE["tension"]), mat)
    assert ref["peak_reached"]
    assert o["f_t_MPa"] == pytest.approx(ref["f_t_MPa"], rel=1e-6)
    assert o["d_final_mm"] < ref["d_max_mm"]          # stopped at the drop, before the fixed programme's end
    # without soften_to the fixed programme runs and reports no softening keys
    short, _ = mt.run_tension(1, cfg, mat)
    assert "softening_established" not in short and not short["peak_reached"]
    with pytest.raises(ValueError, match="soften_to = 1.5"):
        mt.run_tension(1, cfg, mat, soften_to=1.5)


def test_notched_cylinder_as_the_f_t_test():
    m = measure(CSLMaterial(), ("f_t", "G_F"), seeds=(1,), specimens=mt.SMOKE, f_t_test="notched-cylinder",
                keep_results=True)
    assert [r["test"] for r in m["runs"]] == ["fracture"]             # one run gives both
    o = m["runs"][0]["result"]
    assert m["values"]["f_t"][0] == o["f_t_net_MPa"] == o["peak_force_N"] / (math.pi * (20.0 - 5.0) ** 2)
    assert m["values"]["G_F"][0] == pytest.approx(o["G_F_N_per_m"] * 1e-3, rel=1e-15)
    # run until the force stayed below 2 % of the peak: the G_F integral is complete
    assert o["drop_reached"] and o["softening_established"] and o["soften_to"] == 0.02


# ------------------------------------------------------------------------------------------------ the f_t definition
def test_dogbone_is_the_default_everywhere():
    import inspect
    from csl_fem.calibrate_cli import F_T_TEST_CHOICES
    assert cal_mod.DEFAULT_F_T_TEST == "dogbone"
    assert inspect.signature(calibrate).parameters["f_t_test"].default == "dogbone"
    assert inspect.signature(measure).parameters["f_t_test"].default == "dogbone"
    # the command's choices are the library's definitions, the default first
    assert set(F_T_TEST_CHOICES) == set(cal_mod.F_T_TESTS) and F_T_TEST_CHOICES[0] == "dogbone"
    from csl_fem.cli import build_parser
    a = build_parser().parse_args(["calibrate", "--E", "38000", "--f-t", "2", "--G-F", "0.08", "--out", "m.toml"])
    assert a.f_t_test == "dogbone"
    # the old definitions stay selectable
    for t in ("prism", "notched-cylinder"):
        a = build_parser().parse_args(["calibrate", "--E", "38000", "--f-t", "2", "--G-F", "0.08", "--out", "m.toml",
                                       "--f-t-test", t])
        assert a.f_t_test == t


def test_bad_f_t_test_is_refused(capsys):
    from csl_fem.cli import main
    with pytest.raises(SystemExit) as e:
        main(["calibrate", "--E", "38000", "--f-t", "2", "--G-F", "0.08", "--out", "m.toml", "--f-t-test", "beam"])
    assert e.value.code == 2
    assert "--f-t-test" in capsys.readouterr().err
    with pytest.raises(InputError, match=r"--f-t-test = 'dog' is invalid.*'dogbone', 'prism', 'notched-cylinder'"):
        measure(CSLMaterial(), ("f_t",), specimens=mt.SMOKE, f_t_test="dog")


@pytest.fixture(scope="module")
def prism_and_dogbone():
    """The glued smoke prism and the same prism with elastic ends (seed 1, Section 6, run to 80 % of the peak)."""
    mat = CSLMaterial()
    glued = measure(mat, ("f_t",), seeds=(1,), specimens=mt.SMOKE, f_t_test="prism", keep_results=True)
    dog = measure(mat, ("f_t",), seeds=(1,), specimens=mt.SMOKE, f_t_test="dogbone", keep_results=True)
    return glued, dog


def test_dogbone_fails_inside_and_above_the_glued_prism(prism_and_dogbone):
    """Issue 15: the glued prism cracks in the layer next to a platen; with the struts within d_a = 10 mm of the
    platens elastic it cracks in its interior, at a clearly higher stress (standard prism: +30 %)."""
    glued, dog = prism_and_dogbone
    assert [r["test"] for r in glued["runs"]] == ["tension"] and [r["test"] for r in dog["runs"]] == ["dogbone"]
    g, o = glued["runs"][0]["result"], dog["runs"][0]["result"]
    assert g["n_struts"] == o["n_struts"] and g["n_particles"] == o["n_particles"]   # the same specimen
    assert dog["values"]["f_t"][0] == o["f_t_MPa"] == o["peak_force_N"] / (40.0 * 40.0)
    assert dog["values"]["f_t"][0] > 1.15 * glued["values"]["f_t"][0]
    assert o["elastic_ends_mm"] == 10.0 and 0 < o["n_elastic_struts"] < o["n_struts"] / 2
    # the crack lies in the breakable interior (z in [10, 50] mm of the 60 mm prism), not beside the elastic ends
    assert 15.0 <= o["crack_band_center_mm"] <= 45.0
    assert o["damage_work_near_ends_fraction"] < 0.2
    assert o["softening_established"] and o["peak_reached"]
    # the glued prism's summary is that of run_tension as before (no dogbone keys)
    assert "elastic_ends_mm" not in g and "crack_band_center_mm" not in g


def test_run_dogbone_is_run_tension_with_elastic_ends():
    mat = CSLMaterial()
    cfg = dict(mt.SMOKE["tension"])
    a, _ = mt.run_dogbone(1, cfg, mat)
    b, _ = mt.run_tension(1, cfg, mat, elastic_ends=10.0)
    c, _ = mt.run_dogbone(1, dict(cfg, elastic_ends=10.0), mat)
    assert a["test"] == "dogbone" and a["f_t_MPa"] == b["f_t_MPa"] == c["f_t_MPa"]
    assert mt.specimen_cfg(mt.SMOKE, "dogbone") == mt.SMOKE["tension"]
    for bad in (0.0, -2.0, 16.0, float("nan")):
        with pytest.raises(ValueError, match=rf"elastic_ends = {bad!r} mm is invalid.*quarter.*15 mm"):
            mt.run_tension(1, cfg, mat, elastic_ends=bad)


# ------------------------------------------------------------------------------------------------ round trip
TRUE_FACTORS = dict(E_m=1.15, sigma_t=1.2, G_t=1.3)


@pytest.fixture(scope="module")
def round_trip(tmp_path_factory):
    d = tmp_path_factory.mktemp("calibrate")
    true = CSLMaterial().scaled(**TRUE_FACTORS)
    m = measure(true, ("E", "f_t", "G_F"), seeds=(1,), specimens=mt.SMOKE)
    res = calibrate(E=m["mean"]["E"], f_t=m["mean"]["f_t"], G_F=m["mean"]["G_F"], smoke=True, seeds=(1,),
                    out=str(d / "material.toml"), json_path=str(d / "summary.json"), progress=False)
    return {"true": true, "measured": m, "res": res, "dir": d}


def test_round_trip_recovers_targets_and_parameters(round_trip):
    res, true = round_trip["res"], round_trip["true"]
    assert res["converged"]
    for p in ("E", "f_t", "G_F"):
        assert abs(res["achieved"][p]["rel_error"]) <= 0.03, p
    for k in ("E_m", "sigma_t", "G_t"):
        assert res["parameters"][k] == pytest.approx(getattr(true, k), rel=0.05), k
    # the linked parameters followed their sources
    mat = CSLMaterial(**res["parameters"])
    assert all(v["follows"] for v in mat.links().values())
    # E ∝ E_m exactly: one secant step is enough for E
    assert abs(res["iterations"][1]["rel_error"]["E"]) < 1e-9
    assert len(res["iterations"]) <= 4
    # the start was Section 6, 13–23 % off
    it0 = res["iterations"][0]
    assert it0["parameters"]["E_m"] == 37000.0 and min(abs(v) for v in it0["rel_error"].values()) > 0.1


def test_round_trip_files(round_trip):
    d, res = round_trip["dir"], round_trip["res"]
    js = json.loads((d / "summary.json").read_text())
    for k in ("targets", "achieved", "parameters", "iterations", "converged", "wall_s"):
        assert k in js, k
    assert set(js["achieved"]["f_t"]) >= {"mean", "sd"}
    # the default definition of f_t (issue 15) is the dogbone's interior strength, recorded in both files
    assert js["f_t_test"] == "dogbone" and js["specimens"] == "smoke"
    assert js["f_t_definition"] == cal_mod.F_T_TESTS["dogbone"][2] and "interior strength" in js["f_t_definition"]
    assert js["f_t_elastic_ends_mm"] == [10.0]                          # d_a of the Section 6 mix
    assert {r["test"] for r in js["iterations"][-1]["runs"]} == {"elastic", "dogbone", "fracture"}
    doc = tomllib.loads((d / "material.toml").read_text())
    assert doc["calibration"]["f_t_test"] == "dogbone"
    assert doc["calibration"]["f_t_definition"] == js["f_t_definition"]
    assert doc["calibration"]["f_t_elastic_ends_mm"] == [10.0]
    assert doc["targets"]["G_F"] == res["targets"]["G_F"]
    assert doc["achieved"]["E"]["mean"] == res["achieved"]["E"]["mean"]
    assert doc["mix"]["sizes"] == [4.75, 6.35, 10.0]
    # what the scenes read ([material] file = …) is exactly the calibrated material
    from csl_fem.scene.build import material_of
    mat = material_of({"file": str(d / "material.toml")})
    assert mat == read_material_file(str(d / "material.toml")) == CSLMaterial(**res["parameters"])


def test_module_is_callable():
    assert callable(cal_mod)
    with pytest.raises(InputError, match="--E"):
        cal_mod(E=0.0, f_t=2.0, G_F=0.08, smoke=True, seeds=(1,), progress=False)


def test_cli_refuses_bad_target_before_writing(tmp_path):
    from csl_fem.cli import main
    out = tmp_path / "m.toml"
    assert main(["calibrate", "--E", "38000", "--f-t", "2", "--G-F", "0.08", "--nu", "0.4", "--out", str(out),
                 "--smoke"]) == 2
    assert not out.exists()
    assert main(["calibrate", "--E", "38000", "--f-t", "2", "--G-F", "0.08", "--mix", "d_x=3", "--out", str(out),
                 "--smoke"]) == 2
    assert not out.exists()


def test_parallel_confirmation_seeds_are_bit_identical():
    """workers=2: the phase-2 seeds run in spawned processes and give the same numbers as in this process."""
    mat = CSLMaterial()
    m1 = measure(mat, ("E", "f_t", "G_F"), seeds=(1,), specimens=mt.SMOKE)
    res = calibrate(**{p: m1["mean"][p] for p in ("E", "f_t", "G_F")}, smoke=True, seeds=(1, 2, 3), workers=2,
                    tol=dict(E=0.3, f_t=0.3, G_F=0.6), progress=False)     # loose: phase 2 at the start material
    assert res["converged"] and [it["phase"] for it in res["iterations"]] == [1, 2]
    assert res["parameters"] == {f.name: getattr(mat, f.name) for f in dataclasses.fields(mat)}
    seq = measure(mat, ("E", "f_t", "G_F"), seeds=(2, 3), specimens=mt.SMOKE)
    for p in ("E", "f_t", "G_F"):
        assert res["achieved"][p]["values"] == m1["values"][p] + seq["values"][p], p


# ------------------------------------------------------------------------------------------------ f_c as a target
def test_with_sigma_s_keeps_the_shear_characteristic_length():
    m = CSLMaterial()
    s = cal_mod.with_sigma_s(m, 1.2 * m.sigma_s)
    assert s.sigma_s == pytest.approx(1.2 * 6.6, rel=1e-15) and s.G_s == pytest.approx(1.44 * 0.48, rel=1e-15)
    assert s.ls_cr() == pytest.approx(m.ls_cr(), rel=1e-13)          # ℓ_s^cr = 2αE G_s/σ_s² unchanged
    assert (s.sigma_t, s.G_t, s.sigma_c, s.K_c, s.E_m) == (m.sigma_t, m.G_t, m.sigma_c, m.K_c, m.E_m)
    # σ_s × 1.3 with G_s fixed is refused by eq. (13) (K_s ≥ K_t); with_sigma_s keeps it admissible
    with pytest.raises(ValueError, match="K_s >= K_t"):
        mt.build(Box((40.0, 40.0, 40.0)), 1, CSLMaterial().scaled(sigma_s=1.3))
    mt.build(Box((40.0, 40.0, 40.0)), 1, cal_mod.with_sigma_s(m, 1.3 * m.sigma_s))
    with pytest.raises(CalibrationError, match="sigma_s = 0.1 MPa .*refused by the CSL law"):   # σ_s ≤ μ σ_t
        cal_mod.with_sigma_s(m, 0.1)
    with pytest.raises(InputError, match="sigma_s"):
        cal_mod.with_sigma_s(m, -1.0)


def test_bad_f_c_knob_is_refused(capsys):
    with pytest.raises(InputError, match=r"f_c_knob = 'mu' is invalid.*'sigma_s', 'sigma_c', 'K_c'"):
        calibrate(E=38000.0, f_t=2.0, G_F=0.085, f_c=60.0, f_c_knob="mu", smoke=True, seeds=(1,), progress=False)
    from csl_fem.cli import main
    with pytest.raises(SystemExit) as e:
        main(["calibrate", "--E", "38000", "--f-t", "2", "--G-F", "0.08", "--f-c", "60", "--out", "m.toml",
              "--f-c-knob", "alpha"])
    assert e.value.code == 2 and "--f-c-knob" in capsys.readouterr().err


def test_round_trip_with_f_c_recovers_sigma_s():
    """The smoke round trip with f_c (issue 11): truth E_m × 1.15, σ_t × 1.2, G_t × 1.3 and σ_s × 1.2 on top of
    following σ_t (G_s ∝ σ_s²), seed 1; calibrated back from Section 6 with the default f_c knob σ_s."""
    rt = cal_mod.round_trip(seeds=(1,), smoke=True, with_f_c=True, progress=False)
    res = rt["calibration"]
    assert rt["f_c_knob"] == res["knobs"]["f_c"] == res["f_c_knob"] == "sigma_s"
    assert "first peak" in res["f_c_definition"]
    assert rt["true_parameters"]["sigma_s"] == pytest.approx(3 * 2.2 * 1.2 * 1.2, rel=1e-14)
    assert res["converged"]
    assert any(m.startswith("note: smoke specimens") for m in res["messages"])     # says what smoke numbers are
    for p in ("E", "f_t", "G_F"):
        assert abs(res["achieved"][p]["rel_error"]) <= 0.03, p
    assert abs(res["achieved"]["f_c"]["rel_error"]) <= 0.05
    for k in ("E_m", "sigma_t", "G_t", "sigma_s", "G_s"):
        assert abs(rt["parameter_error"][k]) <= 0.05, (k, rt["parameter_error"])
    # f_c moved: the start (Section 6) was well off in f_c, and every glued cube stopped after its first peak
    assert abs(res["iterations"][0]["rel_error"]["f_c"]) > 0.1
    comp = [r for it in res["iterations"] for r in it["runs"] if r["test"] == "compression"]
    assert comp and all(r["soften_to"] == 0.98 and r["softening_established"] for r in comp)


def test_unreachable_f_c_names_the_target():
    """An f_c far below what σ_s > μσ_t allows (smoke, seed 1, Section 6's E, f_t, G_F): the σ_s knob is driven
    below μσ_t within three evaluations and the calibration stops naming --f-c and the CSL law's limit."""
    with pytest.raises(CalibrationError, match=r"--f-c = 8 MPa cannot be reached with the f_c knob sigma_s.*"
                                               r"sigma_s = .* is invalid; valid range: > mu\*sigma_t"):
        calibrate(E=40585.0, f_t=2.6476, G_F=0.057022, f_c=8.0, smoke=True, seeds=(1,), progress=False)


def test_dogbone_too_long_for_the_specimens_is_refused_before_any_simulation():
    """d_a = 16 mm on the smoke specimens (a 60 mm prism): the dogbone's elastic end layers (d_a each) would leave
    no interior to crack — refused at once, naming --f-t-test and --specimens (the new-user check hit it 14 s in)."""
    import time
    t0 = time.perf_counter()
    with pytest.raises(CalibrationError, match=r"--f-t: the dogbone test .* d_a = 16 mm .*\(60 mm\).*--specimens "
                                               r"small.*--f-t-test notched-cylinder"):
        calibrate(E=32000.0, f_t=2.8, G_F=0.11, smoke=True, seeds=(1,), progress=False,
                  mix=parse_mix(["d_a=16", "d_0=6.35"]))
    assert time.perf_counter() - t0 < 30.0          # no lattice run (the snap-back check's generation only)


def test_link_notes_flag_ratios_far_from_their_links():
    assert cal_mod.link_notes(CSLMaterial()) == []
    m = cal_mod.with_sigma_s(CSLMaterial(), 2.0)           # σ_s/σ_t = 0.91 against the link 3
    notes = cal_mod.link_notes(m)
    assert len(notes) == 2 and "sigma_s/sigma_t = 0.909" in notes[0] and "G_s/G_t" in notes[1]
    assert cal_mod.link_notes(cal_mod.with_sigma_s(CSLMaterial(), 1.3 * 6.6)) == []   # σ_s × 1.3: ratio 3.9
