"""Issue 13 "Nothing silent, nothing lost" — inputs: one validation pass before any computation.

Cases of the issue (numbers as in docs/reliability.md): 2 (a single aggregate size), 3 (--no-vtu into an old folder),
4 (zero / unknown inputs became defaults), 5 (output paths checked after the computation), 7 (raw tracebacks).
Every refusal here happens before anything is generated or integrated: the tests assert the message (it names the
option, the value and what is valid) and that nothing was computed (no output file, seconds of wall time).
Units: N, mm, s, tonne.
"""
import json
import os
import subprocess
import sys
import time

import pytest

from csl_fem.cli import main as cli_main
from csl_fem.validate import (InputError, check_keys, choice, number, prepare_output_dir, prepare_output_file,
                              suggest)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PY = sys.executable


def _script(name, *args, timeout=120):
    """Run problems/<name> as a user would; returns (rc, stderr + stdout, wall seconds)."""
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    t0 = time.perf_counter()
    p = subprocess.run([PY, os.path.join(ROOT, "problems", name), *args], capture_output=True, text=True,
                       timeout=timeout, env=env, cwd=ROOT)
    return p.returncode, p.stderr + p.stdout, time.perf_counter() - t0


# ------------------------------------------------------------------------------------------ the library
def test_number_names_parameter_value_and_range():
    assert number("--rate", 40) == 40.0 and number("n", "3", integer=True) == 3
    with pytest.raises(InputError, match=r"^--rate = 0 is invalid: it must be > 0 mm/s$"):
        number("--rate", 0, lo=0, lo_open=True, unit="mm/s")
    with pytest.raises(InputError, match=r"x = nan is invalid"):
        number("x", float("nan"))
    with pytest.raises(InputError, match=r"x = inf is invalid"):
        number("x", float("inf"), lo=0)
    with pytest.raises(InputError, match=r"in \[0, 1\)"):
        number("x", 1.0, lo=0, hi=1, hi_open=True)
    with pytest.raises(InputError, match="an integer"):
        number("--seed", 3.5, integer=True)
    for bad in (True, None, "abc", [1]):
        with pytest.raises(InputError):
            number("x", bad)
    assert isinstance(InputError("x"), ValueError)


def test_unknown_keys_get_the_closest_valid_name():
    check_keys({"size": 1}, ["size"], "[shape]")
    with pytest.raises(InputError, match=r"\[shape\]: unknown key 'sise' \(did you mean 'size'\?\); valid keys: size"):
        check_keys({"sise": 1}, ["size"], "[shape]")
    assert suggest("cement_contnt", ["cement_content", "sizes"]) == "cement_content"
    with pytest.raises(InputError, match="did you mean 'box'"):
        choice("--shape", "boxx", ["box", "cylinder"])


def test_dataclass_kwargs_checks_a_table_against_the_fields():
    """The helper the scene files use: unknown keys, wrong types and non-finite numbers refused, named."""
    from csl_fem.geometry.mesostructure import GenerationOptions
    from csl_fem.geometry.sieve import MixDesign
    from csl_fem.validate import dataclass_kwargs
    assert dataclass_kwargs(GenerationOptions, {"seed": 3, "gap": 0.2}, "[generation]") == {"seed": 3, "gap": 0.2}
    assert dataclass_kwargs(MixDesign, {"sizes": [4.75, 10], "fractions": None}, "[mix]") == \
        {"sizes": (4.75, 10.0), "fractions": None}
    for table, match in (({"seed": 3.5}, "seed = 3.5 is invalid: it must be an integer"),
                         ({"seed": True}, "seed = True is invalid"),
                         ({"gapp": 0.1}, "unknown key 'gapp' (did you mean 'gap'?)"),
                         ({"gap": "x"}, "gap = 'x' is invalid: it must be a finite number"),
                         ({"xi": float("nan")}, "xi = nan is invalid")):
        with pytest.raises(InputError) as e:
            dataclass_kwargs(GenerationOptions, table, "[generation]")
        assert match in str(e.value) and str(e.value).startswith("[generation]")


def test_output_dir_refused_when_not_empty_unless_overwrite_or_resume(tmp_path, monkeypatch):
    from csl_fem.io.manifest import RunManifest
    d = tmp_path / "run"
    assert prepare_output_dir(d) == str(d) and d.is_dir()
    with RunManifest(str(d), {}, handle_sigterm=False):      # an earlier run: its run.json lists what it wrote
        (d / "summary.json").write_text("{}")
        (d / "sub").mkdir()
        (d / "sub" / "x").write_text("x")
    with pytest.raises(InputError, match="is not empty.*--overwrite"):
        prepare_output_dir(d)
    assert prepare_output_dir(d, resume=True) and (d / "summary.json").exists()   # kept as it is
    prepare_output_dir(d, overwrite=True)
    assert os.listdir(d) == []                                                    # emptied first
    f = tmp_path / "afile"
    f.write_text("x")
    with pytest.raises(InputError, match="is a file"):
        prepare_output_dir(f)
    with pytest.raises(InputError, match="exclude each other"):
        prepare_output_dir(d, overwrite=True, resume=True)
    (d / "keep").write_text("x")
    monkeypatch.chdir(d)
    with pytest.raises(InputError, match="would empty .* the working directory"):
        prepare_output_dir(d, overwrite=True)                                      # never the cwd or above it
    assert (d / "keep").exists()


def test_output_file_prepared_and_test_written(tmp_path):
    p = tmp_path / "a" / "b" / "s.json"
    assert prepare_output_file(p) == str(p) and p.parent.is_dir() and not p.exists()
    assert os.listdir(p.parent) == []                                             # the test write left nothing
    with pytest.raises(InputError, match=r"--json = '/proc/nope/s.json': cannot create"):
        prepare_output_file("/proc/nope/s.json", name="--json")
    with pytest.raises(InputError, match="is a directory"):
        prepare_output_file(tmp_path, name="--json")
    if os.geteuid() != 0:   # root writes anywhere
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        with pytest.raises(InputError, match="cannot write"):
            prepare_output_file(ro / "s.json")


# ------------------------------------------------------------------------------------------ csl-fem generate
def test_case2_single_aggregate_size_is_refused_not_zero_particles(tmp_path, capsys):
    """Case 2: `--sizes 8` gave n_particles = 0 with rc 0 (Fuller fractions of one size: F(d_a) − F(d_0) = 0)."""
    rc = cli_main(["generate", "--shape", "box", "--size", "60", "60", "60", "--sizes", "8", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and "single aggregate size" in err and "--fractions" in err
    assert not (tmp_path / "o" / "mesostructure.npz").exists()
    # with its mass fraction the single size is a valid mono-sized grading
    js = tmp_path / "s.json"
    assert cli_main(["generate", "--shape", "box", "--size", "60", "60", "60", "--sizes", "8", "--fractions", "0.3",
                     "--out", str(tmp_path / "o2"), "--json", str(js), "--no-vtu"]) == 0
    assert json.loads(js.read_text())["n_particles"] > 50


@pytest.mark.parametrize("argv, match", [
    (["--shape", "box", "--diameter", "40"], "--diameter = 40 does not apply to --shape box"),
    (["--shape", "nooru-mohamed", "--size", "30", "30", "30"], "--size = 30 30 30 does not apply to --shape nooru-mohamed"),
    (["--shape", "cylinder", "--D", "50"], "--D = 50 does not apply to --shape cylinder"),
    (["--shape", "box", "--size", "100", "0", "100"], "--size[1] = 0.0 is invalid: it must be > 0 mm"),
    (["--shape", "boxx"], "did you mean 'box'"),
    (["--shape", "box", "--seed", "-1"], "--seed = -1 is invalid"),
    (["--shape", "box", "--fractions", "0.3", "--fuller"], "exclude each other"),
])
def test_case4_generate_options_that_do_not_apply_or_are_invalid(tmp_path, capsys, argv, match):
    out = tmp_path / "o"
    assert cli_main(["generate", *argv, "--out", str(out)]) == 2
    assert match in capsys.readouterr().err
    assert not out.exists() or os.listdir(out) == []


@pytest.mark.parametrize("toml, match", [
    ('[shape]\nname = "box"\nsise = [50, 50, 50]\n', "unknown key 'sise' (did you mean 'size'?)"),
    ('[mix]\ncement_contnt = 400\n', "[mix] of --config: unknown key 'cement_contnt' (did you mean 'cement_content'?)"),
    ('[generation]\nsed = 3\n', "[generation] of --config: unknown key 'sed' (did you mean 'seed'?)"),
    ('[generation]\nseed = 3.5\n', "[generation] seed = 3.5 is invalid: it must be an integer"),
    ('[shape]\nname = "box"\nsize = [50, 50]\n', "give three lengths"),
    ('[shap]\nname = "box"\n', "unknown key 'shap' (did you mean 'shape'?)"),
])
def test_case4_case7_toml_unknown_keys_refused_with_suggestion(tmp_path, capsys, toml, match):
    """Case 4 (a misspelt [shape] key gave the default 100 mm cube) and case 7 ([mix]/[generation]: TypeError)."""
    cfg = tmp_path / "x.toml"
    cfg.write_text(toml)
    assert cli_main(["generate", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    assert match in capsys.readouterr().err


def test_case3_generate_no_vtu_into_an_old_folder(tmp_path, capsys):
    """Case 3: `--no-vtu` into a folder of an earlier run kept its stale VTU files beside the new npz."""
    out = tmp_path / "o"
    assert cli_main(["generate", "--shape", "box", "--size", "40", "40", "40", "--out", str(out)]) == 0
    assert (out / "struts.vtu").exists() and json.loads((out / "run.json").read_text())["status"] == "complete"
    old = (out / "mesostructure.npz").stat().st_mtime_ns
    assert cli_main(["generate", "--shape", "box", "--size", "40", "40", "40", "--seed", "2", "--out", str(out),
                     "--no-vtu"]) == 2
    assert "is not empty" in capsys.readouterr().err and (out / "mesostructure.npz").stat().st_mtime_ns == old
    assert cli_main(["generate", "--shape", "box", "--size", "40", "40", "40", "--seed", "2", "--out", str(out),
                     "--no-vtu", "--overwrite"]) == 0
    assert sorted(os.listdir(out)) == ["mesostructure.npz", "run.json"]          # no stale VTU left
    man = json.loads((out / "run.json").read_text())
    assert man["params"]["generation"]["seed"] == 2 and set(man["files"]) == {"mesostructure.npz"}


def test_case5_generate_output_paths_checked_before_generating(tmp_path, capsys):
    """Case 5: `--out` that is a file (or unwritable) and `--json` into a missing place failed only after generating."""
    f = tmp_path / "afile"
    f.write_text("x")
    t0 = time.perf_counter()
    assert cli_main(["generate", "--shape", "box", "--size", "200", "200", "200", "--out", str(f)]) == 2
    assert "is a file" in capsys.readouterr().err
    assert cli_main(["generate", "--shape", "box", "--size", "200", "200", "200", "--out", str(tmp_path / "o"),
                     "--json", "/proc/nope/s.json"]) == 2
    assert "--json = '/proc/nope/s.json': cannot create" in capsys.readouterr().err
    assert time.perf_counter() - t0 < 5.0      # a 200 mm cube takes tens of seconds to generate: nothing was


# ------------------------------------------------------------------------------------------ problem scripts
@pytest.mark.parametrize("script, args, match", [
    # case 4: zero or unknown inputs became defaults
    ("nooru_mohamed.py", ["--smoke", "--rate", "0"], "--rate = 0.0 is invalid: it must be > 0 mm/s"),
    ("nooru_mohamed.py", ["--smoke", "--t-end", "0"], "--t-end = 0.0 is invalid: it must be > 0 s"),
    ("nooru_mohamed.py", ["--smoke", "--checkpoint-every", "100"], "--checkpoint-every 100 needs --out"),
    ("nooru_mohamed.py", ["--smoke", "--resume"], "--resume needs --out"),
    ("nooru_mohamed.py", ["--smoke", "--path", "O"], "--path = 'O' is invalid"),
    ("calibration.py", ["--test", "compression", "--smoke", "--rate", "0"], "--rate = 0.0 is invalid"),
    ("calibration.py", ["--test", "fracture", "--smoke", "--d-max", "0"], "--d-max = 0.0 is invalid"),
    ("four_point_shear.py", ["--smoke", "--thickness", "0"], "--thickness = 0.0 is invalid: it must be > 0 mm"),
    ("four_point_shear.py", ["--smoke", "--D", "100"], "--D = 100 does not apply with --smoke"),
    # case 7: raw tracebacks
    ("four_point_shear.py", ["--smoke", "--dt-factor", "0"], "--dt-factor = 0.0 is invalid: it must be > 0"),
    ("four_point_shear.py", ["--D=-50"], "--D = -50.0 is invalid: it must be > 0 mm"),
    ("partial_prism.py", ["--smoke", "--strain", "0"], "--strain = 0.0 is invalid"),
    ("calibration.py", ["--test", "tension", "--smoke", "--material", "foo=3"],
     "--material: unknown key 'foo'; valid keys:"),
    ("calibration.py", ["--test", "tension", "--smoke", "--material", "sigma_tt=3"], "did you mean 'sigma_t'"),
    ("calibration.py", ["--test", "tension", "--smoke", "--material", "sigma_t=x"], "--material sigma_t = 'x' is invalid"),
    ("nooru_mohamed.py", ["--smoke", "--grip", "80"], "--grip = 80.0 is invalid: it must be in [0, 37.5)"),
    ("nooru_mohamed.py", ["--smoke", "--grip", "-3"], "--grip = -3.0 is invalid"),
    # case 5: output paths checked after the computation
    ("nooru_mohamed.py", ["--smoke", "--json", "/proc/nope/s.json"], "--json = '/proc/nope/s.json': cannot create"),
    ("calibration.py", ["--test", "tension", "--smoke", "--json", "/proc/nope/s.json"], "cannot create"),
    ("four_point_shear.py", ["--smoke", "--json", "/proc/nope/s.json"], "cannot create"),
    ("partial_prism.py", ["--smoke", "--json", "/proc/nope/s.json"], "cannot create"),
    ("partial_notched_beam.py", ["--smoke", "--json", "/proc/nope/s.json"], "cannot create"),
])
def test_problem_scripts_refuse_bad_input_before_computing(script, args, match):
    rc, text, wall = _script(script, *args)
    assert rc != 0 and match in text, text
    assert "Traceback" not in text
    assert wall < 60   # refused at start-up (imports only), not after a simulation


def test_case5_problem_out_that_is_a_file_or_not_empty(tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    rc, text, _ = _script("nooru_mohamed.py", "--smoke", "--out", str(f))
    assert rc == 2 and "is a file" in text and "Traceback" not in text
    d = tmp_path / "old"
    d.mkdir()
    (d / "summary.json").write_text('{"rate": 40}')
    rc, text, _ = _script("nooru_mohamed.py", "--smoke", "--out", str(d))
    assert rc == 2 and "is not empty" in text and "--overwrite" in text and "--resume" in text
    assert (d / "summary.json").read_text() == '{"rate": 40}'


def test_demo_refuses_a_foreign_non_empty_directory(tmp_path, capsys):
    """`csl-fem demo --out DIR` replaces a previous demo's output only; anything else needs --overwrite."""
    (tmp_path / "thesis.tex").write_text("x")
    t0 = time.perf_counter()
    assert cli_main(["demo", "--out", str(tmp_path), "--quiet"]) == 2
    assert "is not empty" in capsys.readouterr().err and (tmp_path / "thesis.tex").exists()
    assert time.perf_counter() - t0 < 5.0
