"""Version shims for dolfinx / petsc4py / gmsh.  EVERY version difference of the FE stack lives here.

csl-fem runs on two stacks:

* Debian 12: dolfinx 0.5.2, petsc4py 3.18, gmsh 4.8  (tested on this machine);
* Debian 13: dolfinx 0.9,   petsc4py 3.22+, gmsh 4.13 (branches written from the 0.9 documentation,
  marked ``# dolfinx >= 0.7`` below; plausible, not tested here).

The rest of csl-fem (``csl_fem.fe.*``) calls only the functions of this module for anything whose
spelling differs between those versions:

=====================================  ===============================  =================================
what                                   dolfinx 0.5.2                    dolfinx 0.9
=====================================  ===============================  =================================
mesh from (cells, x) arrays            ``create_mesh(comm, cells, x,    ``create_mesh(comm, cells, x, e)``
                                       ufl.Mesh(ufl.VectorElement))``   ``e = ufl.Mesh(basix.ufl.element(
                                                                        ..., shape=(3,)))``
P1 vector space                        ``VectorFunctionSpace(m, ("Lagr  ``functionspace(m, ("Lagrange", 1,
                                       ange", 1))``                     (3,)))``
cell→dof / cell→geometry-node maps     ``AdjacencyList.array``          2-D numpy arrays
PETSc vector of a Function             ``u.vector``                     ``u.x.petsc_vec``
scalar type                            ``PETSc.ScalarType``             ``dolfinx.default_scalar_type``
reading .msh                           ``io.gmshio.read_from_msh`` is   ``io.gmshio.read_from_msh`` works
                                       broken in 0.5.2 (returns an      (returns a named tuple in 0.10)
                                       undefined name) → not used
MUMPS Schur complement                 ``Mat.factorSetSchurIS`` absent  may exist; not used (same path
                                       in petsc4py 3.18 → LU of K_22    on both stacks for identical
                                       + ``Mat.matSolve`` on a dense    results)
                                       RHS block
``gmsh.initialize``                    no ``interruptible`` keyword     ``interruptible=False`` accepted
=====================================  ===============================  =================================

Same on both stacks but easy to get wrong: petsc4py's ``Mat.convert(type)`` converts *in place* (its
``out`` defaults to ``self``); ``MatCreateSubMatrix`` on MPIAIJ needs each rank's index set sorted.

We deliberately do **not** use ``dolfinx.io.gmshio`` at all: :func:`mesh_from_gmsh_model` extracts the
tetrahedra and node coordinates from the gmsh API itself (identical in gmsh 4.8 and 4.13) and calls
:func:`create_tet_mesh`; physical groups are turned into node sets by ``csl_fem.fe.region`` (so point,
line and surface groups all work, and a face may belong to several groups).

Units: none here (pure plumbing); csl-fem uses N, mm, s, tonne throughout (stress in MPa).
"""
from __future__ import annotations

import contextlib
import typing

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx
import dolfinx.fem
import dolfinx.fem.petsc
import dolfinx.mesh
import ufl

__all__ = [
    "DOLFINX_VERSION", "NEW_API", "scalar_type", "create_tet_mesh", "vector_p1_space", "cell_dofs_array",
    "geometry_dofmap_array", "input_global_indices", "form", "constant", "assemble_matrix",
    "assemble_vector", "create_petsc_vector", "petsc_vector_of", "locate_dofs_geometrical",
    "dirichletbc", "solve_linear_dirichlet", "mumps_factor", "mumps_infog", "mat_mat_solve", "has_schur_is",
    "gmsh_session", "gmsh_tet_mesh_arrays", "mesh_from_gmsh_model", "versions",
]


def _version_tuple(v: str) -> typing.Tuple[int, ...]:
    out = []
    for part in v.split(".")[:3]:
        digits = "".join(ch for ch in part if ch.isdigit())
        out.append(int(digits) if digits else 0)
    return tuple(out)


DOLFINX_VERSION = _version_tuple(dolfinx.__version__)
#: True for dolfinx >= 0.7 (the functionspace / basix.ufl / 2-D dofmap API of Debian 13's 0.9)
NEW_API = DOLFINX_VERSION >= (0, 7, 0)


def versions() -> dict:
    """Versions of the FE stack in use (for logs and reports)."""
    import petsc4py
    try:
        import gmsh
        gv = gmsh.__version__
    except Exception:  # pragma: no cover - gmsh missing
        gv = None
    return {"dolfinx": dolfinx.__version__, "petsc4py": petsc4py.__version__, "gmsh": gv,
            "numpy": np.__version__, "mpi_size": MPI.COMM_WORLD.size}


def scalar_type():
    """PETSc/dolfinx scalar type (float64 on both supported stacks)."""
    if NEW_API:  # dolfinx >= 0.7
        return dolfinx.default_scalar_type
    return PETSc.ScalarType


# ----------------------------------------------------------------------------------------------- mesh
def create_tet_mesh(comm: MPI.Comm, cells: np.ndarray, x: np.ndarray):
    """Distributed linear-tetrahedron mesh from global arrays given on (typically) one rank.

    Args:
        comm: communicator.
        cells: (nc, 4) int64 node indices (rows of ``x``) of the tetrahedra; empty (0, 4) on other ranks.
        x: (nn, 3) float64 node coordinates [mm]; empty (0, 3) on other ranks.

    The row index of ``x`` is the node's *input index*; it is recovered on every rank through
    :func:`input_global_indices` (used for a rank-count-independent DOF ordering).
    Gmsh's node order of a 4-node tetrahedron is DOLFINx's, so no permutation is applied.
    """
    cells = np.ascontiguousarray(cells, dtype=np.int64).reshape(-1, 4)
    x = np.ascontiguousarray(x, dtype=np.float64).reshape(-1, 3)
    if NEW_API:  # dolfinx >= 0.7: coordinate element from basix.ufl
        import basix.ufl
        e = ufl.Mesh(basix.ufl.element("Lagrange", "tetrahedron", 1, shape=(3,)))
        # keyword arguments: 0.9 is (comm, cells, x, e), 0.10 reorders to (comm, cells, e, x)
        return dolfinx.mesh.create_mesh(comm, cells=cells, x=x, e=e)
    domain = ufl.Mesh(ufl.VectorElement("Lagrange", ufl.tetrahedron, 1))
    return dolfinx.mesh.create_mesh(comm, cells, x, domain)


def input_global_indices(mesh) -> np.ndarray:
    """Input index (row of the ``x`` passed to :func:`create_tet_mesh`) of each local geometry node."""
    geo = mesh.geometry
    idx = getattr(geo, "input_global_indices", None)
    if idx is None:  # dolfinx >= 0.7 wrapper without the property: use the C++ object
        idx = geo._cpp_object.input_global_indices
    return np.asarray(idx, dtype=np.int64)


def geometry_dofmap_array(mesh) -> np.ndarray:
    """(n_local_cells, 4) local geometry node indices of each cell."""
    dm = mesh.geometry.dofmap
    if hasattr(dm, "array"):  # dolfinx 0.5/0.6: AdjacencyList
        return np.asarray(dm.array, dtype=np.int32).reshape(-1, 4)
    return np.asarray(dm, dtype=np.int32).reshape(-1, 4)  # dolfinx >= 0.7: 2-D array


# ------------------------------------------------------------------------------------ function spaces
def vector_p1_space(mesh):
    """Continuous P1 vector function space (3 components) on ``mesh``."""
    if NEW_API:  # dolfinx >= 0.7
        return dolfinx.fem.functionspace(mesh, ("Lagrange", 1, (mesh.geometry.dim,)))
    return dolfinx.fem.VectorFunctionSpace(mesh, ("Lagrange", 1))


def cell_dofs_array(V) -> np.ndarray:
    """(n_local_cells, 4) local *block* (node) indices of the dofs of each cell of a P1 space."""
    lst = V.dofmap.list
    if hasattr(lst, "array"):  # dolfinx 0.5/0.6: AdjacencyList
        return np.asarray(lst.array, dtype=np.int32).reshape(-1, 4)
    return np.asarray(lst, dtype=np.int32).reshape(-1, 4)  # dolfinx >= 0.7


def locate_dofs_geometrical(V, marker) -> np.ndarray:
    """Block (node) dofs of ``V`` whose node satisfies ``marker(x) -> bool array`` (x of shape (3, n))."""
    return np.asarray(dolfinx.fem.locate_dofs_geometrical(V, marker), dtype=np.int32)


# ------------------------------------------------------------------------------------ forms, assembly
def form(ufl_form):
    """Compile a UFL form (``dolfinx.fem.form``, same spelling in 0.5.2 and 0.9)."""
    return dolfinx.fem.form(ufl_form)


def constant(mesh, value):
    """A dolfinx Constant, scalar or array-valued (keeps the JIT cache independent of the values)."""
    v = np.asarray(value, dtype=scalar_type())
    return dolfinx.fem.Constant(mesh, v if v.ndim else scalar_type()(v))


def assemble_matrix(a, bcs=()) -> PETSc.Mat:
    """Assembled (``assemble()``-d) PETSc matrix of bilinear form ``a``; ``bcs`` eliminated if given."""
    A = dolfinx.fem.petsc.assemble_matrix(a, bcs=list(bcs))
    A.assemble()
    return A


def create_petsc_vector(L) -> PETSc.Vec:
    """PETSc vector compatible with linear form ``L`` (with ghosts)."""
    return dolfinx.fem.petsc.create_vector(L)


def assemble_vector(L) -> PETSc.Vec:
    """Assembled PETSc vector of linear form ``L`` with ghost contributions accumulated."""
    b = dolfinx.fem.petsc.assemble_vector(L)
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    return b


def petsc_vector_of(u) -> PETSc.Vec:
    """The PETSc vector wrapping a dolfinx Function's dof values."""
    if NEW_API:  # dolfinx >= 0.7
        return u.x.petsc_vec
    return u.vector


def dirichletbc(value_function, block_dofs):
    """Dirichlet BC: the dofs of the nodes ``block_dofs`` take the values of ``value_function``."""
    return dolfinx.fem.dirichletbc(value_function, np.asarray(block_dofs, dtype=np.int32))


def solve_linear_dirichlet(a, L, bcs, V):
    """Solve ``a(u, v) = L(v)`` with Dirichlet ``bcs`` by MUMPS LU; returns the dolfinx Function ``u``.

    Uses the lifting path (``apply_lifting`` + ``set_bc``), whose spelling is the same in 0.5.2 and 0.9.
    """
    A = assemble_matrix(a, bcs=bcs)
    b = create_petsc_vector(L)
    with b.localForm() as loc:
        loc.set(0.0)
    dolfinx.fem.petsc.assemble_vector(b, L)
    dolfinx.fem.petsc.apply_lifting(b, [a], bcs=[list(bcs)])
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    dolfinx.fem.petsc.set_bc(b, list(bcs))
    u = dolfinx.fem.Function(V)
    ksp = PETSc.KSP().create(V.mesh.comm)
    ksp.setOperators(A)
    ksp.setType("preonly")
    pc = ksp.getPC()
    pc.setType("lu")
    pc.setFactorSolverType("mumps")
    ksp.solve(b, petsc_vector_of(u))
    u.x.scatter_forward()
    ksp.destroy()
    A.destroy()
    b.destroy()
    return u


# ---------------------------------------------------------------------------------- PETSc factor/solve
def has_schur_is() -> bool:
    """Whether petsc4py exposes ``Mat.factorSetSchurIS`` (absent in 3.18; not used by csl-fem)."""
    return hasattr(PETSc.Mat, "factorSetSchurIS")


def mumps_factor(K22: PETSc.Mat, kind: str = "lu", icntl: typing.Optional[dict] = None):
    """MUMPS factorisation of ``K22``; returns ``(ksp, F)`` (keep ``ksp`` alive as long as ``F``).

    Args:
        K22: assembled square matrix (MPIAIJ / SEQAIJ).
        kind: ``"lu"`` (default, robust) or ``"cholesky"`` (SPD; half the factor memory).
        icntl: extra MUMPS ICNTL settings, e.g. ``{14: 80}`` (workspace relaxation, percent).

    Identical spelling in petsc4py 3.18 and 3.22.  ``Mat.factorSetSchurIS`` (a MUMPS-internal Schur
    complement) is absent in petsc4py 3.18, hence csl-fem computes the Schur complement with
    :func:`mat_mat_solve` on a dense right-hand side instead.
    """
    ksp = PETSc.KSP().create(K22.getComm())
    ksp.setOperators(K22)
    ksp.setType("preonly")
    pc = ksp.getPC()
    pc.setType("cholesky" if kind == "cholesky" else "lu")
    pc.setFactorSolverType("mumps")
    pc.setFactorSetUpSolverType()
    F = pc.getFactorMatrix()
    settings = {14: 50}
    settings.update(icntl or {})
    for k, v in settings.items():
        F.setMumpsIcntl(int(k), int(v))
    ksp.setUp()
    return ksp, pc.getFactorMatrix()


def mumps_infog(F: PETSc.Mat, i: int) -> typing.Optional[int]:
    """MUMPS INFOG(i) of a factor (None where unavailable)."""
    try:
        return int(F.getMumpsInfog(i))
    except Exception:  # pragma: no cover
        return None


def mat_mat_solve(F: PETSc.Mat, B: PETSc.Mat, X: PETSc.Mat) -> None:
    """X = K22⁻¹ B for a factored matrix ``F`` and dense (SEQDENSE/MPIDENSE) ``B``, ``X``."""
    F.matSolve(B, X)


# ------------------------------------------------------------------------------------------------ gmsh
@contextlib.contextmanager
def gmsh_session(verbosity: int = 0):
    """Context manager: initialise gmsh if needed (finalise only what it initialised).

    gmsh >= 4.9 accepts ``interruptible=False`` (no SIGINT handler: safe in threads and under MPI);
    gmsh 4.8 has no such keyword.  Meshing is single-threaded (``General.NumThreads = 1``) so that
    the mesh is deterministic.
    """
    import gmsh
    started = False
    is_init = getattr(gmsh, "isInitialized", None)
    already = bool(is_init()) if is_init is not None else bool(getattr(gmsh, "_csl_initialized", False))
    if not already:
        try:
            gmsh.initialize(interruptible=False)  # gmsh >= 4.9
        except TypeError:
            gmsh.initialize()  # gmsh 4.8
        gmsh._csl_initialized = True
        started = True
    try:
        gmsh.option.setNumber("General.Terminal", 1 if verbosity > 0 else 0)
        gmsh.option.setNumber("General.Verbosity", int(verbosity))
        gmsh.option.setNumber("General.NumThreads", 1)
        yield gmsh
    finally:
        if started:
            gmsh.finalize()
            gmsh._csl_initialized = False


def gmsh_tet_mesh_arrays(gmsh_module) -> typing.Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear tetrahedra of the current gmsh model.

    Returns:
        (tags, x, cells): ``tags`` (nn,) sorted gmsh node tags of the nodes used by tetrahedra,
        ``x`` (nn, 3) their coordinates [mm], ``cells`` (nc, 4) int64 rows into ``tags``/``x``.
    Raises ValueError when the model has no linear tetrahedra (element type 4).
    """
    g = gmsh_module
    etypes, _, enodes = g.model.mesh.getElements(3)
    conn = [np.asarray(n, dtype=np.int64) for t, n in zip(etypes, enodes) if int(t) == 4]
    others = [int(t) for t in etypes if int(t) != 4]
    if others:
        raise ValueError(f"only linear tetrahedra (gmsh type 4) are supported; found 3-D element types {others}")
    if not conn:
        raise ValueError("the gmsh model holds no tetrahedra: call gmsh.model.mesh.generate(3) first")
    conn = np.concatenate(conn).reshape(-1, 4)
    ntags, ncoord, _ = g.model.mesh.getNodes()
    ntags = np.asarray(ntags, dtype=np.int64)
    ncoord = np.asarray(ncoord, dtype=np.float64).reshape(-1, 3)
    used = np.unique(conn)
    order = np.argsort(ntags)
    pos = order[np.searchsorted(ntags, used, sorter=order)]
    x = ncoord[pos]
    cells = np.searchsorted(used, conn)
    return used, x, cells


def mesh_from_gmsh_model(comm: MPI.Comm, rank: int = 0):
    """Distributed dolfinx mesh from the current gmsh model living on ``rank``.

    Returns:
        (mesh, tags, x): the dolfinx mesh and, on ``rank`` only, the gmsh tags (nn,) and coordinates
        (nn, 3) of its nodes (None on the other ranks).  Input index i of the mesh ↔ gmsh tag tags[i].
    """
    if comm.rank == rank:
        import gmsh
        tags, x, cells = gmsh_tet_mesh_arrays(gmsh)
    else:
        tags, x, cells = None, np.empty((0, 3)), np.empty((0, 4), dtype=np.int64)
    mesh = create_tet_mesh(comm, cells if comm.rank == rank else np.empty((0, 4), np.int64),
                           x if comm.rank == rank else np.empty((0, 3)))
    return mesh, tags, (x if comm.rank == rank else None)
