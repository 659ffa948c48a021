"""Issue 13 "Nothing silent, nothing lost" — files: atomic outputs and the run manifest (case 3).

A SIGKILL at any moment leaves every result file either in its previous complete version or in its new complete
version (csl_fem.io.atomic: temporary name in the same directory, fsync, os.replace); the run manifest run.json
says whether the run finished (complete / failed / interrupted; "running" with a dead pid after a SIGKILL).
The kill cases run a subprocess and SIGKILL it by its PID. Units: N, mm, s, tonne.
"""
import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from csl_fem.geometry.mesostructure import GenerationOptions, Mesostructure, generate
from csl_fem.geometry.shapes import Box
from csl_fem.io import atomic
from csl_fem.io.manifest import RunManifest, read_manifest
from csl_fem.io.results import HistoryWriter, peak_status

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV = dict(os.environ, NUMBA_NUM_THREADS="1")


def _wait_for(pred, timeout=120.0, dt=0.005):
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        if pred():
            return True
        time.sleep(dt)
    return False


def _kill(p):
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=30)


# ------------------------------------------------------------------------------------------ atomic writes
def test_atomic_write_leaves_old_or_new_never_a_mix(tmp_path):
    p = tmp_path / "s.json"
    atomic.write_json(p, {"v": 1})
    with pytest.raises(RuntimeError):
        with atomic.atomic_open(p, "w") as f:
            f.write('{"v": 2, "trunc')
            raise RuntimeError("writer died")
    assert json.loads(p.read_text()) == {"v": 1} and os.listdir(tmp_path) == ["s.json"]   # no temporary left
    atomic.savez(tmp_path / "h.npz", a=np.arange(3))
    assert np.load(tmp_path / "h.npz")["a"].tolist() == [0, 1, 2]
    with atomic.atomic_path(tmp_path / "x.vtu") as tmp:
        assert os.path.dirname(tmp) == str(tmp_path) and tmp.endswith(".vtu") and atomic.is_temporary(tmp)
        open(tmp, "w").write("x")
    assert (tmp_path / "x.vtu").read_text() == "x"


@pytest.fixture(scope="module")
def meso_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("meso")
    m = generate(Box((80.0, 80.0, 80.0)), options=GenerationOptions(seed=3))
    p = d / "base.npz"
    m.save(p)
    return p


WRITER = textwrap.dedent("""
    import sys
    from csl_fem.geometry.mesostructure import Mesostructure
    m = Mesostructure.load(sys.argv[1])
    open(sys.argv[3], "w").close()          # started
    i = 0
    while True:                             # rewrite the file for ever, a new version each time
        i += 1
        m.meta["version"] = i
        m.save(sys.argv[2])
""")


def test_case3_kill_while_mesostructure_npz_is_written(meso_file, tmp_path):
    """Case 3: a kill while mesostructure.npz was written left a 0-byte / partial file ("pickled data…",
    BadZipFile). Now 8 SIGKILLs at random moments of a rewrite loop: the file always loads completely."""
    target = tmp_path / "mesostructure.npz"
    ref = Mesostructure.load(meso_file)
    rng = random.Random(13)
    versions = []
    for k in range(8):
        started = tmp_path / f"started{k}"
        p = subprocess.Popen([sys.executable, "-c", WRITER, str(meso_file), str(target), str(started)], env=ENV,
                             cwd=ROOT)
        assert _wait_for(started.exists)
        time.sleep(rng.uniform(0.05, 0.6))
        _kill(p)
        if not target.exists():
            continue
        m = Mesostructure.load(target)        # a partial file raises here
        assert np.array_equal(m.x, ref.x) and m.n_struts == ref.n_struts
        versions.append(m.meta["version"])
        leftovers = [e for e in os.listdir(tmp_path) if e.startswith(".")]
        assert all(atomic.is_temporary(e) for e in leftovers)
        atomic.remove_stale_temporaries(tmp_path)
    assert versions, "no version was ever completed"


def test_truncated_mesostructure_gives_a_message_naming_the_file(meso_file, tmp_path):
    bad = tmp_path / "mesostructure.npz"
    bad.write_bytes(meso_file.read_bytes()[:5000])
    with pytest.raises(ValueError, match=r"mesostructure.npz is not a complete meso-structure file.*generate it again"):
        Mesostructure.load(bad)
    bad.write_bytes(b"")
    with pytest.raises(ValueError, match="not a complete meso-structure file"):
        Mesostructure.load(bad)


def test_history_csv_is_partial_while_running_and_complete_after(tmp_path):
    h = HistoryWriter(str(tmp_path / "history.csv"))
    h.append({"t": 0.0, "F": 1.0})
    assert (tmp_path / "history.partial.csv").exists() and not (tmp_path / "history.csv").exists()
    h.append({"t": 1.0, "F": 2.0})
    h.close(str(tmp_path / "history.npz"))
    assert sorted(os.listdir(tmp_path)) == ["history.csv", "history.npz"]
    assert (tmp_path / "history.csv").read_text().splitlines() == ["t,F", "0.0,1.0", "1.0,2.0"]


# ------------------------------------------------------------------------------------------ run manifest
def test_manifest_status_complete_failed_interrupted(tmp_path):
    with RunManifest(tmp_path / "a", {"rate": 40.0}, kind="test") as man:
        assert read_manifest(tmp_path / "a")["status"] == "running"
        (tmp_path / "a" / "x.csv").write_text("1\n")
        man.update(peak=3.0)
    m = read_manifest(tmp_path / "a")
    assert m["status"] == "complete" and m["params"] == {"rate": 40.0} and m["files"] == {"x.csv": 2}
    assert m["results"] == {"peak": 3.0} and m["code"]["package"] and m["started"] and m["ended"]
    assert m["code"]["git"] is None or len(m["code"]["git"]) == 40
    with pytest.raises(ZeroDivisionError):
        with RunManifest(tmp_path / "b", {}):
            1 / 0
    m = read_manifest(tmp_path / "b")
    assert m["status"] == "failed" and "ZeroDivisionError" in m["error"]
    with pytest.raises(KeyboardInterrupt):
        with RunManifest(tmp_path / "c", {}):
            raise KeyboardInterrupt
    assert read_manifest(tmp_path / "c")["status"] == "interrupted"
    with RunManifest(None, {}):   # ranks > 0 / no output directory: nothing written
        pass


SLEEPER = textwrap.dedent("""
    import sys, time
    from csl_fem.io.manifest import RunManifest
    with RunManifest(sys.argv[1], {"x": 1}):
        open(sys.argv[2], "w").close()
        time.sleep(120)
""")


def test_manifest_sigterm_is_interrupted_and_sigkill_is_stale(tmp_path):
    for sig, status in ((signal.SIGTERM, "interrupted"), (signal.SIGKILL, "running")):
        d, flag = tmp_path / sig.name, tmp_path / (sig.name + ".started")
        p = subprocess.Popen([sys.executable, "-c", SLEEPER, str(d), str(flag)], env=ENV, cwd=ROOT,
                             stderr=subprocess.DEVNULL)
        assert _wait_for(flag.exists)
        os.kill(p.pid, sig)
        p.wait(timeout=30)
        m = read_manifest(d)
        assert m["status"] == status, sig
        if sig == signal.SIGKILL:
            assert m["stale"] is True          # "running", but its process is gone: an incomplete directory
        else:
            assert m["error"] == "SIGTERM" and m["ended"]


def test_case3_rerun_into_an_old_folder_killed_leaves_no_mix(tmp_path):
    """Case 3: a rerun into the same --out killed after 5 s left the old summary.json (rate 40) beside the new
    partial history.csv and the old history.npz. Now a non-empty --out is refused; with --overwrite it is emptied
    before the run, and a SIGKILL leaves run.json "running" (stale) and only history.partial.csv."""
    out = tmp_path / "nm"
    run = out / "path_0_seed1"
    run.mkdir(parents=True)
    with RunManifest(str(out), {"rate_mm_s": 40}, handle_sigterm=False):   # the old run, its run.json listing its files
        (out / "summary.json").write_text('{"rate_mm_s": 40}')
        (run / "history.npz").write_bytes(b"old")
        (run / "history.csv").write_text("old")
    cmd = [sys.executable, os.path.join(ROOT, "problems", "nooru_mohamed.py"), "--smoke", "--path", "0", "--rate", "20",
           "--t-end", "3e-3", "--out", str(out)]
    p = subprocess.run(cmd, env=ENV, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "is not empty" in p.stderr and (out / "summary.json").exists()
    p = subprocess.Popen(cmd + ["--overwrite"], env=ENV, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert _wait_for(lambda: (run / "history.partial.csv").exists(), timeout=240)
        time.sleep(1.0)
    finally:
        _kill(p)
    assert not (out / "summary.json").exists()                       # the old run's files were removed first
    assert sorted(os.listdir(run)) == ["history.partial.csv"]       # no finished-looking file of the new run
    m = read_manifest(out)
    assert m["status"] == "running" and m["stale"] and m["params"]["rate_mm_s"] == 20.0


# ------------------------------------------------------------------------------------------ no peak without softening
def test_peak_status_needs_a_drop_after_the_peak():
    rising = np.array([0.0, 1.0, 2.0, 3.0, 3.0])
    s = peak_status(rising)
    assert s["peak"] == 3.0 and not s["peak_reached"] and s["drop_after_peak"] == 0.0
    soft = np.array([0.0, 1.0, 3.0, 2.9, 2.5])
    assert peak_status(soft)["peak_reached"] and peak_status(soft)["drop_after_peak"] == pytest.approx(1 / 6)
    assert not peak_status(soft, drop=0.2)["peak_reached"]
    assert peak_status(-soft, sign=-1.0)["peak"] == -3.0 and peak_status(-soft, sign=-1.0)["peak_reached"]
    with pytest.raises(ValueError, match="drop = 0 is invalid"):
        peak_status(soft, drop=0)


def test_case8_calibration_compression_smoke_flags_no_peak(tmp_path):
    """Case 8: `calibration.py --test compression --smoke` reported f_c = 71.4 MPa with the peak at the last point
    (F_end/peak = 1.0) and no flag."""
    js = tmp_path / "c.json"
    p = subprocess.run([sys.executable, os.path.join(ROOT, "problems", "calibration.py"), "--test", "compression",
                        "--smoke", "--lateral", "fixed", "--json", str(js)], env=ENV, cwd=ROOT, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    s = json.loads(js.read_text())
    r = s["per_seed"][0]
    assert r["F_end_over_peak"] == pytest.approx(1.0) and r["peak_is_last_point"]
    assert r["peak_reached"] is False and s["peak_reached"] is False and s["peak_not_reached"][0]["seed"] == 1
    assert "WARNING: no peak" in p.stdout
