"""Condensed elastic FE regions in the explicit lattice loop — paper Sect. 5, eqs. (18)–(27): the public façade.

Units: N, mm, s, tonne (stiffness N/mm, energy N·mm).

The code lives in modules split by job; this module re-exports their public names so that
``from csl_fem.fe.coupling import couple, CondensedFERegion, ...`` keeps working:

* :mod:`csl_fem.fe.ties` — :func:`couple` (condense, match the FE interface groups to the lattice faces, build the
  ties, pick the direction), :class:`InterfaceMismatchError`, :func:`reverse_ties`, :func:`planar_triangulation`,
  :func:`face_mean`, :func:`planar_nodal_weights`, :data:`AUTO_TIE_DENSITY`;
* :mod:`csl_fem.fe.providers` — the forward tie :class:`CondensedFERegion` (FE interface nodes follow lattice
  triangles) and the reverse tie :class:`LatticeSlaveFERegion` (lattice face nodes follow the FE triangles, the FE
  interface DOFs are DOFs of the loop), siblings of :class:`CondensedRegionProvider`;
* :mod:`csl_fem.fe.followers` — :class:`Follower` (set-1 DOFs following rigid lattice platens) and its kernels;
* :mod:`csl_fem.fe.assembly` — :func:`assemble_condensed` (several condensed parts glued into one operator);
* :mod:`csl_fem.lattice.matrices` — :func:`lattice_stiffness`, :func:`lattice_mass_matrix`, :func:`strut_B`;
* :mod:`csl_fem.solver.analysis` — :func:`coupled_static_solution`, :func:`coupled_omega_max`,
  :func:`frequency_range`, :func:`reduced_system`, :func:`coupled_stiffness`;
* :mod:`csl_fem.solver.provider` — the provider protocol :class:`ForceProvider` and :class:`StepContext`.

See docs/fe_coupling.md.
"""
from __future__ import annotations

from csl_fem.fe.assembly import assemble_condensed
from csl_fem.fe.followers import Follower
from csl_fem.fe.providers import CondensedFERegion, CondensedRegionProvider, LatticeSlaveFERegion
from csl_fem.fe.ties import (AUTO_TIE_DENSITY, InterfaceMismatchError, couple, face_mean, planar_nodal_weights,
                             planar_triangulation, reverse_ties)
from csl_fem.lattice.matrices import lattice_mass_matrix, lattice_stiffness, strut_B
from csl_fem.solver.analysis import (ReducedSystem, coupled_omega_max, coupled_static_solution, coupled_stiffness,
                                     frequency_range, is_reverse_tie, reduced_system)
from csl_fem.solver.provider import ForceProvider, StepContext

__all__ = ["CondensedFERegion", "Follower", "LatticeSlaveFERegion", "couple", "InterfaceMismatchError", "lattice_stiffness",
           "lattice_mass_matrix", "coupled_static_solution", "frequency_range", "coupled_omega_max", "face_mean",
           "planar_nodal_weights", "CondensedRegionProvider", "assemble_condensed", "AUTO_TIE_DENSITY", "reverse_ties",
           "planar_triangulation", "strut_B", "ReducedSystem", "coupled_stiffness", "reduced_system",
           "is_reverse_tie", "ForceProvider", "StepContext"]

# the names this module had before the split (private: kept for old callers only, use the public ones)
_strut_B = strut_B
_coupled_K = coupled_stiffness
_reduced_system = reduced_system
_is_reverse = is_reverse_tie
_planar_triangulation = planar_triangulation
_reverse_ties = reverse_ties
