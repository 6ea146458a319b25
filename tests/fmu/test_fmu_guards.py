"""The FMUs' guards through fmpy's FMU2Slave, on both kinds (tests/conftest.py `arm_fmu`): range guards
whose warnings reach a host that did not ask for debug logging, the refusal of a state outside the modal
kinematics' domain, and random FMI call sequences (never fmi2Fatal, the statuses FMI 2.0 asks for, the
process survives)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from fmi_helpers import FMI2_DISCARD as DISCARD, FMI2_ERROR as ERROR, FMI2_OK as OK, FMI2_WARNING as WARNING, H, Instance

SEQUENCES = 300       # random call sequences
CALLS = 14            # calls per sequence


@pytest.fixture
def fmu(arm_fmu) -> Path:
    return arm_fmu


def host(fmu: Path) -> Instance:
    """An initialized instance with debug logging OFF, as a host that did not ask for it."""
    return Instance(fmu, debug_logging=False)


def messages(inst: Instance, status: int) -> list[str]:
    return [m for s, m in inst.logs if s == status]


def step(inst: Instance, **inputs: float) -> int:
    """Set inputs (p_9 for p[9]) and make one step; the FMI status."""
    inst.set({name.replace("_", "[") + "]": value for name, value in inputs.items()})
    return inst.step()


def test_a_pressure_in_pascals_is_warned_once_per_excursion_without_debug_logging(fmu):
    inst = host(fmu)
    assert step(inst, p_9=6e5) == OK and step(inst, p_9=6e5) == OK
    warned = [m for m in messages(inst, WARNING) if "p[9] = 600000 bar" in m]
    assert len(warned) == 1 and "outside [-1, 9] bar" in warned[0] and "pascals typed as bar" in warned[0]
    assert step(inst, p_9=3.0) == OK and step(inst, p_9=-2.0) == OK   # back in range, then below -1 bar
    assert len([m for m in messages(inst, WARNING) if "p[9] = -2 bar" in m]) == 1
    assert not messages(inst, OK)   # no debug messages were asked for, none came


def test_an_actuator_driven_onto_its_stop_is_warned_once(fmu):
    """8e4 N on l33 (K(l) l = 8e4 N at l ~ 0.08 m, with K = Kmin + Kmax beyond lmax = 0.065 m) pushes it
    ~15 mm beyond lmax: a warning naming q[9] (l33), its value and the limit; within the domain (30 mm),
    so the steps go on."""
    inst = host(fmu)
    for _ in range(15):
        assert step(inst, tau_9=8e4) == OK, inst.logs
    assert 0.065 + 0.003 < inst.get(["q[9]"])[0] < 0.065 + 0.03
    warned = [m for m in messages(inst, WARNING) if "q[9] (l33)" in m]
    assert len(warned) == 1 and "beyond lmax = 0.065 m by more than 3 mm" in warned[0], inst.logs


def test_a_state_outside_the_modal_domain_is_refused_and_the_state_kept(fmu):
    """1e6 N on l33 would push it ~0.4 m beyond lmax within one step: refused, the state and outputs at
    the last good time, and the next step with a sane input runs."""
    inst = host(fmu)
    assert step(inst, tau_9=20.0) == OK
    q_good = inst.get(["q[9]"])[0]
    assert step(inst, tau_9=1e6) == DISCARD
    refusal = messages(inst, ERROR)[-1]
    assert "q[9] (l33)" in refusal and "outside the domain of the modal kinematics" in refusal
    assert "more than 0.2 L0 = 30 mm" in refusal
    assert inst.get(["q[9]"])[0] == q_good and inst.t == pytest.approx(H)
    assert step(inst, tau_9=20.0) == OK and inst.t == pytest.approx(2 * H)


SEQUENCE_SOURCE = r'''
import json, math, random, sys
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.simulation import instantiate_fmu

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
fmu, sequences, calls, kind = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
# The standalone FMU's FMI layer (kernel/fmi2.c) checks the FMI 2.0 state machine: these calls outside
# these modes get fmi2Error, the mode unchanged. pythonfmu leaves the order of calls to the slave.
ALLOWED = {"setup": ("instantiated",), "enter": ("instantiated",), "exit": ("initialization",),
           "step": ("stepping",), "terminate": ("stepping",),
           "set_input": ("instantiated", "initialization", "stepping")} if kind == "standalone" else {}
md = read_model_description(fmu)
folder = extract(fmu)
variables = {v.valueReference: v for v in md.modelVariables}
inputs = [v.valueReference for v in md.modelVariables if v.causality == "input"]
params = [v.valueReference for v in md.modelVariables if v.causality == "parameter"]
outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
unknown = [len(variables), len(variables) + 7, 10**6]
rng = random.Random(11)
mismatches, counts = [], {}


def status_of(f, *args):
    try:
        f(*args)
        return OK
    except FMICallException as err:
        return err.status


for seq in range(sequences):
    logs = []
    inst = instantiate_fmu(folder, md, "CoSimulation", debug_logging=False,
                           logger=lambda c, n, s, cat, m: logs.append(s))
    mode, t, nan_inputs = "instantiated", 0.0, set()
    for _ in range(calls):
        call = rng.choice(["setup", "enter", "exit", "step", "step", "step", "set_input", "set_param",
                           "set_output", "set_unknown", "get", "get_unknown", "get_integer", "terminate", "reset"])
        n_logs = len(logs)
        if mode not in ALLOWED.get(call, (mode,)):
            args = {"setup": (None, 0.0), "step": (t, 1.0 / 30.0), "set_input": ([rng.choice(inputs)], [1.0])}
            function = {"setup": inst.setupExperiment, "enter": inst.enterInitializationMode,
                        "exit": inst.exitInitializationMode, "step": inst.doStep, "terminate": inst.terminate,
                        "set_input": inst.setReal}[call]
            got, expected = status_of(function, *args.get(call, ())), ERROR
        elif call == "setup":
            got, expected = status_of(inst.setupExperiment, None, 0.0), OK
        elif call == "enter":
            got, expected = status_of(inst.enterInitializationMode), OK
            mode = "initialization"
        elif call == "exit":
            got, expected = status_of(inst.exitInitializationMode), OK
            mode, t = "stepping", 0.0   # the simulation starts (again) at the start time
        elif call == "step":
            got = status_of(inst.doStep, t, 1.0 / 30.0)
            expected = OK if mode == "stepping" and not nan_inputs else DISCARD
            if got == OK:
                t += 1.0 / 30.0
        elif call == "set_input":
            vr, value = rng.choice(inputs), rng.choice([rng.uniform(0.0, 5.0), float("nan")])
            got, expected = status_of(inst.setReal, [vr], [value]), OK
            (nan_inputs.add if math.isnan(value) else nan_inputs.discard)(vr)
        elif call == "set_param":
            vr = rng.choice(params)
            got = status_of(inst.setReal, [vr], [float(variables[vr].start)])
            expected = OK if mode in ("instantiated", "initialization") else ERROR
        elif call == "set_output":
            got, expected = status_of(inst.setReal, [rng.choice(outputs)], [1.0]), ERROR
        elif call == "set_unknown":
            got, expected = status_of(inst.setReal, [rng.choice(unknown)], [1.0]), ERROR
        elif call == "get":
            got, expected = status_of(inst.getReal, [rng.choice(list(variables))]), OK
        elif call == "get_unknown":
            got, expected = status_of(inst.getReal, [rng.choice(unknown)]), ERROR
        elif call == "get_integer":
            got, expected = status_of(inst.getInteger, [rng.choice(list(variables))]), ERROR
        elif call == "terminate":
            got, expected = status_of(inst.terminate), OK
            mode = "terminated"
        else:
            got, expected = status_of(inst.reset), OK
            mode, t, nan_inputs = "instantiated", 0.0, set()
        counts[call] = counts.get(call, 0) + 1
        logged = len(logs) > n_logs
        if got != expected or got == FATAL or (got != OK and not logged):
            mismatches.append({"sequence": seq, "call": call, "mode": mode, "got": got, "expected": expected,
                               "logged": logged})
    inst.freeInstance()
print(json.dumps({"mismatches": mismatches[:20], "n_mismatches": len(mismatches), "counts": counts}))
'''


def test_random_call_sequences_get_the_fmi_statuses_and_the_process_survives(fmu, tmp_path):
    """A few hundred random sequences of FMI calls, in and out of order (doStep before initialization
    and after terminate, fixed parameters set while stepping, unknown value references, getInteger of a
    Real, NaN inputs): every call gets the status FMI 2.0 asks for, never fmi2Fatal, a log line for every
    non-OK one, and the process exits normally."""
    kind = fmu.parent.name   # the folder of build_arm_fmu: "pythonfmu" or "standalone"
    run = subprocess.run([sys.executable, "-c", SEQUENCE_SOURCE, str(fmu), str(SEQUENCES), str(CALLS), kind],
                         capture_output=True, text=True, timeout=900, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    report = json.loads(run.stdout.strip().splitlines()[-1])
    assert report["n_mismatches"] == 0, report["mismatches"]
    assert sum(report["counts"].values()) == SEQUENCES * CALLS and min(report["counts"].values()) > 100
