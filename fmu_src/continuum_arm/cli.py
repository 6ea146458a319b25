"""`continuum-arm`: one entry point with subcommands.

Examples:
    continuum-arm build                       # build/ContinuumArm.fmu, the prototype at order 11
    continuum-arm build --sections 10 -o build/Arm10.fmu
    continuum-arm build --python /opt/venv/bin/python   # native hosts run the FMU in that Python
    continuum-arm build --standalone          # build/ContinuumArm-standalone.fmu, C only: no Python at run time
    continuum-arm build --standalone --platforms linux64,win64   # with binaries/win64 too (MinGW-w64)
    continuum-arm build-payload               # build/Payload.fmu, the 50 g mass on a spring for the arm's tip
    continuum-arm build-payload --m 0.1 --k 200 -o build/Payload100g.fmu
    continuum-arm build-payload --standalone  # build/Payload-standalone.fmu, C only: no Python at run time
    continuum-arm derive --order 9            # regenerate the modal tables of order 9
    continuum-arm scenario planar_bending     # a paper experiment through the FMU with fmpy
    continuum-arm check                       # re-simulate every scenario against data/*_ref.csv
    continuum-arm demo                        # the main job: planar_bending end to end
    continuum-arm bench                       # timing figures
    continuum-arm identify step_p1.csv step_p5.csv --fit Kmin,D,A[1],A[5] -o build/fitted.json
    continuum-arm build --params build/fitted.json   # the FMU of the identified arm
    continuum-arm sweep planar_bending --vary "section[3].Kmin=1500:2500" --vary "p[9]=4,6" --grid 3 -o sweep.csv
    continuum-arm reach 0.12 0.05 0.38 --section 3   # the pressures that hold tip 3 there at rest
    continuum-arm workspace --samples 200 -o results/workspace   # reachable tips: CSV and figure
    continuum-arm tracking --frequencies 0.1 --engine ecos   # tip 3 on a circle, controller and arm FMUs
"""
from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path

DEFAULT_FMU = Path("build/ContinuumArm.fmu")
DEFAULT_STANDALONE_FMU = Path("build/ContinuumArm-standalone.fmu")
DEFAULT_PAYLOAD_FMU = Path("build/Payload.fmu")
DEFAULT_STANDALONE_PAYLOAD_FMU = Path("build/Payload-standalone.fmu")
STANDALONE = "standalone, no Python at run time"


def _no_python(args: argparse.Namespace) -> None:
    if args.python:
        raise ValueError("--standalone and --python: the standalone FMU runs no Python")


def _build(args: argparse.Namespace) -> int:
    from .fmu.builder import build_fmu
    from .parameters import ArmParameters

    if args.params and args.sections:
        raise ValueError("--sections and --params: give one of them (the file sets the sections)")
    params = (ArmParameters.load_json(args.params) if args.params
              else ArmParameters.uniform(args.sections) if args.sections else ArmParameters.prototype())
    from .fmu.platforms import DEFAULT_PLATFORMS, parse_platforms

    if args.standalone:
        from .fmu.standalone import build_standalone_fmu

        _no_python(args)
        platforms = parse_platforms(args.platforms)
        path = build_standalone_fmu(args.output or DEFAULT_STANDALONE_FMU, params=params, order=args.order,
                                    platforms=platforms)
        kind = f"{STANDALONE}, {' and '.join(platforms)}"
    else:
        if args.platforms != ",".join(DEFAULT_PLATFORMS):
            raise ValueError(f"--platforms {args.platforms}: only the standalone FMU (--standalone) is built "
                             "for other platforms than linux64")
        path = build_fmu(args.output or DEFAULT_FMU, params=params, order=args.order, python=args.python)
        kind = "pythonfmu"
    print(f"built {path} ({params.n_sections} sections, order {args.order}, {kind})")
    return 0


def _build_payload(args: argparse.Namespace) -> int:
    from .fmu.builder import build_payload_fmu
    from .payload import PayloadParameters

    params = PayloadParameters(m=args.m, k=args.k, c=args.c, rest_length=args.rest_length)
    if args.standalone:
        from .fmu.standalone import build_payload_standalone_fmu

        _no_python(args)
        path = build_payload_standalone_fmu(args.output or DEFAULT_STANDALONE_PAYLOAD_FMU, payload_params=params)
        kind = STANDALONE
    else:
        path = build_payload_fmu(args.output or DEFAULT_PAYLOAD_FMU, payload_params=params, python=args.python)
        kind = "pythonfmu"
    print(f"built {path} (m = {params.m:g} kg, k = {params.k:g} N/m, c = {params.c:g} N s/m, "
          f"rest length {params.rest_length:g} m, {kind})")
    return 0


def _derive(args: argparse.Namespace) -> int:
    from . import symbolic
    from .modal import table_path

    path = table_path(args.order, Path(args.cache_dir) if args.cache_dir else None)
    symbolic.write_tables(symbolic.derive_tables(args.order, progress=True), path)
    print(f"wrote {path}")
    return 0


def _bench(args: argparse.Namespace) -> int:
    from . import bench

    bench.main(quick=args.quick)
    return 0


def _scenario(args: argparse.Namespace) -> int:
    from .scenarios import load_scenario, run_with_options

    run_with_options(load_scenario(args.name), args)
    return 0


def _check(args: argparse.Namespace) -> int:
    from .scenarios import check_scenarios

    return 0 if check_scenarios(args.names or None, fmu=args.fmu) else 1


def _identify_description() -> str:
    from . import fit_verdict as v
    from .identify import FIRST_WINDOW, JUMP_FACTORS, MAX_JUMPS, MAX_SIMULATIONS

    intro = textwrap.fill(
        f"Weighted least squares of simulated against measured section tips, fitted on windows of the recordings "
        f"that grow from {FIRST_WINDOW:g} s after each file's first input change to the whole (--whole: all at "
        f"once); after a window's local fit that leaves more misfit than the noise, up to {MAX_JUMPS} jumps (--jumps) of one parameter to "
        f"{', '.join(f'{f:g}' for f in JUMP_FACTORS)} times its estimate, taken when one lowers chi^2, each "
        f"followed by a new local fit. DATA: CSV files of data/'s layout (time, p[k]/tau[k] and "
        f"tip[i].Fx/Fy/Fz inputs, measured tip[i].x/y/z, optional q0[k]; see continuum_arm/stepdata.py). Writes "
        f"FITTED.json, FITTED.report.json, FITTED.report.txt and FITTED.tips.png.", width=100)
    return intro + f"""

The report ends with a verdict of three checks; the exit status is 0 only when all three hold, else
the sum of the bits of those that failed:
  {v.EXIT_NOT_CONVERGED}  did not converge: the optimizer's evaluation limit or the simulation budget
     (--max-simulations, default {MAX_SIMULATIONS}) stopped it, or a Gauss-Newton step of more than
     {v.OPEN_STEP_LIMIT:g} standard errors is still open
  {v.EXIT_NOT_EXPLAINED}  the model does not explain the data: s^2 or a file's RMS tip error is beyond the
     chi-square bound ({v.CHI2_CONFIDENCE:.1%}) of the assumed tip noise (--tip-sigma): a local minimum,
     something the model lacks (an unlisted force, a payload), or more noise than assumed
  {v.EXIT_NOT_DETERMINED}  the data do not determine every parameter: a rank-deficient Jacobian, a correlation
     above {v.CORRELATION_LIMIT:g}, a standard error above {v.RELATIVE_SE_LIMIT:.0%} of the value, or a parameter at its bound
  2  bad input or a failed simulation (as for every command)
When {v.EXIT_NOT_CONVERGED} or {v.EXIT_NOT_EXPLAINED} is set, the standard errors and intervals are not meaningful.
"""


def _identify(args: argparse.Namespace) -> int:
    from .batch import BatchError
    from .identify import run_identify

    options = {k: v for k, v in (("tip_sigma", args.tip_sigma), ("max_simulations", args.max_simulations),
                                 ("jumps", args.jumps)) if v is not None}  # else identify's defaults
    try:
        result = run_identify(args.data, args.fit, args.output, params_path=args.params, order=args.order,
                              scheduler=args.scheduler, max_workers=args.workers, continuation=not args.whole,
                              **options)
    except BatchError as err:  # a candidate the solver cannot integrate: say which, as for bad input
        raise ValueError(f"a simulation of the fit failed: {err}") from err
    return result.exit_code


def _sweep(args: argparse.Namespace) -> int:
    from .batch import BatchError
    from .parameters import ArmParameters
    from .scenarios import load_scenario
    from .sweep import check_table_path, parse_variation, sweep, write_table

    check_table_path(args.output)
    variations = [parse_variation(v) for v in args.vary]
    base = ArmParameters.load_json(args.params) if args.params else None
    try:
        rows = sweep(load_scenario(args.scenario), variations, grid=args.grid, random=args.random, seed=args.seed,
                     base=base, stop_time=args.stop_time, output_interval=args.output_interval, order=args.order,
                     client=args.scheduler, max_workers=args.workers)
    except BatchError as err:  # the batch itself failed (a dead worker, a lost cluster): say so, exit 2
        raise ValueError(f"the sweep's batch failed: {err}") from err
    path = write_table(rows, args.output)
    failed = sum(1 for r in rows if "error" in r)
    print(f"wrote {path} ({len(rows)} samples{f', {failed} failed' if failed else ''})")
    return 0 if not failed else 1


def _reach(args: argparse.Namespace) -> int:
    from .arm import ContinuumArm
    from .control import pressures_for
    from .parameters import ArmParameters

    params = ArmParameters.load_json(args.params) if args.params else ArmParameters.prototype()
    arm = ContinuumArm(params, order=args.order)
    result = pressures_for(arm, {args.section: (args.x, args.y, args.z)}, p_max=args.p_max)
    print("p (bar):   " + " ".join(f"{x:.4f}" for x in result.p))
    print("q (m):     " + " ".join(f"{x:.6f}" for x in result.q))
    for i, tip in enumerate(result.tips, start=1):
        print(f"tip[{i}] (m): " + " ".join(f"{x:.6f}" for x in tip))
    distance = result.distance[args.section]
    print(f"target of tip[{args.section}] {'reached' if result.reachable else 'out of reach'}: "
          f"{distance * 1e3:.4f} mm from its tip")
    return 0 if result.reachable else 1


def _workspace(args: argparse.Namespace) -> int:
    from .parameters import ArmParameters
    from .workspace import plot_workspace, sample_workspace, write_csv

    params = ArmParameters.load_json(args.params) if args.params else ArmParameters.prototype()
    sections = args.sections or None
    for i in sections or []:
        if not 1 <= i <= params.n_sections:
            raise ValueError(f"--sections {i}: expected section numbers in 1..{params.n_sections}")
    cloud = sample_workspace(params, samples=args.samples, p_max=args.p_max, seed=args.seed, order=args.order,
                             client=args.scheduler, max_workers=args.workers)
    csv_path = write_csv(cloud, args.output / "workspace.csv")
    png = plot_workspace(cloud, args.output / "workspace.png", sections)
    unsettled = int((~cloud["settled"]).sum())
    print(f"wrote {csv_path} and {png} ({args.samples} pressure sets"
          f"{f', {unsettled} not settled' if unsettled else ''})")
    return 0 if not unsettled else 1


def _add_batch_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://10.0.0.5:8786 (default: local "
                                       "worker processes)")
    p.add_argument("--workers", type=int, help="local worker processes (default: one per CPU)")
    p.add_argument("--order", type=int, default=11, help="modal order (default 11)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="continuum-arm", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("build", help="build the FMI 2.0 co-simulation FMU")
    p.add_argument("--sections", type=int, help="uniform arm of this many sections (default: the prototype)")
    p.add_argument("--order", type=int, default=11, help="modal order (default 11)")
    p.add_argument("--params", help="ArmParameters JSON file")
    p.add_argument("-o", "--output", type=Path, help=f"FMU path (default {DEFAULT_FMU}, with --standalone "
                                                     f"{DEFAULT_STANDALONE_FMU})")
    p.add_argument("--standalone", action="store_true",
                   help="the FMU in C (native/slave.c, fmi2.c): no Python at run time, any Linux x86-64 machine")
    p.add_argument("--platforms", default="linux64",
                   help="with --standalone: the binaries, a comma-separated list of linux64, win64 (win64 is "
                        "cross-compiled with MinGW-w64, Debian's gcc-mingw-w64-x86-64; default linux64)")
    p.add_argument("--python", help="the Python (a venv's bin/python selects the venv) that native FMI hosts run "
                                    "the FMU in; it needs the FMU's requirements (default: this Python, "
                                    f"{sys.executable})")
    p.set_defaults(func=_build)

    from .payload import PayloadParameters  # its defaults are the options' defaults

    payload = PayloadParameters()
    p = sub.add_parser("build-payload", help="build the payload FMU: a mass on a spring-damper for the arm's tip")
    p.add_argument("--m", type=float, default=payload.m, help=f"mass in kg (default {payload.m:g})")
    p.add_argument("--k", type=float, default=payload.k, help=f"spring stiffness in N/m (default {payload.k:g})")
    p.add_argument("--c", type=float, default=payload.c, help=f"damping in N s/m (default {payload.c:g})")
    p.add_argument("--rest-length", type=float, default=payload.rest_length,
                   help=f"unstretched spring length in m (default {payload.rest_length:g})")
    p.add_argument("-o", "--output", type=Path, help=f"FMU path (default {DEFAULT_PAYLOAD_FMU}, with --standalone "
                                                     f"{DEFAULT_STANDALONE_PAYLOAD_FMU})")
    p.add_argument("--standalone", action="store_true",
                   help="the FMU in C (native/payload_slave.c, fmi2.c): no Python at run time, any Linux x86-64 "
                        "machine")
    p.add_argument("--python", help="the Python that native FMI hosts run the FMU in (as for build)")
    p.set_defaults(func=_build_payload)

    p = sub.add_parser("derive", help="derive and cache the modal tables of an order (sympy)")
    p.add_argument("--order", type=int, default=11)
    p.add_argument("--cache-dir", help="where to write (default: the package's generated/ folder)")
    p.set_defaults(func=_derive)

    p = sub.add_parser("scenario", help="run a paper experiment (scenarios/NAME.py) through the FMU")
    p.add_argument("name", help="planar_bending, spatial_two_sections, spatial_three_sections, "
                                "random_forces or ten_sections")
    from .scenarios.runs import add_run_options  # the options a scenario file takes too

    add_run_options(p)
    p.set_defaults(func=_scenario)

    p = sub.add_parser("check", help="re-simulate scenarios and compare with data/NAME_ref.csv")
    p.add_argument("names", nargs="*", help="scenarios to check (default: all)")
    p.add_argument("--fmu", type=Path, help="FMU to use (default: each scenario's, built when missing)")
    p.set_defaults(func=_check)

    p = sub.add_parser("demo", help="the main job: planar_bending end to end, with figures")
    add_run_options(p)
    p.set_defaults(func=_scenario, name="planar_bending")

    p = sub.add_parser("bench", help="time forward_dynamics and simulation against brute force")
    p.add_argument("--quick", action="store_true", help="fewer repetitions and a shorter brute-force run")
    p.set_defaults(func=_bench)

    p = sub.add_parser("identify", help="fit arm parameters to recorded step responses (Sec. 4.3)",
                       description=_identify_description(), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data", nargs="+", help="step-response CSV files (one per actuator step, as the paper)")
    p.add_argument("--fit", required=True, help="parameters to estimate, comma-separated: per section Kmin, D, "
                                                "m, Ixx, lmax (all sections, or one: section[2].Kmin), per "
                                                "actuator A (A, or A[4]), arm-wide Kmax, mu")
    p.add_argument("--params", help="ArmParameters JSON of the other parameters and the start values "
                                    "(default: the prototype)")
    p.add_argument("--tip-sigma", type=float,
                   help="standard deviation of a measured tip coordinate, m (default: 1 mm, a two-camera system's)")
    p.add_argument("--max-simulations", type=int, help="simulation budget of the fit (default in the description)")
    p.add_argument("--jumps", type=int, help="jumps to a lower valley per window (default in the description; "
                                            "0: none)")
    p.add_argument("--whole", action="store_true", help="fit the whole recordings at once (default: a "
                                                        "continuation on windows growing from 0.5 s after each "
                                                        "file's first input change)")
    p.add_argument("-o", "--output", type=Path, required=True, help="FITTED.json, for continuum-arm build --params")
    _add_batch_options(p)
    p.set_defaults(func=_identify)

    p = sub.add_parser("sweep", help="run a scenario over a grid or random sample of parameters and inputs",
                       description="One CSV row per sample: the varied values, final tips, settling time of "
                                   "every held stretch, peak tip speed (library simulation, not the FMU).")
    p.add_argument("scenario", help="planar_bending, spatial_two_sections, spatial_three_sections, "
                                    "random_forces or ten_sections")
    p.add_argument("--vary", action="append", required=True,
                   help="NAME=LOW:HIGH or NAME=V1,V2,..., NAME an FMU parameter (section[1].Kmin, or D for all "
                        "sections, A[4], Kmax, ...) or an input with events in the scenario (p[9]); repeat for several")
    samples = p.add_mutually_exclusive_group(required=True)
    samples.add_argument("--grid", type=int, help="full grid, this many points per LOW:HIGH range")
    samples.add_argument("--random", type=int, help="this many uniform random samples")
    p.add_argument("--seed", type=int, default=0, help="seed of --random (default 0)")
    p.add_argument("--params", help="ArmParameters JSON of the arm (default: the scenario's)")
    p.add_argument("--stop-time", type=float, help="s (default: the scenario's)")
    p.add_argument("--output-interval", type=float, help="s, the sample grid of the outcomes (default: the scenario's)")
    p.add_argument("-o", "--output", type=Path, required=True, help="the table, .csv")
    _add_batch_options(p)
    p.set_defaults(func=_sweep)

    p = sub.add_parser("reach", help="inverse statics: the least pressures holding a section tip at a point",
                       description="Prints the pressures (bar), the rest pose and the tips; exit code 1 when the "
                                   "point is out of reach (then the nearest reachable one is given).")
    for axis in "xyz":
        p.add_argument(axis, type=float, help=f"target {axis} (m, task frame)")
    p.add_argument("--section", type=int, default=3, help="the section whose tip goes there (1-based, default 3)")
    p.add_argument("--params", help="ArmParameters JSON of the arm, e.g. identify's FITTED.json (default: the prototype)")
    p.add_argument("--p-max", type=float, help="highest pressure, bar (default: the FMU's p_max, 9)")
    p.add_argument("--order", type=int, default=11, help="modal order (default 11)")
    p.set_defaults(func=_reach)

    from .workspace import DEFAULT_SAMPLES

    p = sub.add_parser("workspace", help="the reachable section tips for random pressures: CSV and figure",
                       description="Random pressure sets in [0, p_max], each held from the straight pose to rest "
                                   "(library simulation). Writes OUTPUT/workspace.csv and OUTPUT/workspace.png.")
    p.add_argument("--params", help="ArmParameters JSON of the arm (default: the prototype)")
    p.add_argument("--sections", type=int, nargs="+", help="the section tips to draw (1-based, default all)")
    p.add_argument("--samples", type=int, default=DEFAULT_SAMPLES, help=f"pressure sets (default {DEFAULT_SAMPLES}, under a minute on 2 cores)")
    p.add_argument("--seed", type=int, default=0, help="seed of the pressure sets (default 0)")
    p.add_argument("--p-max", type=float, help="highest pressure, bar (default: the FMU's p_max, 9)")
    p.add_argument("-o", "--output", type=Path, default=Path("results/workspace"), help="folder (default results/workspace)")
    _add_batch_options(p)
    p.set_defaults(func=_workspace)

    from . import tracking

    p = sub.add_parser("tracking", help="closed loop: a controller FMU steers the arm FMU's tip 3 along a circle",
                       description="Builds the standalone arm and controller FMUs, runs them connected in OSP "
                                   "libcosim or Ecos at each frequency, prints the RMS and largest tracking error "
                                   "after the first lap and writes OUTPUT/tracking_<f>Hz.png; exit code 1 when a "
                                   f"run misses the {tracking.RMS_TARGET * 1e3:g} mm RMS target.")
    tracking.add_arguments(p)
    p.set_defaults(func=tracking.run_command)

    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, OSError) as err:
        print(f"continuum-arm {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
