#!/usr/bin/env python3
"""Four-point-shear test of Ballatore et al. (paper Section 6, Figs. 8–12): thin wrapper of the installed module
:mod:`csl_fem.experiments.four_point_shear` (the code and its full description live there). Units: N, mm, s, tonne.

Run::

    .venv/bin/python problems/four_point_shear.py --smoke --json /tmp/fps.json              # seconds (CI)
    NUMBA_NUM_THREADS=1 .venv/bin/python problems/four_point_shear.py --D 100 --c-over-D 0.2 --lattice full \\
        --seeds 1 2 3 --out out/fps --json out/fps/D100_c0.2.json
    .venv/bin/python problems/four_point_shear.py --smoke --lattice partial --json /tmp/fps_p.json
"""
import sys

from csl_fem.experiments.four_point_shear import main
from csl_fem.validate import guarded_main

if __name__ == "__main__":
    sys.exit(guarded_main(main, prog="four_point_shear.py"))
