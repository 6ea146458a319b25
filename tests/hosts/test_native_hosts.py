"""The FMU in native FMI hosts started with a clean environment, and in Python hosts of both kinds.

Native hosts: the FMU Compliance Checker (../shared/tools/fmuchk/fmuCheck.linux64 beside the repository),
the `ecos simulate` program, and `fmi2_host.c` (a minimal C host compiled here, which loads, runs and
frees the FMU many times in one process). Each runs with CLEAN_ENV: no LD_PRELOAD, no PYTHONPATH, no
venv on PATH (but Debian's /usr/bin/python3 is, the one pythonfmu alone would pick). The pythonfmu FMU's
loader (continuum_arm/fmu/loader.c) must start the Python recorded at build time; the standalone FMU
needs none. The checker, Ecos and the C host run both kinds (tests/conftest.py); what concerns the
loader and the Python it starts runs on the pythonfmu FMU.

Python hosts: fmpy in this repository's venv (an interpreter linked to libpython3.11.so) and in a venv of
Debian's /usr/bin/python3.11 (statically linked: no libpython at all); the FMU must use the host's
interpreter and map no other libpython. The Debian venv is made of links to this venv's site-packages
(same minor version, so the same extension modules), without continuum_arm, so it needs no network.

Expected values come from fmpy driving the same FMU in this process, never from constants.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

if not (sys.platform.startswith("linux") and os.uname().machine == "x86_64"):
    pytest.skip("the FMU's loader is built for Linux x86-64 only", allow_module_level=True)

from fmpy import simulate_fmu  # noqa: E402

from continuum_arm.cosim import hosts  # noqa: E402
from continuum_arm.tables import cache  # noqa: E402
from continuum_arm.cli import main as cli_main  # noqa: E402
from continuum_arm.fmu import builder  # noqa: E402
from fmi_helpers import CHECKER, CLEAN_ENV, TESTS_DIR, H  # noqa: E402
from requirements_of_hosts import ECOS_MISSING, requires_ecos  # noqa: E402

HOST_SOURCE = TESTS_DIR / "fmi2_host.c"
DEBIAN_PYTHON = Path("/usr/bin/python3.11")
STOP = 2.0              # s, checker runs
CHECKER_RUNS = 20       # consecutive checker runs, each must exit 0
ECOS_RUNS = 20          # consecutive `ecos simulate` runs
ECOS_STEP = 1.0 / 32.0  # s, an exact binary fraction, as in test_hosts
HOST_CYCLES = 100       # load, run, free, unload cycles of the C host in one process
HOST_STEPS, HOST_H = 8, 1.0 / 32.0
HOST_INPUT, HOST_OUTPUT, HOST_PRESSURE = "p[9]", "tip[3].x", 6.0
RSS_PER_CYCLE_KB = 300  # kB, bound on the C host's average memory growth per cycle (measured: ~115)
TIMEOUT = 300           # s, for any one host process
CSV_ROUNDING = 5e-7     # m, half the last digit of the ecos CSV (6 decimals)
LIBPYTHON = re.compile(r"/libpython\d+\.\d+[^/]*\.so[.\d]*$")  # not libpythonfmu-export.so


# ------------------------------------------------------------------------------------------- fixtures

@pytest.fixture(scope="module")
def fmus(build_arm_fmu) -> dict[int, Path]:
    """The prototype's pythonfmu FMU (3 sections) and a 10-section one, built with this venv's Python."""
    return {3: build_arm_fmu("pythonfmu"), 10: build_arm_fmu("pythonfmu", 10)}


@pytest.fixture(scope="module")
def checker() -> Path:
    if not os.access(CHECKER, os.X_OK):
        pytest.skip(f"no FMU Compliance Checker at {CHECKER}")
    return CHECKER


@pytest.fixture(scope="module")
def c_host(tmp_path_factory) -> Path:
    """fmi2_host.c compiled (it links libdl only, no Python)."""
    program = tmp_path_factory.mktemp("c_host") / "fmi2_host"
    run = subprocess.run([builder.c_compiler(), "-O1", "-Wall", "-o", str(program), str(HOST_SOURCE), "-ldl"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    return program


def _unpack(fmu: Path, folder: Path) -> Path:
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
    return folder


def _pack(folder: Path, fmu: Path) -> Path:
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        for path in sorted(folder.rglob("*")):
            if path.is_file():
                z.write(path, path.relative_to(folder).as_posix())
    return fmu


def _value_references(fmu: Path) -> dict[str, int]:
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    return {sv.get("name"): int(sv.get("valueReference")) for sv in root.iter("ScalarVariable")}


def _edit_python_env(unpacked: Path, **changes: str) -> None:
    path = unpacked / "resources" / builder.PYTHON_ENV
    lines = path.read_text(encoding="utf-8").splitlines()
    keys = [line.split("=", 1)[0] for line in lines]
    assert set(changes) <= set(keys), keys
    path.write_text("".join(f"{k}={changes[k]}\n" if k in changes else f"{line}\n"
                            for k, line in zip(keys, lines)), encoding="utf-8")


def _run(command: list[str], cwd: Path, env: dict[str, str] | None = CLEAN_ENV) -> subprocess.CompletedProcess:
    return subprocess.run([str(c) for c in command], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=TIMEOUT)


def _linked_venv(python: Path, prefix: Path, hidden: tuple[str, ...] = ()) -> Path:
    """A venv of `python` whose site-packages link to this venv's, less continuum_arm and `hidden`."""
    subprocess.run([str(python), "-m", "venv", "--without-pip", str(prefix)], check=True, env=CLEAN_ENV,
                   capture_output=True, timeout=TIMEOUT)
    version = f"python{sys.version_info.major}.{sys.version_info.minor}"
    target = prefix / "lib" / version / "site-packages"
    skip = ("continuum_arm", "__editable__", "__pycache__") + hidden
    for entry in (Path(sys.prefix) / "lib" / version / "site-packages").iterdir():
        if not entry.name.startswith(skip):
            (target / entry.name).symlink_to(entry)
    return prefix / "bin" / "python"


@pytest.fixture(scope="module")
def debian_venv(tmp_path_factory) -> Path:
    """The python of a venv of Debian's statically linked /usr/bin/python3.11 (see the module docstring)."""
    if not DEBIAN_PYTHON.is_file():
        pytest.skip(f"no {DEBIAN_PYTHON} (apt-get install python3.11 python3.11-venv libpython3.11)")
    version = subprocess.run([str(DEBIAN_PYTHON), "-c", "import sys; print('%d.%d' % sys.version_info[:2])"],
                             capture_output=True, text=True, env=CLEAN_ENV).stdout.strip()
    if version != f"{sys.version_info.major}.{sys.version_info.minor}":
        pytest.skip(f"{DEBIAN_PYTHON} is Python {version}; the linked venv needs this venv's {sys.version[:4]}")
    ldd = subprocess.run(["ldd", str(DEBIAN_PYTHON)], capture_output=True, text=True).stdout
    if "libpython" in ldd:
        pytest.skip(f"{DEBIAN_PYTHON} links a shared libpython: not the statically linked kind")
    return _linked_venv(DEBIAN_PYTHON, tmp_path_factory.mktemp("debian_venv") / "venv")


def _fmpy_reference(fmu: Path, stop: float, step: float, names: list[str], start: dict | None = None):
    """fmpy in this process: the reference for what the other hosts compute."""
    return simulate_fmu(str(fmu), stop_time=stop, output_interval=step, output=names, start_values=start or {})


# ------------------------------------------------------------------------------- the Compliance Checker

def _checker_run(checker: Path, fmu: Path, folder: Path) -> tuple[subprocess.CompletedProcess, Path]:
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / "result.csv"
    return _run([checker, "-s", repr(STOP), "-h", repr(H), "-o", out, fmu], cwd=folder), out


def _assert_clean_summary(run: subprocess.CompletedProcess) -> None:
    log = run.stdout + run.stderr
    assert run.returncode == 0, f"exit code {run.returncode}:\n{log[-4000:]}"
    assert f"Simulation finished successfully at time {STOP:g}" in log, log[-4000:]
    assert re.search(r"FMU reported:\s+0 warning\(s\) and error\(s\)", log), log[-4000:]
    assert re.search(r"Checker reported:\s+0 Warning\(s\)\s+0 Error\(s\)", log), log[-4000:]


@pytest.mark.parametrize("kind, n_sections", [("pythonfmu", 3), ("pythonfmu", 10), ("standalone", 3)])
def test_checker_simulates_the_fmu_in_a_clean_environment(checker, build_arm_fmu, kind, n_sections, tmp_path):
    """2 s at 1/30 s: 0 warnings, 0 errors, every output at every communication point, equal to fmpy's."""
    fmu = build_arm_fmu(kind, n_sections)
    run, out = _checker_run(checker, fmu, tmp_path)
    _assert_clean_summary(run)
    with out.open() as f:
        header = [h.strip('"') for h in f.readline().strip().split(",")]
    data = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
    outputs = hosts.fmu_interface(fmu).outputs
    assert header[0] == "time" and set(outputs) <= set(header), header[:5]
    n = round(STOP / H)
    assert data.shape == (n + 1, len(header)), data.shape
    np.testing.assert_allclose(data[:, 0], np.arange(n + 1) * H, rtol=0, atol=1e-9)
    assert np.all(np.isfinite(data))
    tips = [f"tip[{i}].{axis}" for i in range(1, n_sections + 1) for axis in "xyz"]
    reference = _fmpy_reference(fmu, STOP, H, tips)
    assert len(reference) == n + 1
    for name in tips:
        # The FMU's trajectory does not depend on the communication step (docs/fmu.md), so the checker's
        # rounded step (its time is a running sum) gives the same tips as fmpy's exact grid.
        np.testing.assert_allclose(data[:, header.index(name)], reference[name], rtol=0, atol=1e-9, err_msg=name)
    sag = data[-1, header.index(f"tip[{n_sections}].z")] - data[0, header.index(f"tip[{n_sections}].z")]
    assert sag != 0.0  # the arm moved under gravity: the FMU computed, not just echoed its start values


def test_checker_runs_20_times_in_a_row_and_exits_0(checker, arm_fmu, tmp_path):
    """The host survives the FMU's unloading and its own exit: no segfault, no abort, every time."""
    codes = []
    for k in range(CHECKER_RUNS):
        run, _ = _checker_run(checker, arm_fmu, tmp_path / str(k))
        codes.append(run.returncode)
        if run.returncode != 0:
            pytest.fail(f"run {k + 1}: exit code {run.returncode} (codes so far {codes}):\n{run.stderr[-3000:]}")
        _assert_clean_summary(run)
    assert codes == [0] * CHECKER_RUNS


# ------------------------------------------------------------------------------------- `ecos simulate`

@requires_ecos
def test_ecos_simulate_runs_20_times_with_no_extra_environment(arm_fmu, tmp_path):
    events = [hosts.InputEvent(0.0, "p[9]", 6.0), hosts.InputEvent(0.5, "p[5]", 5.0)]
    runs = [hosts.run_ecos_cli(arm_fmu, events, 1.0, ECOS_STEP, workdir=tmp_path / str(k), env=CLEAN_ENV)
            for k in range(ECOS_RUNS)]  # each raises HostError on a non-zero exit code or a logged error
    reference = hosts.run_fmpy(arm_fmu, events, 1.0, ECOS_STEP)
    for run in runs:
        np.testing.assert_allclose(run.tips, reference.tips, rtol=0, atol=CSV_ROUNDING + 1e-12)
    assert np.abs(reference.tips[-1] - reference.tips[0]).max() > 1e-3  # the pressures bent the arm


# ------------------------------------------------------------------------------------- the C host

def _host_cycles(c_host: Path, unpacked: Path, fmu: Path, cycles: int, env=CLEAN_ENV) -> tuple[list[dict], str]:
    vr = _value_references(fmu)
    run = _run([c_host, unpacked, hosts.fmu_interface(fmu).model_identifier, cycles, HOST_STEPS, repr(HOST_H),
                vr[HOST_INPUT], repr(HOST_PRESSURE), vr[HOST_OUTPUT]], cwd=unpacked, env=env)
    out = run.stdout + run.stderr
    assert run.returncode == 0, f"the C host exited with {run.returncode}:\n{out[-4000:]}"
    rows = []
    for line in run.stdout.splitlines():
        if line.startswith("cycle "):
            words = line.split()
            rows.append({words[i]: words[i + 1] for i in range(0, len(words) - 1, 2)})
    assert len(rows) == cycles, out[-4000:]
    return rows, out


def test_c_host_loads_runs_and_frees_the_fmu_100_times(c_host, arm_fmu, tmp_path):
    """The pythonfmu FMU starts one Python, once; the standalone FMU none."""
    fmu = arm_fmu
    python = fmu.parent.name == "pythonfmu"   # build_arm_fmu's folder is named after the kind
    rows, out = _host_cycles(c_host, _unpack(fmu, tmp_path / "fmu"), fmu, HOST_CYCLES)
    reference = _fmpy_reference(fmu, HOST_STEPS * HOST_H, HOST_H, [HOST_OUTPUT], {HOST_INPUT: HOST_PRESSURE})
    expected = float(reference[HOST_OUTPUT][-1])
    for row in rows:
        assert row["instantiate"] == "OK" and row["status"] == "0", (row, out[-3000:])
        assert float(row["output"]) == pytest.approx(expected, abs=1e-12), row
        # one Python, started once (pythonfmu); none at all, not even its symbols (standalone: -1)
        assert (row["interpreters"], row["libpython"]) == (("1", "1") if python else ("-1", "0")), row
    if python:
        assert Path(rows[0]["path"]).resolve() == Path(builder.describe_python()["libpython"]).resolve()
    assert len({row["threads"] for row in rows[1:]}) == 1, [row["threads"] for row in rows]
    growth = int(rows[-1]["rss_kb"]) - int(rows[9]["rss_kb"])
    assert growth < RSS_PER_CYCLE_KB * (HOST_CYCLES - 10), f"{growth} kB more after cycle 10"


# ----------------------------------------------------------------------- Python hosts, both kinds

PYTHON_HOST = """
import json, re, sys
from fmpy import simulate_fmu
r = simulate_fmu(sys.argv[1], stop_time=float(sys.argv[2]), output_interval=float(sys.argv[3]),
                 output=[sys.argv[4]], start_values={sys.argv[5]: float(sys.argv[6])})
maps = {line.split()[-1] for line in open("/proc/self/maps") if re.search(sys.argv[7], line.strip())}
print("RESULT", json.dumps({"value": float(r[sys.argv[4]][-1]), "libpython": sorted(maps),
                            "package": getattr(sys.modules.get("continuum_arm"), "__file__", None)}), flush=True)
"""


def _python_host(python: Path, fmu: Path, cwd: Path) -> dict:
    run = _run([python, "-c", PYTHON_HOST, fmu, repr(HOST_STEPS * HOST_H), repr(HOST_H), HOST_OUTPUT, HOST_INPUT,
                repr(HOST_PRESSURE), LIBPYTHON.pattern], cwd=cwd)
    assert run.returncode == 0, f"exit code {run.returncode}:\n{(run.stdout + run.stderr)[-4000:]}"
    return json.loads(next(x for x in run.stdout.splitlines() if x.startswith("RESULT"))[6:])


def test_a_python_host_with_a_shared_libpython_keeps_its_own(fmus, tmp_path):
    libpython = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
    if not libpython.is_file():
        pytest.skip(f"{sys.executable} has no shared libpython")
    result = _python_host(Path(sys.executable), fmus[3], tmp_path)
    assert result["libpython"] == [str(libpython.resolve())]
    reference = _fmpy_reference(fmus[3], HOST_STEPS * HOST_H, HOST_H, [HOST_OUTPUT], {HOST_INPUT: HOST_PRESSURE})
    assert result["value"] == pytest.approx(float(reference[HOST_OUTPUT][-1]), abs=1e-12)


def test_a_statically_linked_python_host_loads_no_libpython(debian_venv, fmus, tmp_path):
    result = _python_host(debian_venv, fmus[3], tmp_path)
    assert result["libpython"] == [], result  # the FMU ran in the host's interpreter, no second one
    assert result["package"] is None, result  # the venv has no continuum_arm, and the FMU needs none
    reference = _fmpy_reference(fmus[3], HOST_STEPS * HOST_H, HOST_H, [HOST_OUTPUT], {HOST_INPUT: HOST_PRESSURE})
    assert result["value"] == pytest.approx(float(reference[HOST_OUTPUT][-1]), abs=1e-9)  # another libm


FATAL_THEN_FREE = """
import gc, sys
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
md = read_model_description(sys.argv[1])
folder = extract(sys.argv[1])
def cycle(fatal):
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="arm")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    statuses = []
    if fatal:
        for _ in range(2):  # a Python exception in a callback: pythonfmu's fmi2Fatal, then the loader's refusal
            try:
                fmu.getReal([0])
            except FMICallException as err:
                statuses.append(err.status)
    fmu.freeInstance()
    gc.collect()
    return statuses
def raising_get_real(self, vrs):
    raise KeyError(f"value references {vrs}")  # the slave's own get_real never raises: make one that does
cycle(False)  # the first instance imports the FMU's entry module
slave = sys.modules["continuum_arm_fmu"]
before = sys.getrefcount(slave.ContinuumArmSlave)
normal = [cycle(False) for _ in range(3)]
after_normal = sys.getrefcount(slave.ContinuumArmSlave)
slave.ContinuumArmSlave.get_real = raising_get_real
fatal = [cycle(True) for _ in range(3)]
print("RESULT", before, after_normal, sys.getrefcount(slave.ContinuumArmSlave), fatal, flush=True)
"""


def test_a_fatal_call_then_free_releases_nothing_twice(fmus, tmp_path):
    """pythonfmu releases the slave class, the slave and its log list when a callback raises, and again in
    fmi2FreeInstance; the loader keeps the second release from happening. The process then finalizes
    normally (no os._exit) and exits 0."""
    run = _run([sys.executable, "-c", FATAL_THEN_FREE, fmus[3]], cwd=tmp_path, env=None)
    assert run.returncode == 0, f"exit code {run.returncode}:\n{(run.stdout + run.stderr)[-4000:]}"
    words = next(x for x in run.stdout.splitlines() if x.startswith("RESULT")).split(maxsplit=4)
    before, after_normal, after_fatal, statuses = int(words[1]), int(words[2]), int(words[3]), words[4]
    # pythonfmu's findClass leaks one reference per instantiation (an MRO list it never releases), so a
    # normal cycle adds one; a fatal cycle must add as many, not fewer (before the loader's fix: 0).
    per_normal_cycle, per_fatal_cycle = (after_normal - before) / 3, (after_fatal - after_normal) / 3
    assert per_normal_cycle in (0, 1), (before, after_normal)
    assert per_fatal_cycle == per_normal_cycle, (
        f"a fatal cycle changes the slave class's references by {per_fatal_cycle}, a normal one by "
        f"{per_normal_cycle}: released twice")
    assert statuses == "[[4, 4], [4, 4], [4, 4]]"  # fmi2Fatal, then the loader's refusal: fmi2Fatal


# ------------------------------------------------------------------------- choosing the Python

def test_build_python_option_records_that_python_and_native_hosts_run_in_it(debian_venv, c_host, tmp_path,
                                                                            table_cache, monkeypatch):
    monkeypatch.setenv(cache.CACHE_ENV, str(table_cache))
    fmu = tmp_path / "ContinuumArm.fmu"
    assert cli_main(["build", "--python", str(debian_venv), "-o", str(fmu)]) == 0
    with zipfile.ZipFile(fmu) as z:
        env = dict(line.split("=", 1) for line in z.read(f"resources/{builder.PYTHON_ENV}").decode().splitlines())
    probe = subprocess.run([str(debian_venv), "-c", "import sys, sysconfig as s; print(sys.prefix); "
                            "print(s.get_config_var('LIBDIR') + '/' + s.get_config_var('INSTSONAME'))"],
                           capture_output=True, text=True, env=CLEAN_ENV).stdout.split()
    assert env["executable"] == str(debian_venv) and env["prefix"] == probe[0]
    assert Path(env["libpython"]) == Path(probe[1]).resolve()
    rows, out = _host_cycles(c_host, _unpack(fmu, tmp_path / "fmu"), fmu, 2)
    for row in rows:
        assert row["status"] == "0" and row["libpython"] == "1", (row, out[-3000:])
        assert Path(row["path"]).resolve() == Path(probe[1]).resolve()  # Debian's, not this venv's


# --------------------------------------------------------------- a moved FMU: what is missing

MOVED = {  # python_env.txt edits that stand for an FMU built on another machine -> what the log says
    "interpreter": ({"executable": "/opt/elsewhere/bin/python"}, "is not on this machine"),
    "libpython": ({"libpython": "/opt/elsewhere/lib/libpython3.11.so.1.0"}, "cannot load its shared library"),
    "stdlib": ({"stdlib": "/opt/elsewhere/lib/python3.11"}, "standard library"),
}


@pytest.mark.parametrize("missing", list(MOVED))
def test_a_missing_python_is_logged_with_the_fix_and_every_call_fails(c_host, fmus, tmp_path, missing):
    changes, cause = MOVED[missing]
    unpacked = _unpack(fmus[3], tmp_path / "fmu")
    _edit_python_env(unpacked, **changes)
    rows, out = _host_cycles(c_host, unpacked, fmus[3], 2)
    for row in rows:
        assert row["instantiate"] == "OK" and row["status"] == "3", row  # fmi2Error, not a crash
    first = next(line for line in out.splitlines() if line.startswith("log 3 the FMU cannot run"))
    assert cause in first and "continuum-arm build --python" in first and "pythonfmu deploy" in first, first
    assert "fmi2SetupExperiment refused" in out  # the next call: fmi2Error, with a pointer to the message


def test_a_moved_fmu_fails_cleanly_in_the_checker_and_in_ecos(checker, fmus, tmp_path):
    unpacked = _unpack(fmus[3], tmp_path / "fmu")
    _edit_python_env(unpacked, **MOVED["interpreter"][0])
    moved = _pack(unpacked, tmp_path / "Moved.fmu")
    run, _ = _checker_run(checker, moved, tmp_path / "checker")
    log = run.stdout + run.stderr
    assert 0 <= run.returncode < 128, f"the checker died with {run.returncode}:\n{log[-3000:]}"
    assert "is not on this machine" in log and "FMU status:Error" in log, log[-3000:]
    if ECOS_MISSING:  # the checker's part passed
        pytest.skip(ECOS_MISSING)
    ecos = _run([hosts.ecos_executable(), "simulate", "--path", moved, "--stepSize", "0.05", "--stopTime", "0.5",
                 "-l", "warn"], cwd=tmp_path)
    log = ecos.stdout + ecos.stderr
    assert 0 <= ecos.returncode < 128, f"ecos died with {ecos.returncode}:\n{log[-3000:]}"
    assert "is not on this machine" in log, log[-3000:]  # the loader's message on stderr: Ecos shows no FMU log


def test_a_recorded_python_without_numpy_or_scipy_runs_the_fmu(c_host, fmus, tmp_path):
    """The pythonfmu FMU needs the standard library, ctypes and pythonfmu (shipped in it) of the Python it
    starts, nothing else: a recorded venv without numpy, scipy, scikit-sundae or continuum_arm runs it."""
    python = _linked_venv(Path(sys.executable), tmp_path / "venv", hidden=("numpy", "scipy", "sksundae", "scikit_sundae"))
    probe = subprocess.run([str(python), "-c", "import numpy"], capture_output=True, text=True, env=CLEAN_ENV)
    assert "No module named 'numpy'" in probe.stderr, probe.stderr
    unpacked = _unpack(fmus[3], tmp_path / "fmu")
    _edit_python_env(unpacked, executable=str(python), prefix=str(python.parents[1]))
    rows, out = _host_cycles(c_host, unpacked, fmus[3], 2)
    reference = _fmpy_reference(fmus[3], HOST_STEPS * HOST_H, HOST_H, [HOST_OUTPUT], {HOST_INPUT: HOST_PRESSURE})
    for row in rows:
        assert row["instantiate"] == "OK" and row["status"] == "0", (row, out[-3000:])
        assert float(row["output"]) == pytest.approx(float(reference[HOST_OUTPUT][-1]), abs=1e-12), row
