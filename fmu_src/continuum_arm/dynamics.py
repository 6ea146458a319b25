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

The kernels are compiled with numba (cached on disk); the generalized coordinates of a section are
its w = (u, v, s), which `arm.py` maps to q.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .actuation import stiffness_law

#: The order in which `recursion` expects the table offsets (names of `symbolic.TABLES`).
TABLE_ORDER = ("Ip", "Ipk", "Ipks", "Ipp", "Ippk", "Ippks", "Iqq", "Iqqs", "IRR", "IRRk", "IRRks",
               "ISS", "ISSs", "Rt", "Rtk", "Rtks", "pt", "ptk", "ptks")


@njit(cache=True)
def _dot(x, y):
    """x . y for 3-vectors."""
    return x[0] * y[0] + x[1] * y[1] + x[2] * y[2]


@njit(cache=True)
def _frob(X, Y):
    """<X, Y> = sum(X * Y) for 3x3 matrices (Identities 2, 3)."""
    acc = 0.0
    for r in range(3):
        for c in range(3):
            acc += X[r, c] * Y[r, c]
    return acc


@njit(cache=True)
def _mv(A, x, out):
    """out = A x for a 3x3 A."""
    for r in range(3):
        out[r] = A[r, 0] * x[0] + A[r, 1] * x[1] + A[r, 2] * x[2]


@njit(cache=True)
def _mm(A, B, out):
    """out = A B for 3x3 matrices."""
    for r in range(3):
        for c in range(3):
            out[r, c] = A[r, 0] * B[0, c] + A[r, 1] * B[1, c] + A[r, 2] * B[2, c]


@njit(cache=True)
def _mmt(A, B, out):
    """out = A B^T for 3x3 matrices."""
    for r in range(3):
        for c in range(3):
            out[r, c] = A[r, 0] * B[c, 0] + A[r, 1] * B[c, 1] + A[r, 2] * B[c, 2]


@njit(cache=True)
def _mtm(A, B, out):
    """out = A^T B for 3x3 matrices."""
    for r in range(3):
        for c in range(3):
            out[r, c] = A[0, r] * B[0, c] + A[1, r] * B[1, c] + A[2, r] * B[2, c]


@njit(cache=True)
def _combine(x, X, y, Y):
    """x X + y Y, flattened (keeps numba from generating an N-d loop nest per expression)."""
    return x * X.ravel() + y * Y.ravel()


@njit(cache=True)
def evaluate_tables(w, exponents, top, indptr, indices, data):
    """Every table row of every section at w (N, 3): a CSR matrix times the monomial basis in
    (u, v, kappa = u^2 + v^2, s) (see `symbolic`)."""
    n_sec = w.shape[0]
    n_mono = exponents.shape[0]
    n_rows = indptr.shape[0] - 1
    out = np.empty((n_sec, n_rows))
    powers = np.empty((4, top + 1))
    mono = np.empty(n_mono)
    x = np.empty(4)
    for i in range(n_sec):
        x[0], x[1], x[2], x[3] = w[i, 0], w[i, 1], w[i, 0] ** 2 + w[i, 1] ** 2, w[i, 2]
        for v in range(4):
            powers[v, 0] = 1.0
            for d in range(1, top + 1):
                powers[v, d] = powers[v, d - 1] * x[v]
        for k in range(n_mono):
            mono[k] = (powers[0, exponents[k, 0]] * powers[1, exponents[k, 1]]
                       * powers[2, exponents[k, 2]] * powers[3, exponents[k, 3]])
        for r in range(n_rows):
            acc = 0.0
            for k in range(indptr[r], indptr[r + 1]):
                acc += data[k] * mono[indices[k]]
            out[i, r] = acc
    return out


@njit(cache=True)
def recursion(vals, off, m, Ixx, RJ, pJ, g, with_derivatives, dw):
    """Algorithm 1 in w-coordinates: (M, dM or an empty array, G, P_g, tips, C dw or an empty array).

    With a velocity dw (n,) it also returns the Coriolis force C(w, dw) dw of Eq. 9, contracted with dw
    section by section (`_coriolis_terms`) instead of through the (n, n, n) array dM: O(n^2) per
    section in place of O(n^3)."""
    N = m.shape[0]
    n = 3 * N
    M = np.zeros((n, n))
    dM = np.zeros((n, n, n)) if with_derivatives else np.zeros((0, 0, 0))
    with_coriolis = dw.shape[0] == n
    Md = np.zeros(n)     # (dM/dt) dw = sum_jh dM_kj/dw_h dw_j dw_h
    grad = np.zeros(n)   # d(dw^T M dw)/dw_k = sum_jh dM_jh/dw_k dw_j dw_h
    G = np.zeros(n)
    P_g = 0.0
    tips = np.zeros((N, 3))
    Th = np.eye(3)
    Psi = np.zeros(3)
    a = np.zeros((n, 3))
    A = np.zeros((n, 3, 3))
    ha = np.zeros((n, n, 3))
    hA = np.zeros((n, n, 3, 3))
    a2 = np.zeros((n, 3))
    A2 = np.zeros((n, 3, 3))
    ha2 = np.zeros((n, n, 3))
    hA2 = np.zeros((n, n, 3, 3))
    for i in range(N):
        P = 3 * i
        t = vals[i]
        Ip = t[off[0]:off[0] + 3]
        Ipk = t[off[1]:off[1] + 9].reshape((3, 3))
        Ipks = t[off[2]:off[2] + 27].reshape((3, 3, 3))
        Ipp = t[off[3]:off[3] + 9].reshape((3, 3))
        Ippk = t[off[4]:off[4] + 27].reshape((3, 3, 3))
        Ippks = t[off[5]:off[5] + 81].reshape((3, 3, 3, 3))
        Iqq = t[off[6]:off[6] + 81].reshape((3, 3, 3, 3))
        Iqqs = t[off[7]:off[7] + 243].reshape((3, 3, 3, 3, 3))
        IRR = t[off[8]:off[8] + 9].reshape((3, 3))
        IRRk = t[off[9]:off[9] + 27].reshape((3, 3, 3))
        IRRks = t[off[10]:off[10] + 81].reshape((3, 3, 3, 3))
        ISS = t[off[11]:off[11] + 81].reshape((3, 3, 3, 3))
        ISSs = t[off[12]:off[12] + 243].reshape((3, 3, 3, 3, 3))
        Rt = t[off[13]:off[13] + 9].reshape((3, 3))
        Rtk = t[off[14]:off[14] + 27].reshape((3, 3, 3))
        Rtks = t[off[15]:off[15] + 81].reshape((3, 3, 3, 3))
        pt = t[off[16]:off[16] + 3]
        ptk = t[off[17]:off[17] + 9].reshape((3, 3))
        ptks = t[off[18]:off[18] + 27].reshape((3, 3, 3))
        mi, Ii = m[i], Ixx[i]
        gram = np.empty((3, 3))
        _mtm(Th, Th, gram)
        c = np.empty((3, 3))                             # c[k] = Theta Ip_k
        for k in range(3):
            _mv(Th, Ipk[k], c[k])
        Z = _combine(mi, Iqq, Ii, ISS).reshape((3, 3, 3, 3))                          # Case 3 (Eq. 43, 51)
        for k in range(3):
            G[P + k] -= mi * _dot(c[k], g)               # Eq. 55, local case
            for j in range(3):
                M[P + j, P + k] += _frob(Z[j, k], gram)
        tmp = np.empty(3)
        _mv(Th, Ip, tmp)
        P_g -= mi * (_dot(Psi, g) + _dot(tmp, g))        # Eq. 25
        if P > 0:
            X = _combine(mi, Ipp, Ii, IRR).reshape((3, 3))
            Y = _combine(mi, Ippk, Ii, IRRk).reshape((3, 3, 3))
            b = np.zeros((P, 3))
            U = np.zeros((P, 3, 3))                      # U_j = A_j^T Theta
            AX = np.zeros((P, 3, 3))                     # A_j X^T
            for j in range(P):
                _mv(A[j], Ip, b[j])
                _mtm(A[j], Th, U[j])
                _mmt(A[j], X, AX[j])
            for j in range(P):
                G[j] -= mi * (_dot(a[j], g) + _dot(b[j], g))   # Eq. 55, prior case
                for k in range(P):                       # Case 1 (Eq. 39, 47)
                    M[j, k] += (mi * (_dot(a[j], a[k]) + _dot(a[j], b[k]) + _dot(b[j], a[k]))
                                + _frob(A[j], AX[k]))
                for k in range(3):                       # Case 2 (Eq. 41, 49)
                    v = mi * _dot(a[j], c[k]) + _frob(U[j], Y[k])
                    M[j, P + k] += v
                    M[P + k, j] += v
        if with_derivatives:
            Zs = _combine(mi, Iqqs, Ii, ISSs).reshape((3, 3, 3, 3, 3))
            for j in range(3):
                for k in range(3):
                    for s in range(3):
                        dM[P + j, P + k, P + s] += _frob(Zs[j, k, s], gram)   # Case 3, local s
            if P > 0:
                _prior_derivatives(dM, P, mi, Ii, Th, a, A, ha, hA, Ip, Ipk, Ipks, Ippk, Ippks,
                                   IRRk, IRRks, X, Y, Z, b, U, AX, c)
        if with_coriolis:
            _coriolis_terms(Md, grad, dw, P, mi, Ii, Th, gram, a, A, ha, hA, Ip, Ipk, Ipks, Ipp, IRR, Ippk,
                            IRRk, Ippks, IRRks, Iqqs, ISSs, Z, c)
        # Carry the base frame across the section and its joint (Eq. 28-33, 57)
        E = np.empty((3, 3))
        _mm(Rt, RJ[i], E)
        e0 = np.empty(3)
        _mv(Rt, pJ[i], e0)
        e0 += pt
        Ek = np.empty((3, 3, 3))
        ek = np.empty((3, 3))
        Eks = np.empty((3, 3, 3, 3))
        eks = np.empty((3, 3, 3))
        for k in range(3):
            _mm(Rtk[k], RJ[i], Ek[k])
            _mv(Rtk[k], pJ[i], ek[k])
            ek[k] += ptk[k]
            for s in range(3):
                _mm(Rtks[k, s], RJ[i], Eks[k, s])
                _mv(Rtks[k, s], pJ[i], eks[k, s])
                eks[k, s] += ptks[k, s]
        for j in range(P):
            _mv(A[j], e0, a2[j])
            a2[j] += a[j]
            _mm(A[j], E, A2[j])
            for k in range(P):
                _mv(hA[j, k], e0, ha2[j, k])
                ha2[j, k] += ha[j, k]
                _mm(hA[j, k], E, hA2[j, k])
            for k in range(3):
                _mv(A[j], ek[k], ha2[j, P + k])
                ha2[P + k, j] = ha2[j, P + k]
                _mm(A[j], Ek[k], hA2[j, P + k])
                hA2[P + k, j] = hA2[j, P + k]
        for k in range(3):
            _mv(Th, ek[k], a2[P + k])
            _mm(Th, Ek[k], A2[P + k])
            for s in range(3):
                _mv(Th, eks[k, s], ha2[P + k, P + s])
                _mm(Th, Eks[k, s], hA2[P + k, P + s])
        a, a2 = a2, a
        A, A2 = A2, A
        ha, ha2 = ha2, ha
        hA, hA2 = hA2, hA
        _mv(Th, e0, tmp)
        Psi = Psi + tmp
        Th2 = np.empty((3, 3))
        _mm(Th, E, Th2)
        Th = Th2
        tips[i] = Psi
    cw = Md - 0.5 * grad if with_coriolis else np.zeros(0)
    return M, dM, G, P_g, tips, cw


@njit(cache=True)
def _prior_derivatives(dM, P, mi, Ii, Th, a, A, ha, hA, Ip, Ipk, Ipks, Ippk, Ippks, IRRk, IRRks,
                       X, Y, Z, b, U, AX, c):
    """Section i's share of dM/dq that involves preceding variables (Eq. 40, 42, 48, 50, 52)."""
    e = np.zeros((P, 3, 3))                              # e[j, s] = A_j Ip_s
    for j in range(P):
        for s in range(3):
            _mv(A[j], Ipk[s], e[j, s])
    # Case 1, prior s: T[j, s, k] + T[k, s, j]
    T = np.zeros((P, P, P))
    hb = np.empty(3)
    for j in range(P):
        for s in range(P):
            _mv(hA[j, s], Ip, hb)
            for k in range(P):
                T[j, s, k] = (mi * (_dot(ha[j, s], a[k]) + _dot(ha[j, s], b[k]) + _dot(hb, a[k]))
                              + _frob(hA[j, s], AX[k]))
    for j in range(P):
        for k in range(P):
            for s in range(P):
                dM[j, k, s] += T[j, s, k] + T[k, s, j]
    # Case 1, local s
    AXs = np.zeros((P, 3, 3, 3))                         # A_k Xs_s^T
    for s in range(3):
        Xs = mi * (Ippk[s] + Ippk[s].T) + Ii * (IRRk[s] + IRRk[s].T)
        for k in range(P):
            _mmt(A[k], Xs, AXs[k, s])
    for j in range(P):
        for k in range(P):
            for s in range(3):
                dM[j, k, P + s] += (mi * (_dot(a[j], e[k, s]) + _dot(a[k], e[j, s]))
                                    + _frob(A[j], AXs[k, s]))
    # Case 2, prior s
    ThY = np.zeros((3, 3, 3))                            # Theta Y_k^T
    for k in range(3):
        _mmt(Th, Y[k], ThY[k])
    AY = np.zeros((3, 3, 3))                             # A_s Y_k^T
    for s in range(P):
        for k in range(3):
            _mmt(A[s], Y[k], AY[k])
        for j in range(P):
            for k in range(3):
                v = (mi * (_dot(ha[j, s], c[k]) + _dot(a[j], e[s, k])) + _frob(hA[j, s], ThY[k])
                     + _frob(A[j], AY[k]))
                dM[j, P + k, s] += v
                dM[P + k, j, s] += v
    # Case 2, local s
    cs = np.empty(3)
    for k in range(3):
        for s in range(3):
            _mv(Th, Ipks[k, s], cs)
            Yks = _combine(mi, Ippks[k, s], Ii, IRRks[k, s]).reshape((3, 3))
            for j in range(P):
                v = mi * _dot(a[j], cs) + _frob(U[j], Yks)
                dM[j, P + k, P + s] += v
                dM[P + k, j, P + s] += v
    # Case 3, prior s: d(Theta^T Theta)/dq_s = U_s + U_s^T
    for j in range(3):
        for k in range(3):
            Zsym = Z[j, k] + Z[j, k].T
            for s in range(P):
                dM[P + j, P + k, s] += _frob(Zsym, U[s])


@njit(cache=True)
def _coriolis_terms(Md, grad, d, P, mi, Ii, Th, gram, a, A, ha, hA, Ip, Ipk, Ipks, Ipp, IRR, Ippk, IRRk,
                    Ippks, IRRks, Iqqs, ISSs, Z, c):
    """Section i's share of (dM/dt) d and d(d^T M d)/dw, the two halves of C d (Eq. 9).

    Every entry dM[x, y, z] that `_prior_derivatives` and the local Case 3 add is contracted here with
    d_y d_z (into Md[x]) and with d_x d_y (into grad[z]) before it is formed; ha and hA are symmetric
    in their two indices. Checked against `coriolis_force` of the full dM (tests/test_dynamics.py).
    """
    dl = d[P:P + 3]
    Zs = _combine(mi, Iqqs, Ii, ISSs).reshape((3, 3, 3, 3, 3))
    for j in range(3):                                   # Case 3, local s
        for k in range(3):
            for s in range(3):
                v = _frob(Zs[j, k, s], gram)
                Md[P + j] += v * dl[k] * dl[s]
                grad[P + s] += v * dl[j] * dl[k]
    if P == 0:
        return
    # d contracted over the prior variables ...
    beta = np.zeros(3)                                   # sum_j d_j a_j
    Ad = np.zeros((3, 3))                                # sum_j d_j A_j
    had = np.zeros((P, 3))                               # sum_s ha_js d_s
    hAd = np.zeros((P, 3, 3))                            # sum_s hA_js d_s
    for j in range(P):
        beta += d[j] * a[j]
        Ad += d[j] * A[j]
        for s in range(P):                               # scalar loops: no temporaries in the O(P^2) part
            ds = d[s]
            for r in range(3):
                had[j, r] += ds * ha[j, s, r]
                for q in range(3):
                    hAd[j, r, q] += ds * hA[j, s, r, q]
    hdd = np.zeros(3)                                    # sum_js d_j d_s ha_js
    Hdd = np.zeros((3, 3))
    for j in range(P):
        hdd += d[j] * had[j]
        Hdd += d[j] * hAd[j]
    Ud = np.empty((3, 3))                                # sum_j d_j U_j, U_j = A_j^T Theta
    _mtm(Ad, Th, Ud)
    # ... and over the local ones
    X = _combine(mi, Ipp, Ii, IRR).reshape((3, 3))
    Y = _combine(mi, Ippk, Ii, IRRk).reshape((3, 3, 3))
    Yks = _combine(mi, Ippks, Ii, IRRks).reshape((3, 3, 3, 3))
    ipd = np.zeros(3)                                    # sum_s dl_s Ip_s
    Xs = np.zeros((3, 3, 3))                             # dX/dw_s
    Xd = np.zeros((3, 3))
    Yd = np.zeros((3, 3))
    ipdd = np.zeros(3)
    Ydd = np.zeros((3, 3))
    ipk_d = np.zeros((3, 3))                             # [k] sum_s dl_s Ip_ks
    Yk_d = np.zeros((3, 3, 3))                           # [k] sum_s dl_s Y_ks
    Yd_s = np.zeros((3, 3, 3))                           # [s] sum_k dl_k Y_ks (Y_ks is not symmetric in k, s)
    Zsym = np.empty((3, 3, 3, 3))                        # Z_jk + Z_jk^T
    Zdd = np.zeros((3, 3))                               # sum_jk dl_j dl_k Zsym_jk
    for s in range(3):
        ipd += dl[s] * Ipk[s]
        Xs[s] = mi * (Ippk[s] + Ippk[s].T) + Ii * (IRRk[s] + IRRk[s].T)
        Xd += dl[s] * Xs[s]
        Yd += dl[s] * Y[s]
        for k in range(3):
            ipk_d[k] += dl[s] * Ipks[k, s]
            Yk_d[k] += dl[s] * Yks[k, s]
            Yd_s[s] += dl[k] * Yks[k, s]
            Zsym[s, k] = Z[s, k] + Z[s, k].T
            Zdd += dl[s] * dl[k] * Zsym[s, k]
    for k in range(3):
        ipdd += dl[k] * ipk_d[k]
        Ydd += dl[k] * Yk_d[k]
    alpha = np.empty(3)                                  # sum_j d_j (a_j + A_j Ip)
    _mv(Ad, Ip, alpha)
    alpha += beta
    Gam = np.empty((3, 3))                               # sum_j d_j A_j X^T
    _mmt(Ad, X, Gam)
    AdXd = np.empty((3, 3))
    _mm(Ad, Xd, AdXd)
    ThYd = np.empty((3, 3))
    _mmt(Th, Yd, ThYd)
    AdYd = np.empty((3, 3))
    _mmt(Ad, Yd, AdYd)
    Ad_ipd = np.empty(3)
    _mv(Ad, ipd, Ad_ipd)
    cd = np.empty(3)
    _mv(Th, ipd, cd)
    Th_ipdd = np.empty(3)
    _mv(Th, ipdd, Th_ipdd)
    Hdd_Ip = np.empty(3)
    _mv(Hdd, Ip, Hdd_Ip)
    v3 = np.empty(3)
    m33 = np.empty((3, 3))
    for j in range(P):
        # Case 1, prior s
        _mv(hAd[j], Ip, v3)
        tau1 = mi * (_dot(had[j], alpha) + _dot(v3, beta)) + _frob(hAd[j], Gam)
        _mv(A[j], Ip, v3)
        v3 += a[j]
        _mmt(A[j], X, m33)
        u = mi * (_dot(hdd, v3) + _dot(Hdd_Ip, a[j])) + _frob(Hdd, m33)
        Md[j] += tau1 + u
        grad[j] += 2.0 * tau1
        # Case 1, local s
        _mv(A[j], ipd, v3)
        Md[j] += mi * (_dot(a[j], Ad_ipd) + _dot(beta, v3)) + _frob(A[j], AdXd)
        # Case 2, prior s: the entries dM[j, P+k, s] (into Md[j]) and both into grad[s]
        shared = mi * _dot(had[j], cd) + _frob(hAd[j], ThYd)
        Md[j] += shared + mi * _dot(a[j], Ad_ipd) + _frob(A[j], AdYd)
        _mmt(A[j], Yd, m33)
        grad[j] += 2.0 * (shared + mi * _dot(beta, v3) + _frob(Ad, m33))
        # Case 2, local s
        _mtm(A[j], Th, m33)
        Md[j] += mi * _dot(a[j], Th_ipdd) + _frob(m33, Ydd)
        # Case 3, prior s
        grad[j] += _frob(Zdd, m33)
    for k in range(3):
        # Case 1, local s
        _mv(Ad, Ipk[k], v3)
        _mm(Ad, Xs[k], m33)
        grad[P + k] += 2.0 * mi * _dot(beta, v3) + _frob(Ad, m33)
        # Case 2, prior s: the entries dM[P+k, j, s]
        _mmt(Th, Y[k], m33)
        Md[P + k] += mi * (_dot(hdd, c[k]) + _dot(beta, v3)) + _frob(Hdd, m33)
        _mmt(Ad, Y[k], m33)
        Md[P + k] += _frob(Ad, m33)
        # Case 2, local s (Ip_ks is symmetric in k, s: a second derivative)
        _mv(Th, ipk_d[k], v3)
        shared = mi * _dot(beta, v3)
        Md[P + k] += shared + _frob(Ud, Yk_d[k])
        grad[P + k] += 2.0 * (shared + _frob(Ud, Yd_s[k]))
        # Case 3, prior s
        for s in range(3):
            Md[P + k] += dl[s] * _frob(Zsym[k, s], Ud)


@njit(cache=True)
def coriolis_force(dM, dq):
    """C(q, dq) dq = sum_jh (dM_kj/dq_h - 1/2 dM_jh/dq_k) dq_j dq_h (Eq. 9)."""
    n = dq.shape[0]
    out = np.zeros(n)
    for k in range(n):
        acc = 0.0
        for j in range(n):
            for h in range(n):
                acc += (dM[k, j, h] - 0.5 * dM[j, h, k]) * dq[j] * dq[h]
        out[k] = acc
    return out


@njit(cache=True)
def elastic_terms(q, Kmin, Kmax, mu, lmin, lmax):
    """(K(l) l, d(K(l) l)/dl) per actuator (Eq. 56 with the law of Sec. 4.3)."""
    force = np.empty(q.shape[0])
    tangent = np.empty(q.shape[0])
    for k in range(q.shape[0]):
        K, dK = stiffness_law(q[k], Kmin[k], Kmax, mu, lmin[k], lmax[k])
        force[k] = K * q[k]
        tangent[k] = K + q[k] * dK
    return force, tangent


@njit(cache=True)
def to_q(B, X, axis):
    """Map one w-axis (0, 1 or 2) of X (n, n, n) to q with the block-diagonal B = Diag(B_i)."""
    n = X.shape[0]
    out = np.zeros((n, n, n))
    for i in range(n // 3):
        for a in range(3):
            for x in range(3):
                f = B[i, x, a]
                src = 3 * i + x
                dst = 3 * i + a
                if axis == 0:
                    out[dst] += f * X[src]
                elif axis == 1:
                    out[:, dst] += f * X[:, src]
                else:
                    out[:, :, dst] += f * X[:, :, src]
    return out


@njit(cache=True)
def force_to_q(B, fw):
    """A generalized force in q-coordinates, B^T f_w with B = Diag(B_i) (w = B q + c)."""
    out = np.empty(fw.shape[0])
    for i in range(B.shape[0]):
        for a in range(3):
            out[3 * i + a] = B[i, 0, a] * fw[3 * i] + B[i, 1, a] * fw[3 * i + 1] + B[i, 2, a] * fw[3 * i + 2]
    return out


@njit(cache=True)
def inertia_to_q(B, Mw):
    """M_q = B^T M_w B with B = Diag(B_i), block by block."""
    n = Mw.shape[0]
    Mq = np.empty((n, n))
    blk = np.empty((3, 3))
    tmp = np.empty((3, 3))
    for i in range(B.shape[0]):
        for j in range(B.shape[0]):
            _mtm(B[i], np.ascontiguousarray(Mw[3 * i:3 * i + 3, 3 * j:3 * j + 3]), tmp)
            _mm(tmp, B[j], blk)
            Mq[3 * i:3 * i + 3, 3 * j:3 * j + 3] = blk
    return Mq


@njit(cache=True)
def derivatives_to_q(B, dMw):
    """dM/dq[j, k, s] from dM/dw: all three axes mapped with B = Diag(B_i) (w = B q + c)."""
    return to_q(B, to_q(B, to_q(B, dMw, 0), 1), 2)


@njit(cache=True)
def dynamics(q, dq, tau, B, c, exponents, top, indptr, indices, data, off, m, Ixx, RJ, pJ, g,
             Kmin, Kmax, mu, lmin, lmax, D, with_jacobian):
    """ddq of Eq. 58, M ddq + C dq + D dq + G = tau, with w_i = B_i q_i + c_i per section; with
    with_jacobian also (d ddq/dq, d ddq/d dq) without the small dG/dq and d(C dq)/dq terms."""
    N = m.shape[0]
    n = 3 * N
    w = np.empty((N, 3))
    dw = np.empty(n)
    for i in range(N):
        _mv(B[i], q[3 * i:3 * i + 3], w[i])
        w[i] += c[i]
        _mv(B[i], dq[3 * i:3 * i + 3], dw[3 * i:3 * i + 3])
    vals = evaluate_tables(w, exponents, top, indptr, indices, data)
    if with_jacobian:
        Mw, dMw, Gw, _, _, _ = recursion(vals, off, m, Ixx, RJ, pJ, g, True, np.zeros(0))
        cw = coriolis_force(dMw, dw)
    else:
        Mw, dMw, Gw, _, _, cw = recursion(vals, off, m, Ixx, RJ, pJ, g, False, dw)
    elastic, tangent = elastic_terms(q, Kmin, Kmax, mu, lmin, lmax)
    rhs = tau - D * dq - elastic - force_to_q(B, cw + Gw)
    Mq = inertia_to_q(B, Mw)
    ddq = np.linalg.solve(Mq, rhs)
    if not with_jacobian:
        return ddq, np.zeros((0, 0)), np.zeros((0, 0))
    dMq = derivatives_to_q(B, dMw)
    stiff = np.zeros((n, n))
    damp = np.zeros((n, n))
    for k in range(n):
        stiff[k, k] += tangent[k]
        damp[k, k] += D[k]
        for j in range(n):
            for h in range(n):
                # d(C dq)_k/d dq_j = sum_h (dM_kj,h + dM_kh,j - dM_jh,k) dq_h (Eq. 9)
                damp[k, j] += (dMq[k, j, h] + dMq[k, h, j] - dMq[j, h, k]) * dq[h]
                stiff[k, h] += dMq[k, j, h] * ddq[j]
    return ddq, -np.linalg.solve(Mq, stiff), -np.linalg.solve(Mq, damp)


def coriolis_matrix(dM: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """[C]_kj = sum_h Gamma_kjh dq_h with the Christoffel symbols of M (Eq. 9)."""
    return 0.5 * (np.einsum("kjh,h->kj", dM, dq) + np.einsum("khj,h->kj", dM, dq)
                  - np.einsum("hjk,h->kj", dM, dq))
