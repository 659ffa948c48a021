"""The paper's experiments as scene files (examples/paper/, issue 10 item 2): the calibration specimens of Table 1
(tension prism, compression cube, notched cylinder) and the Nooru-Mohamed paths 4b, pure shear and path 0 with a
partial lattice, each built and run with --smoke — asserting physics: the platens' reactions balance, the energy
balances, compression is an order stronger than tension, the notch localises the crack, the held shear force
stays held, the partial lattice agrees with the full one. Units: N, mm, s (forces N, stresses MPa).

Reference numbers quoted below were measured on the smoke variants (mix d_0 = 8 mm, seed 1) when the scenes were
written; docs/validation.md §5 has the full-size runs."""
import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from csl_fem.scene import load_scene, run

HERE = os.path.dirname(os.path.abspath(__file__))
PAPER = os.path.join(HERE, "..", "examples", "paper")
#: new scene → (driving fixture, its control)
NEW = {"tension_prism.toml": ("top", "displacement"), "compression_cube.toml": ("top", "displacement"),
       "compression_cube_frictionless.toml": ("top", "displacement"),
       "fracture_cylinder.toml": ("top", "displacement"), "nooru_mohamed_path4b.toml": ("T", "displacement"),
       "nooru_mohamed_shear.toml": ("S", "displacement"), "nooru_mohamed_path0_partial.toml": ("T", "displacement")}
#: peak F_T of the full-lattice path-0 scene (nooru_mohamed_path0.toml) with --smoke, seed 1 [N], measured
PATH0_SMOKE_PEAK = 16616.5


def _scene(name, t_end=None):
    sc = load_scene(os.path.join(PAPER, name))
    if t_end is not None:
        sc = dataclasses.replace(sc, control=dataclasses.replace(sc.control, t_end=t_end))
    return sc


def _run(name, t_end=None):
    return run(_scene(name, t_end), smoke=True, log=lambda *a: None)


def _energy_ok(res, tol_end=1e-6, tol_all=1e-4):
    """The balance error at the end of the run (all the work done) below ``tol_end``; the largest over the records
    (from 1 % of the work put in on: the smoke runs have few records, and a constant start-up residual of the
    mid-point scheme of ~1e-4 N·mm weighs 1e-5 there) below ``tol_all``."""
    assert abs(res.history["energy_error"][-1]) < tol_end
    assert res.energy_balance_error < tol_all


def test_new_paper_scenes_parse_fit_60_lines_and_drive_what_the_paper_drives():
    for f, (drv, ctl) in NEW.items():
        p = os.path.join(PAPER, f)
        sc = load_scene(p)
        assert (sc.driver.name, sc.driver.control) == (drv, ctl), f
        n = sum(1 for _ in open(p))
        assert n <= 60, (f, n)
    sc = load_scene(os.path.join(PAPER, "nooru_mohamed_path4b.toml"))
    assert [(s.driver, s.value) for s in sc.stages] == [("S", 10000.0), ("T", None)]
    sc = load_scene(os.path.join(PAPER, "nooru_mohamed_path0_partial.toml"))
    lo, hi = sc.zone.region.bounds()
    assert (lo[1], hi[1]) == (50.0, 150.0) and sc.zone.skin == 5.0      # the module's --band 50, --skin 5


# ------------------------------------------------------------------------------------------------ Table 1
@pytest.fixture(scope="module")
def tension():
    return _run("tension_prism.toml")


def test_tension_prism_platens_balance_and_strength(tension):
    res = tension
    p = res.peak("top.F")
    assert p["peak_reached"] and p["index"] > 0 and res.stopped_by.startswith("post-peak drop")
    k = p["index"]
    top, bot = res.series("top.F"), res.series("bottom.F")
    assert bot[k] == pytest.approx(top[k], rel=0.03)          # quasi-static: the fixed platen carries the pull
    f_t = p["value"] / (100.0 * 100.0)                        # MPa (smoke mix: 2.24 measured)
    assert 1.0 < f_t < 4.0
    assert res.series("W_diss_N")[-1] > res.series("W_diss_T")[-1] > 0     # a tensile (mode I) crack
    _energy_ok(res)


def test_compression_cube_is_an_order_stronger_than_the_tension_prism(tension):
    """Glued platens, run to δ ≈ 0.3 mm (the smoke cube's plateau; 49 MPa measured, the smoke prism 2.24 MPa):
    the largest compressive force (a lower bound of the peak) is 10–40 × the tensile peak (paper: f_c/f_t = 23)."""
    res = _run("compression_cube.toml", t_end=1.8e-3)
    top, bot = res.series("top.F"), res.series("bottom.F")
    Fc = top.max()
    k = int(np.argmax(top))
    assert bot[k] == pytest.approx(top[k], rel=0.03)
    assert res.series("top.u")[-1] > 0.25                     # pushed in (−z: the top's direction)
    ratio = (Fc / 1e4) / (tension.peak("top.F")["value"] / 1e4)
    assert 10.0 < ratio < 40.0, ratio
    _energy_ok(res)
    # frictionless platens (the lower bracket): the two pins take out the rigid in-plane motions and carry next to
    # nothing (statically determinate; 0.3 % measured), and without the platens' confinement the cube is softer at
    # the same shortening (0.1 mm: 209 against 279 kN measured)
    fr = _run("compression_cube_frictionless.toml", t_end=1.6e-3)
    Ff = fr.series("top.F")
    assert fr.series("top.u")[-1] > 0.1
    for pin in ("pin_centre.F", "pin_edge.F"):
        assert np.abs(fr.series(pin)).max() < 0.01 * Ff.max()
    assert np.interp(0.1, fr.series("top.u"), Ff) < 0.9 * np.interp(0.1, res.series("top.u"), top)
    _energy_ok(fr)


def test_fracture_cylinder_notch_geometry_and_localisation():
    """The groove (two overlapping half-annulus prism cuts): no strut passes through it, its faces carry the finer
    node spacing of a 3 mm cut (268 nodes on the lower ring face, median neighbour distance 3.2 mm measured; 10 mm
    would give ~30); after the peak the 10 mm extensometer across the notch opens faster than the platens move
    (the softening is in the notch, the rest unloads elastically: 1.16 measured)."""
    res = _run("fracture_cylinder.toml")
    m = res.built.meso
    x = m.x
    mid = 0.5 * (x[m.struts[:, 0]] + x[m.struts[:, 1]])
    r = np.hypot(mid[:, 0], mid[:, 1])
    inside = (r > 40.23 + 0.5) & (np.abs(mid[:, 2] - 100.0) < 1.4)      # strictly inside the 3 mm groove
    assert not np.any(inside), "a strut crosses the groove"
    assert np.any((r > 40.23 + 0.5) & np.isclose(np.abs(mid[:, 2] - 100.0), 1.5))   # struts on its faces exist
    notch = m.nodes_on("notch")
    on_ring = notch[np.isclose(x[notch, 2], 98.5, atol=1e-6)]
    assert len(on_ring) > 100
    from scipy.spatial import cKDTree
    d, _ = cKDTree(x[on_ring]).query(x[on_ring], k=2)
    assert np.median(d[:, 1]) < 4.0                            # nodes about one notch width apart
    p = res.peak("top.F")
    assert p["peak_reached"]
    k = p["index"]
    assert res.series("bottom.F")[k] == pytest.approx(p["value"], rel=0.03)
    f_net = p["value"] / (np.pi * 40.0 ** 2)                   # net-section strength [MPa] (1.99 measured)
    assert 1.0 < f_net < 4.0
    cod, u = res.series("COD"), res.series("top.u")
    assert cod[-1] - cod[k] > 0.9 * (u[-1] - u[k]) > 0
    _energy_ok(res)


# ------------------------------------------------------------------------------------------------ Nooru-Mohamed
def test_path4b_holds_the_shear_force_while_the_tension_runs_and_lowers_the_tensile_peak():
    """F_S to 10 kN with the tension frame free, then tension with F_S held (rtol 1e-9, load control); the lower
    frame's x reaction carries it (within 5 %: the plate is quasi-static); the tensile peak is below path 0's
    (smoke, seed 1: 13.56 kN against 16.62 kN measured, −18 %; the paper's lattice −22 %)."""
    res = _run("nooru_mohamed_path4b.toml")
    st = res.info["stages"]
    assert [s["driver"] for s in st] == ["S", "T"] and st[1]["start_s"] > 0
    t = res.history["time"]
    S, T, Rx = res.series("S.F"), res.series("T.F"), res.series("lower_x.F")
    after = t >= st[1]["start_s"]
    assert np.allclose(S[after], 10000.0, rtol=1e-9)
    assert np.abs(T[(t > 0) & ~after]).max() < 1e-6 * 10000.0
    p = res.peak("T.F")
    k = p["index"]
    assert p["peak_reached"] and t[k] > st[1]["start_s"]
    assert Rx[k] == pytest.approx(10000.0, rel=0.05)
    assert 0.5 * PATH0_SMOKE_PEAK < p["value"] < 0.95 * PATH0_SMOKE_PEAK
    _energy_ok(res)


def test_pure_shear_path_balances_and_is_stronger_than_tension():
    """Shear under displacement control, the tension frame at zero force: the lower frame's x reaction balances F_S;
    the shear peak is 1.3–2.5 × path 0's tensile peak (smoke: 29.45 / 16.62 kN = 1.77 measured; paper 32.8/17.4)."""
    res = _run("nooru_mohamed_shear.toml", t_end=2.6e-3)
    p = res.peak("S.F")
    assert p["peak_reached"], p
    k = p["index"]
    assert res.series("lower_x.F")[k] == pytest.approx(p["value"], rel=0.03)
    assert np.abs(res.series("T.F")).max() < 1e-6 * p["value"]          # load control at zero force
    assert 1.3 < p["value"] / PATH0_SMOKE_PEAK < 2.5
    _energy_ok(res)


def test_path0_partial_lattice_matches_the_full_lattice():
    """Lattice band |y − 100| ≤ 50 mm, FE blocks elsewhere (half the plate's volume): the tensile peak within 5 % of
    the full-lattice smoke scene (16.30 against 16.62 kN measured, −1.9 %); the lower frame (FE bottom face +
    lattice side) carries the pull (the rest goes through the FE block's held side, whose y reaction has no
    channel). The scene's interface guard only reports (guard = "off": the module has none)."""
    res = _run("nooru_mohamed_path0_partial.toml")
    s = res.summary()
    assert s["n_fe_nodes"] > 0 and 0.4 < s["lattice_volume_fraction"] < 0.6
    p = res.peak("T.F")
    assert p["peak_reached"] and res.stopped_by.startswith("post-peak drop")
    assert p["value"] == pytest.approx(PATH0_SMOKE_PEAK, rel=0.05)
    k = p["index"]
    assert 0.9 < res.series("lower.F")[k] / p["value"] <= 1.001
    assert np.abs(res.series("S.F")).max() < 1e-6 * p["value"]
    _energy_ok(res, tol_all=1e-5)


# ------------------------------------------------------------------------------------------------ MPI
@pytest.mark.mpi
def test_tension_prism_under_mpi_is_bit_identical(tension):
    """Lattice only: under mpirun -n 2 the scene runs the distributed lattice (owner computes, serial gather order),
    so it gives the serial history bit for bit."""
    code = ("import json; from csl_fem.scene import load_scene, run; from csl_fem import parallel; "
            f"r = run(load_scene({os.path.join(PAPER, 'tension_prism.toml')!r}), smoke=True, log=lambda *a: None); "
            "print('RESULT', json.dumps([r.peak('top.F')['value'], r.n_steps, list(map(float, r.series('bottom.F')))]))"
            " if parallel.is_root() else None")
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", "2", sys.executable, "-c", code]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    peak, n, bot = json.loads([ln for ln in r.stdout.splitlines() if ln.startswith("RESULT")][-1][6:])
    assert n == tension.n_steps
    assert peak == tension.peak("top.F")["value"]
    assert bot == list(map(float, tension.series("bottom.F")))
