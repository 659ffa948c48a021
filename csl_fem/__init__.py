"""csl-fem: the Confinement-Shear Lattice (CSL) model of Cusatis, Bažant & Cedolin (2005) coupled to elastic FEniCSx regions.

Units everywhere: N, mm, s, tonne (stress in MPa, density in tonne/mm³).

Data flows one way: geometry (sieve, placement, tessellation) → lattice (kinematics, constitutive law,
forces) → fe (elastic regions, condensation, master–slave) → solver (integrator, BCs, loading) → io.
"""
__version__ = "0.1.0"

from .threads import pin_blas as _pin_blas

_pin_blas()      # one BLAS thread in this process: results independent of the thread settings (csl_fem.threads)
