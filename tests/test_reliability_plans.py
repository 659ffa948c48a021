"""Runaway runs are caught before computing (docs/reliability.md "Before computing"): a body in pieces, a plan
beyond the ceiling, an absurd peak_factor; every run prints its plan."""
import os
import subprocess
import sys

import pytest

from csl_fem.scene.spec import scene_from_dict
from csl_fem.validate import InputError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

PRISM = """
[scene]
name = "prism"
[body]
add = [{ box = { lo = [0, 0, 0], hi = [100, 100, 200] } }]
%s
[[fixture]]
name = "bottom"
type = "platen"
face = "z0"
[[fixture]]
name = "top"
type = "platen"
face = "z1"
%s
"""


def _cli(tmp_path, text, *args):
    f = tmp_path / "scene.toml"
    f.write_text(text)
    return subprocess.run([sys.executable, "-m", "csl_fem.cli", "run", str(f), "--out", str(tmp_path / "o"), *args],
                          capture_output=True, text=True, timeout=600, cwd=ROOT)


def test_a_body_cut_in_two_is_refused_with_the_volumes_of_its_pieces(tmp_path):
    r = _cli(tmp_path, PRISM % ('cut = [{ box = { lo = [-1, -1, 95], hi = [101, 101, 105] } }]',
                                'control = "displacement"\ndirection = 1'), "--smoke")
    assert r.returncode == 2, r.stdout + r.stderr
    assert "in 2 separate pieces" in r.stderr and "9.5e+05, 9.5e+05 mm³" in r.stderr, r.stderr
    assert not (tmp_path / "o" / "history.csv").exists()


def test_a_load_far_above_the_strength_is_refused_naming_it(tmp_path):
    r = _cli(tmp_path, PRISM % ("", 'control = "load"\nvalue = 1e9'), "--smoke")
    assert r.returncode == 2, r.stdout + r.stderr
    assert "[csl-fem] plan:" in r.stdout, "the plan line is printed without --progress"
    assert "value = 1e+09 N is" in r.stderr and "× the estimated peak load" in r.stderr, r.stderr


def test_a_plan_beyond_the_ceiling_is_refused_naming_its_factors(tmp_path):
    r = _cli(tmp_path, PRISM % ("", 'control = "displacement"\ndirection = 1'), "--smoke", "--max-steps", "100")
    assert r.returncode == 2, r.stdout + r.stderr
    assert "the run would take" in r.stderr and "(more than 100)" in r.stderr and "T₁ =" in r.stderr, r.stderr
    assert "--max-steps N" in r.stderr


def test_peak_factor_beyond_20_is_refused():
    d = {"scene": {"name": "x"}, "body": {"add": [{"box": {"lo": [0, 0, 0], "hi": [50, 50, 50]}}]},
         "fixture": [{"name": "b", "type": "platen", "face": "z0"},
                     {"name": "t", "type": "platen", "face": "z1", "control": "displacement", "direction": 1}],
         "control": {"peak_factor": 1e6}}
    with pytest.raises(InputError, match=r"peak_factor = 1000000.0 is invalid: it must be in \[1, 20\]"):
        scene_from_dict(d)


def test_every_summary_reports_the_quasi_static_check_and_a_fast_loading_warns(tmp_path):
    """A platen rate 100× the derived one peaks 0.26 T₁ after the start with 43 % of the work kinetic: warned;
    the derived rate peaks ≈ 5.7 T₁ in with 0.17 % kinetic (tension prism smoke)."""
    import json
    src = open(os.path.join(ROOT, "examples", "paper", "tension_prism.toml")).read()
    fast = src.replace("direction = 1\n", "direction = 1\nrate = 3570\n", 1)
    assert fast != src
    for text, ok in ((fast, False), (src, True)):
        r = _cli(tmp_path, text, "--smoke", "--json", str(tmp_path / "s.json"), "--overwrite")
        assert r.returncode == 0, r.stderr[-2000:]
        q = json.loads((tmp_path / "s.json").read_text())["quasi_static"]
        assert q["ok"] is ok, q
        assert ("may not be quasi-static" in r.stdout) is (not ok)
        if ok:
            assert q["time_to_peak_T1"] > 4 and q["kinetic_share_at_peak"] < 0.005
        else:
            assert q["time_to_peak_T1"] < 1 and q["kinetic_share_at_peak"] > 0.2


def _cube(**extra):
    d = {"scene": {"name": "x"}, "body": {"add": [{"box": {"lo": [0, 0, 0], "hi": [50, 50, 50]}}]},
         "fixture": [{"name": "b", "type": "platen", "face": "z0"},
                     {"name": "t", "type": "platen", "face": "z1", "control": "displacement", "direction": 1}]}
    d.update(extra)
    return d


def test_a_quoted_number_in_a_scene_file_is_refused():
    with pytest.raises(InputError, match=r"\[control\] records = '4000' is invalid: it is text"):
        scene_from_dict(_cube(control={"records": "4000"}))
    scene_from_dict(_cube(control={"records": 4000}))


def test_a_faces_plane_outside_the_body_is_refused():
    with pytest.raises(InputError, match=r"\[faces.mid\].value = 80 is invalid: it must be in \[0, 50\] mm"):
        scene_from_dict(_cube(faces={"mid": {"axis": "z", "value": 80}}))
