"""Runs of a scenario: simulate it through its FMU, write its result, figures and summary, and the command
line of a scenario file."""
from __future__ import annotations

import argparse
import json
import time as wallclock
from pathlib import Path
from typing import Sequence

from .analysis import analyse, arm_of, compare_with_monolithic
from .definitions import Scenario, held, load_scenario
from .figures import animate, plot_coupling, plot_snapshots, plot_tips
from .runner import fmu_inputs, ensure_fmu, input_table, run_fmu, write_csv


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
    inputs = input_table(scenario, fmu_inputs(scenario, read_model_description(str(fmu))), stop)
    started = wallclock.perf_counter()
    result = run_fmu(scenario, fmu, stop_time=stop, inputs=inputs, progress=progress)
    wall = wallclock.perf_counter() - started
    written = [write_csv(out / f"{scenario.name}.csv", result)]
    arm, params = arm_of(scenario, fmu)
    summary = {"scenario": scenario.name, "description": scenario.description, "notes": scenario.notes,
               "fmu": str(fmu), "stop_time": stop, "wall_time_s": round(wall, 2),
               "wall_per_simulated_s": round(wall / stop, 3), **analyse(scenario, result, inputs, arm)}
    comparison = None
    if scenario.payload is not None:
        comparison = compare_with_monolithic(scenario, result, inputs, arm, progress=progress)
        window = result["time"] <= comparison["bound_t"][-1] + 1e-9
        summary["coupling"] = {   # m, the payload tip: two FMUs in libcosim against one ODE
            "step": scenario.coupling_step,
            "max_deviation": float(comparison["deviation"].max()),
            "max_deviation_in_bound_window": float(comparison["deviation"][window].max()),
            "bound_window_s": float(comparison["bound_t"][-1]),
            "max_bound_in_window": float(comparison["bound"].max()),
        }
    if figures:
        written.append(plot_tips(scenario, result, inputs, out / f"{scenario.name}_tips.png"))
        if comparison is not None:
            written.append(plot_coupling(scenario, result, comparison, out / f"{scenario.name}_coupling.png"))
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
        settle = ("not settled" if seg["settling_time"] is None else
                  f"settled in {seg['settling_time']:.2f} s ({1e3 * seg['settling_band']:.1f} mm, 2 % band)")
        print(f"  inputs held {seg['start']:6.2f}-{seg['end']:6.2f} s: {settle}, "
              f"at the end max|dq| {seg['max_abs_dq_at_end']:.1e} m/s, "
              f"max|G + K q - tau| {seg['equilibrium_residual_at_end']:.1e} N, "
              + ("no static equilibrium found nearby" if seg["distance_to_equilibrium_q"] is None else
                 f"|q - q*| {seg['distance_to_equilibrium_q']:.1e} m "
                 f"(tips {seg['distance_to_equilibrium_tips']:.1e} m from the static equilibrium q*)"))


def run_scenario(name: str, fmu: Path | None = None, results_dir: Path = Path("results"),
                 stop_time: float | None = None, progress: bool = True) -> Path:
    """Run the scenario `name` (see `load_scenario`, `run`); returns the folder it wrote."""
    return run(load_scenario(name), fmu=fmu, results_dir=results_dir, stop_time=stop_time, progress=progress)


def add_run_options(parser: argparse.ArgumentParser) -> None:
    """The options of a scenario run, shared by ``continuum-arm scenario`` and the scenario files."""
    parser.add_argument("--fmu", type=Path, help="FMU to use (default: the scenario's, built when missing)")
    parser.add_argument("--results", type=Path, default=Path("results"),
                        help="output folder; the results go to its subfolder NAME/ (default %(default)s)")
    parser.add_argument("--stop-time", type=float, help="simulate this long, s (default: the scenario's horizon)")
    parser.add_argument("--hold", type=float, help="hold each step this long, s, re-timing the steps so that the "
                                                   "arm comes to rest before the next (results in NAME_held/; default: "
                                                   "the scenario's timing)")


def run_with_options(scenario: Scenario, args: argparse.Namespace) -> Path:
    """`run` with the options of `add_run_options`; says where the results are."""
    if args.hold is not None:
        scenario = held(scenario, args.hold)
    out = run(scenario, fmu=args.fmu, results_dir=args.results, stop_time=args.stop_time)
    print(f"results of {scenario.name} in {out}")
    return out


def main(scenario: Scenario, argv: Sequence[str] | None = None) -> int:
    """Command line of a scenario file: ``python -m continuum_arm.scenarios.catalog.NAME [options]`` or
    ``python my_scenario.py [options]`` (see `add_run_options`)."""
    parser = argparse.ArgumentParser(description=f"{scenario.name}: {scenario.description}")
    add_run_options(parser)
    run_with_options(scenario, parser.parse_args(argv))
    return 0
