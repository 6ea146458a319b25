"""The standalone payload FMU (`continuum-arm build-payload --standalone`: kernel/payload_slave.c under
kernel/fmi2.c, no Python at run time) against the pythonfmu payload FMU, through fmpy.

What tests/fmu/test_payload.py runs on both FMUs (validation, the released mass against a tight numerical
solution, refusals naming the variable, the Compliance Checker) is not repeated here. Here: the two FMUs
give the same numbers bitwise (they step with the same C propagator and the same operations) and the
same refusals word for word; a state restored into a fresh instance steps on bitwise; damaged and
foreign state buffers and model files are refused with a message; the binary needs nothing but the C
library; the Compliance Checker and the suite's C host run it where no Python is reachable at all.
"""
from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")

from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.simulation import instantiate_fmu  # noqa: E402
from fmi_helpers import (CHECKER, CLEAN_ENV, FMI2_DISCARD, FMI2_ERROR, FMI2_OK, HIDE_PYTHON, TESTS_DIR,  # noqa: E402
                         PAYLOAD_STEP as H, PAYLOAD_WEIGHT_Z as WEIGHT_Z, Instance)
from sanitized_fmu import unpack  # noqa: E402

from continuum_arm.fmu import builder, payload_slave, standalone  # noqa: E402
from continuum_arm.model.payload import PayloadParameters  # noqa: E402

RELEASED = {"mass0_at_rest": 0.0, "mass0.x": 0.004, "mass0.y": -0.002, "mass0.z": 0.43, "mass0.vy": 0.05}
# Tip inputs that move (set before the step at that index): a master feeding the arm's tip in.
TIP_INPUTS = {0: {"tip.vz": -0.02}, 40: {"tip.x": 0.01, "tip.vx": 0.3}, 90: {"tip.vx": -0.1, "tip.z": 0.47},
              150: {"tip.vx": 0.0, "tip.vz": 0.0}}


def _run(fmu: Path, start: dict, steps: int, h: float = H) -> np.ndarray:
    inst = Instance(fmu, start)
    rows = [inst.all_outputs()]
    for k in range(steps):
        inst.set(TIP_INPUTS.get(k, {}))
        assert inst.step(h) == FMI2_OK, inst.errors()
        rows.append(inst.all_outputs())
    return np.array(rows)


# ------------------------------------------------------------------------------- the same numbers

@pytest.mark.parametrize("start, h", [(RELEASED, H), ({}, 1.0 / 256.0), ({**RELEASED, "c": 0.0, "k": 40.0}, 0.01)])
def test_the_two_fmus_give_the_same_outputs_bitwise(payload_fmus, start, h):
    """A released mass and one at rest, the tip moving: every output after every step, bitwise."""
    a, b = (_run(payload_fmus[kind], start, 200, h) for kind in ("standalone", "pythonfmu"))
    assert np.array_equal(a, b), f"largest difference {np.abs(a - b).max():.3g}"
    assert np.ptp(a[:, 0]) > 1e-3, "the tip moved nothing"


def test_the_model_file_holds_the_interface_of_the_pythonfmu_fmu(payload_fmus):
    """Names, causalities and start values of resources/continuum_arm_payload.bin against the
    modelDescription: the file the C slave reads is the FMU's interface."""
    md = fmpy.read_model_description(str(payload_fmus["standalone"]))
    with zipfile.ZipFile(payload_fmus["standalone"]) as z:
        data = z.read(f"resources/{standalone.PAYLOAD_MODEL_FILE}")
    assert data == standalone.payload_model_file({v.name: float(v.start) for v in md.modelVariables if v.start})
    assert [v.name for v in md.modelVariables] == [v.name for v in payload_slave.VARIABLES]
    inst = Instance(payload_fmus["standalone"], initialize=False)
    starts = {v.name: float(v.start) for v in md.modelVariables if v.start is not None}
    np.testing.assert_array_equal(inst.get(list(starts)), list(starts.values()))


def test_the_refusals_are_the_pythonfmu_fmus_word_for_word(payload_fmus):
    logs = {}
    for kind, fmu in payload_fmus.items():
        inst = Instance(fmu, RELEASED, debug_logging=False)
        statuses = []
        for inputs, h in (({"tip.z": math.nan, "tip.vx": math.inf}, H), ({"tip.z": 0.474, "tip.vx": 0.0}, H),
                          ({}, 0.0), ({}, -H), ({}, math.nan), ({"tip.vy": 0.1}, H)):
            inst.set(inputs)
            statuses.append(inst.step(h))
        inst.t += 0.5 * H   # a master that lost its time
        statuses.append(inst.step(H))
        logs[kind] = (statuses, [(s, m.split("\nTraceback")[0]) for s, m in inst.logs])
    assert logs["standalone"] == logs["pythonfmu"]
    statuses, messages = logs["standalone"]
    assert statuses == [FMI2_DISCARD, FMI2_OK, FMI2_DISCARD, FMI2_DISCARD, FMI2_DISCARD, FMI2_OK, FMI2_DISCARD]
    texts = [m for _, m in messages]
    assert ("doStep(t = 0.0 s, h = 0.001 s) discarded: input tip.z = nan (m), tip.vx = inf (m/s): expected a "
            "finite number; state and outputs kept at t = 0.0 s") in texts
    assert any("step size h = -0.001 s: expected a finite number > 0" in m for m in texts)
    assert any("currentCommunicationPoint t = 0.0025 s: expected the end of the last step, 0.002 s" in m for m in texts)


def test_values_that_cannot_be_set_are_refused_naming_them(payload_fmus):
    messages = {}
    for kind, fmu in payload_fmus.items():
        inst = Instance(fmu, {})
        for vr, value in ((inst.vr["F.x"], 1.0), (inst.vr["k"], 5.0)):
            try:
                inst.fmu.setReal([vr], [value])
            except FMICallException:
                pass
        messages[kind] = [m for s, m in inst.logs if s >= FMI2_ERROR]
    assert messages["standalone"] == messages["pythonfmu"]
    assert messages["standalone"] == [
        "F.x is an output; setting it to 1.0 is ignored",
        "k is a fixed parameter; it can only be set before the end of initialization (now stepping); 5.0 is ignored"]


def test_a_refusal_lists_every_problem_in_the_pythonfmu_fmus_words(payload_fmus):
    bad = {"m": math.inf, "k": 0.0, "c": -1.0, "rest_length": math.nan, "g[3]": -math.inf, "mass0_at_rest": 2.0,
           "mass0.vz": math.nan}
    messages = {}
    for kind, fmu in payload_fmus.items():
        inst = Instance(fmu, initialize=False)
        inst.fmu.setupExperiment(startTime=math.inf)
        inst.set(bad)
        inst.fmu.enterInitializationMode()
        try:
            inst.fmu.exitInitializationMode()
        except FMICallException:
            pass
        messages[kind] = inst.logs[-1][1]
    assert messages["standalone"] == messages["pythonfmu"]
    assert messages["standalone"].splitlines() == [
        "parameters refused at the end of initialization (8 problems):",
        "  m = inf: expected a finite number", "  rest_length = nan: expected a finite number",
        "  k = 0.0: expected > 0 (N/m)", "  c = -1.0: expected >= 0 (N s/m)",
        "  g[1], g[2], g[3] = (0.0, 0.0, -inf): expected 3 finite numbers (m/s^2)",
        "  mass0_at_rest = 2.0: expected 0 or 1", "  mass0.vz = nan: expected a finite number",
        "  start time = inf: expected a finite number (s)",
        "Every doStep of this instance will be discarded."]


# ------------------------------------------------------------------------------------ the FMU state

def test_a_state_restored_into_a_fresh_instance_steps_on_bitwise(payload_fmus):
    fmu = payload_fmus["standalone"]
    a = Instance(fmu, RELEASED)
    a.run(7, {"tip.vz": -0.03})
    state = a.fmu.getFMUstate()
    t_saved = a.t
    first = a.run(30, {"tip.x": 0.01, "tip.vx": 0.2})
    a.fmu.setFMUstate(state)
    a.t = t_saved
    assert np.array_equal(a.run(30, {"tip.x": 0.01, "tip.vx": 0.2}), first)
    data = bytes(a.fmu.serializeFMUstate(state))
    assert data[:8] == b"CAPSTAT\0"
    fresh = Instance(fmu, initialize=False)   # instantiated only: never initialized
    fresh.fmu.setFMUstate(fresh.fmu.deSerializeFMUstate(data))
    fresh.t = t_saved
    assert fresh.fmu.getRealStatus(2) == t_saved   # fmi2LastSuccessfulTime
    assert np.array_equal(fresh.run(30, {"tip.x": 0.01, "tip.vx": 0.2}), first)
    refused = Instance(fmu, initialize=False)      # a state of refused parameters keeps its refusal
    refused.fmu.setupExperiment(startTime=0.0)
    refused.set({"k": -1.0})
    refused.fmu.enterInitializationMode()
    with pytest.raises(FMICallException):
        refused.fmu.exitInitializationMode()
    other = Instance(fmu, initialize=False)
    other.fmu.setFMUstate(other.fmu.deSerializeFMUstate(bytes(refused.fmu.serializeFMUstate(
        refused.fmu.getFMUstate()))))
    assert other.step() == FMI2_DISCARD and "k = -1.0: expected > 0 (N/m)" in other.logs[-1][1]


@pytest.mark.parametrize("damage, text", [
    (lambda d: d[:-9], "truncated or padded"), (lambda d: d[:20], "truncated"), (lambda d: d + b"\0", "padded"),
    (lambda d: d[:60] + bytes([d[60] ^ 4]) + d[61:], "damaged"),
    (lambda d: b"CASTATE\0" + d[8:], "not an FMU state of a payload")])
def test_a_damaged_state_buffer_is_refused_with_a_message(payload_fmus, damage, text):
    a = Instance(payload_fmus["standalone"], RELEASED)
    good = a.run(3, {"tip.vx": 0.1})[-1]
    data = bytes(a.fmu.serializeFMUstate(a.fmu.getFMUstate()))
    with pytest.raises(FMICallException) as info:
        a.fmu.deSerializeFMUstate(bytes(damage(data)))
    assert info.value.status == FMI2_ERROR
    assert text in a.logs[-1][1] and "deSerializeFMUstate" in a.logs[-1][1], a.logs[-1]
    assert np.array_equal(a.all_outputs(), good) and a.step() == FMI2_OK   # the instance is unharmed


def test_a_state_of_another_fmu_is_refused(payload_fmus, standalone_fmu, tmp_path):
    """(The instance that refuses is made last: fmpy sends every FMU's messages to the last logger given.)"""
    heavy = standalone.build_payload_standalone_fmu(tmp_path / "Heavy.fmu", PayloadParameters(m=0.2))
    for other, text in ((heavy, "belongs to another FMU"), (standalone_fmu, "not an FMU state of a payload")):
        b = Instance(other)
        data = bytes(b.fmu.serializeFMUstate(b.fmu.getFMUstate()))
        a = Instance(payload_fmus["standalone"])
        with pytest.raises(FMICallException):
            a.fmu.deSerializeFMUstate(data)
        assert text in a.logs[-1][1], a.logs[-1]
    data = bytes(a.fmu.serializeFMUstate(a.fmu.getFMUstate()))
    arm = Instance(standalone_fmu)   # and the arm refuses the payload's
    with pytest.raises(FMICallException):
        arm.fmu.deSerializeFMUstate(data)
    assert "not an FMU state of a continuum arm" in arm.logs[-1][1]


# ------------------------------------------------------------------------------------- the binary

@pytest.mark.parametrize("damage, text", [(lambda d: d[:-3], "damaged"), (lambda d: d[:10], "not a model file"),
                                          (lambda d: d[:30] + bytes([d[30] ^ 1]) + d[31:], "damaged"),
                                          (lambda d: b"", "not a model file"), (None, "cannot read the model file")])
def test_a_damaged_or_missing_model_file_fails_instantiation_with_a_message(payload_fmus, tmp_path, damage, text):
    folder = unpack(payload_fmus["standalone"], tmp_path)
    model = folder / "resources" / standalone.PAYLOAD_MODEL_FILE
    if damage is None:
        model.unlink()
    else:
        model.write_bytes(damage(model.read_bytes()))
    logs = []
    md = fmpy.read_model_description(str(payload_fmus["standalone"]))
    with pytest.raises(Exception, match="Failed to instantiate"):
        instantiate_fmu(str(folder), md, "CoSimulation", logger=lambda *args: logs.append(args[-1].decode()))
    assert any(text in m for m in logs), logs


def test_the_binary_needs_only_the_c_library_and_exports_only_fmi2(payload_fmus, tmp_path):
    folder = unpack(payload_fmus["standalone"], tmp_path)
    binaries = sorted((folder / "binaries" / "linux64").iterdir())
    assert [so.name for so in binaries] == ["Payload.so"]
    dynamic = subprocess.run(["readelf", "-d", str(binaries[0])], capture_output=True, text=True, check=True).stdout
    assert set(re.findall(r"\(NEEDED\)\s+Shared library: \[(.+)\]", dynamic)) <= {"libc.so.6", "libm.so.6"}
    exported = subprocess.run(["nm", "-D", "--defined-only", str(binaries[0])], capture_output=True, text=True,
                              check=True).stdout.split()[2::3]
    assert "fmi2DoStep" in exported and all(name.startswith("fmi2") for name in exported), exported


# ----------------------------------------------------------------------------- hosts without Python

@pytest.fixture(scope="module")
def checker() -> Path:
    if not os.access(CHECKER, os.X_OK):
        pytest.skip(f"no FMU Compliance Checker at {CHECKER}")
    return CHECKER


def _check(checker: Path, fmu: Path, cwd: Path, prefix=()) -> tuple[subprocess.CompletedProcess, np.ndarray]:
    """The Compliance Checker over 2 s at the 30 Hz step, 0 warnings and 0 errors; its result's F.z."""
    out = cwd / "result.csv"
    run = subprocess.run([*prefix, str(checker), "-s", "2", "-h", "0.0333333", "-o", str(out), str(fmu)], cwd=cwd,
                         env=CLEAN_ENV, capture_output=True, text=True, timeout=300)
    log = run.stdout + run.stderr
    assert run.returncode == 0, log[-3000:]
    assert re.search(r"FMU reported:\s+0 warning\(s\) and error\(s\)", log), log[-3000:]
    assert re.search(r"Checker reported:\s+0 Warning\(s\)\s+0 Error\(s\)", log), log[-3000:]
    with out.open() as f:
        header = [h.strip('"') for h in f.readline().strip().split(",")]
    return run, np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)[:, header.index("F.z")]


def test_the_checker_runs_a_copy_elsewhere(checker, payload_fmus, tmp_path):
    elsewhere = tmp_path / "somewhere" / "else"
    elsewhere.mkdir(parents=True)
    copy = Path(shutil.copy(payload_fmus["standalone"], elsewhere / "Copy.fmu"))
    _, force = _check(checker, copy, elsewhere)
    np.testing.assert_allclose(force, WEIGHT_Z, rtol=0, atol=1e-12)


def test_the_checker_and_the_c_host_run_it_where_no_python_is_reachable(checker, payload_fmus, tmp_path):
    """As root, in a mount namespace (unshare -m) with every Python installation, this venv and every
    libpython hidden (tests/hide_python.sh, which first proves that no Python starts there)."""
    if os.geteuid() != 0:
        pytest.skip("needs root, for unshare -m and the mounts that hide Python")
    if not shutil.which("unshare"):
        pytest.skip("no unshare (util-linux)")
    prefix = ["unshare", "-m", "sh", str(HIDE_PYTHON), sys.prefix, sys.base_prefix, "--"]
    run, force = _check(checker, payload_fmus["standalone"], tmp_path, prefix)
    assert "hide_python: no Python starts here" in run.stdout, run.stdout[-3000:]
    assert force.size == 61
    np.testing.assert_allclose(force, WEIGHT_Z, rtol=0, atol=1e-12)

    host = tmp_path / "fmi2_host"
    subprocess.run([builder.c_compiler(), "-O1", "-o", str(host), str(TESTS_DIR / "fmi2_host.c"), "-ldl"], check=True)
    unpacked = unpack(payload_fmus["standalone"], tmp_path / "unpacked")
    vr = {v.name: k for k, v in enumerate(payload_slave.VARIABLES)}
    args = [str(host), str(unpacked), "Payload", "3", "40", repr(H), str(vr["tip.vz"]), "-0.05", str(vr["F.z"])]
    run = subprocess.run([*prefix, *args], cwd=tmp_path, env=CLEAN_ENV, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    cycles = [dict(zip(words[::2], words[1::2])) for words in
              (line.split() for line in run.stdout.splitlines() if line.startswith("cycle "))]
    expected = Instance(payload_fmus["standalone"], {"tip.vz": -0.05}).run(40, h=H)[-1][   # the host's sequence
        Instance(payload_fmus["standalone"], initialize=False).outputs.index("F.z")]
    assert len(cycles) == 3 and expected != WEIGHT_Z
    for row in cycles:
        assert row["instantiate"] == "OK" and row["status"] == "0" and row["libpython"] == "0", row
        assert float(row["output"]) == expected, (row, expected)
