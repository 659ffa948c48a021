"""The model's own experiments as library functions (units: N, mm, s, tonne).

:mod:`csl_fem.experiments.material_tests`: the calibration tests of the paper's Section 6 / Table 1 (elastic cube,
tension prism, notched-cylinder fracture, compression cube), used by ``problems/calibration.py`` and
``csl_fem.calibrate``.
"""
from .material_tests import (FULL, RUNNERS, SMOKE, TESTS, run_compression, run_elastic, run_fracture,  # noqa: F401
                             run_tension)

__all__ = ["FULL", "SMOKE", "TESTS", "RUNNERS", "run_elastic", "run_tension", "run_fracture", "run_compression"]
