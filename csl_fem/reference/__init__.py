"""Independent continuum references for the lattice (units: N, mm, s, tonne; stress MPa).

* :mod:`csl_fem.reference.cohesive` — Hillerborg's fictitious (cohesive) crack in a notched three-point-bending
  beam: a dolfinx plane-stress FE model solved under CMOD control, and the Olesen / Ulfkjaer cracked-hinge model;
  softening laws (linear, Petersson bilinear, tabulated σ(w)); LEFM handbook formulas (Tada) for the checks.
"""
from csl_fem.reference.cohesive import (  # noqa: F401
    CohesiveCurve,
    SofteningLaw,
    cracked_hinge_curve,
    lefm_peak_load,
    notched_beam_curve,
    notched_beam_elastic,
    plastic_limit_load,
    tada_cmod_compliance,
    tada_k_geometry_factor,
)

__all__ = [
    "CohesiveCurve", "SofteningLaw", "cracked_hinge_curve", "lefm_peak_load", "notched_beam_curve",
    "notched_beam_elastic", "plastic_limit_load", "tada_cmod_compliance", "tada_k_geometry_factor",
]
