"""Tests of the kinematics: curve parameters and HTM (Appendix A.1), modal HTM (A.2), Eq. 2 and 57.

Figures: Fig. 5 (curve parameters), Sec. 4.3 / 6.1 (order-11 tip error of about 1 % of 0.474 m,
0.0043 m maximum).  Conventions: T^J after every section, the last included; tips after their connector.
"""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import sympy as sp

from continuum_arm import ArmParameters
from continuum_arm.model import kinematics
from continuum_arm.tables import symbolic

L_TOTAL = 0.474            # m, straight prototype length 3 (0.15 + 0.008): sections and connectors
ONE_PERCENT = 0.01 * L_TOTAL
PAPER_MAX_ERROR = 0.0043   # m, Sec. 4.3
ACCEPTED_ERROR = 0.005     # m, Sec. 4.3: "an absolute position error of 0.005 m ... was considered acceptable"
LMAX = 0.065
N_RANDOM = 10_000
SEED = 11


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def joint(sec):
    """T^J of Eq. 57, written here: rotation about local Z by joint_angle, then joint_offset along Z."""
    T = np.eye(4)
    T[:3, :3] = rot_z(sec.joint_angle)
    T[:3, 3] = [0.0, 0.0, sec.joint_offset]
    return T


def htm(R, p):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def curve_parametric_literal(q_i, xi, r, L0):
    """Eq. A.1 entry by entry, cos(theta) = -A2 / (2 sqrt A1), sin(theta) = -sqrt(3) A3 / (2 sqrt A1)
    (the quadrant-correct arctan of A.1)."""
    l1, l2, l3 = q_i
    root = math.sqrt(l1**2 + l2**2 + l3**2 - l1 * l2 - l1 * l3 - l2 * l3)
    lam = (3 * L0 + l1 + l2 + l3) * r / (2 * root)
    phi = 2 * root / (3 * r)
    ct, st = -(2 * l1 - l2 - l3) / (2 * root), -math.sqrt(3) * (l2 - l3) / (2 * root)
    assert math.isclose(math.atan2(st, ct) % math.pi,
                        math.atan(math.sqrt(3) * (l3 - l2) / (l2 + l3 - 2 * l1)) % math.pi, abs_tol=1e-12)
    c, s = math.cos(xi * phi), math.sin(xi * phi)
    R = np.array([
        [ct**2 * c + st**2, st * ct * (c - 1), ct * s],
        [st * ct * (c - 1), st**2 * c + ct**2, st * s],
        [-ct * s, -st * s, c],
    ])
    p = np.array([lam * ct * (1 - c), lam * st * (1 - c), lam * s])
    return R, p


# ------------------------------------------------------------------------------------ Fig. 5, Eq. A.1

@pytest.mark.parametrize("q_i, lam_mm, phi_rad", [
    ([0.027, 0.0, 0.0], 110.4, 1.44),
    ([0.0, 0.044, 0.0], 70.2, 2.35),
])
def test_fig5_curve_parameters(q_i, lam_mm, phi_rad):
    lam, phi, _ = kinematics.curve_parameters(q_i, 0.0125, 0.15)
    assert abs(lam * 1e3 - lam_mm) < 0.1, lam
    assert abs(phi - phi_rad) < 0.01, phi


def test_curve_parametric_htm_matches_eq_a1_entries():
    rng = np.random.default_rng(SEED)
    for _ in range(50):
        q_i = rng.uniform(0, LMAX, 3)
        r, L0 = rng.uniform(0.008, 0.02), rng.uniform(0.08, 0.2)
        xi = rng.uniform(0, 1)
        T = kinematics.curve_parametric_htm(q_i, xi, r, L0)
        R, p = curve_parametric_literal(q_i, xi, r, L0)
        np.testing.assert_allclose(T[:3, :3], R, rtol=0, atol=1e-12, err_msg=str(q_i))
        np.testing.assert_allclose(T[:3, 3], p, rtol=0, atol=1e-12, err_msg=str(q_i))
        np.testing.assert_array_equal(T[3], [0, 0, 0, 1])


# -------------------------------------------------------------------------------------- straight poses

@pytest.mark.parametrize("xi", [0.0, 0.3, 1.0])
def test_straight_pose_curve_parametric_limit(xi):
    T = kinematics.curve_parametric_htm([0.0, 0.0, 0.0], xi, 0.0125, 0.15)
    np.testing.assert_array_equal(T[:3, :3], np.eye(3))
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.0, xi * 0.15], rtol=0, atol=1e-15)


@pytest.mark.parametrize("xi", [0.0, 0.3, 1.0])
def test_straight_pose_modal_slices(prototype_arm, xi):
    for i in range(3):
        R, p = prototype_arm.slice_pose(np.zeros(9), i, xi)
        # straight sections: only the joint rotations (pi/3 about Z after each section) remain
        np.testing.assert_allclose(R, rot_z(i * math.pi / 3), rtol=0, atol=1e-15)
        np.testing.assert_allclose(p, [0.0, 0.0, i * 0.158 + xi * 0.15], rtol=0, atol=1e-15)


def test_straight_prototype_tips(prototype_arm):
    tips = prototype_arm.tip_positions(np.zeros(9))
    np.testing.assert_allclose(tips, [[0, 0, 0.158], [0, 0, 0.316], [0, 0, 0.474]], rtol=0, atol=1e-15)


@pytest.mark.parametrize("c", [0.01, 0.03125, 0.05, 0.065])
def test_pure_elongation_modal_sections_are_straight(prototype_arm, c):
    q = np.full(9, c)
    for i in range(3):
        for xi in (0.5, 1.0):
            R, p = prototype_arm.slice_pose(q, i, xi)
            np.testing.assert_allclose(R, rot_z(i * math.pi / 3), rtol=0, atol=1e-15)
            np.testing.assert_allclose(p, [0, 0, i * (0.15 + c + 0.008) + xi * (0.15 + c)], rtol=0,
                                       atol=1e-15)
    tips = prototype_arm.tip_positions(q)
    np.testing.assert_allclose(tips[:, 2], (0.15 + c + 0.008) * np.arange(1, 4), rtol=0, atol=1e-15)


@pytest.mark.parametrize("c", [0.03125, 0.05])
def test_pure_elongation_curve_parametric_sections_are_straight(c):
    for xi in (0.5, 1.0):
        T = kinematics.curve_parametric_htm([c, c, c], xi, 0.0125, 0.15)
        near = kinematics.curve_parametric_htm([c, c, c + 1e-6], xi, 0.0125, 0.15)  # the bent branch
        np.testing.assert_allclose(near[:3, 3], [0, 0, xi * (0.15 + c)], rtol=0, atol=1e-5)
        np.testing.assert_allclose(T[:3, 3], [0, 0, xi * (0.15 + c)], rtol=0, atol=1e-12)
    tips = kinematics.curve_parametric_tip_positions(ArmParameters.prototype(), np.full(9, c))
    np.testing.assert_allclose(tips[:, 2], (0.15 + c + 0.008) * np.arange(1, 4), rtol=0, atol=1e-12)


# --------------------------------------------------------------------- modal HTM against the printed A.2

def test_modal_slices_equal_the_printed_appendix_a2(make_arm, arm_params, printed_a2_numeric):
    """One section: slice_pose is the printed A.2 matrix (R12 corrected) at random poses and xi."""
    rng = np.random.default_rng(SEED)
    for kind in ("identical", "distinct"):
        params = arm_params(kind, 1)
        arm, sec = make_arm(params), params.sections[0]
        for _ in range(20):
            q = rng.uniform(0, 0.065 * sec.r / 0.0125, 3)
            xi = rng.uniform(0, 1)
            R, p = arm.slice_pose(q, 0, xi)
            Rp, pp = printed_a2_numeric(q, xi, sec.r, sec.L0)
            np.testing.assert_allclose(R, Rp, rtol=0, atol=1e-13, err_msg=f"{kind} q={q} xi={xi}")
            np.testing.assert_allclose(p, pp, rtol=0, atol=1e-14, err_msg=f"{kind} q={q} xi={xi}")


def printed_chain(params, q, printed_a2_numeric, i=None, xi=1.0):
    """Eq. 57 chained here from the printed A.2: tips (N, 3), or the slice (R, p) at xi of section i."""
    T = np.eye(4)
    tips = []
    for k, sec in enumerate(params.sections):
        q_k = q[3 * k: 3 * k + 3]
        if k == i:
            S = T @ htm(*printed_a2_numeric(q_k, xi, sec.r, sec.L0))
            return S[:3, :3], S[:3, 3]
        T = T @ htm(*printed_a2_numeric(q_k, 1.0, sec.r, sec.L0)) @ joint(sec)
        tips.append(T[:3, 3])
    return np.array(tips)


@pytest.mark.parametrize("kind, n", [("identical", 3), ("distinct", 5)])
def test_arm_kinematics_equal_the_printed_a2_chain(make_arm, arm_params, l_range, printed_a2_numeric,
                                                   kind, n):
    params = arm_params(kind, n)
    arm = make_arm(params)
    rng = np.random.default_rng(SEED)
    for _ in range(10):
        q = rng.uniform(0, l_range(params))
        np.testing.assert_allclose(arm.tip_positions(q), printed_chain(params, q, printed_a2_numeric),
                                   rtol=0, atol=1e-13)
        i, xi = int(rng.integers(n)), rng.uniform(0, 1)
        R, p = arm.slice_pose(q, i, xi)
        Rc, pc = printed_chain(params, q, printed_a2_numeric, i=i, xi=xi)
        np.testing.assert_allclose(R, Rc, rtol=0, atol=1e-13)
        np.testing.assert_allclose(p, pc, rtol=0, atol=1e-13)


@pytest.mark.parametrize("kind, n", [("identical", 3), ("distinct", 4)])
def test_slice_at_xi_1_times_joint_is_the_tip(make_arm, arm_params, l_range, kind, n):
    params = arm_params(kind, n)
    arm = make_arm(params)
    rng = np.random.default_rng(SEED + 1)
    for _ in range(10):
        q = rng.uniform(0, l_range(params))
        tips = arm.tip_positions(q)
        for i, sec in enumerate(params.sections):
            R, p = arm.slice_pose(q, i, 1.0)
            tip = (htm(R, p) @ joint(sec))[:3, 3]
            np.testing.assert_allclose(tip, tips[i], rtol=0, atol=1e-14, err_msg=f"section {i}, q={q}")


def test_batched_tip_positions_equal_single_poses(prototype_arm):
    rng = np.random.default_rng(SEED + 2)
    Q = rng.uniform(0, LMAX, (4, 5, 9))
    tips = prototype_arm.tip_positions(Q)
    assert tips.shape == (4, 5, 3, 3)
    for idx in itertools.product(range(4), range(5)):
        np.testing.assert_allclose(tips[idx], prototype_arm.tip_positions(Q[idx]), rtol=0, atol=1e-15)


# ----------------------------------------------------------------- order-11 tip error, Sec. 4.3 / 6.1

def tip_errors(arm, Q):
    """|modal - curve-parametric| of the last tip for every pose of Q (n, 9)."""
    modal_tips = arm.tip_positions(Q)[:, -1]
    cp_tips = np.array([kinematics.curve_parametric_tip_positions(arm.params, q)[-1] for q in Q])
    return np.linalg.norm(modal_tips - cp_tips, axis=1)


@pytest.fixture(scope="module")
def random_poses():
    return np.random.default_rng(SEED).uniform(0, LMAX, (N_RANDOM, 9))


@pytest.fixture(scope="module")
def corner_poses():
    return np.array(list(itertools.product([0.0, LMAX], repeat=9)))


def test_tip_error_on_random_poses_is_below_one_percent(prototype_arm, random_poses):
    err = tip_errors(prototype_arm, random_poses)
    k = int(err.argmax())
    msg = f"worst tip error {err[k]:.5f} m at q = {np.round(random_poses[k], 5).tolist()}"
    assert err[k] < ONE_PERCENT, msg
    # Sec. 4.3 quotes 0.0043 m as the maximum and 0.005 m as acceptable.
    assert err[k] < ACCEPTED_ERROR, msg
    assert err[k] > 0.5 * PAPER_MAX_ERROR, msg   # the error is real, the comparison is not vacuous


def test_corner_tips_are_the_printed_a2_model(prototype_arm, corner_poses, printed_a2_numeric):
    """At the corners the package is the printed order-11 model; only a higher order is within 1 %."""
    params = prototype_arm.params
    tips = prototype_arm.tip_positions(corner_poses)
    for q, t in zip(corner_poses[::7], tips[::7]):
        np.testing.assert_allclose(t, printed_chain(params, q, printed_a2_numeric), rtol=0, atol=1e-13)
    err11 = tip_errors(prototype_arm, corner_poses)
    k = int(err11.argmax())
    assert 0.009 < err11[k] < 0.0105, f"order 11 worst corner error {err11[k]:.5f} m at {corner_poses[k]}"

    # Order 13 from symbolic.modal_section_htm, chained here with T^J.
    R, p = symbolic.modal_section_htm(13)
    f = sp.lambdify((symbolic.xi, symbolic.u, symbolic.v, symbolic.s), (R, p), "numpy")
    cp = np.array([kinematics.curve_parametric_tip_positions(params, q)[-1] for q in corner_poses])
    err13 = []
    for q, c in zip(corner_poses, cp):
        T = np.eye(4)
        for k_sec, sec in enumerate(params.sections):
            B, c0 = kinematics.section_map(sec.r, sec.L0)
            Rm, pm = f(1.0, *(B @ q[3 * k_sec: 3 * k_sec + 3] + c0))
            T = T @ htm(np.array(Rm, float), np.array(pm, float).ravel()) @ joint(sec)
        err13.append(np.linalg.norm(T[:3, 3] - c))
    assert max(err13) < ONE_PERCENT, max(err13)


# -------------------------------------------------------------------------------- near-orthogonality

def test_rotation_is_nearly_orthogonal(prototype_arm, corner_poses):
    worst = 0.0
    for q in corner_poses[::3]:
        for i in range(3):
            for xi in (0.5, 1.0):
                R, _ = prototype_arm.slice_pose(q, i, xi)
                worst = max(worst, np.abs(R.T @ R - np.eye(3)).max())
    assert worst < 0.05, worst
    assert worst > 1e-4, worst  # truncated series: not exactly orthogonal at the extreme bend
    for i in range(3):
        R, _ = prototype_arm.slice_pose(np.zeros(9), i, 1.0)
        assert np.abs(R.T @ R - np.eye(3)).max() < 1e-12


# ----------------------------------------------------------------------------------------- bad inputs

NAN, INF = float("nan"), float("inf")


@pytest.mark.parametrize("q", [
    np.zeros(8), np.zeros(10), np.zeros((3, 3)), [0.0] * 4 + [NAN] + [0.0] * 4, [INF] + [0.0] * 8,
])
def test_bad_q_raises_value_error_naming_q(prototype_arm, q):
    with pytest.raises(ValueError, match=r"^q\b"):
        prototype_arm.slice_pose(q, 0, 0.5)
    with pytest.raises(ValueError, match=r"^q\b"):
        prototype_arm.mass_matrix(q)
    with pytest.raises(ValueError, match=r"^q\b"):
        prototype_arm.gravity_force(q)
    with pytest.raises(ValueError, match=r"^q\b"):
        prototype_arm.tip_positions(q)


def test_bad_batched_q_raises_value_error_naming_q(prototype_arm):
    Q = np.zeros((4, 9))
    Q[2, 5] = NAN
    with pytest.raises(ValueError, match=r"^q\b"):
        prototype_arm.tip_positions(Q)
    with pytest.raises(ValueError, match=r"^q\b"):
        prototype_arm.tip_positions(np.zeros((4, 8)))


def test_bad_section_index_or_xi_raise(prototype_arm):
    with pytest.raises(ValueError, match=r"^i\b"):
        prototype_arm.slice_pose(np.zeros(9), 3, 0.5)
    with pytest.raises(ValueError, match=r"^xi\b"):
        prototype_arm.slice_pose(np.zeros(9), 0, 1.5)
