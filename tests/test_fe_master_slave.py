"""Master–slave ties, paper eqs. (18)–(20).  Units: mm, N."""
import re

import numpy as np
import pytest
from scipy.spatial import Delaunay

from csl_fem.fe import master_slave as ms
from csl_fem.fe.master_slave import (build_ties, master_stiffness_bounds, point_triangle_distance,
                                     scatter_to_masters, slave_displacements)

BACKENDS = [True, False] if ms.HAVE_NUMBA else [False]


def planar_surface(rng, n=80, L=100.0):
    """Random lattice surface nodes on the square [0, L]² (z = 0), corners included; Delaunay triangles."""
    pts = np.vstack([[[0, 0], [L, 0], [0, L], [L, L]], rng.uniform(0, L, (n, 2))])
    X = np.column_stack([pts, np.zeros(len(pts))])
    return X, Delaunay(pts).simplices.astype(np.int64)


def wavy_surface(rng, nx=12, L=100.0, amp=4.0):
    """Non-planar surface: jittered grid, z = amp sin(x/15) cos(y/20) + noise."""
    g = np.linspace(0, L, nx)
    xx, yy = np.meshgrid(g, g)
    pts = np.column_stack([xx.ravel(), yy.ravel()])
    inner = (pts[:, 0] > 0) & (pts[:, 0] < L) & (pts[:, 1] > 0) & (pts[:, 1] < L)
    pts[inner] += rng.uniform(-0.3, 0.3, (inner.sum(), 2)) * (L / nx)
    z = amp * np.sin(pts[:, 0] / 15.0) * np.cos(pts[:, 1] / 20.0) + rng.uniform(-0.5, 0.5, len(pts))
    return np.column_stack([pts, z]), Delaunay(pts).simplices.astype(np.int64)


def points_on_triangles(rng, X, T, k):
    """k random points exactly on random triangles (random barycentric coordinates)."""
    tri = rng.integers(0, len(T), k)
    lam = rng.dirichlet([1.0, 1.0, 1.0], k)
    return np.einsum("ki,kij->kj", lam, X[T[tri]]), tri, lam


def affine(x, a, B):
    return a[None, :] + x @ B.T


@pytest.mark.parametrize("use_numba", BACKENDS)
def test_affine_field_reproduced_exactly_planar(use_numba):
    rng = np.random.default_rng(0)
    X, T = planar_surface(rng)
    Y = np.column_stack([rng.uniform(0, 100, (300, 2)), np.zeros(300)])
    Y = np.vstack([Y, [[0, 0, 0], [100, 100, 0], [50, 0, 0], [0, 37.5, 0]]])  # corners and borders
    ties = build_ties(X, T, Y)
    assert ties.n_slaves == len(Y) and np.all(ties.offsets == 3 * np.arange(len(Y) + 1))
    np.testing.assert_allclose(ties.phi().sum(axis=1).A1, 1.0, atol=1e-14)   # partition of unity
    assert ties.coeffs.min() >= -1e-6
    a, B = rng.standard_normal(3), rng.standard_normal((3, 3)) * 1e-2
    u = np.zeros((len(X), 6))
    u[:, :3] = affine(X, a, B)
    u[:, 3:] = rng.standard_normal((len(X), 3))   # rotations: not tied
    uS = slave_displacements(ties, u, use_numba=use_numba)
    np.testing.assert_allclose(uS, affine(Y, a, B), rtol=0, atol=1e-13 * np.abs(u).max() * 100)
    # the coordinates themselves are an affine field: slaves are reproduced
    np.testing.assert_allclose(slave_displacements(ties, X, use_numba=use_numba), Y, atol=1e-11)


@pytest.mark.parametrize("use_numba", BACKENDS)
def test_virtual_work_force_and_moment_preserved(use_numba):
    rng = np.random.default_rng(1)
    X, T = planar_surface(rng, n=200)
    Y = np.column_stack([rng.uniform(0, 100, (2000, 2)), np.zeros(2000)])  # many slaves per master
    ties = build_ties(X, T, Y)
    uM = rng.standard_normal((len(X), 3))
    PS = rng.standard_normal((len(Y), 3))
    PM = scatter_to_masters(ties, PS, np.zeros((len(X), 3)), use_numba=use_numba)
    uS = slave_displacements(ties, uM, use_numba=use_numba)
    w_m, w_s = np.sum(PM * uM), np.sum(PS * uS)
    assert w_m == pytest.approx(w_s, rel=1e-12, abs=1e-12 * np.abs(PS).sum())
    np.testing.assert_allclose(PM.sum(axis=0), PS.sum(axis=0), atol=1e-10)
    np.testing.assert_allclose(np.cross(X, PM).sum(axis=0), np.cross(Y, PS).sum(axis=0), atol=1e-8)
    # equals the sparse Φᵀ P_S, accumulates into an existing (n, 6) array, scale honoured
    P6 = np.ones((len(X), 6))
    scatter_to_masters(ties, PS, P6, scale=-2.0, use_numba=use_numba)
    np.testing.assert_allclose(P6[:, :3], 1.0 - 2.0 * (ties.phi().T @ PS), atol=1e-12)
    np.testing.assert_array_equal(P6[:, 3:], 1.0)


def test_numba_and_numpy_kernels_agree():
    if not ms.HAVE_NUMBA:
        pytest.skip("numba not installed")
    rng = np.random.default_rng(2)
    X, T = wavy_surface(rng)
    Y, _, _ = points_on_triangles(rng, X, T, 500)
    ties = build_ties(X, T, Y)
    u = rng.standard_normal((len(X), 3))
    P = rng.standard_normal((len(Y), 3))
    np.testing.assert_allclose(slave_displacements(ties, u), slave_displacements(ties, u, use_numba=False),
                               atol=1e-14)
    a = scatter_to_masters(ties, P, np.zeros((len(X), 3)))
    b = scatter_to_masters(ties, P, np.zeros((len(X), 3)), use_numba=False)
    np.testing.assert_allclose(a, b, atol=1e-13)


def test_slave_outside_surface_raises_with_index_and_distance():
    rng = np.random.default_rng(3)
    X, T = planar_surface(rng)
    Y = np.array([[10.0, 10.0, 0.0], [20.0, 30.0, 0.0], [50.0, 50.0, 0.0], [130.0, 50.0, 0.0]])
    with pytest.raises(ValueError) as ei:
        build_ties(X, T, Y)
    msg = str(ei.value)
    assert "slave 3" in msg and "130" in msg
    d = float(re.search(r"nearest triangle ([0-9.eE+-]+) mm", msg).group(1))
    assert d == pytest.approx(30.0, rel=1e-9)
    # out of plane by 0.2 mm: beyond the default tolerance, accepted with dist_tol = 0.25 mm
    Y2 = np.array([[10.0, 10.0, 0.0], [40.0, 60.0, 0.2]])
    with pytest.raises(ValueError, match=r"slave 1 .*nearest triangle 0\.2 mm"):
        build_ties(X, T, Y2)
    ties = build_ties(X, T, Y2, dist_tol=0.25)
    assert ties.distances[1] == pytest.approx(0.2)
    np.testing.assert_allclose(slave_displacements(ties, X)[1], [40.0, 60.0, 0.0], atol=1e-12)  # projection


def test_non_planar_perturbed_surface():
    rng = np.random.default_rng(4)
    X, T = wavy_surface(rng)
    Y, tri, lam = points_on_triangles(rng, X, T, 400)
    Y = np.vstack([Y, X[:20]])                     # slaves on lattice nodes (shared by many triangles)
    ties = build_ties(X, T, Y)
    np.testing.assert_allclose(slave_displacements(ties, X), Y, atol=1e-10)    # positions reproduced
    assert np.abs(ties.distances).max() < 1e-9
    a, B = rng.standard_normal(3), rng.standard_normal((3, 3))
    np.testing.assert_allclose(slave_displacements(ties, affine(X, a, B)), affine(Y, a, B), atol=1e-9)
    # the triangle found contains the point: either the generating one or an equivalent neighbour
    same = ties.triangles[:400] == tri
    assert same.mean() > 0.9
    np.testing.assert_allclose(ties.coeffs.reshape(-1, 3)[:400][same], lam[same], atol=1e-9)
    # lifted 0.3 mm off the surface along z: outside
    with pytest.raises(ValueError, match="slave 0 "):
        build_ties(X, T, Y[:5] + np.array([0.0, 0.0, 0.3]))


def test_face_tags_restrict_the_search():
    """Two faces of a cube corner (z = 0 and x = 0) share the edge x = z = 0; a slave on the edge is
    tied to a triangle of its own face."""
    rng = np.random.default_rng(5)
    Xa, Ta = planar_surface(rng, n=30)                                # z = 0 face
    Xb = np.column_stack([np.zeros(len(Xa)), Xa[:, 0], Xa[:, 1]])     # x = 0 face: (0, a, b)
    X = np.vstack([Xa, Xb])
    Tb = Ta + len(Xa)
    T = np.vstack([Ta, Tb])
    ttag = np.r_[np.zeros(len(Ta), int), np.ones(len(Tb), int)]
    Y = np.array([[0.0, 40.0, 0.0], [0.0, 40.0, 0.0], [0.0, 10.0, 20.0]])
    stag = np.array([0, 1, 1])
    ties = build_ties(X, T, Y, triangle_tags=ttag, slave_tags=stag)
    assert np.all(ttag[ties.triangles] == stag)
    np.testing.assert_allclose(slave_displacements(ties, X), Y, atol=1e-12)
    with pytest.raises(ValueError, match="slave 0 .*tag 1"):
        build_ties(X, T, np.array([[10.0, 50.0, 0.0]]), triangle_tags=ttag, slave_tags=[1])


def test_master_stiffness_bounds_dominate_gershgorin_rows():
    rng = np.random.default_rng(6)
    X, T = planar_surface(rng, n=40)
    Y = np.column_stack([rng.uniform(0, 100, (60, 2)), np.zeros(60)])
    ties = build_ties(X, T, Y)
    M = rng.standard_normal((180, 180))
    A = M @ M.T                                  # SPD "A33" of 60 slaves
    r = np.abs(A).sum(axis=1)
    bounds = master_stiffness_bounds(ties, r)
    Phi = np.kron(ties.phi().toarray(), np.eye(3))   # DOF-level Φ (slave dof 3s+c ← master dof 3m+c)
    exact = np.abs(Phi.T @ A @ Phi).sum(axis=1).reshape(-1, 3)
    assert np.all(bounds >= exact - 1e-9 * exact.max())
    assert bounds.max() <= 1.5 * r.max() * np.abs(ties.phi()).sum(axis=0).max()


def test_point_triangle_distance():
    X = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    T = np.array([[0, 1, 2]])
    assert point_triangle_distance([0.2, 0.2, 0.5], X, T)[0] == pytest.approx(0.5)
    assert point_triangle_distance([2.0, 0.0, 0.0], X, T)[0] == pytest.approx(1.0)
    assert point_triangle_distance([1.0, 1.0, 0.0], X, T)[0] == pytest.approx(np.sqrt(0.5))
