"""The model's own experiments as library functions (units: N, mm, s, tonne).

:mod:`csl_fem.experiments.material_tests`: the calibration tests of the paper's Section 6 / Table 1 (elastic cube,
tension prism, notched-cylinder fracture, compression cube), used by ``problems/calibration.py`` and
``csl_fem.calibrate``.

The paper's structural experiments, each a module with its ``main(argv)`` (the scripts under ``problems/`` are
thin wrappers): :mod:`.four_point_shear` (Section 6, Ballatore's four-point shear), :mod:`.nooru_mohamed`
(Section 7) and its figures :mod:`.nm_figures`, the partially latticed specimens :mod:`.partial_prism` and
:mod:`.partial_notched_beam`. They are imported on demand (``from csl_fem.experiments import four_point_shear``).
"""
from .material_tests import (FULL, RUNNERS, SMALL, SMOKE, SPECIMEN_SETS, TESTS, run_compression,  # noqa: F401
                             run_elastic, run_fracture, run_tension)

__all__ = ["FULL", "SMALL", "SMOKE", "SPECIMEN_SETS", "TESTS", "RUNNERS", "run_elastic", "run_tension",
           "run_fracture", "run_compression"]
