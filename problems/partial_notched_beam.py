#!/usr/bin/env python3
"""Partially latticed single-notch beam under a steel spreader beam (paper Sect. 5–6 set-up, simplified): thin
wrapper of the installed module :mod:`csl_fem.experiments.partial_notched_beam` (the code and its full description
live there). Units: N, mm, s, tonne.

Run::

    .venv/bin/python problems/partial_notched_beam.py --smoke --json out.json
"""
import sys

from csl_fem.experiments.partial_notched_beam import main
from csl_fem.validate import guarded_main

if __name__ == "__main__":
    sys.exit(guarded_main(main, prog="partial_notched_beam.py"))
