"""Condensed elastic FE regions as force providers of the explicit lattice loop (paper Sect. 5, eqs. (18)–(27)).

Units: N, mm, s, tonne.

Two tie directions, siblings of one base (:class:`~csl_fem.fe.providers.base.CondensedRegionProvider`, itself a
:class:`csl_fem.solver.provider.ForceProvider`):

* :class:`CondensedFERegion` (:mod:`~csl_fem.fe.providers.forward`, ``tie = "fe_slaves"``) — the FE interface
  nodes follow lattice surface triangles (eqs. (18)–(20)); the provider adds Φᵀ P_3 to the lattice masters;
* :class:`LatticeSlaveFERegion` (:mod:`~csl_fem.fe.providers.reverse`, ``tie = "lattice_slaves"``) — the lattice
  face nodes follow the FE surface triangles; the FE interface DOFs are DOFs of the loop with a lumped mass.

:func:`csl_fem.fe.ties.couple` builds either from a meso-structure and an FE region and picks the direction.
"""
from csl_fem.fe.providers.base import CondensedRegionProvider
from csl_fem.fe.providers.forward import CondensedFERegion
from csl_fem.fe.providers.reverse import LatticeSlaveFERegion

__all__ = ["CondensedRegionProvider", "CondensedFERegion", "LatticeSlaveFERegion"]
