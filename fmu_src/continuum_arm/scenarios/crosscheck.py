"""The FMI cross-check files of the scenarios (data/ of the repository, installed with the package): re-simulating and
comparing with them (fmpy's epsilon band), re-creating them from the FMU in a source checkout, and the
command line ``python -m continuum_arm.scenarios``."""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from ..checkout import require_checkout
from . import references
from .definitions import TIME_EPS, load_scenario, scenario_names
from .runner import (FMUSimulationError, fmu_inputs, ensure_fmu, input_table, read_csv,
                     run_fmu, write_csv)

DATA_DIR = Path(references.__file__).parent   # the FMI cross-check files (data/ of the repository)

REF_RTOL = 1e-6               # relative tolerance of the FMU's solver for the references (its default)


def _ref_paths(name: str, data_dir: Path) -> dict[str, Path]:
    return {"in": data_dir / f"{name}_in.csv", "ref": data_dir / f"{name}_ref.csv",
            "ref_opt": data_dir / f"{name}_ref.opt", "start": data_dir / f"{name}_start.csv"}


def write_opt(path: Path, start: float, stop: float, step: float, rtol: float) -> Path:
    """A _ref.opt file (FMI cross-check rules)."""
    path.write_text(f"StartTime, {start!r}\nStopTime, {stop!r}\nStepSize, {step!r}\nRelTol, {rtol!r}\n",
                    encoding="utf-8")
    return path


def write_references(names: Sequence[str] | None = None, fmu: Path | None = None,
                     data_dir: Path | None = None, progress: bool = True) -> list[Path]:
    """(Re)create NAME_in.csv, NAME_ref.csv, NAME_ref.opt (and NAME_start.csv) from the FMU in `data_dir`;
    default: DATA_DIR, tracked in a source checkout, which it says it rewrites (refused elsewhere: an
    installed package is no place to write to)."""
    from fmpy import read_model_description

    scenarios = [load_scenario(name) for name in names or scenario_names()]
    if data_dir is None:
        require_checkout(f"re-creating the tracked references ({DATA_DIR}; --data-dir DIR writes elsewhere)")
        data_dir = DATA_DIR
        if progress:
            print(f"rewriting the tracked references of the checkout in {data_dir} (git diff shows the changes)")
    data_dir = Path(data_dir)
    written = []
    for scenario in scenarios:
        name = scenario.name
        path = ensure_fmu(scenario, fmu, progress=progress)
        files = _ref_paths(name, data_dir)
        data_dir.mkdir(parents=True, exist_ok=True)
        inputs = input_table(scenario, fmu_inputs(scenario, read_model_description(str(path))))
        start_values = {**scenario.start_values, "rtol": REF_RTOL}
        result = run_fmu(scenario, path, inputs=inputs, start_values=start_values, progress=progress)
        missing = [v for v in scenario.reference if v not in result.dtype.names]
        if missing:
            raise ValueError(f"scenario {name!r}: reference variables {missing} are not outputs of {path}")
        written.append(write_csv(files["in"], inputs))
        written.append(write_csv(files["ref"], result[["time", *scenario.reference]]))
        written.append(write_opt(files["ref_opt"], 0.0, scenario.stop_time, scenario.output_interval, REF_RTOL))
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
    """Re-simulate scenario NAME from NAME_in.csv (settings of NAME_ref.opt) and compare with
    NAME_ref.csv of `data_dir`; also checks that the scenario's definition still gives NAME_in.csv."""
    from fmpy import read_model_description
    from fmpy.util import read_ref_opt_file

    scenario = load_scenario(name)
    files = _ref_paths(name, data_dir)
    absent = [str(p) for k, p in files.items() if k != "start" and not p.is_file()]
    if absent:
        return [VariableCheck(name, "(files)", 0, 0, math.nan,
                              f"missing {', '.join(absent)}; in a source checkout, python -m "
                              f"continuum_arm.scenarios --write-references {name} creates them")]
    path = ensure_fmu(scenario, fmu, progress=progress)
    opts = read_ref_opt_file(str(files["ref_opt"]))
    if not math.isclose(opts["StepSize"], scenario.output_interval, rel_tol=1e-9):
        raise ValueError(f"{files['ref_opt']}: StepSize = {opts['StepSize']!r}, expected the scenario's output "
                         f"interval {scenario.output_interval!r}")
    stop = opts["StopTime"] if stop_time is None else min(float(stop_time), opts["StopTime"])
    inputs = read_csv(files["in"])
    checks = []
    expected = input_table(scenario, fmu_inputs(scenario, read_model_description(str(path))))
    same = (expected.dtype.names == inputs.dtype.names and expected.shape == inputs.shape
            and all(np.allclose(expected[c], inputs[c], rtol=0.0, atol=1e-12) for c in inputs.dtype.names))
    checks.append(VariableCheck(name, "(inputs)", 0, len(inputs), math.nan,
                                "" if same else f"the definition of scenario {name} no longer gives "
                                                f"{files['in'].name}"))
    start_values = {**scenario.start_values, "rtol": opts["RelTol"]}
    result = run_fmu(scenario, path, stop_time=stop, inputs=inputs, start_values=start_values,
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


def check_scenarios(names: list[str] | None = None, fmu: Path | None = None, progress: bool = True,
                    data_dir: Path = DATA_DIR) -> bool:
    """Check every scenario (or `names`) against its reference; prints a table; True when all pass."""
    checks: list[VariableCheck] = []
    for name in names or scenario_names():
        try:
            checks += check_scenario(name, fmu=fmu, data_dir=data_dir, progress=progress)
        except (ValueError, FMUSimulationError) as err:  # reported in the table, the others still run
            checks.append(VariableCheck(name, "(run)", 0, 0, math.nan, str(err).splitlines()[0]))
    print_checks(checks)
    passed = all(c.passed for c in checks)
    print(f"{sum(c.passed for c in checks)}/{len(checks)} checks passed")
    return passed


def references_cli(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m continuum_arm.scenarios",
                                     description="Check the scenarios against their FMI cross-check files "
                                                 f"({DATA_DIR}), or re-create those files (developers, "
                                                 "in a source checkout).")
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write-references", action="store_true",
                       help="re-create NAME_in.csv, NAME_ref.csv, NAME_ref.opt from the FMU: the tracked files of the "
                            "source checkout (refused elsewhere), or in --data-dir")
    group.add_argument("--check", action="store_true", help="re-simulate and compare with NAME_ref.csv")
    parser.add_argument("names", nargs="*", help=f"scenarios (default: all of {', '.join(scenario_names())})")
    parser.add_argument("--fmu", type=Path, help="FMU to use (default: each scenario's, built when missing)")
    parser.add_argument("--data-dir", type=Path,
                        help=f"the cross-check files' folder (default: the package's, {DATA_DIR})")
    args = parser.parse_args(argv)
    try:
        if args.write_references:
            write_references(args.names or None, fmu=args.fmu, data_dir=args.data_dir)
            return 0
        return 0 if check_scenarios(args.names or None, fmu=args.fmu, data_dir=args.data_dir or DATA_DIR) else 1
    except ValueError as err:
        print(f"{parser.prog}: error: {err}", file=sys.stderr)
        return 2
