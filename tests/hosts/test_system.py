"""The arm and the payload as one system, connected by the engines: OSP libcosim and Ecos (continuum_arm.cosim.system).

Every engine runs in a Python process of its own, as in tests/hosts/test_hosts.py (an engine that crashes then
fails one test with its output); those processes import this checkout's `continuum_arm` before they load
the FMUs, so both slaves run this checkout's code.

The engines: libcosim and Ecos through their Python APIs, and the `ecos` program (a native host) on an SSP
of the system; its CSV has 6 decimals, so it agrees with the others to that rounding only.

Two runs per engine on a grid of 1/256 s (3.9 ms, a power of two: every engine's times are exact, see
`continuum_arm.cosim.hosts`): the arm at rest with zero pressures (1 s), where the mass must settle with its
weight on the tip, and a bend (p[9] = 3 bar from 0 s, 0.5 s), where everything moves. Both engines are
Jacobi-type fixed-step masters (see `continuum_arm.cosim.system`): they must run the same trajectory.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmi_helpers import finish_host

from continuum_arm.cosim import hosts, system
from continuum_arm.model import payload, statics
from continuum_arm.model.payload import PayloadParameters
from requirements_of_hosts import ECOS_MISSING

STEP = 1.0 / 256.0   # s, communication step (a power of two: exact times in both engines)
ENGINES = ("libcosim",) + (("ecos", "ecos_cli") if ECOS_MISSING is None else ())  # Ecos needs libtbb.so.12
IN_DOUBLES = tuple(e for e in ENGINES if e != "ecos_cli")  # the engines whose results are not rounded
SCENARIOS = {
    "rest": ([], 1.0),                                    # zero pressures: the arm and the mass settle
    "bend": ([hosts.InputEvent(0.0, "p[9]", 3.0)], 0.5),  # the rate limiter ramps p[9] to 3 bar in 0.24 s
}
ENGINE_TOL = 1e-12   # m, m/s, N: between the engines (both Jacobi, the same exchanged values, exact times)
SHORT = 32 * STEP    # s, the runs that must be refused before they start
PARALLEL = 2         # engine processes at a time (this machine has 2 cores)
CSV_ROUNDING = 5e-7  # half the last digit of the ecos CSV (6 decimals), in its units
PAYLOAD = PayloadParameters()
WEIGHT = PAYLOAD.m * PAYLOAD.g  # N, (0, 0, -0.4905): the force on the tip of a mass at rest
# At rest after 1 s. The arm starts straight, q = 0, at its lower length limits (lmin = 0), where the tanh
# law (Sec. 4.3) is stiff: it sags by 4.8 um in a few ms under its weight and the payload's, which sets the
# mass swinging; the force's transient peaks at 2.1e-3 N from the weight (measured) and decays with the
# mass's damping as exp(-zeta omega t) = exp(-8.9 t), to 1.3e-4 of that, 3e-7 N, in 1 s (measured:
# 7e-8 N). The pose then is the arm's static equilibrium under the weight on its tip
# (`statics.equilibrium`): the force's remainder over the tanh law's stiffness (~5e5 N/m) is 1e-13 m,
# far below the weight's own effect on q, 3.3e-7 m.
REST_FORCE_TOL = 1e-6    # N
REST_Q_TOL = 1e-10       # m, from the equilibrium under the weight (measured: 5e-14 m)

HOST_SCRIPT = """
import dataclasses, json, sys, time
import numpy as np
import continuum_arm.simulation.integration  # this checkout's package and compiled kernels, before the FMUs
from continuum_arm.cosim import hosts, system
engine, arm, payload, events, stop, step, out, workdir = sys.argv[1:]
events = [hosts.InputEvent(*e) for e in json.loads(events)]
extra = {"workdir": workdir} if engine == "ecos_cli" else {}
start = time.perf_counter()
run = getattr(system, "run_system_" + engine)(arm, payload, events, float(stop), float(step), **extra)
wall = time.perf_counter() - start
np.savez(out, wall=wall, **{f.name: getattr(run, f.name) for f in dataclasses.fields(run) if f.name != "log"})
"""


@pytest.fixture(scope="session")
def system_fmus(arm_fmu, payload_fmus) -> tuple[Path, Path]:
    """The prototype's FMU (order 11) of each kind in turn (tests/conftest.py) and the payload's of the
    same kind (its folder is named after its kind)."""
    return arm_fmu, payload_fmus[arm_fmu.parent.name]


def _start(engine: str, scenario: str, fmus: tuple[Path, Path], folder: Path) -> subprocess.Popen:
    events, stop = SCENARIOS[scenario]
    folder.mkdir(parents=True, exist_ok=True)
    args = [sys.executable, "-c", HOST_SCRIPT, engine, str(fmus[0]), str(fmus[1]),
            json.dumps([list(e) for e in events]), repr(stop), repr(STEP), str(folder / "run.npz"),
            str(folder / "ecos")]
    with (folder / "log.txt").open("w") as log:  # the child keeps its own copy of the descriptor
        return subprocess.Popen(args, cwd=folder, stdout=log, stderr=subprocess.STDOUT, text=True)


@pytest.fixture(scope="module")
def runs(system_fmus, tmp_path_factory) -> dict[tuple[str, str], dict[str, np.ndarray]]:
    """Every scenario in every engine, keyed by (engine, scenario); PARALLEL processes at a time."""
    root = tmp_path_factory.mktemp("system_runs")
    out, running = {}, []

    def finish() -> None:
        (engine, scenario), proc = running.pop(0)
        out[engine, scenario] = finish_host(proc, f"{engine} ({scenario})", root / f"{engine}_{scenario}")

    for job in [(engine, scenario) for scenario in SCENARIOS for engine in ENGINES]:
        if len(running) == PARALLEL:
            finish()
        running.append((job, _start(*job, system_fmus, root / f"{job[0]}_{job[1]}")))
    while running:
        finish()
    print("wall times:", ", ".join(f"{e} {s}: {r['wall']:.2f} s" for (e, s), r in out.items()))
    return out


# ---------------------------------------------------------------------------------------- the runs

def test_every_engine_runs_the_whole_grid(runs):
    for (engine, scenario), run in runs.items():
        n = round(SCENARIOS[scenario][1] / STEP)
        np.testing.assert_allclose(run["t"], np.arange(n + 1) * STEP, rtol=0, atol=1e-12)
        assert run["q"].shape == (n + 1, 9) and run["tips"].shape == (n + 1, 3, 3), engine
        for key in ("tip_velocity", "mass", "mass_velocity", "force"):
            assert run[key].shape == (n + 1, 3), (engine, key)
            assert np.all(np.isfinite(run[key])), (engine, scenario, key)
        assert int(run["section"]) == 3


@pytest.mark.parametrize("engine", ENGINES[1:] or [pytest.param("ecos", marks=pytest.mark.skip(ECOS_MISSING))])
def test_the_engines_run_the_same_trajectory(runs, engine):
    """Ecos (API and program) against libcosim: equal in doubles, within the CSV's rounding for the program."""
    tol = ENGINE_TOL + (CSV_ROUNDING if engine == "ecos_cli" else 0.0)
    report = []
    for scenario in SCENARIOS:
        a, b = runs["libcosim", scenario], runs[engine, scenario]
        for key in ("q", "tips", "tip_velocity", "mass", "mass_velocity", "force"):
            diff = float(np.abs(a[key] - b[key]).max())
            report.append(f"{scenario} {key}: {diff:.1e}")
            assert diff <= tol, f"libcosim and {engine} differ by {diff:.3g} in {key} ({scenario})"
    print(f"libcosim - {engine}:", "; ".join(report))


@pytest.fixture(scope="module")
def pairs(pythonfmu_fmu, standalone_fmu, payload_fmus, tmp_path_factory) -> dict[str, dict[str, np.ndarray]]:
    """The bend in libcosim with the arm and the payload both pythonfmu, and both standalone (C only)."""
    root = tmp_path_factory.mktemp("system_pairs")
    arms = {"pythonfmu": pythonfmu_fmu, "standalone": standalone_fmu}
    procs = {kind: _start("libcosim", "bend", (arm, payload_fmus[kind]), root / kind) for kind, arm in arms.items()}
    return {kind: finish_host(proc, f"libcosim, both FMUs {kind} (bend)", root / kind) for kind, proc in procs.items()}


def test_both_fmus_standalone_run_the_pythonfmu_pairs_trajectory_bitwise(pairs):
    """The same C slaves run in both pairs, so every exchanged value is the same double."""
    a, b = pairs["pythonfmu"], pairs["standalone"]
    for key in ("t", "q", "tips", "tip_velocity", "mass", "mass_velocity", "force"):
        assert np.array_equal(a[key], b[key]), f"{key}: the pairs differ by {np.abs(a[key] - b[key]).max():.3g}"
    assert np.abs(b["force"] - WEIGHT).max() > 0.1, "the bend moved nothing"


@pytest.mark.parametrize("engine", IN_DOUBLES)
def test_the_payload_sees_the_tip_of_the_previous_communication_point(runs, engine):
    """The engine's exchange, checked from outside: the force at t_k is the spring-damper's with the mass
    at t_k and the tip the payload was given at t_(k-1), moved on at its velocity for h (Jacobi: both FMUs
    step from t_(k-1) with each other's outputs at t_(k-1))."""
    run = runs[engine, "bend"]
    tip, v_tip = run["tips"][:, 2], run["tip_velocity"]
    expected = payload.tip_force(PAYLOAD, tip[:-1] + v_tip[:-1] * STEP, v_tip[:-1], run["mass"][1:],
                                 run["mass_velocity"][1:])
    np.testing.assert_allclose(run["force"][1:], expected, rtol=0, atol=1e-9)
    assert np.abs(run["force"] - WEIGHT).max() > 0.1, "the bend moved nothing"


@pytest.mark.parametrize("engine", IN_DOUBLES)
def test_the_mass_starts_at_rest_below_the_arms_tip(runs, engine):
    """Initialization passes the arm's tip to the payload before it places its mass."""
    for scenario in SCENARIOS:
        run = runs[engine, scenario]
        np.testing.assert_allclose(run["mass"][0], payload.rest_position(PAYLOAD, run["tips"][0, 2]), rtol=0,
                                   atol=1e-15)
        np.testing.assert_allclose(run["force"][0], WEIGHT, rtol=0, atol=1e-12)


@pytest.mark.parametrize("engine", ENGINES)
def test_with_zero_pressures_the_system_settles_with_the_weight_on_the_tip(runs, engine):
    run = runs[engine, "rest"]
    rounding = CSV_ROUNDING if engine == "ecos_cli" else 0.0
    np.testing.assert_allclose(run["force"][-1], WEIGHT, rtol=0, atol=REST_FORCE_TOL + rounding)
    assert np.abs(run["force"][:20] - WEIGHT).max() > 10 * REST_FORCE_TOL, "no transient: nothing was at stake"
    np.testing.assert_allclose(run["mass"][-1], payload.rest_position(PAYLOAD, run["tips"][-1, 2]), rtol=0,
                               atol=REST_FORCE_TOL / PAYLOAD.k + 2 * rounding)


@pytest.mark.parametrize("engine", IN_DOUBLES)
def test_at_rest_the_arm_holds_the_weight_as_its_statics_say(runs, engine, prototype_arm):
    """The force reached the arm: its pose is the static equilibrium under the weight on tip 3, not the
    one without (statics.equilibrium, an independent solver of G + K q = J^T F)."""
    q = runs[engine, "rest"]["q"][-1]
    loaded = statics.equilibrium(prototype_arm, tip_forces=[[0.0] * 3, [0.0] * 3, WEIGHT])
    free = statics.equilibrium(prototype_arm)
    assert loaded.converged and free.converged
    np.testing.assert_allclose(q, loaded.q, rtol=0, atol=REST_Q_TOL)
    assert np.abs(free.q - loaded.q).max() > 1000 * REST_Q_TOL


# ------------------------------------------------------------------------------------ refusals

def test_fmus_without_the_coupling_ports_are_refused_before_any_engine_runs(system_fmus):
    arm, _ = system_fmus
    with pytest.raises(ValueError, match="the FMUs cannot be connected") as err:
        system.run_system_libcosim(arm, arm, [], SHORT, STEP)  # the arm is no payload
    assert "tip.x is missing, expected an input" in str(err.value)
    assert "F.x is missing, expected an output" in str(err.value)


def test_a_section_outside_the_arm_is_refused(system_fmus):
    for section in (0, 4, 2.0):
        with pytest.raises(ValueError, match=rf"section = {section!r}: expected a section of the arm, 1 \.\.\. 3"):
            system.run_system_ecos(*system_fmus, [], SHORT, STEP, section=section)


def test_events_on_connected_inputs_are_refused(system_fmus):
    with pytest.raises(ValueError, match=r"'tip\[3\]\.Fz' is connected to the payload FMU's output payload\.F\.z"):
        system.run_system_libcosim(*system_fmus, [hosts.InputEvent(0.0, "tip[3].Fz", 1.0)], SHORT, STEP)


def test_the_connection_table_couples_the_chosen_section():
    links = system.connections(2)
    assert len(links) == 9 and len(set(links)) == 9
    assert (system.ARM, "tip[2].vy", system.PAYLOAD, "tip.vy") in links
    assert (system.PAYLOAD, "F.z", system.ARM, "tip[2].Fz") in links
