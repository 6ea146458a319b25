"""The FMU through fmpy: building it when stale, the input table, the simulation in a worker process, and
the result CSVs (FMI cross-check format). A scenario with a payload runs the two-FMU system in OSP
libcosim instead (`continuum_arm.cosim.system`), also in a worker process, with results of the same layout."""
from __future__ import annotations

import contextlib
import json
import re
import sys
import time as wallclock
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

import continuum_arm

from ..model.parameters import N_ACTUATORS
from ..names import VELOCITY, tip, vector
from .definitions import PAYLOAD_FMU, TIME_EPS, Scenario

PACKAGE_DIR = Path(continuum_arm.__file__).resolve().parent

STALE_EXTRACTION_AGE = 3600.0 # s, age after which the unpacked folder of an older build is removed

# Files and folders of the package (paths relative to it) that an FMU ships but never runs: editing them
# does not make an FMU stale.
NOT_RUN_BY_FMU = ("scenarios/", "cosim/", "control/", "identification/", "tools/", "cli.py", "plotting.py",
                  "checkout.py", "model/statics.py", "simulation/coupled.py", "simulation/batch.py")


# What an FMU is built from: the Python of its builder and slave, the tables and the C it compiles.
FMU_SOURCE_SUFFIXES = (".py", ".npz", ".json", ".c", ".h")


def _newest_source() -> float:
    """Modification time of the newest file of the package that goes into an FMU and runs there."""
    files = [p for p in PACKAGE_DIR.rglob("*") if p.suffix in FMU_SOURCE_SUFFIXES
             and "__pycache__" not in p.parts
             and not p.relative_to(PACKAGE_DIR).as_posix().startswith(NOT_RUN_BY_FMU)]
    return max(p.stat().st_mtime for p in files)


@contextlib.contextmanager
def _locked(fmu: Path):
    """An exclusive lock beside `fmu` (a lock file), so that concurrent runs neither build the same FMU
    twice at once nor unpack or clean up each other's folders."""
    import fcntl

    lock = fmu.parent / f".{fmu.name}.lock"
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(lock, "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def ensure_fmu(scenario: Scenario, fmu: Path | None = None, progress: bool = True) -> Path:
    """The FMU to run: `fmu` as given, else the scenario's default, built when missing or older than the
    package's sources that an FMU runs (a stale FMU would run old code)."""
    if fmu is not None:
        fmu = Path(fmu)
        if not fmu.is_file():
            raise ValueError(f"fmu = {str(fmu)!r}: no such file")
        return fmu
    path = scenario.default_fmu
    with _locked(path):
        if not path.is_file() or path.stat().st_mtime < _newest_source():
            from ..fmu.builder import build_fmu

            why = "missing" if not path.is_file() else "older than the package sources"
            if progress:
                print(f"building {path} ({why}; {scenario.n_sections} sections)", flush=True)
            build_fmu(path, scenario.params())
    return path


def ensure_payload_fmu(scenario: Scenario, progress: bool = True) -> Path:
    """build/Payload.fmu of the scenario's payload, (re)built when missing, older than the package's
    sources, or built with other payload parameters (m, k, c, rest_length, gravity)."""
    from fmpy import read_model_description

    from ..fmu.builder import build_payload_fmu

    path = PAYLOAD_FMU
    wanted = {"m": scenario.payload.m, "k": scenario.payload.k, "c": scenario.payload.c,
              "rest_length": scenario.payload.rest_length,
              **{f"g[{a + 1}]": g for a, g in enumerate(scenario.payload.gravity)}}
    with _locked(path):
        fresh = path.is_file() and path.stat().st_mtime >= _newest_source()
        if fresh:
            starts = {v.name: float(v.start) for v in read_model_description(str(path)).modelVariables
                      if v.start is not None}
            fresh = all(starts.get(name) == value for name, value in wanted.items())
        if not fresh:
            if progress:
                print(f"building {path} (the payload of {scenario.name})", flush=True)
            build_payload_fmu(path, scenario.payload)
    return path


def fmu_inputs(scenario: Scenario, model_description) -> list[str]:
    """The FMU's inputs that the scenario drives: all, but those connected to its payload."""
    connected = set()
    if scenario.payload is not None:
        from ..cosim.system import ARM, connections

        connected = {inp for _, _, dst, inp in connections(scenario.coupled_section) if dst == ARM}
    return [v.name for v in model_description.modelVariables if v.causality == "input" and v.name not in connected]


def fmu_sections(model_description) -> int:
    return sum(1 for v in model_description.modelVariables if re.fullmatch(r"q\[[0-9]+\]", v.name)) // N_ACTUATORS


def input_table(scenario: Scenario, names: Sequence[str], stop_time: float | None = None) -> np.ndarray:
    """The inputs as the structured array of `fmpy.simulate_fmu`: columns time and `names`.

    Every step is two rows at the same time, the value before and the value after (fmpy treats a
    repeated time as an event, splits its communication step there and applies the value after); the
    first row (t = 0) holds the values from the start, the last the values at `stop_time`.
    """
    stop = scenario.stop_time if stop_time is None else float(stop_time)
    index = {name: k for k, name in enumerate(names)}
    missing = sorted({e.input for e in scenario.events} - set(index))
    if missing:
        raise ValueError(f"scenario {scenario.name!r}: inputs {missing} are not inputs of the FMU")
    values = np.zeros(len(names))
    rows: list[tuple[float, np.ndarray]] = []
    for t in scenario.event_times():
        if t >= stop - TIME_EPS:
            break
        before = values.copy()
        for e in scenario.events:
            if e.time == t:
                values[index[e.input]] = e.value
        if t > 0.0:
            rows.append((t, before))
        rows.append((t, values.copy()))
    if not rows or rows[0][0] > 0.0:
        rows.insert(0, (0.0, np.zeros(len(names))))
    rows.append((stop, values.copy()))
    dtype = [("time", np.float64)] + [(name, np.float64) for name in names]
    return np.array([(t, *v) for t, v in rows], dtype=dtype)


class FMUSimulationError(RuntimeError):
    """The FMU did not reach the stop time; carries the FMU's warning and error messages."""

    def __init__(self, message: str, messages: Sequence[str]):
        super().__init__(message)
        self.messages = list(messages)


# fmpy runs in a worker process, a plain Python that imports fmpy and numpy only, so that:
# - the FMU runs the copy of continuum_arm it ships (pythonfmu puts its resources first on sys.path;
#   in a process that has imported this package, the slave would run this process's copy instead);
# - the memory of this process is safe: after an in-process simulate_fmu of this FMU in a process that
#   had imported continuum_arm, a later garbage collection crashed (SIGSEGV in visit_decref, in
#   about half the runs, pythonfmu 0.7.0 / fmpy 0.3.32); not seen in a process without the package;
# - the worker leaves with os._exit after writing its result, skipping the interpreter finalisation
#   that pythonfmu 0.7.0 FMUs are known to crash in (tests/conftest.py, where the suite does the same).
# It reports every finished step on stdout ("t <time>") for the progress bar.
_WORKER = r"""
import json, os, sys
import numpy as np
from fmpy import simulate_fmu

job = json.load(open(sys.argv[1], encoding="utf-8"))
messages = []

def logger(env, instance, status, category, message):
    if status >= 1:
        text = message.decode(errors="replace") if isinstance(message, bytes) else str(message)
        cat = category.decode(errors="replace") if isinstance(category, bytes) else str(category)
        messages.append("[%s] %s" % (cat, text))

def step_finished(t, recorder):
    sys.stdout.write("t %r\n" % float(t))
    sys.stdout.flush()
    return True

inputs = np.load(job["inputs"])
try:
    result = simulate_fmu(job["fmu"], start_time=0.0, stop_time=job["stop_time"],
                          output_interval=job["output_interval"], input=inputs,
                          start_values=job["start_values"], relative_tolerance=job["relative_tolerance"],
                          step_finished=step_finished, debug_logging=True, logger=logger)
    np.save(job["result"], np.asarray(result))
except Exception as error:
    messages.append("[fmpy] %s: %s" % (type(error).__name__, error))
with open(job["messages"], "w", encoding="utf-8") as f:
    json.dump(messages, f)
sys.stdout.write("done\n")
sys.stdout.flush()
os._exit(0)
"""


def _run_worker(source: str, job: dict, folder: Path, desc: str, stop: float, progress: bool) -> tuple[int, str]:
    """Run a worker (`_WORKER`, `_SYSTEM_WORKER`) on `job` (written to folder/job.json) in a fresh Python,
    a progress bar following its "t <time>" lines; its exit code and stderr."""
    import subprocess

    from tqdm import tqdm

    (folder / "job.json").write_text(json.dumps(job), encoding="utf-8")
    bar = tqdm(total=round(stop, 6), desc=desc, unit="s", disable=not progress,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} s simulated [{elapsed}<{remaining}]")
    with open(folder / "stderr.txt", "w+", encoding="utf-8") as err:
        proc = subprocess.Popen([sys.executable, "-c", source, str(folder / "job.json")],
                                stdout=subprocess.PIPE, stderr=err, text=True, cwd=folder)
        try:
            for line in proc.stdout:
                if line.startswith("t "):
                    bar.update(min(float(line[2:]), stop) - bar.n)
            code = proc.wait()
        finally:
            if proc.poll() is None:
                proc.kill()
            bar.close()
        err.seek(0)
        return code, err.read()


def extracted(fmu: Path) -> Path:
    """The FMU unpacked once into a folder beside it, named after its content hash.

    fmpy simulates an unpacked folder as it does the .fmu; keeping the folder spares every later run of
    the same build the unpacking. Folders of other builds are removed once they are STALE_EXTRACTION_AGE old (a run may still be using them).
    """
    import hashlib
    import shutil
    import tempfile

    from fmpy import extract

    fmu = Path(fmu).resolve()
    digest = hashlib.sha1(fmu.read_bytes()).hexdigest()[:12]
    target = fmu.parent / f".{fmu.name}.{digest}"
    try:
        with _locked(fmu):
            if not (target / "modelDescription.xml").is_file():
                staging = Path(tempfile.mkdtemp(prefix=f".{fmu.name}.partial-", dir=fmu.parent))
                extract(str(fmu), unzipdir=str(staging))
                staging.rename(target)
            now = wallclock.time()
            for old in fmu.parent.glob(f".{fmu.name}.*"):
                if old != target and old.is_dir() and now - old.stat().st_mtime > STALE_EXTRACTION_AGE:
                    shutil.rmtree(old, ignore_errors=True)
    except OSError:  # a folder we cannot write into: unpack for this run only
        return Path(extract(str(fmu)))
    return target


def run_fmu(scenario: Scenario, fmu: Path, stop_time: float | None = None, inputs: np.ndarray | None = None,
            start_values: Mapping[str, float] | None = None, progress: bool = True,
            output_interval: float | None = None) -> np.ndarray:
    """Simulate `scenario` with fmpy on `fmu` and return fmpy's result (structured array, every output)
    every `output_interval` (default: the scenario's).

    `inputs` (default: `input_table` of the scenario) and `start_values` (default: the scenario's)
    override the definition, as `check_scenario` does with data/NAME_in.csv.  fmpy runs in a worker
    process (see `_WORKER`). Raises `FMUSimulationError` when the FMU stops early (fmpy returns a
    truncated result on fmi2Discard) or the worker fails. A scenario with a payload runs in libcosim
    (`simulate_system`).
    """
    import tempfile

    from fmpy import read_model_description

    stop = scenario.stop_time if stop_time is None else float(stop_time)
    md = read_model_description(str(fmu))
    n = fmu_sections(md)
    if n != scenario.n_sections:
        raise ValueError(f"the FMU {fmu} models {n} sections; scenario {scenario.name!r} needs "
                         f"{scenario.n_sections}")
    if inputs is None:
        inputs = input_table(scenario, fmu_inputs(scenario, md), stop)
    values = {k: float(v) for k, v in (scenario.start_values if start_values is None else start_values).items()}
    output_interval = scenario.output_interval if output_interval is None else output_interval
    if scenario.payload is not None:
        return simulate_system(scenario, fmu, stop, inputs, values, progress, output_interval)
    folder = extracted(Path(fmu))
    with tempfile.TemporaryDirectory(prefix="continuum_arm_fmpy_") as tmp:
        job = {"fmu": str(folder), "stop_time": stop, "output_interval": float(output_interval),
               "start_values": values, "relative_tolerance": values.get("rtol"),
               "inputs": str(Path(tmp) / "inputs.npy"), "result": str(Path(tmp) / "result.npy"),
               "messages": str(Path(tmp) / "messages.json")}
        np.save(job["inputs"], inputs)
        code, stderr = _run_worker(_WORKER, job, Path(tmp), scenario.name, stop, progress)
        messages_file = Path(job["messages"])
        messages = json.loads(messages_file.read_text(encoding="utf-8")) if messages_file.exists() else []
        result_file = Path(job["result"])
        if not result_file.exists():
            detail = "\n".join(messages[-3:] + stderr.strip().splitlines()[-5:]) or "no message"
            raise FMUSimulationError(f"the fmpy worker for {fmu} (scenario {scenario.name!r}) wrote no result "
                                     f"(exit code {code}):\n{detail}", messages)
        result = np.load(result_file)
    reached = float(result["time"][-1]) if len(result) else 0.0
    if reached < stop - 1e-6:
        detail = "\n".join(messages[-3:]) or "no message from the FMU"
        raise FMUSimulationError(f"the FMU {fmu} stopped at t = {reached:.6g} s of {stop:.6g} s in scenario "
                                 f"{scenario.name!r}:\n{detail}", messages)
    return result


# The two-FMU system runs in a worker process too, for the same reasons as fmpy (the worker imports this
# package, so the FMUs' slaves run this checkout's code). It reports every finished step ("t <time>").
_SYSTEM_WORKER = r"""
import json, os, sys
import numpy as np
from continuum_arm.cosim import system
from continuum_arm.cosim.hosts import InputEvent

job = json.load(open(sys.argv[1], encoding="utf-8"))

def step_finished(t):
    sys.stdout.write("t %r\n" % t)
    sys.stdout.flush()

try:
    run = system.run_system_libcosim(job["arm"], job["payload"], [InputEvent(*e) for e in job["events"]],
                                     job["stop_time"], job["step_size"], section=job["section"],
                                     start_values=job["start_values"], step_finished=step_finished)
    np.savez(job["result"], **{name: getattr(run, name) for name in job["fields"]})
except Exception as error:
    with open(job["error"], "w", encoding="utf-8") as f:
        f.write("%s: %s" % (type(error).__name__, error))
sys.stdout.write("done\n")
sys.stdout.flush()
os._exit(0)
"""
SYSTEM_FIELDS = ("t", "q", "dq", "p_limited", "tips", "tip_velocity", "mass", "mass_velocity", "force")


def payload_columns(section: int) -> dict[str, list[str]]:
    """The system's result columns beside the arm's, per field of its run: the coupled `section`'s tip
    velocity and the payload's mass position, velocity and force."""
    return {"tip_velocity": tip(section, VELOCITY), "mass": vector("mass"), "mass_velocity": vector("mass", VELOCITY),
            "force": vector("F")}


def input_events(inputs: np.ndarray) -> list[tuple[float, str, float]]:
    """(time, input, value) of every change in an input table (`input_table`'s layout), the values of the
    first row at t = 0 included."""
    names = inputs.dtype.names[1:]
    events, held = [], {}
    for row in inputs:
        for name in names:
            if held.get(name) != row[name]:
                events.append((float(row["time"]), name, float(row[name])))
                held[name] = row[name]
    return events


def simulate_system(scenario: Scenario, fmu: Path, stop: float, inputs: np.ndarray, start_values: dict,
                    progress: bool, output_interval: float) -> np.ndarray:
    """The arm FMU with the scenario's payload FMU in OSP libcosim (`system.run_system_libcosim`) at the
    scenario's coupling step; the result as a structured array, one row every `output_interval`, with the
    arm's columns (q[k], dq[k], p_limited[k], tip[i].x ..) and the system's (`payload_columns`)."""
    import tempfile
    from importlib.util import find_spec

    if find_spec("libcosimpy") is None:
        raise ValueError(f"scenario {scenario.name!r} runs two FMUs in OSP libcosim, which is not installed: "
                         f"pip install libcosimpy==0.0.6 (it comes with the project's test extra, '.[test]')")
    payload = ensure_payload_fmu(scenario, progress=progress)
    with tempfile.TemporaryDirectory(prefix="continuum_arm_system_") as tmp:
        events = [e for e in input_events(inputs) if e[0] < stop - TIME_EPS]   # the run's own, on its grid
        job = {"arm": str(Path(fmu).resolve()), "payload": str(Path(payload).resolve()), "events": events,
               "stop_time": stop, "step_size": scenario.coupling_step, "section": scenario.coupled_section,
               "start_values": start_values, "fields": SYSTEM_FIELDS,
               "result": str(Path(tmp) / "result.npz"), "error": str(Path(tmp) / "error.txt")}
        code, stderr = _run_worker(_SYSTEM_WORKER, job, Path(tmp), f"{scenario.name} (libcosim)", stop, progress)
        error = Path(job["error"])
        if error.exists() or not Path(job["result"]).exists():
            detail = error.read_text(encoding="utf-8") if error.exists() else "\n".join(stderr.strip().splitlines()[-5:])
            raise FMUSimulationError(f"libcosim did not run scenario {scenario.name!r} with {fmu} and {payload} "
                                     f"(exit code {code}): {detail or 'no message'}", [detail])
        run = dict(np.load(job["result"]))
    every = round(output_interval / scenario.coupling_step)
    rows = slice(0, None, every)
    n, N = scenario.n_dof, scenario.n_sections
    columns = {"time": run["t"][rows]}
    for key in ("q", "dq", "p_limited"):
        columns.update({f"{key}[{k + 1}]": run[key][rows, k] for k in range(n)})
    columns.update({name: run["tips"][rows, i, a] for i in range(N) for a, name in enumerate(tip(i + 1))})
    for key, names in payload_columns(scenario.coupled_section).items():
        columns.update({name: run[key][rows, a] for a, name in enumerate(names)})
    return structured(columns)


def structured(columns: Mapping[str, np.ndarray]) -> np.ndarray:
    """Columns of equal length as a structured array of float64 fields, in their order (fmpy's result
    layout: "time" first)."""
    table = np.empty(len(next(iter(columns.values()))), dtype=[(name, np.float64) for name in columns])
    for name, values in columns.items():
        table[name] = values
    return table


def write_csv(path: Path, table: np.ndarray) -> Path:
    """A structured array in the FMI cross-check CSV format (double-quoted names, time first)."""
    from fmpy.util import write_csv as fmpy_write_csv

    path.parent.mkdir(parents=True, exist_ok=True)
    fmpy_write_csv(str(path), table)
    return path


def read_csv(path: Path) -> np.ndarray:
    from fmpy.util import read_csv as fmpy_read_csv

    return fmpy_read_csv(str(path))
