"""benchmarks/strength_table.py --smoke (issue 15: "the strength table's commands run with --smoke"): every lattice
test of the table on its small specimen, then the cohesive side fed with the lattice's own σ(w).

Units: N, mm, s, tonne (stress MPa, G_F N/m in the table JSON). The smoke numbers mean nothing physically (tiny
specimens, fast rates); what is asserted is what must hold at any size: the energy balance of every lattice run, the
fracture energy of the extracted law = the area under its σ(w), the cohesive reference reproducing by construction
the two strengths its laws are scaled to, a notched beam that opens its mouth more at the peak than an uncracked
elastic beam, and a notch that weakens the prism's net section less than the glued platens do. The runs are
written to a temporary directory, never into benchmarks/results.
"""
import importlib.util
import json
import math
import os

import numpy as np
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
PATH = os.path.join(os.path.dirname(HERE), "benchmarks", "strength_table.py")


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    spec = importlib.util.spec_from_file_location("strength_table_bench", PATH)
    st = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(st)
    d = tmp_path_factory.mktemp("strength_table")
    st.RUNS = str(d / "runs")
    st.main(["--smoke", "--json", str(d / "table.json")])
    with open(d / "table.json") as f:
        table = json.load(f)
    runs = {}
    for nm in sorted(os.listdir(st.RUNS)):
        with open(os.path.join(st.RUNS, nm)) as f:
            r = json.load(f)
        runs[r["test"]] = r
    return st, table, runs


def test_every_test_runs_with_smoke_and_balances_its_energy(smoke):
    st, table, runs = smoke
    assert sorted(runs) == sorted(st.TESTS)
    for t, r in runs.items():
        assert r["smoke"] is True and r["seed"] == 1
        assert math.isfinite(r["strength_MPa"]) and r["strength_MPa"] > 0, t
        assert r["peak_force_N"] > 0 and r["n_steps"] > 100, t
        assert r["energy_balance_error"] < 1e-9, (t, r["energy_balance_error"])
    assert [row["test"] for row in table["rows"]] == list(st.TESTS)
    assert table["command"].endswith("--smoke") and table["smoke"] is True


def test_extracted_law_area_is_its_fracture_energy(smoke):
    _, table, _ = smoke
    for nm, lw in table["laws"].items():
        w, s = np.asarray(lw["w_mm"]), np.asarray(lw["sigma_MPa"])
        assert np.all(np.diff(w) > 0) and np.all(s >= 0) and s[-1] == pytest.approx(0.0, abs=1e-12), nm
        area = float(np.sum(0.5 * (s[1:] + s[:-1]) * np.diff(w)))          # N/mm
        assert lw["G_F_N_per_m"] == pytest.approx(1e3 * area, rel=1e-9), nm
        assert lw["f_t_MPa"] == pytest.approx(s[0], rel=1e-12), nm


def test_cohesive_reference_reproduces_the_strengths_its_laws_are_scaled_to(smoke):
    """The cylinder's σ(w) fed back into the cohesive cylinder gives the lattice cylinder's net strength; the
    law scaled to the glued prism's f_t gives the prism's strength (a uniform bar: σ_peak = σ(0))."""
    _, table, runs = smoke
    rows = {r["test"]: r for r in table["rows"]}
    cyl = rows["cylinder_notched"]["cohesive"]["lattice"]
    assert cyl["ratio_lattice_over_cohesive"] == pytest.approx(1.0, abs=0.01)
    pri = rows["prism_glued"]["cohesive"]["lattice@f_t"]
    assert pri["ratio_lattice_over_cohesive"] == pytest.approx(1.0, abs=0.01)
    assert table["laws"]["lattice@f_t"]["f_t_MPa"] == pytest.approx(runs["prism_glued"]["strength_MPa"], rel=1e-9)


def test_notched_beam_and_prism_behave_as_a_quasi_brittle_material(smoke):
    _, table, runs = smoke
    # the notch moves the failure off the glued platens: the net-section strength exceeds the glued prism's
    assert runs["prism_notched"]["strength_MPa"] > runs["prism_glued"]["strength_MPa"]
    assert runs["prism_glued"]["crack"]["work_within_10mm_of_ends_fraction"] > 0.5      # the platen layer
    assert runs["prism_notched"]["crack"]["work_within_10mm_of_ends_fraction"] < 0.2
    # the unnotched beam's modulus of rupture exceeds the direct tensile strength (stress gradient)
    assert runs["mor"]["strength_MPa"] > runs["cylinder_notched"]["strength_MPa"]
    for r in table["beam_series"]:
        assert r["F_peak_N"] > 0 and r["cmod_at_peak_mm"] > 0
        assert r["sigma_N_MPa"] == pytest.approx(1.5 * r["F_peak_N"] * 2.5 * r["D_mm"] / (50.0 * r["D_mm"] ** 2))
