"""The payload (a mass on a spring-damper at the arm's tip): the model (continuum_arm.model.payload) and its FMUs, both over the payload's C slave
(kernel/payload_slave.c): the pythonfmu FMU of `build-payload`, the standalone FMU of `build-payload --standalone`.

The model's exact step is checked against a tight numerical solution of its own acceleration, and
against physics: rest is an equilibrium, the energy decays with damping and is conserved without.
Both FMUs are built into a temporary folder once per session, and every FMU test runs on each: validated
by fmpy and the FMU Compliance Checker, run through fmpy with a fixed tip against the model.
"""
from __future__ import annotations

import math
import os
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from continuum_arm.model import payload
from continuum_arm.model.payload import PayloadParameters
from fmi_helpers import CHECKER, PAYLOAD_STEP as H, PAYLOAD_WEIGHT_Z as WEIGHT_Z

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

def test_defaults_are_the_50_g_payload():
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


# -------------------------------------------------------------------------------------------- the FMU

FMI_OK, FMI_DISCARD, FMI_ERROR = 0, 2, 3
STRAIGHT_TIP = (0.0, 0.0, 0.474)  # m, the prototype's straight tip, where the FMU's tip inputs start


@pytest.fixture(params=["pythonfmu", "standalone"])
def payload_fmu(request, payload_fmus) -> Path:
    """Each payload FMU in turn (conftest `payload_fmus`)."""
    return payload_fmus[request.param]


@pytest.fixture
def instance(payload_fmu):
    """instance(start_values=None, initialize=True) -> test_fmu.Instance of the payload FMU, freed afterwards."""
    from fmi_helpers import Instance

    made = []

    def make(start_values=None, initialize=True):
        made.append(Instance(payload_fmu, start_values or {}, initialize))
        return made[-1]

    yield make
    for inst in made:
        inst.close()


def _xyz(prefix: str, velocity: bool = False) -> list[str]:
    return [f"{prefix}.{'v' if velocity else ''}{a}" for a in "xyz"]


def test_the_fmu_validates_with_units_and_descriptions(payload_fmu):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(payload_fmu)) == []
    md = read_model_description(str(payload_fmu))
    assert md.coSimulation.modelIdentifier == "Payload"
    variables = {v.name: v for v in md.modelVariables}
    expected_units = {**dict.fromkeys(_xyz("tip") + _xyz("mass") + _xyz("mass0") + ["rest_length"], "m"),
                      **dict.fromkeys(_xyz("tip", True) + _xyz("mass", True) + _xyz("mass0", True), "m/s"),
                      **dict.fromkeys(_xyz("F"), "N"), "m": "kg", "k": "N/m", "c": "N.s/m"}
    for name, unit in expected_units.items():
        assert variables[name].unit == unit, name
    assert all(v.description for v in md.modelVariables)
    assert {v.name for v in md.modelVariables if v.causality == "input"} == set(_xyz("tip") + _xyz("tip", True))
    assert {u.variable.name for u in md.outputs} == set(
        _xyz("F") + _xyz("mass") + _xyz("mass", True))
    start = {name: float(variables[name].start) for name in _xyz("tip") + _xyz("mass0")}
    np.testing.assert_allclose([start[n] for n in _xyz("tip")], STRAIGHT_TIP, rtol=0, atol=1e-15)
    np.testing.assert_allclose([start[n] for n in _xyz("mass0")],
                               payload.rest_position(PayloadParameters(), STRAIGHT_TIP), rtol=0, atol=1e-15)


def test_the_mass_starts_at_rest_below_the_tip_and_stays(instance):
    a = instance({"tip.x": 0.02, "tip.y": -0.01, "tip.z": 0.45})  # where a connected arm's tip may be
    rest = payload.rest_position(PayloadParameters(), (0.02, -0.01, 0.45))
    np.testing.assert_allclose(a.get(_xyz("mass")), rest, rtol=0, atol=1e-15)
    np.testing.assert_allclose(a.get(_xyz("F")), (0.0, 0.0, WEIGHT_Z), rtol=0, atol=1e-12)
    rows = a.run(100, h=H)
    np.testing.assert_allclose(a.get(_xyz("mass")), rest, rtol=0, atol=1e-14)
    np.testing.assert_allclose(a.get(_xyz("F")), (0.0, 0.0, WEIGHT_Z), rtol=0, atol=1e-11)
    assert np.all(np.isfinite(rows))


def test_with_a_fixed_tip_the_fmu_oscillates_as_the_model_in_fmpy(payload_fmu):
    """A released mass in fmpy's simulate_fmu against solve_ivp of mass_acceleration over the whole run."""
    from fmpy import simulate_fmu

    params = PayloadParameters()
    tip = np.array(STRAIGHT_TIP)
    x0, v0 = payload.rest_position(params, tip) + (0.004, -0.002, 0.01), np.array([0.0, 0.05, 0.0])
    start = {"mass0_at_rest": 0.0, **dict(zip(_xyz("mass0"), x0)), **dict(zip(_xyz("mass0", True), v0))}
    stop = 0.5
    result = simulate_fmu(str(payload_fmu), stop_time=stop, step_size=H, output_interval=H, start_values=start,
                          output=_xyz("mass") + _xyz("mass", True) + _xyz("F"))
    t = result["time"]
    assert t.size == round(stop / H) + 1
    sol = solve_ivp(lambda s, y: np.concatenate([y[3:], payload.mass_acceleration(params, tip, 0 * tip, y[:3], y[3:])]),
                    (0.0, stop), np.concatenate([x0, v0]), t_eval=t, method="DOP853", rtol=SOLVER_RTOL,
                    atol=SOLVER_ATOL)
    mass = np.column_stack([result[n] for n in _xyz("mass")])
    velocity = np.column_stack([result[n] for n in _xyz("mass", True)])
    force = np.column_stack([result[n] for n in _xyz("F")])
    np.testing.assert_allclose(mass, sol.y[:3].T, rtol=0, atol=MATCH_TOL)
    np.testing.assert_allclose(velocity, sol.y[3:].T, rtol=0, atol=MATCH_TOL)
    stretch = mass - tip - (0.0, 0.0, -params.rest_length)
    np.testing.assert_allclose(force, params.k * stretch + params.c * velocity, rtol=0, atol=1e-10)
    # A real oscillation: the mass passes its rest height several times (7.1 Hz for 0.5 s), decaying.
    z = mass[:, 2] - payload.rest_position(params, tip)[2]
    assert np.count_nonzero(np.diff(np.sign(z))) >= 6
    assert np.abs(z[-50:]).max() < 0.05 * np.abs(z[:50]).max()


def test_the_fmu_state_round_trip_is_exact(instance):
    a = instance({"mass0_at_rest": 0.0, "mass0.z": 0.41, "mass0.vx": 0.1})
    a.run(5, {"tip.vz": -0.02}, h=H)
    state = a.fmu.getFMUstate()
    t_saved = a.t
    first = a.run(20, {"tip.x": 0.01}, h=H)
    a.fmu.setFMUstate(state)
    a.t = t_saved
    assert a.get(["tip.x"])[0] == 0.0  # the inputs are part of the state
    assert np.array_equal(a.run(20, {"tip.x": 0.01}, h=H), first)
    data = a.fmu.serializeFMUstate(state)
    b = instance({"k": 50.0})
    b.run(3, h=H)
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(data))
    b.t = t_saved
    assert b.get(["k"])[0] == 100.0
    assert np.array_equal(b.run(20, {"tip.x": 0.01}, h=H), first)
    a.fmu.freeFMUstate(state)


def _last_error(inst) -> str:
    errors = [m for s, m in inst.logs if s >= FMI_ERROR]
    assert errors, "no error message logged"
    return errors[-1]


@pytest.mark.parametrize("name, value", [("tip.z", math.nan), ("tip.vx", math.inf)])
def test_a_non_finite_input_is_refused_and_the_state_kept(instance, name, value):
    a = instance({"mass0_at_rest": 0.0, "mass0.z": 0.41})
    good = a.run(3, h=H)[-1]
    a.set({name: value})
    assert a.step(H) in (FMI_DISCARD, FMI_ERROR)
    unit = "m/s" if ".v" in name else "m"
    assert f"input {name} = {value!r} ({unit}): expected a finite number" in _last_error(a)
    assert np.array_equal(a.all_outputs(), good)
    a.set({name: 0.0})
    assert a.step(H) == FMI_OK  # the same instance runs on from where it was
    assert not np.array_equal(a.all_outputs(), good)


@pytest.mark.parametrize("start, expected", [
    ({"k": -1.0}, "k = -1.0: expected > 0 (N/m)"),
    ({"m": 0.0, "c": -0.5}, "c = -0.5: expected >= 0 (N s/m)"),
    ({"g[2]": math.nan}, "g[1], g[2], g[3] = (0.0, nan, -9.81): expected 3 finite numbers"),
    ({"mass0_at_rest": 0.5}, "mass0_at_rest = 0.5: expected 0 or 1"),
    ({"mass0_at_rest": 0.0, "mass0.y": math.inf}, "mass0.y = inf: expected a finite number"),
])
def test_bad_parameters_are_refused_at_initialization_and_every_step(instance, start, expected):
    from fmpy.fmi1 import FMICallException

    a = instance(initialize=False)
    a.fmu.setupExperiment(startTime=0.0)
    a.set(start)
    a.fmu.enterInitializationMode()
    with pytest.raises(FMICallException) as err:
        a.fmu.exitInitializationMode()
    assert err.value.status == FMI_ERROR
    assert "parameters refused at the end of initialization" in _last_error(a)
    assert expected in _last_error(a)
    assert a.step(H) in (FMI_DISCARD, FMI_ERROR)
    assert expected in _last_error(a)


def test_the_compliance_checker_runs_it_with_no_warning_or_error(payload_fmu, tmp_path):
    """The checker is a native host: the FMU's loader starts its recorded Python and its own package."""
    if not os.access(CHECKER, os.X_OK):
        pytest.skip(f"no FMU Compliance Checker at {CHECKER}")
    stop = 0.2
    out = tmp_path / "result.csv"
    run = subprocess.run([str(CHECKER), "-s", repr(stop), "-h", repr(H), "-o", str(out), str(payload_fmu)],
                         cwd=tmp_path, capture_output=True, text=True, timeout=300)
    log = run.stdout + run.stderr
    assert run.returncode == 0, log[-4000:]
    assert f"Simulation finished successfully at time {stop:g}" in log, log[-4000:]
    assert re.search(r"FMU reported:\s+0 warning\(s\) and error\(s\)", log), log[-4000:]
    assert re.search(r"Checker reported:\s+0 Warning\(s\)\s+0 Error\(s\)", log), log[-4000:]
    with out.open() as f:
        header = [h.strip('"') for h in f.readline().strip().split(",")]
    data = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
    assert data.shape[0] == round(stop / H) + 1
    np.testing.assert_allclose(data[:, header.index("F.z")], WEIGHT_Z, rtol=0, atol=1e-12)


def test_build_payload_command(tmp_path):
    from fmpy import read_model_description

    from continuum_arm.cli import main

    path = tmp_path / "sub" / "Heavy.fmu"
    assert main(["build-payload", "--m", "0.1", "--k", "200", "-o", str(path)]) == 0
    starts = {v.name: float(v.start) for v in read_model_description(str(path)).modelVariables if v.start}
    assert (starts["m"], starts["k"], starts["c"]) == (0.1, 200.0, 0.9)
    assert main(["build-payload", "--m", "-1", "-o", str(tmp_path / "bad.fmu")]) == 2
    assert not (tmp_path / "bad.fmu").exists()


def test_build_payload_standalone_command(tmp_path):
    from fmpy import read_model_description

    from continuum_arm.cli import main

    path = tmp_path / "Light-standalone.fmu"
    assert main(["build-payload", "--standalone", "--m", "0.02", "--rest-length", "0.1", "-o", str(path)]) == 0
    md = read_model_description(str(path))
    starts = {v.name: float(v.start) for v in md.modelVariables if v.start}
    assert (starts["m"], starts["rest_length"]) == (0.02, 0.1)
    assert md.generationTool.startswith("continuum_arm standalone FMU")
    assert main(["build-payload", "--standalone", "--python", "/usr/bin/python3", "-o", str(tmp_path / "x.fmu")]) == 2
    assert not (tmp_path / "x.fmu").exists()
