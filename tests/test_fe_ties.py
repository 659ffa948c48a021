"""Face matching of csl_fem.fe.ties.couple: interface groups that share an edge.  Units: N, mm, s, tonne.

Scene: a 50 mm lattice cube x, y, z ∈ [0, 50] (seed 1) whose faces x1 and y1 face an L-shaped elastic FE region
([50, 100] × [0, 100] ∪ [0, 50] × [50, 100]) × [0, 50] wrapped around it — the re-entrant corner of an L-shaped
panel.  The FE region has two interface groups, "ix" (its face x = 50, y ≤ 50) and "iy" (its face y = 50, x ≤ 50),
which share the edge x = y = 50; a node of that edge belongs to "ix" only (``condense``: the first group), so "iy"
alone does not reach x = 50.  Issue 10 defect: ``couple(match="exact")`` refused this ("... do not cover the same
area").

Physics checked: every FE interface node is tied, a rigid translation gives no interface force, and the static
solution with the FE region pulled along x is in equilibrium through both groups (FE reaction = lattice support
force, to round-off), with either tie direction and with an operator that has lost its surface triangles.
"""
import dataclasses

import numpy as np
import pytest

from csl_fem.fe.coupling import InterfaceMismatchError, couple, coupled_static_solution, lattice_stiffness
from csl_fem.fe.gmsh_builders import finish, set_common_options, set_size_on, surfaces_in_box
from csl_fem.fe.region import ElasticRegionSpec

A = 50.0      # lattice cube edge [mm]


def build_l_region(a=A, lc=12.5, model_name="l_region"):
    """The L-shaped FE region around the lattice cube [0, a]³: groups "ix" (x = a, y ∈ [0, a]), "iy" (y = a,
    x ∈ [0, a]), "loaded" (x = 2a), volume "domain".  Units: mm."""
    import gmsh as g
    g.model.add(model_name)
    set_common_options(lc, 0.2 * lc)
    occ = g.model.occ
    b1 = occ.addBox(a, 0.0, 0.0, a, 2 * a, a)
    b2 = occ.addBox(0.0, a, 0.0, a, a, a)
    occ.fuse([(3, b1)], [(3, b2)])
    occ.synchronize()
    eps = 1e-6 * a
    vols = [t for (d, t) in g.model.getEntities(3)]
    ix = surfaces_in_box((a, 0.0, 0.0), (a, a, a), eps)
    iy = surfaces_in_box((0.0, a, 0.0), (a, a, a), eps)
    ld = surfaces_in_box((2 * a, 0.0, 0.0), (2 * a, 2 * a, a), eps)
    if len(vols) != 1 or len(ix) != 1 or len(iy) != 1 or len(ld) != 1:
        raise RuntimeError(f"unexpected OCC result: volumes {vols}, ix {ix}, iy {iy}, loaded {ld}")
    g.model.mesh.setSize(g.model.getEntities(0), lc)
    set_size_on([(2, ix[0]), (2, iy[0])], lc)
    groups = {"domain": (3, g.model.addPhysicalGroup(3, vols)), "ix": (2, g.model.addPhysicalGroup(2, ix)),
              "iy": (2, g.model.addPhysicalGroup(2, iy)), "loaded": (2, g.model.addPhysicalGroup(2, ld))}
    for name, (d, t) in groups.items():
        g.model.setPhysicalName(d, t, name)
    return finish(groups)


FMAP = {"ix": "interface_x1", "iy": "interface_y1"}


@pytest.fixture(scope="module")
def corner():
    """Lattice cube with interfaces x1, y1; the condensed L region (E = 30 GPa, ν = 0.2, lc = 12.5 mm)."""
    from csl_fem.geometry.mesostructure import GenerationOptions, generate
    from csl_fem.geometry.shapes import Box, SubRegion
    from csl_fem.lattice.model import build_model
    meso = generate(SubRegion(Box((A, A, A)), interfaces=("x1", "y1")), None, GenerationOptions(seed=1))
    model = build_model(meso)
    spec = ElasticRegionSpec("L region", build_l_region, E=30000.0, nu=0.2, density=2.4e-9,
                             interface_groups=("ix", "iy"), kinematic_groups=("loaded",), kinematic_components=(0,))
    op = couple(model, spec, FMAP, name="L", tie="fe_slaves", match="contained").op
    return meso, model, op


def test_shared_edge_nodes_belong_to_the_first_group(corner):
    """The premise: the edge x = y = 50 has FE nodes, all in group "ix"; "iy"'s own nodes stop short of x = 50."""
    _, _, op = corner
    Y = op.interface_coords
    edge = (np.abs(Y[:, 0] - A) < 1e-9) & (np.abs(Y[:, 1] - A) < 1e-9)
    assert edge.sum() >= 3
    assert np.all(op.interface_group[edge] == 0)
    assert Y[op.interface_group == 1, 0].max() < A - 1.0


@pytest.mark.parametrize("tie", ["fe_slaves", "lattice_slaves"])
@pytest.mark.parametrize("triangles", [True, False])
def test_exact_match_with_a_shared_edge(corner, tie, triangles):
    """couple(match="exact") accepts the two groups (was: InterfaceMismatchError "… do not cover the same area"),
    ties every FE interface node (forward) or every lattice face node (reverse), a rigid translation gives no
    interface force, and the static solution pulled along x is in equilibrium through both faces."""
    meso, model, op = corner
    if not triangles:   # an operator without its surface triangles (assembled, older npz): planar fallback
        op = dataclasses.replace(op, interface_triangles=None, interface_triangle_group=None)
    delta = 1e-4
    pv = couple(model, op, FMAP, name="L", kinematic_history=delta, axis=0, match="exact", tie=tie)
    assert pv.tie == tie
    face_nodes = np.unique(np.concatenate([meso.boundary_tris[meso.boundary_tag == meso.face_names.index(f)]
                                           for f in FMAP.values()]))
    if tie == "fe_slaves":
        assert pv.ties.n_slaves == op.n3 // 3
        # rigid translation of the lattice and of set 1 (u_x of the far face): U_3 = the same translation through
        # both groups' ties, and no interface force
        U = np.zeros((model.n_nodes, 6))
        U[:, :3] = (1e-3, -2e-3, 3e-3)
        U3 = pv.ties.phi() @ U[:, :3]
        np.testing.assert_allclose(U3, np.broadcast_to(U[0, :3], U3.shape), rtol=0, atol=1e-15)
        P3 = op.interface_forces(np.full(op.n1, 1e-3), U3)
        assert np.abs(P3).max() < 1e-9 * np.abs(op.A33).sum(axis=1).max() * 3e-3
    else:
        assert np.array_equal(np.sort(pv.slave_nodes), face_nodes)
    # static: lattice face x0 held (its nodes off the y1 face: a slave cannot be held), FE far face pulled along x
    n0 = np.setdiff1d(meso.nodes_on("x0"), face_nodes)
    fixed = np.concatenate([6 * n0, 6 * n0 + 1, 6 * n0 + 2])
    U, (ufe,) = coupled_static_solution(model, [pv], fixed, return_fe=True)
    FL = (lattice_stiffness(model) @ U.ravel()).reshape(-1, 6)
    N_lat = -FL[n0, 0].sum()                                       # the held lattice nodes' support force along x
    pv.forces(U, 0.0)
    R = pv.reaction()
    assert N_lat > 0 and R == pytest.approx(N_lat, rel=1e-8)
    # both groups carry load
    rec = pv.record()
    assert abs(rec["L_ix_P3_x"]) > 0.05 * N_lat and abs(rec["L_iy_P3_x"]) > 0.01 * N_lat


def test_exact_match_still_refuses_a_partial_face(corner):
    """The shared-edge allowance does not hide a real mismatch: group "iy" squeezed to x ∈ [0, 25] mm (an operator
    without surface triangles, so only its nodes tell) covers half of its face; the edge nodes of "ix", 25 mm
    away, do not count for it."""
    meso, model, op = corner
    Y = op.interface_coords.copy()
    iy = op.interface_group == 1
    Y[iy, 0] *= 0.5
    bad = dataclasses.replace(op, interface_coords=Y, interface_triangles=None, interface_triangle_group=None)
    couple(model, bad, FMAP, name="L", match="contained", tie="fe_slaves")       # it does lie on the face
    with pytest.raises(InterfaceMismatchError, match="group 'iy'.*do not cover the same area"):
        couple(model, bad, FMAP, name="L", match="exact", tie="fe_slaves")
