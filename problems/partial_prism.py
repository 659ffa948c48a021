#!/usr/bin/env python3
"""Partially latticed prism in uniaxial stretch (paper Sect. 5): thin wrapper of the installed module
:mod:`csl_fem.experiments.partial_prism` (the code and its full description live there). Units: N, mm, s, tonne.

Run::

    .venv/bin/python problems/partial_prism.py --smoke --json out.json
    .venv/bin/python problems/partial_prism.py --lateral fixed --seed 3 --out runs/prism
    .venv/bin/python problems/partial_prism.py --smoke --xi 0.2 --lc-interface 25 --tie lattice_slaves
"""
import sys

from csl_fem.experiments.partial_prism import main
from csl_fem.validate import guarded_main

if __name__ == "__main__":
    sys.exit(guarded_main(main, prog="partial_prism.py"))
