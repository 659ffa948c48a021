"""Timing / memory benchmark of the static condensation (serial or under mpirun).  Units: mm, MPa.

Usage::

    .venv/bin/python -m csl_fem.fe.bench_condensation --lc-interface 10 5 3.5
    mpirun --allow-run-as-root --oversubscribe -n 2 .venv/bin/python -m csl_fem.fe.bench_condensation \
        --lc-interface 10 5 3.5
    .venv/bin/python -m csl_fem.fe.bench_condensation --beam          # steel loading beam, default mesh

Elastic block 100 × 100 × 100 mm (E = 37 GPa, ν = 0.2), interior element size ``--lc`` [mm], interface
face (z = 0, set 3) element size ``--lc-interface`` [mm], set 1 = the opposite face (all components).
Prints one JSON line per case (rank 0).
"""
from __future__ import annotations

import argparse
import json

from mpi4py import MPI

from csl_fem.fe.condensation import condense
from csl_fem.fe.gmsh_builders import build_elastic_block, build_steel_beam
from csl_fem.fe.region import STEEL, ElasticRegionSpec, FERegion


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--lc", type=float, default=20.0, help="interior element size [mm]")
    p.add_argument("--lc-interface", type=float, nargs="*", default=[10.0, 5.0, 3.5])
    p.add_argument("--beam", action="store_true", help="also run the steel loading beam (lc 20, patches 5)")
    p.add_argument("--factorization", default="lu", choices=("lu", "cholesky"))
    a = p.parse_args(argv)
    comm = MPI.COMM_WORLD
    cases = [("block", ElasticRegionSpec(
        f"block lc_i={lci}", build_elastic_block, E=37000.0, nu=0.2, interface_groups=("interface",),
        kinematic_groups=("loaded",),
        builder_kwargs={"size": (100.0, 100.0, 100.0), "lc": a.lc, "lc_interface": lci})) for lci in a.lc_interface]
    if a.beam:
        cases.append(("beam", ElasticRegionSpec(
            "steel beam", build_steel_beam, E=STEEL["E"], nu=STEEL["nu"], density=STEEL["density"],
            interface_groups=("interface_1", "interface_2"), kinematic_groups=("actuator",),
            builder_kwargs={"lc": 20.0, "lc_patch": 5.0})))
    for kind, spec in cases:
        reg = FERegion(spec, comm)
        op = condense(reg, factorization=a.factorization)
        keys = ("region", "mpi_size", "n_nodes", "n_dofs", "n1", "n3", "n2", "chunk", "n_chunks", "time_total_s",
                "time_assemble_s", "time_factor_s", "time_solve_s", "time_schur_s", "dense_blocks_mb",
                "mumps_factor_mb_max_rank", "mumps_factor_mb_total", "rss_peak_mb_max_rank",
                "rss_increase_mb_max_rank", "asymmetry_rel")
        if comm.rank == 0:
            print(json.dumps({k: op.info[k] for k in keys}), flush=True)
        reg.destroy()


if __name__ == "__main__":
    main()
