"""Issue 13 "Nothing silent, nothing lost" — checkpoints bound to the whole scene (cases 1, 6, 7).

* case 1: a resume with a changed option (damping, grip, rate, frames) was accepted (a hybrid result) or failed with
  an unrelated error; now refused with the list of the differing parameters, and a resume with the same options is
  bit-identical to the uninterrupted run (killed by SIGKILL in a subprocess);
* case 7: a truncated / corrupt checkpoint gave an h5py OSError/KeyError and a NaN planted in it was reported as a
  Δt problem; now a message names the file and the previous checkpoint (the last two are kept) is used;
* case 6: under mpirun every rank resumes from the checkpoint (rank 1 recomputed from step 0) and only rank 0 prints.

Units: N, mm, s, tonne.
"""
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from csl_fem.geometry.mesostructure import GenerationOptions, generate
from csl_fem.geometry.shapes import Box
from csl_fem.io import checkpoint as ckpt
from csl_fem.lattice.model import build_model
from csl_fem.solver.bcs import Platen
from csl_fem.solver.explicit import ExplicitSolver, InstabilityError
from csl_fem.solver.loading import PiecewiseLinear

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NM = os.path.join(ROOT, "problems", "nooru_mohamed.py")
ENV = dict(os.environ, NUMBA_NUM_THREADS="1")


@pytest.fixture(scope="module")
def cube():
    meso = generate(Box((40.0, 40.0, 40.0)), options=GenerationOptions(seed=5))
    return meso, build_model(meso)


def _solver(cube, damping=1e4, v=80.0, run_params=None, **kw):
    meso, model = cube
    hist = PiecewiseLinear.soft_ramp(v, 1e-3, 5e-5)
    bcs = [Platen.displacement(meso.nodes_on("z0"), 2, 0.0, name="bot"),
           Platen.displacement(meso.nodes_on("z1"), 2, hist, rotation="free", name="top")]
    return ExplicitSolver(model, bcs, t_end=3e-4, damping=damping, output_every=25,
                          run_params=run_params or {"rate": v}, **kw)


@pytest.fixture(scope="module")
def reference(cube):
    return _solver(cube).run()


@pytest.fixture()
def checkpoints(cube, tmp_path):
    """A run stopped after 333 steps with checkpoints every 100: checkpoint.h5 (step 332) + checkpoint.prev.h5 (299)."""
    ck = tmp_path / "checkpoint.h5"
    part = _solver(cube, checkpoint_path=str(ck), checkpoint_every=100).run(max_steps=333)
    assert not part.completed
    return ck


def _same(res, ref):
    assert np.array_equal(res.U, ref.U) and np.array_equal(res.S, ref.S)
    for k in ("time", "top_force", "W_ext", "W_diss_N", "W_damp", "energy_error"):
        assert np.array_equal(res.history[k], ref.history[k]), k


def test_last_two_checkpoints_kept(checkpoints):
    prev = ckpt.previous_path(checkpoints)
    assert prev.endswith("checkpoint.prev.h5") and os.path.exists(prev)
    with h5py.File(checkpoints) as a, h5py.File(prev) as b:
        assert int(a.attrs["step"]) == 332 and int(b.attrs["step"]) == 299
        rec = json.loads(a.attrs["params_json"])
    assert rec["run"] == {"rate": 80.0} and rec["solver"]["damping"] == 1e4 and rec["arrays"]["x"]
    assert not [e for e in os.listdir(os.path.dirname(prev)) if e.startswith(".")]   # no temporaries left


def test_case1_changed_parameters_are_refused_and_listed(cube, checkpoints, reference):
    with pytest.raises(ckpt.CheckpointMismatch, match=r"damping: 10000.0 in the checkpoint, 5000.0 now"):
        _solver(cube, damping=5e3).run(resume_from=str(checkpoints))
    with pytest.raises(ckpt.CheckpointMismatch, match=r"rate: 80.0 in the checkpoint, 40.0 now \(and 1 solver entries that follow from them\)"):
        _solver(cube, v=40.0).run(resume_from=str(checkpoints))
    with pytest.raises(ckpt.CheckpointMismatch, match=r"grip: <absent> in the checkpoint, 0 now"):
        _solver(cube, run_params={"rate": 80.0, "grip": 0}).run(resume_from=str(checkpoints))
    with pytest.raises(ckpt.CheckpointMismatch, match="another scene"):      # another meso-structure
        meso = generate(Box((40.0, 40.0, 40.0)), options=GenerationOptions(seed=6))
        _solver((meso, build_model(meso))).run(resume_from=str(checkpoints))
    _same(_solver(cube).run(resume_from=str(checkpoints)), reference)       # the same scene: bit-identical


def test_case7_truncated_checkpoint_falls_back_to_the_previous(cube, checkpoints, reference, capsys):
    data = checkpoints.read_bytes()
    checkpoints.write_bytes(data[: len(data) // 3])
    res = _solver(cube).run(resume_from=str(checkpoints))
    err = capsys.readouterr().err
    assert f"checkpoint {checkpoints} is corrupt: unreadable" in err and "checkpoint.prev.h5 (step 299)" in err
    _same(res, reference)                  # the earlier checkpoint continues to the same result


def test_case7_nan_in_a_checkpoint_is_a_corrupt_checkpoint_not_a_dt_problem(cube, checkpoints, reference, capsys):
    for p in (str(checkpoints), ckpt.previous_path(checkpoints)):
        with h5py.File(p, "r+") as f:
            f["V"][3, 1] = np.nan
        if p == str(checkpoints):
            _same(_solver(cube).run(resume_from=str(checkpoints)), reference)
            assert "non-finite value (NaN or inf) in 'V'" in capsys.readouterr().err
    try:
        _solver(cube).run(resume_from=str(checkpoints))
    except InstabilityError:               # before issue 13: "unstable … reduce dt or dt_factor"
        pytest.fail("a NaN in the checkpoint was reported as an instability")
    except ckpt.CheckpointError as e:
        assert str(checkpoints) in str(e) and ckpt.previous_path(checkpoints) in str(e) and "non-finite" in str(e)
    else:
        pytest.fail("a NaN checkpoint was resumed")


def test_case7_missing_dataset_and_missing_files(cube, checkpoints, tmp_path):
    with h5py.File(checkpoints, "r+") as f:
        del f["S"]
    os.remove(ckpt.previous_path(checkpoints))
    with pytest.raises(ckpt.CheckpointError, match=r"checkpoint.h5: unreadable \(KeyError.*checkpoint.prev.h5: missing"):
        _solver(cube).run(resume_from=str(checkpoints))
    assert not ckpt.exists(tmp_path / "none.h5")


# ------------------------------------------------------------------------------------------ the NM script, killed
def _nm(out, *extra, check=True):
    p = subprocess.run([sys.executable, NM, "--smoke", "--path", "0", "--t-end", "3e-3", "--out", str(out),
                        "--checkpoint-every", "500", *extra], env=ENV, cwd=ROOT, capture_output=True, text=True,
                       timeout=600)
    if check:
        assert p.returncode == 0, p.stderr
    return p


@pytest.fixture(scope="module")
def nm_killed(tmp_path_factory):
    """`nooru_mohamed.py --smoke --t-end 3e-3 --damping 1000 --checkpoint-every 500` killed by SIGKILL once two
    checkpoints exist, and the same run uninterrupted."""
    d = tmp_path_factory.mktemp("nm")
    ref = d / "ref"
    _nm(ref, "--damping", "1000")
    run = d / "killed"
    ck = run / "path_0_seed1" / "checkpoint.prev.h5"
    p = subprocess.Popen([sys.executable, NM, "--smoke", "--path", "0", "--t-end", "3e-3", "--out", str(run),
                          "--checkpoint-every", "500", "--damping", "1000"], env=ENV, cwd=ROOT,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.perf_counter()
    while not ck.exists() and p.poll() is None and time.perf_counter() - t0 < 300:
        time.sleep(0.01)
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=30)
    assert ck.exists()
    assert not (run / "path_0_seed1" / "history.csv").exists()      # killed mid-run: only the partial CSV
    snap = d / "snapshot"
    shutil.copytree(run, snap)
    return ref, snap


@pytest.mark.parametrize("changed, listed", [
    ([], "damping_per_s: 1000.0 in the checkpoint, 0.0 now"),                       # --damping dropped
    (["--damping", "1000", "--grip", "0"], "grip_mm: 5.0 in the checkpoint, 0.0 now"),
    (["--damping", "1000", "--rate", "20"], "rate_mm_s: 40.0 in the checkpoint, 20.0 now"),
    (["--damping", "1000", "--frames", "rigid-L"], "frames: sliding in the checkpoint, rigid-L now"),
])
def test_case1_nm_resume_with_a_changed_option_is_refused(nm_killed, tmp_path, changed, listed):
    _, snap = nm_killed
    run = tmp_path / "r"
    shutil.copytree(snap, run)
    p = _nm(run, "--resume", *changed, check=False)
    assert p.returncode == 2 and listed in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert "belongs to another scene or other parameters" in p.stderr


def test_case1_nm_resume_after_sigkill_is_bit_identical(nm_killed, tmp_path):
    ref, snap = nm_killed
    run = tmp_path / "r"
    shutil.copytree(snap, run)
    _nm(run, "--resume", "--damping", "1000")
    a = np.load(ref / "path_0_seed1" / "history.npz")
    b = np.load(run / "path_0_seed1" / "history.npz")
    assert a.files == b.files
    for k in a.files:
        assert np.array_equal(a[k], b[k]), k
    assert json.loads((run / "run.json").read_text())["status"] == "complete"


def test_case6_every_rank_resumes_from_the_checkpoint(nm_killed, tmp_path, monkeypatch):
    """Case 6, in process: as rank 1 sees it (no output directory of its own, root_only → None), the script still
    resumes from the checkpoint that rank 0 wrote (before: rank 1 had no checkpoint path and recomputed from 0)."""
    import csl_fem.parallel as par
    from csl_fem.experiments import nooru_mohamed as nm
    _, snap = nm_killed
    run = tmp_path / "r"
    shutil.copytree(snap, run)
    calls = []
    real = ckpt.load

    def spy(path, *a, **k):
        calls.append(str(path))
        return real(path, *a, **k)

    monkeypatch.setattr(ckpt, "load", spy)
    monkeypatch.setattr(par, "root_only", lambda v: None)
    monkeypatch.setattr(par, "is_root", lambda: False)
    assert nm.main(["--smoke", "--path", "0", "--t-end", "3e-3", "--out", str(run), "--checkpoint-every", "500",
                    "--damping", "1000", "--resume"]) == 0
    assert calls == [str(run / "path_0_seed1" / "checkpoint.h5")]


@pytest.mark.mpi
def test_case6_resume_under_mpirun(nm_killed, tmp_path):
    if shutil.which("mpirun") is None:
        pytest.skip("mpirun not available")
    ref, snap = nm_killed
    run = tmp_path / "r"
    shutil.copytree(snap, run)
    cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", "2", sys.executable, NM, "--smoke", "--path", "0",
           "--t-end", "3e-3", "--out", str(run), "--checkpoint-every", "500", "--damping", "1000", "--resume",
           "--lattice-mpi", "replicated"]     # a serial checkpoint: the replicated lattice resumes it (issue 12)
    p = subprocess.run(cmd, env=ENV, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert p.stdout.count("[nooru-mohamed] path 0") == 1                       # rank 0 alone prints
    a = np.load(ref / "path_0_seed1" / "history.npz")
    b = np.load(run / "path_0_seed1" / "history.npz")
    assert all(np.array_equal(a[k], b[k]) for k in a.files)
