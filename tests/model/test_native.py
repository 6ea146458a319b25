"""The compiled pipeline (continuum_arm/kernel): portable machine code, nothing compiled at load, and
CVODE's failures reported with the state kept. Its numbers are tested against brute force in
test_eq58_terms.py and test_dynamics.py, its integration in test_simulation.py."""
from __future__ import annotations

import platform
import re
import shutil
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from continuum_arm import ArmParameters, ContinuumArm
from continuum_arm.kernel import binding
from continuum_arm.simulation.integration import FIRST_STEP

# Instructions beyond the baseline x86-64 set (SSE2): any VEX/EVEX-encoded one uses a v-mnemonic or
# ymm/zmm registers; SSE3..SSE4.2 ones by name.
BEYOND_BASELINE = re.compile(r"\t(v[a-z0-9]+|pshufb|ptest|pmulld|pminsd|pmaxsd|roundsd|roundpd|blendvpd|"
                             r"dpps|dppd|popcnt|lzcnt|tzcnt|andn|bzhi|pdep|pext|shlx|shrx|sarx)\b|%[yz]mm")


@pytest.mark.skipif(platform.machine().lower() not in ("x86_64", "amd64"), reason="an x86-64 check")
@pytest.mark.skipif(shutil.which("objdump") is None, reason="objdump (binutils) is not installed")
def test_the_kernel_runs_on_every_x86_64_cpu():
    """The library runs on every x86-64 CPU as it is: compiled for -march=x86-64; instructions beyond it
    only in the AVX2 clones of the hot functions, each beside its baseline twin and picked at load by a
    resolver (GCC's target_clones), so a CPU without AVX2 never meets them."""
    path = binding.library()._name
    listing = subprocess.run(["objdump", "-d", "--no-show-raw-insn", path], capture_output=True, text=True,
                             check=True).stdout
    assert "ca_forward_dynamics" in listing
    function, beyond, clones = None, [], set()
    for line in listing.splitlines():
        header = re.match(r"[0-9a-f]+ <(.+)>:$", line)
        if header:
            function = header.group(1)
            if function.endswith(".avx2"):
                clones.add(function[: -len(".avx2")])
        elif BEYOND_BASELINE.search(line) and not (function or "").endswith(".avx2"):
            beyond.append(f"{function}: {line.strip()}")
    assert not beyond, f"{len(beyond)} instructions beyond x86-64 outside the AVX2 clones, e.g. {beyond[:3]}"
    assert {"evaluate_tables", "recursion", "coriolis_terms"} <= clones, clones
    for name in clones:
        assert f"<{name}.default>:" in listing and f"<{name}.resolver>:" in listing, name


def test_the_fmu_runs_with_no_compiler_and_no_jit(tmp_path):
    """The FMU carries the compiled C slave (with SUNDIALS and its license); a fresh process with no
    compiler on PATH runs its first doStep, and neither numba nor a compiler is involved."""
    from continuum_arm.fmu.builder import build_fmu

    fmu = build_fmu(tmp_path / "arm.fmu", ArmParameters.prototype())
    names = zipfile.ZipFile(fmu).namelist()
    assert "resources/linux64/continuum_arm_slave.so" in names, names
    assert any(re.fullmatch(r"resources/linux64/libsundials_cvode-.*\.so.*", n) for n in names), names
    assert any(n.startswith("documentation/licenses/") for n in names), names
    script = f"""
import sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
md = read_model_description({str(fmu)!r})
slave = FMU2Slave(guid=md.guid, unzipDirectory=extract({str(fmu)!r}), modelIdentifier=md.coSimulation.modelIdentifier)
slave.instantiate(); slave.setupExperiment(startTime=0.0); slave.enterInitializationMode(); slave.exitInitializationMode()
ref = {{v.name: v.valueReference for v in md.modelVariables}}
slave.setReal([ref["p[9]"]], [3.0])
slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.1)  # raises unless fmi2OK
q9 = slave.getReal([ref["q[9]"]])[0]
print("ok", q9, "numba" in sys.modules, "sksundae" in sys.modules)
sys.stdout.flush()
import os; os._exit(0)
"""
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
                         env={"PATH": "", "CC": "/nonexistent", "HOME": str(tmp_path)}, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    status, q9, numba, sksundae = run.stdout.split()[-4:]
    assert status == "ok" and float(q9) > 1e-5         # fmi2OK, and the actuator extended (8e-5 m)
    assert numba == "False" and sksundae == "False"     # no JIT; SUNDIALS loaded without scikit-sundae's modules


def test_cvode_failure_is_reported_and_the_state_kept():
    """Past its step budget CVODE stops; the message names the time and the cause, the state stays at the
    last good time, and a later advance from there works."""
    arm = ContinuumArm(ArmParameters.prototype(), progress=False)
    solver = binding.Solver(arm.kernel, arm.params.per_actuator("area"), arm.params.pressure_rate,
                            1e-6, 1e-9, FIRST_STEP, max_steps=20)
    x0 = np.zeros(18)
    solver.set_state(0.0, x0)
    solver.set_inputs(0.0, np.zeros(9), np.full(9, 3.0), np.zeros(9), np.zeros((3, 3)))
    assert solver.advance(2e-6) is None
    good = solver.x.copy()
    problem = solver.advance(1.0)
    assert problem and "CV_TOO_MUCH_WORK" in problem and "on the way to 1 s" in problem, problem
    np.testing.assert_array_equal(solver.x, good)
    assert solver.advance(4e-6) is None and np.all(np.isfinite(solver.x)) and not np.array_equal(solver.x, good)


def test_solver_settings_are_checked():
    arm = ContinuumArm(ArmParameters.uniform(1), progress=False)
    with pytest.raises(ValueError, match=r"jacobian = 'exact': expected one of \['forward', 'central'\]"):
        binding.Solver(arm.kernel, np.zeros(3), 0.0, 1e-6, 1e-9, FIRST_STEP, 100, jacobian="exact")
    with pytest.raises(ValueError, match="expected a contiguous float64 array of 3 entries"):
        arm.kernel.forward_dynamics(np.zeros(4), np.zeros(3), np.zeros(3))
