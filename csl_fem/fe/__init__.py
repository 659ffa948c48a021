"""Elastic finite-element regions coupled to the CSL lattice (paper Sect. 5, eqs. (18)–(27)).

Submodules (import them explicitly; only ``master_slave`` works without dolfinx):

* :mod:`csl_fem.fe.gmsh_builders` — gmsh builders (steel loading beam, elastic far-field block);
* :mod:`csl_fem.fe.region` — :class:`~csl_fem.fe.region.ElasticRegionSpec`, :class:`~csl_fem.fe.region.FERegion`;
* :mod:`csl_fem.fe.condensation` — :func:`~csl_fem.fe.condensation.condense`,
  :class:`~csl_fem.fe.condensation.CondensedOperator`;
* :mod:`csl_fem.fe.master_slave` — :func:`~csl_fem.fe.master_slave.build_ties` and the Numba kernels.

Units: N, mm, s, tonne (stress in MPa).  See ``docs/fe_coupling.md``.
"""
