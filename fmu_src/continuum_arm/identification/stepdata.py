"""Recorded step responses: the CSV files that `continuum-arm identify` fits (Sec. 4.3).

The paper gave each actuator a pressure step, filmed the section tips and tuned K_min and D until the
simulation matched (Sec. 4.3). One such experiment is one CSV file in the layout of the scenarios' cross-check
files (``data/NAME_in.csv``, installed as continuum_arm.scenarios.references):

- ``"time"`` (s), non-decreasing; the first row is the start of the experiment.
- inputs ``p[k]`` (bar) and/or ``tau[k]`` (N), 1-based actuator numbers, and forces at the section tips
  ``tip[i].Fx``, ``tip[i].Fy``, ``tip[i].Fz`` (N, task frame; e.g. a payload's weight), as the FMU's:
  the value of a row is held from its time to the next row's (zero-order hold); a step is two rows at
  one time, the value before and the value after. An empty input cell keeps the previous row's value
  (0 in the first row); an input without a column is 0 throughout.
- measured section tips ``tip[i].x``, ``tip[i].y``, ``tip[i].z`` (m, task frame), any subset, at any rows;
  an empty cell is "not measured at this time". Where one time has several rows, the last value counts.
- optional start pose ``q0[k]`` (m), every k = 1..3N, in the first row only; without it the arm starts
  straight (q0 = 0). The start velocity is 0.

`read_step_data` checks all of it and reports every problem at once (`StepDataError`); `check_arm`
checks a file against an arm; `write_step_data` writes one (for synthetic experiments).
"""
from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np

from .. import names
from ..cosim.hosts import held_at
from ..model.parameters import N_ACTUATORS

__all__ = ["StepData", "StepDataError", "read_step_data", "write_step_data"]

_AXIS = f"([{''.join(names.AXES)}])"
_INPUT = re.compile(r"^(p|tau)\[([1-9][0-9]*)\]$")
_TIP = re.compile(rf"^tip\[([1-9][0-9]*)\]\.{_AXIS}$")
_TIP_FORCE = re.compile(rf"^tip\[([1-9][0-9]*)\]\.{names.FORCE}{_AXIS}$")
_Q0 = re.compile(r"^q0\[([1-9][0-9]*)\]$")
_EXPECTED_COLUMNS = '"time", p[k] (bar), tau[k] (N), tip[i].Fx/.Fy/.Fz (N), tip[i].x/.y/.z (m), q0[k] (m)'


class StepDataError(ValueError):
    """A data file that cannot be used; ``problems`` holds one line per problem."""

    def __init__(self, source: str, problems: list[str]):
        self.source, self.problems = source, tuple(problems)
        super().__init__("\n  ".join([f"{source}: {len(problems)} problem(s):", *problems]))


@dataclass(frozen=True)
class StepData:
    """One recorded experiment on the sample grid `t` (the union of its row times, increasing).

    p, tau: (n_t, n_p), (n_t, n_tau) held input values from t[k] on, for the actuators `p_index`,
    `tau_index` (0-based); forces: (n_t, n_f) held tip forces of `force_index` ((section, axis),
    0-based); tips: (n_t, n_tip) measured values, NaN where not measured, of the columns `tip_index`
    ((section, axis), 0-based); q0: the start pose (3N,) or None (straight).
    """

    source: str
    t: np.ndarray
    p_index: tuple[int, ...]
    p: np.ndarray
    tau_index: tuple[int, ...]
    tau: np.ndarray
    force_index: tuple[tuple[int, int], ...]
    forces: np.ndarray
    tip_index: tuple[tuple[int, int], ...]
    tips: np.ndarray
    q0: np.ndarray | None

    @property
    def tip_names(self) -> list[str]:
        return [names.tip(i + 1)[a] for i, a in self.tip_index]

    @property
    def n_measured(self) -> int:
        """Number of measured tip coordinates (the residuals this file contributes)."""
        return int(np.isfinite(self.tips).sum())

    def check_arm(self, n_sections: int) -> None:
        """Raise StepDataError unless every column of the file exists on an arm of `n_sections`."""
        n_dof = N_ACTUATORS * n_sections
        problems = []
        for name, index in (("p", self.p_index), ("tau", self.tau_index)):
            for k in index:
                if k >= n_dof:
                    problems.append(f"column {name}[{k + 1}]: the arm has {n_dof} actuators "
                                    f"({name}[1]..{name}[{n_dof}])")
        for index, kind in ((self.tip_index, names.POSITION), (self.force_index, names.FORCE)):
            for i, a in index:
                if i >= n_sections:
                    problems.append(f"column {names.tip(i + 1, kind)[a]}: the arm has {n_sections} sections "
                                    f"(tip[1]..tip[{n_sections}])")
        if self.q0 is not None and self.q0.size != n_dof:
            problems.append(f"q0: {self.q0.size} values (q0[1]..q0[{self.q0.size}]), expected {n_dof}, one per "
                            f"actuator of the arm")
        if problems:
            raise StepDataError(self.source, problems)

    def inputs(self, n_dof: int) -> tuple[np.ndarray, np.ndarray]:
        """(tau, p) as the (n_t, n_dof) sample arrays of `simulation.simulate`."""
        tau, p = np.zeros((self.t.size, n_dof)), np.zeros((self.t.size, n_dof))
        tau[:, list(self.tau_index)] = self.tau
        p[:, list(self.p_index)] = self.p
        return tau, p

    def tip_forces(self, n_sections: int) -> np.ndarray:
        """The held forces at the section tips as the (n_t, N, 3) samples of `simulation.simulate` (N)."""
        out = np.zeros((self.t.size, n_sections, 3))
        for c, (i, a) in enumerate(self.force_index):
            out[:, i, a] = self.forces[:, c]
        return out

    def start_pose(self, n_dof: int) -> np.ndarray:
        return np.zeros(n_dof) if self.q0 is None else self.q0.copy()

    def measured_tips(self, n_sections: int) -> np.ndarray:
        """(n_t, N, 3) measured tips, NaN where not measured."""
        out = np.full((self.t.size, n_sections, 3), np.nan)
        for c, (i, a) in enumerate(self.tip_index):
            out[:, i, a] = self.tips[:, c]
        return out


def _number(text: str) -> float:
    """A cell as a float; '' is NaN (empty); raises ValueError on anything else that is not a number."""
    text = text.strip()
    return math.nan if text == "" else float(text)


def read_step_data(path: str | PathLike) -> StepData:
    """Read and check one data file (layout in the module docstring); every problem is reported at once."""
    source = str(path)
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise StepDataError(source, ["the file is empty; expected a header row with " + _EXPECTED_COLUMNS])
    header, body = [h.strip() for h in rows[0]], [r for r in rows[1:] if any(c.strip() for c in r)]
    problems: list[str] = []
    if "time" not in header:
        problems.append(f'no "time" column; the columns are {header}')
    columns: dict[str, dict] = {"p": {}, "tau": {}, "q0": {}, "F": {}}
    tip_columns: dict[tuple[int, int], int] = {}
    for c, name in enumerate(header):
        if name == "time":
            continue
        if (m := _INPUT.match(name)):
            columns[m.group(1)][int(m.group(2)) - 1] = c
        elif (m := _TIP_FORCE.match(name)):
            columns["F"][(int(m.group(1)) - 1, names.AXES.index(m.group(2)))] = c
        elif (m := _TIP.match(name)):
            tip_columns[(int(m.group(1)) - 1, names.AXES.index(m.group(2)))] = c
        elif (m := _Q0.match(name)):
            columns["q0"][int(m.group(1)) - 1] = c
        else:
            problems.append(f"column {name!r}: unknown; expected {_EXPECTED_COLUMNS}")
    if len(set(header)) != len(header):
        problems.append(f"repeated column names: {sorted({h for h in header if header.count(h) > 1})}")
    if not tip_columns:
        problems.append("no measured tip column (tip[i].x, tip[i].y or tip[i].z): nothing to fit")
    if not body:
        problems.append("no data rows")
    if problems:
        raise StepDataError(source, problems)

    values = np.full((len(body), len(header)), np.nan)
    for r, row in enumerate(body):
        line = r + 2  # 1-based file line of the row
        if len(row) != len(header):
            problems.append(f"line {line}: {len(row)} cells, expected {len(header)} (one per column)")
            continue
        for c, cell in enumerate(row):
            try:
                values[r, c] = _number(cell)
            except ValueError:
                problems.append(f"line {line}, column {header[c]!r}: {cell!r} is not a number")
            if math.isinf(values[r, c]):
                problems.append(f"line {line}, column {header[c]!r}: {cell!r}, expected a finite number")
    if problems:
        raise StepDataError(source, problems)

    time = values[:, header.index("time")]
    for r in np.flatnonzero(np.isnan(time)):
        problems.append(f"line {r + 2}: no time")
    for r in np.flatnonzero(np.diff(time) < 0):
        problems.append(f"line {r + 3}: time = {float(time[r + 1])!r} s after {float(time[r])!r} s on line {r + 2}; "
                        f"expected non-decreasing times (a step is two rows at one time)")
    q0 = None
    if columns["q0"]:
        n_q0 = max(columns["q0"]) + 1
        missing = [f"q0[{k + 1}]" for k in range(n_q0) if k not in columns["q0"]]
        if missing:
            problems.append(f"q0 columns: {missing} missing; expected q0[1]..q0[{n_q0}] (one per actuator)")
        else:
            q0 = values[0, [columns["q0"][k] for k in range(n_q0)]]
            if np.any(np.isnan(q0)):
                problems.append(f"line 2 (the first row): q0 = {q0.tolist()}, expected every q0[k] (m) there")
        later = np.argwhere(~np.isnan(values[1:, list(columns["q0"].values())]))
        if later.size:
            problems.append(f"line {later[0][0] + 3}: a q0 value; q0[k] belongs in the first row only")
    if problems:
        raise StepDataError(source, problems)

    t = np.unique(time)  # the sample grid; rows at one time collapse, the last one counts

    def held(index: dict) -> tuple[tuple, np.ndarray]:
        keys = tuple(sorted(index))
        block = values[:, [index[k] for k in keys]].reshape(len(body), len(keys))
        for r in range(len(body)):  # an empty input cell keeps the previous value (0 in the first row)
            previous = block[r - 1] if r else np.zeros(len(keys))
            block[r] = np.where(np.isnan(block[r]), previous, block[r])
        return keys, held_at(time, block, t)

    p_index, p = held(columns["p"])
    tau_index, tau = held(columns["tau"])
    force_index, forces = held(columns["F"])
    tip_index = tuple(sorted(tip_columns))
    tips = np.full((t.size, len(tip_index)), np.nan)
    for c, key in enumerate(tip_index):
        column = values[:, tip_columns[key]]
        for r in np.flatnonzero(~np.isnan(column)):
            tips[np.searchsorted(t, time[r]), c] = column[r]
    return StepData(source, t, p_index, p, tau_index, tau, force_index, forces, tip_index, tips, q0)


def write_step_data(path: str | PathLike, t_rows: np.ndarray, p_rows: np.ndarray | None,
                    tip_times: np.ndarray, tips: np.ndarray, q0: np.ndarray | None = None) -> Path:
    """Write an experiment: input rows (t_rows, p_rows (n_rows, 3N) bar; a step is two rows at one time)
    and tips (n_m, N, 3) measured at tip_times, merged into one file sorted by time (inputs left empty in
    measurement rows: they hold). Inverse of `read_step_data` for files with pressure inputs."""
    path = Path(path)
    n_sections, n_dof = tips.shape[1], tips.shape[1] * N_ACTUATORS
    header = (["time"] + [f"p[{k + 1}]" for k in range(n_dof)]
              + names.tips(n_sections)
              + ([f"q0[{k + 1}]" for k in range(n_dof)] if q0 is not None else []))
    blank_p, blank_tips = [""] * n_dof, [""] * (3 * n_sections)
    rows = [(float(t), 0, [repr(float(v)) for v in p], blank_tips) for t, p in zip(t_rows, p_rows)]
    rows += [(float(t), 1, blank_p, [repr(float(v)) for v in tip.ravel()]) for t, tip in zip(tip_times, tips)]
    rows.sort(key=lambda row: (row[0], row[1]))  # stable: the input rows of one time keep their order
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, quoting=csv.QUOTE_MINIMAL)
        f.write(",".join(f'"{h}"' for h in header) + "\n")
        for r, (t, _, p, tip) in enumerate(rows):
            extra = ([repr(float(v)) for v in q0] if r == 0 else [""] * n_dof) if q0 is not None else []
            writer.writerow([repr(t), *p, *tip, *extra])
    return path
