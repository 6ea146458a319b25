"""Tests of continuum_arm.simulation.integration.simulate: the time integration of Eq. 58 with held inputs.

Static equilibrium (Eq. 58 with q_dot = q_ddot = 0: G(q) + K(q) q = tau), zero-order hold of input
samples, the pressure rate limit of Sec. 5.1, shapes and input checks.
"""
from __future__ import annotations

import numpy as np
import pytest

from continuum_arm import ArmParameters
from continuum_arm.simulation.integration import simulate

NAN = float("nan")


@pytest.fixture(scope="module")
def one_section(make_arm):
    """Prototype section 1 alone (Kmin 2300 N/m, D 110 N s/m): fast, and overdamped."""
    proto = ArmParameters.prototype()
    return make_arm(ArmParameters(sections=[proto.sections[0]]))


def test_result_shapes_and_initial_state(prototype_arm):
    t = np.linspace(0.0, 0.05, 6)
    q0 = np.array([0.01, 0.02, 0.0, 0.0, 0.01, 0.03, 0.02, 0.0, 0.01])
    dq0 = np.full(9, 0.01)
    res = simulate(prototype_arm, t, q0, dq0, tau=np.full((6, 9), 20.0))
    assert res.t.shape == (6,)
    assert res.q.shape == (6, 9)
    assert res.dq.shape == (6, 9)
    assert res.tips.shape == (6, 3, 3)
    assert res.p_limited.shape == (6, 9)
    assert isinstance(res.nfev, int) and res.nfev > 0
    np.testing.assert_array_equal(res.t, t)
    np.testing.assert_array_equal(res.q[0], q0)
    np.testing.assert_array_equal(res.dq[0], dq0)
    np.testing.assert_allclose(res.tips, prototype_arm.tip_positions(res.q), rtol=0, atol=1e-15)
    assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.dq))
    assert np.abs(res.q[-1] - q0).max() > 1e-4          # the arm moved


def test_held_constant_force_reaches_static_equilibrium(one_section):
    """After ~40 time constants (K / D ~ 20 1/s): G(q) + K(q) q = tau within 1e-4 N.

    Started inside the range, so it settles on the K = Kmin branch (K(l) l is not monotone: the tanh
    barrier at lmin = 0 peaks at ~70 N near l = 0.3 mm).
    """
    arm = one_section
    tau = np.array([40.0, 25.0, 30.0])
    t = np.linspace(0.0, 2.0, 11)
    res = simulate(arm, t, np.full(3, 0.02), np.zeros(3), tau=np.tile(tau, (t.size, 1)))
    q, dq = res.q[-1], res.dq[-1]
    residual = arm.gravity_force(q) + arm.elastic_force(q) - tau
    assert np.abs(residual).max() < 1e-4, f"G + K q - tau = {residual} at q = {q}"
    assert np.abs(dq).max() < 1e-6, dq
    assert np.all((q > 0.001) & (q < 0.064)), q          # inside the actuation range, off the limits


def test_an_input_step_from_an_exact_rest_integrates(prototype_arm):
    """At an exact rest f(x) = 0, and LSODA left to size its first step from |f| takes ~1e6 s and fails
    its convergence tests (seen after a long hold). The step must integrate and move the arm."""
    from continuum_arm.model.actuation import pressure_to_force
    from continuum_arm.simulation.integration import ArmSimulator
    from continuum_arm.model.statics import equilibrium

    arm, n = prototype_arm, prototype_arm.n_dof
    p = np.zeros(n)
    p[8] = 6.0
    q_rest = equilibrium(arm, p=p, q0=np.where(np.arange(n) == 8, 0.063, 0.0)).q
    tau_rest = pressure_to_force(p, arm.params.per_actuator("area"))
    assert np.abs(arm.forward_dynamics(q_rest, np.zeros(n), tau_rest)).max() < 1e-8  # at rest: ddq = 0
    sim = ArmSimulator(arm, 0.0, q_rest, np.zeros(n))
    sim.restore({**sim.state(), "p_cmd": p.tolist(), "p_ref": p.tolist()})  # held long before t = 0
    sim.set_inputs(np.zeros(n), np.where(np.arange(n) == 0, 5.0, p))    # l11: 5 bar from rest
    sim.advance(0.5)
    assert sim.t == 0.5 and np.all(np.isfinite(sim.q))
    assert sim.q[0] - q_rest[0] > 0.01                                  # l11 extends


def test_sampled_constant_force_equals_callable_force(one_section):
    tau = np.array([25.0, 5.0, 15.0])
    t = np.linspace(0.0, 0.3, 16)
    q0, dq0 = np.array([0.01, 0.0, 0.02]), np.array([0.1, -0.05, 0.0])
    sampled = simulate(one_section, t, q0, dq0, tau=np.tile(tau, (t.size, 1)), method="LSODA")
    called = simulate(one_section, t, q0, dq0, tau=lambda time: tau)
    np.testing.assert_allclose(sampled.q, called.q, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(sampled.dq, called.dq, rtol=1e-9, atol=1e-10)
    assert np.abs(sampled.q[-1] - q0).max() > 1e-3


def test_samples_are_held_from_their_time_to_the_next(one_section):
    """Zero-order hold: a force step sampled at t_k acts from t_k on, not before."""
    t = np.linspace(0.0, 0.2, 11)
    q0 = np.full(3, 0.02)
    tau = np.zeros((t.size, 3))
    tau[5:] = [30.0, 0.0, 0.0]
    step = simulate(one_section, t, q0, np.zeros(3), tau=tau, method="LSODA")
    rest = simulate(one_section, t, q0, np.zeros(3), tau=np.zeros((t.size, 3)), method="LSODA")
    np.testing.assert_allclose(step.q[:6], rest.q[:6], rtol=0, atol=1e-12)
    assert step.q[6, 0] - rest.q[6, 0] > 1e-4
    # and equals the callable force that steps at t_5
    called = simulate(one_section, t, q0, np.zeros(3),
                      tau=lambda time: np.array([30.0, 0.0, 0.0]) * (time >= t[5]))
    np.testing.assert_allclose(step.q, called.q, rtol=0, atol=1e-7)


def test_pressure_commands_are_rate_limited(one_section):
    """Sec. 5.1: a 1 bar step command ramps at 12.5 bar/s (reached after 0.08 s); tau = A p."""
    t = np.linspace(0.0, 0.2, 11)
    q0 = np.full(3, 0.02)
    p = np.tile([1.0, 0.0, 0.0], (t.size, 1))
    res = simulate(one_section, t, q0, np.zeros(3), p=p, method="LSODA")
    np.testing.assert_allclose(res.p_limited[:, 0], np.minimum(12.5 * t, 1.0), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(res.p_limited[:, 1:], 0.0)
    area = one_section.params.sections[0].area[0]
    ramp = simulate(one_section, t, q0, np.zeros(3),
                    tau=lambda time: np.array([area * 1e5 * min(12.5 * time, 1.0), 0.0, 0.0]))
    np.testing.assert_allclose(res.q, ramp.q, rtol=0, atol=1e-8)
    rest = simulate(one_section, t, q0, np.zeros(3))
    assert res.q[-1, 0] - rest.q[-1, 0] > 1e-3


# ----------------------------------------------------------------------------------------- bad inputs

@pytest.mark.parametrize("t_eval", [[0.0, 0.1, 0.1, 0.2], [0.0, 0.2, 0.1], [0.0, NAN, 0.2], [], [[0.0, 0.1]]])
def test_bad_t_eval_raises_value_error_naming_it(one_section, t_eval):
    with pytest.raises(ValueError, match=r"^t_eval\b"):
        simulate(one_section, t_eval, np.zeros(3), np.zeros(3))


@pytest.mark.parametrize("shape", [(5, 3), (4, 2), (4,), (4, 3, 1)])
def test_wrong_tau_shape_raises_value_error_naming_tau(one_section, shape):
    with pytest.raises(ValueError, match=r"^tau\b"):
        simulate(one_section, np.linspace(0, 0.1, 4), np.zeros(3), np.zeros(3), tau=np.zeros(shape))


def test_wrong_p_shape_raises_value_error_naming_p(one_section):
    with pytest.raises(ValueError, match=r"^p\b"):
        simulate(one_section, np.linspace(0, 0.1, 4), np.zeros(3), np.zeros(3), p=np.zeros((4, 2)))


@pytest.mark.parametrize("name, q0, dq0", [
    ("q0", [0.0, NAN, 0.0], [0.0, 0.0, 0.0]),
    ("q0", [0.0, 0.0], [0.0, 0.0, 0.0]),
    ("dq0", [0.0, 0.0, 0.0], [float("inf"), 0.0, 0.0]),
])
def test_bad_initial_state_raises_value_error_naming_it(one_section, name, q0, dq0):
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        simulate(one_section, np.linspace(0, 0.1, 4), q0, dq0)


def test_nan_in_tau_samples_raises_value_error_naming_tau(one_section):
    tau = np.zeros((4, 3))
    tau[0, 1] = NAN
    with pytest.raises(ValueError, match=r"^tau\b"):
        simulate(one_section, np.linspace(0, 0.1, 4), np.zeros(3), np.zeros(3), tau=tau)


def test_cvode_agrees_with_lsoda(prototype_arm):
    """The compiled CVODE path and scipy's LSODA on the compiled right-hand side integrate the same
    Eq. 58: at rtol 1e-10 both are within ~1e-9 m of the exact solution, so they agree to 1e-8 m."""
    t = np.linspace(0.0, 0.5, 16)
    p = np.zeros((t.size, 9))
    p[:, 8] = 3.0
    p[5:, 2] = 2.0
    runs = [simulate(prototype_arm, t, np.zeros(9), np.zeros(9), p=p, rtol=1e-10, atol=1e-13, method=m)
            for m in ("CVODE", "LSODA")]
    assert np.abs(runs[0].tips - runs[1].tips).max() < 1e-8
    assert np.abs(runs[0].tips[-1] - runs[0].tips[0]).max() > 1e-2   # the arm moved
    assert runs[0].stats["steps"] > 0 and runs[0].stats["runs"] == 2   # one restart, at the input change


def test_default_tolerances_keep_the_tips_within_1e5_m(prototype_arm):
    """The accuracy target of the default tolerances: planar_bending (Sec. 5.4, 12 s) at the default rtol 1e-6, atol 1e-9
    against rtol 1e-9, atol 1e-12: the section tips within 1e-5 m all along (measured ~1e-7 m)."""
    from continuum_arm.tools.bench_measure import held_inputs
    from continuum_arm.scenarios import definitions

    planar = definitions.load_scenario("planar_bending")
    t = np.arange(0.0, planar.stop_time + 1e-9, 1 / 30)
    p = held_inputs(planar, [f"p[{k + 1}]" for k in range(9)], t)
    default = simulate(prototype_arm, t, np.zeros(9), np.zeros(9), p=p)
    tight = simulate(prototype_arm, t, np.zeros(9), np.zeros(9), p=p, rtol=1e-9, atol=1e-12)
    assert np.abs(default.tips - tight.tips).max() < 1e-5
    assert np.abs(tight.tips[-1] - tight.tips[0]).max() > 0.05   # the arm bent
