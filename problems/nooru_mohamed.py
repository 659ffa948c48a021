#!/usr/bin/env python3
"""Nooru-Mohamed mixed-mode fracture test (paper Section 7, Figs. 13–14): thin wrapper of the installed module
:mod:`csl_fem.experiments.nooru_mohamed` (the code and its full description live there). Units: N, mm, s, tonne.

Run::

    python problems/nooru_mohamed.py --path 0 4a 4b --seeds 1 2 3 --out out/nm --json out/nm/summary.json
    python problems/nooru_mohamed.py --path 0 --lattice partial --band 50 --dt-estimate power --json out/nm_p.json
    python problems/nooru_mohamed.py --smoke --json /tmp/nm.json           # seconds (CI)
"""
import sys

from csl_fem.experiments.nooru_mohamed import main
from csl_fem.validate import guarded_main

if __name__ == "__main__":
    sys.exit(guarded_main(main, prog="nooru_mohamed.py"))
