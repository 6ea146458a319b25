"""Tests of the recursive dynamics (Algorithm 1, Eq. 9, 39-56, 58) against independent oracles.

Oracles: `continuum_arm.model.brute_force` (quadrature of the kinetic energy and the potential over the
forward kinematics, complex-step Jacobians), finite differences, energy conservation, the symmetry of
the straight pose, and Fig. 15b (the curve-parametric inertia of Eq. 59, computed here).
The model's kinetic energy is 1/2 int [m |dPsi/dt|^2 + Ixx T2(dTheta/dt^T dTheta/dt)] dxi
(kernel/kernel.c header), which is exactly what brute_force integrates.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from continuum_arm import ArmParameters
from continuum_arm.model import brute_force, kinematics
from continuum_arm.simulation.integration import simulate

SEED = 58
TOL = 1e-8             # relative to the largest entry of the oracle's quantity
TOL_FD_BRUTE = 1e-7    # dM against brute_force.mass_matrix_derivatives (central differences, step 1e-7)
SIZES = (1, 2, 3, 5)
KINDS = ("identical", "distinct")
POSES = ("random", "random2", "zero", "one_section_straight", "near_straight")


def rel_err(x, oracle):
    return float(np.abs(np.asarray(x) - oracle).max() / np.abs(oracle).max())


def make_pose(params, l_hi, kind, rng):
    """q for a named pose: random, q = 0, one section at l1 = l2 = l3, or within 1e-7 m of that."""
    n = params.n_dof
    q = rng.uniform(0, l_hi)
    if kind == "zero":
        return np.zeros(n)
    if kind in ("one_section_straight", "near_straight"):
        i = rng.integers(params.n_sections)
        q[3 * i: 3 * i + 3] = 0.4 * l_hi[3 * i]
        if kind == "near_straight":
            q[3 * i: 3 * i + 3] += [1e-7, -2e-7, 0.5e-7]
    return q


class Case:
    """One arm at one pose with lazily computed, cached brute-force quantities."""

    def __init__(self, arm, q, dq, tau):
        self.arm, self.q, self.dq, self.tau = arm, q, dq, tau
        self._cache = {}

    def brute(self, name):
        if name not in self._cache:
            f = getattr(brute_force, name)
            self._cache[name] = (f(self.arm, self.q, self.dq, self.tau) if name == "forward_dynamics"
                                 else f(self.arm, self.q))
        return self._cache[name]


@pytest.fixture(scope="module")
def case(make_arm, arm_params, l_range):
    cases = {}

    def get(kind, n, pose):
        key = (kind, n, pose)
        if key not in cases:
            params = arm_params(kind, n)
            rng = np.random.default_rng([SEED, n, KINDS.index(kind), POSES.index(pose)])
            q = make_pose(params, l_range(params), pose, rng)
            dq = rng.uniform(-0.15, 0.15, params.n_dof)
            tau = rng.uniform(-20.0, 40.0, params.n_dof)
            cases[key] = Case(make_arm(params), q, dq, tau)
        return cases[key]

    return get


ALL_CASES = [(k, n, p) for k in KINDS for n in SIZES for p in POSES]


def case_id(c):
    return "-".join(map(str, c))


# ------------------------------------------------------------------------------ against brute force

@pytest.mark.parametrize("kind, n, pose", ALL_CASES, ids=map(case_id, ALL_CASES))
def test_mass_matrix_equals_brute_force(case, kind, n, pose):
    c = case(kind, n, pose)
    err = rel_err(c.arm.mass_matrix(c.q), c.brute("mass_matrix"))
    assert err < TOL, f"M relative error {err:.2e} at q = {c.q.tolist()}"


@pytest.mark.parametrize("kind, n, pose", ALL_CASES, ids=map(case_id, ALL_CASES))
def test_gravity_force_equals_brute_force(case, kind, n, pose):
    c = case(kind, n, pose)
    err = rel_err(c.arm.gravity_force(c.q), c.brute("gravity_force"))
    assert err < TOL, f"G relative error {err:.2e} at q = {c.q.tolist()}"


@pytest.mark.parametrize("kind, n, pose", ALL_CASES, ids=map(case_id, ALL_CASES))
def test_mass_matrix_derivatives_equal_brute_force(case, kind, n, pose):
    """dM/dq (4th-order differences of the compiled M) against brute_force.mass_matrix_derivatives
    (2nd-order differences of the quadrature M, step 1e-7: good to ~1e-9..1e-10, hence TOL_FD_BRUTE)."""
    c = case(kind, n, pose)
    err_bf = rel_err(c.arm.mass_matrix_derivatives(c.q), c.brute("mass_matrix_derivatives"))
    assert err_bf < TOL_FD_BRUTE, f"dM vs brute force: {err_bf:.2e} at q = {c.q.tolist()}"


@pytest.mark.parametrize("kind, n, pose", ALL_CASES, ids=map(case_id, ALL_CASES))
def test_forward_dynamics_equals_brute_force(case, kind, n, pose):
    c = case(kind, n, pose)
    ddq = c.arm.forward_dynamics(c.q, c.dq, c.tau)
    err = rel_err(ddq, c.brute("forward_dynamics"))
    assert err < TOL, f"ddq relative error {err:.2e} at q = {c.q.tolist()}"


@pytest.mark.parametrize("kind, n, pose", ALL_CASES, ids=map(case_id, ALL_CASES))
def test_contracted_coriolis_force_equals_the_christoffel_form(case, kind, n, pose):
    """C dq as forward_dynamics computes it (Eq. 40-52 contracted with dq inside the recursion) against
    C(q, dq) dq from the Christoffel symbols of dM/dq, which `mass_matrix_derivatives` takes from 4th-order
    differences of M (step 1e-5 m: truncation (h / r)^4 / 30 ~ 1e-14, rounding ~ eps r / h ~ 1e-13 of dM;
    measured up to ~1e-12 after the Christoffel sums), hence 1e-10."""
    c = case(kind, n, pose)
    err = rel_err(c.arm.coriolis_force(c.q, c.dq), c.arm.coriolis_matrix(c.q, c.dq) @ c.dq)
    assert err < 1e-10, f"C dq relative error {err:.2e} at q = {c.q.tolist()}"


def test_mass_matrix_derivatives_layout(prototype_arm):
    """[j, k, s] = dM_jk / dq_s: check one slice against a central difference in q_4."""
    q = np.random.default_rng(SEED).uniform(0, 0.065, 9)
    dM = prototype_arm.mass_matrix_derivatives(q)
    h = 1e-6
    e = np.zeros(9)
    e[4] = h
    col = (prototype_arm.mass_matrix(q + e) - prototype_arm.mass_matrix(q - e)) / (2 * h)
    assert rel_err(dM[:, :, 4], col) < 1e-6
    assert rel_err(dM[:, 4, :], col) > 1e-3   # not the transposed layout


# ------------------------------------------------------------------------------- structural checks

@pytest.mark.parametrize("kind, n", [("identical", 3), ("distinct", 5)])
def test_mass_matrix_symmetric_positive_definite(make_arm, arm_params, l_range, kind, n):
    params = arm_params(kind, n)
    arm = make_arm(params)
    rng = np.random.default_rng(SEED)
    for _ in range(20):
        q = rng.uniform(0, l_range(params))
        M = arm.mass_matrix(q)
        assert np.abs(M - M.T).max() <= 1e-13 * np.abs(M).max()
        assert np.linalg.eigvalsh(M).min() > 0, q


@pytest.mark.parametrize("kind, n", [("identical", 3), ("distinct", 5)])
def test_mdot_minus_2c_is_skew_symmetric(make_arm, arm_params, l_range, kind, n):
    params = arm_params(kind, n)
    arm = make_arm(params)
    rng = np.random.default_rng(SEED + 1)
    for _ in range(10):
        q = rng.uniform(0, l_range(params))
        dq = rng.uniform(-0.15, 0.15, params.n_dof)
        Mdot = np.einsum("jks,s->jk", arm.mass_matrix_derivatives(q), dq)
        N = Mdot - 2 * arm.coriolis_matrix(q, dq)
        assert np.abs(N + N.T).max() <= 1e-12 * np.abs(Mdot).max(), q
        assert np.abs(N).max() > 1e-3 * np.abs(Mdot).max()   # not trivially zero


@pytest.mark.parametrize("kind, n", [("identical", 3), ("distinct", 4)])
def test_zero_gravity_gives_zero_gravity_force(make_arm, arm_params, l_range, kind, n):
    params = arm_params(kind, n, gravity=(0.0, 0.0, 0.0))
    arm = make_arm(params)
    rng = np.random.default_rng(SEED)
    for q in (np.zeros(params.n_dof), rng.uniform(0, l_range(params)), rng.uniform(0, l_range(params))):
        assert np.abs(arm.gravity_force(q)).max() == 0.0
        assert arm.gravity_energy(q) == 0.0


@pytest.mark.parametrize("kind, n", [("identical", 3), ("distinct", 5)])
def test_gravity_force_is_the_gradient_of_gravity_energy(make_arm, arm_params, l_range, kind, n):
    params = arm_params(kind, n)
    arm = make_arm(params)
    rng = np.random.default_rng(SEED + 2)
    h = 1e-5
    for _ in range(3):
        q = rng.uniform(0, l_range(params))
        P = arm.gravity_energy
        fd = np.empty(q.size)
        for s in range(q.size):
            e = np.zeros(q.size)
            e[s] = h
            fd[s] = (8 * (P(q + e) - P(q - e)) - (P(q + 2 * e) - P(q - 2 * e))) / (12 * h)
        err = rel_err(arm.gravity_force(q), fd)
        assert err < TOL, f"G vs FD of P_g: {err:.2e} at q = {q.tolist()}"


def test_gravity_energy_of_the_straight_prototype(prototype_arm):
    """P_g = -sum m int Psi . g: straight sections have their centroids at z = 0.075 + 0.158 i."""
    expected = 0.13 * 9.81 * sum(0.075 + 0.158 * i for i in range(3))
    assert prototype_arm.gravity_energy(np.zeros(9)) == pytest.approx(expected, rel=1e-14)


@pytest.mark.parametrize("kind, n", [("identical", 3), ("distinct", 5)])
def test_straight_pose_is_finite_and_symmetric(make_arm, arm_params, kind, n):
    """At q = 0 (every section straight) with g along -Z, each section's three actuators are alike."""
    params = arm_params(kind, n, gravity=(0.0, 0.0, -9.81))
    arm = make_arm(params)
    N3 = params.n_dof
    q = np.zeros(N3)
    M, dM, G = arm.mass_matrix(q), arm.mass_matrix_derivatives(q), arm.gravity_force(q)
    ddq = arm.forward_dynamics(q, np.full(N3, 0.05), np.full(N3, 3.0))
    for x in (M, dM, G, ddq):
        assert np.all(np.isfinite(x))
    scale_G, scale_M = np.abs(G).max(), np.abs(M).max()
    assert scale_G > 0
    for i in range(params.n_sections):
        loc = slice(3 * i, 3 * i + 3)
        Gi, Mi = G[loc], M[loc, loc]
        assert np.abs(Gi - Gi.mean()).max() < 1e-12 * scale_G, (i, Gi)
        # the section's own block is circulant: equal diagonal, equal off-diagonal entries
        off = Mi[~np.eye(3, dtype=bool)]
        assert np.abs(np.diag(Mi) - Mi[0, 0]).max() < 1e-12 * scale_M, (i, Mi)
        assert np.abs(off - off[0]).max() < 1e-12 * scale_M, (i, Mi)


@pytest.mark.parametrize("c", [0.0, 0.02, 0.05])
def test_pure_elongation_pose_is_finite_and_continuous(prototype_arm, c):
    """l1 = l2 = l3 = c in every section (Appendix A.2: A1 = A2 = A3 = 0) and 1e-8 m away from it.

    A regular function moves by ~ (1e-8 / r) x (its curvature scale) ~ 1e-5 relative; a singular
    formula (lambda = inf, theta undefined) would blow up or lose all digits.
    """
    q = np.full(9, c)
    q_near = q + 1e-8 * np.array([1, -1, 0.5, 0.3, 0, -0.7, 1, 1, -2])
    dq, tau = np.full(9, 0.02), np.full(9, 5.0)
    for f in (prototype_arm.mass_matrix, prototype_arm.gravity_force, prototype_arm.mass_matrix_derivatives):
        a, b = f(q), f(q_near)
        assert np.all(np.isfinite(a))
        assert rel_err(a, b) < 1e-3, f.__name__
    assert np.all(np.isfinite(prototype_arm.forward_dynamics(q, dq, tau)))


# ------------------------------------------------------------------------------------------ Fig. 15b

@pytest.fixture(scope="module")
def fig15_section():
    """Prototype section 1 with (practically) no rotary inertia, so M = M^v (Eq. 60).

    Ixx must be > 0 for SectionParameters; 1e-300 kg m^2 leaves M^v unchanged to rounding.
    """
    return dataclasses.replace(ArmParameters.prototype().sections[0], Ixx=1e-300)


def curve_parametric_M11(sec, q_i, nodes, weights, h=1e-6):
    """[M_1c^v]_11 = m int |d p^c / d l11|^2 dxi (Eq. 59) by Gauss-Legendre, central differences in l11."""
    qp, qm = np.array(q_i, float), np.array(q_i, float)
    qp[0] += h
    qm[0] -= h
    total = 0.0
    for x, w in zip(nodes, weights):
        d = (kinematics.curve_parametric_htm(qp, x, sec.r, sec.L0)[:3, 3]
             - kinematics.curve_parametric_htm(qm, x, sec.r, sec.L0)[:3, 3]) / (2 * h)
        total += w * d @ d
    return sec.m * total


def test_fig15b_modal_inertia_range_normalised_error(make_arm, fig15_section):
    """Fig. 15b: l11 = 0.0325, l12, l13 on a grid of [0, 0.065] (not through l12 = l13 = 0.0325).

    Range-normalised error (footnote 2): |x - x_a| / (max x_a - min x_a); the paper: <= 0.014 %
    (caption), ~0.02 % (text).
    """
    sec = fig15_section
    arm = make_arm(ArmParameters(sections=[sec]))
    x, w = np.polynomial.legendre.leggauss(30)
    nodes, weights = 0.5 * (x + 1), 0.5 * w
    grid = np.linspace(0.0, 0.065, 26)           # step 0.0026: 0.0325 is not a grid point
    assert np.abs(grid - 0.0325).min() > 1e-3
    modal = np.array([[arm.mass_matrix([0.0325, a, b])[0, 0] for b in grid] for a in grid])
    curve = np.array([[curve_parametric_M11(sec, [0.0325, a, b], nodes, weights) for b in grid]
                      for a in grid])
    err = np.abs(modal - curve) / (curve.max() - curve.min())
    k = np.unravel_index(err.argmax(), err.shape)
    msg = (f"max range-normalised error {100 * err.max():.4f} % at l12 = {grid[k[0]]:.4f}, "
           f"l13 = {grid[k[1]]:.4f}")
    assert err.max() < 2e-4, msg                  # 0.02 %
    assert err.max() > 1e-6, msg                  # order 11 is not exact: the comparison is real


# ------------------------------------------------------------------------------ energy conservation

def conservative_arm(make_arm, n):
    """D = 0 and Kmax = 0 (constant stiffness Kmin): a conservative system under gravity."""
    params = dataclasses.replace(ArmParameters.uniform(n, D=0.0), Kmax=0.0)
    return make_arm(params)


def total_energy(arm, q, dq):
    return arm.kinetic_energy(q, dq) + arm.gravity_energy(q) + arm.elastic_energy(q)


@pytest.mark.parametrize("n, horizon", [(1, 2.0), (3, 0.1)])
def test_free_motion_conserves_energy(make_arm, n, horizon):
    """Free motion from a bent pose at rest, tau = 0: K + P_g + P_e stays constant.

    LSODA is used: at rtol 1e-10 it is ~3x faster than BDF here, and BDF's numerical dissipation
    (~1e-6 of the energy over 2 s) would blur the check.  Drift is relative to the largest kinetic
    energy reached (the energy actually exchanged), stricter than relative to the total.
    """
    arm = conservative_arm(make_arm, n)
    q0 = np.array([0.03, 0.0, 0.01, 0.0, 0.02, 0.04, 0.05, 0.01, 0.0])[: 3 * n]
    t = np.linspace(0.0, horizon, 41)
    res = simulate(arm, t, q0, np.zeros(3 * n), tau=np.zeros((t.size, 3 * n)), rtol=1e-10, atol=1e-12,
                   method="LSODA")
    E = np.array([total_energy(arm, q, dq) for q, dq in zip(res.q, res.dq)])
    K = np.array([arm.kinetic_energy(q, dq) for q, dq in zip(res.q, res.dq)])
    drift = np.abs(E - E[0]).max() / K.max()
    assert K.max() > 0.1 * abs(E[0]), "the arm hardly moved"
    assert drift < 1e-6, f"energy drift {drift:.2e} of max K = {K.max():.4f} J over {horizon} s"


@pytest.mark.parametrize("kind, n", [("identical", 3), ("distinct", 5)])
def test_tips_of_the_recursion_equal_the_kinematics(make_arm, arm_params, l_range, kind, n):
    """tip_positions of one pose (the compiled recursion's frames) against a batch of poses (the
    vectorised forward kinematics of Eq. 2, 57), straight pose included."""
    params = arm_params(kind, n)
    arm = make_arm(params)
    rng = np.random.default_rng(SEED + 3)
    qs = np.vstack([np.zeros(params.n_dof)] + [rng.uniform(0, l_range(params)) for _ in range(4)])
    batch = arm.tip_positions(qs)
    for q, tips in zip(qs, batch):
        np.testing.assert_allclose(arm.tip_positions(q), tips, rtol=0, atol=1e-14)
