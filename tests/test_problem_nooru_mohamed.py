"""Nooru-Mohamed problem script, smoke size (paper Section 7). Units: N, mm, s, tonne."""
import json

import numpy as np
import pytest

from csl_fem.experiments import nooru_mohamed as nm


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    d = tmp_path_factory.mktemp("nm")
    js = d / "nm.json"
    assert nm.main(["--smoke", "--path", "0", "shear", "4a", "4b", "--json", str(js), "--out", str(d / "o")]) == 0
    return d, json.loads(js.read_text())


def test_smoke_outputs(smoke):
    d, s = smoke
    for k in ("peak_loads_kN", "reductions", "energy_balance_error", "n_struts", "n_steps", "wall_s", "frames",
              "grip_mm"):
        assert k in s
    assert s["frames"] == "sliding" and s["grip_mm"] == nm.GRIP
    assert s["energy_balance_error"] < 0.02
    for f in ("tension.png", "shear.png", "energies.png", "crack.png", "history.csv"):
        assert (d / "o" / "path_0_seed1" / f).exists()


def test_smoke_peaks_and_reductions(smoke):
    _, s = smoke
    p0 = s["peak_loads_kN"]["0"]["peak_T_kN"]["mean"]
    ps = s["peak_loads_kN"]["shear"]["peak_S_kN"]["mean"]
    # the smoke plate (100 × 100 × 25, ligament 75 × 25 mm²) fails in tension at a nominal stress of order f_t
    assert 1.0 < p0 * 1e3 / (75 * 25) < 4.0
    # both peaks are reached inside the run (not the last recorded point)
    assert all(r["peak_reached"] for r in s["runs"] if r["path"] in ("0", "shear"))
    # the plate is stronger in shear than in tension (paper lattice 32.80/17.40 = 1.89, experiment 1.63)
    assert 1.3 < ps / p0 < 2.3
    # a pre-applied shear force lowers the tensile peak, more so for a larger force (paper 9 % / 22 % for 4a / 4b)
    r4a, r4b = s["reductions"]["4a"]["mean"], s["reductions"]["4b"]["mean"]
    assert 0.0 < r4a < 0.2
    assert r4a < r4b < 0.4
    run4a = [r for r in s["runs"] if r["path"] == "4a"][0]
    assert run4a["held_shear_kN"] == pytest.approx(5.0 * 0.25, rel=0.02)  # F_S scaled by the ligament area


def test_smoke_shear_goes_through_the_lateral_patches_and_cracks_between_the_notches(smoke):
    d, s = smoke
    h = np.genfromtxt(d / "o" / "path_shear_seed1" / "history.csv", delimiter=",", names=True)
    # sliding frames: the top/bottom faces carry no x force, the lower frame's lateral patch takes all of F_S
    k = int(np.argmax(h["S_force"]))
    assert h["lower_frame_x_reaction_0"][k] == pytest.approx(-h["S_force"][k], rel=0.1)
    # the energy is dissipated between the notches, not along the glued top/bottom faces
    for r in s["runs"]:
        assert r["diss_frac_faces"] < 0.3, r["path"]


def test_rigid_L_frames_fail_along_the_glued_faces(tmp_path):
    """The alternative frame model (one rigid body per L-frame): the shear enters through the glued top/bottom
    faces and the plate fails along them, at a lower shear force (docs/validation_nooru_mohamed.md)."""
    js = tmp_path / "nm.json"
    assert nm.main(["--smoke", "--path", "shear", "--frames", "rigid-L", "--json", str(js)]) == 0
    r = json.loads(js.read_text())["runs"][0]
    assert r["frames"] == "rigid-L"
    assert r["diss_frac_faces"] > 0.5


def test_frame_sets_grip():
    from csl_fem.geometry.mesostructure import GenerationOptions, generate
    from csl_fem.geometry.shapes import nooru_mohamed_plate
    meso = generate(nooru_mohamed_plate(size=100.0, thickness=25.0, notch_depth=12.5, notch_width=5.0),
                    options=GenerationOptions(seed=1))
    lo0, up0, rlo0, lup0 = nm.frame_sets(meso, 100.0, grip=0.0)
    lo, up, rlo, lup = nm.frame_sets(meso, 100.0, grip=nm.GRIP)
    x = meso.x
    assert set(lo0) <= set(lo) and set(up0) <= set(up) and len(up) > len(up0)
    # the grip adds aggregates (particle nodes), and only those within GRIP of a frame face
    added = np.setdiff1d(up, up0)
    assert np.any(added < meso.n_particles)
    assert np.all((x[added, 1] >= 100.0 - nm.GRIP) | ((x[added, 0] <= nm.GRIP) & (x[added, 1] >= 62.5)))
    # the lateral patches stay clear of the 12.5 mm bands next to the notches, upper and lower frames are disjoint
    assert np.all(x[lup, 1] >= 62.5) and np.all(x[rlo, 1] <= 37.5)
    assert len(np.intersect1d(lo, up)) == 0


def test_smoke_paths_6_dilatancy(tmp_path):
    """Proportional paths: with δ_T/δ_S = 1 (6a) the tensile force turns compressive in the post-peak (dilatancy
    of the sheared cracks, paper Section 7); with δ_T/δ_S = 3 (6c) it stays tensile and peaks near the path-0 value."""
    js = tmp_path / "nm.json"
    assert nm.main(["--smoke", "--path", "6a", "6c", "--json", str(js), "--out", str(tmp_path / "o")]) == 0
    s = json.loads(js.read_text())
    end = {}
    for p in ("6a", "6c"):
        h = np.genfromtxt(tmp_path / "o" / f"path_{p}_seed1" / "history.csv", delimiter=",", names=True)
        end[p] = h["T_force"][-1]
    assert end["6a"] < 0.0 < end["6c"]
    pk = {r["path"]: r["peak_T_kN"] for r in s["runs"]}
    assert pk["6a"] < pk["6c"]
    assert 1.0 < pk["6c"] * 1e3 / (75 * 25) < 4.0        # a tensile failure, as path 0


# ------------------------------------------------------------------------------------------------ partial lattice
@pytest.fixture(scope="module")
def partial(tmp_path_factory):
    d = tmp_path_factory.mktemp("nmp")
    jp, jf = d / "partial.json", d / "full.json"
    assert nm.main(["--smoke", "--lattice", "partial", "--path", "0", "4a", "--json", str(jp), "--out", str(d / "o")]) == 0
    assert nm.main(["--smoke", "--path", "0", "--json", str(jf)]) == 0
    return d, json.loads(jp.read_text()), json.loads(jf.read_text())


def test_partial_smoke_runs_balanced_and_near_the_full_lattice(partial):
    """Lattice band |y − 50| ≤ 27.5 mm + two condensed FE blocks (smoke plate), elastic skin of 5 mm at the band
    faces: energy balance closed, tensile peak within 5 % of the full-lattice smoke run (measured −1.7 % for seed 1;
    −5.6 % without the skin, docs/validation_nooru_mohamed.md "Partial lattice"), the skin dissipates nothing and the
    band faces' zone little, FE part in the platen force."""
    d, p, f = partial
    assert p["knobs"]["lattice"] == "partial" and p["knobs"]["band_mm"] == nm.BAND_DEFAULT_SMOKE
    assert p["knobs"]["skin_mm"] == nm.SKIN
    assert f["knobs"]["lattice"] == "full" and f["knobs"]["band_mm"] is None and f["knobs"]["skin_mm"] is None
    assert p["energy_balance_error"] < 1e-4
    assert p["n_struts"] < 0.8 * f["n_struts"]
    p0 = p["peak_loads_kN"]["0"]["peak_T_kN"]["mean"]
    f0 = f["peak_loads_kN"]["0"]["peak_T_kN"]["mean"]
    assert abs(p0 / f0 - 1) < 0.05
    r0 = [x for x in p["runs"] if x["path"] == "0"][0]
    assert r0["diss_frac_interfaces"] < 0.1
    h = np.genfromtxt(d / "o" / "path_0_seed1" / "history.csv", delimiter=",", names=True)
    k = int(np.argmax(h["T_force"]))
    # the upper FE block follows platen T: most of F_T goes through its top face (and the platen reaction has it)
    assert 0.5 < h["fe_upper_T_force"][k] / h["T_force"][k] <= 1.0
    assert h["fe_upper_T_u"][k] == pytest.approx(h["T_disp"][k], rel=1e-9, abs=1e-12)


def test_partial_smoke_load_control_and_switch(partial):
    """Path 4a: the shear held under load control (platen S with the FE block's left face following it), then the
    tension under displacement control after the switch of platen T; the held shear lowers the tension peak."""
    d, p, _ = partial
    r = [x for x in p["runs"] if x["path"] == "4a"][0]
    assert r["held_shear_kN"] == pytest.approx(5.0 * 0.25, rel=0.02)
    assert p["reductions"]["4a"]["mean"] > 0.0
    h = np.genfromtxt(d / "o" / "path_4a_seed1" / "history.csv", delimiter=",", names=True)
    held = h["time"] >= 0.4 * r["t_end_s"] / 1.4
    assert np.all(np.abs(h["S_force"][held] / 1e3 - 1.25) < 0.05)
    # F_S is carried by the lattice patch and the FE left face together (the FE part is not zero)
    assert np.median(np.abs(h["fe_upper_S_force"][held])) > 0.05e3


@pytest.mark.parametrize("argv, match", [
    (["--band", "20"], "valid range 26.25 ≤ H ≤ 45 mm"),
    (["--band", "48"], "valid range"),
    (["--band", "nan"], "--band nan"),
])
def test_partial_bad_band(argv, match, capsys):
    with pytest.raises(SystemExit):
        nm.main(["--smoke", "--lattice", "partial", "--path", "0"] + argv)
    err = capsys.readouterr().err
    assert "--band" in err and match in err


def test_partial_without_skin_cracks_along_the_band_faces(partial, tmp_path):
    """--skin 0: the band's surface layer at the glued faces is free to crack — a large share of path 0's
    dissipation goes there (smoke plate, seed 1: 10 % within 10 mm of the faces against 1 % with the skin; 49 % on
    the 200 mm plate) and the peak is lower than with the skin."""
    _, p, _ = partial
    j = tmp_path / "noskin.json"
    assert nm.main(["--smoke", "--lattice", "partial", "--path", "0", "--skin", "0", "--json", str(j)]) == 0
    q = json.loads(j.read_text())
    assert q["knobs"]["skin_mm"] == 0
    r_skin = [x for x in p["runs"] if x["path"] == "0"][0]
    r0 = q["runs"][0]
    assert r0["diss_frac_interfaces"] > 3 * r_skin["diss_frac_interfaces"] and r0["diss_frac_interfaces"] > 0.05
    assert r0["peak_T_kN"] < r_skin["peak_T_kN"]


@pytest.mark.parametrize("argv, match", [
    (["--lattice", "partial", "--skin", "-1"], "--skin -1"),
    (["--lattice", "partial", "--skin", "20"], "below H"),
    (["--skin", "5"], "--lattice partial only"),
])
def test_bad_skin(argv, match, capsys):
    with pytest.raises(SystemExit):
        nm.main(["--smoke", "--path", "0"] + argv)
    assert match in capsys.readouterr().err


def test_band_only_with_partial(capsys):
    with pytest.raises(SystemExit):
        nm.main(["--smoke", "--path", "0", "--band", "30"])
    assert "--lattice partial only" in capsys.readouterr().err
