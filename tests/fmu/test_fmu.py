"""Tests of the FMI 2.0 co-simulation FMUs, built once per session (tests/conftest.py) and driven through
fmpy only.

Both kinds run the arm's slave in C (kernel/slave.c): the pythonfmu FMU (`continuum-arm build`) through
fmu/slave.py, the standalone FMU (`--standalone`) through kernel/fmi2.c. The tests of what the FMU does
at its interface (variables, validation, refusals, state, instances, reset) run on both (`arm_fmu`);
the longer physics runs, which exercise the C slave both share, on the standalone FMU.

The FMU is run with `fmpy.simulate_fmu` (structured input arrays) and, for the FMI calls that
simulate_fmu hides (FMU state, errors, reset, several instances), with fmpy's FMU2Slave.
Tolerances: rtol 1e-6 / atol 1e-8 unless stated, to keep the file within a few minutes; what is compared
is the FMU against the library or against itself, run on the same solver, not the solver's accuracy.
"""
from __future__ import annotations

import ast
import json
import math
import subprocess
import sys
import zipfile
from xml.etree import ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")

from fmpy import read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

import continuum_arm  # noqa: E402
from continuum_arm import ArmParameters
from continuum_arm.model import statics  # noqa: E402
from continuum_arm.fmu import slave, standalone  # noqa: E402
from continuum_arm.fmu import variables as fmu_vars  # noqa: E402
from continuum_arm.names import AXES  # noqa: E402
from continuum_arm.simulation.integration import DEFAULT_ATOL, DEFAULT_RTOL, simulate  # noqa: E402
from fmi_helpers import FMI2_DISCARD, FMI2_ERROR, FMI2_LAST_SUCCESSFUL_TIME, FMI2_OK, H, Instance  # noqa: E402

RTOL, ATOL = 1e-6, 1e-8        # solver tolerances of these tests (FMU parameters rtol, atol)
L_SLACK = 0.002                # m, how far beyond [lmin, lmax] the tanh limits may let l go (12 bar test)


# ------------------------------------------------------------------------------------------- fixtures

@pytest.fixture(scope="session")
def fmu_n1_n10(build_arm_fmu) -> dict[int, Path]:
    return {n: build_arm_fmu("pythonfmu", n) for n in (1, 10)}


@pytest.fixture
def instances():
    """make(fmu, start_values) -> Instance; every instance is terminated and freed afterwards."""
    made: list[Instance] = []

    def make(fmu, start_values=None, initialize=True) -> Instance:
        made.append(Instance(fmu, {"rtol": RTOL, "atol": ATOL, **(start_values or {})}, initialize))
        return made[-1]

    yield make
    for inst in made:
        inst.close()


def _tip_names(n_sections: int) -> list[str]:
    return [f"tip[{i + 1}].{a}" for i in range(n_sections) for a in AXES]


def _input_signal(times, columns: dict[str, list[float]]) -> np.ndarray:
    """A structured fmpy input array: a 'time' column and one column per input."""
    dtype = [("time", np.float64)] + [(name, np.float64) for name in columns]
    rows = [(t, *(columns[name][k] for name in columns)) for k, t in enumerate(times)]
    return np.array(rows, dtype=dtype)


def _held_samples(t_eval, steps: list[tuple[float, int, float]], n_dof: int) -> np.ndarray:
    """Input samples (len(t_eval), n_dof): value v on actuator k (0-based) from time t0 on."""
    samples = np.zeros((len(t_eval), n_dof))
    for t0, k, v in steps:
        samples[np.asarray(t_eval) >= t0 - 1e-9, k] = v
    return samples


# ------------------------------------------------------------------------------- model description

def test_model_description_validates_with_units_and_start_values(arm_fmu):
    assert validate_fmu(str(arm_fmu)) == []
    md = read_model_description(str(arm_fmu), validate=True)
    assert md.coSimulation.modelIdentifier == "ContinuumArm"
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert md.coSimulation.canHandleVariableCommunicationStepSize
    ex = md.defaultExperiment
    assert (float(ex.startTime), float(ex.stopTime), float(ex.stepSize)) == (0.0, 10.0, 1.0 / 30.0)

    table = fmu_vars.variables(3)
    assert [v.name for v in md.modelVariables] == [v.name for v in table]
    defined = {u.name for u in md.unitDefinitions}
    for var, spec in zip(md.modelVariables, table):
        assert var.unit == spec.unit and var.unit in defined, var.name
        assert var.description and var.description.endswith(f"[{spec.unit}]"), var.name
        assert var.causality == spec.causality and var.variability == spec.variability, var.name
    # UnitDefinitions right after CoSimulation, InitialUnknowns listing every output.
    root = ET_root(arm_fmu)
    tags = [child.tag for child in root]
    assert tags[tags.index("CoSimulation") + 1] == "UnitDefinitions"
    unknowns = root.find("ModelStructure/InitialUnknowns")
    assert len(unknowns) == sum(v.is_output for v in table) == 9 + 9 + 9 + 9 + 9 + 27  # q dq tip p_limited v R

    # The prototype's parameters are the start values (Sec. 4.1, 4.3, 5.1).
    start = {v.name: float(v.start) for v in md.modelVariables if v.start is not None}
    expected = {"section[1].Kmin": 2300.0, "section[2].Kmin": 1700.0, "section[1].D": 110.0,
                "section[3].D": 90.0, "section[2].L0": 0.15, "section[3].r": 0.0125, "section[1].m": 0.13,
                "section[1].lmax": 0.065, "section[2].lmin": 0.0, "joint[1].angle": math.pi / 3,
                "joint[3].offset": 0.008, "Kmax": 1e6, "mu": 2000.0, "g[1]": 0.0, "g[3]": -9.81,
                "pressure_rate": 12.5, "A[1]": 2.8e-4, "A[9]": 2.8e-4, "q0[4]": 0.0, "dq0[9]": 0.0,
                "tau[1]": 0.0, "p[9]": 0.0, "rtol": DEFAULT_RTOL, "atol": DEFAULT_ATOL}
    assert {k: start[k] for k in expected} == pytest.approx(expected, rel=1e-15)
    assert start["section[1].Ixx"] == pytest.approx(0.13 * 0.0125**2 / 2)


def test_the_pythonfmu_fmu_ships_the_c_slave_and_no_package(pythonfmu_fmu):
    """Its resources: the slave module (fmu/slave.py as it is) and the entry module that imports its class,
    the model file of the C slave (that of the standalone FMU), the compiled slave library with SUNDIALS
    beside it, the configuration; no copy of continuum_arm, no modal table, a requirements.txt that
    requires nothing (for `pythonfmu deploy`)."""
    with zipfile.ZipFile(pythonfmu_fmu) as z:
        names = z.namelist()
        entry = z.read("resources/continuum_arm_fmu.py").decode()
        slave_module = z.read("resources/continuum_arm_fmu_slave.py").decode()
        module_name = z.read("resources/slavemodule.txt").decode()
        model = z.read(f"resources/{standalone.MODEL_FILE}")
        config = json.loads(z.read(f"resources/{slave.CONFIG_NAME}"))
        requirements = z.read("resources/requirements.txt").decode()
    assert slave_module == Path(slave.__file__).read_text(encoding="utf-8")
    assert module_name == "continuum_arm_fmu" and "from continuum_arm_fmu_slave import ContinuumArmSlave\n" in entry
    assert model == standalone.model_file(ArmParameters.prototype())
    libraries = {n.split("/")[-1] for n in names if n.startswith(f"resources/{slave.PLATFORM}/")}
    assert standalone.ARM_SLAVE.library in libraries
    assert {name.split("-")[0] for name in libraries - {standalone.ARM_SLAVE.library}} >= {"libsundials_cvode", "libsundials_core"}
    assert not [n for n in names if n.startswith("resources/continuum_arm/") or n.endswith(".npz")]
    assert requirements.startswith("#") and len(requirements.splitlines()) == 1, requirements
    assert config["model_identifier"] == "ContinuumArm" and config["format"] == slave.CONFIG_FORMAT
    assert [v[0] for v in config["variables"]] == [v.name for v in fmu_vars.variables(3)]


def ET_root(fmu: Path):
    with zipfile.ZipFile(fmu) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def test_markdown_table_lists_every_variable():
    text = fmu_vars.markdown_table(3)
    rows = text.strip().splitlines()
    assert len(rows) == 2 + len(fmu_vars.variables(3))
    assert rows[0].startswith("| name | causality | start | unit |")
    assert "| `tip[3].z` | output |  | m |" in text
    assert "| `section[1].Kmin` | parameter | 2300 | N/m |" in text
    assert "| `p[9]` | input | 0 | bar |" in text


def test_the_pythonfmu_fmus_python_imports_the_standard_library_and_pythonfmu_only(pythonfmu_fmu):
    """What the FMU runs in a Python host needs nothing a host might lack: no numpy, scipy or continuum_arm.
    Its entry module imports the slave module beside it and defines no class or function of its own
    (pythonfmu 0.7.0 executes it again at every instantiation: builder.ENTRY_SOURCE)."""
    with zipfile.ZipFile(pythonfmu_fmu) as z:
        trees = {name: ast.parse(z.read(f"resources/{name}.py").decode())
                 for name in ("continuum_arm_fmu", "continuum_arm_fmu_slave")}
    imported = {}
    for name, tree in trees.items():
        imported[name] = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                imported[name].update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                assert node.level == 0, ast.dump(node)
                imported[name].add(node.module.split(".")[0])
    stdlib = set(sys.stdlib_module_names)
    assert imported["continuum_arm_fmu_slave"] - stdlib == {"pythonfmu"}, imported
    assert imported["continuum_arm_fmu"] - stdlib == {"continuum_arm_fmu_slave"}, imported
    assert not [node for node in ast.walk(trees["continuum_arm_fmu"])
                if isinstance(node, (ast.ClassDef, ast.FunctionDef, ast.Lambda))]


HOST_KEEPS_ITS_PACKAGE = """
import sys
from fmpy import simulate_fmu
res = simulate_fmu(sys.argv[1], stop_time=0.1, output_interval=0.05, output=["tip[3].z"])
print("RESULT", res["tip[3].z"][-1])
print("IMPORTED_BY_THE_FMU", "continuum_arm" in sys.modules)
from continuum_arm.cosim.hosts import LibcosimRun
import continuum_arm
print("PACKAGE", continuum_arm.__file__, flush=True)
"""


def test_a_python_host_that_ran_the_fmu_imports_its_own_continuum_arm(arm_fmu):
    """In a fresh process (as any other host), the FMU runs and imports no continuum_arm of its own;
    the host then imports its installed package, hosts.py included."""
    run = subprocess.run([sys.executable, "-c", HOST_KEEPS_ITS_PACKAGE, str(arm_fmu)], capture_output=True,
                         text=True, timeout=300, cwd=arm_fmu.parent)
    assert run.returncode == 0, run.stderr
    found = dict(line.split(" ", 1) for line in run.stdout.splitlines() if line.split(" ")[0].isupper())
    assert found["IMPORTED_BY_THE_FMU"] == "False"
    assert Path(found["PACKAGE"]).resolve() == Path(continuum_arm.__file__).resolve()
    assert 0.47 < float(found["RESULT"]) < 0.475


# ------------------------------------------------------------------------------------- simulation

def test_simulate_fmu_agrees_with_the_library(arm_fmu, make_arm):
    """simulate_fmu with a structured input array against `simulate` on the same held inputs."""
    stop = 0.8
    inputs = _input_signal([0.0, 0.4, 0.4, stop], {"p[9]": [6.0, 6.0, 6.0, 6.0],
                                                   "tau[1]": [0.0, 0.0, 20.0, 20.0]})
    res = simulate_fmu(str(arm_fmu), stop_time=stop, output_interval=H, input=inputs,
                       start_values={"rtol": RTOL, "atol": ATOL}, output=_tip_names(3) + ["p_limited[9]"])
    t = res["time"]
    assert t[-1] == pytest.approx(stop) and len(t) == 25
    fmu_tips = np.stack([res[name] for name in _tip_names(3)], axis=1).reshape(len(t), 3, 3)

    arm = make_arm(ArmParameters.prototype())
    p = _held_samples(t, [(0.0, 8, 6.0)], arm.n_dof)
    tau = _held_samples(t, [(0.4, 0, 20.0)], arm.n_dof)
    lib = simulate(arm, t, np.zeros(9), np.zeros(9), tau=tau, p=p, rtol=RTOL, atol=ATOL)
    assert np.max(np.abs(fmu_tips - lib.tips)) < 1e-6
    assert np.max(np.abs(fmu_tips[-1] - fmu_tips[0])) > 0.05  # the arm did move
    # The rate limiter: 12.5 bar/s toward 6 bar, as the library's.
    np.testing.assert_allclose(res["p_limited[9]"], lib.p_limited[:, 8], rtol=0, atol=1e-12)
    assert res["p_limited[9]"][-1] == 6.0


def test_trajectory_does_not_depend_on_the_communication_step(standalone_fmu):
    """Sec. 5.4 planar scenario at h = 1/30 s and 1/300 s: tips agree to 1e-5 m at common times.

    Pressure steps p[9] (l33) 6 bar at 0 s, p[5] (l22) 5 bar at 3.2 s, p[1] (l11) 5 bar at 7.55 s
    (not a multiple of 1/30 s: fmpy splits the step there), 12.5 bar/s rate limit (the default), the
    paper's 12 s. fmpy interpolates the input table, so a constant input comes with a last-bit jitter
    from step to step; the FMU must not restart its solver for that (INPUT_RTOL of kernel/slave.c).
    """
    stop = 12.0
    inputs = _input_signal([0.0, 3.2, 3.2, 7.55, 7.55, stop],
                           {"p[9]": [6.0] * 6, "p[5]": [0, 0, 5, 5, 5, 5], "p[1]": [0, 0, 0, 0, 5, 5]})
    tips = {}
    for h in (1.0 / 30.0, 1.0 / 300.0):
        res = simulate_fmu(str(standalone_fmu), stop_time=stop, output_interval=h, input=inputs,
                           start_values={"rtol": RTOL, "atol": ATOL}, output=_tip_names(3))
        tips[h] = res
    coarse, fine = tips[1.0 / 30.0], tips[1.0 / 300.0]
    assert coarse["time"][-1] == pytest.approx(stop) and fine["time"][-1] == pytest.approx(stop)
    fine_at = {round(t * 300): k for k, t in enumerate(fine["time"])}
    rows = [fine_at[round(t * 300)] for t in coarse["time"] if round(t * 300) in fine_at]
    common = [k for k, t in enumerate(coarse["time"]) if round(t * 300) in fine_at]
    assert len(common) == 361 + 1  # every coarse time, and 7.55 s where both runs split a step
    worst = max(np.max(np.abs(coarse[name][common] - fine[name][rows])) for name in _tip_names(3))
    assert worst < 1e-5
    # The three steps moved the tip (Fig. 14: a planar motion in X-Z).
    assert abs(coarse["tip[3].x"][-1] - coarse["tip[3].x"][0]) > 0.05


def test_12_bar_pressures_are_taken_and_the_limits_hold(standalone_fmu):
    """12 bar (beyond the regulators' 9) on one actuator per section, then on all: l in [lmin, lmax] +- 2 mm."""
    stop = 1.6
    one = {"p[1]": 12.0, "p[5]": 12.0, "p[9]": 12.0}
    others = {f"p[{k}]": 12.0 for k in (2, 3, 4, 6, 7, 8)}
    columns = {name: [12.0] * 4 for name in one}
    columns.update({name: [0.0, 0.0, 12.0, 12.0] for name in others})
    inputs = _input_signal([0.0, 0.6, 0.6, stop], columns)
    names = [f"q[{k}]" for k in range(1, 10)] + [f"p_limited[{k}]" for k in range(1, 10)]
    res = simulate_fmu(str(standalone_fmu), stop_time=stop, output_interval=H, input=inputs,
                       start_values={"rtol": RTOL, "atol": ATOL}, output=names)
    q = np.stack([res[f"q[{k}]"] for k in range(1, 10)], axis=1)
    assert q.min() >= 0.0 - L_SLACK and q.max() <= 0.065 + L_SLACK
    assert q[:, [0, 4, 8]].max() > 0.06  # pushed against lmax
    assert res["p_limited[1]"][-1] == 12.0 and res["p_limited[2]"][-1] == 12.0  # not clipped to 9 bar


# ------------------------------------------------------------------------------------- the tip ports

TIP_FORCES = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.1, 0.2, -0.49]])   # N; tip 3: 50 g hanging


def _port_names(n_sections: int, kind: str) -> list[str]:
    """The FMI names of the tip ports: kind "F" (forces in), "v" (velocities out) or "R" (frames out)."""
    parts = {"F": [f"F{a}" for a in AXES], "v": [f"v{a}" for a in AXES],
             "R": [f"R{r + 1}{c + 1}" for r, c in fmu_vars.FRAME]}[kind]
    return [f"tip[{i + 1}].{part}" for i in range(n_sections) for part in parts]


def test_under_held_tip_forces_and_pressures_the_fmu_comes_to_rest_at_the_static_solution(standalone_fmu, make_arm):
    """3 bar on l33 and forces at tips 2 and 3, held from t = 0: after 40 s the FMU's
    tips are within 1e-6 m of those of statics.equilibrium (the slowest bending mode decays at ~0.4 1/s),
    and its orientation outputs are the kinematics' at its final pose."""
    stop = 40.0
    columns = {"p[9]": [3.0, 3.0]} | {name: [f, f] for name, f in zip(_port_names(3, "F"), TIP_FORCES.ravel())}
    res = simulate_fmu(str(standalone_fmu), stop_time=stop, output_interval=0.5, input=_input_signal([0.0, stop], columns),
                       start_values={"rtol": 1e-8, "atol": 1e-12},
                       output=_tip_names(3) + [f"q[{k + 1}]" for k in range(9)] + _port_names(3, "R"))
    arm = make_arm(ArmParameters.prototype())
    p = np.zeros(9)
    p[8] = 3.0
    rest = statics.equilibrium(arm, p=p, tip_forces=TIP_FORCES)
    assert rest.converged
    tips = np.array([res[name][-1] for name in _tip_names(3)]).reshape(3, 3)
    assert np.linalg.norm(tips - arm.tip_positions(rest.q), axis=1).max() < 1e-6
    free = statics.equilibrium(arm, p=p)
    assert np.linalg.norm(arm.tip_positions(rest.q) - arm.tip_positions(free.q), axis=1).max() > 2e-3  # they act
    q = np.array([res[f"q[{k + 1}]"][-1] for k in range(9)])
    R = np.array([res[name][-1] for name in _port_names(3, "R")]).reshape(3, 3, 3)
    assert np.abs(R - arm.tip_frames(q)).max() < 1e-15


def test_the_velocity_outputs_are_the_time_derivative_of_the_positions(standalone_fmu, instances):
    """Central differences of tip[i].x.. against tip[i].vx.. at the middle sample, over 0.4 s after a 6 bar
    step with forces at the tips (l33 passes the fold of the tanh law at ~0.3 s and swings at up to
    2.7 m/s), from 50 ms on (before, the stiff modes the step excites are faster than the sampling).
    The difference is the differences' truncation error, h^2/6 |d^3 x/dt^3|: it falls as h^2."""
    inst = instances(standalone_fmu)
    inst.set({"p[9]": 6.0} | dict(zip(_port_names(3, "F"), TIP_FORCES.ravel())))
    h, skip = 5e-4, 100
    rows = []
    for _ in range(800):
        assert inst.step(h) == FMI2_OK, inst.errors()
        rows.append(inst.get(_tip_names(3) + _port_names(3, "v")))
    rows = np.array(rows)
    x, v = rows[:, :9], rows[:, 9:]
    speed = np.abs(v[skip:]).max()
    assert speed > 1.0                                      # m/s: it moves fast
    errors = [np.abs((x[2 * s:] - x[:-2 * s]) / (2 * s * h) - v[s:-s])[skip:].max() for s in (1, 2)]
    assert errors[0] < 3e-3 * speed                         # measured 2.1e-3
    assert errors[1] / errors[0] > 3.0                      # second order: 4 at h -> 0 (measured 3.8)


def test_tips_read_alone_are_those_read_with_their_velocities(arm_fmu, instances):
    """A host that reads only the tip positions gets them from a pass that carries no derivatives; read
    with the velocities and frames (one full pass), or the velocities after the positions, they are the
    same to the bit, and so is every other output."""
    names = _tip_names(3) + _port_names(3, "v") + _port_names(3, "R")
    inputs = {"p[9]": 6.0, "p[2]": 3.0} | dict(zip(_port_names(3, "F"), TIP_FORCES.ravel()))
    alone, together = instances(arm_fmu), instances(arm_fmu)
    for inst in (alone, together):
        inst.set(inputs)
    for _ in range(12):
        assert alone.step(0.01) == FMI2_OK and together.step(0.01) == FMI2_OK
        everything = together.get(names)
        positions = alone.get(_tip_names(3))
        assert np.array_equal(positions, everything[:9])
        assert np.array_equal(alone.get(names[9:]), everything[9:])   # velocities after the positions
        assert np.array_equal(alone.all_outputs(), together.all_outputs())
    assert np.abs(everything[9:18]).max() > 1e-3                       # m/s: the tips move


def test_the_tip_ports_are_in_the_variable_table_with_units(arm_fmu):
    md = read_model_description(str(arm_fmu))
    by_name = {v.name: v for v in md.modelVariables}
    for kind, causality, unit in (("F", "input", "N"), ("v", "output", "m/s"), ("R", "output", "1")):
        for name in _port_names(3, kind):
            var = by_name[name]
            assert (var.causality, var.unit) == (causality, unit), name
            assert var.description, name
            if causality == "input":
                assert float(var.start) == 0.0, name


# -------------------------------------------------------------------------------------- FMU state

def test_state_rollback_is_bitwise_and_complete(arm_fmu, instances):
    a = instances(arm_fmu, {"section[1].D": 150.0})
    a.run(6, {"p[9]": 6.0, "tip[3].Fz": -0.5})
    state = a.fmu.getFMUstate()
    t_saved = a.t
    first = a.run(6, {"p[5]": 3.0})
    # Restore, run the same inputs again: identical, bit for bit (the held tip force included: were the
    # solver's not restored, the step would see it change and restart the solver).
    a.fmu.setFMUstate(state)
    a.t = t_saved
    assert a.get(["p[5]", "tip[3].Fz"]).tolist() == [0.0, -0.5]  # the inputs are part of the state
    again = a.run(6, {"p[5]": 3.0})
    assert np.array_equal(first, again)

    # Serialized, deserialized, restored into another instance with other parameters: the same.
    data = a.fmu.serializeFMUstate(state)
    b = instances(arm_fmu)  # section[1].D = 110, the default
    b.run(2, {"tau[2]": 5.0})
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(data))
    b.t = t_saved
    assert b.get(["section[1].D"])[0] == 150.0 and b.get(["tau[2]"])[0] == 0.0
    assert np.array_equal(b.run(6, {"p[5]": 3.0}), first)
    a.fmu.freeFMUstate(state)


def test_a_state_restored_into_a_fresh_instance_steps_on_bitwise(arm_fmu, instances):
    """Checkpoint and restart: a state serialized from one instance, deserialized and set into a newly
    instantiated one (never initialized), which then steps on exactly as the first did."""
    a = instances(arm_fmu, {"section[1].D": 150.0})
    a.run(6, {"p[9]": 6.0, "tip[3].Fz": -0.5})
    data = bytes(a.fmu.serializeFMUstate(a.fmu.getFMUstate()))
    t_saved = a.t
    first = a.run(6, {"p[5]": 3.0})
    b = instances(arm_fmu, initialize=False)
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(data))
    b.t = t_saved
    assert b.get(["section[1].D", "p[9]"]).tolist() == [150.0, 6.0]
    assert np.array_equal(b.run(6, {"p[5]": 3.0}), first)


def test_a_damaged_state_is_refused_with_a_message_and_the_instance_kept(arm_fmu, instances):
    """Truncated or garbled: fmi2Error (the standalone FMU refuses it when deserializing, the pythonfmu
    FMU when it is set), the C slave's line in the log, the instance as it was."""
    a = instances(arm_fmu)
    a.run(2, {"p[9]": 6.0})
    data = bytes(a.fmu.serializeFMUstate(a.fmu.getFMUstate()))
    before = a.all_outputs()
    for bad in (data[:-9], data[:40] + bytes([data[40] ^ 1]) + data[41:]):
        n_logs = len(a.logs)
        with pytest.raises(FMICallException) as info:
            a.fmu.setFMUstate(a.fmu.deSerializeFMUstate(bad))
        assert info.value.status == FMI2_ERROR
        assert [m for s, m in a.logs[n_logs:] if s == FMI2_ERROR], a.logs[n_logs:]
        assert np.array_equal(a.all_outputs(), before)
    assert a.step() == FMI2_OK, a.errors()


# ------------------------------------------------------------------------------------ bad input

def _assert_refused(inst: Instance, status: int, *texts: str) -> None:
    assert status in (FMI2_DISCARD, FMI2_ERROR), status
    errors = [m for s, m in inst.logs if s >= FMI2_ERROR]
    assert errors, "no error message logged"
    for text in texts:
        assert text in errors[-1], (text, errors[-1])


def test_non_finite_input_is_refused_and_the_state_kept(arm_fmu, instances):
    a = instances(arm_fmu)
    good = a.run(3, {"p[9]": 6.0})[-1]
    t_good = a.t
    for name, value in (("tau[2]", math.nan), ("p[4]", math.inf), ("tip[2].Fy", -math.inf)):
        a.set({name: value})
        _assert_refused(a, a.step(), name, repr(value), "expected a finite number")
        assert np.array_equal(a.all_outputs(), good)
        assert a.fmu.getRealStatus(FMI2_LAST_SUCCESSFUL_TIME) == pytest.approx(t_good)
        a.set({name: 0.0})
    # The same instance runs on from where it was.
    assert a.t == t_good
    a.run(1)
    assert not np.array_equal(a.all_outputs(), good)


def test_step_size_not_positive_is_refused(arm_fmu, instances):
    a = instances(arm_fmu)
    good = a.run(2, {"p[9]": 6.0})[-1]
    for h in (0.0, -0.1, math.nan):
        _assert_refused(a, a.step(h), f"step size h = {h!r} s")
        assert np.array_equal(a.all_outputs(), good)
    a.run(1)


def test_setting_outputs_or_fixed_parameters_after_init_is_logged_not_fatal(arm_fmu, instances):
    """FMI 2.0: fmi2Error (not fmi2Fatal) and a log line each; the instance goes on."""
    a = instances(arm_fmu)
    a.run(1)
    for name in ("Kmax", "q[1]"):
        with pytest.raises(FMICallException) as info:
            a.set({name: 5.0})
        assert info.value.status == FMI2_ERROR
    assert a.get(["Kmax"])[0] == 1e6 and a.get(["q[1]"])[0] != 5.0
    errors = " ".join(m for s, m in a.logs if s >= FMI2_ERROR)
    assert "Kmax is a fixed parameter" in errors and "q[1] is an output" in errors
    a.run(1)


@pytest.mark.filterwarnings("ignore::UserWarning")  # the solver's own complaint on the way to failing
def test_failed_integration_is_discarded(arm_fmu, instances):
    """An absurd (but valid) mass makes the mass matrix singular: the solver fails at once."""
    a = instances(arm_fmu, {"section[3].m": 1e-300})
    start = a.all_outputs()
    a.set({"p[9]": 6.0})
    _assert_refused(a, a.step(), "integration failed", "p = [")
    assert np.array_equal(a.all_outputs(), start)
    assert a.fmu.getRealStatus(FMI2_LAST_SUCCESSFUL_TIME) == 0.0


def test_a_step_past_its_solver_budget_is_discarded_and_a_sane_one_runs(arm_fmu, instances):
    """Bounded work per doStep: past max_steps solver steps the doStep is discarded at once,
    the log names the budget, the time reached and the likely cause, the state stays at the last good
    communication point, and the next doStep with other inputs runs from there."""
    a = instances(arm_fmu, {"max_steps": 1000.0})
    start = a.all_outputs()
    a.set({"tau[9]": 1e7})     # far beyond the 3.3e4 N that hold l33 at its limit: ~1e5 steps per 1/30 s
    _assert_refused(a, a.step(), "CV_TOO_MUCH_WORK", "budget of 1000 steps", "parameter max_steps",
                    "likely cause: the force of 1e+07 N on q[9] (l33) is beyond the 3.261e+04 N")
    assert np.array_equal(a.all_outputs(), start)
    a.set({"tau[9]": 0.0})     # from rest: ~300 steps over the first 1/30 s
    assert a.step() == FMI2_OK, a.errors()
    assert a.t == pytest.approx(H)


def test_a_fractional_step_budget_is_refused(arm_fmu, instances):
    a = instances(arm_fmu, {"max_steps": 0.5})
    _assert_refused(a, a.step(), "max_steps = 0.5: expected a whole number >= 1")


def test_infinite_parameter_is_refused_at_the_end_of_initialization(arm_fmu, instances):
    a = instances(arm_fmu, {"section[2].L0": math.inf})
    assert a.init_status == FMI2_ERROR   # exitInitializationMode, both kinds
    errors = [m for s, m in a.logs if s >= FMI2_ERROR]
    assert any("section[2].L0 = inf" in m for m in errors), errors
    start = a.all_outputs()
    for _ in range(2):  # every step of the instance is discarded with the message
        _assert_refused(a, a.step(), "parameters refused", "section[2].L0 = inf")
    assert np.array_equal(a.all_outputs(), start, equal_nan=True)


def test_invalid_parameters_are_all_reported(arm_fmu, instances):
    a = instances(arm_fmu, {"section[1].lmin": 0.1, "A[2]": -1.0, "rtol": 0.0, "q0[3]": math.nan})
    message = "\n".join(m for s, m in a.logs if s >= FMI2_ERROR)
    assert "4 problems" in message
    for text in ("section[1].lmin = 0.1", "A[2] = -1.0", "rtol = 0.0", "q0[3] = nan"):
        assert text in message, text
    _assert_refused(a, a.step(), "A[2] = -1.0")


# ----------------------------------------------------------------------- instances and reset

def test_two_instances_are_independent(arm_fmu, instances):
    a = instances(arm_fmu)
    b = instances(arm_fmu, {"section[3].D": 40.0})
    a.set({"p[9]": 6.0})
    b.set({"p[5]": 5.0})
    rows_a, rows_b = [], []
    for _ in range(8):  # interleaved
        assert a.step() == FMI2_OK and b.step() == FMI2_OK
        rows_a.append(a.all_outputs())
        rows_b.append(b.all_outputs())
    solo = instances(arm_fmu).run(8, {"p[9]": 6.0})
    assert np.array_equal(np.array(rows_a), solo)
    assert not np.allclose(np.array(rows_b), solo)


def test_reset_returns_to_the_start_values(arm_fmu, instances):
    a = instances(arm_fmu, {"section[1].D": 150.0})
    first = a.run(5, {"p[9]": 6.0})
    a.fmu.reset()
    assert a.get(["section[1].D", "p[9]", "q[9]"]).tolist() == [110.0, 0.0, 0.0]
    a.init({"rtol": RTOL, "atol": ATOL, "section[1].D": 150.0})
    assert np.array_equal(a.run(5, {"p[9]": 6.0}), first)


def test_fmus_of_1_and_10_sections_run_in_one_process(fmu_n1_n10, instances, make_arm):
    """Both FMUs share the slave module (pythonfmu imports it by name) but not their configuration."""
    runs = {}
    for n, fmu in fmu_n1_n10.items():
        assert validate_fmu(str(fmu)) == []
        inst = instances(fmu)
        assert inst.outputs[-1] == f"p_limited[{3 * n}]" and f"tip[{n}].z" in inst.outputs
        runs[n] = inst
    steps = 3
    tips = {n: [] for n in runs}
    for n, inst in runs.items():
        inst.set({"p[1]": 4.0})
    for _ in range(steps):  # interleaved
        for n, inst in runs.items():
            assert inst.step() == FMI2_OK, inst.errors()
            tips[n].append(inst.get(_tip_names(n)))
    for n in runs:
        arm = make_arm(ArmParameters.uniform(n))
        t = np.arange(steps + 1) * H
        lib = simulate(arm, t, np.zeros(arm.n_dof), np.zeros(arm.n_dof),
                       p=_held_samples(t, [(0.0, 0, 4.0)], arm.n_dof), rtol=RTOL, atol=ATOL)
        assert np.max(np.abs(np.array(tips[n]) - lib.tips[1:].reshape(steps, -1))) < 1e-6
        assert lib.tips[0, -1, 2] == pytest.approx(n * (0.15 + 0.008))  # straight start
