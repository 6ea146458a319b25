"""Two-FMU systems run by co-simulation engines: the arm with the payload hanging from a section's tip.

The engines connect the FMUs themselves, no Python loop copies values between them:
OSP libcosim with `CosimExecution.connect_real_variables` (`run_system_libcosim`), Ecos with
`EcosSimulationStructure.make_real_connection` (`run_system_ecos`). One table, `connections`, lists
what is connected, for both:

    arm tip[N].x, .y, .z     ->  payload tip.x, .y, .z       (m)
    arm tip[N].vx, .vy, .vz  ->  payload tip.vx, .vy, .vz    (m/s)
    payload F.x, F.y, F.z    ->  arm tip[N].Fx, .Fy, .Fz     (N)

N is the coupled section (default: the last). Input events (`hosts.InputEvent`) set the arm's other
inputs (p[k], tau[k]) as `hosts.run_libcosim` and `hosts.run_ecos` do.

The coupling scheme: both engines are Jacobi-type fixed-step masters. At each communication point t_k
both FMUs step from t_k to t_k + h with the inputs the other FMU output at t_k (held over the step by
the arm, followed as a first-order hold of the tip's position by the payload); only then are outputs
copied to inputs. Read in their sources:

- libcosim 0.11.2 (the one libcosimpy 0.0.6 ships), src/cosim/algorithm/fixed_step_algorithm.cpp:
  `do_step` steps every simulator on a thread pool (each `slave_simulator::do_step` sets its cached
  inputs, calls fmi2DoStep and reads its outputs into a cache), waits for all, then
  `calculate_and_transfer` copies the cached outputs into the inputs' caches, which are set at the next
  step. Initialization runs (number of simulators) iterations of set inputs / get outputs / transfer in
  initialization mode, then exits initialization and transfers once more.
- Ecos (libecos, src/ecos/simulation.cpp, `simulation::step`): the fixed-step algorithm steps every
  instance (in parallel: set cached inputs, fmi2DoStep, get outputs), then every connection's
  `transferData` runs, then every instance sets its new inputs and gets its outputs again.
  Initialization: (number of instances) rounds of set / get / transfer in initialization mode, then
  exit initialization, get, transfer, set, get.

So neither engine sees an output change when an input is set between steps, and the payload FMU's
outputs are a function of its state (not of the inputs set after its step, see
`continuum_arm.fmu.payload_slave`), so that the two engines exchange the same values; they then run
the same trajectory, up to the arm solver's restarts at times that differ by rounding (Ecos adds up its
step sizes, see `continuum_arm.cosim.hosts`): a power-of-two step makes every time exact.
"""
from __future__ import annotations

import dataclasses
import os
import subprocess
import zipfile
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET
from xml.sax.saxutils import quoteattr

import numpy as np

from ..names import FORCE, VELOCITY, tip, vector
from . import hosts
from .hosts import HostError, InputEvent

__all__ = ["ARM", "PAYLOAD", "SystemRun", "connected_ecos", "connected_libcosim", "connections", "run_system_ecos",
           "run_system_ecos_cli", "run_system_libcosim", "system_structure_xml", "write_ssp"]

ARM, PAYLOAD = "arm", "payload"  # instance names in both engines


@dataclass(frozen=True)
class SystemRun:
    """Outputs of both FMUs at the communication points t_0..t_n (t_0 = 0: after initialization)."""

    host: str
    section: int                # the coupled section, 1-based
    t: np.ndarray               # (n+1,) s
    q: np.ndarray               # (n+1, 3N) m, the arm's actuator length changes
    dq: np.ndarray              # (n+1, 3N) m/s, their rates
    p_limited: np.ndarray       # (n+1, 3N) bar, the arm's rate limiter output
    tips: np.ndarray            # (n+1, N, 3) m, every section tip in the task frame
    tip_velocity: np.ndarray    # (n+1, 3) m/s, of the coupled section's tip
    mass: np.ndarray            # (n+1, 3) m, the payload's position
    mass_velocity: np.ndarray   # (n+1, 3) m/s
    force: np.ndarray           # (n+1, 3) N, the payload's force on the coupled tip
    log: str = ""


def connections(section: int) -> list[tuple[str, str, str, str]]:
    """(source instance, output, sink instance, input) of every connection, for the coupled `section`."""
    return ([(ARM, out, PAYLOAD, inp) for out, inp in zip(tip(section), vector("tip"))] +
            [(ARM, out, PAYLOAD, inp) for out, inp in zip(tip(section, VELOCITY), vector("tip", VELOCITY))] +
            [(PAYLOAD, out, ARM, inp) for out, inp in zip(vector("F"), tip(section, FORCE))])


def _causalities(fmu: str | os.PathLike) -> dict[str, str]:
    """Variable name -> causality of an FMU's modelDescription."""
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    return {sv.get("name"): sv.get("causality", "local") for sv in root.iter("ScalarVariable")}


@dataclass(frozen=True)
class _CheckedSystem:
    """A checked system: the arm's interface, the coupled section, the connections, what is recorded."""

    arm: hosts.FmuInterface     # the arm's interface, its connected inputs removed (events cannot set them)
    section: int
    links: list[tuple[str, str, str, str]]
    observed: list[tuple[str, str]]  # (instance, variable), in the order `run` splits them

    @classmethod
    def check(cls, arm_fmu, payload_fmu, section: int | None) -> _CheckedSystem:
        arm = hosts.fmu_interface(arm_fmu)
        if section is None:
            section = arm.n_sections
        if not (isinstance(section, int) and 1 <= section <= arm.n_sections):
            raise ValueError(f"section = {section!r}: expected a section of the arm, 1 ... {arm.n_sections}")
        links = connections(section)
        kinds = {ARM: _causalities(arm_fmu), PAYLOAD: _causalities(payload_fmu)}
        files = {ARM: arm_fmu, PAYLOAD: payload_fmu}
        problems = []
        for src, out, dst, inp in links:
            for instance, name, causality in ((src, out, "output"), (dst, inp, "input")):
                found = kinds[instance].get(name)
                if found != causality:
                    problems.append(f"{files[instance]}: {name} is {'missing' if found is None else 'a ' + found}, "
                                    f"expected an {causality} of the {instance} FMU (its coupling ports)")
        if problems:
            raise ValueError("the FMUs cannot be connected:\n  " + "\n  ".join(problems))
        connected = {inp for _, _, dst, inp in links if dst == ARM}
        arm = dataclasses.replace(arm, inputs={k: v for k, v in arm.inputs.items() if k not in connected})
        dq_names = [f"dq[{k + 1}]" for k in range(arm.n_dof)]
        arm_names = arm.q_names() + dq_names + arm.p_limited_names() + arm.tip_names() + tip(section, VELOCITY)
        observed = ([(ARM, name) for name in arm_names] +
                    [(PAYLOAD, name) for name in vector("mass") + vector("mass", VELOCITY) + vector("F")])
        return cls(arm, section, links, observed)

    def changes(self, events: Iterable[InputEvent], step_size: float, n: int) -> dict[int, dict[str, float]]:
        """The arm's input changes by step (`hosts.changes_by_step`); an event on an input the payload
        drives is refused, naming the connection."""
        driven = {inp: f"{src}.{out}" for src, out, dst, inp in self.links if dst == ARM}
        events = [InputEvent(*e) for e in events]
        wrong = [f"{e}: {e.input!r} is connected to the payload FMU's output {driven[e.input]}; the "
                 f"engine sets it" for e in events if e.input in driven]
        if wrong:
            raise ValueError("input events refused:\n  " + "\n  ".join(wrong))
        return hosts.changes_by_step(events, step_size, n, self.arm)

    def run(self, host: str, t: np.ndarray, rows: np.ndarray, log: str = "") -> SystemRun:
        """A SystemRun from rows (n+1, len(observed)) in the order of `observed`."""
        n, sections = self.arm.n_dof, self.arm.n_sections
        columns = np.cumsum([0, n, n, n, 3 * sections, 3, 3, 3, 3])
        q, dq, p_limited, tips, v_tip, mass, v_mass, force = (rows[:, a:b].copy()
                                                            for a, b in zip(columns[:-1], columns[1:]))
        return SystemRun(host=host, section=self.section, t=t, q=q, dq=dq, p_limited=p_limited,
                         tips=tips.reshape(t.size, sections, 3),
                         tip_velocity=v_tip, mass=mass, mass_velocity=v_mass, force=force, log=log)


# ---------------------------------------------------------------------------------------- libcosim

def run_system_libcosim(arm_fmu: str | os.PathLike, payload_fmu: str | os.PathLike, events: Iterable[InputEvent],
                        stop_time: float, step_size: float, section: int | None = None,
                        log_level: str | None = "WARNING",
                        start_values: Mapping[str, float] | None = None,
                        step_finished: Callable[[float], None] | None = None) -> SystemRun:
    """Run arm and payload in OSP libcosim, connected by `CosimExecution.connect_real_variables`.

    Input events act on the arm as in `hosts.run_libcosim` (an override manipulator); a time-series
    observer records both FMUs. `log_level` as there. `start_values` (arm variable name -> value, e.g.
    its rtol) are set as initial values before initialization; `step_finished(t)` is called after
    every step (a progress bar's hook).
    """
    system = _CheckedSystem.check(arm_fmu, payload_fmu, section)
    n, t = hosts.grid(stop_time, step_size)
    changes = system.changes(events, step_size, n)
    data = connected_libcosim({ARM: arm_fmu, PAYLOAD: payload_fmu}, system.links, system.observed, t, changes, ARM,
                              log_level, {ARM: dict(start_values or {})}, step_finished)
    return system.run("libcosim", t, data)


def connected_libcosim(fmus: Mapping[str, str | os.PathLike], links, observed, t: np.ndarray,
                       changes: Mapping[int, Mapping[str, float]], driven: str, log_level: str | None = "WARNING",
                       start_values: Mapping[str, Mapping[str, float]] | None = None,
                       step_finished: Callable[[float], None] | None = None) -> np.ndarray:
    """Run the FMUs `fmus` (instance -> file) in OSP libcosim over the grid t, connected by
    `CosimExecution.connect_real_variables` as `links` ((source, output, sink, input)) say, `changes` set
    on the instance `driven`, `start_values` (instance -> name -> value) set before initialization; the
    `observed` (instance, variable) at every communication point, (t.size, len(observed))."""
    from libcosimpy._internal import get_last_error_message

    run = hosts.LibcosimRun(float(t[1] - t[0]), log_level)
    for instance, fmu in fmus.items():
        run.add(fmu, instance)
    ex, index, vr = run.ex, run.index, run.vr
    for instance, values in (start_values or {}).items():
        for name, value in values.items():
            if name not in vr[instance] or not ex.real_initial_value(index[instance], vr[instance][name], float(value)):
                raise HostError(f"libcosim could not set the start value {name} = {value!r} of {instance}: "
                                f"{get_last_error_message() if name in vr[instance] else 'no such variable'}")
    for src, out, dst, inp in links:
        if ex.connect_real_variables(index[src], vr[src][out], index[dst], vr[dst][inp]) != 0:
            raise HostError(f"libcosim could not connect {src}.{out} to {dst}.{inp}: {get_last_error_message()}")
    run.observe(observed)
    return run.steps(t, changes, driven, step_finished)


# -------------------------------------------------------------------------------- Ecos, Python API

def run_system_ecos(arm_fmu: str | os.PathLike, payload_fmu: str | os.PathLike, events: Iterable[InputEvent],
                    stop_time: float, step_size: float, section: int | None = None) -> SystemRun:
    """Run arm and payload in Ecos (ecospy), connected by `EcosSimulationStructure.make_real_connection`.

    Input events act on the arm as in `hosts.run_ecos` (`set_real` before the step); the outputs are read
    with `get_real` after each step. Ecos ignores fmi2Discard, as there.
    """
    system = _CheckedSystem.check(arm_fmu, payload_fmu, section)
    n, t = hosts.grid(stop_time, step_size)
    changes = system.changes(events, step_size, n)
    rows = connected_ecos({ARM: arm_fmu, PAYLOAD: payload_fmu}, system.links, system.observed, step_size, n, changes,
                          ARM)
    return system.run("ecos", t, rows)


def connected_ecos(fmus: Mapping[str, str | os.PathLike], links, observed, step_size: float, n: int,
                   changes: Mapping[int, Mapping[str, float]], driven: str) -> np.ndarray:
    """Run the FMUs `fmus` (instance -> file) in Ecos for n steps, connected by
    `EcosSimulationStructure.make_real_connection` as `links` say, `changes` set on `driven`; the
    `observed` (instance, variable) after initialization and every step, (n + 1, len(observed))."""
    from ecospy import EcosSimulationStructure  # loads libecosc.so (needs TBB)

    with EcosSimulationStructure() as structure:
        for instance, fmu in fmus.items():
            structure.add_model(instance, str(Path(fmu).resolve()))
        for src, out, dst, inp in links:
            structure.make_real_connection(f"{src}::{out}", f"{dst}::{inp}")
        return hosts.ecos_rows(structure, step_size, n, changes, driven,
                               [f"{instance}::{name}" for instance, name in observed],
                               " and ".join(str(f) for f in fmus.values()))


# ------------------------------------------------------------------------ Ecos, the `ecos` program

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSP_NAME = "ArmPayload.ssp"  # the archive `ecos simulate` runs; its CSV is named after it


def system_structure_xml(system: _CheckedSystem, fmu_names: dict[str, str]) -> str:
    """SystemStructure.ssd (SSP 1.0) of the system: both FMUs from resources/, every connection."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<ssd:SystemStructureDescription xmlns:ssd="{SSD_NS}" xmlns:ssc="{SSC_NS}" name="arm_payload" '
             f'version="1.0">', '  <ssd:System name="arm_payload">', "    <ssd:Elements>"]
    for instance in (ARM, PAYLOAD):
        lines.append(f'      <ssd:Component name={quoteattr(instance)} source='
                     f'{quoteattr("resources/" + fmu_names[instance])} type="application/x-fmu-sharedlibrary">')
        lines.append("        <ssd:Connectors>")
        for src, out, dst, inp in system.links:
            if instance in (src, dst):
                name, kind = (out, "output") if instance == src else (inp, "input")
                lines.append(f"          <ssd:Connector name={quoteattr(name)} kind={quoteattr(kind)}>"
                             "<ssc:Real/></ssd:Connector>")
        lines += ["        </ssd:Connectors>", "      </ssd:Component>"]
    lines += ["    </ssd:Elements>", "    <ssd:Connections>"]
    lines += [f"      <ssd:Connection startElement={quoteattr(src)} startConnector={quoteattr(out)} "
              f"endElement={quoteattr(dst)} endConnector={quoteattr(inp)}/>" for src, out, dst, inp in system.links]
    lines += ["    </ssd:Connections>", "  </ssd:System>", "</ssd:SystemStructureDescription>"]
    return "\n".join(lines) + "\n"


def write_ssp(output: str | os.PathLike, arm_fmu: str | os.PathLike, payload_fmu: str | os.PathLike,
              section: int | None = None) -> Path:
    """An SSP archive at `output`: SystemStructure.ssd and the two FMUs in resources/."""
    system = _CheckedSystem.check(arm_fmu, payload_fmu, section)
    files = {ARM: Path(arm_fmu), PAYLOAD: Path(payload_fmu)}
    names = {ARM: f"{ARM}_{files[ARM].name}", PAYLOAD: f"{PAYLOAD}_{files[PAYLOAD].name}"}  # never the same
    output = Path(output)
    with zipfile.ZipFile(output, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", system_structure_xml(system, names))
        for instance, path in files.items():
            z.write(path, f"resources/{names[instance]}")
    return output


def run_system_ecos_cli(arm_fmu: str | os.PathLike, payload_fmu: str | os.PathLike, events: Iterable[InputEvent],
                        stop_time: float, step_size: float, workdir: str | os.PathLike, section: int | None = None,
                        timeout: float = hosts.ECOS_CLI_TIMEOUT) -> SystemRun:
    """Run `ecos simulate` (a native process) on an SSP of the system (`write_ssp`); read its CSV.

    The events act on the arm through a ScenarioConfig, as in `hosts.run_ecos_cli`; the program logs every
    variable of both FMUs, with 6 decimals. Writes the SSP, scenario.xml and the CSV into `workdir`.
    """
    system = _CheckedSystem.check(arm_fmu, payload_fmu, section)
    n, t = hosts.grid(stop_time, step_size)
    if n < hosts.ECOS_MIN_STEPS:
        raise ValueError(f"stop_time / step_size = {n}: `ecos simulate` needs at least {hosts.ECOS_MIN_STEPS} steps")
    system.changes(events, step_size, n)  # checks the events against the arm's inputs
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    ssp = write_ssp(workdir / SSP_NAME, arm_fmu, payload_fmu, system.section)
    scenario = workdir / "scenario.xml"
    scenario.write_text(hosts.scenario_config_xml(events, step_size, stop_time, instance=ARM), encoding="utf-8")
    result = workdir / f"{ssp.stem}.csv"
    result.unlink(missing_ok=True)
    # Half a step of slack on the stop time gives exactly n steps (see hosts.run_ecos_cli).
    command = [str(hosts.ecos_executable()), "simulate", "--path", str(ssp), "--stepSize", repr(step_size),
               "--stopTime", repr(float(t[-1]) + step_size / 2), "--scenarioConfig", scenario.name, "-l", "warn"]
    proc = subprocess.run(command, cwd=workdir, capture_output=True, text=True, timeout=timeout)
    log = proc.stdout + proc.stderr
    if proc.returncode != 0:
        raise HostError(f"`{' '.join(command)}` in {workdir} exited with {proc.returncode}:\n{log[-4000:]}")
    errors = [line for line in log.splitlines() if "] [error] " in line]
    if errors:
        raise HostError("`ecos simulate` logged errors:\n" + "\n".join(errors[:20]))
    if not result.is_file():
        raise HostError(f"`ecos simulate` wrote no {result.name} in {workdir}:\n{log[-4000:]}")
    names = {instance: [name for i, name in system.observed if i == instance] for instance in (ARM, PAYLOAD)}
    tables = {instance: hosts.read_ecos_csv(result, names[instance], instance) for instance in names}
    rows = np.column_stack([tables[i][:, names[i].index(name)] for i, name in system.observed])
    if rows.shape[0] != n + 1:
        raise HostError(f"{result}: {rows.shape[0]} rows, expected {n + 1} (t = 0 and {n} steps)")
    return system.run("ecos-cli", t, rows, log)
