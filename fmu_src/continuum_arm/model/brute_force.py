"""Brute-force dynamics, the independent oracle for the recursive scheme (tests and benchmark).

Nothing here uses the precomputed integrals or the recursion: the slice poses come from the forward
kinematics (Eq. 2), Jacobians from complex-step differentiation of them, the xi-integrals of Eq. 22-25
from Gauss-Legendre quadrature (exact for these polynomials), and dM/dq from central differences.
"""
from __future__ import annotations

import numpy as np

from . import actuation, kinematics
from .arm import ContinuumArm

COMPLEX_STEP = 1e-30   # step of complex-step differentiation; exact to rounding for analytic maps
FD_STEP = 1e-7         # m, central-difference step for dM/dq (truncation ~ (FD_STEP / r)^2)


def _nodes(arm: ContinuumArm) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [0, 1], exact for the integrands of order `arm.order`."""
    x, w = np.polynomial.legendre.leggauss(arm.order + 2)
    return 0.5 * (x + 1.0), 0.5 * w


def slice_poses(arm: ContinuumArm, q: np.ndarray, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Theta (N, n_xi, 3, 3) and Psi (N, n_xi, 3) of every section's slices at the points xi."""
    params = arm.params
    w = kinematics.section_coordinates(params, q)
    bases = [np.eye(4, dtype=w.dtype)] + kinematics.section_frames(arm.tables, params, w,
                                                                   params.n_sections - 1)
    Theta, Psi = [], []
    for i, base in enumerate(bases):
        R, p = arm.tables.slice_htm(xi, np.broadcast_to(w[i], xi.shape + (3,)))
        T = base @ kinematics.htm(R, p)
        Theta.append(T[..., :3, :3])
        Psi.append(T[..., :3, 3])
    return np.array(Theta), np.array(Psi)


def tip_jacobians(arm: ContinuumArm, q) -> np.ndarray:
    """d tip_i / dq (N, 3, 3N) by complex-step differentiation of the vectorised kinematics (Eq. 57)."""
    q = np.asarray(q, dtype=float)
    J = np.empty((arm.n_sections, 3, arm.n_dof))
    for j in range(arm.n_dof):
        qc = q.astype(complex)
        qc[j] += 1j * COMPLEX_STEP
        J[:, :, j] = kinematics.tip_positions(arm.tables, arm.params, qc).imag / COMPLEX_STEP
    return J


def mass_matrix(arm: ContinuumArm, q) -> np.ndarray:
    """M = sum_i int [m_i J_v^T J_v + Ixx_i T2(J_Theta^T J_Theta)] dxi (Eq. 20-23) by quadrature."""
    q = np.asarray(q, dtype=float)
    xi, weights = _nodes(arm)
    n = arm.n_dof
    dTheta, dPsi = [], []
    for j in range(n):
        qc = q.astype(complex)
        qc[j] += 1j * COMPLEX_STEP
        Theta, Psi = slice_poses(arm, qc, xi)
        dTheta.append(Theta.imag / COMPLEX_STEP)
        dPsi.append(Psi.imag / COMPLEX_STEP)
    dTheta, dPsi = np.array(dTheta), np.array(dPsi)        # (n, N, n_xi, 3, 3), (n, N, n_xi, 3)
    m = np.array([sec.m for sec in arm.params.sections])
    Ixx = np.array([sec.Ixx for sec in arm.params.sections])
    linear = np.einsum("jigx,kigx,g,i->jk", dPsi, dPsi, weights, m)
    angular = np.einsum("jigxc,kigxc,g,i->jk", dTheta[..., :2], dTheta[..., :2], weights, Ixx)
    return linear + angular


def gravity_energy(arm: ContinuumArm, q) -> complex:
    """P_g = -sum_i m_i int Psi_i . g dxi (Eq. 25) by quadrature."""
    xi, weights = _nodes(arm)
    _, Psi = slice_poses(arm, np.asarray(q), xi)
    m = np.array([sec.m for sec in arm.params.sections])
    return -np.einsum("igx,g,i,x->", Psi, weights, m, np.asarray(arm.params.gravity))


def gravity_force(arm: ContinuumArm, q) -> np.ndarray:
    """G = dP_g/dq (Eq. 13) by complex-step differentiation of the potential."""
    q = np.asarray(q, dtype=float)
    G = np.empty(arm.n_dof)
    for j in range(arm.n_dof):
        qc = q.astype(complex)
        qc[j] += 1j * COMPLEX_STEP
        G[j] = gravity_energy(arm, qc).imag / COMPLEX_STEP
    return G


def mass_matrix_derivatives(arm: ContinuumArm, q) -> np.ndarray:
    """dM/dq[j, k, s] by central differences of the brute-force M."""
    q = np.asarray(q, dtype=float)
    dM = np.empty((arm.n_dof,) * 3)
    for s in range(arm.n_dof):
        step = np.zeros(arm.n_dof)
        step[s] = FD_STEP
        dM[:, :, s] = (mass_matrix(arm, q + step) - mass_matrix(arm, q - step)) / (2 * FD_STEP)
    return dM


def forward_dynamics(arm: ContinuumArm, q, dq, tau) -> np.ndarray:
    """ddq of Eq. 58 assembled from the brute-force M, dM/dq and G."""
    q, dq, tau = (np.asarray(x, dtype=float) for x in (q, dq, tau))
    dM = mass_matrix_derivatives(arm, q)
    coriolis = (dM @ dq) @ dq - 0.5 * np.einsum("jhk,j,h->k", dM, dq, dq)
    p = arm.params
    elastic = actuation.elastic_force(q, p.per_actuator("Kmin"), p.Kmax, p.mu, p.per_actuator("lmin"),
                                      p.per_actuator("lmax"))
    rhs = tau - coriolis - p.per_actuator("D") * dq - gravity_force(arm, q) - elastic
    return np.linalg.solve(mass_matrix(arm, q), rhs)
