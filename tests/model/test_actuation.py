"""Tests of continuum_arm.model.actuation: stiffness law (Sec. 4.3), Eq. 56, pressure to force, rate limiter (Sec. 5.1)."""

import numpy as np
import pytest

from continuum_arm.model.actuation import (
    BAR,
    elastic_force,
    limited_pressure,
    pressure_to_force,
    ramp_end,
    stiffness,
)
from continuum_arm.model.parameters import A_DEFAULT, ArmParameters

KMAX = 1e6  # N/m, Sec. 4.3
MU = 2000.0  # 1/m, Sec. 4.3
LMIN, LMAX = 0.0, 0.065  # m, Sec. 4.1
RATE = 12.5  # bar/s, Sec. 5.1


def tanh_law(l, Kmin, Kmax, mu, lmin, lmax):
    """The stiffness law of Sec. 4.3 transcribed literally, as an independent oracle."""
    return Kmin + Kmax / 2 * (2 + np.tanh(mu * (l - lmax)) - np.tanh(mu * (l - lmin)))


# ---------------------------------------------------------------------------------------------- stiffness


@pytest.mark.parametrize("Kmin", [2300.0, 1700.0])
@pytest.mark.parametrize("l", [0.007, 0.02, 0.0325, 0.05, 0.058])
def test_stiffness_is_kmin_in_mid_range(l, Kmin):
    assert stiffness(l, Kmin, KMAX, MU, LMIN, LMAX) == pytest.approx(Kmin, rel=1e-9)


@pytest.mark.parametrize("l", [LMAX + 0.01, LMAX + 0.1, LMIN - 0.01, LMIN - 0.1])
def test_stiffness_is_kmin_plus_kmax_beyond_limits(l):
    assert stiffness(l, 1700.0, KMAX, MU, LMIN, LMAX) == pytest.approx(1700.0 + KMAX, rel=1e-9)


def test_stiffness_approaches_its_limit_monotonically_beyond_lmax():
    l = np.linspace(LMAX, LMAX + 0.005, 50)
    K = stiffness(l, 1700.0, KMAX, MU, LMIN, LMAX)
    assert np.all(np.diff(K) > 0.0)
    assert np.all(K <= 1700.0 + KMAX)
    assert K[-1] == pytest.approx(1700.0 + KMAX, rel=1e-8)


def test_stiffness_at_the_limits_is_half_way_exactly():
    Kmin = 1700.0
    assert stiffness(LMIN, Kmin, KMAX, MU, LMIN, LMAX) == Kmin + KMAX / 2
    assert stiffness(LMAX, Kmin, KMAX, MU, LMIN, LMAX) == Kmin + KMAX / 2


def test_stiffness_matches_the_literal_tanh_law():
    rng = np.random.default_rng(1)
    l = rng.uniform(-0.02, 0.09, 1000)
    Kmin = rng.uniform(0.0, 3000.0, 1000)
    expected = tanh_law(l, Kmin, KMAX, MU, LMIN, LMAX)
    np.testing.assert_allclose(stiffness(l, Kmin, KMAX, MU, LMIN, LMAX), expected, rtol=1e-12, atol=1e-9)


def test_stiffness_broadcasts_per_actuator_parameters():
    arm = ArmParameters.prototype()
    Kmin, lmin, lmax = (arm.per_actuator(f) for f in ("Kmin", "lmin", "lmax"))
    l = np.random.default_rng(2).uniform(-0.01, 0.08, (5, arm.n_dof))
    K = stiffness(l, Kmin, arm.Kmax, arm.mu, lmin, lmax)
    assert K.shape == (5, 9)
    for a in range(5):
        for k in range(9):
            assert K[a, k] == stiffness(l[a, k], Kmin[k], arm.Kmax, arm.mu, lmin[k], lmax[k])


def test_stiffness_without_kmax_is_constant():
    l = np.linspace(-0.1, 0.2, 7)
    np.testing.assert_array_equal(stiffness(l, 1700.0, 0.0, MU, LMIN, LMAX), np.full(7, 1700.0))


# ------------------------------------------------------------------------------------------ elastic force


def test_elastic_force_has_the_sign_of_q():
    q = np.array([-0.02, -0.001, 0.0, 0.001, 0.03, 0.07])
    F = elastic_force(q, 1700.0, KMAX, MU, LMIN, LMAX)
    np.testing.assert_array_equal(np.sign(F), np.sign(q))
    assert F[2] == 0.0


def test_elastic_force_is_stiffness_times_q_vectorised():
    arm = ArmParameters.prototype()
    Kmin, lmin, lmax = (arm.per_actuator(f) for f in ("Kmin", "lmin", "lmax"))
    q = np.linspace(-0.005, 0.07, 9)
    F = elastic_force(q, Kmin, arm.Kmax, arm.mu, lmin, lmax)
    assert F.shape == (9,)
    np.testing.assert_allclose(F, tanh_law(q, Kmin, arm.Kmax, arm.mu, lmin, lmax) * q, rtol=1e-12, atol=1e-12)
    # Mid-range: linear spring with Kmin (Eq. 56).
    assert F[4] == pytest.approx(Kmin[4] * q[4], rel=1e-12)


# ------------------------------------------------------------------------------------- pressure to force


def test_pressure_to_force():
    assert BAR == 1e5
    assert pressure_to_force(1.0, 1.0) == 1e5
    assert pressure_to_force(5.0, A_DEFAULT) == pytest.approx(5e5 * A_DEFAULT, rel=1e-15)
    F = pressure_to_force(np.array([0.0, 1.0, 6.0]), np.array([1e-4, 2e-4, 3e-4]))
    np.testing.assert_allclose(F, [0.0, 20.0, 180.0], rtol=1e-14)


# --------------------------------------------------------------------------------------- rate limiter


def test_limiter_reaches_command_at_ramp_end():
    p0, pc = np.array([0.0, 5.0, 1.3, 2.0]), np.array([5.0, 0.7, 4.1, 2.0])
    t_end = ramp_end(p0, pc, RATE)
    np.testing.assert_allclose(t_end, np.abs(pc - p0) / RATE, rtol=1e-15)
    np.testing.assert_array_equal(limited_pressure(t_end, p0, pc, RATE), pc)
    np.testing.assert_array_equal(limited_pressure(t_end * 1.5 + 1.0, p0, pc, RATE), pc)
    moving = t_end > 0
    assert np.all(limited_pressure(t_end * 0.999, p0, pc, RATE)[moving] != pc[moving])


def test_limiter_slope_equals_rate():
    t1, t2 = 0.1, 0.3
    up = (limited_pressure(t2, 0.0, 5.0, RATE) - limited_pressure(t1, 0.0, 5.0, RATE)) / (t2 - t1)
    down = (limited_pressure(t2, 6.0, 0.5, RATE) - limited_pressure(t1, 6.0, 0.5, RATE)) / (t2 - t1)
    assert up == pytest.approx(RATE, rel=1e-12)
    assert down == pytest.approx(-RATE, rel=1e-12)
    assert limited_pressure(0.1, 0.0, 5.0, RATE) == pytest.approx(1.25, rel=1e-14)


@pytest.mark.parametrize("p0, pc", [(0.0, 5.0), (5.0, 0.0), (0.3, 0.3 + 1e-9), (6.0, 5.999999), (0.1, 0.7)])
def test_limiter_never_overshoots(p0, pc):
    dt = np.linspace(0.0, 2.0 * ramp_end(p0, pc, RATE) + 0.1, 2001)
    p = limited_pressure(dt, p0, pc, RATE)
    lo, hi = min(p0, pc), max(p0, pc)
    assert np.all((p >= lo) & (p <= hi))
    assert np.all(np.diff(p) * np.sign(pc - p0) >= 0.0)  # monotone toward the command
    assert p[0] == p0
    assert p[-1] == pc


def test_limiter_decreasing_command():
    assert limited_pressure(0.1, 5.0, 1.0, RATE) == pytest.approx(3.75, rel=1e-14)
    assert ramp_end(5.0, 1.0, RATE) == pytest.approx(0.32, rel=1e-14)
    assert limited_pressure(0.32, 5.0, 1.0, RATE) == 1.0


def test_limiter_rate_zero_passes_through():
    pc = np.array([0.0, 3.0, 6.0])
    for dt in (0.0, 1e-6, 0.5):
        np.testing.assert_array_equal(limited_pressure(dt, np.array([5.0, 0.0, 1.0]), pc, 0.0), pc)
    np.testing.assert_array_equal(ramp_end(np.array([5.0, 0.0, 1.0]), pc, 0.0), [0.0, 0.0, 0.0])


def test_limiter_per_actuator_rates():
    rate = np.array([RATE, 0.0, 2.0])
    p = limited_pressure(0.2, np.zeros(3), np.full(3, 4.0), rate)
    np.testing.assert_allclose(p, [2.5, 4.0, 0.4], rtol=1e-14)
    np.testing.assert_allclose(ramp_end(np.zeros(3), np.full(3, 4.0), rate), [0.32, 0.0, 2.0], rtol=1e-14)


def test_limiter_zero_time_keeps_start():
    np.testing.assert_array_equal(limited_pressure(0.0, np.array([1.0, 4.0]), np.array([5.0, 0.0]), RATE),
                                  [1.0, 4.0])


def test_limiter_composition():
    rng = np.random.default_rng(3)
    n = 500
    p0 = rng.uniform(0.0, 6.0, n)
    pc = rng.uniform(0.0, 6.0, n)
    rate = rng.choice([0.0, 2.0, RATE, 100.0], n)
    dt1 = rng.uniform(0.0, 0.4, n)
    dt2 = rng.uniform(0.0, 0.4, n)
    two_steps = limited_pressure(dt2, limited_pressure(dt1, p0, pc, rate), pc, rate)
    one_step = limited_pressure(dt1 + dt2, p0, pc, rate)
    np.testing.assert_allclose(two_steps, one_step, rtol=0.0, atol=1e-12)
    # Where the single step reaches the command, so do the two steps, exactly.
    reached = dt1 + dt2 >= ramp_end(p0, pc, rate) + 1e-9
    assert reached.any() and (~reached).any()
    np.testing.assert_array_equal(two_steps[reached], pc[reached])


@pytest.mark.parametrize("dt, rate, name", [(-0.1, RATE, "dt"), (0.1, -1.0, "rate"), (0.1, np.nan, "rate")])
def test_limiter_refuses_negative_time_or_rate(dt, rate, name):
    with pytest.raises(ValueError, match=name):
        limited_pressure(dt, 0.0, 1.0, rate)


def test_elastic_stiffness_is_the_derivative_of_the_elastic_force():
    from continuum_arm.model.actuation import elastic_stiffness

    l = np.linspace(-0.003, 0.068, 4001)
    h = 1e-8
    args = (1700.0, 1e6, 2000.0, 0.0, 0.065)
    numeric = (elastic_force(l + h, *args) - elastic_force(l - h, *args)) / (2 * h)
    np.testing.assert_allclose(elastic_stiffness(l, *args), numeric, rtol=1e-5, atol=1e-2)
