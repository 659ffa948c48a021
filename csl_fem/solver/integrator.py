"""Numba kernels of the central-difference update, eq. (14) (no allocation inside the time loop).

Units: N, mm, s, tonne.
"""
from __future__ import annotations

import math

import numba
import numpy as np

_JIT = dict(cache=True, nogil=True)


@numba.njit(**_JIT)
def free_update(V, Vn, F, Fext, mass, Jinv, a, b):
    """Vn = a V + b M⁻¹ (F_ext − F) for every node (translations: scalar mass; rotations: full J⁻¹).

    Returns Σ (m v_t² + v_rᵀ J v_r) of the new velocities' translational part only (for damping work the
    caller adds the rotational part through ``rot_kinetic``)."""
    n = V.shape[0]
    for i in range(n):
        im = b / mass[i]
        for d in range(3):
            Vn[i, d] = a * V[i, d] + im * (Fext[i, d] - F[i, d])
        r0 = Fext[i, 3] - F[i, 3]
        r1 = Fext[i, 4] - F[i, 4]
        r2 = Fext[i, 5] - F[i, 5]
        for d in range(3):
            Vn[i, 3 + d] = a * V[i, 3 + d] + b * (Jinv[i, d, 0] * r0 + Jinv[i, d, 1] * r1 + Jinv[i, d, 2] * r2)


@numba.njit(**_JIT)
def kinetic(Va, Vb, mass, J):
    """½ Σ (m v_a·v_b + v_aᵀ J v_b) (N·mm)."""
    e = 0.0
    for i in range(Va.shape[0]):
        e += mass[i] * (Va[i, 0] * Vb[i, 0] + Va[i, 1] * Vb[i, 1] + Va[i, 2] * Vb[i, 2])
        for p in range(3):
            for q in range(3):
                e += Va[i, 3 + p] * J[i, p, q] * Vb[i, 3 + q]
    return 0.5 * e


@numba.njit(**_JIT)
def mean_kinetic(Va, Vb, mass, J):
    """Kinetic energy of the mean velocity ½(V_a + V_b) (N·mm)."""
    e = 0.0
    for i in range(Va.shape[0]):
        for d in range(3):
            v = 0.5 * (Va[i, d] + Vb[i, d])
            e += mass[i] * v * v
        for p in range(3):
            vp = 0.5 * (Va[i, 3 + p] + Vb[i, 3 + p])
            for q in range(3):
                e += vp * J[i, p, q] * 0.5 * (Va[i, 3 + q] + Vb[i, 3 + q])
    return 0.5 * e


@numba.njit(**_JIT)
def advance(U, Vn, dt, dU):
    """dU = Δt Vn; U += dU."""
    for i in range(U.shape[0]):
        for d in range(6):
            x = dt * Vn[i, d]
            dU[i, d] = x
            U[i, d] += x


@numba.njit(**_JIT)
def reactions(idx, Mdof, Vn, V, F, Fext, a, b, R):
    """Eq. (15) on the constrained DOFs (flat indices idx): R = M(Vn − aV)/b − F_ext + F."""
    Vf = Vn.ravel()
    V0 = V.ravel()
    Ff = F.ravel()
    Ef = Fext.ravel()
    Rf = R.ravel()
    for k in range(idx.shape[0]):
        j = idx[k]
        Rf[j] = Mdof[k] * (Vf[j] - a * V0[j]) / b - Ef[j] + Ff[j]


@numba.njit(**_JIT)
def dot_at(idx, A, B):
    """Σ_k A.flat[idx[k]] B.flat[idx[k]]."""
    Af = A.ravel()
    Bf = B.ravel()
    s = 0.0
    for k in range(idx.shape[0]):
        s += Af[idx[k]] * Bf[idx[k]]
    return s


@numba.njit(**_JIT)
def dot(a, b):
    """Σ_k a_k b_k, left to right: the records' energy sums (N·mm) in one fixed order, whatever BLAS the machine
    has (a BLAS ``ddot`` adds in an order set by its kernel, its stride and its threads) and the same for the
    serial and the distributed solver's gathered arrays (docs/solver.md "Threads and reproducible bits")."""
    s = 0.0
    for k in range(a.shape[0]):
        s += a[k] * b[k]
    return s


def dofs_flat(nodes, dofs):
    """Flat indices (node*6 + dof) of a node set × DOF tuple."""
    nodes = np.asarray(nodes, dtype=np.int64)
    return (nodes[:, None] * 6 + np.asarray(dofs, dtype=np.int64)[None, :]).ravel()


@numba.njit(**_JIT)
def friction_update(nodes, ax, side, mu, mass, V, Vn, F, Fext, a, b):
    """Coulomb friction of a platen's glued nodes (``Platen(lateral="friction")``), after the platen's normal
    velocities Vn[:, ax] are set (eq. 15). Per node J: the normal reaction R_N = m(Vn − aV)/b − F_ext + F along
    ``ax``; N = max(−side·R_N, 0) its compressive part (``side`` = +1 for a platen on the specimen's max-coordinate
    face, −1 on its min face); the stick reaction of the two in-plane DOFs R_s = m(0 − aV)/b − F_ext + F. If |R_s| ≤ μN the
    node sticks (Vn = 0), else it slides with the friction force R_f = μN R_s/|R_s| (the direction that opposes
    the motion): Vn = aV + b(F_ext − F + R_f)/m. The solver's reaction formula then returns R_s or R_f for these
    DOFs, so the friction work enters W_ext."""
    b1 = (ax + 1) % 3
    b2 = (ax + 2) % 3
    for k in range(nodes.shape[0]):
        J = nodes[k]
        m = mass[J]
        RN = m * (Vn[J, ax] - a * V[J, ax]) / b - Fext[J, ax] + F[J, ax]
        N = -side * RN
        if N < 0.0:
            N = 0.0
        r1 = -m * a * V[J, b1] / b - Fext[J, b1] + F[J, b1]
        r2 = -m * a * V[J, b2] / b - Fext[J, b2] + F[J, b2]
        rs = math.sqrt(r1 * r1 + r2 * r2)
        lim = mu * N
        if rs <= lim:
            Vn[J, b1] = 0.0
            Vn[J, b2] = 0.0
        else:
            s = lim / rs
            Vn[J, b1] = a * V[J, b1] + b * (Fext[J, b1] - F[J, b1] + s * r1) / m
            Vn[J, b2] = a * V[J, b2] + b * (Fext[J, b2] - F[J, b2] + s * r2) / m
