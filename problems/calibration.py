#!/usr/bin/env python3
"""Calibration problems of the CSL model (paper Section 6, Table 1): thin wrapper of the installed module
:mod:`csl_fem.experiments.calibration` (the code and its full description live there). Units: N, mm, s, tonne.

Run::

    .venv/bin/python problems/calibration.py --test tension --smoke --json /tmp/t.json          # seconds (CI)
    .venv/bin/python problems/calibration.py --test compression --seeds 1 2 3 --lateral both \\
        --json benchmarks/results/calibration_compression.json --out out/calibration/compression
"""
import sys

from csl_fem.experiments.calibration import main
from csl_fem.validate import guarded_main

if __name__ == "__main__":
    sys.exit(guarded_main(lambda av: main(av) and 0, prog="calibration.py"))
