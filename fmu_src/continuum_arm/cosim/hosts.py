"""Run the continuum-arm FMU in third-party FMI 2.0 co-simulation hosts, for tests and examples.

Hosts: OSP libcosim (PyPI ``libcosimpy``), Ecos (PyPI ``ecospy``: its Python API, and its ``ecos``
program, a native host process), and fmpy for reference.  Every runner takes the same description of a
run, input events on a fixed communication grid, and returns a `HostRun`: the communication points
t_0 = 0, ..., t_n = stop_time with q, p_limited and the section tips at each of them.

An event ``InputEvent(t, "p[9]", 6.0)`` sets the input from t on (zero-order hold, as the FMU holds its
inputs over a step); t must be a communication point.  `zero_order_hold` turns events into the input
samples that `continuum_arm.simulation.integration.simulate` takes, so the library and the hosts run the same inputs.

How each host is driven, and why (ecospy 0.7.2 and libcosimpy 0.0.6, measured):

- libcosim: an override manipulator sets the inputs before each step; a time-series observer records
  the outputs, initial values included.
- Ecos, Python API: `EcosSimulation.set_real` before each step.  Not `add_scenario(real_actions=...)`:
  ecospy 0.7.2 calls ``ecos_scenario_add_real_action`` without its last (tolerance) argument, so an
  action fires only when the running sum of step sizes equals its time exactly (0.05 added 10 times is
  0.49999999999999994, so an action at 0.5 never fires, and it blocks every later action).
- Ecos, ``ecos simulate``: a ScenarioConfig XML (`scenario_config_xml`).  Ecos 0.7.2 fires an action
  loaded from a file when the running time is within about 1e-9 s of the action's time (measured: 1e-9 s
  off fires, 1.5e-9 s does not; an action never reached blocks every later one), so only events on the
  grid are accepted.  It runs with the caller's environment as it is: the FMU's loader starts the
  Python the FMU was built for.  Its CSV holds values with 6 decimals (C++ ``std::to_string``), so q and the
  tips it reports are rounded to 1e-6 m.

Ecos adds up its step sizes (0.05 s ten times is 0.49999999999999994 s) and hands those times to the
FMU, whose solver then restarts at an input event a few 1e-17 s away from where the other hosts
restart it; the adaptive step sequence can differ from there on, by up to the solver's tolerance
(measured: 2.5e-7 m in the tips over the 10 s planar scenario at 0.05 s).  A step size that is a power
of two (1/32 s) makes every host's times exact and the runs identical.

Errors of a host (a failed step, a non-zero exit code) raise `HostError` with the host's message.
"""
from __future__ import annotations

import csv
import math
import os
import stat
import subprocess
import sys
import zipfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from importlib.util import find_spec
from pathlib import Path
from typing import NamedTuple
from xml.etree import ElementTree as ET
from xml.sax.saxutils import quoteattr

import numpy as np

from ..names import tips

__all__ = [
    "ECOS_CLI_INSTANCE",
    "HostError",
    "HostRun",
    "InputEvent",
    "LibcosimRun",
    "changes_by_step",
    "csv_config_xml",
    "ecos_rows",
    "ecos_executable",
    "event_steps",
    "fmu_interface",
    "grid",
    "libcosim_samples",
    "read_ecos_csv",
    "run_ecos",
    "run_ecos_cli",
    "reset_fmpy_logger",
    "run_fmpy",
    "run_libcosim",
    "scenario_config_xml",
    "held_at",
    "zero_order_hold",
]

INSTANCE = "arm"               # instance name of the FMU in libcosim and in the Ecos Python API
ECOS_CLI_INSTANCE = "instance"  # the name `ecos simulate` gives the single FMU it runs
GRID_TOL = 1e-9                # s, how far an event time may be from a communication point
NS_PER_S = 1_000_000_000       # libcosim counts time in integer nanoseconds
ECOS_MIN_STEPS = 10            # `ecos simulate` divides by numSteps // 10 in its progress report (SIGFPE)
ECOS_BINARIES = ("ecos", "proxyfmu")  # ecospy's native programs, shipped without the execute bit
ECOS_CLI_TIMEOUT = 600.0       # s; far above a run of the scenarios (seconds)
SCENARIO_NS = "http://github.com/Ecos-platform/libecos/resources/schema/ScenarioConfig"
CSV_CONFIG_NS = "http://github.com/Ecos-platform/libecos/resources/schema/CsvConfig"


class HostError(RuntimeError):
    """A host refused the FMU or failed a step; the message carries the host's own message."""


class InputEvent(NamedTuple):
    """An input step: from `time` (s, a communication point) on, the FMU input `input` (an FMI name, e.g.
    "p[9]") holds `value` (bar for p[k], N for tau[k] and tip[i].F*). The one event type of hosts,
    scenarios and sweeps; `label` is shown in the figures, e.g. "l33: 6 bar"."""

    time: float
    input: str
    value: float
    label: str = ""

    def __str__(self) -> str:
        return f"event ({self.time!r}, {self.input!r}, {self.value!r})"


@dataclass(frozen=True)
class FmuInterface:
    """What the runners need from a modelDescription.xml."""

    model_identifier: str
    n_sections: int
    inputs: dict[str, float]   # input name -> start value
    outputs: tuple[str, ...]

    @property
    def n_dof(self) -> int:
        return 3 * self.n_sections

    def q_names(self) -> list[str]:
        return [f"q[{k + 1}]" for k in range(self.n_dof)]

    def p_limited_names(self) -> list[str]:
        return [f"p_limited[{k + 1}]" for k in range(self.n_dof)]

    def tip_names(self) -> list[str]:
        return tips(self.n_sections)

    def observed(self) -> list[str]:
        return self.q_names() + self.p_limited_names() + self.tip_names()


@dataclass(frozen=True)
class HostRun:
    """Outputs at the communication points t_0..t_n of one run (t_0 = 0: the values after initialization)."""

    host: str
    t: np.ndarray          # (n+1,) s
    q: np.ndarray          # (n+1, 3N) m
    p_limited: np.ndarray  # (n+1, 3N) bar
    tips: np.ndarray       # (n+1, N, 3) m, section tips in the task frame
    log: str = ""          # what the host printed or logged, for diagnostics


def fmu_interface(fmu: str | os.PathLike) -> FmuInterface:
    """Model identifier, number of sections, inputs (with start values) and outputs of an FMU."""
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    cs = root.find("CoSimulation")
    if cs is None:
        raise ValueError(f"{fmu}: not a co-simulation FMU (no <CoSimulation> in modelDescription.xml)")
    inputs: dict[str, float] = {}
    outputs = []
    for sv in root.find("ModelVariables").findall("ScalarVariable"):
        name, causality = sv.get("name"), sv.get("causality")
        if causality == "input":
            real = sv.find("Real")
            inputs[name] = float(real.get("start", 0.0)) if real is not None else 0.0
        elif causality == "output":
            outputs.append(name)
    n_sections = sum(1 for name in outputs if name.startswith("tip[") and name.endswith("].x"))
    if n_sections == 0:
        raise ValueError(f"{fmu}: no outputs tip[i].x; not a continuum-arm FMU")
    return FmuInterface(cs.get("modelIdentifier"), n_sections, inputs, tuple(outputs))


# ------------------------------------------------------------------------------------------ inputs

def grid(stop_time: float, step_size: float) -> tuple[int, np.ndarray]:
    """(n, t) with t_k = k h, k = 0..n, n h = stop_time."""
    if not (math.isfinite(step_size) and step_size > 0):
        raise ValueError(f"step_size = {step_size!r}: expected a finite number > 0 (s)")
    if not (math.isfinite(stop_time) and stop_time > 0):
        raise ValueError(f"stop_time = {stop_time!r}: expected a finite number > 0 (s)")
    n = round(stop_time / step_size)
    if n < 1 or abs(n * step_size - stop_time) > GRID_TOL:
        raise ValueError(f"stop_time = {stop_time!r} s: expected a whole number of steps of {step_size!r} s")
    return n, np.arange(n + 1) * step_size


def event_steps(events: Iterable[InputEvent], step_size: float, n: int,
                 inputs: Mapping[str, float] | None) -> list[tuple[int, str, float]]:
    """(step index, name, value) of every event, checked: on the grid, inside the run, a known input."""
    problems, out = [], []
    for e in events:
        e = InputEvent(*e)
        k = round(e.time / step_size) if math.isfinite(e.time) else -1
        if not (0 <= k <= n - 1) or abs(k * step_size - e.time) > GRID_TOL:
            problems.append(f"{e}: time {e.time!r} s: expected a communication point "
                            f"k * {step_size!r} s with 0 <= k < {n}")
        elif inputs is not None and e.input not in inputs:
            problems.append(f"{e}: {e.input!r} is not an input of the FMU")
        elif not math.isfinite(e.value):
            problems.append(f"{e}: value {e.value!r}: expected a finite number")
        else:
            out.append((k, e.input, float(e.value)))
    if problems:
        raise ValueError("input events refused:\n  " + "\n  ".join(problems))
    return sorted(out, key=lambda x: x[0])  # stable: later events at one step win


def held_at(times: np.ndarray, values: np.ndarray, t) -> np.ndarray:
    """The zero-order hold of a table (rows `values` from their `times` on, times non-decreasing; a step
    is two rows at one time) at t: the last row with a time <= t, i.e. the value after a step at t. The
    one sampler of held inputs (recorded steps, sweeps, scenarios, benchmarks)."""
    return values[np.searchsorted(times, t, side="right") - 1]


def zero_order_hold(events: Iterable[InputEvent], names: Sequence[str], t: np.ndarray,
                    start: Mapping[str, float] | None = None) -> np.ndarray:
    """Samples (len(t), len(names)) of the inputs `names` at the grid t, each held from its event on.

    Row k is what an FMU holds over the step from t[k] (the input of `simulate(..., p=samples)`).
    """
    t = np.asarray(t, dtype=float)
    step = float(t[1] - t[0]) if t.size > 1 else 1.0
    values = np.array([float((start or {}).get(name, 0.0)) for name in names])
    column = {name: j for j, name in enumerate(names)}
    out = np.empty((t.size, len(names)))
    changes = event_steps(events, step, t.size, None)
    i = 0
    for k in range(t.size):
        while i < len(changes) and changes[i][0] == k:
            _, name, value = changes[i]
            if name in column:
                values[column[name]] = value
            i += 1
        out[k] = values
    return out


def changes_by_step(events, step_size, n, iface) -> dict[int, dict[str, float]]:
    by_step: dict[int, dict[str, float]] = {}
    for k, name, value in event_steps(events, step_size, n, iface.inputs):
        by_step.setdefault(k, {})[name] = value
    return by_step


def _run(host: str, iface: FmuInterface, t: np.ndarray, rows: np.ndarray, log: str = "") -> HostRun:
    """A HostRun from rows (n+1, len(iface.observed())) in the order of `FmuInterface.observed`."""
    n = iface.n_dof
    return HostRun(host=host, t=t, q=rows[:, :n].copy(), p_limited=rows[:, n:2 * n].copy(),
                   tips=rows[:, 2 * n:].reshape(t.size, iface.n_sections, 3).copy(), log=log)


# ------------------------------------------------------------------------------------------- fmpy

_FMPY_LOGGER = []   # the one logger thunk of reset_fmpy_logger, alive as long as the process


def reset_fmpy_logger() -> None:
    """Point fmpy's logger proxy back at fmpy's own printer. fmpy (0.3.x) keeps one global target for it:
    the ctypes thunk of the last logger given to `simulate_fmu(logger=...)` or `instantiate_fmu`, which
    dies with that call; an FMU on fmpy's default callbacks that logs later would call it and crash the
    process (docs/reliability.md, "Known issues"). Call it after a run with a logger of one's own."""
    from ctypes import byref

    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, printLogMessage
    from fmpy.logging import addLoggerProxy

    if not _FMPY_LOGGER:
        _FMPY_LOGGER.append(fmi2CallbackLoggerTYPE(printLogMessage))
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = _FMPY_LOGGER[0]
    addLoggerProxy(byref(callbacks))


def run_fmpy(fmu: str | os.PathLike, events: Iterable[InputEvent], stop_time: float,
             step_size: float) -> HostRun:
    """Run in fmpy's `simulate_fmu`, the inputs given as a table with a repeated time row per event."""
    from fmpy import simulate_fmu

    iface = fmu_interface(fmu)
    n, t = grid(stop_time, step_size)
    changes = changes_by_step(events, step_size, n, iface)
    names = list(iface.inputs)
    current = dict(iface.inputs)
    rows = []
    for k in sorted(changes):
        if k > 0:
            rows.append((t[k], *(current[x] for x in names)))  # the value before the event
        current.update(changes[k])
        rows.append((t[k], *(current[x] for x in names)))
    rows.append((t[-1], *(current[x] for x in names)))
    table = np.array(rows, dtype=[("time", np.float64)] + [(x, np.float64) for x in names])
    logs: list[str] = []
    try:
        result = simulate_fmu(str(fmu), start_time=0.0, stop_time=float(t[-1]),
                              output_interval=step_size, input=table, output=iface.observed(),
                              logger=lambda *args: logs.append(args[-1].decode(errors="replace")
                                                               if isinstance(args[-1], bytes) else str(args[-1])))
    finally:
        reset_fmpy_logger()
    if result.shape[0] != n + 1 or not np.allclose(result["time"], t, rtol=0, atol=GRID_TOL * (n + 1)):
        raise HostError(f"fmpy stopped at t = {result['time'][-1]!r} s of {t[-1]!r} s "
                        f"({result.shape[0]} of {n + 1} rows):\n" + "\n".join(logs))
    data = np.column_stack([result[x] for x in iface.observed()])
    return _run("fmpy", iface, t, data, "\n".join(logs))


# ---------------------------------------------------------------------------------------- libcosim

def run_libcosim(fmu: str | os.PathLike, events: Iterable[InputEvent], stop_time: float,
                 step_size: float, log_level: str | None = "WARNING") -> HostRun:
    """Run in OSP libcosim (libcosimpy): an override manipulator sets the inputs before each step.

    `log_level` (a `CosimLogLevel` name) sets libcosim's process-wide log level (its default prints
    every FMI Library debug line); None leaves it as it is.
    """
    iface = fmu_interface(fmu)
    n, t = grid(stop_time, step_size)
    run = LibcosimRun(step_size, log_level)
    changes = changes_by_step(events, step_size, n, iface)
    run.add(fmu, INSTANCE)
    run.observe((INSTANCE, name) for name in iface.observed())
    return _run("libcosim", iface, t, run.steps(t, changes, INSTANCE))


class LibcosimRun:
    """One OSP libcosim execution at a fixed step: FMUs added by instance name, an override manipulator
    that sets inputs, a time-series observer that records outputs (`run_libcosim`, and the two-FMU
    systems of `continuum_arm.cosim.system`). `ex`, `index` and `vr` (instance -> name -> value reference)
    are there for what else a caller sets up (connections, start values)."""

    def __init__(self, step_size: float, log_level: str | None = "WARNING"):
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimManipulator import CosimManipulator
        from libcosimpy.CosimObserver import CosimObserver

        h_ns = round(step_size * NS_PER_S)
        if abs(h_ns - step_size * NS_PER_S) > 1e-3:
            raise ValueError(f"step_size = {step_size!r} s: libcosim needs a whole number of nanoseconds")
        if log_level is not None:
            log_output_level(CosimLogLevel[log_level])
        self.ex = CosimExecution.from_step_size(step_size=h_ns)
        self.manipulator = CosimManipulator.create_override()
        self.ex.add_manipulator(manipulator=self.manipulator)
        self.series = CosimObserver.create_time_series()
        self.ex.add_observer(observer=self.series)
        self.index: dict[str, int] = {}
        self.vr: dict[str, dict[str, int]] = {}
        self.observed: list[tuple[str, str]] = []

    def add(self, fmu: str | os.PathLike, instance: str) -> None:
        from libcosimpy._internal import get_last_error_message
        from libcosimpy.CosimSlave import CosimLocalSlave

        index = self.ex.add_local_slave(local_slave=CosimLocalSlave(fmu_path=str(Path(fmu).resolve()),
                                                                    instance_name=instance))
        if index < 0:
            raise HostError(f"libcosim could not load {fmu}: {get_last_error_message()}")
        self.index[instance] = index
        self.vr[instance] = {v.name.decode(): v.reference for v in self.ex.slave_variables(index)}

    def observe(self, pairs: Iterable[tuple[str, str]]) -> None:
        """Record these (instance, variable) at every communication point, in this order."""
        from libcosimpy.CosimEnums import CosimVariableType

        self.observed = list(pairs)
        for instance, name in self.observed:
            self.series.start_time_series(self.index[instance], self.vr[instance][name], CosimVariableType.REAL)

    def steps(self, t: np.ndarray, changes: Mapping[int, Mapping[str, float]], instance: str,
              step_finished: Callable[[float], None] | None = None, collect: bool = True) -> np.ndarray | None:
        """Step over the grid t (n + 1 points), `changes` (step -> input -> value) set on `instance` before
        its step; the observed values at every point, (n + 1, len(observed)), or None with `collect` False
        (the observer records them all the same: a benchmark's run). `step_finished(t)` after every step
        (a progress bar's hook)."""
        from libcosimpy._internal import get_last_error_message

        n, index, vr = t.size - 1, self.index[instance], self.vr[instance]
        due = sorted(k for k in changes if k < n)
        k = 0
        while k < n:
            if k in changes:  # overrides act from the next step on (the first step initializes first)
                names = list(changes[k])
                self.manipulator.slave_real_values(index, [vr[x] for x in names], [changes[k][x] for x in names])
            # without a per-step hook, the steps up to the next change in one call (libcosim steps them alike)
            count = 1 if step_finished is not None else next((j for j in due if j > k), n) - k
            if not self.ex.step(count):
                raise HostError(f"libcosim: a step from t = {t[k]!r} s to {t[k + count]!r} s failed: "
                                f"{get_last_error_message()}")
            k += count
            if step_finished is not None:
                step_finished(float(t[k]))
        if not collect:
            return None
        return np.column_stack([libcosim_samples(self.series, self.index[i], self.vr[i][name], n)
                                for i, name in self.observed])


def libcosim_samples(series, index: int, reference: int, n: int) -> np.ndarray:
    """Samples of steps 0..n from a time-series observer.

    libcosimpy 0.0.6 trims a reply by counting the step numbers equal to 0, which drops one sample
    whenever step 0 is in it; asking again from the first missing step collects every sample.
    """
    found: dict[int, float] = {}
    start = 0
    while start <= n:
        _, steps, values = series.time_series_real_samples(index, reference, from_step=start,
                                                           sample_count=n + 1 - start)
        new = {s: v for s, v in zip(steps, values) if start <= s <= n and s not in found}
        if not new:
            break
        found.update(new)
        start = max(found) + 1
    missing = [s for s in range(n + 1) if s not in found]
    if missing:
        raise HostError(f"libcosim recorded no sample for steps {missing[:5]}... of variable {reference}")
    return np.array([found[s] for s in range(n + 1)])


# -------------------------------------------------------------------------------- Ecos, Python API

def run_ecos(fmu: str | os.PathLike, events: Iterable[InputEvent], stop_time: float,
             step_size: float) -> HostRun:
    """Run in Ecos through ecospy in this process: `set_real` before each step, `get_real` after it.

    Ecos ignores fmi2Discard (the run goes on with frozen outputs), so a run whose state stops moving
    while inputs change is not reported as an error here; compare against another host.
    """
    from ecospy import EcosSimulationStructure

    iface = fmu_interface(fmu)
    n, t = grid(stop_time, step_size)
    changes = changes_by_step(events, step_size, n, iface)
    with EcosSimulationStructure() as structure:
        structure.add_model(INSTANCE, str(Path(fmu).resolve()))
        rows = ecos_rows(structure, step_size, n, changes, INSTANCE,
                         [f"{INSTANCE}::{name}" for name in iface.observed()], str(fmu))
    return _run("ecos", iface, t, rows)


def ecos_rows(structure, step_size: float, n: int, changes: Mapping[int, Mapping[str, float]], instance: str,
              observed: Sequence[str], what: str) -> np.ndarray:
    """Run an `EcosSimulationStructure` for n steps: `changes` (step -> input name -> value) set on
    `instance` before each step, the `observed` variables ("instance::name") read after initialization
    and after every step; rows (n+1, len(observed)). `what` names the FMUs in an error."""
    from ecospy import EcosLib, EcosSimulation

    rows = np.empty((n + 1, len(observed)))
    with EcosSimulation(structure=structure, step_size=step_size) as sim:
        if not sim.init():
            raise HostError(f"Ecos could not initialize {what}: {EcosLib.get_last_error()}")
        rows[0] = [sim.get_real(x) for x in observed]
        for k in range(n):
            for name, value in changes.get(k, {}).items():
                sim.set_real(f"{instance}::{name}", value)
            sim.step()
            rows[k + 1] = [sim.get_real(x) for x in observed]
        sim.terminate()
    return rows


# ------------------------------------------------------------------------ Ecos, the `ecos` program

def _ecospy_dir() -> Path:
    """ecospy's package folder, found without importing it (the import loads libecosc.so)."""
    spec = find_spec("ecospy")
    if spec is None or not spec.submodule_search_locations:
        raise HostError(f"ecospy is not installed in {sys.prefix} (pip install ecospy==0.7.2)")
    return Path(list(spec.submodule_search_locations)[0])


def ecos_executable() -> Path:
    """The `ecos` program shipped in ecospy, with the execute bit set on ecospy's native programs.

    The ecospy 0.7.2 wheel installs them without it, in ``site-packages/ecospy/binaries/`` and in
    ``<prefix>/Scripts/``.
    """
    folders = [_ecospy_dir() / "binaries", Path(sys.prefix) / "Scripts"]
    for folder in folders:
        for name in ECOS_BINARIES:
            path = folder / name
            if path.is_file() and not os.access(path, os.X_OK):
                try:
                    path.chmod(path.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
                except OSError as err:
                    raise HostError(f"{path} is not executable and chmod failed ({err}); run chmod +x on it") \
                        from err
    program = folders[0] / "ecos"
    if not program.is_file():
        raise HostError(f"{program} is missing from the ecospy installation")
    return program


def scenario_config_xml(events: Iterable[InputEvent], step_size: float, stop_time: float,
                        instance: str = ECOS_CLI_INSTANCE, name: str = "inputs") -> str:
    """An Ecos ScenarioConfig (``ecos simulate --scenarioConfig``) that applies the events."""
    n, t = grid(stop_time, step_size)
    by_step: dict[int, list[tuple[str, float]]] = {}
    for k, var, value in event_steps(events, step_size, n, None):
        by_step.setdefault(k, []).append((var, value))
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<ecos:Scenario xmlns:ecos="{SCENARIO_NS}" name={quoteattr(name)}>']
    for k in sorted(by_step):
        lines.append(f'  <ecos:action t="{float(t[k])!r}">')
        for var, value in dict(by_step[k]).items():
            lines.append(f'    <ecos:variable id={quoteattr(f"{instance}::{var}")}>'
                         f'<ecos:real value="{value!r}"/></ecos:variable>')
        lines.append("  </ecos:action>")
    lines.append("</ecos:Scenario>")
    return "\n".join(lines) + "\n"


def csv_config_xml(variables: Iterable[str], instance: str = ECOS_CLI_INSTANCE) -> str:
    """An Ecos CsvConfig (``ecos simulate --csvConfig``) that logs only `variables`."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', f'<ecos:CsvConfig xmlns:ecos="{CSV_CONFIG_NS}">',
             "  <ecos:components>", f"    <ecos:component name={quoteattr(instance)}>"]
    lines += [f"      <ecos:variable name={quoteattr(v)}/>" for v in variables]
    lines += ["    </ecos:component>", "  </ecos:components>", "</ecos:CsvConfig>"]
    return "\n".join(lines) + "\n"


def run_ecos_cli(fmu: str | os.PathLike, events: Iterable[InputEvent], stop_time: float, step_size: float,
                 workdir: str | os.PathLike, timeout: float = ECOS_CLI_TIMEOUT,
                 env: Mapping[str, str] | None = None) -> HostRun:
    """Run `ecos simulate` (a native process) on the FMU with the events as a ScenarioConfig; read its CSV.

    Writes ``scenario.xml``, ``csv.xml`` and the program's CSV (named after the FMU's file) into `workdir`.
    `env` (default: this process's environment, nothing added) is the program's environment.  The
    program needs at least 10 steps.
    """
    iface = fmu_interface(fmu)
    n, t = grid(stop_time, step_size)
    if n < ECOS_MIN_STEPS:
        raise ValueError(f"stop_time / step_size = {n}: `ecos simulate` needs at least {ECOS_MIN_STEPS} steps "
                         f"(it divides by numSteps // 10 and dies of SIGFPE)")
    changes_by_step(events, step_size, n, iface)  # checks the events against the FMU's inputs
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    scenario = workdir / "scenario.xml"
    scenario.write_text(scenario_config_xml(events, step_size, stop_time), encoding="utf-8")
    csv_config = workdir / "csv.xml"
    csv_config.write_text(csv_config_xml(iface.observed()), encoding="utf-8")
    result = workdir / f"{Path(fmu).stem}.csv"  # ecos names its CSV after the file it simulates
    result.unlink(missing_ok=True)
    # ecos steps while time + stepSize <= stopTime on a running sum of step sizes, which can fall short
    # of n steps by one; half a step of slack gives exactly n.
    command = [str(ecos_executable()), "simulate", "--path", str(Path(fmu).resolve()),
               "--stepSize", repr(step_size), "--stopTime", repr(float(t[-1]) + step_size / 2),
               "--scenarioConfig", scenario.name, "--csvConfig", csv_config.name, "-l", "warn"]
    proc = subprocess.run(command, cwd=workdir, env=dict(env) if env is not None else None,
                          capture_output=True, text=True, timeout=timeout)
    log = proc.stdout + proc.stderr
    if proc.returncode != 0:
        raise HostError(f"`{' '.join(command)}` in {workdir} exited with {proc.returncode}:\n{log[-4000:]}")
    if not result.is_file():
        raise HostError(f"`ecos simulate` wrote no {result.name} in {workdir}:\n{log[-4000:]}")
    errors = [line for line in log.splitlines() if "] [error] " in line]
    if errors:  # a failed FMI call that `ecos` logged fails the run, whatever its exit code
        raise HostError("`ecos simulate` logged errors:\n" + "\n".join(errors[:20]))
    rows = read_ecos_csv(result, iface.observed())
    if rows.shape[0] != n + 1:
        raise HostError(f"{result}: {rows.shape[0]} rows, expected {n + 1} (t = 0 and {n} steps)")
    return _run("ecos-cli", iface, t, rows, log)


def read_ecos_csv(path: Path, names: Sequence[str], instance: str = ECOS_CLI_INSTANCE) -> np.ndarray:
    """The columns ``<instance>::<name>[REAL]`` of an Ecos CSV, in the order of `names`."""
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.reader(f, skipinitialspace=True)
        header = next(reader)
        data = [row for row in reader if row]
    column = {h: j for j, h in enumerate(header)}
    wanted = [f"{instance}::{name}[REAL]" for name in names]
    missing = [w for w in wanted if w not in column]
    if missing:
        raise HostError(f"{path}: no column {missing[0]} (and {len(missing) - 1} more); header: {header[:6]}...")
    return np.array([[float(row[column[w]]) for w in wanted] for row in data])
