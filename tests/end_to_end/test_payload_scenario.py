"""The arm lifting a payload, as two FMUs connected by libcosim and as one ODE.

Oracles: the energy balance and the static equilibrium for the monolithic ODE (`coupled`); for the
co-simulation, the monolithic run with the first-order bound on the deviation that the Jacobi exchange
allows (`coupled.coupling_error_bound`), at three coupling steps; and the cross-check files of
the scenarios, data/payload_*.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from continuum_arm import ArmParameters, ContinuumArm
from continuum_arm.simulation import coupled
from continuum_arm.model import statics
from continuum_arm.simulation.coupled import coupling_error_bound, simulate_with_payload
from continuum_arm.model.payload import PayloadParameters, rest_position
from continuum_arm.scenarios import check_scenario, definitions, runner
from continuum_arm.simulation.integration import HeldInputs

WINDOW = 1.0          # s of the comparison: the 6 bar step on l33 and the snap-through of the fold at ~0.3 s
GRID = 1.0 / 256      # s, samples of the monolithic run the bound is computed on
STEPS = (2.0 ** -7, 2.0 ** -8, 2.0 ** -9)   # s, coupling steps (powers of two, whole nanoseconds)
SNAP_TIME = 0.25      # s, before l33 snaps through the fold of the tanh law (Sec. 4.3) after the 6 bar step


@pytest.fixture(scope="module")
def arm():
    return ContinuumArm(ArmParameters.prototype(), progress=False)


def _energy(arm, params: PayloadParameters, q, dq, x_m, v_m) -> float:
    """Arm (Eq. 4, 25, 26) and payload: kinetic, gravity and spring energy."""
    tip = arm.tip_positions(q)[-1]
    stretch = x_m - tip - np.array([0.0, 0.0, -params.rest_length])
    return (arm.kinetic_energy(q, dq) + arm.gravity_energy(q) + arm.elastic_energy(q)
            + 0.5 * params.m * v_m @ v_m - params.m * params.g @ x_m + 0.5 * params.k * stretch @ stretch)


def test_the_monolithic_ode_keeps_the_energy_balance(arm):
    """Along the right-hand side f of arm + payload (no inputs), the total energy changes only by the
    dampers: dE/dt = -dq^T D dq - c |v_m - v_tip|^2 (the tip and the mass feel opposite forces), at
    random states; dE/dt by central differences of E along f."""
    params = PayloadParameters()
    system = coupled.ArmPayloadODE(arm, params, 2)
    zero = HeldInputs(arm, 0.0, np.zeros(9), np.zeros(9), np.zeros(9))
    rng = np.random.default_rng(12)
    D = arm.params.per_actuator("D")
    for _ in range(3):
        q = rng.uniform(0.0, 0.04, 9)
        x = np.concatenate([q, rng.normal(0, 0.05, 9), arm.tip_positions(q)[-1] + rng.normal(0, 0.03, 3),
                            rng.normal(0, 0.5, 3)])
        f = system.rhs(0.0, x, zero)
        eps = 1e-6
        dEdt = (_energy(arm, params, *np.split(x + eps * f, [9, 18, 21]))
                - _energy(arm, params, *np.split(x - eps * f, [9, 18, 21]))) / (2 * eps)
        dq, v_m = x[9:18], x[21:]
        slip = v_m - arm.tip_velocities(q, dq)[-1]
        dissipated = dq @ (D * dq) + params.c * slip @ slip
        assert dissipated > 1e-2
        assert dEdt == pytest.approx(-dissipated, rel=1e-5)


def test_the_monolithic_ode_comes_to_rest_with_the_weight_on_the_tip(arm):
    params = PayloadParameters()
    result = simulate_with_payload(arm, params, np.array([0.0, 30.0]), np.zeros(9), np.zeros(9),
                                   mass0=rest_position(params, arm.tip_positions(np.zeros(9))[-1]) + [0.01, 0, 0])
    weight = np.zeros((3, 3))
    weight[2] = params.m * params.g
    rest = statics.equilibrium(arm, tip_forces=weight)
    assert rest.converged
    assert np.linalg.norm(result.tips[-1] - arm.tip_positions(rest.q), axis=1).max() < 1e-7
    assert np.abs(result.mass[-1] - rest_position(params, result.tips[-1, -1])).max() < 1e-7
    assert np.abs(result.force[-1] - params.m * params.g).max() < 1e-6


@pytest.fixture(scope="module")
def window_runs(arm):
    """The payload scenario's first step over WINDOW s: the monolithic run on GRID, and the two-FMU
    system in libcosim at each of STEPS (results every 2^-7 s)."""
    scenario = definitions.load_scenario("payload")
    fmu = runner.ensure_fmu(scenario, progress=False)
    t = np.arange(0.0, WINDOW + 1e-9, GRID)
    p = np.zeros((t.size, 9))
    p[:, 8] = 6.0                                      # the scenario's first event: l33 6 bar from 0 s
    mono = simulate_with_payload(arm, scenario.payload, t, np.zeros(9), np.zeros(9), p=p)
    runs = {}
    for h in STEPS:
        short = dataclasses.replace(scenario, coupling_step=h, output_interval=STEPS[0], events=scenario.events[:1])
        runs[h] = runner.run_fmu(short, fmu, stop_time=WINDOW, progress=False)
    return scenario, mono, runs


def test_the_two_fmus_agree_with_the_monolithic_ode_within_the_derived_bound(arm, window_runs):
    scenario, mono, runs = window_runs
    every = round(STEPS[0] / GRID)
    deviations = {}
    for h, result in runs.items():
        assert np.allclose(result["time"], mono.t[::every], rtol=0, atol=1e-12)
        tips = np.stack([result[f"tip[3].{a}"] for a in "xyz"], axis=1)
        deviation = np.linalg.norm(tips - mono.tips[::every, 2], axis=1)
        bound = coupling_error_bound(arm, scenario.payload, mono, h)[::every]
        assert np.all(deviation <= bound), (h, float((deviation / np.maximum(bound, 1e-300)).max()))
        # ... and no wider than it need be before the arm snaps through the fold (~0.3 s): measured 5-7 x
        before = (result["time"] > 0.0) & (result["time"] < SNAP_TIME)
        assert bound[before].max() < 10.0 * deviation[before].max(), h
        deviations[h] = deviation.max()
    # the deviation shrinks with the step (measured 45, 8.1 and 1.8 mm; first order from ~2 ms down)
    assert deviations[STEPS[0]] > 1.8 * deviations[STEPS[1]] > 1.8 ** 2 * deviations[STEPS[2]]
    assert deviations[STEPS[2]] < 3e-3                  # m, at the scenario's step
    # the mass follows too
    result = runs[STEPS[2]]
    mass = np.stack([result[f"mass.{a}"] for a in "xyz"], axis=1)
    assert np.linalg.norm(mass - mono.mass[::every], axis=1).max() < 5e-3


def test_the_payload_scenario_checks_against_its_cross_check_files():
    checks = check_scenario("payload", stop_time=2.0, progress=False)
    assert len(checks) == 1 + len(definitions.load_scenario("payload").reference)
    assert all(c.passed for c in checks), [c for c in checks if not c.passed]


@pytest.mark.parametrize("change, message", [
    ({"events": (definitions.InputEvent(3.2, "p[5]", 5.0),)}, r"the event at 3\.2 s: expected a multiple of the coupling step"),
    ({"output_interval": 1.0 / 30.0}, r"output_interval: expected a multiple of the coupling step"),
    ({"payload_section": 4}, r"payload_section = 4: expected None or a section 1\.\.3"),
])
def test_a_payload_scenario_off_the_coupling_grid_is_refused(change, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(definitions.load_scenario("payload"), **change)


def test_without_libcosim_the_payload_scenario_says_what_to_install(monkeypatch):
    import importlib.util

    scenario = definitions.load_scenario("payload")
    fmu = runner.ensure_fmu(scenario, progress=False)
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "libcosimpy" else real(name, *a))
    with pytest.raises(ValueError, match=r"runs two FMUs in OSP libcosim, which is not installed: pip install libcosimpy"):
        runner.run_fmu(scenario, fmu, stop_time=0.1, progress=False)
