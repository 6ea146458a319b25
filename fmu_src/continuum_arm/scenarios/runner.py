"""The FMU through fmpy: building it when stale, the input table, the simulation in a worker process, and
the result CSVs (FMI cross-check format)."""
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

from ..parameters import N_ACTUATORS
from .definitions import TIME_EPS, Scenario

PACKAGE_DIR = Path(continuum_arm.__file__).resolve().parent

OUTPUT_INTERVAL = 1.0 / 30.0  # s, Sec. 4.3: the simulation output was recorded at 30 samples per second
STALE_EXTRACTION_AGE = 3600.0 # s, age after which the unpacked folder of an older build is removed

# Modules (and this subpackage) of the package that an FMU ships but never runs: editing them does not
# make an FMU stale.
NOT_RUN_BY_FMU = ("scenarios", "cli.py", "bench.py")


def _newest_source() -> float:
    """Modification time of the newest file of the package that goes into an FMU and runs there."""
    files = [p for p in PACKAGE_DIR.rglob("*") if p.suffix in (".py", ".npz", ".json")
             and "__pycache__" not in p.parts and p.relative_to(PACKAGE_DIR).parts[0] not in NOT_RUN_BY_FMU]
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


def _fmu_inputs(model_description) -> list[str]:
    return [v.name for v in model_description.modelVariables if v.causality == "input"]


def _fmu_sections(model_description) -> int:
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
#   that pythonfmu FMUs are known to crash in (research/fmi_notes.md, section 0.6).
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


def simulate(scenario: Scenario, fmu: Path, stop_time: float | None = None, inputs: np.ndarray | None = None,
             start_values: Mapping[str, float] | None = None, progress: bool = True,
             output_interval: float = OUTPUT_INTERVAL) -> np.ndarray:
    """Simulate `scenario` with fmpy on `fmu` and return fmpy's result (structured array, every output).

    `inputs` (default: `input_table` of the scenario) and `start_values` (default: the scenario's)
    override the definition, as `check_scenario` does with data/NAME_in.csv.  fmpy runs in a worker
    process (see `_WORKER`). Raises `FMUSimulationError` when the FMU stops early (fmpy returns a
    truncated result on fmi2Discard) or the worker fails.
    """
    import subprocess
    import tempfile

    from fmpy import read_model_description
    from tqdm import tqdm

    stop = scenario.stop_time if stop_time is None else float(stop_time)
    md = read_model_description(str(fmu))
    n = _fmu_sections(md)
    if n != scenario.n_sections:
        raise ValueError(f"the FMU {fmu} models {n} sections; scenario {scenario.name!r} needs "
                         f"{scenario.n_sections}")
    if inputs is None:
        inputs = input_table(scenario, _fmu_inputs(md), stop)
    values = {k: float(v) for k, v in (scenario.start_values if start_values is None else start_values).items()}
    folder = extracted(Path(fmu))
    with tempfile.TemporaryDirectory(prefix="continuum_arm_fmpy_") as tmp:
        job = {"fmu": str(folder), "stop_time": stop, "output_interval": float(output_interval),
               "start_values": values, "relative_tolerance": values.get("rtol"),
               "inputs": str(Path(tmp) / "inputs.npy"), "result": str(Path(tmp) / "result.npy"),
               "messages": str(Path(tmp) / "messages.json")}
        np.save(job["inputs"], inputs)
        (Path(tmp) / "job.json").write_text(json.dumps(job), encoding="utf-8")
        desc = scenario.name
        bar = tqdm(total=round(stop, 6), desc=desc, unit="s", disable=not progress,
                   bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} s simulated "
                              "[{elapsed}<{remaining}]")
        with open(Path(tmp) / "stderr.txt", "w+", encoding="utf-8") as err:
            proc = subprocess.Popen([sys.executable, "-c", _WORKER, str(Path(tmp) / "job.json")],
                                    stdout=subprocess.PIPE, stderr=err, text=True, cwd=tmp)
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
            stderr = err.read()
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


def write_csv(path: Path, table: np.ndarray) -> Path:
    """A structured array in the FMI cross-check CSV format (double-quoted names, time first)."""
    from fmpy.util import write_csv as fmpy_write_csv

    path.parent.mkdir(parents=True, exist_ok=True)
    fmpy_write_csv(str(path), table)
    return path


def read_csv(path: Path) -> np.ndarray:
    from fmpy.util import read_csv as fmpy_read_csv

    return fmpy_read_csv(str(path))
