"""Nooru-Mohamed problem script, smoke size (paper Section 7). Units: N, mm, s, tonne."""
import json
import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "problems"))
import nooru_mohamed as nm  # noqa: E402


def test_smoke_paths_0_and_4a(tmp_path):
    js = tmp_path / "nm.json"
    assert nm.main(["--smoke", "--path", "0", "4a", "--json", str(js), "--out", str(tmp_path / "o")]) == 0
    s = json.loads(js.read_text())
    for k in ("peak_loads_kN", "reductions", "energy_balance_error", "n_struts", "n_steps", "wall_s"):
        assert k in s
    p0 = s["peak_loads_kN"]["0"]["peak_T_kN"]["mean"]
    # the smoke plate (100 × 100 × 25, ligament 75 × 25 mm²) fails in tension at a nominal stress of order f_t
    assert 1.0 < p0 * 1e3 / (75 * 25) < 4.0
    # a pre-applied shear force lowers the tensile peak (paper: 9 % for path 4a at full size)
    red = s["reductions"]["4a"]["mean"]
    assert 0.0 < red < 0.5
    run4a = [r for r in s["runs"] if r["path"] == "4a"][0]
    assert run4a["held_shear_kN"] == pytest.approx(5.0 * 0.25, rel=0.02)  # F_S scaled by the ligament area
    assert s["energy_balance_error"] < 0.02
    for f in ("tension.png", "shear.png", "energies.png", "crack.png", "history.csv"):
        assert (tmp_path / "o" / "path_0_seed1" / f).exists()
