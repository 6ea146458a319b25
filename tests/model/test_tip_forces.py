"""Tests of the tip ports of the library: tip Jacobians, velocities and frames, the generalized force of
forces at the section tips (virtual work) in the dynamics and the statics.

Oracles: complex-step Jacobians of the vectorised kinematics (`brute_force.tip_jacobians`), the slice
poses of Eq. 2 chained with Eq. 57, virtual work by finite differences of the tip positions, the total
potential's gradient at rest, and energy conservation without damping.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from continuum_arm.model import brute_force, kinematics, statics
from continuum_arm.simulation.integration import ArmSimulator, simulate

SEED = 12
SIZES = (1, 2, 3, 5)
VIRTUAL_STEP = 1e-6   # m, central differences of the tips along a direction (error ~ step^2 * curvature)


@pytest.fixture(scope="module", params=SIZES)
def case(request, make_arm, arm_params):
    """(arm, q, dq, F) at a random pose inside the length limits, N = 1, 2, 3, 5 distinct sections."""
    arm = make_arm(arm_params("distinct", request.param))
    rng = np.random.default_rng(SEED + request.param)
    p = arm.params
    q = rng.uniform(p.per_actuator("lmin") * 0.5, p.per_actuator("lmax") * 0.8)
    dq = rng.normal(0.0, 0.05, arm.n_dof)
    F = rng.normal(0.0, 2.0, (arm.n_sections, 3))
    return arm, q, dq, F


def test_tip_jacobians_equal_complex_step_differences_of_the_kinematics(case):
    arm, q, _, _ = case
    oracle = brute_force.tip_jacobians(arm, q)
    for i in range(arm.n_sections):
        J = arm.tip_jacobian(q, i)
        assert J.shape == (3, arm.n_dof)
        assert np.abs(J - oracle[i]).max() <= 1e-12 * np.abs(oracle[i]).max()
        assert not np.any(J[:, 3 * (i + 1):])   # a tip does not move with the sections beyond it


def test_tip_velocities_are_the_jacobians_times_dq(case):
    arm, q, dq, _ = case
    v = arm.tip_velocities(q, dq)
    oracle = np.einsum("irk,k->ir", brute_force.tip_jacobians(arm, q), dq)
    assert np.abs(v - oracle).max() <= 1e-12 * np.abs(oracle).max()


def test_tip_frames_are_the_slice_frames_at_xi_1_after_their_joint(case):
    """R_i = Theta_i(1) R^J_i (the frame after the joint), from the vectorised Eq. 2 and the joint transforms of Eq. 57."""
    arm, q, _, _ = case
    R = arm.tip_frames(q)
    for i, TJ in enumerate(kinematics.joint_transforms(arm.params)):
        Theta, _ = arm.slice_pose(q, i, 1.0)
        assert np.abs(R[i] - Theta @ TJ[:3, :3]).max() < 1e-14


def test_the_external_force_does_the_virtual_work_of_the_tip_forces(case):
    """tau_ext . dq = sum_i F_i . d tip_i along any direction dq (finite differences of the tips)."""
    arm, q, _, F = case
    tau_ext = arm.external_force(q, F)
    rng = np.random.default_rng(SEED)
    for _ in range(3):
        d = rng.normal(size=arm.n_dof)
        d /= np.linalg.norm(d)
        moved = arm.tip_positions(q + VIRTUAL_STEP * d) - arm.tip_positions(q - VIRTUAL_STEP * d)
        work = float(np.sum(F * moved)) / (2 * VIRTUAL_STEP)
        assert tau_ext @ d == pytest.approx(work, rel=1e-7, abs=1e-9)


def test_tip_forces_enter_the_dynamics_as_their_generalized_force(case):
    arm, q, dq, F = case
    tau = np.random.default_rng(SEED).normal(0.0, 5.0, arm.n_dof)
    ddq = arm.forward_dynamics(q, dq, tau, tip_forces=F)
    assert np.abs(ddq - arm.forward_dynamics(q, dq, tau + arm.external_force(q, F))).max() \
        <= 1e-12 * np.abs(ddq).max()
    assert np.abs(ddq - arm.forward_dynamics(q, dq, tau)).max() > 1e-3 * np.abs(ddq).max()   # they do act
    # ... and in the state Jacobian (which differentiates tau_ext(q) too)
    J_q, _ = arm.state_jacobian(q, dq, tau, tip_forces=F)
    h = 1e-6
    for j in (0, arm.n_dof - 1):
        e = np.zeros(arm.n_dof)
        e[j] = h
        fd = (arm.forward_dynamics(q + e, dq, tau, F) - arm.forward_dynamics(q - e, dq, tau, F)) / (2 * h)
        assert np.abs(J_q[:, j] - fd).max() <= 1e-5 * np.abs(fd).max()


def test_energy_with_constant_tip_forces_is_conserved_without_damping(make_arm, arm_params):
    """Constant tip forces are conservative, with potential -sum_i F_i . tip_i: with D = 0 the total
    energy T + P_g + P_e - sum F . tip stays constant along the motion (to the solver's tolerance)."""
    base = arm_params("distinct", 3)
    params = dataclasses.replace(base, sections=tuple(dataclasses.replace(s, D=0.0) for s in base.sections))
    arm = make_arm(params)
    F = np.array([[0.0, 0.0, 0.0], [0.5, -0.3, 0.0], [0.0, 1.0, -2.0]])
    t = np.linspace(0.0, 0.3, 31)
    result = simulate(arm, t, np.zeros(9), np.zeros(9), tip_forces=np.broadcast_to(F, (t.size, 3, 3)),
                      rtol=1e-10, atol=1e-13)

    def energy(q, dq):
        return (arm.kinetic_energy(q, dq) + arm.gravity_energy(q) + arm.elastic_energy(q)
                - float(np.sum(F * arm.tip_positions(q))))

    E = np.array([energy(q, dq) for q, dq in zip(result.q, result.dq)])
    moved = np.linalg.norm(result.tips[:, -1] - result.tips[0, -1], axis=1).max()
    assert moved > 1e-3                                   # the forces do move the arm
    work = float(np.abs(np.sum(F * (result.tips - result.tips[0]), axis=(1, 2))).max())
    assert np.abs(E - E[0]).max() < 1e-6 * work


def test_the_static_equilibrium_under_tip_forces_is_a_stationary_point_of_the_total_potential(prototype_arm):
    """q* of statics.equilibrium: the gradient of V = P_g + P_e - tau.q - sum F.tip (finite differences,
    no Jacobian of the code under test) vanishes there."""
    arm = prototype_arm
    F = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.2, 0.1, -0.49]])   # a hanging 50 g and a push
    p = np.zeros(9)
    p[8] = 3.0
    rest = statics.equilibrium(arm, p=p, tip_forces=F)
    assert rest.converged and np.abs(rest.residual).max() < statics.FORCE_TOL
    tau = p * arm.params.per_actuator("area") * 1e5

    def V(q):
        return arm.gravity_energy(q) + arm.elastic_energy(q) - tau @ q - float(np.sum(F * arm.tip_positions(q)))

    h = 1e-6
    grad = np.array([(V(rest.q + h * e) - V(rest.q - h * e)) / (2 * h) for e in np.eye(9)])
    assert np.abs(grad).max() < 1e-5 * np.abs(tau).max()
    free = statics.equilibrium(arm, p=p)
    assert np.linalg.norm(arm.tip_positions(rest.q)[2] - arm.tip_positions(free.q)[2]) > 1e-3   # F moves it


def test_a_damped_arm_under_held_tip_forces_comes_to_the_static_solution(prototype_arm):
    arm = prototype_arm
    F = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0, 0.4, -0.49]])
    rest = statics.equilibrium(arm, tip_forces=F)
    sim = ArmSimulator(arm, 0.0, np.zeros(9), np.zeros(9), rtol=1e-8, atol=1e-12)
    sim.set_inputs(np.zeros(9), np.zeros(9), F)
    sim.advance(20.0)
    assert np.linalg.norm(arm.tip_positions(sim.q) - arm.tip_positions(rest.q), axis=1).max() < 1e-6
    state = sim.state()                                  # the held tip forces survive a state round trip
    sim.set_inputs(np.zeros(9), np.zeros(9))
    sim.restore(state)
    assert np.array_equal(sim.inputs.tip_forces, F)


@pytest.mark.parametrize("value, message", [
    (np.zeros((2, 3)), r"tip_forces: expected shape \(3, 3\), one force per section tip, got \(2, 3\)"),
    (np.zeros(9), r"tip_forces: expected shape \(3, 3\)"),
    ([[0, 0, 0], [0, np.nan, 0], [0, 0, 0]], r"tip_forces\[1, 1\] = nan: expected a finite number \(N\)"),
])
def test_bad_tip_forces_are_named(prototype_arm, value, message):
    with pytest.raises(ValueError, match=message):
        prototype_arm.forward_dynamics(np.zeros(9), np.zeros(9), np.zeros(9), tip_forces=value)
    with pytest.raises(ValueError, match=message):
        prototype_arm.external_force(np.zeros(9), value)


@pytest.mark.parametrize("i", [-1, 3, 1.0, True])
def test_a_bad_section_index_is_named(prototype_arm, i):
    with pytest.raises(ValueError, match=r"i = .*: expected a section index in 0\.\.2"):
        prototype_arm.tip_jacobian(np.zeros(9), i)
