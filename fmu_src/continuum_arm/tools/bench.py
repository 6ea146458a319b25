"""Benchmark: `continuum-arm bench [--quick] [--baseline REV]` (`make bench`) prints the speed of this
package beside that of the baseline commit, measured in the same run, as ratios.

The baseline (default BASELINE, the prototype path before the compiled pipeline: numba kernel and
scipy's LSODA with a Python call per evaluation) is taken from git into a temporary folder and measured
by the same script, `bench_measure.py`, in a subprocess; it needs numba (`pip install -e '.[bench]'`).
Also printed: the compiled kernel against the brute-force oracle, CVODE's counts with the two
Jacobians it can be given, the tips' deviation from a tight-tolerance run, and the FMUs side by side
(`bench_fmus`: the standalone FMU and the pythonfmu FMU of this checkout and of main before the C slave). The paper reports ~3 ms
per dynamics evaluation (Sec. 6.2) and about real time for 10 s of the prototype with ode15s.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ..checkout import extract_commit
from ..model import brute_force
from ..model.arm import ContinuumArm
from ..model.parameters import ArmParameters
from ..scenarios import definitions
from ..simulation.integration import DEFAULT_ATOL, DEFAULT_RTOL, simulate
from . import bench_fmus, bench_measure

BASELINE = "229cf5d"          # main before the compiled pipeline: numba kernel, LSODA through scipy
TIGHT = (1e-9, 1e-12)         # (rtol, atol) of the reference run for the tips' deviation


def baseline_figures(rev: str, quick: bool) -> dict | None:
    """bench_measure run on the package of commit `rev` (None, with the reason printed, if it cannot)."""
    with tempfile.TemporaryDirectory(prefix="continuum_arm_baseline_") as tmp:
        try:
            extract_commit(rev, ["fmu_src", "scenarios"], Path(tmp))
        except ValueError as err:
            print(f"baseline {rev}: not measured: {err}")
            return None
        env = dict(os.environ, PYTHONPATH=str(Path(tmp) / "fmu_src"))
        script = Path(bench_measure.__file__)
        run = subprocess.run([sys.executable, str(script)] + (["--quick"] if quick else []), env=env,
                             capture_output=True, text=True, cwd=tmp)
    if run.returncode != 0:
        print(f"baseline {rev}: not measured ({run.stderr.strip().splitlines()[-1] if run.stderr else 'failed'}); "
              "it needs numba: pip install -e '.[bench]'")
        return None
    return json.loads(run.stdout)


def ratio(old, new) -> str:
    return f"{old / new:8.1f}x" if old and new else f"{'-':>9}"


def growth(kernel: dict, key: str) -> str:
    """The exponent p of cost ~ N^p, a least-squares fit over N >= 5."""
    rows = [(int(k[2:]), v[key]) for k, v in kernel.items() if k.startswith("N=") and int(k[2:]) >= 5 and key in v]
    if len(rows) < 2:
        return "-"
    N, t = np.log([r[0] for r in rows]), np.log([r[1] for r in rows])
    return f"{np.polyfit(N, t, 1)[0]:.2f}"


def print_kernel(new: dict, old: dict | None) -> None:
    print("Right-hand side of Eq. 58 (forward_dynamics) and solver Jacobian, microseconds per call")
    print(f"{'arm':>10} {'n':>4} | {'kernel':>9} {'API':>9} {'baseline':>9} {'ratio':>9} | "
          f"{'Jac solver':>10} {'Jac API':>9} {'baseline':>9} {'ratio':>9}")
    for name, row in new.items():
        base = (old or {}).get(name, {})
        us = lambda x: f"{x * 1e6:9.1f}" if x else f"{'-':>9}"  # noqa: E731
        print(f"{name:>10} {row['n_dof']:4d} | {us(row['rhs_kernel'])} {us(row['rhs'])} {us(base.get('rhs'))} "
              f"{ratio(base.get('rhs'), row['rhs_kernel'])} | {row['jacobian_solver'] * 1e6:10.1f} "
              f"{us(row['jacobian'])} {us(base.get('jacobian'))} {ratio(base.get('jacobian'), row['jacobian_solver'])}")
    print(f"  growth of the cost with N (N >= 5): kernel N^{growth(new, 'rhs_kernel')}, "
          f"baseline N^{growth(old or {}, 'rhs')}")
    print("  'kernel' and 'Jac solver' are the compiled calls as CVODE makes them (forward differences);"
          " 'API' through ContinuumArm (input checks; central differences, 3x the evaluations);"
          " the baseline's Jacobian omitted dG/dq and d(C dq)/dq.")


def print_runs(title: str, new: dict, old: dict | None, stats: bool) -> None:
    print(f"\n{title}")
    print(f"{'run':>16} {'simulated':>9} | {'wall':>7} {'x real':>7} {'evals/s':>8} | {'baseline':>8} "
          f"{'x real':>7} {'evals/s':>8} | {'speed-up':>8}")
    for name, row in new.items():
        base = (old or {}).get(name)
        T = row["sim_time"]
        per_s = lambda r: f"{r['nfev'] / T:8.0f}" if "nfev" in r else f"{'-':>8}"  # noqa: E731
        left = f"{name:>16} {T:8.1f}s | {row['wall']:6.2f}s {T / row['wall']:7.1f} {per_s(row)} |"
        right = (f" {base['wall']:7.2f}s {T / base['wall']:7.2f} {per_s(base)} | {base['wall'] / row['wall']:7.1f}x"
                 if base else f" {'-':>8}")
        print(left + right)
        if stats and row.get("stats"):
            s = row["stats"]
            print(f"{'':>16} CVODE: {s['steps']} steps, {s['rhs_evaluations']} right-hand sides, {s['jacobians']} "
                  f"Jacobians, {s['newton_iterations'] / max(s['steps'], 1):.2f} Newton iterations per step, "
                  f"{s['newton_failures']} Newton failures, {s['error_test_failures']} error-test failures")


def jacobian_figures(quick: bool) -> None:
    """CVODE on planar_bending with the forward-difference Jacobian (the default) and the central one:
    if the counts agree, the cheaper Jacobian costs nothing. And the tips against a TIGHT run."""
    arm = ContinuumArm(ArmParameters.prototype(), progress=False)
    planar = definitions.load_scenario("planar_bending")
    stop = 1.0 if quick else planar.stop_time
    t = np.arange(0.0, stop + 1e-9, bench_measure.OUTPUT_INTERVAL)
    p = bench_measure.held_inputs(planar, [f"p[{k + 1}]" for k in range(9)], t)
    print(f"\nCVODE's Jacobian on planar_bending ({stop:g} s, rtol {DEFAULT_RTOL:g}, atol {DEFAULT_ATOL:g})")
    runs = {}
    for jacobian in ("forward", "central"):
        start = time.perf_counter()
        runs[jacobian] = simulate(arm, t, np.zeros(9), np.zeros(9), p=p, jacobian=jacobian)
        wall = time.perf_counter() - start
        s = runs[jacobian].stats
        print(f"{jacobian:>9}: {wall:5.2f} s, {s['steps']} steps, {s['rhs_evaluations']} right-hand sides, "
              f"{s['jacobians']} Jacobians, {s['newton_iterations']} Newton iterations, "
              f"{s['newton_failures']} Newton failures")
    tight = simulate(arm, t, np.zeros(9), np.zeros(9), p=p, rtol=TIGHT[0], atol=TIGHT[1])
    print(f"  tips at the default tolerances vs rtol {TIGHT[0]:g}, atol {TIGHT[1]:g}: "
          f"{np.abs(runs['forward'].tips - tight.tips).max():.1e} m (forward), "
          f"{np.abs(runs['central'].tips - tight.tips).max():.1e} m (central)")


def brute_force_figures() -> None:
    arm = ContinuumArm(ArmParameters.prototype(), progress=False)
    rng = np.random.default_rng(0)
    q, dq, tau = rng.uniform(0.0, 0.065, 9), rng.uniform(-0.2, 0.2, 9), rng.uniform(-20.0, 20.0, 9)
    fast = bench_measure.per_call(lambda: arm.forward_dynamics(q, dq, tau), 0.2)
    slow = bench_measure.per_call(lambda: brute_force.forward_dynamics(arm, q, dq, tau), 0.0)
    print(f"\nforward_dynamics of the prototype: {fast * 1e6:.1f} us, brute force (quadrature, complex steps) "
          f"{slow * 1e3:.0f} ms: {slow / fast:.0f}x")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="shorter timings, 1 s simulations, N <= 10")
    parser.add_argument("--baseline", default=BASELINE, help=f"the commit to compare with (default {BASELINE})")
    args = parser.parse_args(argv)
    new = json.loads(subprocess.run([sys.executable, bench_measure.__file__] + (["--quick"] if args.quick else []),
                                    capture_output=True, text=True, check=True).stdout)
    old = baseline_figures(args.baseline, args.quick)
    print(f"this checkout against {args.baseline}, measured in the same run on {os.cpu_count()} cores\n")
    print_kernel(new["kernel"], old and old["kernel"])
    print_runs("The library's simulate (CVODE; baseline LSODA), planar_bending and the passive 10-section arm",
               new["library"], old and old["library"], stats=True)
    print_runs("The FMU through fmpy (simulate_fmu in one process, second run)", new["fmu"], old and old["fmu"],
               stats=False)
    for name, row in new["fmu"].items():
        base = ((old or {}).get("fmu") or {}).get(name, {})
        before = f"; baseline {base['first_step']:.2f} s" if "first_step" in base else ""
        print(f"  {name}: first doStep done {row['first_step']:.2f} s after a fresh Python started loading "
              f"the FMU{before}")
    jacobian_figures(args.quick)
    brute_force_figures()
    print()
    bench_fmus.main(["--quick"] if args.quick else [])


if __name__ == "__main__":
    main()
