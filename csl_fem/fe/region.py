"""Elastic FE regions coupled to the CSL lattice: description, mesh input, P1 elasticity, assembly.

Units: N, mm, s, tonne — E in MPa (N/mm²), density in tonne/mm³ (steel 7.85e-9, concrete 2.4e-9),
forces in N, displacements in mm, masses in tonne.

* :class:`ElasticRegionSpec` — a frozen description (mesh file or gmsh builder, E, ν, ρ, the names of the
  physical groups forming the condensation sets of eqs. (21)–(27): set 1 = ``kinematic_groups``,
  set 3 = ``interface_groups``).
* :class:`FERegion` — the region read into dolfinx (serial or MPI-distributed), its P1 vector space,
  the linear-elasticity stiffness ``K`` assembled into a PETSc matrix **without** Dirichlet BCs (the
  partition of :mod:`csl_fem.fe.condensation` handles the BCs), the node sets of the physical groups
  and the lumped nodal masses.

Node numbering.  Every mesh node has an *input index* ``i``: its rank among the gmsh node tags of the
nodes used by tetrahedra (``gmsh_tags[i]`` is the gmsh tag; ordering by input index == ordering by
gmsh tag).  It does not depend on the number of MPI ranks.  The *canonical DOF* of node i, component
c (0 = x, 1 = y, 2 = z) is ``3 i + c``.  The PETSc (dolfinx) DOF numbering depends on the partition
and is mapped through :attr:`FERegion.petsc_block`.
"""
from __future__ import annotations

import dataclasses
import os
import typing

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

import ufl

from csl_fem import compat

__all__ = ["ElasticRegionSpec", "FERegion", "STEEL", "lame_parameters"]

#: typical structural steel (E [MPa], ν [-], density [tonne/mm³])
STEEL = {"E": 2.0e5, "nu": 0.3, "density": 7.85e-9}


def lame_parameters(E: float, nu: float) -> typing.Tuple[float, float]:
    """(μ, λ) [MPa] of an isotropic material with Young's modulus E [MPa] and Poisson ratio ν."""
    mu = E / (2.0 * (1.0 + nu))
    lmbda = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    return mu, lmbda


@dataclasses.dataclass(frozen=True)
class ElasticRegionSpec:
    """Frozen description of a linear-elastic FE region.

    Attributes:
        name: label used in messages.
        mesh: path of a gmsh ``.msh`` file, or a gmsh builder callable (e.g.
            :func:`csl_fem.fe.gmsh_builders.build_steel_beam`) called as ``mesh(**builder_kwargs)`` inside a
            gmsh session on rank 0; it must add a model and generate its 3-D mesh.
        E: Young's modulus [MPa].
        nu: Poisson's ratio [-].
        density: mass density [tonne/mm³] (0 → no mass).
        interface_groups: physical groups whose nodes form set 3 (all 3 components), in this order
            (group-major ordering of the interface nodes).
        kinematic_groups: physical groups whose nodes form set 1 (kinematic BCs); may be empty.
        kinematic_components: components (0=x, 1=y, 2=z) of the set-1 nodes that are prescribed; the
            other components of those nodes belong to set 2 (free, condensed out).  Either one tuple for all
            kinematic groups, e.g. ``(2,)``, or per group, a mapping ``{group: components}`` (stored as a tuple of
            ``(group, components)`` pairs in the order of ``kinematic_groups``): e.g. ``{"top": (1, 2),
            "left": (0, 1, 2)}``.  A node in several kinematic groups prescribes the union of their components.
        builder_kwargs: keyword arguments of the builder, as a tuple of (name, value) pairs or a dict.
        kinematic_overlap: what to do with a node that belongs to a kinematic group and to an interface group
            (e.g. the edge a loaded side face shares with the interface face): ``"error"`` (default, raise) or
            ``"interface"`` (the node stays in set 3 and follows the lattice; it leaves set 1).
    """

    name: str
    mesh: typing.Union[str, os.PathLike, typing.Callable[..., typing.Any]]
    E: float
    nu: float
    density: float = 0.0
    interface_groups: typing.Tuple[str, ...] = ("interface",)
    kinematic_groups: typing.Tuple[str, ...] = ()
    kinematic_components: typing.Tuple[int, ...] = (0, 1, 2)
    builder_kwargs: typing.Tuple[typing.Tuple[str, typing.Any], ...] = ()
    kinematic_overlap: str = "error"

    def __post_init__(self):
        def tup(v):
            return (v,) if isinstance(v, str) else tuple(v)
        object.__setattr__(self, "interface_groups", tup(self.interface_groups))
        object.__setattr__(self, "kinematic_groups", tup(self.kinematic_groups))
        kc = self.kinematic_components
        if isinstance(kc, dict) or (len(kc) and not np.isscalar(kc[0]) and not isinstance(kc[0], (int, np.integer))):
            pairs = dict(kc)
            unknown = [g for g in pairs if g not in self.kinematic_groups]
            missing = [g for g in self.kinematic_groups if g not in pairs]
            if unknown or missing:
                raise ValueError(f"{self.name}: per-group kinematic_components must name every kinematic group "
                                 f"{list(self.kinematic_groups)} once (missing {missing}, unknown {unknown})")
            kc = tuple((str(g), tuple(int(c) for c in (pairs[g] if np.ndim(pairs[g]) else (pairs[g],))))
                       for g in self.kinematic_groups)
        else:
            kc = tuple(int(c) for c in kc)
        object.__setattr__(self, "kinematic_components", kc)
        bk = self.builder_kwargs
        if isinstance(bk, dict):
            bk = tuple(sorted(bk.items()))
        object.__setattr__(self, "builder_kwargs", tuple((str(k), v) for k, v in bk))
        if not (self.E > 0):
            raise ValueError(f"{self.name}: E must be > 0 [MPa], got {self.E}")
        if not (-1.0 < self.nu < 0.5):
            raise ValueError(f"{self.name}: nu must lie in (-1, 0.5), got {self.nu}")
        if self.density < 0:
            raise ValueError(f"{self.name}: density must be >= 0 [tonne/mm^3]")
        if self.kinematic_overlap not in ("error", "interface"):
            raise ValueError(f"{self.name}: kinematic_overlap = {self.kinematic_overlap!r} is invalid: use 'error' or "
                             "'interface'")
        if not self.interface_groups:
            raise ValueError(f"{self.name}: at least one interface group (set 3) is required")
        for g, comps in (self.kinematic_components if self.per_group_components else (("all", self.kinematic_components),)):
            if not comps or len(set(comps)) != len(comps) or not set(comps) <= {0, 1, 2}:
                raise ValueError(f"{self.name}: kinematic_components must be distinct values of 0, 1, 2 (group {g!r}: "
                                 f"{comps})")
        if not isinstance(self.mesh, (str, os.PathLike)) and not callable(self.mesh):
            raise TypeError(f"{self.name}: mesh must be a .msh path or a gmsh builder callable")


    @property
    def per_group_components(self) -> bool:
        """True when ``kinematic_components`` is given per kinematic group."""
        kc = self.kinematic_components
        return bool(kc) and isinstance(kc[0], tuple)

    def components_of(self, group: str) -> typing.Tuple[int, ...]:
        """The prescribed components (0, 1, 2) of kinematic group ``group``."""
        if group not in self.kinematic_groups:
            raise KeyError(f"{self.name}: {group!r} is not a kinematic group; they are {list(self.kinematic_groups)}")
        if self.per_group_components:
            return dict(self.kinematic_components)[group]
        return self.kinematic_components


def _read_on_root(spec: ElasticRegionSpec):
    """On the calling rank: run the builder / read the file; return (tags, x, cells, groups)."""
    with compat.gmsh_session() as g:
        if isinstance(spec.mesh, (str, os.PathLike)):
            path = os.fspath(spec.mesh)
            if not os.path.exists(path):
                raise FileNotFoundError(f"{spec.name}: mesh file {path!r} not found")
            g.open(path)
        else:
            spec.mesh(**dict(spec.builder_kwargs))
        tags, x, cells = compat.gmsh_tet_mesh_arrays(g)
        groups = {}
        facets = {}
        for dim, ptag in g.model.getPhysicalGroups():
            name = g.model.getPhysicalName(dim, ptag) or f"{dim}:{ptag}"
            ntags, _ = g.model.mesh.getNodesForPhysicalGroup(dim, ptag)
            ntags = np.unique(np.asarray(ntags, dtype=np.int64))
            pos = np.searchsorted(tags, ntags)
            ok = (pos < len(tags)) & (tags[np.minimum(pos, len(tags) - 1)] == ntags)
            idx = pos[ok]
            if name in groups:
                idx = np.union1d(groups[name], idx)
            groups[name] = idx.astype(np.int64)
            if dim == 2:   # the surface triangles of the group (linear, gmsh type 2), as input indices
                tri = []
                for ent in g.model.getEntitiesForPhysicalGroup(dim, ptag):
                    etypes, _, enodes = g.model.mesh.getElements(2, int(ent))
                    tri += [np.asarray(en, dtype=np.int64).reshape(-1, 3) for et, en in zip(etypes, enodes)
                            if int(et) == 2]
                if tri:
                    T = np.concatenate(tri)
                    pos = np.searchsorted(tags, T)
                    ok = np.all((pos < len(tags)) & (tags[np.minimum(pos, len(tags) - 1)] == T), axis=1)
                    T = pos[ok]
                    facets[name] = np.concatenate([facets[name], T]) if name in facets else T
        g.model.remove()
    return tags, x, cells, groups, facets


class FERegion:
    """A linear-elastic region read into dolfinx (P1 tetrahedra), serial or MPI-distributed.

    Construction is collective over ``comm``.  The mesh is read / built on rank 0 and distributed by
    dolfinx.  Attributes identical on all ranks: ``spec``, ``n_nodes``, ``x`` (n_nodes, 3) node
    coordinates [mm] by input index, ``gmsh_tags`` (n_nodes,), ``groups`` {name: sorted input indices},
    ``group_facets`` {surface group name: (m, 3) input indices of its mesh triangles},
    ``petsc_block`` (n_nodes,) global PETSc block (node) index of each input index, ``block_ranges``
    (size+1,) ownership ranges of PETSc blocks per rank.
    """

    def __init__(self, spec: ElasticRegionSpec, comm: MPI.Comm = MPI.COMM_WORLD):
        self.spec = spec
        self.comm = comm
        if comm.rank == 0:
            tags, x, cells, groups, facets = _read_on_root(spec)
        else:
            tags, x, cells, groups, facets = None, None, np.empty((0, 4), np.int64), None, None
        tags, x, groups, facets = comm.bcast((tags, x, groups, facets), root=0)
        self.gmsh_tags = tags
        self.x = x
        self.groups = groups
        #: {surface group name: (m, 3) input indices of its triangles} (the P1 trace of the region on that surface)
        self.group_facets = facets
        self.n_nodes = int(len(tags))
        self.mesh = compat.create_tet_mesh(comm, cells, x if comm.rank == 0 else np.empty((0, 3)))
        self.V = compat.vector_p1_space(self.mesh)
        imap = self.V.dofmap.index_map
        if self.V.dofmap.index_map_bs != 3:
            raise RuntimeError("expected a blocked P1 vector space with block size 3")
        n_own = imap.size_local
        n_loc = n_own + imap.num_ghosts
        r0 = imap.local_range[0]
        cd = compat.cell_dofs_array(self.V)
        gd = compat.geometry_dofmap_array(self.mesh)
        dof2geom = np.full(n_loc, -1, dtype=np.int64)
        dof2geom[cd.ravel()] = gd.ravel()
        if np.any(dof2geom < 0):
            raise RuntimeError("a P1 dof is not attached to a geometry node")
        inp = compat.input_global_indices(self.mesh)[dof2geom]
        self._local_input = inp  # input index of each local block (owned then ghosts)
        self._n_own = n_own
        pairs = comm.allgather((inp[:n_own], np.arange(r0, r0 + n_own, dtype=np.int64)))
        pb = np.full(self.n_nodes, -1, dtype=np.int64)
        for ii, bb in pairs:
            pb[ii] = bb
        if np.any(pb < 0):
            raise RuntimeError("some mesh nodes are owned by no rank")
        self.petsc_block = pb
        self.block_ranges = np.cumsum([0] + comm.allgather(n_own)).astype(np.int64)
        self._K = None
        self._lumped = None
        mu, lmbda = lame_parameters(spec.E, spec.nu)
        self._mu = compat.constant(self.mesh, mu)
        self._lmbda = compat.constant(self.mesh, lmbda)
        self._rho = compat.constant(self.mesh, spec.density)

    # ------------------------------------------------------------------------------------ properties
    @property
    def n_dofs(self) -> int:
        """Total number of DOFs (3 per node)."""
        return 3 * self.n_nodes

    def group_nodes(self, name: str) -> np.ndarray:
        """Sorted input indices of the nodes of physical group ``name``."""
        try:
            return self.groups[name]
        except KeyError:
            raise KeyError(f"{self.spec.name}: no physical group {name!r}; available: {sorted(self.groups)}")

    def petsc_dofs(self, nodes: np.ndarray, components: typing.Sequence[int] = (0, 1, 2)) -> np.ndarray:
        """Global PETSc DOF indices of ``nodes`` (input indices) × ``components``, node-major."""
        nodes = np.asarray(nodes, dtype=np.int64)
        comps = np.asarray(components, dtype=np.int64)
        return (3 * self.petsc_block[nodes][:, None] + comps[None, :]).ravel()

    # --------------------------------------------------------------------------------------- physics
    def strain(self, u):
        """Small strain ε(u) = sym ∇u [-]."""
        return ufl.sym(ufl.grad(u))

    def stress(self, u):
        """Cauchy stress σ = 2μ ε + λ tr(ε) I [MPa]."""
        eps = self.strain(u)
        return 2.0 * self._mu * eps + self._lmbda * ufl.tr(eps) * ufl.Identity(3)

    def stiffness_form(self):
        """Compiled bilinear form a(u, v) = ∫ σ(u) : ε(v) dx [N/mm per mm of displacement]."""
        u, v = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
        return compat.form(ufl.inner(self.stress(u), self.strain(v)) * ufl.dx)

    def stiffness_matrix(self) -> PETSc.Mat:
        """The assembled stiffness K [N/mm] (PETSc numbering, no Dirichlet BCs); cached."""
        if self._K is None:
            self._K = compat.assemble_matrix(self.stiffness_form())
        return self._K

    def lumped_mass(self) -> np.ndarray:
        """Row-sum lumped nodal masses m_i = ∫ ρ φ_i dx [tonne], (n_nodes,) by input index, all ranks."""
        if self._lumped is None:
            v = ufl.TestFunction(self.V)
            one = ufl.as_vector((1.0, 0.0, 0.0))
            b = compat.assemble_vector(compat.form(self._rho * ufl.inner(one, v) * ufl.dx))
            self._lumped = self.owned_vector_to_nodal(b.getArray())[:, 0].copy()
            b.destroy()
        return self._lumped

    def total_mass(self) -> float:
        """Total mass ρ V [tonne]."""
        return float(np.sum(self.lumped_mass()))

    # -------------------------------------------------------------------------------------- mappings
    def owned_vector_to_nodal(self, owned: np.ndarray) -> np.ndarray:
        """(n_nodes, 3) array by input index from this rank's owned PETSc vector entries (collective)."""
        owned = np.asarray(owned).reshape(-1, 3)
        if owned.shape[0] != self._n_own:
            raise ValueError("expected the owned part of a vector of this region's P1 space")
        parts = self.comm.allgather((self._local_input[:self._n_own], owned))
        out = np.zeros((self.n_nodes, 3))
        for ii, vv in parts:
            out[ii] = vv
        return out

    def local_block_input_indices(self) -> np.ndarray:
        """Input index of each local block dof of ``V`` (owned first, then ghosts)."""
        return self._local_input

    def stiffness_scipy(self):
        """K as a scipy CSR matrix in canonical DOF order (3 × input index + component); serial only.

        A test/diagnostic helper (dense Schur complements of small meshes)."""
        import scipy.sparse as sp
        if self.comm.size != 1:
            raise RuntimeError("stiffness_scipy() is serial only")
        K = self.stiffness_matrix()
        ai, aj, av = K.getValuesCSR()
        Kp = sp.csr_matrix((av, aj, ai), shape=K.getSize())
        perm = (3 * self.petsc_block[:, None] + np.arange(3)[None, :]).ravel()  # canonical → petsc
        return Kp[perm][:, perm].tocsr()

    def destroy(self) -> None:
        """Free the PETSc stiffness matrix."""
        if self._K is not None:
            self._K.destroy()
            self._K = None
