"""The paper's experiments as scenarios that drive the FMU through fmpy (Sec. 4.4, 5.3-5.6).

Layer "scenarios" of DESIGN.md: everything here talks to the built FMU through `fmpy.simulate_fmu`, never
to the library's `simulate`. The library's kinematics and statics are used only to post-process FMU
results: the backbone of the arm is drawn from the FMU's q outputs (`ContinuumArm.slice_pose`) and the
static equilibrium G(q) + K(q) q = tau is checked at the end of every input step.

A scenario is data (`Scenario`, one small file per scenario in ``scenarios/NAME.py`` at the repository
root, defining ``SCENARIO``): the arm, the input steps (`Event`), start values such as q0, the horizon,
the variables of its reference result and the instants to draw. From it:

- `run_scenario(name)` builds the scenario's FMU when it is missing or older than the package sources,
  simulates it with fmpy (inputs as a structured array with repeated time rows at the steps, so fmpy
  splits its communication steps there; outputs every 1/30 s, Sec. 4.3), and writes to
  ``results/NAME/``: the result CSV (FMI cross-check format), the section tips over time (as Fig. 9, 12,
  14), the arm in 3D at several instants (as Fig. 6, 10, 11, 13), optionally a GIF, and a summary
  (final tips, settling times, equilibrium residuals, wall time).
- `write_references(names)` writes the FMI cross-check files of ``data/``: ``NAME_in.csv`` (the input),
  ``NAME_ref.csv`` (at most 10 variables), ``NAME_ref.opt`` and, when the scenario sets parameter start
  values, ``NAME_start.csv``.  ``python -m continuum_arm.scenario --write-references [NAME ...]``.
- `check_scenarios(names)` re-simulates from ``data/NAME_in.csv`` and compares every reference variable
  with fmpy's cross-check epsilon band (`fmpy.util.validate_signal`: 10 % of the signal's range, 20
  samples wide in time).  A variable passes when no sample lies outside the band (stricter than the
  cross-check rule, which tolerates 10 % of the samples outside).

Naming: FMI names are 1-based (``p[9]`` is actuator 3 of section 3, the paper's l33); Python indices are
0-based (DESIGN.md).
"""
from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import math
import re
import sys
import time as wallclock
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

import continuum_arm

from .parameters import N_ACTUATORS, ArmParameters

__all__ = [
    "Event",
    "Scenario",
    "VariableCheck",
    "check_scenario",
    "check_scenarios",
    "compare",
    "input_table",
    "load_scenario",
    "random_force_events",
    "random_start_pose",
    "run",
    "run_scenario",
    "scenario_names",
    "simulate",
    "write_references",
]

REPO_ROOT = Path(continuum_arm.__file__).resolve().parents[2]  # fmu_src/continuum_arm/__init__.py
SCENARIO_DIR = REPO_ROOT / "scenarios"   # scenarios/NAME.py, each defining SCENARIO
DATA_DIR = REPO_ROOT / "data"            # the FMI cross-check files
BUILD_DIR = REPO_ROOT / "build"          # where the scenarios' FMUs are built
PACKAGE_DIR = Path(continuum_arm.__file__).resolve().parent

OUTPUT_INTERVAL = 1.0 / 30.0  # s, Sec. 4.3: the simulation output was recorded at 30 samples per second
REF_RTOL = 1e-6               # relative tolerance of the FMU's solver for the references (its default)
MAX_REF_VARIABLES = 10        # FMI cross-check rules: at most 10 variables in a _ref.csv
TIME_EPS = 1e-9               # s, slack when comparing times
SETTLE_BAND = 1e-3            # m, a tip has settled when it stays within 1 mm of its value at the step end
SETTLE_HOLD = 0.25            # s, ... and has done so for at least this long before the end of the step
EQUILIBRIUM_FD_STEP = 1e-7    # m, central-difference step of dG/dq in the static equilibrium solve
BACKBONE_POINTS = 21          # xi samples per section when drawing the backbone
GIF_FPS = 15                  # frames per second of the animations (played at real time)
GIF_DPI = 96                  # dots per inch of the animation frames (480 px square)
GIF_MAX_BYTES = 5_000_000     # the animation is redrawn smaller (fewer dots) until it fits
FIGURE_DPI = 120              # dots per inch of the PNG figures
STALE_EXTRACTION_AGE = 3600.0 # s, age after which the unpacked folder of an older build is removed

_INPUT_NAME = re.compile(r"^(tau|p)\[([0-9]+)\]$")


# ----------------------------------------------------------------------------------------- definitions

@dataclass(frozen=True)
class Event:
    """An input step: from `time` (s) on, the FMU input `input` holds `value` (bar for p[k], N for tau[k])."""

    time: float
    input: str
    value: float
    label: str = ""  # shown in the figures, e.g. "l33: 6 bar"


@dataclass(frozen=True)
class Scenario:
    """One experiment, as data. Inputs not named by an event stay 0 (unpressurised, no force).

    `uniform_sections` None is the paper's prototype (`ArmParameters.prototype()`, FMU
    build/ContinuumArm.fmu); an integer n is `ArmParameters.uniform(n)` (build/ContinuumArm<n>.fmu).
    """

    name: str
    description: str                          # one line, with the paper's section
    stop_time: float                          # s
    events: tuple[Event, ...] = ()
    uniform_sections: int | None = None
    start_values: Mapping[str, float] = field(default_factory=dict)  # FMI parameter name -> value
    reference: tuple[str, ...] = ()           # variables of data/NAME_ref.csv (at most 10)
    snapshots: tuple[float, ...] = ()         # instants (s) at which the arm is drawn in 3D
    animate: bool = False                     # also write a GIF
    view: tuple[float, float] = (25.0, 30.0)  # (elevation, azimuth) in degrees of the 3D figures
    notes: str = ""                           # choices made where the paper is silent

    def __post_init__(self) -> None:
        problems = []
        if not self.name.isidentifier():
            problems.append(f"name = {self.name!r}: expected a Python identifier (the file scenarios/NAME.py)")
        if not (math.isfinite(self.stop_time) and self.stop_time > 0.0):
            problems.append(f"stop_time = {self.stop_time!r}: expected a finite number > 0 (s)")
        n = self.n_dof
        for k, e in enumerate(self.events):
            match = _INPUT_NAME.match(e.input)
            if not match or not 1 <= int(match.group(2)) <= n:
                problems.append(f"events[{k}].input = {e.input!r}: expected tau[k] or p[k] with k in 1..{n}")
            if not (math.isfinite(e.time) and 0.0 <= e.time < self.stop_time):
                problems.append(f"events[{k}].time = {e.time!r}: expected a time in [0, {self.stop_time}) s")
            if not math.isfinite(e.value):
                problems.append(f"events[{k}].value = {e.value!r}: expected a finite number")
        if len(self.reference) > MAX_REF_VARIABLES:
            problems.append(f"reference: {len(self.reference)} variables, the cross-check rules allow at "
                            f"most {MAX_REF_VARIABLES}")
        for t in self.snapshots:
            if not 0.0 <= t <= self.stop_time:
                problems.append(f"snapshots: {t!r} s is outside [0, {self.stop_time}] s")
        for name, value in self.start_values.items():
            if not math.isfinite(value):
                problems.append(f"start_values[{name!r}] = {value!r}: expected a finite number")
        if self.uniform_sections is not None and not (isinstance(self.uniform_sections, int)
                                                      and self.uniform_sections >= 1):
            problems.append(f"uniform_sections = {self.uniform_sections!r}: expected None or an integer >= 1")
        if problems:
            raise ValueError(f"scenario {self.name!r}:\n  " + "\n  ".join(problems))

    @property
    def n_sections(self) -> int:
        return 3 if self.uniform_sections is None else self.uniform_sections

    @property
    def n_dof(self) -> int:
        return N_ACTUATORS * self.n_sections

    def params(self) -> ArmParameters:
        """The arm the scenario's default FMU is built from."""
        if self.uniform_sections is None:
            return ArmParameters.prototype()
        return ArmParameters.uniform(self.uniform_sections)

    @property
    def default_fmu(self) -> Path:
        suffix = "" if self.uniform_sections is None else str(self.uniform_sections)
        return BUILD_DIR / f"ContinuumArm{suffix}.fmu"

    def event_times(self) -> list[float]:
        """The distinct times (s) at which an input changes, 0 included when an event is there."""
        return sorted({e.time for e in self.events})


def random_force_events(seed: int, n_dof: int, stop_time: float, hold: tuple[float, float],
                        force: tuple[float, float]) -> tuple[Event, ...]:
    """Piecewise-constant random actuator forces: every `hold` (min, max) s, uniformly drawn, all
    tau[k] take new values drawn uniformly from `force` (min, max) N. Reproducible from `seed`."""
    rng = np.random.default_rng(seed)
    events: list[Event] = []
    t = 0.0
    while t < stop_time - TIME_EPS:
        values = rng.uniform(force[0], force[1], size=n_dof)
        events.extend(Event(round(t, 6), f"tau[{k + 1}]", round(float(v), 3)) for k, v in enumerate(values))
        t += float(rng.uniform(hold[0], hold[1]))
    return tuple(events)


def random_start_pose(seed: int, n_sections: int, sections: Sequence[int], low: float,
                      high: float) -> dict[str, float]:
    """Start values q0[k] drawn uniformly in [low, high] m for the (1-based) `sections`, 0 elsewhere."""
    rng = np.random.default_rng(seed)
    values = {f"q0[{k + 1}]": 0.0 for k in range(N_ACTUATORS * n_sections)}
    for i in sections:
        if not 1 <= i <= n_sections:
            raise ValueError(f"sections: {i} is not a section of a {n_sections}-section arm (1..{n_sections})")
        for j in range(N_ACTUATORS):
            values[f"q0[{N_ACTUATORS * (i - 1) + j + 1}]"] = round(float(rng.uniform(low, high)), 6)
    return values


def scenario_names() -> list[str]:
    """The scenarios in scenarios/, sorted."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.py") if not p.stem.startswith("_"))


def load_scenario(name: str) -> Scenario:
    """The SCENARIO defined by scenarios/NAME.py."""
    path = SCENARIO_DIR / f"{name}.py"
    if not name.isidentifier() or not path.is_file():
        raise ValueError(f"scenario {name!r}: no file {path}; expected one of {', '.join(scenario_names())}")
    spec = importlib.util.spec_from_file_location(f"continuum_arm_scenarios.{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    scenario = getattr(module, "SCENARIO", None)
    if not isinstance(scenario, Scenario):
        raise ValueError(f"{path}: expected a module-level SCENARIO of type Scenario, "
                         f"got {type(scenario).__name__}")
    if scenario.name != name:
        raise ValueError(f"{path}: SCENARIO.name = {scenario.name!r}, expected {name!r} (the file name)")
    return scenario


# ----------------------------------------------------------------------------------------------- FMU

# Modules of the package that an FMU ships but never runs: editing them does not make an FMU stale.
NOT_RUN_BY_FMU = ("scenario.py", "cli.py", "bench.py")


def _newest_source() -> float:
    """Modification time of the newest file of the package that goes into an FMU and runs there."""
    files = [p for p in PACKAGE_DIR.rglob("*") if p.suffix in (".py", ".npz", ".json")
             and "__pycache__" not in p.parts and not (p.parent == PACKAGE_DIR and p.name in NOT_RUN_BY_FMU)]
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
            from .fmu.builder import build_fmu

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

    fmpy simulates an unpacked folder as it does the .fmu; keeping the folder keeps the numba cache the
    FMU's kernels write into its resources, so only the first run of a build compiles them. Folders of
    other builds are removed once they are STALE_EXTRACTION_AGE old (a run may still be using them).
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
    first_run = not any(folder.rglob("*.nbi"))  # no numba cache index yet
    with tempfile.TemporaryDirectory(prefix="continuum_arm_fmpy_") as tmp:
        job = {"fmu": str(folder), "stop_time": stop, "output_interval": float(output_interval),
               "start_values": values, "relative_tolerance": values.get("rtol"),
               "inputs": str(Path(tmp) / "inputs.npy"), "result": str(Path(tmp) / "result.npy"),
               "messages": str(Path(tmp) / "messages.json")}
        np.save(job["inputs"], inputs)
        (Path(tmp) / "job.json").write_text(json.dumps(job), encoding="utf-8")
        desc = scenario.name + (" (first run of this FMU: compiling its kernels)" if first_run else "")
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


# ---------------------------------------------------------------------------------------- analysis

def arm_of(scenario: Scenario, fmu: Path):
    """(ContinuumArm, ArmParameters) of the FMU's parameter start values with the scenario's overrides,
    for post-processing its results (kinematics, statics). Modal order 11 (the builder's default)."""
    from fmpy import read_model_description

    from .arm import ContinuumArm
    from .fmu import variables as fmu_vars

    md = read_model_description(str(fmu))
    n = _fmu_sections(md)
    values = {v.name: float(v.start) for v in md.modelVariables
              if v.causality in ("input", "parameter") and v.start is not None}
    values.update(scenario.start_values)
    settings = fmu_vars.settings_from_values(values, fmu_vars.default_settings(ArmParameters.uniform(n)), n)
    params = ArmParameters.from_dict(settings["arm"])
    return ContinuumArm(params, progress=False), params


def columns(result: np.ndarray, fmt: str, count: int) -> np.ndarray:
    """(n_t, count) array of the result columns fmt.format(k) for k = 1..count."""
    return np.stack([np.asarray(result[fmt.format(k + 1)], dtype=float) for k in range(count)], axis=1)


def tips_of(result: np.ndarray, n_sections: int) -> np.ndarray:
    """(n_t, N, 3) section tips (m) from the tip[i].x/.y/.z outputs."""
    return np.stack([np.stack([np.asarray(result[f"tip[{i + 1}].{a}"], dtype=float) for a in "xyz"], axis=1)
                     for i in range(n_sections)], axis=1)


def held_forces(inputs: np.ndarray, n_dof: int, t: float) -> np.ndarray:
    """The tau inputs (N) held at time t (the value after any step at t)."""
    rows = np.flatnonzero(inputs["time"] <= t + TIME_EPS)
    row = inputs[rows[-1]]
    return np.array([row[f"tau[{k + 1}]"] if f"tau[{k + 1}]" in inputs.dtype.names else 0.0
                     for k in range(n_dof)])


def equilibrium_residual(arm, params: ArmParameters, q: np.ndarray, p_limited: np.ndarray,
                         tau: np.ndarray) -> np.ndarray:
    """G(q) + K(q) q - tau_e per actuator (N), tau_e = tau + A p_limited: zero at rest (Eq. 58)."""
    from .actuation import pressure_to_force

    tau_e = tau + pressure_to_force(p_limited, params.per_actuator("area"))
    return arm.gravity_force(q) + arm.elastic_force(q) - tau_e


def static_equilibrium(arm, params: ArmParameters, q_start: np.ndarray, p_limited: np.ndarray,
                       tau: np.ndarray) -> np.ndarray | None:
    """The pose q* nearest `q_start` with G(q*) + K(q*) q* = tau + A p_limited (Newton, scipy hybr).

    The Jacobian is the elastic tangent stiffness plus dG/dq by central differences. Near l = 0 the
    tangent stiffness of the tanh limit law is ~5e5 N/m, so a pose 1e-8 m from q* already leaves a
    force residual of ~5e-3 N: the distance |q - q*| is the better measure of "at rest".
    None when the solver finds none (far from rest, the elastic law has several equilibria).
    """
    from scipy.optimize import root

    from .actuation import elastic_stiffness

    law = (params.per_actuator("Kmin"), params.Kmax, params.mu, params.per_actuator("lmin"),
           params.per_actuator("lmax"))
    n = q_start.size

    def residual(q):
        return equilibrium_residual(arm, params, q, p_limited, tau)

    def jacobian(q):
        J = np.diag(elastic_stiffness(q, *law))
        for j in range(n):
            e = np.zeros(n)
            e[j] = EQUILIBRIUM_FD_STEP
            J[:, j] += (arm.gravity_force(q + e) - arm.gravity_force(q - e)) / (2.0 * EQUILIBRIUM_FD_STEP)
        return J

    solution = root(residual, np.asarray(q_start, dtype=float), jac=jacobian, method="hybr",
                    options={"xtol": 1e-13})
    return solution.x if solution.success else None


def segments(scenario: Scenario, stop_time: float) -> list[tuple[float, float]]:
    """The stretches of time (start, end) over which the inputs are held."""
    times = [t for t in scenario.event_times() if t < stop_time - TIME_EPS]
    starts = [0.0] + [t for t in times if t > 0.0]
    return list(zip(starts, starts[1:] + [stop_time]))


def analyse(scenario: Scenario, result: np.ndarray, inputs: np.ndarray, arm, params: ArmParameters) -> dict:
    """Final tips, and for every held stretch of the inputs: settling time, |dq| and the equilibrium
    residual at its end."""
    t = np.asarray(result["time"], dtype=float)
    n, ndof = scenario.n_sections, scenario.n_dof
    tips = tips_of(result, n)
    q, dq = columns(result, "q[{}]", ndof), columns(result, "dq[{}]", ndof)
    p_lim = columns(result, "p_limited[{}]", ndof)
    out: dict[str, Any] = {
        "final_time": float(t[-1]),
        "final_tips": {f"tip[{i + 1}]": tips[-1, i].round(6).tolist() for i in range(n)},
        "max_abs_tip_y": float(np.abs(tips[:, :, 1]).max()),
        "segments": [],
    }
    for start, end in segments(scenario, float(t[-1])):
        inside = np.flatnonzero((t >= start - TIME_EPS) & (t <= end + TIME_EPS))
        last = inside[-1]
        deviation = np.abs(tips[inside] - tips[last]).max(axis=(1, 2))
        outside = np.flatnonzero(deviation > SETTLE_BAND)
        settle = 0.0 if outside.size == 0 else float(t[inside[min(outside[-1] + 1, inside.size - 1)]] - start)
        if t[last] - start - settle < SETTLE_HOLD and settle > 0.0:
            settle = None  # not (yet) within the band for SETTLE_HOLD before the end
        tau = held_forces(inputs, ndof, start)
        residual = equilibrium_residual(arm, params, q[last], p_lim[last], tau)
        q_star = static_equilibrium(arm, params, q[last], p_lim[last], tau)
        out["segments"].append({
            "start": start, "end": float(t[last]),
            "settling_time": settle,  # s after the step until every tip stays within SETTLE_BAND
            "max_abs_dq_at_end": float(np.abs(dq[last]).max()),
            "equilibrium_residual_at_end": float(np.abs(residual).max()),  # N, max |G + K q - tau_e|
            # m, max |q - q*| and the largest tip distance to the static equilibrium q* (None: not found)
            "distance_to_equilibrium_q": None if q_star is None else float(np.abs(q[last] - q_star).max()),
            "distance_to_equilibrium_tips": None if q_star is None else float(
                np.linalg.norm(arm.tip_positions(q[last]) - arm.tip_positions(q_star), axis=1).max()),
            "tips_at_end": tips[last].round(6).tolist(),
        })
    return out


# ---------------------------------------------------------------------------------------------- figures

def _matplotlib():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _event_lines(ax, scenario: Scenario, stop: float, annotate: bool) -> None:
    """Dashed vertical lines at the input steps (after t = 0), labelled when there are few."""
    times = [t for t in scenario.event_times() if 0.0 < t < stop]
    labels = {t: ", ".join(e.label for e in scenario.events if e.time == t and e.label) for t in times}
    few = len(times) <= 6
    for k, t in enumerate(times):
        ax.axvline(t, color="0.45", linestyle="--", linewidth=0.8,
                   label=("input step" if few else "force change") if k == 0 else None)
        if annotate and few and labels[t]:
            ax.annotate(f"{labels[t]} at {t:g} s", xy=(t, 1.0), xycoords=("data", "axes fraction"),
                        xytext=(3, -3), textcoords="offset points", va="top", fontsize=7, color="0.3")


def plot_tips(scenario: Scenario, result: np.ndarray, inputs: np.ndarray, path: Path) -> Path:
    """Section tips over time (Fig. 9, 12, 14): one subplot per section (x, y, z) for up to three
    sections, else one per coordinate (every section); the inputs in the bottom subplot."""
    plt = _matplotlib()
    t = np.asarray(result["time"], dtype=float)
    n = scenario.n_sections
    tips = tips_of(result, n)
    per_section = n <= 3
    rows = n if per_section else 3
    has_inputs = bool(scenario.events)
    fig, axes = plt.subplots(rows + has_inputs, 1, sharex=True, figsize=(8.5, 2.1 * (rows + has_inputs) + 0.6),
                             squeeze=False)
    axes = axes[:, 0]
    name = {0: "base", n - 1: "distal"} if n == 3 else {}
    if n == 3:
        name[1] = "mid"
    if per_section:
        for i in range(n):
            ax = axes[i]
            for a, axis in enumerate("xyz"):
                ax.plot(t, tips[:, i, a], label=f"{axis}", color=("C0", "C1", "C2")[a])
            title = f"section {i + 1}" + (f" ({name[i]})" if i in name else "")
            ax.set_ylabel(f"tip {i + 1} (m)")
            ax.set_title(f"{title}: tip $\\Psi_{i + 1}$", fontsize=9, loc="left")
            _event_lines(ax, scenario, t[-1], annotate=(i == 0))
            ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8)
            ax.grid(alpha=0.3)
    else:
        colors = plt.get_cmap("viridis")(np.linspace(0.0, 0.92, n))
        for a, axis in enumerate("xyz"):
            ax = axes[a]
            for i in range(n):
                ax.plot(t, tips[:, i, a], color=colors[i], label=f"tip {i + 1}")
            ax.set_ylabel(f"{axis} (m)")
            ax.set_title(f"{axis} of every section tip", fontsize=9, loc="left")
            _event_lines(ax, scenario, t[-1], annotate=(a == 0))
            ax.grid(alpha=0.3)
        axes[0].legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=7)
    if has_inputs:
        ax = axes[-1]
        used = sorted({e.input for e in scenario.events}, key=lambda s: (s[0], int(_INPUT_NAME.match(s).group(2))))
        pressures = [u for u in used if u.startswith("p[")]
        forces = [u for u in used if u.startswith("tau[")]
        if pressures:
            for u in pressures:
                k = int(_INPUT_NAME.match(u).group(2))
                i, j = (k - 1) // N_ACTUATORS + 1, (k - 1) % N_ACTUATORS + 1
                ax.plot(t, result[f"p_limited[{k}]"], label=f"p_limited[{k}] (l{i}{j})")
            ax.set_ylabel("pressure (bar)")
            ax.set_title("rate-limited actuator pressures (FMU output p_limited)", fontsize=9, loc="left")
        if forces:
            for u in forces:
                ax.step(inputs["time"], inputs[u], where="post", linewidth=0.9, label=u)
            ax.set_ylabel("force (N)")
            ax.set_title("actuator force inputs tau", fontsize=9, loc="left")
        ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=7, ncol=1 + len(used) // 10)
        ax.grid(alpha=0.3)
        _event_lines(ax, scenario, t[-1], annotate=False)
    axes[-1].set_xlabel("time (s)")
    axes[-1].set_xlim(t[0], t[-1])
    fig.suptitle(f"{scenario.name}: {scenario.description}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=FIGURE_DPI)
    plt.close(fig)
    return path


def backbone(arm, q: np.ndarray, n_points: int = BACKBONE_POINTS) -> list[np.ndarray]:
    """Per section, the (n_points, 3) backbone from the modal kinematics (Eq. 2, 57), followed by the
    connector to the section's tip (its joint offset)."""
    tips = arm.tip_positions(q)
    lines = []
    for i in range(arm.n_sections):
        points = [arm.slice_pose(q, i, float(xi))[1] for xi in np.linspace(0.0, 1.0, n_points)]
        points.append(tips[i])
        lines.append(np.array(points))
    return lines


def _frame_index(t: np.ndarray, instant: float) -> int:
    return int(np.argmin(np.abs(t - instant)))


def _limits(lines: Iterable[list[np.ndarray]]) -> tuple[np.ndarray, float]:
    """Centre and half-width of a cube holding every backbone (equal aspect)."""
    points = np.concatenate([np.concatenate(ls) for ls in lines] + [np.zeros((1, 3))])
    lo, hi = points.min(axis=0), points.max(axis=0)
    return (lo + hi) / 2, max(float((hi - lo).max()) / 2 * 1.05, 0.05)


def _draw_arm(ax, lines: list[np.ndarray], colors, centre: np.ndarray, half: float, legend: bool,
              view: tuple[float, float]) -> list:
    artists = []
    for i, line in enumerate(lines):
        (art,) = ax.plot(line[:, 0], line[:, 1], line[:, 2], color=colors[i], linewidth=2.2,
                         label=f"section {i + 1}" if legend else None)
        artists.append(art)
    tips = np.array([line[-1] for line in lines])
    artists.append(ax.plot(tips[:, 0], tips[:, 1], tips[:, 2], "o", color="k", markersize=2.5,
                           label="section tips" if legend else None)[0])
    ax.plot([0.0], [0.0], [0.0], "s", color="0.3", markersize=4)
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        setter(c - half, c + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=view[0], azim=view[1])
    ax.set_xlabel("x (m)", fontsize=8)
    ax.set_ylabel("y (m)", fontsize=8)
    ax.set_zlabel("z (m)", fontsize=8)
    ax.tick_params(labelsize=6)
    return artists


def _section_colors(plt, n: int):
    return plt.get_cmap("tab10")(np.arange(n) % 10) if n <= 10 else plt.get_cmap("viridis")(np.linspace(0, 1, n))


def plot_snapshots(scenario: Scenario, result: np.ndarray, arm, path: Path) -> Path:
    """The arm in 3D at the scenario's snapshot instants (Fig. 6, 10, 11, 13), one subplot per instant,
    the same cube for all (equal aspect, metres)."""
    plt = _matplotlib()
    t = np.asarray(result["time"], dtype=float)
    q = columns(result, "q[{}]", scenario.n_dof)
    instants = [s for s in (scenario.snapshots or (0.0, t[-1])) if s <= t[-1] + TIME_EPS] or [t[-1]]
    frames = [_frame_index(t, s) for s in instants]
    lines = [backbone(arm, q[k]) for k in frames]
    centre, half = _limits(lines)
    cols = min(len(frames), 3)
    rows = math.ceil(len(frames) / cols)
    fig = plt.figure(figsize=(4.0 * cols, 4.0 * rows + 0.5))
    colors = _section_colors(plt, scenario.n_sections)
    for m, (k, ls) in enumerate(zip(frames, lines)):
        ax = fig.add_subplot(rows, cols, m + 1, projection="3d")
        _draw_arm(ax, ls, colors, centre, half, legend=(m == 0), view=scenario.view)
        ax.set_title(f"t = {t[k]:.2f} s", fontsize=9, pad=0)
        if m == 0:
            handles, labels = ax.get_legend_handles_labels()
    fig.suptitle(f"{scenario.name}: the arm at {len(frames)} instants (backbone from the FMU's q, "
                 f"base at the origin)", fontsize=10)
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 11), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0.0, 0.04, 1.0, 0.97))
    fig.subplots_adjust(hspace=0.18)  # room for the titles below the x labels of the row above
    fig.savefig(path, dpi=FIGURE_DPI)
    plt.close(fig)
    return path


def animate(scenario: Scenario, result: np.ndarray, arm, path: Path, progress: bool = True) -> Path:
    """A GIF of the arm at real time, GIF_FPS frames per second (PillowWriter), at most GIF_MAX_BYTES."""
    plt = _matplotlib()
    from matplotlib.animation import FuncAnimation, PillowWriter
    from tqdm import tqdm

    t = np.asarray(result["time"], dtype=float)
    q = columns(result, "q[{}]", scenario.n_dof)
    grid = np.arange(0.0, t[-1] + TIME_EPS, 1.0 / GIF_FPS)
    frames = sorted({_frame_index(t, s) for s in grid})
    lines = [backbone(arm, q[k]) for k in tqdm(frames, desc=f"{scenario.name} frames", disable=not progress,
                                                leave=False)]
    centre, half = _limits(lines)
    colors = _section_colors(plt, scenario.n_sections)
    dpi = GIF_DPI
    while True:
        fig = plt.figure(figsize=(5.0, 5.0))
        ax = fig.add_subplot(projection="3d")
        artists = _draw_arm(ax, lines[0], colors, centre, half, legend=scenario.n_sections <= 3,
                            view=scenario.view)
        if scenario.n_sections <= 3:
            ax.legend(loc="upper left", fontsize=6)
        title = ax.set_title("", fontsize=9)

        def update(m: int):
            for i, line in enumerate(lines[m]):
                artists[i].set_data_3d(line[:, 0], line[:, 1], line[:, 2])
            tips = np.array([line[-1] for line in lines[m]])
            artists[-1].set_data_3d(tips[:, 0], tips[:, 1], tips[:, 2])
            title.set_text(f"{scenario.name}   t = {t[frames[m]]:5.2f} s")
            return artists

        anim = FuncAnimation(fig, update, frames=len(frames), blit=False)
        anim.save(str(path), writer=PillowWriter(fps=GIF_FPS), dpi=dpi)
        plt.close(fig)
        if path.stat().st_size <= GIF_MAX_BYTES or dpi <= 30:
            return path
        dpi = int(dpi * 0.8)


# ----------------------------------------------------------------------------------------------- runs

def run(scenario: Scenario, fmu: Path | None = None, results_dir: Path = Path("results"),
        stop_time: float | None = None, progress: bool = True, figures: bool = True) -> Path:
    """Simulate `scenario` through its FMU with fmpy and write its results to results_dir/NAME/.

    `stop_time` shortens the run (default: the scenario's horizon). Returns the folder.
    """
    fmu = ensure_fmu(scenario, fmu, progress=progress)
    out = Path(results_dir) / scenario.name
    out.mkdir(parents=True, exist_ok=True)
    from fmpy import read_model_description

    stop = scenario.stop_time if stop_time is None else float(stop_time)
    inputs = input_table(scenario, _fmu_inputs(read_model_description(str(fmu))), stop)
    started = wallclock.perf_counter()
    result = simulate(scenario, fmu, stop_time=stop, inputs=inputs, progress=progress)
    wall = wallclock.perf_counter() - started
    written = [write_csv(out / f"{scenario.name}.csv", result)]
    arm, params = arm_of(scenario, fmu)
    summary = {"scenario": scenario.name, "description": scenario.description, "notes": scenario.notes,
               "fmu": str(fmu), "stop_time": stop, "wall_time_s": round(wall, 2),
               "wall_per_simulated_s": round(wall / stop, 3), **analyse(scenario, result, inputs, arm, params)}
    if figures:
        written.append(plot_tips(scenario, result, inputs, out / f"{scenario.name}_tips.png"))
        written.append(plot_snapshots(scenario, result, arm, out / f"{scenario.name}_arm.png"))
        if scenario.animate:
            written.append(animate(scenario, result, arm, out / f"{scenario.name}.gif", progress=progress))
    summary_path = out / f"{scenario.name}_summary.json"
    summary_path.write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    written.append(summary_path)
    if progress:
        _print_summary(summary)
        for p in written:
            print(f"wrote {p}")
    return out


def _print_summary(s: dict) -> None:
    print(f"{s['scenario']}: {s['stop_time']:g} s simulated in {s['wall_time_s']:.1f} s of wall time "
          f"({s['wall_per_simulated_s']:.2f} s per simulated s)")
    for name, tip in s["final_tips"].items():
        print(f"  final {name} = ({tip[0]:+.4f}, {tip[1]:+.4f}, {tip[2]:+.4f}) m")
    if len(s["segments"]) > 6:
        print(f"  {len(s['segments'])} stretches of held inputs: settling times and residuals in the summary JSON")
        return
    for seg in s["segments"]:
        settle = "not settled" if seg["settling_time"] is None else f"settled in {seg['settling_time']:.2f} s"
        print(f"  inputs held {seg['start']:6.2f}-{seg['end']:6.2f} s: {settle} (1 mm band), "
              f"at the end max|dq| {seg['max_abs_dq_at_end']:.1e} m/s, "
              f"max|G + K q - tau| {seg['equilibrium_residual_at_end']:.1e} N, "
              + ("no static equilibrium found nearby" if seg["distance_to_equilibrium_q"] is None else
                 f"|q - q*| {seg['distance_to_equilibrium_q']:.1e} m "
                 f"(tips {seg['distance_to_equilibrium_tips']:.1e} m from the static equilibrium q*)"))


def run_scenario(name: str, fmu: Path | None = None, results_dir: Path = Path("results"),
                 stop_time: float | None = None, progress: bool = True) -> Path:
    """Run scenarios/NAME.py (see `run`); returns the folder it wrote."""
    return run(load_scenario(name), fmu=fmu, results_dir=results_dir, stop_time=stop_time, progress=progress)


def main(scenario: Scenario, argv: Sequence[str] | None = None) -> int:
    """Command line of a scenario file: ``python scenarios/NAME.py [--fmu F] [--results DIR]``."""
    parser = argparse.ArgumentParser(description=f"{scenario.name}: {scenario.description}")
    parser.add_argument("--fmu", type=Path, help="FMU to use (default: the scenario's, built when missing)")
    parser.add_argument("--results", type=Path, default=Path("results"), help="output folder (default results/)")
    parser.add_argument("--stop-time", type=float, help=f"shorten the run (default {scenario.stop_time:g} s)")
    args = parser.parse_args(argv)
    out = run(scenario, fmu=args.fmu, results_dir=args.results, stop_time=args.stop_time)
    print(f"results of {scenario.name} in {out}")
    return 0


# --------------------------------------------------------------------------------- cross-check files

def _ref_paths(name: str, data_dir: Path) -> dict[str, Path]:
    return {"in": data_dir / f"{name}_in.csv", "ref": data_dir / f"{name}_ref.csv",
            "ref_opt": data_dir / f"{name}_ref.opt", "start": data_dir / f"{name}_start.csv"}


def write_opt(path: Path, start: float, stop: float, step: float, rtol: float) -> Path:
    """A _ref.opt file (FMI cross-check rules)."""
    path.write_text(f"StartTime, {start!r}\nStopTime, {stop!r}\nStepSize, {step!r}\nRelTol, {rtol!r}\n",
                    encoding="utf-8")
    return path


def write_references(names: Sequence[str] | None = None, fmu: Path | None = None,
                     data_dir: Path = DATA_DIR, progress: bool = True) -> list[Path]:
    """(Re)create data/NAME_in.csv, NAME_ref.csv, NAME_ref.opt (and NAME_start.csv) from the FMU."""
    from fmpy import read_model_description

    written = []
    for name in names or scenario_names():
        scenario = load_scenario(name)
        path = ensure_fmu(scenario, fmu, progress=progress)
        files = _ref_paths(name, data_dir)
        data_dir.mkdir(parents=True, exist_ok=True)
        inputs = input_table(scenario, _fmu_inputs(read_model_description(str(path))))
        start_values = {**scenario.start_values, "rtol": REF_RTOL}
        result = simulate(scenario, path, inputs=inputs, start_values=start_values, progress=progress)
        missing = [v for v in scenario.reference if v not in result.dtype.names]
        if missing:
            raise ValueError(f"scenario {name!r}: reference variables {missing} are not outputs of {path}")
        written.append(write_csv(files["in"], inputs))
        written.append(write_csv(files["ref"], result[["time", *scenario.reference]]))
        written.append(write_opt(files["ref_opt"], 0.0, scenario.stop_time, OUTPUT_INTERVAL, REF_RTOL))
        if scenario.start_values:
            lines = ['"name","value"'] + [f'"{k}",{v!r}' for k, v in scenario.start_values.items()]
            files["start"].write_text("\n".join(lines) + "\n", encoding="utf-8")
            written.append(files["start"])
        elif files["start"].exists():
            files["start"].unlink()
    if progress:
        for p in written:
            print(f"wrote {p}")
    return written


@dataclass
class VariableCheck:
    """One line of a check: a reference variable against fmpy's epsilon band."""

    scenario: str
    variable: str
    outside: int          # samples of the result outside the band
    samples: int          # samples compared
    max_error: float      # max |result - reference| at the reference's times (NaN if not comparable)
    note: str = ""

    @property
    def passed(self) -> bool:
        return self.outside == 0 and not self.note


def compare(result: np.ndarray, reference: np.ndarray, scenario: str = "",
            stop_time: float | None = None) -> list[VariableCheck]:
    """Every variable of `reference` against `result` with fmpy's cross-check band
    (`fmpy.util.validate_signal`), up to `stop_time` (default: the end of the reference)."""
    from fmpy.util import validate_signal

    t_ref_all = np.asarray(reference["time"], dtype=float)
    stop = float(t_ref_all[-1]) if stop_time is None else float(stop_time)
    keep = t_ref_all <= stop + TIME_EPS
    t_ref = t_ref_all[keep]
    t_res = np.asarray(result["time"], dtype=float)
    checks = []
    for name in reference.dtype.names[1:]:
        if name not in result.dtype.names:
            checks.append(VariableCheck(scenario, name, 0, 0, math.nan, "missing from the result"))
            continue
        if t_res[-1] < stop - 1e-6:
            checks.append(VariableCheck(scenario, name, 0, 0, math.nan,
                                        f"the result ends at {t_res[-1]:.6g} s, before {stop:.6g} s"))
            continue
        y_ref = np.asarray(reference[name], dtype=float)[keep]
        in_range = t_res <= stop + TIME_EPS
        y = np.asarray(result[name], dtype=float)[in_range]
        _, _, _, outside = validate_signal(t=t_res[in_range], y=y, t_ref=t_ref.copy(), y_ref=y_ref)
        error = float(np.abs(np.interp(t_ref, t_res[in_range], y) - y_ref).max())
        checks.append(VariableCheck(scenario, name, int(np.sum(outside)), int(outside.size), error))
    return checks


def check_scenario(name: str, fmu: Path | None = None, stop_time: float | None = None,
                   data_dir: Path = DATA_DIR, progress: bool = True) -> list[VariableCheck]:
    """Re-simulate scenario NAME from data/NAME_in.csv (settings of NAME_ref.opt) and compare with
    data/NAME_ref.csv; also checks that the scenario's definition still gives NAME_in.csv."""
    from fmpy import read_model_description
    from fmpy.util import read_ref_opt_file

    scenario = load_scenario(name)
    files = _ref_paths(name, data_dir)
    absent = [str(p) for k, p in files.items() if k != "start" and not p.is_file()]
    if absent:
        return [VariableCheck(name, "(files)", 0, 0, math.nan,
                              f"missing {', '.join(absent)}; run python -m continuum_arm.scenario "
                              f"--write-references {name}")]
    path = ensure_fmu(scenario, fmu, progress=progress)
    opts = read_ref_opt_file(str(files["ref_opt"]))
    if not math.isclose(opts["StepSize"], OUTPUT_INTERVAL, rel_tol=1e-9):
        raise ValueError(f"{files['ref_opt']}: StepSize = {opts['StepSize']!r}, expected {OUTPUT_INTERVAL!r}")
    stop = opts["StopTime"] if stop_time is None else min(float(stop_time), opts["StopTime"])
    inputs = read_csv(files["in"])
    checks = []
    expected = input_table(scenario, _fmu_inputs(read_model_description(str(path))))
    same = (expected.dtype.names == inputs.dtype.names and expected.shape == inputs.shape
            and all(np.allclose(expected[c], inputs[c], rtol=0.0, atol=1e-12) for c in inputs.dtype.names))
    checks.append(VariableCheck(name, "(inputs)", 0, len(inputs), math.nan,
                                "" if same else f"the definition in scenarios/{name}.py no longer gives "
                                                f"{files['in'].name}"))
    start_values = {**scenario.start_values, "rtol": opts["RelTol"]}
    result = simulate(scenario, path, stop_time=stop, inputs=inputs, start_values=start_values,
                      progress=progress)
    checks += compare(result, read_csv(files["ref"]), name, stop_time=stop)
    return checks


def print_checks(checks: Sequence[VariableCheck]) -> None:
    print(f"{'scenario':<24} {'variable':<14} {'outside band':>14} {'max |error|':>12}  result")
    for c in checks:
        band = f"{c.outside}/{c.samples}" if c.samples else "-"
        error = "-" if math.isnan(c.max_error) else f"{c.max_error:.2e}"
        status = "pass" if c.passed else "FAIL" + (f": {c.note}" if c.note else "")
        print(f"{c.scenario:<24} {c.variable:<14} {band:>14} {error:>12}  {status}")


def check_scenarios(names: list[str] | None = None, fmu: Path | None = None, progress: bool = True) -> bool:
    """Check every scenario (or `names`) against its reference; prints a table; True when all pass."""
    checks: list[VariableCheck] = []
    for name in names or scenario_names():
        try:
            checks += check_scenario(name, fmu=fmu, progress=progress)
        except (ValueError, FMUSimulationError) as err:  # reported in the table, the others still run
            checks.append(VariableCheck(name, "(run)", 0, 0, math.nan, str(err).splitlines()[0]))
    print_checks(checks)
    passed = all(c.passed for c in checks)
    print(f"{sum(c.passed for c in checks)}/{len(checks)} checks passed")
    return passed


def _cli(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m continuum_arm.scenario",
                                     description="Write or check the FMI cross-check files of data/.")
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write-references", action="store_true",
                       help="re-create data/NAME_in.csv, NAME_ref.csv, NAME_ref.opt from the FMU")
    group.add_argument("--check", action="store_true", help="re-simulate and compare with data/NAME_ref.csv")
    parser.add_argument("names", nargs="*", help=f"scenarios (default: all of {', '.join(scenario_names())})")
    parser.add_argument("--fmu", type=Path, help="FMU to use (default: each scenario's, built when missing)")
    args = parser.parse_args(argv)
    if args.write_references:
        write_references(args.names or None, fmu=args.fmu)
        return 0
    return 0 if check_scenarios(args.names or None, fmu=args.fmu) else 1


if __name__ == "__main__":
    # Run through the imported module, so that the scenario files' `Scenario` is this module's class.
    from continuum_arm import scenario as _scenario

    sys.exit(_scenario._cli())
