"""The README's main command (`csl-fem demo`, run by scripts/demo.sh): four-point shear D = 50 mm with the steel
loading beam as a condensed FE region. Asserts the physics of the result and that the promised files exist and load.

Units: N, mm, s, tonne.
"""
import json
import os

import meshio
import numpy as np

from csl_fem.cli import main as cli_main


def test_demo_four_point_shear_end_to_end(tmp_path):
    out = tmp_path / "demo"
    assert cli_main(["demo", "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["scene"] == "four-point-shear"
    # the lever beam splits the actuator force as its geometry says (F2/F1 = c/S = 0.05) before the peak
    assert abs(s["F2_over_F1_prepeak"] / s["lever_ratio"] - 1) < 0.05
    # it fails: a peak, then softening to well below it, with a crack joining the two notches
    assert s["softening"] and s["F_end_over_peak"] < 0.3
    assert s["crack_post_peak"]["connects_notches"]
    assert s["energy_balance_error"] < 1e-6
    assert 2.0 < s["nominal_strength_MPa"] < 8.0
    for f in ("load_displacement.png", "energies.png", "crack_map.png", "curves.csv", "particles.vtu",
              "damage_peak/struts.pvd", "damage_post_peak/struts.pvd"):
        assert os.path.getsize(out / f) > 0, f
    # the ParaView file holds the per-strut damage; post-peak some struts are fully cracked
    vtu = sorted((out / "damage_post_peak" / "fields").glob("*.vtu"))[-1]
    m = meshio.read(vtu)
    dmg = np.concatenate([np.ravel(a) for a in m.cell_data["damage"]])
    assert dmg.max() > 0.95 and np.count_nonzero(dmg > 0.5) > 10
