"""The recursive equations of motion, Algorithm 1 of the paper (Sec. 3, Eq. 28-56).

Section by section, the scheme carries the pose of the section's base frame and its first and second
derivatives with respect to the preceding joint variables (Eq. 28-33), and adds the section's
contributions to M (Eq. 39-51), dM/dq (Eq. 40-52) and G (Eq. 55) from precomputed xi-integrals
(Algebraic Identities 2 and 3).

What is carried is the task-frame derivative of the base frame, a_j = Psi_{i-1,j} and
A_j = Theta_{i-1,j}, rather than the paper's body-frame Jacobians J^v = Theta^T a_j and
J^Omega = Theta^T A_j.  Both give the same numbers when Theta is a rotation; the truncated modal
rotation is not exactly orthogonal (its columns are off by the series remainder, about 2 % at
200 degrees), and the task-frame form keeps the scheme exact for the kinetic energy it integrates:

    K_i = 1/2 int [ m_i |dPsi/dt|^2 + Ixx_i T2(dTheta/dt^T dTheta/dt) ] dxi,

which is 1/2 (m v^T v + omega^T Ixx Diag(1,1,2) omega) of Sec. 2.4.2 for a rotation (Identity 1).
The paper's Eq. 38-39 set R~ R~^T to I~; that holds only at the straight pose, so the Case 1 angular
term uses the integral int R~ R~^T dxi (table IRR) instead.

Local indices: j, k, s run over preceding joint variables ("prior", P of them) or over the section's
own three ("local").  With X = (a, A) the derivatives of the base frame Theta, Psi, the cases are

    Case 1 (prior j, k):  m [a_j.a_k + a_j.A_k Ip + A_j Ip.a_k + <Ipp, A_j^T A_k>] + Ixx <IRR, A_j^T A_k>
    Case 2 (prior j, local k):  m [a_j.Theta Ip_k + <Ipp_k, A_j^T Theta>] + Ixx <IRR_k, A_j^T Theta>
    Case 3 (local j, k):  <m Iqq_jk + Ixx ISS_jk, Theta^T Theta>

with <X, Y> = sum(X * Y) = V(X)^T V(Y) (Identities 2, 3).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SectionConstants:
    """What the recursion needs of one section besides its tables."""

    m: float
    Ixx: float
    RJ: np.ndarray   # rotation of T^J (Eq. 57)
    pJ: np.ndarray   # translation of T^J


@dataclass
class RecursionResult:
    M: np.ndarray                 # generalized inertia (Eq. 8, 17)
    dM: np.ndarray | None         # dM[j, k, s] = dM_jk / dq_s
    G: np.ndarray                 # gravity force dP_g/dq (Eq. 55)
    P: float                      # gravitational potential energy (Eq. 25)
    tips: np.ndarray              # (N, 3) section tips, origins of the carried base frames


def recursion(tables: list[dict], sections: list[SectionConstants], g: np.ndarray,
              with_derivatives: bool) -> RecursionResult:
    """Algorithm 1: M, optionally dM/dq, G and P of the whole arm from the per-section tables."""
    n = 3 * len(sections)
    M = np.zeros((n, n))
    dM = np.zeros((n, n, n)) if with_derivatives else None
    G = np.zeros(n)
    P_g = 0.0
    Theta, Psi = np.eye(3), np.zeros(3)
    a = np.zeros((0, 3))
    A = np.zeros((0, 3, 3))
    ha = np.zeros((0, 0, 3))
    hA = np.zeros((0, 0, 3, 3))
    tips = np.zeros((len(sections), 3))
    for i, (t, sec) in enumerate(zip(tables, sections)):
        P = 3 * i
        loc = slice(P, P + 3)
        m, Ixx = sec.m, sec.Ixx
        gram = Theta.T @ Theta
        c = t["Ipk"] @ Theta.T                              # c[k] = Theta Ip_k
        # Eq. 55, local case, and Eq. 25
        G[loc] -= m * (c @ g)
        P_g -= m * (Psi + Theta @ t["Ip"]) @ g
        Z = m * t["Iqq"] + Ixx * t["ISS"]                   # Case 3 (Eq. 43, 51)
        M[loc, loc] += np.einsum("jkbc,bc->jk", Z, gram)
        if P:
            b = A @ t["Ip"]                                 # b_j = A_j Ip
            W = np.einsum("jab,kac->jkbc", A, A)            # A_j^T A_k
            U = np.einsum("jab,ac->jbc", A, Theta)          # A_j^T Theta
            X = m * t["Ipp"] + Ixx * t["IRR"]
            Y = m * t["Ippk"] + Ixx * t["IRRk"]
            # Case 1 (Eq. 39, 47) and Case 2 (Eq. 41, 49)
            M[:P, :P] += m * (a @ a.T + a @ b.T + b @ a.T) + np.einsum("jkbc,bc->jk", W, X)
            M12 = m * (a @ c.T) + np.einsum("jbc,kbc->jk", U, Y)
            M[:P, loc] += M12
            M[loc, :P] += M12.T
            G[:P] -= m * ((a + b) @ g)                      # Eq. 55, prior case
        if with_derivatives:
            _add_derivatives(dM, t, m, Ixx, Theta, gram, a, A, ha, hA, P)
        Theta, Psi, a, A, ha, hA = _next_base(t, sec, Theta, Psi, a, A, ha, hA)
        tips[i] = Psi
    return RecursionResult(M=M, dM=dM, G=G, P=P_g, tips=tips)


def _add_derivatives(dM, t, m, Ixx, Theta, gram, a, A, ha, hA, P):
    """Section i's share of dM/dq (Eq. 40, 42, 44, 48, 50, 52), in the task-frame form."""
    loc = slice(P, P + 3)
    Zs = m * t["Iqqs"] + Ixx * t["ISSs"]
    dM[loc, loc, loc] += np.einsum("jksbc,bc->jks", Zs, gram)          # Case 3, local s
    if not P:
        return
    c = t["Ipk"] @ Theta.T
    b = A @ t["Ip"]
    W = np.einsum("jab,kac->jkbc", A, A)
    U = np.einsum("jab,ac->jbc", A, Theta)
    X = m * t["Ipp"] + Ixx * t["IRR"]
    Y = m * t["Ippk"] + Ixx * t["IRRk"]
    Z = m * t["Iqq"] + Ixx * t["ISS"]
    hb = hA @ t["Ip"]                                                  # hA_js Ip
    e = np.einsum("jxy,sy->jsx", A, t["Ipk"])                          # A_j Ip_s
    # Case 1, prior s: T[j, s, k] + T[k, s, j]
    T = m * (np.einsum("jsx,kx->jsk", ha, a + b) + np.einsum("jsx,kx->jsk", hb, a))
    T += np.einsum("jsab,kab->jsk", hA, A @ X)                         # <X, hA_js^T A_k>, X = X^T
    dM[:P, :P, :P] += T.transpose(0, 2, 1) + T.transpose(2, 0, 1)
    # Case 1, local s
    Xs = m * (t["Ippk"] + t["Ippk"].transpose(0, 2, 1)) + Ixx * (t["IRRk"] + t["IRRk"].transpose(0, 2, 1))
    d1 = m * (np.einsum("jx,ksx->jks", a, e) + np.einsum("kx,jsx->jks", a, e))
    d1 += np.einsum("jkbc,sbc->jks", W, Xs)
    dM[:P, :P, loc] += d1
    # Case 2, prior s
    V = np.einsum("jsab,ac->jsbc", hA, Theta)                          # hA_js^T Theta
    d2 = m * (np.einsum("jsx,kx->jks", ha, c) + np.einsum("jx,skx->jks", a, e))
    d2 += np.einsum("jsbc,kbc->jks", V + W, Y)
    dM[:P, loc, :P] += d2
    dM[loc, :P, :P] += d2.transpose(1, 0, 2)
    # Case 2, local s
    cs = np.einsum("xy,ksy->ksx", Theta, t["Ipks"])                    # Theta Ip_ks
    Yks = m * t["Ippks"] + Ixx * t["IRRks"]
    d2l = m * np.einsum("jx,ksx->jks", a, cs) + np.einsum("jbc,ksbc->jks", U, Yks)
    dM[:P, loc, loc] += d2l
    dM[loc, :P, loc] += d2l.transpose(1, 0, 2)
    # Case 3, prior s: d(Theta^T Theta)/dq_s = U_s + U_s^T
    dM[loc, loc, :P] += np.einsum("jkbc,sbc->jks", Z + Z.transpose(0, 1, 3, 2), U)


def _next_base(t, sec, Theta, Psi, a, A, ha, hA):
    """Carry the base frame and its derivatives across the section and its joint (Eq. 28-33, 57)."""
    E = t["Rt"] @ sec.RJ
    Ek = t["Rtk"] @ sec.RJ
    Eks = t["Rtks"] @ sec.RJ
    e = t["pt"] + t["Rt"] @ sec.pJ
    ek = t["ptk"] + t["Rtk"] @ sec.pJ
    eks = t["ptks"] + t["Rtks"] @ sec.pJ
    P = a.shape[0]
    n = P + 3
    a2 = np.empty((n, 3))
    A2 = np.empty((n, 3, 3))
    ha2 = np.empty((n, n, 3))
    hA2 = np.empty((n, n, 3, 3))
    a2[:P] = a + A @ e
    a2[P:] = ek @ Theta.T
    A2[:P] = A @ E
    A2[P:] = Theta @ Ek
    ha2[:P, :P] = ha + hA @ e
    cross = np.einsum("jxy,ky->jkx", A, ek)                             # A_j e_k
    ha2[:P, P:] = cross
    ha2[P:, :P] = cross.transpose(1, 0, 2)
    ha2[P:, P:] = eks @ Theta.T
    hA2[:P, :P] = hA @ E
    crossA = A[:, None] @ Ek[None]                                      # A_j E_k
    hA2[:P, P:] = crossA
    hA2[P:, :P] = crossA.transpose(1, 0, 2, 3)
    hA2[P:, P:] = Theta @ Eks
    return Theta @ E, Psi + Theta @ e, a2, A2, ha2, hA2


def coriolis_matrix(dM: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """[C]_kj = sum_h Gamma_kjh dq_h with the Christoffel symbols of M (Eq. 9)."""
    return 0.5 * (np.einsum("kjh,h->kj", dM, dq) + np.einsum("khj,h->kj", dM, dq)
                  - np.einsum("hjk,h->kj", dM, dq))


def coriolis_force(dM: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """C(q, dq) dq = sum_jh (dM_kj/dq_h - 1/2 dM_jh/dq_k) dq_j dq_h (Eq. 9)."""
    return (dM @ dq) @ dq - 0.5 * np.einsum("jhk,j,h->k", dM, dq, dq)
