"""The FMI cross-check files of data/: writing them from the FMU, and re-simulating and comparing with them
(fmpy's epsilon band); the command line ``python -m continuum_arm.scenarios``."""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from .definitions import REPO_ROOT, TIME_EPS, load_scenario, scenario_names
from .runner import (FMUSimulationError, fmu_inputs, ensure_fmu, input_table, read_csv,
                     run_fmu, write_csv)

DATA_DIR = REPO_ROOT / "data"            # the FMI cross-check files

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
                     data_dir: Path = DATA_DIR, progress: bool = True) -> list[Path]:
    """(Re)create data/NAME_in.csv, NAME_ref.csv, NAME_ref.opt (and NAME_start.csv) from the FMU."""
    from fmpy import read_model_description

    written = []
    for name in names or scenario_names():
        scenario = load_scenario(name)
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
    """Re-simulate scenario NAME from data/NAME_in.csv (settings of NAME_ref.opt) and compare with
    data/NAME_ref.csv; also checks that the scenario's definition still gives NAME_in.csv."""
    from fmpy import read_model_description
    from fmpy.util import read_ref_opt_file

    scenario = load_scenario(name)
    files = _ref_paths(name, data_dir)
    absent = [str(p) for k, p in files.items() if k != "start" and not p.is_file()]
    if absent:
        return [VariableCheck(name, "(files)", 0, 0, math.nan,
                              f"missing {', '.join(absent)}; run python -m continuum_arm.scenarios "
                              f"--write-references {name}")]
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
                                "" if same else f"the definition in scenarios/{name}.py no longer gives "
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
    parser = argparse.ArgumentParser(prog="python -m continuum_arm.scenarios",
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
