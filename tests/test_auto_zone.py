"""The automatic lattice zone as connected hot regions (csl_fem.scene.auto, issue 14). Units: N, mm, MPa.

A beam with two notches far apart gets two lattice islands (a Union of two boxes) instead of one box over both and
the cold beam between them; the single-notch beam keeps its one box bit for bit; a run on the two-island zone (FE
part = body − zone in three pieces, four lattice–FE interface faces) gives the full lattice's peak within the stated
tolerance.
"""
import os

import numpy as np
import pytest

from csl_fem.scene import run, scene_from_dict
from csl_fem.scene.auto import (AutoZoneOptions, auto_zone, grow_zone, hot_components, merge_boxes, zone_boxes)
from csl_fem.scene.build import mix_of
from csl_fem.scene.csg import Box, Union
from csl_fem.validate import InputError

SMOKE_MIX = {"d_0": 8.0}     # d_a = 10 mm


def _two_notch_doc(zone):
    """Simply supported beam 320 × 50 × 30 mm (span 300 mm), loaded at mid-span x = 160 through a rocker pad;
    a 25 mm notch under the load and a deeper 35 mm notch at x = 60 (bending moment 1/3 of the maximum, net
    section 15 mm, so the two notches compete for the crack): two hot spots 100 mm apart with a cold beam between
    them (σ_1 < 0.45 σ_ref around x = 110)."""
    L, H, B, xs, xc = 320.0, 50.0, 30.0, 60.0, 160.0
    return {"scene": {"name": "two-notch beam"},
            "body": {"add": [{"box": {"lo": [0, 0, 0], "hi": [L, H, B]}}],
                     "cut": [{"name": "notch", "box": {"lo": [xc - 1.5, -1, -1], "hi": [xc + 1.5, 25.0, B + 1]}},
                             {"name": "notch", "box": {"lo": [xs - 1.5, -1, -1], "hi": [xs + 1.5, 35.0, B + 1]}}]},
            "zone": zone, "mix": dict(SMOKE_MIX),
            "fixture": [{"name": "load", "type": "pad", "face": "y1", "along": "z", "at": xc, "width": 10.0,
                         "control": "displacement"},
                        {"name": "left", "type": "line", "face": "y0", "along": "z", "at": 10.0, "hold": "pin"},
                        {"name": "right", "type": "line", "face": "y0", "along": "z", "at": L - 10.0}],
            "control": {"peak_factor": 5.0, "periods_to_peak": 1.0, "records": 1000},
            "stop": {"drop": 0.6}}


def _notched_beam_doc():
    """The notched three-point-bending beam of examples/three_point_bending.toml (150 × 50 × 40 mm, a0 = 25 mm)."""
    return {"scene": {"name": "3PB zone test"},
            "body": {"add": [{"box": {"lo": [0, 0, 0], "hi": [150, 50, 40]}}],
                     "cut": [{"name": "notch", "box": {"lo": [73.5, -1, -1], "hi": [76.5, 25, 41]}}]},
            "zone": {"lattice": "auto"},
            "fixture": [{"name": "load", "type": "pad", "face": "y1", "along": "z", "at": 75.0, "width": 10.0,
                         "control": "displacement"},
                        {"name": "left", "type": "line", "face": "y0", "along": "z", "at": 12.5, "hold": "pin"},
                        {"name": "right", "type": "line", "face": "y0", "along": "z", "at": 137.5}]}


AUTO = {"lattice": "auto", "threshold": 0.45, "E": 35000.0, "skin": 5.0}


# ------------------------------------------------------------------------------------------------ the pieces
def test_hot_components_split_cells_that_share_no_node():
    # two pairs of tetrahedra sharing a face each, the pairs apart; one cold cell bridging them
    cells = np.array([[0, 1, 2, 3], [1, 2, 3, 4], [10, 11, 12, 13], [11, 12, 13, 14], [4, 5, 6, 10]])
    hot = np.array([True, True, True, True, False])
    n, lab = hot_components(cells, hot)
    assert n == 2
    assert lab[0] == lab[1] != lab[2] == lab[3] and lab[4] == -1
    n2, _ = hot_components(cells, np.ones(5, bool))        # the bridge hot: one region
    assert n2 == 1


def test_merge_boxes_joins_overlapping_and_near_boxes_only():
    a = ([0, 0, 0], [10, 10, 10])
    b = ([5, 5, 5], [20, 20, 20])           # overlaps a
    c = ([24, 0, 0], [30, 10, 10])          # 4 mm from b along x
    d = ([100, 0, 0], [110, 10, 10])        # far
    out = merge_boxes([a, b, c, d], gap=5.0)
    assert len(out) == 2
    np.testing.assert_array_equal(out[0][0], [0, 0, 0])
    np.testing.assert_array_equal(out[0][1], [30, 20, 20])
    np.testing.assert_array_equal(out[1][0], [100, 0, 0])
    assert len(merge_boxes([a, b, c, d], gap=3.0)) == 3  # 4 mm apart: kept apart below a 4 mm gap


def test_zone_boxes_grow_clip_and_reach_through():
    lo, hi = np.zeros(3), np.array([300.0, 50.0, 30.0])
    pts = [np.array([[50.0, 20, 5], [60, 30, 25]]), np.array([[200.0, 20, 5], [210, 30, 25]])]
    bx = zone_boxes(pts, lo, hi, margin=12.0, da=10.0, gap=10.0)
    assert len(bx) == 2
    np.testing.assert_allclose(bx[0][0], [38, -1, -1])       # y, z: within d_a of the faces → through the body
    np.testing.assert_allclose(bx[0][1], [72, 51, 31])
    np.testing.assert_allclose(bx[1][0], [188, -1, -1])
    one = zone_boxes(pts, lo, hi, margin=12.0, da=10.0, gap=10.0, islands=False)
    assert len(one) == 1 and one[0][0][0] == 38 and one[0][1][0] == 222
    bx = zone_boxes(pts, lo, hi, margin=10.0, da=10.0, gap=10.0)
    assert bx[0][0][1] == 10 and bx[0][1][1] == 40                  # exactly d_a from the faces: kept


def test_grow_zone_grows_each_island_and_merges_when_they_meet():
    body = Box((0, 0, 0), (300, 50, 30))
    z = Union((Box((40, -1, -1), (70, 51, 31)), Box((120, -1, -1), (160, 51, 31))))
    g = grow_zone(z, body, 20.0)
    assert isinstance(g, Union) and len(g.parts) == 2
    assert g.parts[0].lo[0] == 20 and g.parts[0].hi[0] == 90 and g.parts[1].lo[0] == 100
    assert g.parts[0].lo[1] == -1                             # clipped 1 mm beyond the body
    g2 = grow_zone(z, body, 30.0)                             # 70 + 30 ≥ 120 − 30: one box
    assert isinstance(g2, Box) and g2.lo[0] == 10 and g2.hi[0] == 190
    b = grow_zone(Box((62, -1, -1), (88, 51, 41)), Box((0, 0, 0), (150, 50, 40)), 20.0)   # a box: as before
    assert b.lo == (42.0, -1.0, -1.0) and b.hi == (108.0, 51.0, 41.0)


@pytest.mark.parametrize("kw, name", [({"threshold": 1.5}, "threshold"), ({"margin": -1.0}, "margin"),
                                      ({"max_fraction": 0.0}, "max_fraction"), ({"islands": "yes"}, "islands"),
                                      ({"merge_gap": float("nan")}, "merge_gap")])
def test_bad_options_name_the_parameter(kw, name):
    with pytest.raises(InputError, match=name):
        AutoZoneOptions(**kw)


# ------------------------------------------------------------------------------------------------ scenes
def test_two_separated_hot_spots_get_two_boxes(tmp_path):
    sc = scene_from_dict(_two_notch_doc(AUTO))
    fig = str(tmp_path / "auto_zone.png")
    zone, info = auto_zone(sc, mix_of(SMOKE_MIX), sc.zone.auto, figure=fig)
    assert isinstance(zone, Union) and len(zone.parts) == 2, info["zone_boxes"]
    assert len(info["zone_boxes"]) == 2 and info["hot_regions"] >= 2
    tip_side, tip_mid = np.array([60.0, 35.0, 15.0]), np.array([160.0, 25.0, 15.0])
    cold = np.array([[108.0, y, 15.0] for y in (5.0, 25.0, 45.0)])     # the beam between the notches
    b0, b1 = sorted(zone.parts, key=lambda b: b.lo[0])
    assert np.all(b0.contains(tip_side + [[-10, 0, 0], [10, 0, 0], [0, 10, 0]]))   # each holds its tip and more
    assert np.all(b1.contains(tip_mid + [[-10, 0, 0], [10, 0, 0], [0, 10, 0]]))
    assert b1.contains([160.0, 50.0, 15.0])                                        # and the load pad's line
    assert not np.any(zone.contains(cold))
    assert not np.any(zone.contains([[5.0, 25.0, 15.0], [300.0, 25.0, 15.0]]))       # nor the beam's ends
    one, info1 = auto_zone(sc, mix_of(SMOKE_MIX), AutoZoneOptions(threshold=0.45, islands=False))
    assert isinstance(one, Box) and np.all(one.contains(cold))                     # one box would take it all
    assert info["zone_volume_fraction_estimate"] < info1["zone_volume_fraction_estimate"] - 0.05
    assert os.path.getsize(fig) > 10_000 and info["figure"] == fig


def test_single_hot_spot_beam_keeps_its_one_box():
    """The notched beam has one hot region (the notch tip, joined by the load pad above it): one Box, bit for bit
    the single bounding box of the hot cells and the pad line (``islands = False``, the behaviour before)."""
    sc = scene_from_dict(_notched_beam_doc())
    mix = mix_of(SMOKE_MIX)
    zone, info = auto_zone(sc, mix, AutoZoneOptions())
    old, _ = auto_zone(sc, mix, AutoZoneOptions(islands=False))
    assert isinstance(zone, Box) and len(info["zone_boxes"]) == 1
    assert zone.lo == old.lo and zone.hi == old.hi
    # the box of the shipped zone_trade runs before connected regions (benchmarks/results/zone_trade/)
    assert zone.lo[0] == pytest.approx(30.324670280916116, abs=1e-9)
    assert zone.hi[0] == pytest.approx(120.65886059822839, abs=1e-9)


# ------------------------------------------------------------------------------------------------ a run
# the full lattice, same scene and control (d_0 = 8 mm, peak_factor 5, one period to the peak), seeds 1, 2, 3:
# 242.1, 239.0, 203.9 N (W_d 28.4, 24.6, 14.5 N·mm; the crack at the deeper notch, x = 60 mm, in all three).
# The two-island zone on the same seeds: 216.6, 200.5, 195.8 N (−10.5 % on the mean, 1.7 standard errors),
# the crack at x = 60 mm in all three; 0.31–0.63 of the strut-steps (command: docs/speed_accuracy.md §8).
FULL_PEAK_N = 228.3         # mean of the three seeds
FULL_PEAK_SD_N = 21.2       # their standard deviation (9.3 %)


def test_union_zone_run_matches_the_full_lattice():
    """The two-island zone runs (lattice body ∩ (box ∪ box), FE part in three pieces tied at four interface faces); its
    peak (seed 1) agrees with the full lattice's three-seed mean within 12 % (1.3 × the full lattice's seed
    scatter); the crack forms at the deeper notch, x = 60 mm, as in the full lattice; the guard stays quiet (the
    crack stays inside its island); the energy balance closes."""
    from csl_fem.io.results import strut_fields
    sc = scene_from_dict(_two_notch_doc(AUTO))
    res = run(sc, seed=1, log=lambda *a: None)
    reg = res.built.scene.zone.region
    assert isinstance(reg, Union) and len(reg.parts) == 2
    assert res.info["n_fe_nodes"] > 0 and res.info["lattice_volume_fraction"] < 0.6
    assert not res.info["guard"]["tripped"], res.stopped_by
    assert res.stopped_by.startswith("post-peak drop")
    assert res.peak("load.F")["value"] == pytest.approx(FULL_PEAK_N, rel=0.12)
    w = np.maximum(strut_fields(res.built.model, res.S)["dissipated"], 0.0)
    xc = float((w * res.built.meso.contact_point[:, 0]).sum() / w.sum())
    assert abs(xc - 60.0) < 20.0, xc
    assert res.energy_balance_error < 1e-6


def test_pads_and_lever_pads_are_contact_islands_of_the_four_point_shear_beam():
    """examples/paper/four_point_shear.toml (D = 100, c/D = 0.2): the lever pushes through its two pads (F_2/F_1 =
    0.05); every rocker pad (the supports at x = 10 and 220 on y = 0, the lever's pads at 200 and 410 on y = 100)
    lies in the zone, whose far-end pads are islands of their own; the notched section is in, the beam between the
    far support and the central region is not."""
    from csl_fem.scene import load_scene
    sc = load_scene(os.path.join(os.path.dirname(__file__), "..", "examples", "paper", "four_point_shear.toml"))
    zone, info = auto_zone(sc, mix_of(SMOKE_MIX), AutoZoneOptions())
    assert isinstance(zone, Union) and len(zone.parts) >= 3, info["zone_boxes"]
    pads = [(10.0, 0.0), (220.0, 0.0), (200.0, 100.0), (410.0, 100.0)]
    for x, y in pads:
        for dx in (-7.0, 7.0):
            for z in (0.0, 50.0, 100.0):
                assert zone.contains([x + dx, y, z]), (x + dx, y, z)
    assert np.all(zone.contains([[210.0, y, 50.0] for y in (20.0, 50.0, 80.0)]))   # the ligament between notches
    assert not zone.contains([50.0, 60.0, 50.0])
    assert 0.3 < info["zone_volume_fraction_estimate"] <= 0.8 and not info["whole_body"]


@pytest.mark.mpi
@pytest.mark.mpi_full
def test_union_zone_under_mpi_equals_serial():
    """The two-island zone's FE part (three pieces) condensed over 2 ranks: the same steps and, at the end of a short
    run (t_end = 2 ms), the driver's force of the serial run to round-off (measured 1.2e-10 relative)."""
    import json
    import subprocess
    import sys
    doc = _two_notch_doc(AUTO)
    doc["control"]["t_end"] = 2e-3
    code = ("import json; from csl_fem.scene import scene_from_dict, run; from csl_fem import parallel; "
            f"r = run(scene_from_dict(json.loads({json.dumps(json.dumps(doc))})), seed=1, log=lambda *a: None); "
            "print('RESULT', json.dumps([float(r.series('load.F')[-1]), int(r.n_steps), "
            "len(r.built.scene.zone.region.parts)])) if parallel.is_root() else None")
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    out = []
    for pre in ([], ["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", "2"]):
        r = subprocess.run(pre + [sys.executable, "-c", code], capture_output=True, text=True, timeout=600, env=env)
        assert r.returncode == 0, r.stderr[-3000:]
        out.append(json.loads([ln for ln in r.stdout.splitlines() if ln.startswith("RESULT")][-1][6:]))
    (fs, ns, ps), (fm, nm, pm) = out
    assert ps == pm == 2 and ns == nm
    assert fm == pytest.approx(fs, rel=1e-8) and abs(fs) > 1.0


def test_fixture_marks_trace_the_contact_zones_in_the_figure_plane():
    """The automatic zone's figure draws each fixture where it acts: the load pad's 10 mm base on the top face
    around x = 160, the two knife edges as points on the bottom face at x = 10 and 310 (plane x–y); in the plane
    x–z (the faces y0/y1 parallel to it) nothing is drawn; the L-panel's base platen only where y = 0 is its face."""
    from csl_fem.scene.marks import fixture_marks
    sc = scene_from_dict(_two_notch_doc(AUTO))
    marks = {name: seg for name, kind, seg in fixture_marks(sc, 0, 1)}
    assert set(marks) == {"load", "left", "right"}
    np.testing.assert_allclose(marks["load"], [[155.0, 50.0], [165.0, 50.0]])
    np.testing.assert_allclose(marks["left"], [[10.0, 0.0], [10.0, 0.0]])
    np.testing.assert_allclose(marks["right"], [[310.0, 0.0], [310.0, 0.0]])
    assert fixture_marks(sc, 0, 2) == []
    from csl_fem.scene import load_scene
    lp = load_scene(os.path.join(os.path.dirname(__file__), "..", "examples", "l_panel.toml"))
    m = {name: seg for name, kind, seg in fixture_marks(lp, 0, 1)}
    np.testing.assert_allclose(m["base"], [[0.0, 0.0], [50.0, 0.0]], atol=0.2)   # y = 0 is the body's face at x ≤ 50
    np.testing.assert_allclose(m["load"], [[90.0, 50.0], [90.0, 50.0]])


def test_zone_outlines_are_the_zone_boxes_clipped_to_the_body():
    """The crack map draws the lattice zone: every box of a Union of boxes, clipped to the body's bounding box
    (a zone side beyond the body is not an interface); no outline for the whole-body lattice; the body's section
    at mid-depth (its outline with the notches)."""
    from csl_fem.scene.marks import zone_outlines
    sc = scene_from_dict(_two_notch_doc(AUTO))
    z = Union((Box((27.0, -1.0, -1.0), (96.0, 51.0, 31.0)), Box((119.0, 30.0, -1.0), (202.0, 51.0, 31.0))))
    out = zone_outlines(z, sc.body)
    np.testing.assert_allclose([np.r_[l, h] for l, h in out], [[27, 0, 0, 96, 50, 30], [119, 30, 0, 202, 50, 30]])
    assert zone_outlines(None, sc.body) == []
    from csl_fem.scene.marks import body_section
    X, Y, inside = body_section(sc.body, 0, 1)
    at = lambda x, y: inside[np.abs(Y[:, 0] - y).argmin(), np.abs(X[0] - x).argmin()]
    assert not at(60.0, 20.0) and not at(160.0, 10.0)        # in the two notches (mid-depth z = 15)
    assert at(60.0, 40.0) and at(160.0, 30.0) and at(110.0, 5.0)   # above their tips, the beam between them
    assert not at(-0.5, 25.0) and not at(320.5, 25.0)        # the grid reaches one cell beyond the body
