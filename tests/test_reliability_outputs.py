"""Outputs never touch inputs or a live run (docs/reliability.md "Output directories"): the directory lock, what
``--overwrite`` may remove, ``--json`` over an input, exact seeds, and the messages for unreadable inputs."""
import json
import os
import shutil
import subprocess
import sys
import time

import pytest

from csl_fem.io.lock import LOCK_NAME, DirectoryInUse, OutputLock
from csl_fem.io.manifest import RunManifest
from csl_fem.validate import InputError, prepare_output_dir, seed

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, "examples", "paper", "tension_prism.toml")

HOLDER = """
import sys, time
from csl_fem.io.lock import OutputLock
lk = OutputLock(sys.argv[1]).acquire()
print("held", flush=True)
time.sleep(float(sys.argv[2]))
"""


def _hold(d, seconds=60):
    p = subprocess.Popen([sys.executable, "-c", HOLDER, str(d), str(seconds)], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    return p


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "csl_fem.cli", *args], capture_output=True, text=True,
                          timeout=300, cwd=cwd or ROOT)


def _old_run(d, files=("summary.json", "history.csv", "mesostructure/particles.vtu")):
    """A directory as a finished run leaves it: its files and a run.json listing them."""
    with RunManifest(d, {"x": 1}, kind="scene", handle_sigterm=False):
        for f in files:
            p = os.path.join(d, f)
            os.makedirs(os.path.dirname(p), exist_ok=True)
            with open(p, "w") as fh:
                fh.write("old\n")


def test_a_live_run_holds_its_directory_and_a_second_one_is_refused_naming_it(tmp_path):
    d = tmp_path / "out"
    holder = _hold(d)
    try:
        with pytest.raises(DirectoryInUse) as e:
            OutputLock(d).acquire()
        msg = str(e.value)
        assert f"pid {holder.pid}" in msg and "started" in msg and "in use by another csl-fem run" in msg
        # the command line: another run with --overwrite is refused before anything is built or removed
        _old_run(str(d))
        r = _cli("run", SCENE, "--smoke", "--out", str(d), "--overwrite")
        assert r.returncode == 2, r.stderr
        assert f"pid {holder.pid}" in r.stderr and "Traceback" not in r.stderr
        assert (d / "summary.json").exists(), "--overwrite removed files of a live run"
        # a resume too
        r = _cli("run", SCENE, "--smoke", "--out", str(d), "--checkpoint-every", "100", "--resume")
        assert r.returncode == 2 and f"pid {holder.pid}" in r.stderr, r.stderr
    finally:
        holder.kill()
        holder.wait()


def test_the_lock_of_a_killed_run_is_taken_over_with_a_message(tmp_path):
    d = tmp_path / "out"
    holder = _hold(d)
    holder.kill()
    holder.wait()
    said = []
    with OutputLock(d, log=said.append):
        pass
    assert len(said) == 1 and f"pid {holder.pid}" in said[0] and "gone" in said[0]
    with OutputLock(d, log=said.append):       # released cleanly: nothing to take over
        pass
    assert len(said) == 1


def test_the_lock_file_is_not_an_output(tmp_path):
    d = tmp_path / "out"
    with OutputLock(d):
        assert prepare_output_dir(d) == str(d)          # "empty" although the lock file is there
        with RunManifest(str(d), {}, handle_sigterm=False):
            (d / "a.txt").write_text("x")
    assert LOCK_NAME not in json.loads((d / "run.json").read_text())["files"]


def test_overwrite_removes_only_what_the_earlier_run_listed(tmp_path):
    d = tmp_path / "out"
    _old_run(str(d))
    (d / "history.partial.csv").write_text("scratch")          # a run's scratch file, not listed: removable
    prepare_output_dir(d, overwrite=True)
    assert os.listdir(d) == [] or os.listdir(d) == [LOCK_NAME]


def test_overwrite_refuses_a_directory_holding_files_the_run_did_not_write(tmp_path):
    d = tmp_path / "out"
    _old_run(str(d))
    (d / "notes.txt").write_text("my notes")
    with pytest.raises(InputError, match=r"notes\.txt.*remove them by hand"):
        prepare_output_dir(d, overwrite=True)
    assert (d / "notes.txt").read_text() == "my notes" and (d / "summary.json").exists()


def test_overwrite_refuses_a_directory_without_a_manifest(tmp_path):
    d = tmp_path / "out"
    d.mkdir()
    (d / "data.csv").write_text("1,2\n")
    with pytest.raises(InputError, match=r"no run\.json"):
        prepare_output_dir(d, overwrite=True)
    assert (d / "data.csv").exists()


def test_overwrite_never_deletes_the_scene_it_runs(tmp_path):
    """`csl-fem run D/scene.toml --out D --overwrite` used to delete the scene file and exit 0."""
    d = tmp_path / "D"
    _old_run(str(d), files=("summary.json", "scene.toml"))        # even if a manifest lists it
    shutil.copy(SCENE, d / "scene.toml")
    (d / "notes.md").write_text("notes")
    r = _cli("run", str(d / "scene.toml"), "--smoke", "--out", str(d), "--overwrite")
    assert r.returncode == 2 and "holds an input of this run ('scene.toml')" in r.stderr, r.stderr
    assert (d / "scene.toml").read_text() == open(SCENE).read() and (d / "notes.md").exists()


def test_json_may_not_name_an_input_or_a_file_the_run_writes(tmp_path):
    d = tmp_path / "D"
    d.mkdir()
    shutil.copy(SCENE, d / "scene.toml")
    r = _cli("run", str(d / "scene.toml"), "--smoke", "--out", str(tmp_path / "o"), "--json", str(d / "scene.toml"))
    assert r.returncode == 2 and "is an input of this run" in r.stderr, r.stderr
    assert (d / "scene.toml").read_text() == open(SCENE).read()
    r = _cli("run", SCENE, "--smoke", "--out", str(tmp_path / "o2"), "--json", str(tmp_path / "o2" / "run.json"))
    assert r.returncode == 2 and "a file the run writes itself" in r.stderr, r.stderr


def test_seeds_are_exact_integers_below_2_to_the_63():
    big = 2 ** 63 - 1
    assert seed("--seed", big) == big and type(seed("--seed", big)) is int
    assert seed("--seed", 2 ** 53 + 1) == 2 ** 53 + 1                  # not aliased through float
    with pytest.raises(InputError, match=r"\[0, 2⁶³\)"):
        seed("--seed", 18446744073709551617)
    with pytest.raises(InputError, match="given as an integer"):
        seed("--seed", float(2 ** 60))
    with pytest.raises(InputError):
        seed("--seed", -1)


def test_a_seed_above_2_to_the_63_is_refused_on_the_command_line(tmp_path):
    t0 = time.perf_counter()
    r = _cli("run", SCENE, "--smoke", "--seed", "18446744073709551617", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "18446744073709551617" in r.stderr and "2⁶³" in r.stderr, r.stderr
    assert time.perf_counter() - t0 < 60


def test_unreadable_scene_and_material_files_are_named(tmp_path):
    from csl_fem.scene.build import material_of
    from csl_fem.scene.spec import load_scene
    b = tmp_path / "binary.toml"
    b.write_bytes(bytes(range(256)))
    with pytest.raises(InputError, match=r"binary\.toml.*not a text"):
        load_scene(b)
    m = tmp_path / "m.toml"
    m.write_bytes(b"[parameters]\nE_m = \xff\xfe\n")
    with pytest.raises(InputError, match=r"m\.toml.*not a TOML material file"):
        material_of({"file": str(m)})
    m.write_text("[parameters]\nE_mm = 40000.0\n")
    with pytest.raises(InputError, match=r"unknown key 'E_mm' \(did you mean 'E_m'\?\)"):
        material_of({"file": str(m)})


def test_calibrate_json_may_not_replace_its_material_file(tmp_path):
    m = tmp_path / "m.toml"
    r = _cli("calibrate", "--E", "36530", "--f-t", "2.18", "--G-F", "0.093", "--smoke", "--out", str(m),
             "--json", str(m))
    assert r.returncode == 2 and "--json" in r.stderr and "a file the run writes itself" in r.stderr, r.stderr
    assert not m.exists()


def test_an_unconverged_calibration_writes_a_marked_file_that_a_scene_warns_about(tmp_path):
    """One smoke evaluation from Section 6 towards E = 25 GPa cannot converge: the file is m.unconverged.toml (m.toml
    is not written), and a scene loading it warns."""
    from csl_fem.calibrate import calibrate
    from csl_fem.scene.build import material_of
    m = tmp_path / "m.toml"
    res = calibrate(E=25000.0, f_t=2.18, G_F=0.093, seeds=(1,), smoke=True, max_iter=1, out=str(m), progress=False,
                    verbose=False)
    assert not res["converged"]
    assert not m.exists() and (tmp_path / "m.unconverged.toml").exists()
    assert res["material_file"] == str(tmp_path / "m.unconverged.toml")
    with pytest.warns(UserWarning, match="did not converge"):
        material_of({"file": str(tmp_path / "m.unconverged.toml")})


def test_a_refused_resume_names_the_scene_key_and_leaves_run_json_as_it_was(tmp_path):
    s = tmp_path / "s.toml"
    shutil.copy(SCENE, s)
    out = tmp_path / "o"
    r = _cli("run", str(s), "--smoke", "--out", str(out), "--checkpoint-every", "1000")
    assert r.returncode == 0, r.stderr[-2000:]
    s.write_text(s.read_text() + "\n[material]\nsigma_t = 2.5\n")
    before = (out / "run.json").read_bytes()
    r = _cli("run", str(s), "--smoke", "--out", str(out), "--checkpoint-every", "1000", "--resume")
    assert r.returncode == 2, r.stderr[-2000:]
    assert "scene.material.sigma_t: <absent> in the checkpoint, 2.5 now" in r.stderr
    assert "solver entries that follow from them" in r.stderr and "solver.material" not in r.stderr
    assert (out / "run.json").read_bytes() == before


def test_a_full_disk_is_exit_3_with_one_line_naming_what_was_kept(tmp_path):
    tiny = tmp_path / "tiny"
    tiny.mkdir()
    m = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=300k", "tmpfs", str(tiny)], capture_output=True)
    if m.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {m.stderr.decode(errors='replace').strip()}")
    try:
        r = _cli("run", SCENE, "--smoke", "--out", str(tiny / "o"))
        assert r.returncode == 3, r.stderr[-2000:]
        err = r.stderr.strip().splitlines()
        assert "Traceback" not in r.stderr and len(err) == 1, r.stderr
        assert "No space left on device (errno 28)" in err[0] and "complete entries written before the failure" in err[0]
    finally:
        subprocess.run(["umount", str(tiny)], capture_output=True)
