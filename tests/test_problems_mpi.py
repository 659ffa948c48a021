"""Problem scripts' --smoke runs under ``mpirun -n 2`` give the serial result (issue "The paper's experiments":
CI runs each smoke serial and under MPI). Every rank runs the deterministic lattice loop, FE regions are condensed
over COMM_WORLD, only rank 0 writes. Units: N, mm, s, tonne.
"""
import json
import os
import shutil
import subprocess
import sys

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


def _serial_and_mpi(script, args, tmp_path):
    if shutil.which("mpirun") is None:
        pytest.skip("mpirun not available")
    env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    res = {}
    for mode in ("serial", "mpi"):
        js = tmp_path / f"{mode}.json"
        cmd = [sys.executable, os.path.join("problems", script), "--smoke", *args, "--json", str(js),
               "--out", str(tmp_path / f"out_{mode}")]
        if mode == "mpi":
            cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", "2"] + cmd
        out = _run(cmd, env)
        res[mode] = (json.loads(js.read_text()), out.stdout)
    return res


@pytest.mark.mpi
def test_calibration_tension_smoke_mpi_equals_serial(tmp_path):
    res = _serial_and_mpi("calibration.py", ["--test", "tension"], tmp_path)
    (s, _), (m, mout) = res["serial"], res["mpi"]
    assert m["per_seed"][0]["f_t_MPa"] == s["per_seed"][0]["f_t_MPa"]          # bit for bit
    assert m["n_steps"] == s["n_steps"] and m["energy_balance_error"] == s["energy_balance_error"]
    assert mout.count("[tension] f_t_MPa:") == 1                                 # rank 0 alone reports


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


@pytest.mark.mpi
def test_nooru_mohamed_smoke_mpi_equals_serial(tmp_path):
    res = _serial_and_mpi("nooru_mohamed.py", ["--path", "0"], tmp_path)
    (s, _), (m, _) = res["serial"], res["mpi"]
    assert m["peak_loads_kN"]["0"]["peak_T_kN"]["mean"] == s["peak_loads_kN"]["0"]["peak_T_kN"]["mean"]
    assert m["n_steps"] == s["n_steps"]


@pytest.mark.mpi
def test_nooru_mohamed_partial_smoke_mpi_equals_serial(tmp_path):
    """Partial lattice: the two FE blocks are condensed over 2 ranks (MUMPS), the lattice loop runs on both: the same
    peak to the round-off of the distributed factorisation (asserted to 1e-6, as four-point shear)."""
    res = _serial_and_mpi("nooru_mohamed.py", ["--path", "0", "--lattice", "partial"], tmp_path)
    (s, _), (m, _) = res["serial"], res["mpi"]
    assert m["knobs"]["lattice"] == "partial"
    assert m["peak_loads_kN"]["0"]["peak_T_kN"]["mean"] == pytest.approx(s["peak_loads_kN"]["0"]["peak_T_kN"]["mean"],
                                                                        rel=1e-6)
    assert m["n_steps"] == s["n_steps"]
