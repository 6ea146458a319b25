"""The FMU in third-party FMI hosts: OSP libcosim, Ecos (Python API and the native `ecos` program), fmpy.

Both kinds of the arm's FMU (tests/conftest.py `arm_fmu`) run in every host. Every host runs in a
Python process of its own (`_start_host`): a host that crashes (libcosim and Ecos abort or segfault on
some FMU failures, see `continuum_arm.cosim.hosts`) then fails one test with its output instead of ending the
session. Neither FMU needs a Python package: venvs made of links to this one's packages, less scipy or
scikit-sundae (SUNDIALS), run them, and the payload FMU (its slave in C too), as this one does.

Without Intel TBB (libtbb.so.12, which Ecos links; `make test` installs it as root) the two Ecos hosts are
left out of the planar runs and the other tests that run Ecos are skipped, each with the reason
(requirements_of_hosts.py); the other hosts and the library are compared as before.

The planar scenario is the paper's Sec. 5.4 (p[9] = 6 bar from 0 s, p[5] = 5 bar from 3.2 s, p[1] = 5 bar
from 7.55 s), on a communication grid of 1/32 s, so that every host's times are exact binary fractions
(Ecos adds up its step sizes; at 0.05 s its times drift by 1e-17 s and the solver's restarts with them,
see `continuum_arm.cosim.hosts`); the events move to the nearest grid points, 3.1875 s and 7.5625 s, and the run
ends at 8 s, after all three.
"""
from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import time
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from continuum_arm.cosim import hosts
from continuum_arm.simulation.integration import simulate
from fmi_helpers import HOST_TIMEOUT, finish_host
from requirements_of_hosts import ECOS_MISSING, requires_ecos

STEP = 1.0 / 32.0      # s, communication step (a power of two: exact times in every host)
STOP = 8.0             # s, after the third event
RATE = 12.5            # bar/s, the FMU's default pressure rate limit (Sec. 5.1)


def _on_grid(t: float) -> float:
    return round(t / STEP) * STEP


# Sec. 5.4, planar bending: (paper time, input, bar).
PLANAR = [hosts.InputEvent(_on_grid(t), name, value)
          for t, name, value in ((0.0, "p[9]", 6.0), (3.2, "p[5]", 5.0), (7.55, "p[1]", 5.0))]
ECOS_HOSTS = ("ecos", "ecos_cli")
HOSTS = ("fmpy", "libcosim") + (ECOS_HOSTS if ECOS_MISSING is None else ())  # Ecos needs libtbb.so.12
TIP_TOL = 1e-6         # m, the agreement required between every pair of runs
EXACT_TOL = 1e-12      # m, between runs that all hold doubles (all but the ecos CSV)
CSV_ROUNDING = 5e-7    # m, half the last digit of the ecos CSV (6 decimals)

# Python code run in each host's process: argv = host, fmu, events (JSON), stop, step, out.npz, workdir.
HOST_SCRIPT = """
import json, sys, time
import numpy as np
import continuum_arm.simulation.integration  # this checkout's package and compiled kernels, before the FMU
from continuum_arm.cosim import hosts
host, fmu, events, stop, step, out, workdir = sys.argv[1:]
events = [hosts.InputEvent(*e) for e in json.loads(events)]
extra = {"workdir": workdir} if host == "ecos_cli" else {}
start = time.perf_counter()
run = getattr(hosts, "run_" + host)(fmu, events, float(stop), float(step), **extra)
np.savez(out, t=run.t, q=run.q, tips=run.tips, p_limited=run.p_limited, wall=time.perf_counter() - start)
"""


@pytest.fixture(scope="module")
def fmu(arm_fmu) -> Path:
    """The prototype's FMU of each kind in turn (order 11), built once per session."""
    return arm_fmu


@pytest.fixture(scope="module")
def payload_fmu(payload_fmus) -> Path:
    """The pythonfmu payload FMU (tests/conftest.py)."""
    return payload_fmus["pythonfmu"]


def _start_host(host: str, fmu: Path, folder: Path, events=PLANAR, stop=STOP, step=STEP) -> subprocess.Popen:
    folder.mkdir(parents=True, exist_ok=True)
    args = [sys.executable, "-c", HOST_SCRIPT, host, str(fmu), json.dumps([list(e) for e in events]),
            repr(stop), repr(step), str(folder / "run.npz"), str(folder / "ecos")]
    with (folder / "log.txt").open("w") as log:  # the child keeps its own copy of the descriptor
        return subprocess.Popen(args, cwd=folder, stdout=log, stderr=subprocess.STDOUT, text=True)


@pytest.fixture(scope="module")
def planar_runs(fmu, tmp_path_factory, prototype_arm) -> dict[str, dict[str, np.ndarray]]:
    """The planar scenario in every host and in the library, keyed by host ("library" for the library)."""
    root = tmp_path_factory.mktemp("planar")
    # the longest: compiles first
    procs = {"ecos_cli": _start_host("ecos_cli", fmu, root / "ecos_cli")} if "ecos_cli" in HOSTS else {}
    runs = {}
    for host in HOSTS:
        if host not in procs:
            runs[host] = finish_host(_start_host(host, fmu, root / host), host, root / host)
    t = np.arange(round(STOP / STEP) + 1) * STEP
    arm = prototype_arm
    samples = hosts.zero_order_hold(PLANAR, [f"p[{k + 1}]" for k in range(arm.n_dof)], t)
    start = time.perf_counter()
    lib = simulate(arm, t, np.zeros(arm.n_dof), np.zeros(arm.n_dof), p=samples)
    runs["library"] = {"t": lib.t, "q": lib.q, "tips": lib.tips, "p_limited": lib.p_limited,
                       "wall": time.perf_counter() - start}
    for host, proc in procs.items():
        runs[host] = finish_host(proc, host, root / host)
    return runs


# ------------------------------------------------------------------------------------ agreement

def test_every_host_runs_the_whole_grid(planar_runs):
    n = round(STOP / STEP)
    for host, run in planar_runs.items():
        assert run["t"].shape == (n + 1,), host
        np.testing.assert_allclose(run["t"], np.arange(n + 1) * STEP, rtol=0, atol=1e-12, err_msg=host)
        assert run["q"].shape == (n + 1, 9) and run["tips"].shape == (n + 1, 3, 3), host
        assert np.all(np.isfinite(run["tips"])) and np.all(np.isfinite(run["q"])), host


@requires_ecos
def test_the_ecos_hosts_take_part_in_the_planar_runs(planar_runs):
    assert set(ECOS_HOSTS) <= set(planar_runs), sorted(planar_runs)


def test_hosts_and_library_agree_in_the_tips(planar_runs):
    """Every pair within 1e-6 m at every communication point; the runs that hold doubles within 1e-12 m.

    The ecos CSV has 6 decimals, so it can differ by rounding (5e-7 m) and no more.
    """
    names = list(planar_runs)
    report = []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            diff = float(np.abs(planar_runs[a]["tips"] - planar_runs[b]["tips"]).max())
            report.append(f"{a}-{b}: {diff:.2e} m")
            assert diff <= TIP_TOL, f"{a} and {b} differ by {diff:.3g} m in the tips"
            exact = "ecos_cli" not in (a, b)
            assert diff <= (EXACT_TOL if exact else CSV_ROUNDING + EXACT_TOL), (
                f"{a} and {b} differ by {diff:.3g} m in the tips: " + "; ".join(report))
    print("max tip differences:", "; ".join(report))


def test_hosts_and_library_agree_in_q(planar_runs):
    lib = planar_runs["library"]["q"]
    for host in HOSTS:
        diff = float(np.abs(planar_runs[host]["q"] - lib).max())
        assert diff <= (CSV_ROUNDING if host == "ecos_cli" else 0.0) + EXACT_TOL, f"{host}: q differs by {diff:.3g} m"


def test_each_host_applies_an_input_from_its_communication_point(planar_runs):
    """The rate-limited pressure leaves 0 in the step after its event and not before (manipulator,
    set_real and the scenario file each act at the right step)."""
    for event in PLANAR:
        k = round(event.time / STEP)
        j = int(event.input[2:-1]) - 1
        for host, run in planar_runs.items():
            p = run["p_limited"][:, j]
            assert np.all(p[: k + 1] == 0.0), f"{host}: {event.input} moved before its event at {event.time} s"
            assert p[k + 1] == pytest.approx(RATE * STEP, abs=1e-6), f"{host}: {event.input} at step {k + 1}"


def test_the_arm_bends_in_the_plane_of_the_scenario(planar_runs):
    """A check that the scenario is not trivial: the pressured actuators extend, the tip moves by cm."""
    run = planar_runs["library"]
    q, tips = run["q"], run["tips"]
    assert q[-1, 8] > 0.01 and q[-1, 4] > 0.01 and q[-1, 0] > 0.001, q[-1]
    assert np.linalg.norm(tips[-1, 2] - tips[0, 2]) > 0.02, tips[-1, 2]


# -------------------------------------------------------------------------------- the ecos program

def test_ecos_executable_is_made_executable_and_needs_no_environment():
    """ecospy installs `ecos` without the execute bit; hosts sets it. No environment is prepared for it:
    the FMU's loader starts the Python the FMU was built for (tests/hosts/test_native_hosts.py)."""
    program = hosts.ecos_executable()
    assert program.name == "ecos" and os.access(program, os.X_OK)
    assert program.stat().st_mode & stat.S_IXUSR
    assert not hasattr(hosts, "ecos_cli_environment") and not hasattr(hosts, "HARD_EXIT_ENV")


def test_scenario_config_groups_events_by_time_in_the_ecos_schema():
    events = [hosts.InputEvent(0.0, "p[9]", 6.0), hosts.InputEvent(0.5, "p[5]", 5.0),
              hosts.InputEvent(0.5, "tau[1]", -2.5)]
    root = ET.fromstring(hosts.scenario_config_xml(events, 0.05, 1.0))
    ns = {"ecos": hosts.SCENARIO_NS}
    assert root.tag == f"{{{hosts.SCENARIO_NS}}}Scenario"
    actions = root.findall("ecos:action", ns)
    assert [float(a.get("t")) for a in actions] == [0.0, 0.5]
    second = [(v.get("id"), float(v.find("ecos:real", ns).get("value"))) for v in actions[1]]
    assert second == [("instance::p[5]", 5.0), ("instance::tau[1]", -2.5)]


def test_events_off_the_grid_or_unknown_inputs_are_refused(fmu, tmp_path):
    with pytest.raises(ValueError, match=r"expected a communication point"):
        hosts.scenario_config_xml([hosts.InputEvent(0.175, "p[1]", 1.0)], 0.05, 1.0)
    with pytest.raises(ValueError, match=r"'q\[1\]' is not an input"):
        hosts.run_ecos_cli(fmu, [hosts.InputEvent(0.0, "q[1]", 1.0)], 1.0, 0.05, tmp_path)
    with pytest.raises(ValueError, match=r"at least 10 steps"):
        hosts.run_ecos_cli(fmu, [], 0.25, 0.05, tmp_path)
    with pytest.raises(ValueError, match=r"whole number of nanoseconds"):
        hosts.run_libcosim(fmu, [], 1.0, 1.0 / 3.0)


# ----------------------------------------------------------------- one process, several instances

INSTANTIATE_AGAIN = """
import json, sys
from fmpy import simulate_fmu
fmu = sys.argv[1]
tips = []
for run in range(2):  # the second run finds the package imported from the first run's deleted folder
    r = simulate_fmu(fmu, stop_time=0.25, output_interval=0.03125, output=["tip[3].x", "tip[3].z"],
                     start_values={"p[9]": 6.0})
    tips.append([float(r["tip[3].x"][-1]), float(r["tip[3].z"][-1]), len(r)])
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimManipulator import CosimManipulator
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave
ex = CosimExecution.from_step_size(step_size=31_250_000)
index = ex.add_local_slave(local_slave=CosimLocalSlave(fmu_path=fmu, instance_name="arm"))
vr = {v.name.decode(): v.reference for v in ex.slave_variables(index)}
ex.real_initial_value(index, vr["p[9]"], 6.0)
observer = CosimObserver.create_last_value()
ex.add_observer(observer=observer)
steps = [ex.step() for _ in range(8)]
tips.append(observer.last_real_values(index, [vr["tip[3].x"], vr["tip[3].z"]]) + [sum(steps) + 1])
print("TIPS", json.dumps(tips), flush=True)
"""


def test_one_process_instantiates_the_fmu_again(fmu, tmp_path):
    """Two fmpy runs and then libcosim in one process that did not import continuum_arm beforehand.

    pythonfmu 0.7.0 imports the slave module once per process, and fmpy deletes its extraction folder
    after each run: the second instance must neither lose the module nor need the deleted files.
    """
    proc = subprocess.run([sys.executable, "-c", INSTANTIATE_AGAIN, str(fmu)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=HOST_TIMEOUT)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"exit code {proc.returncode}:\n{out[-6000:]}"
    line = next(x for x in proc.stdout.splitlines() if x.startswith("TIPS"))
    tips = np.array(json.loads(line[4:]))
    assert np.all(tips[:, 2] == 9), f"every run should give 9 samples (t = 0 and 8 steps): {tips}"
    np.testing.assert_allclose(tips[:, :2], np.tile(tips[0, :2], (3, 1)), rtol=0, atol=1e-12)
    assert abs(tips[0, 0]) > 1e-4, tips  # the arm bent (tip 3 leaves the Z axis)


# ----------------------------------------------------------------- missing Python dependencies

def _site_packages(prefix: Path) -> Path:
    return prefix / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"


# A requirement of the FMU -> (its module, the entries of site-packages that hold it, what the FMU's log says).
MISSING = {"scipy>=1.11": ("scipy", ("scipy",), "No module named 'scipy'"),
           "scikit-sundae==1.2.0": ("sksundae", ("sksundae", "scikit_sundae"),
                                    "SUNDIALS is missing: scikit-sundae is not installed")}


@pytest.fixture(scope="module", params=sorted(MISSING))
def venv_without(request, tmp_path_factory) -> tuple[Path, str]:
    """(python, requirement): a venv with this one's packages except the requirement's (and continuum_arm).

    Made of symbolic links to this environment's site-packages, so it needs no network.
    """
    requirement = request.param
    missing, entries, _ = MISSING[requirement]
    hidden = entries + ("continuum_arm", "__editable__")
    prefix = tmp_path_factory.mktemp(f"venv_without_{missing}")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(prefix)], check=True)
    target = _site_packages(prefix)
    for entry in _site_packages(Path(sys.prefix)).iterdir():
        if not entry.name.startswith(hidden) and entry.name != "__pycache__":
            (target / entry.name).symlink_to(entry)
    python = prefix / "bin" / "python"
    probe = subprocess.run([str(python), "-c", f"import fmpy, libcosimpy\ntry:\n import {missing}\nexcept "
                            f"ImportError:\n print('hidden')"], capture_output=True, text=True, env=_clean_env())
    assert probe.stdout.strip() == "hidden", probe.stdout + probe.stderr
    return python, requirement


MISSING_FMPY = """
import sys
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException
logs = []
try:
    result = simulate_fmu(sys.argv[1], stop_time=0.25, output_interval=0.03125, output=["q[9]"], debug_logging=True,
                          start_values={"p[9]": 6.0}, logger=lambda env, name, status, cat, msg: logs.append(msg.decode()))
    print("ROWS", len(result), "LAST_TIME", result["time"][-1], "LAST", repr(float(result["q[9]"][-1])))
except FMICallException as err:
    print("REFUSED", err)
print("\\n".join(logs))
"""

MISSING_LIBCOSIM = """
import sys
from libcosimpy._internal import get_last_error_message
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimSlave import CosimLocalSlave
log_output_level(CosimLogLevel.WARNING)
ex = CosimExecution.from_step_size(step_size=31_250_000)
index = ex.add_local_slave(local_slave=CosimLocalSlave(fmu_path=sys.argv[1], instance_name="arm"))
print("STEP", ex.step(), get_last_error_message(), flush=True)
"""

MISSING_ECOS = """
import sys
from ecospy import EcosLib, EcosSimulation, EcosSimulationStructure
EcosLib.set_log_level("warn")
with EcosSimulationStructure() as structure:
    structure.add_model("arm", sys.argv[1])
    with EcosSimulation(structure=structure, step_size=0.03125) as sim:
        print("INIT", sim.init(), flush=True)
        sim.set_real("arm::p[9]", 6.0)
        sim.step(8)
        print("P_LIMITED", sim.get_real("arm::p_limited[9]"), "Q", sim.get_real("arm::q[9]"), flush=True)
        sim.terminate()
"""


def _clean_env(**extra: str) -> dict[str, str]:
    """This environment without PYTHONPATH (which could show the hidden packages to the venv)."""
    return {**{k: v for k, v in os.environ.items() if k != "PYTHONPATH"}, **extra}


def _run_in(python: Path, script: str, fmu: Path, cwd: Path) -> tuple[int, str]:
    proc = subprocess.run([str(python), "-c", script, str(fmu)], cwd=cwd, capture_output=True, text=True,
                          env=_clean_env(), timeout=HOST_TIMEOUT)
    return proc.returncode, proc.stdout + proc.stderr


def test_without_it_fmpy_runs_the_fmu_as_here(venv_without, fmu, tmp_path):
    python, _ = venv_without
    code, out = _run_in(python, MISSING_FMPY, fmu, tmp_path)
    assert code == 0, f"exit code {code}:\n{out[-4000:]}"
    here = _run_in(Path(sys.executable), MISSING_FMPY, fmu, tmp_path)[1]
    assert "ROWS 9 LAST_TIME 0.25" in out, out[-4000:]
    assert out.splitlines()[0] == here.splitlines()[0], (out, here)   # the same numbers, to the last digit


def test_without_it_libcosim_runs_the_fmu(venv_without, fmu, tmp_path):
    python, _ = venv_without
    code, out = _run_in(python, MISSING_LIBCOSIM, fmu, tmp_path)
    assert code == 0, f"exit code {code} (libcosim crashed?):\n{out[-4000:]}"
    assert "STEP True" in out, out[-4000:]


@requires_ecos
def test_without_it_ecos_runs_the_fmu(venv_without, fmu, tmp_path):
    python, _ = venv_without
    code, out = _run_in(python, MISSING_ECOS, fmu, tmp_path)
    assert code == 0, f"exit code {code} (ecos crashed?):\n{out[-4000:]}"
    assert "INIT True" in out and "P_LIMITED 0.0 Q 0.0" not in out, out[-4000:]


def test_without_it_fmpy_runs_the_payload_fmu_as_here(venv_without, payload_fmu, tmp_path):
    """The payload FMU runs its slave in C too (kernel/payload_slave.c): no scipy, no scikit-sundae."""
    python, _ = venv_without
    script = MISSING_FMPY.replace("q[9]", "F.z").replace('"p[9]": 6.0', '"tip.vz": -0.01')
    code, out = _run_in(python, script, payload_fmu, tmp_path)
    assert code == 0, f"exit code {code}:\n{out[-4000:]}"
    here = _run_in(Path(sys.executable), script, payload_fmu, tmp_path)[1]
    assert "ROWS 9 LAST_TIME 0.25" in out, out[-4000:]
    assert out.splitlines()[0] == here.splitlines()[0], (out, here)   # the same numbers, to the last digit


PIP_OFFLINE = {"PIP_NO_INDEX": "1", "PIP_DISABLE_PIP_VERSION_CHECK": "1"}


def _deploy(python: Path, fmu: Path, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(python), "-m", "pythonfmu", "deploy", "-f", str(fmu)], cwd=cwd, capture_output=True,
                          text=True, env=_clean_env(**PIP_OFFLINE), timeout=300)


def test_pythonfmu_deploy_installs_nothing_for_either_fmu(venv_without, payload_fmu, pythonfmu_fmu, tmp_path):
    """`pythonfmu deploy -f FMU` reads resources/requirements.txt: a comment only, for both FMUs, also in a
    host environment without scipy (or scikit-sundae)."""
    python, _ = venv_without
    for host in (Path(sys.executable), python):
        for fmu in (payload_fmu, pythonfmu_fmu):
            proc = _deploy(host, fmu, tmp_path)
            assert proc.returncode == 0 and "Requirement" not in proc.stdout + proc.stderr, proc.stdout + proc.stderr
