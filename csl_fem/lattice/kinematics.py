"""Rigid-body kinematics, confinement strain and nodal forces of the lattice (paper Section 3, eqs. 1–9; Section 4, eq. 12).

Units: N, mm, s, tonne (displacements mm, rotations rad, forces N, moments N·mm, stresses MPa).

Each node I carries Q_I = [u_I, θ_I] (6 DOFs). At the contact point C of strut (1, 2), eqs. (1)–(3):
    ⟦u_C⟧ = u_2 + θ_2 × (x_C − x_2) − u_1 − θ_1 × (x_C − x_1),
and eqs. (4)–(6): ε_N = nᵀ⟦u_C⟧/ℓ, ε_L = lᵀ⟦u_C⟧/ℓ, ε_M = mᵀ⟦u_C⟧/ℓ.
By virtual power, eqs. (7)–(9), with the traction t = σ_N n + σ_L l + σ_M m:
    P_2 = A_p t,  W_2 = A_p (x_C − x_2) × t,   P_1 = −A_p t,  W_1 = −A_p (x_C − x_1) × t.
Forces are gathered per node through the node → strut index (no racing scatter in a prange).

Confinement (eq. 12 and its text): the strain tensor of each tetrahedron from the linear interpolation of its
vertex translations (rotations neglected), averaged over the tetrahedra sharing the strut, projected
orthogonally to the strut: λ = ½ tr(P ε̄ P) = ½ (tr ε̄ − nᵀ ε̄ n), P = I − n nᵀ [reconstructed, spec §4].
"""
from __future__ import annotations

import numba
import numpy as np

from .constitutive import needs_confinement, stress_update

_JIT = dict(cache=True, nogil=True)


def tet_gradients(x, tets):
    """Gradients of the linear shape functions N_1, N_2, N_3 of each tetrahedron, (nt, 3, 3) in 1/mm (constant
    geometry). ∇N_0 = −(∇N_1 + ∇N_2 + ∇N_3) is not stored: :func:`tet_strains` forms it (the same sum, so the same
    bits as storing it) — 72 instead of 96 bytes per tetrahedron."""
    P = x[tets]
    D = np.stack([P[:, 1] - P[:, 0], P[:, 2] - P[:, 0], P[:, 3] - P[:, 0]], axis=1)  # rows = edge vectors
    Dinv = np.linalg.inv(D)  # columns = ∇N_1..3
    return np.ascontiguousarray(np.transpose(Dinv, (0, 2, 1)))


@numba.njit(parallel=True, **_JIT)
def tet_strains(U, tets, grads, out):
    """Symmetric strain tensor per tetrahedron from vertex translations: out (nt, 6) = (xx, yy, zz, xy, xz, yz).
    grads (nt, 3, 3): ∇N_1..∇N_3 (:func:`tet_gradients`); ∇N_0 = −(∇N_1 + ∇N_2 + ∇N_3)."""
    for t in numba.prange(tets.shape[0]):
        g00 = 0.0
        g01 = 0.0
        g02 = 0.0
        g10 = 0.0
        g11 = 0.0
        g12 = 0.0
        g20 = 0.0
        g21 = 0.0
        g22 = 0.0
        for v in range(4):
            i = tets[t, v]
            ux, uy, uz = U[i, 0], U[i, 1], U[i, 2]
            if v == 0:
                gx = -(grads[t, 0, 0] + grads[t, 1, 0] + grads[t, 2, 0])
                gy = -(grads[t, 0, 1] + grads[t, 1, 1] + grads[t, 2, 1])
                gz = -(grads[t, 0, 2] + grads[t, 1, 2] + grads[t, 2, 2])
            else:
                gx, gy, gz = grads[t, v - 1, 0], grads[t, v - 1, 1], grads[t, v - 1, 2]
            g00 += ux * gx
            g01 += ux * gy
            g02 += ux * gz
            g10 += uy * gx
            g11 += uy * gy
            g12 += uy * gz
            g20 += uz * gx
            g21 += uz * gy
            g22 += uz * gz
        out[t, 0] = g00
        out[t, 1] = g11
        out[t, 2] = g22
        out[t, 3] = 0.5 * (g01 + g10)
        out[t, 4] = 0.5 * (g02 + g20)
        out[t, 5] = 0.5 * (g12 + g21)


@numba.njit(**_JIT, inline="always")
def _confinement(s, normal, tet_eps, st_ptr, st_idx):
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    a3 = 0.0
    a4 = 0.0
    a5 = 0.0
    k0 = st_ptr[s]
    k1 = st_ptr[s + 1]
    for k in range(k0, k1):
        t = st_idx[k]
        a0 += tet_eps[t, 0]
        a1 += tet_eps[t, 1]
        a2 += tet_eps[t, 2]
        a3 += tet_eps[t, 3]
        a4 += tet_eps[t, 4]
        a5 += tet_eps[t, 5]
    inv = 1.0 / max(k1 - k0, 1)
    nx, ny, nz = normal[s, 0], normal[s, 1], normal[s, 2]
    tr = a0 + a1 + a2
    nen = a0 * nx * nx + a1 * ny * ny + a2 * nz * nz + 2.0 * (a3 * nx * ny + a4 * nx * nz + a5 * ny * nz)
    return 0.5 * (tr - nen) * inv


@numba.njit(**_JIT, inline="always")
def _m_dir(s, frame):
    """m = n × l of strut s from frame[s] = (n, l) (the tessellation's m is this same cross product)."""
    nx, ny, nz = frame[s, 0], frame[s, 1], frame[s, 2]
    lx, ly, lz = frame[s, 3], frame[s, 4], frame[s, 5]
    return ny * lz - nz * ly, nz * lx - nx * lz, nx * ly - ny * lx


@numba.njit(**_JIT, inline="always")
def _strains(s, U, struts, rel, frame, inv_len, mx, my, mz):
    """ε_N, ε_L, ε_M of strut s, eqs. (3)–(6). rel[s] = (x_C − x_1, x_C − x_2), frame[s] = (n, l), m = (mx, my, mz)."""
    i = struts[s, 0]
    j = struts[s, 1]
    r1x, r1y, r1z = rel[s, 0], rel[s, 1], rel[s, 2]
    r2x, r2y, r2z = rel[s, 3], rel[s, 4], rel[s, 5]
    # u + θ × r
    jx = U[j, 0] + U[j, 4] * r2z - U[j, 5] * r2y - (U[i, 0] + U[i, 4] * r1z - U[i, 5] * r1y)
    jy = U[j, 1] + U[j, 5] * r2x - U[j, 3] * r2z - (U[i, 1] + U[i, 5] * r1x - U[i, 3] * r1z)
    jz = U[j, 2] + U[j, 3] * r2y - U[j, 4] * r2x - (U[i, 2] + U[i, 3] * r1y - U[i, 4] * r1x)
    il = inv_len[s]
    eN = (frame[s, 0] * jx + frame[s, 1] * jy + frame[s, 2] * jz) * il
    eL = (frame[s, 3] * jx + frame[s, 4] * jy + frame[s, 5] * jz) * il
    eM = (mx * jx + my * jy + mz * jz) * il
    return eN, eL, eM


@numba.njit(parallel=True, **_JIT)
def strut_step(U, struts, rel, frame, inv_len, area, tet_eps, st_ptr, st_idx, P, g, S, use_confinement,
               traction, lam_out, lam_all=False):
    """Strains → confinement λ → constitutive update → A_p·t per strut (N), for all struts (prange, race-free).

    frame (ns, 6): n, l per strut (m = n × l is formed here: 48 instead of 72 bytes per strut).
    λ (the gather of the 5–6 tetrahedra around the strut) is computed only for struts that can use it
    (``constitutive.needs_confinement``: softened before, or beyond the smallest elastic limit); ``lam_out`` (ns,)
    receives it (0 for the others), or, if it has length 0, nothing is stored. The result is the same as computing
    λ everywhere (``lam_all=True``, for a λ field output)."""
    keep_lam = lam_out.shape[0] > 0
    for s in numba.prange(struts.shape[0]):
        mx, my, mz = _m_dir(s, frame)
        eN, eL, eM = _strains(s, U, struts, rel, frame, inv_len, mx, my, mz)
        lam = 0.0
        if use_confinement and (lam_all or needs_confinement(eN, eL, eM, P[s], g, S[s])):
            lam = _confinement(s, frame, tet_eps, st_ptr, st_idx)   # only struts beyond their elastic limit
        if keep_lam:
            lam_out[s] = lam
        sN, sL, sM = stress_update(eN, eL, eM, lam, P[s], g, S[s])
        a = area[s]
        traction[s, 0] = a * (sN * frame[s, 0] + sL * frame[s, 3] + sM * mx)
        traction[s, 1] = a * (sN * frame[s, 1] + sL * frame[s, 4] + sM * my)
        traction[s, 2] = a * (sN * frame[s, 2] + sL * frame[s, 5] + sM * mz)


@numba.njit(parallel=True, **_JIT)
def gather_forces(traction, rel, ns_ptr, ns_idx, ns_side, F):
    """Internal nodal forces and moments F (n, 6) from the strut forces, eqs. (8)–(9); gather per node.

    F is the internal force vector of eqs. (8)–(9) (the force the struts exert on the node is −F):
    P_2 = A_p t, W_2 = (x_C − x_2) × A_p t for the second node, and −A_p t, −(x_C − x_1) × A_p t for the
    first; the equation of motion is M Q̈ = F_ext − F.
    """
    for i in numba.prange(ns_ptr.shape[0] - 1):
        fx = 0.0
        fy = 0.0
        fz = 0.0
        mx = 0.0
        my = 0.0
        mz = 0.0
        for k in range(ns_ptr[i], ns_ptr[i + 1]):
            s = ns_idx[k]
            side = ns_side[k]
            sg = 1.0 if side == 1 else -1.0
            tx, ty, tz = sg * traction[s, 0], sg * traction[s, 1], sg * traction[s, 2]
            o = 3 * side
            rx, ry, rz = rel[s, o], rel[s, o + 1], rel[s, o + 2]
            fx += tx
            fy += ty
            fz += tz
            mx += ry * tz - rz * ty
            my += rz * tx - rx * tz
            mz += rx * ty - ry * tx
        F[i, 0] = fx
        F[i, 1] = fy
        F[i, 2] = fz
        F[i, 3] = mx
        F[i, 4] = my
        F[i, 5] = mz


def internal_forces_reference(U, x, struts, contact, frame, length, area, sigma_fn):
    """Plain NumPy reference of strains and forces (tests and the NumPy baseline).

    sigma_fn(eN, eL, eM) -> (sN, sL, sM). Returns (eN, eL, eM, F) with F the internal force (n, 6) such that
    the power of the struts is Fᵀ U̇ = Σ A_p ℓ σ·ε̇ (eq. 7).
    """
    i, j = struts[:, 0], struts[:, 1]
    r1 = contact - x[i]
    r2 = contact - x[j]
    jump = U[j, :3] + np.cross(U[j, 3:], r2) - U[i, :3] - np.cross(U[i, 3:], r1)
    n, l, m = frame[:, 0:3], frame[:, 3:6], frame[:, 6:9]
    eN = np.einsum("ij,ij->i", n, jump) / length
    eL = np.einsum("ij,ij->i", l, jump) / length
    eM = np.einsum("ij,ij->i", m, jump) / length
    sN, sL, sM = sigma_fn(eN, eL, eM)
    t = area[:, None] * (sN[:, None] * n + sL[:, None] * l + sM[:, None] * m)
    F = np.zeros((len(x), 6))
    np.add.at(F[:, :3], j, t)
    np.add.at(F[:, 3:], j, np.cross(r2, t))
    np.add.at(F[:, :3], i, -t)
    np.add.at(F[:, 3:], i, -np.cross(r1, t))
    return eN, eL, eM, F


@numba.njit(**_JIT)
def stiffness_row_sums(struts, rel, frame, length, area, E, alpha, out):
    """Σ_j |K_ij| of the elastic lattice stiffness per node DOF (n, 6), for the Gershgorin bound of ω_max.

    Strut stiffness K_s = A_p ℓ Bᵀ D B with the 3×12 B of eqs. (4)–(6) and D = diag(E, αE, αE).
    """
    B = np.empty((3, 12))
    for s in range(struts.shape[0]):
        il = 1.0 / length[s]
        for k in range(3):
            e0, e1, e2 = frame[s, 3 * k], frame[s, 3 * k + 1], frame[s, 3 * k + 2]
            for side in range(2):
                sg = -1.0 if side == 0 else 1.0
                rx, ry, rz = rel[s, 3 * side], rel[s, 3 * side + 1], rel[s, 3 * side + 2]
                o = 6 * side
                B[k, o + 0] = sg * e0 * il
                B[k, o + 1] = sg * e1 * il
                B[k, o + 2] = sg * e2 * il
                # eᵀ(θ × r) = θ·(r × e)
                B[k, o + 3] = sg * (ry * e2 - rz * e1) * il
                B[k, o + 4] = sg * (rz * e0 - rx * e2) * il
                B[k, o + 5] = sg * (rx * e1 - ry * e0) * il
        c = area[s] * length[s]
        d0 = c * E[s]
        d1 = c * alpha * E[s]
        for a in range(12):
            node = struts[s, a // 6]
            row = 0.0
            for b in range(12):
                kab = d0 * B[0, a] * B[0, b] + d1 * (B[1, a] * B[1, b] + B[2, a] * B[2, b])
                row += abs(kab)
            out[node, a % 6] += row
