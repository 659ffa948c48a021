"""Linear-elastic matrices of the CSL lattice: strut B matrices, stiffness K and mass M — paper Section 2, eqs. (1)–(9).

Units: N, mm, s, tonne (stiffness N/mm on translations, N on translation–rotation, N·mm on rotations; mass tonne,
rotational inertia tonne·mm²).

DOF numbering: 6 i + d for lattice node i (d = 0..2 translations u_x, u_y, u_z; 3..5 rotations θ_x, θ_y, θ_z), the
layout of ``U.ravel()`` in the explicit solver.

* :func:`strut_B` — the (n_struts, 3, 12) kinematic matrices of eqs. (4)–(6): the strut strains ε = (ε_N, ε_M, ε_L)
  from [u_i θ_i u_j θ_j] (the same B as :func:`csl_fem.lattice.kinematics.stiffness_row_sums`);
* :func:`lattice_stiffness` — K = Σ A ℓ Bᵀ diag(E, αE, αE) B (elastic law, eq. (10) with ω = 0);
* :func:`lattice_mass_matrix` — the block-diagonal M (m_i I₃, the cell inertia tensor J_i);
* :func:`mass_inverse_sqrt` — L⁻¹ with M = L Lᵀ blockwise (for the standard symmetric eigenproblem L⁻¹ K L⁻ᵀ).
"""
from __future__ import annotations

import numpy as np

__all__ = ["strut_B", "lattice_stiffness", "lattice_mass_matrix", "mass_inverse_sqrt"]


def strut_B(model):
    """(ns, 3, 12) B of eqs. (4)–(6) (ε = B [u_i θ_i u_j θ_j]) — same as kinematics.stiffness_row_sums."""
    fr = model.frame.reshape(-1, 3, 3)          # rows n, l, m
    il = model.inv_len
    B = np.zeros((model.n_struts, 3, 12))
    for side, sg in ((0, -1.0), (1, 1.0)):
        r = model.rel[:, 3 * side:3 * side + 3]
        o = 6 * side
        B[:, :, o:o + 3] = sg * fr * il[:, None, None]
        B[:, :, o + 3:o + 6] = sg * np.cross(r[:, None, :], fr) * il[:, None, None]   # eᵀ(θ×r) = θ·(r×e)
    return B


def lattice_stiffness(model):
    """Elastic lattice stiffness K (6n × 6n, scipy CSR) [N/mm, N, N·mm]: Σ_struts A_p ℓ Bᵀ D B, D = diag(E, αE, αE).

    DOF 6 i + d (d = 0..2 translations, 3..5 rotations).  F(U) = K U for the elastic law (tested).
    """
    import scipy.sparse as sp
    B = strut_B(model)
    E = model.P[:, 0]
    D = model.area * model.length * E
    w = np.stack([D, model.material.alpha * D, model.material.alpha * D], axis=1)
    Ks = np.einsum("ska,sk,skb->sab", B, w, B)
    dofs = np.concatenate([6 * model.struts[:, :1] + np.arange(6), 6 * model.struts[:, 1:] + np.arange(6)], axis=1)
    rows = np.repeat(dofs, 12, axis=1).ravel()
    cols = np.tile(dofs, (1, 12)).ravel()
    n = 6 * model.n_nodes
    return sp.csr_matrix((Ks.ravel(), (rows, cols)), shape=(n, n))


def lattice_mass_matrix(model):
    """Block-diagonal lattice mass matrix (6n × 6n, CSR): m_i I_3 for translations, J_i for rotations."""
    import scipy.sparse as sp
    n = model.n_nodes
    blocks = np.zeros((n, 6, 6))
    blocks[:, 0, 0] = blocks[:, 1, 1] = blocks[:, 2, 2] = model.mass
    blocks[:, 3:, 3:] = model.inertia
    return sp.block_diag(list(blocks), format="csr")


def mass_inverse_sqrt(model):
    """L⁻¹ (6n × 6n, CSR) with M = L Lᵀ blockwise: 1/√m_i on the translations, the inverse Cholesky factor of J_i
    on the rotations [1/√tonne, 1/(√tonne·mm)].  K̃ = L⁻¹ K L⁻ᵀ has the eigenvalues ω² [1/s²] of K − ω² M."""
    import scipy.sparse as sp
    Linv = np.zeros((model.n_nodes, 6, 6))
    Linv[:, [0, 1, 2], [0, 1, 2]] = 1.0 / np.sqrt(model.mass)[:, None]
    Linv[:, 3:, 3:] = np.linalg.inv(np.linalg.cholesky(model.inertia))
    return sp.block_diag(list(Linv), format="csr")
