"""Problem scripts' --smoke runs under ``mpirun -n 2`` give the serial result (issue "The paper's experiments":
CI runs each smoke serial and under MPI). By default (``--lattice-mpi distributed``, issue 12) each rank integrates
its part of the lattice (csl_fem.distributed.DistributedExplicitSolver, energies="exact": the serial history bit for
bit) and the JSON carries the solver's own mpi block; ``--lattice-mpi replicated`` runs the whole lattice on every
rank. FE regions are condensed over COMM_WORLD, only rank 0 writes. Units: N, mm, s, tonne.
"""
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run(cmd, env):
    for _ in range(3):  # a start-up failure of mpirun on the loaded 2-core VM is not our result
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env, cwd=ROOT)
        if out.returncode == 0:
            return out
    if not (out.stdout.strip() or out.stderr.strip()):
        pytest.skip("mpirun exited without any output three times (launcher failure)")
    raise AssertionError(f"{' '.join(cmd)} failed:\nSTDOUT:\n{out.stdout[-3000:]}\nSTDERR:\n{out.stderr[-3000:]}")


def _env():
    if shutil.which("mpirun") is None:
        pytest.skip("mpirun not available")
    return dict(os.environ, NUMBA_NUM_THREADS="1")


def _mpirun(n):
    return ["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", str(n)]


def _serial_and_mpi(script, args, tmp_path, mpi_args=()):
    env = _env()
    res = {}
    for mode in ("serial", "mpi"):
        js = tmp_path / f"{mode}.json"
        cmd = [sys.executable, os.path.join("problems", script), "--smoke", *args, "--json", str(js),
               "--out", str(tmp_path / f"out_{mode}")]
        if mode == "mpi":
            cmd = _mpirun(2) + cmd + list(mpi_args)
        out = _run(cmd, env)
        res[mode] = (json.loads(js.read_text()), out.stdout)
    return res


def _assert_distributed_block(summary, n_struts):
    """The JSON's mpi block is the distributed solver's (DistributedExplicitSolver.mpi_report) on 2 ranks: both
    ranks own nodes and hold ghosts, the cut struts are evaluated on both sides (Σ struts = n_struts + edge cut)."""
    b = summary["mpi"]
    assert b["ranks"] == 2
    assert b["lattice"].startswith("distributed"), b["lattice"]
    assert b["energies"] == "exact"
    assert all(g > 0 for g in b["ghost_nodes_per_rank"]), b["ghost_nodes_per_rank"]
    assert all(n > 0 for n in b["nodes_per_rank"]) and len(b["nodes_per_rank"]) == 2
    assert b["edge_cut"] > 0
    assert sum(b["struts_per_rank"]) == n_struts + b["edge_cut"]


@pytest.mark.mpi
def test_calibration_tension_smoke_mpi_equals_serial(tmp_path):
    res = _serial_and_mpi("calibration.py", ["--test", "tension"], tmp_path)
    (s, _), (m, mout) = res["serial"], res["mpi"]
    assert m["per_seed"][0]["f_t_MPa"] == s["per_seed"][0]["f_t_MPa"]          # bit for bit
    assert m["n_steps"] == s["n_steps"] and m["energy_balance_error"] == s["energy_balance_error"]
    assert m["per_seed"][0]["E_platen_initial_GPa"] == s["per_seed"][0]["E_platen_initial_GPa"]
    assert m["per_seed"][0]["W_diss_end_Nmm"] == s["per_seed"][0]["W_diss_end_Nmm"]
    assert mout.count("[tension] f_t_MPa:") == 1                                 # rank 0 alone reports
    assert "mpi" not in s                                                        # serial summary unchanged
    _assert_distributed_block(m, s["per_seed"][0]["n_struts"])


@pytest.mark.mpi
def test_four_point_shear_smoke_mpi_equals_serial(tmp_path):
    """The steel lever beam is condensed over 2 ranks (MUMPS), the lattice loop runs on both: same curve. The
    condensed blocks differ from the serial ones by round-off (another factorisation order), which the softening
    dynamics amplify to ~1e-8 in the peaks (seen 1.8e-8 on F_2); asserted to 1e-6."""
    res = _serial_and_mpi("four_point_shear.py", [], tmp_path)
    (s, _), (m, _) = res["serial"], res["mpi"]
    for k in ("peak_F_kN", "peak_F1_kN", "peak_F2_kN", "nominal_strength_MPa"):
        assert m[k]["mean"] == pytest.approx(s[k]["mean"], rel=1e-6), k
    assert m["n_steps"] == s["n_steps"]
    assert m["runs"][0]["stopped_early"] == s["runs"][0]["stopped_early"]
    # the crack measures come from the strut state gathered on rank 0 (at the end): the post-peak dissipation
    # amplifies the condensation's round-off further (seen 1.4e-6 relative, varying from run to run); to 1e-4
    assert m["runs"][0]["W_diss_end_Nmm"] == pytest.approx(s["runs"][0]["W_diss_end_Nmm"], rel=1e-4)
    _assert_distributed_block(m, s["n_struts"])
    assert m["mpi"]["fe_coupled_nodes"] > 0
    # the history files end where the serial ones do (the watch's stopping record dropped from them too)
    hs = sorted((tmp_path / "out_serial").rglob("history.npz"))
    hm = sorted((tmp_path / "out_mpi").rglob("history.npz"))
    assert len(hs) == len(hm) >= 1
    for a, b in zip(hs, hm):
        za, zb = np.load(a), np.load(b)
        assert np.array_equal(za["step"], zb["step"]) and za.files == zb.files


@pytest.mark.mpi
def test_nooru_mohamed_smoke_mpi_equals_serial(tmp_path):
    res = _serial_and_mpi("nooru_mohamed.py", ["--path", "0"], tmp_path)
    (s, _), (m, _) = res["serial"], res["mpi"]
    assert m["peak_loads_kN"]["0"]["peak_T_kN"]["mean"] == s["peak_loads_kN"]["0"]["peak_T_kN"]["mean"]
    assert m["n_steps"] == s["n_steps"]
    for k in ("peak_S_kN", "W_diss_N", "W_diss_T", "diss_frac_faces", "energy_balance_error"):
        assert m["runs"][0][k] == s["runs"][0][k], k                           # bit for bit
    _assert_distributed_block(m, s["n_struts"])


@pytest.mark.mpi
@pytest.mark.mpi_full
def test_nooru_mohamed_partial_smoke_mpi_equals_serial(tmp_path):
    """Partial lattice: the two FE blocks are condensed over 2 ranks (MUMPS), the lattice loop runs on both: the same
    peak to the round-off of the distributed factorisation (asserted to 1e-6, as four-point shear)."""
    res = _serial_and_mpi("nooru_mohamed.py", ["--path", "0", "--lattice", "partial"], tmp_path)
    (s, _), (m, _) = res["serial"], res["mpi"]
    assert m["knobs"]["lattice"] == "partial"
    assert m["peak_loads_kN"]["0"]["peak_T_kN"]["mean"] == pytest.approx(s["peak_loads_kN"]["0"]["peak_T_kN"]["mean"],
                                                                        rel=1e-6)
    assert m["n_steps"] == s["n_steps"]
    _assert_distributed_block(m, s["n_struts"])


@pytest.mark.mpi
@pytest.mark.mpi_full
def test_nooru_mohamed_smoke_replicated_lattice_mpi(tmp_path):
    """``--lattice-mpi replicated``: every rank integrates the whole lattice (ExplicitSolver), the same peak bit
    for bit, and the mpi block says so (all nodes and struts on each rank, no ghosts)."""
    res = _serial_and_mpi("nooru_mohamed.py", ["--path", "0"], tmp_path, mpi_args=["--lattice-mpi", "replicated"])
    (s, _), (m, _) = res["serial"], res["mpi"]
    assert m["peak_loads_kN"]["0"]["peak_T_kN"]["mean"] == s["peak_loads_kN"]["0"]["peak_T_kN"]["mean"]
    b = m["mpi"]
    assert b["lattice"].startswith("replicated"), b["lattice"]
    assert b["struts_per_rank"] == [s["n_struts"]] * 2 and b["ghost_nodes_per_rank"] == [0, 0]


def test_bad_lattice_mpi_value_is_refused(tmp_path):
    """A wrong --lattice-mpi is refused before anything is built, naming the option, the value and the valid ones
    (serially too: the option is checked even where it has no effect)."""
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    for script, args in (("nooru_mohamed.py", ["--path", "0"]), ("four_point_shear.py", []),
                         ("calibration.py", ["--test", "tension"])):
        out = subprocess.run([sys.executable, os.path.join("problems", script), "--smoke", *args,
                              "--lattice-mpi", "distributd", "--json", str(tmp_path / "x.json")],
                             capture_output=True, text=True, timeout=300, env=env, cwd=ROOT)
        assert out.returncode != 0, script
        msg = out.stdout + out.stderr
        assert "--lattice-mpi = 'distributd' is invalid" in msg, (script, msg[-2000:])
        assert "'distributed', 'replicated'" in msg, (script, msg[-2000:])
        assert not (tmp_path / "x.json").exists()


@pytest.mark.mpi
def test_nooru_mohamed_distributed_checkpoint_resume(tmp_path):
    """Distributed checkpoints (one file per rank): a resume on the same P continues from the last checkpoint to
    the uninterrupted result bit for bit; a resume on another P, or serially, is refused naming both; a resume
    with another option is refused listing it."""
    env = _env()
    out = tmp_path / "run"
    base = [sys.executable, os.path.join("problems", "nooru_mohamed.py"), "--smoke", "--path", "0",
            "--checkpoint-every", "400", "--out", str(out)]
    first = tmp_path / "first.json"
    _run(_mpirun(2) + base + ["--json", str(first)], env)
    d = out / "path_0_seed1"
    assert sorted(p.name for p in d.glob("checkpoint.rank*of2.h5")) == ["checkpoint.rank0of2.h5",
                                                                          "checkpoint.rank1of2.h5"]
    again = tmp_path / "again.json"
    _run(_mpirun(2) + base + ["--resume", "--json", str(again)], env)
    a, b = json.loads(first.read_text()), json.loads(again.read_text())
    assert b["runs"][0]["peak_T_kN"] == a["runs"][0]["peak_T_kN"]
    assert b["runs"][0]["W_diss_N"] == a["runs"][0]["W_diss_N"] and b["n_steps"] == a["n_steps"]
    assert "resumed_from_step" not in a["runs"][0]
    assert b["runs"][0]["resumed_from_step"] == 400 * (a["n_steps"] // 400) - 1    # the last checkpoint
    for cmd, want in ((base + ["--resume"], "written by mpirun -n 2 on the distributed lattice; this run is serial"),
                      (_mpirun(3) + base + ["--resume"], "written by mpirun -n 2 on the distributed lattice; this run "
                                                          "has 3 ranks"),
                      (_mpirun(2) + base + ["--resume", "--rate", "50"], "belongs to another run: "
                                                                          "run.rate_mm_s: checkpoint 40.0, this run 50.0")):
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env, cwd=ROOT)
        assert r.returncode != 0
        assert want in r.stdout + r.stderr, (cmd, (r.stdout + r.stderr)[-3000:])


@pytest.mark.mpi
@pytest.mark.mpi_full
@pytest.mark.parametrize("script, keys", [
    ("partial_prism.py", ("force_interface_N", "force_lattice_end_N", "u_interface")),
    ("partial_notched_beam.py", ("actuator_force_N", "bearing_1_N", "bearing_2_N")),
])
def test_partial_scripts_smoke_mpi_distributed(tmp_path, script, keys):
    """The elastic partial scenes (lattice + condensed FE ends, no lattice BC on the beam): the distributed lattice
    on 2 ranks gives the serial forces to the round-off of the FE condensed over the ranks (seen ~1e-13 relative;
    asserted to 1e-6 as four-point shear), and the JSON carries the distributed mpi block."""
    res = _serial_and_mpi(script, [], tmp_path)
    (s, _), (m, _) = res["serial"], res["mpi"]
    for k in keys:
        assert m[k] == pytest.approx(s[k], rel=1e-6), k
    assert m["n_steps"] == s["n_steps"] and "mpi" not in s
    _assert_distributed_block(m, s["lattice"]["n_struts"])
