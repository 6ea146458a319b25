"""Closed-loop tip tracking (continuum_arm.control.tracking): the design's tables, the controller FMU
(kernel/controller_slave.c under fmi2.c) against an independent statement of its law, its refusals and
its episode warnings, and the loop of the controller and arm FMUs connected by OSP libcosim and by Ecos.

The loop runs once per engine, each in a Python process of its own (as in tests/hosts/test_system.py): 0.2 Hz,
the fastest reported frequency, for the 8 s hold and two laps (18 s simulated, ~5 s each).
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")

from fmpy.fmi1 import FMICallException  # noqa: E402
from requirements_of_hosts import ECOS_MISSING  # noqa: E402
from fmi_helpers import CHECKER, FMI2_DISCARD, FMI2_ERROR, FMI2_OK, FMI2_WARNING, Instance  # noqa: E402

from continuum_arm.control import design as control_design  # the fixture design is the tracking design
from continuum_arm.control import tracking
from continuum_arm.model import statics  # noqa: E402
from continuum_arm.model.actuation import BAR  # noqa: E402
from continuum_arm.cli import main  # noqa: E402
from continuum_arm.fmu import controller_slave  # noqa: E402

H = tracking.STEP
LOOP_FREQUENCY = 0.2   # Hz
LOOP_STOP = tracking.T_HOLD + 2 / LOOP_FREQUENCY   # s
# Both engines are Jacobi-type fixed-step masters exchanging the same values at exact times (a power-of-two
# step): the same trajectory up to the arm solver's rounding, as the payload system's (tests/hosts/test_system.py).
ENGINE_TOL = 1e-12     # m
# After the first lap at 0.2 Hz (measured: RMS 0.064 mm, largest 0.11 mm): the target, and a bound
# near the measured figure, so that losing the inverse dynamics (4.1 mm) or the half-step lead (0.5 mm) fails.
RMS_BOUND = 0.2e-3     # m

HOST_SCRIPT = """
import sys, time
import numpy as np
import continuum_arm.simulation.integration  # this checkout's package and compiled kernels, before the FMUs
from continuum_arm.control import tracking
engine, arm, controller, stop, out = sys.argv[1:]
start = time.perf_counter()
run = tracking.run_tracking(arm, controller, float(stop), engine)
np.savez(out, wall=time.perf_counter() - start, t=run.t, tip=run.tip, target=run.target, p=run.p,
         p_limited=run.p_limited)
"""


@pytest.fixture(scope="module")
def design(prototype_arm):
    return tracking.design(prototype_arm)


@pytest.fixture(scope="module")
def controller_fmu(design, tmp_path_factory):
    """The controller FMU of the design at LOOP_FREQUENCY (its other parameters the defaults)."""
    return tracking.build_controller_fmu(tmp_path_factory.mktemp("controller") / "Controller.fmu", design,
                                         {"frequency": LOOP_FREQUENCY})


# ------------------------------------------------------------------------------------------ the design

def test_the_table_holds_the_tip_at_rest_on_a_closed_circle(prototype_arm, design):
    """Every row is a rest pose (Eq. 58 with dq = 0 under P0) whose tip 3 is on the 25 mm circle, in a
    horizontal plane below the straight tip, starting where the arm comes to rest from straight under
    P_START; the rows close on themselves (the last step back to the first is no larger than the others)."""
    targets = design.targets
    np.testing.assert_allclose(np.linalg.norm(targets - design.centre, axis=1), tracking.RADIUS, rtol=1e-12)
    assert np.ptp(targets[:, 2]) == 0.0 and targets[0, 2] < 0.474
    start = control_design.rest_from_straight(prototype_arm, tracking.P_START)
    np.testing.assert_allclose(targets[0], start.tips[2], atol=1e-12)
    for q, p, x in zip(design.q, design.p0, targets):
        assert np.abs(statics.residual(prototype_arm, q, p=p)).max() < 1e-6
        assert np.linalg.norm(prototype_arm.tip_positions(q)[2] - x) <= tracking.PATH_TOL
    steps = np.linalg.norm(np.diff(np.vstack([design.p0, design.p0[:1]]), axis=0), axis=1)
    assert steps[-1] <= 1.5 * np.median(steps)


def test_the_inverse_dynamics_terms_are_eq_58_along_the_path(prototype_arm, design):
    """P1 = D q'/A and P2 = (M q'' + C(q, q') q')/A, q' in the phase (laps): against the derivatives of
    the table's rest poses by Fourier series (exact for a trigonometric polynomial; the central differences
    of the design are within 2 % of it for a path this smooth)."""
    m = design.q.shape[0]
    k = np.fft.fftfreq(m, 1.0 / m)   # harmonics per lap
    spectrum = np.fft.fft(design.q, axis=0)
    d1 = np.real(np.fft.ifft(2j * np.pi * k[:, None] * spectrum, axis=0))
    d2 = np.real(np.fft.ifft(-(2 * np.pi * k[:, None]) ** 2 * spectrum, axis=0))
    area = prototype_arm.params.per_actuator("area") * BAR
    D = prototype_arm.params.per_actuator("D")
    np.testing.assert_allclose(design.p1, D * d1 / area, atol=0.02 * np.abs(D * d1 / area).max())
    p2 = np.array([prototype_arm.mass_matrix(q) @ a + prototype_arm.coriolis_force(q, v)
                   for q, v, a in zip(design.q, d1, d2)]) / area
    np.testing.assert_allclose(design.p2, p2, atol=0.02 * np.abs(p2).max())


def test_the_gain_is_the_pseudo_inverse_of_the_static_gain_at_the_centre(prototype_arm, design):
    """G = d tip3/dp of the linear model at the centre (-C A^-1 B) equals the linearized statics' J K_t^-1 A
    there; Gp is its pseudo-inverse: G Gp = I."""
    middle = control_design.pressures_along(prototype_arm, 3, design.centre[None],
                                            start=(design.p0[0], design.q[0]))
    q, p = middle.q[0], middle.p[0]
    G = tracking.static_gain(prototype_arm, q, p)
    area = prototype_arm.params.per_actuator("area") * BAR
    J = prototype_arm.tip_jacobian(q, 2)
    np.testing.assert_allclose(G, J @ np.linalg.solve(statics.tangent_stiffness(prototype_arm, q), np.diag(area)),
                               rtol=1e-8, atol=1e-12)
    # the centre's rest pose found again here from the first row, not from the straight pose's: to 1e-6
    np.testing.assert_allclose(G @ design.gain, np.eye(3), atol=1e-6)
    np.testing.assert_allclose(design.gain, np.linalg.pinv(G), rtol=1e-6)


def test_design_refuses_bad_arguments(prototype_arm):
    with pytest.raises(ValueError, match="radius = -0.01"):
        tracking.design(prototype_arm, radius=-0.01)
    with pytest.raises(ValueError, match="points = 4"):
        tracking.design(prototype_arm, points=4)


# ---------------------------------------------------------------------------------- the controller FMU

def _law(design, t, tip, integral, settings, h=H):
    """The controller's outputs after doStep(t, h) (controller_slave.h), stated again: the error at t,
    the integral over the step, the feedforward at t + 3h/2, the target at t + h; no limits reached."""
    def at(time):
        tau = time - settings["t_hold"]
        phase, w = max(tau, 0.0) * settings["frequency"], settings["frequency"] if tau >= 0 else 0.0
        s = (phase % 1.0) * len(design.targets)
        j, a = int(s), s - int(s)
        row = [np.vstack([x, x[:1]]) for x in (design.targets, design.p0, design.p1, design.p2)]
        r, p0, p1, p2 = ((1 - a) * x[j] + a * x[j + 1] for x in row)
        return r, p0 + settings["dynamics"] * (w * p1 + w * w * p2)
    e = at(t)[0] - tip
    on = t >= settings["t_hold"]
    integral = integral + (h * e if on else 0.0)
    p = at(t + 1.5 * h)[1] + (design.gain @ (settings["Kp"] * e + settings["Ki"] * integral) if on else 0.0)
    return p, at(t + h)[0], integral


def test_the_controller_fmu_follows_its_law(design, controller_fmu):
    """20 steps across the end of the hold and the table's rows, the tip inputs off the target: every
    pressure and target output as `_law` states it."""
    settings = {"frequency": 0.7, "t_hold": 5 * H, "Kp": 0.3, "Ki": 2.0, "rate_limit": 0.0, "dynamics": 1.0}
    c = Instance(controller_fmu, settings)
    p_names = [f"p[{k}]" for k in range(1, 10)]
    target_names = [f"target.{a}" for a in "xyz"]
    np.testing.assert_allclose(c.get(p_names), design.p0[0], rtol=1e-15)   # without a rate limit, p_ff(0)
    rng = np.random.default_rng(3)
    integral = np.zeros(3)
    for k in range(20):
        tip = design.targets[0] + rng.normal(scale=2e-3, size=3)
        c.set(dict(zip([f"tip.{a}" for a in "xyz"], tip)))
        assert c.step(H) == FMI2_OK, c.errors()
        p, r, integral = _law(design, k * H, tip, integral, {**settings, "p_max": 9.0})
        np.testing.assert_allclose(c.get(p_names), p, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(c.get(target_names), r, rtol=0, atol=1e-15)
    assert not c.errors()


def test_clipping_and_the_rate_limit_are_logged_once_per_episode(design, controller_fmu):
    """From 0 the commands ramp by rate_limit h per step (the limit binds: one warning), then hold; a
    p_max below some of them clips them (one warning, however many steps it lasts)."""
    c = Instance(controller_fmu, {"p_max": 4.0, "t_hold": 100.0})
    p_names = [f"p[{k}]" for k in range(1, 10)]
    assert np.array_equal(c.get(p_names), np.zeros(9))
    c.set({f"tip.{a}": x for a, x in zip("xyz", design.targets[0])})
    rows = np.array([c.run(1, h=H)[0] for _ in range(40)])
    commands = rows[:, :9]
    expected = np.minimum.outer(12.5 * H * np.arange(1, 41), np.minimum(design.p0[0], 4.0))
    np.testing.assert_allclose(commands, expected, rtol=1e-12)
    warnings = [m for s, m in c.logs if s == FMI2_WARNING]
    assert len(warnings) == 2, warnings
    assert warnings[0].startswith("t = 0.0 s: pressure commands beyond [0, p_max = 4.0 bar], clipped: p[1] = 4.8")
    assert "logged once per episode" in warnings[0]
    assert warnings[1].startswith("t = 0.0 s: the rate limit of 12.5 bar/s binds: p[1] = 4.8")


@pytest.mark.parametrize("name, value, text", [
    ("Kp", -1.0, "Kp = -1.0: expected a finite number >= 0"), ("p_max", 0.0, "p_max = 0.0: expected a finite "
     "number > 0 (bar)"), ("dynamics", 0.5, "dynamics = 0.5: expected 0 or 1"),
    ("frequency", float("nan"), "frequency = nan: expected a finite number >= 0 (Hz)")])
def test_a_bad_parameter_is_refused_with_fmi2error_and_a_message(controller_fmu, name, value, text):
    c = Instance(controller_fmu, {name: value})
    assert c.init_status == FMI2_ERROR
    assert text in c.errors(), c.errors()
    assert c.step(H) == FMI2_DISCARD and text in c.logs[-1][1]


def test_a_bad_input_or_an_output_set_is_refused_with_a_message(controller_fmu):
    c = Instance(controller_fmu)
    c.set({"tip.y": float("nan")})
    assert c.step(H) == FMI2_DISCARD
    assert "input tip.y = nan (m): expected a finite number" in c.logs[-1][1]
    with pytest.raises(FMICallException) as info:
        c.set({"p[2]": 1.0})
    assert info.value.status == FMI2_ERROR and "p[2] is an output" in c.logs[-1][1]


def test_the_controller_fmu_interface(design, controller_fmu):
    md = fmpy.read_model_description(str(controller_fmu))
    variables = {v.name: v for v in md.modelVariables}
    assert [v.name for v in md.modelVariables] == [v.name for v in controller_slave.variables(9)]
    assert {n for n, v in variables.items() if v.causality == "input"} == {"tip.x", "tip.y", "tip.z"}
    assert [n for n, v in variables.items() if v.causality == "output"] == \
        [f"p[{k}]" for k in range(1, 10)] + ["target.x", "target.y", "target.z"]
    assert float(variables["frequency"].start) == LOOP_FREQUENCY and variables["Ki"].unit == "1/s"
    assert float(variables["tip.z"].start) == pytest.approx(design.targets[0, 2], abs=1e-15)   # 16 digits written
    with pytest.raises(ValueError, match="'gain'"):
        controller_slave.start_values((0, 0, 0), {"gain": 1.0})


def test_the_compliance_checker_runs_it_with_no_error(controller_fmu, tmp_path):
    """Its only messages: the one warning of the rate limit binding from 0 at the start."""
    if not os.access(CHECKER, os.X_OK):
        pytest.skip(f"no FMU Compliance Checker at {CHECKER}")
    run = subprocess.run([str(CHECKER), "-s", "1.0", "-h", repr(H), "-o", str(tmp_path / "out.csv"),
                          str(controller_fmu)], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    log = run.stdout + run.stderr
    assert run.returncode == 0, log[-4000:]
    assert "Simulation finished successfully at time 1" in log, log[-4000:]
    assert re.search(r"FMU reported:\s+1 warning\(s\) and error\(s\)", log), log[-4000:]
    assert re.search(r"Checker reported:\s+0 Warning\(s\)\s+0 Error\(s\)", log), log[-4000:]
    assert "the rate limit of 12.5 bar/s binds" in log


# ------------------------------------------------------------------------------------------- the loop

def _start(engine: str, arm_fmu: Path, controller: Path, folder: Path) -> subprocess.Popen:
    folder.mkdir(parents=True, exist_ok=True)
    return subprocess.Popen([sys.executable, "-c", HOST_SCRIPT, engine, str(arm_fmu), str(controller),
                             repr(LOOP_STOP), str(folder / "run.npz")], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


@pytest.fixture(scope="module")
def loop_runs(standalone_fmu, controller_fmu, tmp_path_factory):
    """engine -> the recorded run (np.load of its npz), both engines running at once."""
    folder = tmp_path_factory.mktemp("loop")
    engines = ("libcosim",) + (("ecos",) if ECOS_MISSING is None else ())
    procs = {e: _start(e, standalone_fmu, controller_fmu, folder / e) for e in engines}
    runs = {}
    for engine, proc in procs.items():
        out, _ = proc.communicate(timeout=600)
        assert proc.returncode == 0, f"{engine}:\n{out[-4000:]}"
        runs[engine] = dict(np.load(folder / engine / "run.npz"))
        runs[engine]["log"] = out
    return runs


def test_the_loop_tracks_the_circle_within_the_target(loop_runs):
    run = loop_runs["libcosim"]
    error = np.linalg.norm(run["target"] - run["tip"], axis=1)
    after = run["t"] >= tracking.T_HOLD + 1 / LOOP_FREQUENCY
    rms = np.sqrt(np.mean(error[after] ** 2))
    assert rms <= min(RMS_BOUND, tracking.RMS_TARGET), rms
    # the arm's rate limiter output is the controller's command: the arm's limiter never binds beyond it
    np.testing.assert_allclose(run["p_limited"][1:], run["p"][:-1], rtol=0, atol=1e-12)
    assert "the rate limit of 12.5 bar/s binds" in run["log"]


@pytest.mark.skipif(ECOS_MISSING is not None, reason=f"Ecos cannot run here: {ECOS_MISSING}")
def test_libcosim_and_ecos_run_the_same_loop(loop_runs):
    a, b = loop_runs["libcosim"], loop_runs["ecos"]
    np.testing.assert_array_equal(a["t"], b["t"])
    for name in ("tip", "target", "p", "p_limited"):
        np.testing.assert_allclose(a[name], b[name], rtol=0, atol=ENGINE_TOL, err_msg=name)


# --------------------------------------------------------------------------------------- the command

def test_summary_is_the_rms_and_largest_error_after_the_first_lap():
    t = np.arange(0, 12.0 + H / 2, H)
    target = np.zeros((t.size, 3))
    tip = np.zeros((t.size, 3))
    tip[:, 1] = np.where(t >= 8.0 + 2.0, 1e-3 * np.sin(t), 5.0)   # large before t_hold + 1/f = 10 s
    run = tracking.TrackingRun("test", t, tip, target, np.zeros((t.size, 9)), np.zeros((t.size, 9)))
    s = tracking.summary(run, 0.5, t_hold=8.0)
    after = t >= 10.0
    assert s["rms"] == pytest.approx(np.sqrt(np.mean((1e-3 * np.sin(t[after])) ** 2)), rel=1e-12)
    assert s["max"] == pytest.approx(np.abs(1e-3 * np.sin(t[after])).max(), rel=1e-12) and s["from"] == 10.0


@pytest.mark.parametrize("argv, text", [(["--set", "Kp"], "--set 'Kp': expected NAME=NUMBER"),
                                        (["--set", "gain=2"], "not parameters of the controller"),
                                        (["--laps", "1"], "--laps 1: expected 2 or more")])
def test_tracking_command_refuses_bad_options(argv, text, capsys):
    assert main(["tracking", *argv]) == 2
    assert text in capsys.readouterr().err
