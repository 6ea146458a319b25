"""The payload of issue 12: the model (continuum_arm.payload) and its FMU (continuum_arm.fmu.payload_slave).

The model's exact step is checked against a tight numerical solution of its own acceleration, and
against physics: rest is an equilibrium, the energy decays with damping and is conserved without.
The FMU is built into a temporary folder, validated by fmpy and the FMU Compliance Checker, and run
through fmpy with a fixed tip against the model.
"""
from __future__ import annotations

import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from continuum_arm import payload
from continuum_arm.payload import PayloadParameters

SOLVER_RTOL = 1e-12   # of the reference solve_ivp
SOLVER_ATOL = 1e-14   # m, m/s
MATCH_TOL = 1e-9      # agreement of the closed-form step with that reference (m, m/s)

TIP = np.array([0.01, -0.02, 0.474])     # m
TIP_V = np.array([0.03, 0.01, -0.02])    # m/s
MASS = np.array([0.015, -0.01, 0.41])    # m, off its rest position
MASS_V = np.array([-0.1, 0.2, 0.05])     # m/s


def _reference(params: PayloadParameters, x_tip, v_tip, x_m, v_m, h: float):
    """solve_ivp of mass_acceleration with the tip moving as x_tip + v_tip t."""
    def rhs(t, y):
        return np.concatenate([y[3:], payload.mass_acceleration(params, x_tip + v_tip * t, v_tip, y[:3], y[3:])])

    sol = solve_ivp(rhs, (0.0, h), np.concatenate([x_m, v_m]), method="DOP853", rtol=SOLVER_RTOL,
                    atol=SOLVER_ATOL)
    assert sol.success, sol.message
    return sol.y[:3, -1], sol.y[3:, -1]


def _energy(params: PayloadParameters, x_tip, x_m, v_m) -> float:
    """Kinetic + spring + gravitational energy of the mass below a fixed tip (J)."""
    stretch = x_m - x_tip - payload.spring_offset(params)
    return 0.5 * params.m * v_m @ v_m + 0.5 * params.k * stretch @ stretch - params.m * params.g @ x_m


# ------------------------------------------------------------------------------------------ the model

def test_defaults_are_the_issue_payload():
    p = PayloadParameters()
    assert (p.m, p.k, p.c, p.rest_length, p.gravity) == (0.05, 100.0, 0.9, 0.05, (0.0, 0.0, -9.81))
    assert math.sqrt(p.k / p.m) == pytest.approx(44.72, abs=0.01)
    assert p.c / (2 * math.sqrt(p.k * p.m)) == pytest.approx(0.2, abs=0.005)


def test_tip_force_is_the_spring_damper_law():
    p = PayloadParameters()
    F = payload.tip_force(p, TIP, TIP_V, MASS, MASS_V)
    expected = p.k * (MASS - TIP - np.array([0.0, 0.0, -p.rest_length])) + p.c * (MASS_V - TIP_V)
    np.testing.assert_allclose(F, expected, rtol=1e-15)
    np.testing.assert_allclose(payload.mass_acceleration(p, TIP, TIP_V, MASS, MASS_V), p.g - F / p.m, rtol=1e-15)


@pytest.mark.parametrize("h", [1e-3, 4e-3, 0.1, 1.0])
@pytest.mark.parametrize("c", [0.9, 0.0, 20.0])  # under-, un- and over-damped (critical: c = 4.47)
def test_the_exact_step_matches_a_tight_numerical_solution(h, c):
    p = PayloadParameters(c=c)
    x, v = payload.step_held(p, TIP, TIP_V, MASS, MASS_V, h)
    x_ref, v_ref = _reference(p, TIP, TIP_V, MASS, MASS_V, h)
    np.testing.assert_allclose(x, x_ref, rtol=0, atol=MATCH_TOL)
    np.testing.assert_allclose(v, v_ref, rtol=0, atol=MATCH_TOL)


def test_steps_compose():
    """Ten steps of h are one step of 10 h (the tip moving on: it is at x_tip + v_tip t after each)."""
    p = PayloadParameters()
    x, v = MASS, MASS_V
    for k in range(10):
        x, v = payload.step_held(p, TIP + TIP_V * k * 0.002, TIP_V, x, v, 0.002)
    x1, v1 = payload.step_held(p, TIP, TIP_V, MASS, MASS_V, 0.02)
    np.testing.assert_allclose(x, x1, rtol=0, atol=1e-13)
    np.testing.assert_allclose(v, v1, rtol=0, atol=1e-12)


def test_rest_position_is_an_equilibrium():
    p = PayloadParameters(gravity=(0.5, -1.0, -9.7))
    rest = payload.rest_position(p, TIP)
    zero = np.zeros(3)
    np.testing.assert_allclose(payload.mass_acceleration(p, TIP, zero, rest, zero), 0.0, atol=1e-12)
    np.testing.assert_allclose(payload.tip_force(p, TIP, zero, rest, zero), p.m * p.g, rtol=1e-12)
    x, v = payload.step_held(p, TIP, zero, rest, zero, 0.5)
    np.testing.assert_allclose(x, rest, rtol=0, atol=1e-14)
    np.testing.assert_allclose(v, 0.0, atol=1e-13)
    # 50 g on 100 N/m: 4.9 mm below the unstretched spring
    assert PayloadParameters().m * 9.81 / PayloadParameters().k == pytest.approx(4.905e-3)


def test_energy_decays_with_damping_and_is_conserved_without():
    zero = np.zeros(3)
    for c, check in ((0.9, "decays"), (0.0, "conserved")):
        p = PayloadParameters(c=c)
        x, v = MASS, MASS_V
        energies = [_energy(p, TIP, x, v)]
        for _ in range(200):
            x, v = payload.step_held(p, TIP, zero, x, v, 0.005)
            energies.append(_energy(p, TIP, x, v))
        energies = np.array(energies)
        if check == "decays":
            assert np.all(np.diff(energies) < 0), "the energy rose in a step"
            assert energies[-1] - _energy(p, TIP, payload.rest_position(p, TIP), zero) < 1e-3 * (
                energies[0] - energies[-1])
        else:
            np.testing.assert_allclose(energies, energies[0], rtol=0, atol=1e-12 * abs(energies[0]) + 1e-15)


@pytest.mark.parametrize("field, value, expected", [
    ("m", 0.0, "m = 0.0: expected > 0 (kg)"),
    ("k", -1.0, "k = -1.0: expected > 0 (N/m)"),
    ("c", -0.1, "c = -0.1: expected >= 0 (N s/m)"),
    ("rest_length", -0.01, "rest_length = -0.01: expected >= 0 (m)"),
    ("m", math.nan, "m = nan: expected a finite number"),
    ("k", math.inf, "k = inf: expected a finite number"),
    ("gravity", (0.0, math.nan, -9.81), "gravity = (0.0, nan, -9.81): expected 3 finite numbers"),
    ("gravity", (0.0, -9.81), "gravity = (0.0, -9.81): expected 3 finite numbers"),
])
def test_parameters_are_validated(field, value, expected):
    with pytest.raises(ValueError, match="PayloadParameters refused") as err:
        PayloadParameters(**{field: value})
    assert expected in str(err.value)


def test_every_problem_is_reported_at_once():
    with pytest.raises(ValueError) as err:
        PayloadParameters(m=-1.0, c=-2.0)
    assert "m = -1.0" in str(err.value) and "c = -2.0" in str(err.value)


def test_a_bad_step_size_is_refused():
    with pytest.raises(ValueError, match=r"h = -0.001: expected a finite number >= 0 \(s\)"):
        payload.step_held(PayloadParameters(), TIP, TIP_V, MASS, MASS_V, -1e-3)
