"""Unit slips and absurd concretes are named before computing (csl_fem.plausible, docs/calibration.md)."""
import pytest

from csl_fem import plausible
from csl_fem.calibrate import check_targets
from csl_fem.scene.build import material_of
from csl_fem.scene.spec import scene_from_dict
from csl_fem.validate import InputError


@pytest.mark.parametrize("targets, msg", [
    ({"E": 36.5, "f_t": 2.2, "G_F": 0.09}, r"--E = 36.5 MPa is not a concrete's.*did you mean 36500 \(36.5 GPa in MPa\)"),
    ({"E": 36500, "f_t": 2.2, "G_F": 93}, r"--G-F = 93 N/mm .*did you mean 0.093 \(93 N/m in N/mm\)"),
    ({"E": 36500, "f_t": 2.2, "G_F": 1e3}, r"--G-F = 1000 N/mm is not a concrete's"),
    ({"E": 36500, "f_t": 4, "G_F": 0.09, "f_c": 3}, r"--f-t = 4 MPa ≥ --f-c = 3 MPa"),
])
def test_calibration_targets_past_what_a_concrete_can_be_are_refused(targets, msg):
    with pytest.raises(InputError, match=msg):
        check_targets(targets)


def test_an_unusual_but_possible_target_warns_without_a_wrong_hint():
    with pytest.warns(plausible.PlausibilityWarning, match=r"--E = 12000 MPa is outside the ordinary range") as w:
        check_targets({"E": 12000, "f_t": 2.2, "G_F": 0.09})
    assert "did you mean" not in str(w[0].message)
    with pytest.warns(plausible.PlausibilityWarning, match=r"--f-c / --f-t = 4"):
        check_targets({"E": 30000, "f_t": 5, "G_F": 0.09, "f_c": 20})


def test_ordinary_concretes_pass_silently(recwarn):
    for t in ({"E": 25850, "f_t": 2.7, "G_F": 0.065, "f_c": 40.7}, {"E": 37000, "f_t": 3.9, "G_F": 0.143, "f_c": 55.5},
              {"E": 36530, "f_t": 2.18, "G_F": 0.093}):
        check_targets(t)
    assert not [w for w in recwarn if issubclass(w.category, plausible.PlausibilityWarning)]


def test_a_scene_material_or_fe_modulus_in_gpa_is_refused_with_the_hint():
    with pytest.raises(InputError, match=r"\[material\] E_m = 37 MPa .*did you mean 37000"):
        material_of({"E_m": 37.0, "E_a": 111.0})
    d = {"scene": {"name": "x"}, "body": {"add": [{"box": {"lo": [0, 0, 0], "hi": [200, 50, 50]}}]},
         "zone": {"lattice": "region", "add": [{"box": {"lo": [50, 0, 0], "hi": [150, 50, 50]}}], "E": 35},
         "fixture": [{"name": "b", "type": "platen", "face": "x0"},
                     {"name": "t", "type": "platen", "face": "x1", "control": "displacement", "direction": 1}]}
    with pytest.raises(InputError, match=r"\[zone\] E = 35 MPa .*did you mean 35000"):
        scene_from_dict(d)
