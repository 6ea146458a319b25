"""Parameter and input sweeps over a scenario: `continuum-arm sweep`, one table of outcomes.

A sweep runs a scenario (`continuum_arm.scenarios.load_scenario`, the paper's experiments of Sec. 4.4, 5.4-5.6) with the
library's `simulation.simulate` (not the FMU) for every sample of some varied quantities:

- arm parameters by their FMU names (`tunable`: ``section[1].Kmin``, ``D``, ``A[4]``, ``Kmax`` ...; a
  bare name sets every section or actuator to the same value), or
- scenario inputs ``p[k]`` / ``tau[k]``: the value of every event of that input.

The scenario's start values (FMU names: ``q0[k]``, ``rtol``, ``atol``, parameters) apply as in its FMU
runs, the varied values on top. Samples are a full grid (``--grid N`` points per range, or the listed
values) or a uniform random sample (``--random N --seed S``). The simulations run through
`batch.run_many`, locally or on a Dask cluster.
Each row of the table: the sample number, the varied values, the final section tips, the settling time of
every held stretch of the inputs (`scenarios.analysis.analyse`: every tip within 2 % of its travel of the
static equilibrium; empty when it has not settled), the peak tip speed and, when the simulation failed,
its error (then the outcomes are empty).
"""
from __future__ import annotations

import csv
import dataclasses
import itertools
import json
import re
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from ..cosim.hosts import held_at
from ..model.parameters import ArmParameters
from ..names import tip
from ..scenarios.definitions import TIME_EPS, Scenario
from ..simulation import batch
from . import tunable

__all__ = ["Variation", "SweepJob", "check_table_path", "parse_variation", "samples", "sweep", "write_table"]

_INPUT = re.compile(r"^(p|tau)\[([1-9][0-9]*)\]$")


@dataclass(frozen=True)
class Variation:
    """One varied quantity: a range (low, high) or explicit values."""

    name: str
    low: float | None = None
    high: float | None = None
    values: tuple[float, ...] = ()

    @property
    def is_input(self) -> bool:
        return bool(_INPUT.match(self.name))


def parse_variation(text: str) -> Variation:
    """``NAME=LOW:HIGH`` (a range) or ``NAME=V1,V2,...`` (values), e.g. ``section[1].Kmin=1500:2500``, ``p[9]=3,6``."""
    expected = "expected NAME=LOW:HIGH or NAME=V1,V2,... (e.g. section[1].Kmin=1500:2500 or p[9]=3,4.5,6)"
    name, sep, spec = text.partition("=")
    if not sep or not name.strip() or not spec.strip():
        raise ValueError(f"--vary {text!r}: {expected}")
    try:
        if ":" in spec:
            low, high = (float(x) for x in spec.split(":"))
            if not (np.isfinite(low) and np.isfinite(high) and low <= high):
                raise ValueError
            return Variation(name.strip(), low=low, high=high)
        values = tuple(float(x) for x in spec.split(","))
        if not all(np.isfinite(values)):
            raise ValueError
        return Variation(name.strip(), values=values)
    except ValueError:
        raise ValueError(f"--vary {text!r}: {expected}, finite numbers with LOW <= HIGH") from None


def samples(variations: list[Variation], grid: int | None = None, random: int | None = None,
            seed: int = 0) -> list[dict[str, float]]:
    """The samples as dicts name -> value: the full grid (`grid` points per range, listed values as they
    are) or `random` uniform draws (a range uniformly, a list by uniform choice), reproducible from `seed`."""
    if (grid is None) == (random is None):
        raise ValueError(f"grid = {grid!r}, random = {random!r}: give exactly one of them (--grid N or --random N)")
    count = grid if grid is not None else random
    if not (isinstance(count, int) and count >= 1):
        raise ValueError(f"{'grid' if grid is not None else 'random'} = {count!r}: expected an integer >= 1")
    names = [v.name for v in variations]
    if len(set(names)) != len(names):
        raise ValueError(f"--vary: {names}: each name once")
    if grid is not None:
        axes = [v.values or tuple(np.linspace(v.low, v.high, grid)) for v in variations]
        return [dict(zip(names, map(float, point))) for point in itertools.product(*axes)]
    rng = np.random.default_rng(seed)
    draws = {v.name: (rng.choice(v.values, size=random) if v.values else rng.uniform(v.low, v.high, size=random))
             for v in variations}
    return [{n: float(draws[n][k]) for n in names} for k in range(random)]


def _scenario_with(scenario: Scenario, inputs: dict[str, float], stop_time: float) -> Scenario:
    """The scenario cut at `stop_time`, every event of each input in `inputs` given its value."""
    events = tuple(e._replace(value=inputs.get(e.input, e.value))
                   for e in scenario.events if e.time < stop_time - TIME_EPS)
    snapshots = tuple(t for t in scenario.snapshots if t <= stop_time)
    return dataclasses.replace(scenario, events=events, stop_time=stop_time, snapshots=snapshots)


def _start_settings(scenario: Scenario, params: ArmParameters) -> dict[str, Any]:
    """The FMU settings (q0, rtol, atol ...) of the scenario's start values on the arm `params`."""
    from ..fmu import variables as fmu_vars

    n = params.n_sections
    template = fmu_vars.default_settings(params)
    values = {**fmu_vars.start_values(template, n), **scenario.start_values}
    return fmu_vars.settings_from_values(values, template, n)


@dataclass(frozen=True)
class SweepJob:
    """One sample of a sweep: simulate the scenario on the arm and reduce the result to one table row."""

    sample: int
    values: tuple[tuple[str, float], ...]   # the varied names and values, in column order
    params_json: str
    scenario: Scenario
    output_interval: float
    order: int = 11

    def __repr__(self) -> str:
        return f"SweepJob(sample {self.sample}: {dict(self.values)})"

    def __call__(self) -> dict[str, Any]:
        from ..scenarios import analysis
        from ..scenarios.runner import input_table
        from ..simulation.integration import IntegrationError, simulate

        arm = batch.cached_arm(self.params_json, self.order)
        scenario, params = self.scenario, arm.params
        n, n_dof = params.n_sections, params.n_dof
        row: dict[str, Any] = {"sample": self.sample, **dict(self.values)}
        names = [f"tau[{k + 1}]" for k in range(n_dof)] + [f"p[{k + 1}]" for k in range(n_dof)]
        inputs = input_table(scenario, names)
        table = np.stack([inputs[name] for name in names], axis=1)
        frames = np.arange(0.0, scenario.stop_time, self.output_interval)
        t = np.union1d(np.union1d(frames, inputs["time"]), [scenario.stop_time])
        held = held_at(inputs["time"], table, t)
        settings = _start_settings(scenario, params)
        try:
            result = simulate(arm, t, settings["q0"], settings["dq0"], tau=held[:, :n_dof], p=held[:, n_dof:],
                              rtol=settings["rtol"], atol=settings["atol"])
        except IntegrationError as err:
            return {**row, "error": str(err)}
        for i in range(n):
            for a, name in enumerate(tip(i + 1)):
                row[name] = float(result.tips[-1, i, a])
        record = _as_fmu_result(result, n, n_dof)
        summary = analysis.analyse(scenario, record, inputs, arm)
        for k, segment in enumerate(summary["segments"]):
            row[f"settling_time[{k + 1}]"] = segment["settling_time"]
        velocity = np.array([arm.tip_velocities(q, dq) for q, dq in zip(result.q, result.dq)])   # J_i(q) dq
        row["peak_tip_speed"] = float(np.linalg.norm(velocity, axis=2).max())
        return row


def _as_fmu_result(result, n: int, n_dof: int) -> np.ndarray:
    """A simulation result as the structured array of the FMU's outputs that `analysis` reads."""
    from ..scenarios.runner import structured

    columns = {"time": result.t}
    for i in range(n):
        for a, name in enumerate(tip(i + 1)):
            columns[name] = result.tips[:, i, a]
    for name, values in (("q", result.q), ("dq", result.dq), ("p_limited", result.p_limited)):
        for k in range(n_dof):
            columns[f"{name}[{k + 1}]"] = values[:, k]
    return structured(columns)


def sweep(scenario: Scenario, variations: list[Variation], grid: int | None = None, random: int | None = None,
          seed: int = 0, base: ArmParameters | None = None, stop_time: float | None = None,
          output_interval: float | None = None, order: int = 11, client: Any = None,
          max_workers: int | None = None, progress: bool = True) -> list[dict[str, Any]]:
    """The rows of the sweep (module docstring), one per sample, in sample order."""
    if scenario.payload is not None:
        raise ValueError(f"scenario {scenario.name!r} couples a payload FMU to the arm; a sweep simulates the arm "
                         f"alone (the library's simulate), not a two-FMU system")
    base = scenario.params() if base is None else base
    if base.n_sections != scenario.n_sections:
        raise ValueError(f"base parameters: {base.n_sections} sections, scenario {scenario.name!r} needs "
                         f"{scenario.n_sections}")
    base = ArmParameters.from_dict(_start_settings(scenario, base)["arm"])  # the scenario's parameter values
    stop = scenario.stop_time if stop_time is None else float(stop_time)
    if not (np.isfinite(stop) and stop > 0.0):
        raise ValueError(f"stop_time = {stop_time!r}: expected a finite number of seconds > 0")
    interval = scenario.output_interval if output_interval is None else float(output_interval)
    if not (np.isfinite(interval) and interval > 0.0):
        raise ValueError(f"output_interval = {output_interval!r}: expected a finite number of seconds > 0")
    event_inputs = sorted({e.input for e in scenario.events})
    for v in variations:
        if v.is_input and v.name not in event_inputs:
            raise ValueError(f"--vary {v.name}: scenario {scenario.name!r} has no event on {v.name}; its inputs "
                             f"with events are {', '.join(event_inputs) or 'none'}")
        if not v.is_input:
            tunable.expand(v.name, base)  # an unknown name or index raises here, naming it
    jobs = []
    for k, sample in enumerate(samples(variations, grid, random, seed)):
        inputs = {n: x for n, x in sample.items() if _INPUT.match(n)}
        names = {n: x for n, x in sample.items() if not _INPUT.match(n)}
        params = tunable.with_values(base, {full: x for n, x in names.items() for full in tunable.expand(n, base)})
        jobs.append(SweepJob(k, tuple(sample.items()), json.dumps(params.to_dict()),
                             _scenario_with(scenario, inputs, stop), interval, order))
    return batch.run_many(jobs, client, max_workers, progress=progress, desc=f"sweep {scenario.name}")


def check_table_path(path: str | PathLike) -> Path:
    """The table's path; raises ValueError unless it is a .csv file (check it before a long sweep)."""
    path = Path(path)
    if path.suffix.lower() != ".csv":
        raise ValueError(f"output {path}: expected a .csv file (the table is written as CSV)")
    return path


def write_table(rows: list[dict[str, Any]], path: str | PathLike) -> Path:
    """The rows as CSV: the union of their columns in first-seen order, empty cells for None/missing."""
    path = check_table_path(path)
    columns: list[str] = []
    for row in rows:
        columns += [c for c in row if c not in columns and c != "error"]
    columns.append("error")
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for row in rows:
            writer.writerow(["" if row.get(c) is None else (repr(row[c]) if isinstance(row[c], float) else row[c])
                             for c in columns])
    return path
