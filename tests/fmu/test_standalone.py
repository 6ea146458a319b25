"""The standalone FMU (`continuum-arm build --standalone`, fmu/standalone.py): FMI 2.0 co-simulation in C
(kernel/slave.c over the kernel and CVODE, kernel/fmi2.c), with no Python at run time.

Each FMU is built once for the module, beside the pythonfmu FMU of the same arm, and compared with it
through fmpy: the same modelDescription, the same outputs (the same kernel, tables and CVODE run),
the same refusals and messages. The Compliance Checker and the suite's C host run it, also where no
Python is reachable at all (a mount namespace that hides every Python installation and libpython).
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")

from fmpy.validation import validate_fmu  # noqa: E402
from sanitized_fmu import unpack  # noqa: E402
from fmi_helpers import (CHECKER, CLEAN_ENV, FMI2_DISCARD, FMI2_ERROR, FMI2_OK, FMI2_WARNING, H,  # noqa: E402
                         HIDE_PYTHON, TESTS_DIR, Instance)

from continuum_arm import ArmParameters  # noqa: E402
from continuum_arm.kernel import binding  # noqa: E402
from continuum_arm.fmu import builder, standalone  # noqa: E402
from continuum_arm.scenarios import definitions, runner  # noqa: E402

TIP_TOL = 1e-9      # m, the two FMUs against each other (they are bitwise equal where the operations are)
PLANAR_STOP = 4.0   # s of planar_bending (two pressure steps)
IGNORED = ("generationTool", "generationDateAndTime", "guid")   # attributes that name the build


@pytest.fixture(scope="module")
def fmus(build_arm_fmu) -> dict[str, Path]:
    """The prototype's FMUs: "standalone" and "pythonfmu" (the session's, conftest.py)."""
    return {kind: build_arm_fmu(kind) for kind in ("standalone", "pythonfmu")}


def _description(fmu: Path) -> ET.Element:
    with zipfile.ZipFile(fmu) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


# ------------------------------------------------------------------------- the FMU and its XML

def test_validates_and_describes_what_the_pythonfmu_fmu_does(fmus):
    assert validate_fmu(str(fmus["standalone"])) == []
    a, b = _description(fmus["standalone"]), _description(fmus["pythonfmu"])
    assert "standalone" in a.get("generationTool") and a.get("guid") != b.get("guid")
    for root in (a, b):
        for name in IGNORED:
            root.attrib.pop(name)
    assert ET.tostring(a) == ET.tostring(b)
    cs = a.find("CoSimulation").attrib
    assert cs["canGetAndSetFMUstate"] == cs["canSerializeFMUstate"] == "true"
    assert cs["canHandleVariableCommunicationStepSize"] == "true"


def test_the_binary_needs_no_python_and_ships_its_sundials(fmus, tmp_path):
    folder = unpack(fmus["standalone"], tmp_path)
    binaries = folder / "binaries" / "linux64"
    needed = {}
    for so in binaries.iterdir():
        dynamic = subprocess.run(["readelf", "-d", str(so)], capture_output=True, text=True, check=True).stdout
        needed[so.name] = re.findall(r"\(NEEDED\)\s+Shared library: \[(.+)\]", dynamic)
    system = {"libc.so.6", "libm.so.6"}
    shipped = set(needed)
    for name, libraries in needed.items():
        assert not [lib for lib in libraries if "python" in lib or "stdc++" in lib], (name, libraries)
        assert set(libraries) <= system | shipped, (name, set(libraries) - system - shipped)
    main = needed["ContinuumArm.so"]
    assert {lib.split("-")[0] for lib in main if lib.startswith("libsundials")} == {
        f"lib{name}" for name in binding.SUNDIALS_LIBRARIES}
    assert "RUNPATH" in subprocess.run(["readelf", "-d", str(binaries / "ContinuumArm.so")], capture_output=True,
                                       text=True).stdout
    exported = subprocess.run(["nm", "-D", "--defined-only", str(binaries / "ContinuumArm.so")],
                              capture_output=True, text=True, check=True).stdout.split()[2::3]
    assert exported and all(name.startswith("fmi2") for name in exported), exported
    assert "fmi2DoStep" in exported and "fmi2DeSerializeFMUstate" in exported
    licenses = sorted(p.name for p in (folder / standalone.LICENSE_DIR).iterdir())
    assert any("SUNDIALS" in (folder / standalone.LICENSE_DIR / name).read_text() for name in licenses), licenses
    assert (folder / "resources" / standalone.MODEL_FILE).is_file()


def test_the_model_file_is_refused_when_damaged_or_truncated(fmus):
    good = standalone.model_file(ArmParameters.prototype())
    assert binding.Slave(good).vr["max_steps"] == 165
    for bad, text in ((good[:-100], "damaged"), (good[:10], "not a model file"),
                      (good[:200] + bytes([good[200] ^ 1]) + good[201:], "damaged"), (b"", "not a model file")):
        with pytest.raises(ValueError, match=text):
            binding.Slave(bad)


# ------------------------------------------------------------------------------ the C model

@pytest.mark.parametrize("changes", [{}, {"m": 0.2, "Ixx": 3e-5}, {"r": 0.015, "L0": 0.12},
                                     {"joint_angle": -0.4, "joint_offset": 0.02, "m": 0.05}])
def test_the_c_slave_builds_the_model_python_builds(changes, make_arm):
    """ddq and the tips of the C slave's kernel model against the library's at random states, for
    changed masses, inertias, radii, lengths and joints: bitwise (the same table combination, the same
    section maps and joint transforms)."""
    import dataclasses

    base = ArmParameters.prototype()
    params = dataclasses.replace(base, sections=[dataclasses.replace(base.sections[0], **changes),
                                                 *base.sections[1:]])
    arm = make_arm(params)
    slave = binding.Slave(standalone.model_file(base))
    fields = {"m": "m", "Ixx": "Ixx", "r": "r", "L0": "L0"}
    values = {f"section[1].{fields[k]}": v for k, v in changes.items() if k in fields}
    values.update({f"joint[1].{k.split('_')[1]}": v for k, v in changes.items() if k.startswith("joint")})
    values.update({f"section[{i + 1}].Ixx": sec.Ixx for i, sec in enumerate(params.sections)})
    assert slave.set(values) == FMI2_OK
    assert slave.call("setup_experiment", 0.0) == slave.call("enter_initialization") == FMI2_OK
    assert slave.call("exit_initialization") == FMI2_OK, slave.logs
    model = slave._lib.ca_slave_model(slave._ptr)
    rng = np.random.default_rng(7)
    for _ in range(5):
        q, dq, tau = rng.uniform(0, 0.05, 9), rng.normal(size=9) * 0.1, rng.normal(size=9) * 20
        ddq = np.empty(9)
        tips = np.empty((3, 3))
        slave._lib.ca_forward_dynamics(model, q.ctypes.data, dq.ctypes.data, tau.ctypes.data, None, ddq.ctypes.data)
        slave._lib.ca_tip_kinematics(model, q.ctypes.data, None, tips.ctypes.data, None, None, None)
        assert np.array_equal(ddq, arm.forward_dynamics(q, dq, tau))
        assert np.array_equal(tips, arm.tip_positions(q))


# ---------------------------------------------------------------------------- the same numbers

def _scenario_run(fmu: Path, stop: float, start_values=None) -> np.ndarray:
    scenario = definitions.load_scenario("planar_bending")
    return runner.run_fmu(scenario, fmu, stop_time=stop, start_values=start_values, progress=False)


def test_planar_bending_gives_the_pythonfmu_fmus_outputs(fmus):
    a, b = (_scenario_run(fmus[kind], PLANAR_STOP) for kind in ("standalone", "pythonfmu"))
    assert a.dtype.names == b.dtype.names and len(a) == len(b) == round(PLANAR_STOP * 30) + 1
    tips = [n for n in a.dtype.names if re.fullmatch(r"tip\[\d\]\.[xyz]", n)]
    worst = max(np.abs(a[n] - b[n]).max() for n in tips)
    assert worst <= TIP_TOL, worst
    assert all(np.array_equal(a[n], b[n]) for n in a.dtype.names), "not bitwise equal"
    assert np.ptp(a["tip[3].x"]) > 0.05   # the pressure steps bent the arm


SCENARIO_STOP = 2.0   # s of each other scenario run on both FMUs


@pytest.mark.parametrize("name", ["spatial_two_sections", "spatial_three_sections", "random_forces", "ten_sections"])
def test_every_scenario_gives_the_pythonfmu_fmus_outputs(build_arm_fmu, name):
    """The paper's other experiments through fmpy: the two FMUs give the same outputs bit for bit (the
    same C slave runs in both)."""
    scenario = definitions.load_scenario(name)
    stop = min(SCENARIO_STOP, scenario.stop_time)
    a, b = (runner.run_fmu(scenario, build_arm_fmu(kind, scenario.n_sections), stop_time=stop, progress=False)
            for kind in ("standalone", "pythonfmu"))
    assert a.dtype.names == b.dtype.names and len(a) == len(b) > 10
    assert all(np.array_equal(a[n], b[n]) for n in a.dtype.names), "not bitwise equal"
    tip = f"tip[{scenario.n_sections}].z"
    assert np.ptp(a[tip]) > 1e-3, f"{name}: the arm did not move"   # a run that moved, not a rest


def test_changed_parameters_give_the_pythonfmu_fmus_outputs(fmus):
    start = {"section[2].m": 0.2, "section[1].r": 0.014, "section[3].L0": 0.12, "section[2].Kmin": 2500.0}
    a, b = (_scenario_run(fmus[kind], 1.0, start) for kind in ("standalone", "pythonfmu"))
    default = _scenario_run(fmus["standalone"], 1.0)
    assert all(np.array_equal(a[n], b[n]) for n in a.dtype.names)
    assert np.abs(a["tip[3].z"] - default["tip[3].z"]).max() > 1e-3   # the parameters took effect


# ----------------------------------------------------------------------------------- FMU state

def test_a_state_serialized_and_restored_into_a_fresh_instance_steps_on_bitwise(fmus):
    fmu = fmus["standalone"]
    a = Instance(fmu)
    a.run(5, {"p[9]": 6.0, "tip[3].Fz": -0.5})
    state = a.fmu.getFMUstate()
    t_saved = a.t
    first = a.run(6, {"p[5]": 3.0})
    a.fmu.setFMUstate(state)
    a.t = t_saved
    assert np.array_equal(a.run(6, {"p[5]": 3.0}), first)
    data = a.fmu.serializeFMUstate(state)
    fresh = Instance(fmu, initialize=False)   # instantiated only: never initialized
    fresh.fmu.setFMUstate(fresh.fmu.deSerializeFMUstate(data))
    fresh.t = t_saved
    assert np.array_equal(fresh.run(6, {"p[5]": 3.0}), first)
    a.fmu.freeFMUstate(state)


@pytest.mark.parametrize("damage, text", [(lambda d: d[:-9], "truncated"), (lambda d: d[:20], "truncated"),
                                          (lambda d: d[:100] + bytes([d[100] ^ 4]) + d[101:], "damaged"),
                                          (lambda d: b"PYSTATE\0" + d[8:], "not an FMU state")])
def test_a_damaged_state_buffer_is_refused_with_a_message(fmus, damage, text):
    a = Instance(fmus["standalone"])
    a.run(2, {"p[9]": 6.0})
    data = bytes(a.fmu.serializeFMUstate(a.fmu.getFMUstate()))
    with pytest.raises(fmpy.fmi1.FMICallException) as info:
        a.fmu.deSerializeFMUstate(bytes(damage(data)))
    assert info.value.status == FMI2_ERROR
    assert text in a.logs[-1][1] and "deSerializeFMUstate" in a.logs[-1][1], a.logs[-1]
    assert a.step() == FMI2_OK   # the instance is unharmed


def test_a_state_of_another_fmu_is_refused():
    a = binding.Slave(standalone.model_file(ArmParameters.prototype()))
    b = binding.Slave(standalone.model_file(ArmParameters.uniform(3)))
    assert a.set_state(b.get_state()) == FMI2_ERROR
    assert "setFMUstate: the state belongs to another FMU" in a.logs[-1][1]
    assert a.set_state(a.get_state()) == FMI2_OK


# ---------------------------------------------------------------------------- guards and refusals

def test_a_bad_parameter_is_refused_at_the_end_of_initialization_naming_it(fmus):
    a = Instance(fmus["standalone"], initialize=False)
    a.fmu.setupExperiment(startTime=0.0)
    a.set({"section[2].L0": float("inf"), "A[2]": -1.0})
    a.fmu.enterInitializationMode()
    with pytest.raises(fmpy.fmi1.FMICallException) as info:
        a.fmu.exitInitializationMode()
    assert info.value.status == FMI2_ERROR
    message = a.logs[-1][1]
    assert "2 problems" in message and "section[2].L0 = inf: expected a finite number > 0 (m)" in message
    assert "A[2] = -1.0: expected a finite number >= 0 (m^2)" in message
    assert a.step() == FMI2_DISCARD and "parameters refused" in a.logs[-1][1]


def test_the_refusals_and_warnings_are_the_pythonfmu_fmus(fmus):
    """The same inputs into both FMUs: the same statuses and the same messages, word for word."""
    logs = {}
    for kind, fmu in fmus.items():
        inst = Instance(fmu, {"max_steps": 1000.0}, debug_logging=False)
        statuses = []
        for inputs in ({"tau[2]": float("nan")}, {"tau[2]": 0.0, "p[9]": 6e5}, {"p[9]": 6e5}, {"p[9]": 3.0},
                       {"tau[9]": 1e7}, {"tau[9]": 0.0}, {"tau[9]": 8e4}):
            inst.set(inputs)
            statuses.append(inst.step())
        statuses.append(inst.step(0.0))
        logs[kind] = (statuses, [(s, m.split("\nTraceback")[0]) for s, m in inst.logs])
    assert logs["standalone"] == logs["pythonfmu"]
    statuses, messages = logs["standalone"]
    assert statuses == [FMI2_DISCARD, FMI2_OK, FMI2_OK, FMI2_OK, FMI2_DISCARD, FMI2_OK, FMI2_OK, FMI2_DISCARD]
    texts = "\n".join(m for _, m in messages)
    assert "tau[2] = nan (N): expected a finite number" in texts
    assert len([m for s, m in messages if s == FMI2_WARNING and "pascals typed as bar" in m]) == 1
    assert "budget of 1000 steps" in texts and "likely cause: the force of 1e+07 N on q[9] (l33)" in texts


def test_logs_reach_the_host_and_the_domain_refusal_keeps_the_state(fmus):
    inst = Instance(fmus["standalone"], debug_logging=False)
    assert inst.step() == FMI2_OK
    q = inst.get(["q[9]"])[0]
    inst.set({"tau[9]": 1e6})
    assert inst.step() == FMI2_DISCARD
    assert "outside the domain of the modal kinematics" in inst.logs[-1][1]
    assert inst.get(["q[9]"])[0] == q and inst.fmu.getRealStatus(2) == pytest.approx(H)


def test_calls_out_of_sequence_and_bad_arguments_are_refused_with_a_line(fmus):
    inst = Instance(fmus["standalone"], initialize=False)
    for call in (lambda: inst.fmu.doStep(0.0, H), lambda: inst.fmu.exitInitializationMode(),
                 lambda: inst.fmu.getInteger([0]), lambda: inst.fmu.setReal([10 ** 6], [1.0])):
        n = len(inst.logs)
        with pytest.raises(fmpy.fmi1.FMICallException) as info:
            call()
        assert info.value.status == FMI2_ERROR and len(inst.logs) == n + 1, inst.logs[n:]
    assert "fmi2DoStep: not allowed in the state instantiated" in inst.logs[-4][1]
    assert "no such variable" in inst.logs[-1][1]


# ------------------------------------------------------------------------- hosts without Python

@pytest.fixture(scope="module")
def checker() -> Path:
    if not os.access(CHECKER, os.X_OK):
        pytest.skip(f"no FMU Compliance Checker at {CHECKER}")
    return CHECKER


def _assert_clean(run: subprocess.CompletedProcess) -> None:
    log = run.stdout + run.stderr
    assert run.returncode == 0, log[-3000:]
    assert re.search(r"FMU reported:\s+0 warning\(s\) and error\(s\)", log), log[-3000:]
    assert re.search(r"Checker reported:\s+0 Warning\(s\)\s+0 Error\(s\)", log), log[-3000:]


def _check(checker: Path, fmu: Path, cwd: Path, prefix=()) -> subprocess.CompletedProcess:
    out = cwd / "result.csv"
    return subprocess.run([*prefix, str(checker), "-s", "2", "-h", "0.0333333", "-o", str(out), str(fmu)],
                          cwd=cwd, env=CLEAN_ENV, capture_output=True, text=True, timeout=300)


def test_the_checker_runs_it_plainly_and_from_a_copy_elsewhere(checker, fmus, tmp_path):
    _assert_clean(_check(checker, fmus["standalone"], tmp_path))
    elsewhere = tmp_path / "somewhere" / "else"
    elsewhere.mkdir(parents=True)
    copy = shutil.copy(fmus["standalone"], elsewhere / "Copy.fmu")
    _assert_clean(_check(checker, Path(copy), elsewhere))


def test_the_checker_and_the_c_host_run_it_where_no_python_is_reachable(checker, fmus, tmp_path):
    """As root, in a mount namespace (unshare -m) with every Python installation, this venv and every
    libpython hidden under empty tmpfs mounts (tests/hide_python.sh, which first proves that no Python
    starts there)."""
    if os.geteuid() != 0:
        pytest.skip("needs root, for unshare -m and the mounts that hide Python")
    if not shutil.which("unshare"):
        pytest.skip("no unshare (util-linux)")
    import sys

    prefix = ["unshare", "-m", "sh", str(HIDE_PYTHON), sys.prefix, sys.base_prefix, "--"]
    run = _check(checker, fmus["standalone"], tmp_path, prefix)
    assert "hide_python: no Python starts here" in run.stdout, run.stdout[-3000:] + run.stderr[-3000:]
    _assert_clean(run)
    host = tmp_path / "fmi2_host"
    subprocess.run([builder.c_compiler(), "-O1", "-o", str(host), str(TESTS_DIR / "fmi2_host.c"), "-ldl"], check=True)
    unpacked = unpack(fmus["standalone"], tmp_path / "unpacked")
    vr = binding.Slave(standalone.model_file(ArmParameters.prototype())).vr
    args = [str(host), str(unpacked), "ContinuumArm", "3", "30", repr(H), str(vr["p[9]"]), "6.0", str(vr["tip[3].x"])]
    run = subprocess.run([*prefix, *args], cwd=tmp_path, env=CLEAN_ENV, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    cycles = [line.split() for line in run.stdout.splitlines() if line.startswith("cycle ")]
    reference = Instance(fmus["standalone"]).run(30, {"p[9]": 6.0})[-1]
    expected = reference[Instance(fmus["standalone"], initialize=False).outputs.index("tip[3].x")]
    assert len(cycles) == 3
    for words in cycles:
        row = dict(zip(words[::2], words[1::2]))
        assert row["instantiate"] == "OK" and row["status"] == "0" and row["libpython"] == "0", row
        assert float(row["output"]) == pytest.approx(expected, abs=1e-12), (row, expected)   # its own time grid
