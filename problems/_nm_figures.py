#!/usr/bin/env python3
"""Figures and seed summary of the Nooru-Mohamed runs (docs/validation_nooru_mohamed.md): thin wrapper of the
installed module :mod:`csl_fem.experiments.nm_figures`. Units: N, mm (plots kN, µm).

Run::

    python problems/_nm_figures.py --out out/nm3 --seed 1 --figs docs/figures
    python problems/_nm_figures.py --frames out/nm/path_shear_seed1 out/nm2/path_shear_seed1 ... --labels ...
    python problems/_nm_figures.py --summary benchmarks/results/nm_seed{1,2,3}.json
"""
import sys

from csl_fem.experiments.nm_figures import main

if __name__ == "__main__":
    sys.exit(main())
