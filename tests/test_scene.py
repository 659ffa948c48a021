"""The scene layer (csl_fem.scene): CSG bodies as lattice specimens, the TOML schema's checks, and the shipped example
scenes run with --smoke — asserting physics (volumes, voids, equilibrium of the fixtures, energy balance, a real
post-peak), not only that the code ran. Units: N, mm, s."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from csl_fem.geometry.mesostructure import GenerationOptions, generate
from csl_fem.geometry.sieve import MixDesign
from csl_fem.scene import Box, BodyShape, Cylinder, FaceSelector, Prism, load_scene, run, scene_from_dict
from csl_fem.validate import InputError

HERE = os.path.dirname(os.path.abspath(__file__))
EXAMPLES = os.path.join(HERE, "..", "examples")
L_POLY = ((0, 0), (50, 0), (50, 50), (100, 50), (100, 100), (0, 100))


# ------------------------------------------------------------------------------------------------ geometry
def test_l_panel_body_volume_and_no_strut_across_the_reentrant_void():
    L = Prism(L_POLY, "z", 0, 30)
    sh = BodyShape(L)
    assert sh.volume == pytest.approx(7500 * 30, rel=1e-9)
    m = generate(sh, options=GenerationOptions(seed=2))
    mid = 0.5 * (m.x[m.struts[:, 0]] + m.x[m.struts[:, 1]])
    assert np.all(L.sdf(mid) > -1e-6), "a strut crosses the re-entrant void of the L"
    assert np.all(L.sdf(m.x) > -1e-6)
    # the tessellation fills the body: cells add up to its volume
    assert m.cell_volume.sum() == pytest.approx(sh.volume, rel=0.02)
    # the re-entrant corner carries a surface node (a corner feature)
    assert np.min(np.linalg.norm(m.x - np.array([50.0, 50.0, 15.0]), axis=1)) < 8.0


def test_notched_beam_zone_faces_and_thin_notch():
    beam = Box((0, 0, 0), (200, 50, 30)) - Box((98.5, -1, -1), (101.5, 25, 31), name="notch")
    sh = BodyShape(beam, zone=Box((60, -10, -10), (140, 60, 40)))
    assert sh.volume == pytest.approx(80 * 50 * 30 - 3 * 25 * 30, rel=1e-9)
    m = generate(sh, options=GenerationOptions(seed=1))
    x = m.x
    notch = m.nodes_on("notch")
    assert len(notch) > 20
    on_plane = (np.isclose(x[notch, 0], 98.5, atol=1e-6) | np.isclose(x[notch, 0], 101.5, atol=1e-6)
                | np.isclose(x[notch, 1], 25.0, atol=1e-6))
    assert on_plane.all(), "a node named 'notch' is not on the notch faces"
    iface = m.nodes_on("interface")
    assert np.all(np.isclose(x[iface, 0], 60.0, atol=1e-6) | np.isclose(x[iface, 0], 140.0, atol=1e-6))
    for f, a, c in (("y0", 1, 0.0), ("y1", 1, 50.0), ("z0", 2, 0.0), ("z1", 2, 30.0)):
        assert np.allclose(x[m.nodes_on(f), a], c, atol=1e-6)
    mid = 0.5 * (x[m.struts[:, 0]] + x[m.struts[:, 1]])
    assert not np.any((mid[:, 0] > 98.5) & (mid[:, 0] < 101.5) & (mid[:, 1] < 25.0)), "a strut crosses the notch"


def test_cylinder_surface_nodes_lie_on_the_cylinder():
    c = Cylinder((0, 0, 0), "z", 40.0, 30.0)
    sh = BodyShape(c)
    m = generate(sh, options=GenerationOptions(seed=1))
    lat = m.nodes_on("surface")
    r = np.hypot(m.x[lat, 0], m.x[lat, 1])
    assert np.allclose(r, 40.0, atol=1e-6)
    assert m.cell_volume.sum() == pytest.approx(np.pi * 40 ** 2 * 30, rel=0.03)


def test_nested_solid_cut_makes_a_circumferential_groove():
    """A cut may be a nested CSG solid: a cylinder Ø 100 × 100 with a 3 mm annular groove r 40 … 50 (the
    notched-cylinder G_F specimen): the lattice volume is the cylinder's minus the annulus', and the groove's faces
    are named by its primitive."""
    d = {"body": {"add": [{"cylinder": {"center": [0, 0, 0], "axis": "z", "radius": 50, "length": 100}}],
                  "cut": [{"solid": {"add": [{"name": "groove", "cylinder": {"center": [0, 0, 48.5], "axis": "z",
                                                                               "radius": 51, "length": 3}}],
                                     "cut": [{"cylinder": {"center": [0, 0, 48], "axis": "z", "radius": 40,
                                                           "length": 4}}]}}]},
         "fixture": [{"name": "b", "type": "platen", "face": "z0"},
                     {"name": "t", "type": "platen", "face": "z1", "control": "displacement"}]}
    sc = scene_from_dict(d)
    m = generate(BodyShape(sc.body, sc.faces, None), MixDesign(sizes=(8.0, 10.0), fractions=None),
                 GenerationOptions(seed=1))
    assert m.cell_volume.sum() == pytest.approx(np.pi * 50 ** 2 * 100 - np.pi * (50 ** 2 - 40 ** 2) * 3, rel=0.01)
    g = m.x[m.nodes_on("groove")]
    r = np.hypot(g[:, 0], g[:, 1])
    assert len(g) and r.min() == pytest.approx(40.0, abs=0.05) and r.max() <= 50.0 + 1e-6
    with pytest.raises(InputError, match="nested solid takes no name"):
        scene_from_dict(dict(d, body={"add": d["body"]["add"], "cut": [dict(d["body"]["cut"][0], name="x")]}))


# ------------------------------------------------------------------------------------------------ schema
BASE = {"body": {"add": [{"box": {"lo": [0, 0, 0], "hi": [100, 50, 40]}}]},
        "fixture": [{"name": "bot", "type": "platen", "face": "y0"},
                    {"name": "top", "type": "platen", "face": "y1", "control": "displacement", "direction": 1}]}


LEVER = {"name": "lev", "type": "lever", "face": "y1", "along": "z", "at": [20.0, 80.0], "actuator": 50.0,
         "width": 6.0, "beam_height": 20.0, "control": "displacement"}


def _with(**kw):
    d = json.loads(json.dumps(BASE))
    for k, v in kw.items():
        d[k] = v
    return d


@pytest.mark.parametrize("doc, words", [
    (_with(bdy={}), ["bdy", "did you mean 'body'"]),
    (_with(control={"periods_to_peek": 3}), ["periods_to_peek", "periods_to_peak"]),
    (_with(control={"dt_factor": 1.5}), ["dt_factor", "1.5", "(0, 1]"]),
    (_with(control={"periods_to_peak": 0}), ["periods_to_peak", "> 0"]),
    (_with(fixture=[{"name": "a", "type": "platen", "face": "y2"},
                    {"name": "b", "type": "platen", "face": "y1", "control": "displacement"}]),
     ["face = 'y2'", "valid faces"]),
    (_with(fixture=[{"name": "a", "type": "platen", "face": "y0"}]), ["every fixture is 'fixed'"]),
    (_with(fixture=[{"name": "a", "type": "line", "face": "y0", "along": "z"},
                    {"name": "b", "type": "platen", "face": "y1", "control": "displacement"}]), ["needs 'at'"]),
    (_with(fixture=[{"name": "a", "type": "platen", "face": "y0", "lateral": "friction"},
                    {"name": "b", "type": "platen", "face": "y1", "control": "displacement"}]), ["mu"]),
    (_with(body={"add": [{"box": {"lo": [0, 0, 0], "hi": [100, -5, 40]}}]}), ["every hi must exceed its lo"]),
    (_with(body={"add": [{"cylinder": {"center": [0, 0, 0], "axis": "w", "radius": 5, "length": 3}}]}), ["axis"]),
    (_with(mix={"d_0": 8, "sise": 3}), ["sise"]),
    (_with(zone={"lattice": "all", "E": 3e4}), ["apply to lattice = 'region' or 'auto' only"]),
    (_with(stop={"drop": 1.5}), ["[stop] drop", "(0, 1)"]),
    (_with(fixture=[BASE["fixture"][0], dict(LEVER, actuator=5.0)]), ["actuator = 5 mm", "strictly between"]),
    (_with(fixture=[BASE["fixture"][0], dict(LEVER, hinges=["roller", "roller"])]), ["make one pad a pin",
                                                                                    "hold = 'pin'"]),
    (_with(fixture=[BASE["fixture"][0], dict(LEVER, hold="hinge")]), ["hold", "'hinge'"]),
    (_with(zone={"lattice": "auto", "islands": "yes"}), ["[zone] islands = 'yes'", "true or false"]),
    (_with(zone={"lattice": "region", "add": [{"box": {"lo": [0, 0, 0], "hi": [50, 50, 40]}}], "merge_gap": 3}),
     ["apply to lattice = 'auto' only"]),
    (_with(fixture=[BASE["fixture"][0], dict(LEVER, at=[40.0])]), ["at = [40.0]", "[p1, p2]"]),
    (_with(fixture=[BASE["fixture"][0], dict(LEVER, lateral="free")]), ["'lateral' does not apply to a lever"]),
    (_with(fixture=[BASE["fixture"][0], {k: v for k, v in LEVER.items() if k != "beam_height"}]),
     ["a lever needs 'beam_height'"]),
    (_with(fixture=[BASE["fixture"][0], dict(LEVER, control="load")]), ["a lever is displacement-controlled"]),
    (_with(fixture=BASE["fixture"] + [{"name": "f", "type": "platen", "face": "x1", "control": "displacement",
                                       "follows": "nope"}]), ["follows = 'nope'", "candidates: ['top']"]),
    (_with(fixture=BASE["fixture"] + [{"name": "f", "type": "platen", "face": "x1", "control": "load",
                                       "follows": "top"}]), ["follows needs control = 'displacement'"]),
    (_with(fixture=BASE["fixture"] + [{"name": "f", "type": "platen", "face": "x1", "control": "displacement",
                                       "follows": "top", "value": 0.1}]), ["'value' does not apply"]),
    (_with(fixture=BASE["fixture"] + [{"name": "f", "type": "platen", "face": "x1", "control": "displacement",
                                       "follows": "top", "ratio": 0}]), ["ratio", "> 0"]),
])
def test_bad_scene_input_is_refused_with_a_message_naming_it(doc, words):
    with pytest.raises(InputError) as e:
        scene_from_dict(doc)
    for w in words:
        assert w in str(e.value), (w, str(e.value))


def test_example_scenes_parse_and_have_at_most_60_lines():
    for f in ("three_point_bending.toml", "l_panel.toml", "splitting_cylinder.toml"):
        p = os.path.join(EXAMPLES, f)
        sc = load_scene(p)
        assert sc.driver.control == "displacement"
        n = sum(1 for line in open(p))
        assert n <= 60, (f, n)


# ------------------------------------------------------------------------------------------------ runs
@pytest.fixture(scope="module")
def tpb(tmp_path_factory):
    out = tmp_path_factory.mktemp("tpb")
    sc = load_scene(os.path.join(EXAMPLES, "three_point_bending.toml"))
    return run(sc, smoke=True, out=str(out)), out


def test_three_point_bending_smoke_physics(tpb):
    res, out = tpb
    s = res.summary()
    assert s["n_fe_nodes"] > 0 and 0 < s["lattice_volume_fraction"] < 1
    p = res.peak("load.F")
    assert p["peak_reached"] and res.stopped_by.startswith("post-peak drop")
    assert p["value"] > 50.0 and p["index"] > 0           # not the t = 0 start-up impulse
    F, L, R = res.series("load.F"), res.series("left.F"), res.series("right.F")
    k = p["index"]
    # quasi-static equilibrium at the peak: the two supports carry the load; symmetric span → about half each
    assert L[k] + R[k] == pytest.approx(F[k], rel=0.03)
    assert L[k] / F[k] == pytest.approx(0.5, abs=0.1)
    assert res.energy_balance_error < 1e-6
    # a crack opens the notch: CMOD grows after the peak and the dissipated energy is positive
    cmod = res.series("CMOD")
    assert cmod[-1] > 2 * cmod[k] > 0
    assert res.series("W_diss_N")[-1] > 0
    for f in ("curves.csv", "summary.json", "load_displacement.png", "crack_map.png", "history.csv"):
        assert os.path.isfile(os.path.join(out, f)), f
    js = json.load(open(os.path.join(out, "summary.json")))
    for key in ("scene", "seed", "n_struts", "n_fe_nodes", "lattice_volume_fraction", "n_steps", "wall_s",
                "energy_balance_error", "peaks", "stopped_by"):
        assert key in js
    assert js["peaks"]["load.F"]["unit"] == "N"


def test_three_point_bending_partial_lattice_matches_full_lattice(tpb):
    """Lattice only in the middle 60 mm (FE ends with the supports) against the whole beam latticed, same scene
    otherwise (smoke mix, seed 1): measured 725.8 vs 752.2 N (−3.5 %); tolerance 10 %."""
    import dataclasses
    from csl_fem.scene import Zone
    res, _ = tpb
    sc = load_scene(os.path.join(EXAMPLES, "three_point_bending.toml"))
    full = run(dataclasses.replace(sc, zone=Zone()), smoke=True)
    assert full.summary()["n_fe_nodes"] == 0 and full.summary()["n_struts"] > res.summary()["n_struts"]
    assert res.peak("load.F")["value"] == pytest.approx(full.peak("load.F")["value"], rel=0.10)
    assert full.energy_balance_error < 1e-6


def test_cli_run_refuses_bad_output_before_computing(tmp_path):
    f = tmp_path / "x.txt"
    f.write_text("not a directory")
    r = subprocess.run([sys.executable, "-m", "csl_fem.cli", "run", os.path.join(EXAMPLES, "l_panel.toml"),
                        "--smoke", "--out", str(f)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "--out" in r.stderr
    r = subprocess.run([sys.executable, "-m", "csl_fem.cli", "run", os.path.join(EXAMPLES, "nope.toml"),
                        "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "not found" in r.stderr


@pytest.fixture(scope="module")
def cylinder_run(tmp_path_factory):
    sc = load_scene(os.path.join(EXAMPLES, "splitting_cylinder.toml"))
    return run(sc, smoke=True, out=str(tmp_path_factory.mktemp("cyl")))


def test_splitting_cylinder_smoke_equilibrium_and_strength(cylinder_run):
    res = cylinder_run
    p = res.peak("top.F")
    assert p["peak_reached"]
    k = p["index"]
    top, bot = res.series("top.F"), res.series("bottom.F")
    assert bot[k] == pytest.approx(top[k], rel=0.03)          # the two bearing strips carry the same force
    f_sp = 2 * p["value"] / (np.pi * 75.0 * 30.0)            # splitting tensile strength 2F/(π D L) [MPa]
    assert 1.0 < f_sp < 8.0
    assert res.energy_balance_error < 1e-9


def _scene_peak_subprocess(out, mpi=False, example="l_panel.toml", fixtures=("load", "base"), ranks=2):
    code = ("import sys, json; from csl_fem.scene import load_scene, run; "
            f"r = run(load_scene({os.path.join(EXAMPLES, example)!r}), smoke=True); "
            "from csl_fem import parallel; "
            f"a, b = {fixtures!r}; "
            "print('RESULT', json.dumps([r.peak(a + '.F')['value'], float(r.series(b + '.F')[r.peak(a + '.F')['index']]), "
            "r.n_steps, r.energy_balance_error, r.summary().get('mpi')])) if parallel.is_root() else None")
    cmd = [sys.executable, "-c", code]
    if mpi:
        cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", str(ranks)] + cmd
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT")][-1]
    return json.loads(line[6:])


@pytest.mark.mpi
def test_l_panel_smoke_serial_equals_mpi_and_base_carries_the_load(tmp_path):
    s = _scene_peak_subprocess(tmp_path)
    m = _scene_peak_subprocess(tmp_path, mpi=True)
    assert s[4] is None                                     # serial: no mpi block
    blk = m[4]                                              # mpirun -n 2: the lattice distributed (the default)
    assert blk["ranks"] == 2 and blk["edge_cut"] > 0 and min(blk["ghost_nodes_per_rank"]) > 0
    assert all(r > 0 for r in blk["max_rss_mb_per_rank"])
    assert s[2] == m[2]
    assert m[0] == pytest.approx(s[0], rel=1e-6)           # FE condensed over 2 ranks: round-off only
    assert s[1] == pytest.approx(s[0], rel=0.05)            # the glued base pulls the panel down: it balances the load
    assert s[3] < 1e-9


def test_a_follower_moves_in_proportion_to_the_driver_and_the_energy_balances():
    """Proportional loading (Nooru-Mohamed paths 6): a 40 mm cube on a bottom platen (z, y held), the top platen
    pulled up, a side platen pushed in x against the opposite one with u_S = 0.5 u_T at every record; both do
    work, and the energy balances."""
    doc = {"body": {"add": [{"box": {"lo": [0, 0, 0], "hi": [40, 40, 40]}}]},
           "fixture": [{"name": "bot", "type": "platen", "face": "z0", "lateral": ["y"]},
                       {"name": "T", "type": "platen", "face": "z1", "control": "displacement", "direction": 1,
                        "lateral": ["y"]},
                       {"name": "S", "type": "platen", "face": "x0", "control": "displacement", "direction": 1,
                        "follows": "T", "ratio": 0.5, "lateral": "free"},
                       {"name": "back", "type": "platen", "face": "x1", "lateral": "free"}],
           "stop": {"max_displacement": 0.02, "drop": False}}
    sc = scene_from_dict(doc)
    assert sc.driver.name == "T"
    res = run(sc, smoke=True)
    uT, uS = res.series("T.u"), res.series("S.u")
    moving = uT > 1e-4
    assert moving.sum() > 10
    assert np.allclose(uS[moving], 0.5 * uT[moving], rtol=1e-9)
    assert res.stopped_by.startswith("max_displacement")
    assert res.series("S.F")[-1] > 0 and res.series("T.F")[res.peak("T.F")["index"]] > 0
    assert res.energy_balance_error < 1e-6


# ------------------------------------------------------------------------------------------------ the lever beam
@pytest.fixture(scope="module")
def fps50(tmp_path_factory):
    out = tmp_path_factory.mktemp("fps50")
    sc = load_scene(os.path.join(EXAMPLES, "paper", "four_point_shear_D50.toml"))
    return run(sc, smoke=True, out=str(out)), out


@pytest.mark.parametrize("path, driver, held_shear, ratio", [
    ("0", "T", None, None), ("shear", "S", None, None), ("4a", "T", 5000.0, None), ("4b", "T", 10000.0, None),
    ("4c", "T", 27380.0, None), ("6a", "T", None, 1.0), ("6b", "T", None, 0.5), ("6c", "T", None, 1 / 3)])
def test_every_nooru_mohamed_path_is_a_scene(path, driver, held_shear, ratio):
    """The paper's Section 7 loading paths as scene files: what drives each, the shear force held first (paths 4),
    the proportional ratio δ_S/δ_T (paths 6)."""
    sc = load_scene(os.path.join(EXAMPLES, "paper", f"nooru_mohamed_{'path' + path if path != 'shear' else path}.toml"))
    assert sc.driver.name == driver
    if held_shear is not None:
        assert [(st.driver, st.value) for st in sc.stages] == [("S", held_shear), ("T", None)]
    fol = [f for f in sc.fixtures if f.follows]
    assert [(f.name, f.follows) for f in fol] == ([("S", "T")] if ratio else [])
    if ratio:
        assert fol[0].ratio == pytest.approx(ratio)


def test_four_point_shear_scenes_parse_with_their_lever_geometry():
    for f, ratio in (("four_point_shear.toml", 0.05), ("four_point_shear_c04.toml", 0.1),
                     ("four_point_shear_D50.toml", 0.05)):
        p = os.path.join(EXAMPLES, "paper", f)
        sc = load_scene(p)
        lev = sc.driver
        assert lev.kind == "lever" and lev.hinges == ("pin", "roller")
        (p1, p2), a = lev.pads, lev.actuator
        assert (a - p1) / (p2 - a) == pytest.approx(ratio)              # F_2/F_1 = c/S (paper Section 6)
        assert sum(1 for line in open(p)) <= 60


@pytest.mark.parametrize("example, ratio", [("four_point_shear_D50.toml", 0.05), ("four_point_shear_c04.toml", 0.1)])
def test_lever_static_split_is_the_lever_ratio(example, ratio):
    """The static solution for a unit actuator displacement (smoke mix): the steel lever beam on a pinned and a
    rolling pad splits the force as F_2/F_1 = (a − p_1)/(p_2 − a) = c/S within 2 % (the pin's horizontal force times
    the beam depth is a small couple), the pads pass the actuator force on, and the two supports carry it back."""
    from csl_fem.fe.coupling import couple, coupled_static_solution
    from csl_fem.scene import build
    b = build(load_scene(os.path.join(EXAMPLES, "paper", example)).for_smoke())
    pvs = {}
    for name, op, mapping, match in b.fe_regions:
        if name == "lever_load":
            d = np.zeros(op.n1)
            d[op.set1_select(component=1, group="actuator")] = -1.0          # push down (−y) by 1 mm
            pvs[name] = couple(b.model, op, mapping, kinematic_history=1.0, direction=d, match=match, name=name,
                               tie="fe_slaves")
        else:
            pvs[name] = couple(b.model, op, mapping, match=match, name=name, tie="fe_slaves")
    U = coupled_static_solution(b.model, list(pvs.values()))
    rec = {}
    for pv in pvs.values():
        pv.forces(U, 0.0)
        rec.update(pv.record())
    F1, F2 = rec["lever_load_pad_1_P3_y"], rec["lever_load_pad_2_P3_y"]       # lattice on the pads: push up
    def P1_y(pv):               # Σ of the set-1 (actuator / support apex) forces on the FE part along y [N]
        return float(pv.P1()[pv.op.set1_select(component=1)].sum())
    F = -P1_y(pvs["lever_load"])                                              # the actuator pushes down
    assert F > 0 and F1 > 0 and F2 > 0
    assert F2 / F1 == pytest.approx(ratio, rel=0.02)
    assert F1 + F2 == pytest.approx(F, rel=1e-8)
    R = sum(P1_y(pvs[f"pad_support_{k}"]) for k in "AB")                      # the knife edges push up
    assert R == pytest.approx(F, rel=1e-6)


def _fpb_doc(support_hold, lever_hold):
    """Four-point bending through a spreader lever (actuator at mid-span, pads at the third points), lattice in
    the middle, FE ends with two line supports (the new-user experiment of the issue-10 docs check)."""
    lev = dict(LEVER, at=[100.0, 200.0], actuator=150.0, width=8.0, beam_height=30.0, direction=-1, name="load")
    if lever_hold:
        lev["hold"] = lever_hold
    return {"body": {"add": [{"box": {"lo": [0, 0, 0], "hi": [300, 60, 40]}}]},
            "zone": {"lattice": "region", "add": [{"box": {"lo": [80, -1, -1], "hi": [220, 61, 41]}}], "E": 35000.0,
                     "guard": "off"},
            "fixture": [lev, {"name": "left", "type": "line", "face": "y0", "along": "z", "at": 20.0,
                              "hold": support_hold},
                        {"name": "right", "type": "line", "face": "y0", "along": "z", "at": 280.0}]}


def _static_lever(doc):
    """(F2/F1 of the lever's pads, |across|/|normal| force of its actuator) of the scene's static analysis."""
    from csl_fem.scene import build, static_solution
    st = static_solution(build(scene_from_dict(doc).for_smoke()), "load")
    lv = st.providers["lever_load"]
    P1 = lv.P1()
    return (st.records["lever_load_pad_2_P3_y"] / st.records["lever_load_pad_1_P3_y"],
            abs(P1[lv.op.set1_select(component=0)].sum()) / abs(P1[lv.op.set1_select(component=1)].sum()))


def test_lever_actuator_roller_by_default_so_pin_supports_do_not_close_a_frame():
    """A pin + roller supported beam under a spreader lever: with the actuator a roller (default) the pads share the
    load as the lever says (F2/F1 = 1); a pinned actuator closes a horizontal frame with the pin support (the
    new-user check found F1/F2 = 2.4): the scene still runs, but the share across is large — and run() warns."""
    r_def, _ = _static_lever(_fpb_doc("pin", None))
    assert r_def == pytest.approx(1.0, rel=0.02)
    r_pin, share = _static_lever(_fpb_doc("pin", "pin"))
    assert share > 0.05 and abs(r_pin - 1.0) > 0.1
    r_ok, share_ok = _static_lever(_fpb_doc("roller", "pin"))        # rollers under a pinned actuator: fine
    assert r_ok == pytest.approx(1.0, rel=0.02) and share_ok < 0.05


def test_a_pad_left_on_the_fe_part_gets_a_lattice_island_and_the_lever_still_splits_right():
    """four_point_shear_partial.toml without its explicit island under lever pad 2: the build adds one (the pad is
    glued to lattice nodes), says so, and the lever's static split is still c/S = 0.05 within 2 %."""
    import tomllib
    from csl_fem.scene import build
    with open(os.path.join(EXAMPLES, "paper", "four_point_shear_partial.toml"), "rb") as f:
        d = tomllib.load(f)
    d["zone"]["add"] = d["zone"]["add"][:1]            # only x_m ± 50: pad 2 (x = 410) is on the FE part
    logged = []
    b = build(scene_from_dict(d).for_smoke(), log=lambda *a, **k: logged.append(" ".join(map(str, a))))
    isl = b.fe_info["pad_islands"]
    assert [(i["fixture"], i["pad"]) for i in isl] == [("load", 2)]
    lo, hi = (np.asarray(v) for v in isl[0]["box"])
    assert lo[0] < 410 - 7 and hi[0] > 410 + 7 and lo[1] < 100 - 10 < hi[1]
    assert any("lattice island" in m for m in logged)
    from csl_fem.scene import static_solution
    rec = static_solution(b, "load").records
    assert rec["lever_load_pad_2_P3_y"] / rec["lever_load_pad_1_P3_y"] == pytest.approx(0.05, rel=0.02)


def test_lever_scene_smoke_run_softens_and_balances(fps50):
    """Four-point shear D = 50 run to failure (smoke mix, faster loading): the pads pass the actuator force on at
    every record, the supports carry it back before the peak within 5 % (inertia), the run stops after the peak
    and the energy balances."""
    res, _ = fps50
    F, F1, F2 = (res.series(k) for k in ("load.F", "load.F1", "load.F2"))
    R = res.series("support_A.F") + res.series("support_B.F")
    ip = res.peak("load.F")["index"]
    pre = (np.arange(len(F)) < ip) & (F > 0.3 * F[ip])
    assert pre.sum() >= 3
    assert np.all(np.abs((F1 + F2)[1:] - F[1:]) < 1e-6 * F[ip])          # massless FE: the pads pass F on exactly
    assert np.all(np.abs(R[pre] / F[pre] - 1) < 0.05)
    assert res.stopped_by.startswith("post-peak drop")
    assert res.energy_balance_error < 1e-6
    s = res.summary()
    assert s["fe"]["levers"]["load"]["lever_ratio_F2_over_F1"] == pytest.approx(0.05)


@pytest.mark.slow
def test_four_point_shear_partial_lattice_matches_full_lattice_on_the_smoke_mix(tmp_path):
    """D = 100, c/D = 0.2 with the smoke mix: the lattice in x_m ± 50 mm plus an island under lever pad 2 (24.8 %
    of the volume), FE elsewhere, against the full lattice — peak within 5 % (measured 33.91 vs 33.85 kN, seed 1,
    2026-12-18); ~5 min on 2 cores."""
    full = run(load_scene(os.path.join(EXAMPLES, "paper", "four_point_shear.toml")), smoke=True)
    part = run(load_scene(os.path.join(EXAMPLES, "paper", "four_point_shear_partial.toml")), smoke=True)
    assert part.summary()["lattice_volume_fraction"] < 0.3
    assert part.peak("load.F")["value"] == pytest.approx(full.peak("load.F")["value"], rel=0.05)
    assert part.energy_balance_error < 1e-6


@pytest.mark.mpi
def test_lever_scene_under_mpi_matches_serial(tmp_path, fps50):
    res, _ = fps50
    m = _scene_peak_subprocess(tmp_path, mpi=True, example="paper/four_point_shear_D50.toml",
                               fixtures=("load", "support_A"))
    assert m[2] == res.n_steps
    assert m[0] == pytest.approx(res.peak("load.F")["value"], rel=1e-6)


# ------------------------------------------------------------------------------------------------ automatic zone
def _tpb_doc(zone, **stop):
    d = {"scene": {"name": "3PB zone test"},
         "body": {"add": [{"box": {"lo": [0, 0, 0], "hi": [150, 50, 40]}}],
                  "cut": [{"name": "notch", "box": {"lo": [73.5, -1, -1], "hi": [76.5, 25, 41]}}]},
         "zone": zone,
         "fixture": [{"name": "load", "type": "pad", "face": "y1", "along": "z", "at": 75.0, "width": 10.0,
                      "control": "displacement"},
                     {"name": "left", "type": "line", "face": "y0", "along": "z", "at": 12.5, "hold": "pin"},
                     {"name": "right", "type": "line", "face": "y0", "along": "z", "at": 137.5}]}
    if stop:
        d["stop"] = stop
    return d


def test_auto_zone_of_a_notched_beam_holds_the_notch_tip_and_not_the_ends():
    from csl_fem.scene.auto import AutoZoneOptions, auto_zone
    from csl_fem.scene.build import mix_of
    sc = scene_from_dict(_tpb_doc({"lattice": "auto"}))
    zone, info = auto_zone(sc, mix_of({"d_0": 8.0}), AutoZoneOptions())
    lo, hi = zone.bounds()
    tip = np.array([75.0, 25.0, 20.0])
    assert np.all(lo < tip - 10) and np.all(hi > tip + 10)          # the notch tip and a margin around it
    assert lo[0] > 12.5 + 5 and hi[0] < 137.5 - 5                  # not the supports at the ends
    assert 0.2 < info["zone_volume_fraction_estimate"] < 0.8


_TPB_SMALL_TOML = """
[scene]
name = "3PB zone test"
[body]
add = [{ box = { lo = [0, 0, 0], hi = [150, 50, 40] } }]
cut = [{ name = "notch", box = { lo = [73.5, -1, -1], hi = [76.5, 25, 41] } }]
[zone]
lattice = "region"
add = [{ box = { lo = [62, -1, -1], hi = [88, 51, 41] } }]
E = 35000.0
guard = "stop"
[[fixture]]
name = "load"
type = "pad"
face = "y1"
along = "z"
at = 75.0
width = 10.0
control = "displacement"
[[fixture]]
name = "left"
type = "line"
face = "y0"
along = "z"
at = 12.5
hold = "pin"
[[fixture]]
name = "right"
type = "line"
face = "y0"
along = "z"
at = 137.5
"""


def test_guard_stops_a_run_whose_zone_is_too_small(tmp_path):
    """The 26 mm zone: the guard stops the run, and says at the start that the zone is narrower than 2 × the band
    (every lattice strut is in the band). The CLI writes the files and exits 4 with the reason on stderr."""
    doc = _tpb_doc({"lattice": "region", "add": [{"box": {"lo": [62, -1, -1], "hi": [88, 51, 41]}}],
                    "E": 35000.0, "guard": "stop"})
    logged = []
    res = run(scene_from_dict(doc), smoke=True, log=lambda *a, **k: logged.append(" ".join(map(str, a))))
    assert res.stopped_by.startswith("guard"), res.stopped_by
    g = res.info["guard"]
    assert "interface" in res.stopped_by and g["tripped"]
    assert g["band_share_of_lattice_struts"] > 0.9 and "too narrow" in g["narrow_zone"]
    assert any("warning: guard:" in m and "too narrow" in m for m in logged)
    f = tmp_path / "small.toml"
    f.write_text(_TPB_SMALL_TOML)
    r = subprocess.run([sys.executable, "-m", "csl_fem.cli", "run", str(f), "--smoke", "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=600, env=dict(os.environ, NUMBA_NUM_THREADS="1"))
    assert r.returncode == 4, r.stderr[-2000:]
    assert "stopped by the interface guard" in r.stderr
    man = json.load(open(tmp_path / "o" / "run.json"))
    assert man["results"]["stopped_by"]["1"].startswith("guard")
    assert (tmp_path / "o" / "summary.json").exists()


def test_a_zone_outside_the_body_is_refused_before_computing():
    doc = _tpb_doc({"lattice": "region", "add": [{"box": {"lo": [500, -1, -1], "hi": [560, 51, 41]}}], "E": 35000.0})
    from csl_fem.scene import build
    with pytest.raises(InputError, match=r"bounds \[500.0.*does not overlap the body"):
        build(scene_from_dict(doc).for_smoke(), log=lambda *a: None)


def test_guard_grow_grows_the_zone_as_written_not_the_pad_islands():
    """A pad outside the hand zone gets a lattice island from the build; the guard's growth starts from the zone as
    written (grown by 2 d_a), and the next build adds the island again — not the bounding box of zone + island."""
    from csl_fem.scene import build
    from csl_fem.scene.run import _grow
    doc = _tpb_doc({"lattice": "region", "add": [{"box": {"lo": [95, -1, -1], "hi": [125, 51, 41]}}], "E": 35000.0})
    b = build(scene_from_dict(doc).for_smoke(), log=lambda *a: None)
    assert b.fe_info["pad_islands"]                           # the load pad at x = 75 sits on the FE part
    lo, hi = (np.asarray(v) for v in _grow(b.scene, b).bounds())
    da = b.mix.da
    assert lo[0] == pytest.approx(95 - 2 * da) and hi[0] == pytest.approx(125 + 2 * da)


def test_guard_floor_crack_waits_for_a_crack_across_the_band():
    """guard_floor: "crack" (default) trips only once the band holds G_t × band × thickness (one crack across the band
    through the 40 mm beam), "facet" at ½ G_t d_a² — earlier, on the first damaged facets; a floor above anything the
    band can hold never trips. On the too-small zone both rules trip, "facet" first (docs/speed_accuracy.md §8:
    "facet" also stopped right zones on their diffuse pre-peak damage)."""
    zone = {"lattice": "region", "add": [{"box": {"lo": [62, -1, -1], "hi": [88, 51, 41]}}], "E": 35000.0}
    crack = run(scene_from_dict(_tpb_doc(zone)), smoke=True, log=lambda *a: None)
    facet = run(scene_from_dict(_tpb_doc(dict(zone, guard_floor="facet"))), smoke=True, log=lambda *a: None)
    gc, gf = crack.info["guard"], facet.info["guard"]
    mat, da = crack.built.material, crack.built.mix.da
    assert gc["floor_rule"] == "crack" and gc["floor_N_mm"] == pytest.approx(mat.G_t * gc["band_mm"] * 40.0)
    assert gf["floor_rule"] == "facet" and gf["floor_N_mm"] == pytest.approx(0.5 * mat.G_t * da ** 2)
    assert gc["tripped"] and gf["tripped"]
    assert facet.n_steps < crack.n_steps
    assert gf["W_band_end"] < gc["floor_N_mm"] < gc["W_band_end"]       # facet tripped before a crack's worth
    never = run(scene_from_dict(_tpb_doc(dict(zone, guard_floor=1e9, guard="off"))), smoke=True, log=lambda *a: None)
    assert not never.info["guard"]["crack_reached_interface"]
    with pytest.raises(InputError, match=r"guard_floor = 'crak'.*'crack'"):
        scene_from_dict(_tpb_doc(dict(zone, guard_floor="crak")))
    with pytest.raises(InputError, match=r"guard_floor"):
        scene_from_dict(_tpb_doc(dict(zone, guard_floor=-1.0)))


def test_guard_off_runs_on_and_reports_that_the_crack_reached_the_interface():
    """guard = 'off' on the too-small zone: the run is not stopped by the guard, but its summary (and the log) say
    that the crack reached the lattice–FE interface, with the message guard = 'stop' would have given."""
    sc = scene_from_dict(_tpb_doc({"lattice": "region", "add": [{"box": {"lo": [62, -1, -1], "hi": [88, 51, 41]}}],
                                   "E": 35000.0, "guard": "off"}))
    logged = []
    res = run(sc, smoke=True, log=lambda *a, **k: logged.append(" ".join(map(str, a))))
    g = res.info["guard"]
    assert not res.stopped_by.startswith("guard") and not g["tripped"]
    assert g["crack_reached_interface"] and "interface" in g["message"] and g["mode"].startswith("off")
    assert any("guard = 'off'" in m for m in logged)


def test_guard_grow_ends_with_a_zone_that_matches_the_full_lattice():
    """guard = 'grow' from the too-small zone: the zone grows until the crack stays away from the interface; the peak
    then agrees with the full-lattice smoke beam (752 N measured) within 10 %."""
    sc = scene_from_dict(_tpb_doc({"lattice": "region", "add": [{"box": {"lo": [62, -1, -1], "hi": [88, 51, 41]}}],
                                   "E": 35000.0, "guard": "grow"}))
    res = run(sc, smoke=True, log=lambda *a: None)
    tried = res.info["guard"]["zones_tried"]
    assert len(tried) >= 2 and tried[0]["tripped"] and not tried[-1]["tripped"]
    assert tried[-1]["zone_box"][1][0] - tried[-1]["zone_box"][0][0] > 26.0
    assert res.peak("load.F")["value"] == pytest.approx(752.2, rel=0.10)


@pytest.mark.mpi
def test_lattice_only_scene_under_mpi_is_bit_identical(tmp_path):
    """The splitting cylinder (lattice only): on the distributed lattice (the default under mpirun) mpirun -n 2 gives
    the serial numbers bit for bit."""
    s = _scene_peak_subprocess(tmp_path, example="splitting_cylinder.toml", fixtures=("top", "bottom"))
    m = _scene_peak_subprocess(tmp_path, mpi=True, example="splitting_cylinder.toml", fixtures=("top", "bottom"))
    assert s[:4] == m[:4]                                   # peak, force at it, steps, energy error: bit for bit
    assert s[4] is None and m[4]["ranks"] == 2              # the mpi block only under mpirun


def test_nooru_mohamed_scene_frames_on_several_faces_with_grip():
    """The paper's Nooru-Mohamed plate as a scene: L-frames glued to two faces each (a list of faces, an explicit
    axis, a grip depth, per-axis lateral holds); a few steps run (no DOF claimed twice) and the frames' node sets are
    the ones the problem script uses (top face + left side above the notch band, 5 mm deep)."""
    import dataclasses
    sc = load_scene(os.path.join(EXAMPLES, "paper", "nooru_mohamed_path0.toml"))
    sc = dataclasses.replace(sc, control=dataclasses.replace(sc.control, t_end=2e-5)).for_smoke()
    res = run(sc, log=lambda *a: None)
    fx = res.built.fixtures
    x = res.built.meso.x
    T, S, low = fx["T"].nodes, fx["S"].nodes, fx["lower"].nodes
    assert set(S) <= set(T) and not (set(T) & set(low))
    assert np.all((x[T, 1] >= 200 - 5 - 1e-9) | ((x[T, 0] <= 5 + 1e-9) & (x[T, 1] >= 112.5 - 1e-9)))
    assert np.any(x[T, 1] < 200 - 1e-6) and np.any(x[T, 1] > 200 - 1e-6)     # gripped below the face, and the face
    assert fx["T"].axis == 1 and fx["S"].axis == 0 and fx["T"].sign == 1.0
    assert res.n_steps > 10


def test_stages_nooru_mohamed_4a_holds_the_shear_force_while_the_tension_runs():
    """[[stage]]: the shear platen is load-controlled to 5 kN with the tension frame free (zero force), then held
    at 5 kN while the tension platen is displacement-controlled to past the peak (paper path 4a)."""
    sc = load_scene(os.path.join(EXAMPLES, "paper", "nooru_mohamed_path4a.toml"))
    res = run(sc, smoke=True, log=lambda *a: None)
    st = res.info["stages"]
    assert [s["driver"] for s in st] == ["S", "T"] and st[1]["start_s"] > 0
    t = res.history["time"]
    S, T = res.series("S.F"), res.series("T.F")
    after = t >= st[1]["start_s"]
    assert np.allclose(S[after], 5000.0, rtol=1e-9)              # held under load control
    assert np.abs(T[(t > 0) & ~after]).max() < 1e-6 * 5000.0      # free before its stage
    p = res.peak("T.F")
    assert p["peak_reached"] and t[p["index"]] > st[1]["start_s"]
    assert res.energy_balance_error < 1e-6


@pytest.mark.parametrize("stage, words", [
    ([{"driver": "nope"}], ["driver = 'nope'"]),
    ([{"driver": "bot"}], ["fixed fixture"]),
    ([{"driver": "top", "value": 0.1}, {"driver": "top"}], ["drives two stages"]),
    ([{"driver": "top"}, {"driver": "top"}], ["only the last stage may omit value"]),
])
def test_bad_stages_are_refused(stage, words):
    with pytest.raises(InputError) as e:
        scene_from_dict(_with(stage=stage))
    for w in words:
        assert w in str(e.value)


def test_load_control_stops_at_the_runaway_and_reports_the_load_carried():
    """A prism pulled under load control: after the peak the specimen cannot carry the growing load; the run stops
    with a runaway message instead of reporting the last prescribed force, and the reaction of the held platen
    (positive: it balances the pull) stays near the strength."""
    d = {"body": {"add": [{"box": {"lo": [0, 0, 0], "hi": [50, 50, 100]}}]},
         "fixture": [{"name": "bottom", "type": "platen", "face": "z0"},
                     {"name": "top", "type": "platen", "face": "z1", "control": "load", "direction": 1}]}
    res = run(scene_from_dict(d), smoke=True, log=lambda *a: None)
    assert res.stopped_by.startswith("load-control runaway"), res.stopped_by
    f_t = res.peak("bottom.F")["value"] / (50.0 * 50.0)          # MPa
    assert 0.8 < f_t < 4.0
    assert res.peak("top.F")["value"] / 2500.0 < 1.5 * f_t


def test_gauge_across_a_thin_notch_takes_each_face_once():
    from csl_fem.scene.build import build
    sc = load_scene(os.path.join(EXAMPLES, "three_point_bending.toml")).for_smoke()
    b = build(sc)
    na, nb = b.gauges["CMOD"]
    x = b.meso.x
    assert not (set(na) & set(nb))
    assert np.all(x[na, 0] <= 75.0) and np.all(x[nb, 0] >= 75.0)


@pytest.mark.mpi
@pytest.mark.mpi_full
def test_three_point_bending_smoke_under_mpi_matches_serial(tmp_path, tpb):
    """The shipped 3PB scene (lattice + condensed FE ends + a pad) under mpirun -n 2: the FE parts are condensed over
    the two ranks, the lattice distributed (the default) — the result agrees with the serial run to round-off."""
    res, _ = tpb
    m = _scene_peak_subprocess(tmp_path, mpi=True, example="three_point_bending.toml", fixtures=("load", "left"))
    assert m[2] == res.n_steps
    assert m[0] == pytest.approx(res.peak("load.F")["value"], rel=1e-6)


# ------------------------------------------------------------------------------------------------ every shipped scene
_BUILD_ALL = """
import glob, json, os
from csl_fem.scene import load_scene, build
from csl_fem import parallel
os.chdir({root!r})
out = {{}}
for f in sorted(glob.glob("examples/*.toml") + glob.glob("examples/paper/*.toml")):
    b = build(load_scene(f).for_smoke(), log=lambda *a, **k: None)
    out[f] = [int(b.model.struts.shape[0]), int(b.n_fe_nodes), sorted(r[0] for r in b.fe_regions),
              [float(b.meso.x.sum()), float(b.model.volume.sum())]]
if parallel.is_root():
    print("RESULT", json.dumps(out))
"""


@pytest.mark.mpi
@pytest.mark.mpi_full
def test_every_shipped_scene_builds_with_smoke_serially_and_under_mpi_alike():
    """Every scene file under examples/ and examples/paper/ builds with --smoke (meso-structure, model, FE regions
    meshed and condensed) serially and under mpirun -n 2; the ranks generate the same lattice (struts, node
    coordinates, strut volumes bit for bit) and the same FE part."""
    root = os.path.dirname(EXAMPLES)
    code = _BUILD_ALL.format(root=root)
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    res = []
    for mpi in (False, True):
        cmd = [sys.executable, "-c", code]
        if mpi:
            cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", "2"] + cmd
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=900, env=env)
        assert r.returncode == 0, r.stderr[-3000:]
        res.append(json.loads([ln for ln in r.stdout.splitlines() if ln.startswith("RESULT")][-1][6:]))
    serial, par = res
    assert len(serial) >= 20 and set(serial) == set(par)
    assert serial == par
    for f, (ns, nfe, regions, _) in serial.items():
        assert ns > 500, f
        if "partial" in f or f.endswith(("three_point_bending.toml", "l_panel.toml")):
            assert "fe" in regions and nfe > 0, f


# ------------------------------------------------------------------------------------------------ distributed lattice
_RUN_MODES = """
import json, sys
import numpy as np
from csl_fem.scene import load_scene, build, run
from csl_fem import parallel
b = build(load_scene({scene!r}).for_smoke(), log=lambda *a, **k: None)
for mode in {modes!r}:
    r = run(b, lattice_mpi=mode, log=lambda *a, **k: None)
    if parallel.is_root():
        np.savez({out!r} + "_" + mode + ".npz", U=r.U, S=r.S, **{{"h_" + k: v for k, v in r.history.items()}})
        with open({out!r} + "_" + mode + ".json", "w") as f:
            json.dump(dict(mpi=r.summary().get("mpi"), stopped_by=r.stopped_by, n_steps=r.n_steps), f)
"""


def _run_modes(tmp_path, example, modes, mpi):
    """Run the smoke variant of ``example`` once per lattice_mpi mode (serially, or under mpirun -n 2 on one built
    scene, so the FE regions are condensed on the same distributed mesh for every mode); each mode's history, U, S
    (rank 0) and summary fields."""
    out = str(tmp_path / ("mpi" if mpi else "serial"))
    cmd = [sys.executable, "-c", _RUN_MODES.format(scene=os.path.join(EXAMPLES, example), modes=list(modes), out=out)]
    if mpi:
        cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", "2"] + cmd
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    res = {}
    for m in modes:
        with np.load(f"{out}_{m}.npz") as z:
            arr = {k: z[k] for k in z.files}
        res[m] = (arr, json.load(open(f"{out}_{m}.json")))
    return res


def _assert_same_run(a, b):
    """Every history column, U and S equal bit for bit (np.array_equal), the same stop."""
    (x, jx), (y, jy) = a, b
    assert set(x) == set(y)
    for k in x:
        assert np.array_equal(x[k], y[k]), k
    assert jx["stopped_by"] == jy["stopped_by"] and jx["n_steps"] == jy["n_steps"]


def _assert_distributed_block(blk, n_struts):
    """The mpi block of a 2-rank distributed run: each rank owns part of the nodes, ghosts on both sides, the struts
    per rank add up to n_struts + edge cut (a cut strut is evaluated on both ranks), imbalance = max/mean."""
    assert blk["ranks"] == 2 and blk["lattice"].startswith("distributed")
    assert blk["energies"] == "exact"
    assert all(g > 0 for g in blk["ghost_nodes_per_rank"])
    assert blk["edge_cut"] > 0 and sum(blk["struts_per_rank"]) == n_struts + blk["edge_cut"]
    assert max(blk["struts_per_rank"]) < n_struts
    spr = blk["struts_per_rank"]
    assert blk["imbalance"] == pytest.approx(max(spr) / (sum(spr) / 2), rel=1e-12)


@pytest.mark.mpi
def test_tension_prism_scene_on_the_distributed_lattice_is_the_serial_run_bit_for_bit(tmp_path):
    """The Table 1 tension prism (lattice only, glued platens, damping), smoke: under mpirun -n 2 the default
    lattice_mpi = "distributed" gives the serial ExplicitSolver's history (every column), U and S bit for bit."""
    ser = _run_modes(tmp_path, "paper/tension_prism.toml", ["distributed"], mpi=False)["distributed"]
    par = _run_modes(tmp_path, "paper/tension_prism.toml", ["distributed"], mpi=True)["distributed"]
    assert ser[1]["mpi"] is None                          # serial: ExplicitSolver, no mpi block
    assert ser[1]["stopped_by"].startswith("post-peak drop")
    _assert_same_run(ser, par)
    _assert_distributed_block(par[1]["mpi"], ser[0]["S"].shape[0])


@pytest.mark.mpi
def test_three_point_bending_scene_on_the_distributed_lattice_matches_serial(tmp_path, tpb):
    """The shipped 3PB scene (lattice + condensed FE ends + the loading pad; the guard reads the state gathered on
    rank 0), smoke, mpirun -n 2 with the default lattice_mpi = "distributed": the same steps and stop as the
    serial run, every history column within 1e-8 of its largest value + 1e-9 (N, mm, N·mm), U within 1e-12 mm.
    Not bit for bit: the FE regions are condensed over the 2 ranks (sums in another order; the pad's condensation
    under MPI even differs in the last bits from one call to the next, ≈ 1e-12 relative), as with the replicated
    lattice (test_three_point_bending_smoke_under_mpi_matches_serial). Measured: ≈ 1e-12 relative."""
    res, _ = tpb
    h, js = _run_modes(tmp_path, "three_point_bending.toml", ["distributed"], mpi=True)["distributed"]
    blk = js["mpi"]
    _assert_distributed_block(blk, h["S"].shape[0])
    assert blk["fe_coupled_nodes"] > 0
    assert js["n_steps"] == res.n_steps and js["stopped_by"] == res.stopped_by
    assert set(res.history) == {k[2:] for k in h if k.startswith("h_")}
    bad = {}
    for k, v in res.history.items():
        a = h["h_" + k]
        fin = np.isfinite(v)                              # (a column of a provider without that quantity: NaN)
        assert np.array_equal(fin, np.isfinite(a)), k
        if fin.any():
            d = float(np.max(np.abs(a[fin] - v[fin])))
            if d > 1e-8 * np.max(np.abs(v[fin])) + 1e-9:
                bad[k] = d
    assert not bad, bad
    assert np.max(np.abs(h["U"] - res.U)) < 1e-12
    assert res.U.shape == h["U"].shape and res.S.shape == h["S"].shape


@pytest.mark.mpi
def test_cli_lattice_mpi_replicated_gives_the_serial_files(tmp_path):
    """``csl-fem run --lattice-mpi replicated`` under mpirun -n 2 (every rank holds the whole lattice: ExplicitSolver
    on each) on the tension prism smoke: history.csv and curves.csv byte for byte the serial run's; the JSON's mpi
    block is the replicated one (all struts on every rank, no ghosts, edge cut 0)."""
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    scene = os.path.join(EXAMPLES, "paper", "tension_prism.toml")
    docs = []
    for name, pre, extra in (("ser", [], []), ("rep", ["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", "2"],
                                               ["--lattice-mpi", "replicated"])):
        cmd = pre + [sys.executable, "-m", "csl_fem.cli", "run", scene, "--smoke", "--out", str(tmp_path / name),
                     "--json", str(tmp_path / f"{name}.json")] + extra
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
        assert r.returncode == 0, r.stderr[-3000:]
        docs.append(json.load(open(tmp_path / f"{name}.json")))
    for f in ("history.csv", "curves.csv"):
        assert (tmp_path / "ser" / f).read_bytes() == (tmp_path / "rep" / f).read_bytes(), f
    assert "mpi" not in docs[0]
    blk = docs[1]["mpi"]
    assert blk["lattice"].startswith("replicated") and blk["edge_cut"] == 0
    assert blk["struts_per_rank"] == [docs[0]["n_struts"]] * 2 and blk["ghost_nodes_per_rank"] == [0, 0]


def test_bad_lattice_mpi_is_refused_in_the_scene_and_on_the_command_line(tmp_path):
    with pytest.raises(InputError) as e:
        scene_from_dict(_with(control={"lattice_mpi": "distribute"}))
    for w in ("[control] lattice_mpi", "'distribute'", "'distributed'", "'replicated'"):
        assert w in str(e.value), (w, str(e.value))
    assert scene_from_dict(BASE).control.lattice_mpi == "distributed"
    assert scene_from_dict(_with(control={"lattice_mpi": "replicated"})).control.lattice_mpi == "replicated"
    r = subprocess.run([sys.executable, "-m", "csl_fem.cli", "run", os.path.join(EXAMPLES, "l_panel.toml"), "--smoke",
                        "--out", str(tmp_path / "o"), "--lattice-mpi", "shared"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "--lattice-mpi = 'shared'" in r.stderr and "'distributed'" in r.stderr
    assert not (tmp_path / "o").exists()                  # refused before the output directory is made
    with pytest.raises(InputError, match="lattice_mpi = 'both'"):
        run(scene_from_dict(BASE), smoke=True, lattice_mpi="both")


def test_mix_sizes_without_fractions_is_the_fuller_grading_and_material_file_is_found_beside_the_scene(tmp_path,
                                                                                                      monkeypatch):
    """Two traps of the new-user check: a material file's [mix] (sizes without fractions, a Fuller mix) pasted into
    a scene was refused with a misleading 'fractions has 3 entries' message; a relative [material] file was looked
    up only in the current directory, not beside the scene."""
    from csl_fem.scene.build import material_of, mix_of
    m = mix_of({"sizes": [6.35, 16.0]})
    assert m.fractions is None and m == mix_of({"d_a": 16.0, "d_0": 6.35})
    assert mix_of({"sizes": [4.75, 6.35, 10.0], "fractions": [0.05, 0.1, 0.16]}).fractions == (0.05, 0.1, 0.16)
    d = tmp_path / "job"
    d.mkdir()
    (d / "mat.toml").write_text("[parameters]\nsigma_t = 2.5\nsigma_s = 7.5\nsigma_c = 100.0\n")
    monkeypatch.chdir(tmp_path)
    assert material_of({"file": "mat.toml"}, scene_dir=str(d)).sigma_t == 2.5        # beside the scene
    assert material_of({"file": "job/mat.toml"}).sigma_t == 2.5                      # the current directory
    with pytest.raises(InputError, match=r"\[material\] file = 'nope.toml' not found \(looked in .*job/nope.toml"):
        material_of({"file": "nope.toml"}, scene_dir=str(d))


@pytest.mark.mpi
@pytest.mark.parametrize("ranks", [pytest.param(1, marks=pytest.mark.mpi_full), 2,
                                   pytest.param(3, marks=pytest.mark.mpi_full), pytest.param(4, marks=pytest.mark.mpi_full)])
def test_nooru_mohamed_scene_on_the_distributed_lattice_is_serial_bit_for_bit(tmp_path, ranks):
    """Issue 12's Nooru-Mohamed case: the path-0 plate (lattice only, L-frames glued to two faces each, so the
    platens' nodes lie on several ranks), smoke, on the distributed lattice under mpirun -n 2, 3 and 4 (-n 1 runs the
    serial solver): the peak, the force at it, the steps and the energy error are the serial ones bit for bit."""
    kw = dict(example=os.path.join("paper", "nooru_mohamed_path0.toml"), fixtures=("T", "S"))
    s = _scene_peak_subprocess(tmp_path, **kw)
    m = _scene_peak_subprocess(tmp_path, mpi=True, ranks=ranks, **kw)
    assert s[:4] == m[:4]
    if ranks == 1:
        assert m[4] is None                  # one rank: the serial solver, no mpi block
    else:
        assert m[4]["ranks"] == ranks and len(m[4]["nodes_per_rank"]) == ranks and min(m[4]["ghost_nodes_per_rank"]) > 0


@pytest.mark.mpi
@pytest.mark.mpi_full
@pytest.mark.parametrize("ranks", [3, 4])
def test_four_point_shear_scene_with_fe_on_the_distributed_lattice_matches_serial(tmp_path, ranks):
    """Issue 12's four-point-shear case: the D = 50 beam with the steel lever (FE, condensed) and its supports on
    FE pads, smoke, on the distributed lattice under mpirun -n 3 and 4 (2: test_lever_scene_under_mpi_matches_serial):
    the same steps; the peak and the support force at it within 1e-8 relative — the FE condensation under MPI varies
    between calls by round-off (≈ 1e-9 of the pad matrices), the lattice part is bit for bit."""
    kw = dict(example=os.path.join("paper", "four_point_shear_D50.toml"), fixtures=("load", "support_A"))
    s = _scene_peak_subprocess(tmp_path, **kw)
    m = _scene_peak_subprocess(tmp_path, mpi=True, ranks=ranks, **kw)
    assert m[2] == s[2]
    assert m[0] == pytest.approx(s[0], rel=1e-8) and m[1] == pytest.approx(s[1], rel=1e-8)
    assert m[3] < 1e-9 and s[3] < 1e-9
    assert m[4]["ranks"] == ranks and m[4]["fe_coupled_nodes"] > 0


@pytest.mark.mpi
@pytest.mark.mpi_full
def test_scene_checkpoint_resume_under_mpirun_is_the_uninterrupted_run(tmp_path):
    """``csl-fem run --checkpoint-every 300`` of the tension prism (smoke, post-peak stop) under mpirun -n 2 on the
    distributed lattice writes one checkpoint per rank (the last two kept); a run that is left with only the older
    checkpoints (step 4499 of 5020: as after a kill) and resumed with ``--resume`` on 2 ranks ends at the same step
    with the same stop and every history column bit for bit — the post-peak criterion replays the restored records,
    so it knows the peak; its summary says where it resumed. The same serially; a resume on another number of ranks,
    or serially from the ranks' files, is refused (exit 2) with a message naming both, and computes nothing."""
    import shutil
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    scene = os.path.join(EXAMPLES, "paper", "tension_prism.toml")

    def cli(out, ranks, *extra):
        pre = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", str(ranks)] if ranks else []
        cmd = pre + [sys.executable, "-m", "csl_fem.cli", "run", scene, "--smoke", "--out", str(out),
                     "--checkpoint-every", "300", "--json", str(out) + ".json", *extra]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)

    for ranks, files in ((2, "checkpoint.rank*of2.prev.h5"), (0, "checkpoint.prev.h5")):
        ref, res = tmp_path / f"ref{ranks}", tmp_path / f"res{ranks}"
        r = cli(ref, ranks)
        assert r.returncode == 0, r.stderr[-3000:]
        res.mkdir()
        for f in ref.glob(files):                        # keep only the older checkpoint(s), under the current name
            shutil.copy(f, res / f.name.replace(".prev", ""))
        r = cli(res, ranks, "--resume")
        assert r.returncode == 0, r.stderr[-3000:]
        a, b = np.load(ref / "history.npz"), np.load(res / "history.npz")
        assert a.files == b.files and all(np.array_equal(a[k], b[k]) for k in a.files)
        ja, jb = json.load(open(str(ref) + ".json")), json.load(open(str(res) + ".json"))
        assert ja["stopped_by"] == jb["stopped_by"] and ja["stopped_by"].startswith("post-peak drop")
        assert ja["resumed_from_step"] is None and 0 < jb["resumed_from_step"] < ja["n_steps"] - 300
    assert np.array_equal(np.load(tmp_path / "ref0" / "history.npz")["top_force"],
                          np.load(tmp_path / "ref2" / "history.npz")["top_force"])       # distributed = serial
    for ranks, words in ((3, "written by mpirun -n 2 on the distributed lattice; this run has 3 ranks"),
                         (0, "written by mpirun -n 2 on the distributed lattice; this run is serial")):
        bad = tmp_path / f"bad{ranks}"
        shutil.copytree(tmp_path / "ref2", bad)
        before = sorted(os.listdir(bad))
        r = cli(bad, ranks, "--resume")
        assert r.returncode != 0 and words in r.stderr + r.stdout
        assert sorted(os.listdir(bad)) == before
    r = cli(tmp_path / "ref2", 0, "--resume", "--overwrite")
    assert r.returncode == 2 and "--resume and --overwrite exclude each other" in r.stderr
    (tmp_path / "empty").mkdir()                           # a mistyped --out: no silent fresh start
    r = cli(tmp_path / "empty", 0, "--resume")
    assert r.returncode == 2 and "holds no checkpoint" in r.stderr and os.listdir(tmp_path / "empty") == []


@pytest.mark.parametrize("fx, msg", [
    # the classic slip: along = "x" for a line across a beam whose span is x — `at` is then a z coordinate
    ({"name": "left", "type": "line", "face": "y0", "along": "x", "at": 12.5, "hold": "pin"}, None),
    ({"name": "left", "type": "line", "face": "y0", "along": "x", "at": 137.5, "hold": "pin"},
     r"fixture 'left': at = 137.5 mm lies outside the body: with along = 'x' on face 'y0' it is the z coordinate, "
     r"and the body spans z = 0 … 40 mm"),
    ({"name": "load", "type": "pad", "face": "y1", "along": "z", "at": 151.0, "width": 10.0,
      "control": "displacement"}, r"fixture 'load': at = 151.0 mm .* x = 0 … 150 mm"),
])
def test_a_fixture_position_outside_the_body_names_the_axis_it_is_measured_on(fx, msg):
    """`at` is measured across the line (along the face's third axis): a position outside the body's extent on that
    axis is refused with the axis and the valid range, instead of a mesh error later ("no node under its pad")."""
    d = _tpb_doc({})
    del d["zone"]
    d["fixture"] = [f for f in d["fixture"] if f["name"] != fx["name"]] + [fx]
    if msg is None:
        scene_from_dict(d)                      # inside 0 … 40 on z: accepted (a valid, if unusual, line along x)
    else:
        with pytest.raises(InputError, match=msg):
            scene_from_dict(d)
