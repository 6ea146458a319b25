"""`continuum-arm`: one entry point with subcommands (`continuum-arm COMMAND --help` for each).

Everything is written relative to the working directory: FMUs to build/, results to results/.

Examples:
    continuum-arm demo                        # the main job: planar_bending end to end, with figures
    continuum-arm build                       # build/ContinuumArm.fmu, the prototype at order 11
    continuum-arm build --sections 10         # build/ContinuumArm10.fmu, ten uniform sections
    continuum-arm build --python /opt/venv/bin/python   # native hosts run the FMU in that Python
    continuum-arm build --standalone          # build/ContinuumArm-standalone.fmu, C only: no Python at run time
    continuum-arm build --standalone --platforms linux64,win64   # with binaries/win64 too (MinGW-w64)
    continuum-arm params --write my_arm.json  # the prototype's parameters as JSON, to edit
    continuum-arm build --params my_arm.json  # build/ContinuumArm-my_arm.fmu, that arm's FMU
    continuum-arm build-payload               # build/Payload.fmu, the 50 g mass on a spring for the arm's tip
    continuum-arm build-payload --m 0.1 --k 200 -o build/Payload100g.fmu
    continuum-arm derive --order 9            # derive the modal tables of order 9 into the user cache
    continuum-arm scenario planar_bending     # a paper experiment through the FMU with fmpy
    continuum-arm check                       # re-simulate every scenario against its cross-check files
    continuum-arm identify step_p1.csv step_p5.csv --fit Kmin,D,A[1],A[5] -o build/fitted.json
    continuum-arm identify-demo               # identify on synthetic recordings of a hidden arm
    continuum-arm sweep planar_bending --vary "section[3].Kmin=1500:2500" --vary "p[9]=4,6" --grid 3 -o sweep.csv
    continuum-arm soak                        # an hour simulated and 1000 load/free cycles of the FMU
    continuum-arm reach 0.12 0.05 0.38 --section 3   # the pressures that hold tip 3 there at rest
    continuum-arm workspace --samples 200 -o results/workspace   # reachable tips: CSV and figure
    continuum-arm tracking --frequencies 0.1 --engine ecos   # tip 3 on a circle, controller and arm FMUs
    continuum-arm bench                       # timing figures (developers: against an older commit)
"""
from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path

from .names import AXES
from .tables.cache import DEFAULT_ORDER   # the modal order of the shipped tables and of every default FMU

BUILD_DIR = Path("build")
DEFAULT_FMU = BUILD_DIR / "ContinuumArm.fmu"   # the prototype's, which the scenarios run
DEFAULT_PAYLOAD_FMU = BUILD_DIR / "Payload.fmu"
STANDALONE = "standalone, no Python at run time"
STANDALONE_SUFFIX = "-standalone"


def _no_python(args: argparse.Namespace) -> None:
    if args.python:
        raise ValueError("--standalone and --python: the standalone FMU runs no Python")


def _arm_parameters(args: argparse.Namespace):
    """The ArmParameters of --params or --sections (default: the prototype)."""
    from .model.parameters import ArmParameters

    if args.params and args.sections:
        raise ValueError("--sections and --params: give one of them (the file sets the sections)")
    if args.params:
        return ArmParameters.load_json(args.params)
    return ArmParameters.uniform(args.sections) if args.sections else ArmParameters.prototype()


def default_arm_fmu(params: str | None, sections: int | None, order: int, standalone: bool) -> Path:
    """The FMU path `build` writes without -o: build/ContinuumArm.fmu for the prototype at the default
    order only (the FMU the scenarios run), a name of its own for any other arm or order, so that
    no build of another arm replaces the scenarios' FMU: ContinuumArm<n>.fmu for --sections n (the
    scenarios' name for that arm), ContinuumArm-<stem>.fmu for --params <stem>.json, -order<k> for
    another order, -standalone for the standalone FMU."""
    name = "ContinuumArm" + (str(sections) if sections else "")
    if params:
        name += f"-{Path(params).stem}"
    if order != DEFAULT_ORDER:
        name += f"-order{order}"
    return BUILD_DIR / f"{name}{STANDALONE_SUFFIX if standalone else ''}.fmu"


def _warn_if_scenario_fmu(path: Path, args: argparse.Namespace) -> None:
    """Say so loudly when -o names the scenarios' FMU but builds another arm or order into it."""
    if Path(path).resolve() == DEFAULT_FMU.resolve() and (args.params or args.sections
                                                          or args.order != DEFAULT_ORDER):
        print(f"warning: {path} is the FMU the scenarios run (continuum-arm scenario, check, demo); they will "
              f"now run this arm, not the prototype at order {DEFAULT_ORDER}, until it is rebuilt "
              f"(continuum-arm build)", file=sys.stderr)


def _build(args: argparse.Namespace) -> int:
    from .fmu.builder import build_fmu
    from .fmu.platforms import DEFAULT_PLATFORMS, parse_platforms

    params = _arm_parameters(args)
    output = args.output or default_arm_fmu(args.params, args.sections, args.order, args.standalone)
    if args.standalone:
        from .fmu.standalone import build_standalone_fmu

        _no_python(args)
        platforms = parse_platforms(args.platforms)
        path = build_standalone_fmu(output, params=params, order=args.order, platforms=platforms)
        kind = f"{STANDALONE}, {' and '.join(platforms)}"
    else:
        if args.platforms != ",".join(DEFAULT_PLATFORMS):
            raise ValueError(f"--platforms {args.platforms}: only the standalone FMU (--standalone) is built "
                             "for other platforms than linux64")
        _warn_if_scenario_fmu(output, args)
        path = build_fmu(output, params=params, order=args.order, python=args.python)
        kind = "pythonfmu"
    print(f"built {path} ({params.n_sections} sections, order {args.order}, {kind})")
    return 0


def _params(args: argparse.Namespace) -> int:
    params = _arm_parameters(args)
    if args.write is None:
        import json

        print(json.dumps(params.to_dict(), indent=2, allow_nan=False))
        return 0
    params.save_json(args.write)
    print(f"wrote {args.write} ({params.n_sections} sections); edit it, then: continuum-arm build --params "
          f"{args.write}")
    return 0


def _build_payload(args: argparse.Namespace) -> int:
    from .fmu.builder import build_payload_fmu
    from .model.payload import PayloadParameters

    params = PayloadParameters(m=args.m, k=args.k, c=args.c, rest_length=args.rest_length)
    if args.standalone:
        from .fmu.standalone import build_payload_standalone_fmu

        _no_python(args)
        output = args.output or DEFAULT_PAYLOAD_FMU.with_stem(DEFAULT_PAYLOAD_FMU.stem + STANDALONE_SUFFIX)
        path = build_payload_standalone_fmu(output, payload_params=params)
        kind = STANDALONE
    else:
        path = build_payload_fmu(args.output or DEFAULT_PAYLOAD_FMU, payload_params=params, python=args.python)
        kind = "pythonfmu"
    print(f"built {path} (m = {params.m:g} kg, k = {params.k:g} N/m, c = {params.c:g} N s/m, "
          f"rest length {params.rest_length:g} m, {kind})")
    return 0


def _derive(args: argparse.Namespace) -> int:
    from .tables import symbolic
    from .tables.cache import table_path

    path = table_path(args.order, args.cache_dir)
    symbolic.write_tables(symbolic.derive_tables(args.order, progress=True), path)
    print(f"wrote {path}")
    return 0


def _bench(args: argparse.Namespace) -> int:
    from .tools import bench

    bench.main((["--quick"] if args.quick else []) + ["--baseline", args.baseline])
    return 0


def _scenario(args: argparse.Namespace) -> int:
    from .scenarios import load_scenario, run_with_options

    run_with_options(load_scenario(args.name), args)
    return 0


def _check(args: argparse.Namespace) -> int:
    from .scenarios import check_scenarios

    return 0 if check_scenarios(args.names or None, fmu=args.fmu) else 1


def _identify_description() -> str:
    from .identification import fit_verdict as v
    from .identification.identify import FIRST_WINDOW, JUMP_FACTORS, MAX_JUMPS, MAX_SIMULATIONS

    intro = textwrap.fill(
        f"Weighted least squares of simulated against measured section tips, fitted on windows of the recordings "
        f"that grow from {FIRST_WINDOW:g} s after each file's first input change to the whole (--whole: all at "
        f"once); after a window's local fit that leaves more misfit than the noise, up to {MAX_JUMPS} jumps (--jumps) of one parameter to "
        f"{', '.join(f'{f:g}' for f in JUMP_FACTORS)} times its estimate, taken when one lowers chi^2, each "
        f"followed by a new local fit. DATA: CSV files in the layout of the scenarios' cross-check inputs "
        f"(time, p[k]/tau[k] and tip[i].Fx/Fy/Fz inputs, measured tip[i].x/y/z, optional q0[k]; see "
        f"continuum_arm/identification/stepdata.py; continuum-arm identify-demo writes such files). Writes "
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
    from .identification.identify import run_identify
    from .simulation.batch import BatchError

    try:
        result = run_identify(args.data, args.fit, args.output, params_path=args.params, order=args.order,
                              scheduler=args.scheduler, max_workers=args.workers, continuation=not args.whole,
                              tip_sigma=args.tip_sigma, max_simulations=args.max_simulations, jumps=args.jumps)
    except BatchError as err:  # a candidate the solver cannot integrate: say which, as for bad input
        raise ValueError(f"a simulation of the fit failed: {err}") from err
    return result.exit_code


def _identify_demo(args: argparse.Namespace) -> int:
    from .tools import identify_demo

    return identify_demo.run(args)


def _sweep(args: argparse.Namespace) -> int:
    from .identification.sweep import check_table_path, parse_variation, sweep, write_table
    from .model.parameters import ArmParameters
    from .scenarios import load_scenario
    from .simulation.batch import BatchError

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


def _soak(args: argparse.Namespace) -> int:
    from .tools import soak

    return soak.run(args)


def _scenario_list() -> str:
    from .scenarios import scenario_names

    return ", ".join(scenario_names())


def _add_order(p: argparse.ArgumentParser) -> None:
    p.add_argument("--order", type=int, default=DEFAULT_ORDER,
                   help="modal order of the Taylor series of the kinematics (Sec. 3.1; default %(default)s, the "
                        "shipped tables; another order is derived once and cached, see derive)")


def _add_arm_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sections", type=int, help="a uniform arm of this many sections, each the prototype's distal "
                                                "section (default: the paper's three-section prototype)")
    p.add_argument("--params", metavar="FILE", help="ArmParameters JSON file of the arm (default: the prototype); "
                                    "continuum-arm params --write FILE writes one to edit, identify -o another")


def _reach(args: argparse.Namespace) -> int:
    from .control.design import pressures_for
    from .model.arm import ContinuumArm
    from .model.parameters import ArmParameters

    params = ArmParameters.load_json(args.params) if args.params else ArmParameters.prototype()
    arm = ContinuumArm(params, order=args.order)
    result = pressures_for(arm, {args.section: (args.x, args.y, args.z)}, p_max=args.p_max)
    print("p (bar):   " + " ".join(f"{x:.4f}" for x in result.p))
    print("q (m):     " + " ".join(f"{x:.6f}" for x in result.q))
    for i, tip in enumerate(result.tips, start=1):
        print(f"tip[{i}] (m): " + " ".join(f"{x:.6f}" for x in tip))
    distance = result.distance[args.section]
    if result.reachable:
        print(f"target of tip[{args.section}] reached: {distance * 1e3:.4f} mm from its tip")
    else:
        print(f"target of tip[{args.section}] missed: {distance * 1e3:.4f} mm from its tip, the nearest rest pose "
              f"the search found from straight (out of reach, or a rest pose the search did not find)")
    return 0 if result.reachable else 1


def _workspace(args: argparse.Namespace) -> int:
    from .control.workspace import plot_workspace, sample_workspace, write_csv
    from .model.parameters import ArmParameters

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
    _add_order(p)


def _command(sub, name: str, summary: str, func, description: str | None = None, **kwargs) -> argparse.ArgumentParser:
    """A subcommand: `summary` is its line in ``continuum-arm --help``, `description` (default the
    summary) heads its own --help."""
    p = sub.add_parser(name, help=summary, description=description or summary[0].upper() + summary[1:] + ".",
                       **kwargs)
    p.set_defaults(func=func)
    return p


def build_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand (their options, help texts and defaults)."""
    from .fmu.platforms import DEFAULT_PLATFORMS, PLATFORMS
    from .model.payload import PayloadParameters
    from .scenarios.runs import add_run_options  # the options a scenario file takes too

    parser = argparse.ArgumentParser(prog="continuum-arm", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    scenarios = _scenario_list()

    p = _command(sub, "demo", "the main job: planar_bending end to end through the FMU, with figures and a GIF",
                 _scenario, description="Run the scenario planar_bending (Sec. 5.4) through the prototype's "
                                        f"FMU ({DEFAULT_FMU}, built when missing) and write its result, figures "
                                        "and an animation to results/planar_bending/.")
    add_run_options(p)
    p.set_defaults(name="planar_bending")

    p = _command(sub, "build", "build the arm's FMI 2.0 co-simulation FMU", _build,
                 description=f"Build the arm's FMI 2.0 co-simulation FMU. Without -o, the prototype at order "
                             f"{DEFAULT_ORDER} goes to {DEFAULT_FMU}, the FMU the scenarios run; any other arm or "
                             f"order to a name of its own in {BUILD_DIR}/ (e.g. {default_arm_fmu('my_arm.json', None, 9, False)}), "
                             "so that it does not replace the scenarios' FMU.")
    _add_arm_options(p)
    _add_order(p)
    p.add_argument("-o", "--output", type=Path, help=f"FMU path (default: {DEFAULT_FMU} for the prototype at order "
                                                     f"{DEFAULT_ORDER}, else a name of its own, see above)")
    p.add_argument("--standalone", action="store_true",
                   help="the FMU in C (kernel/slave.c, fmi2.c): no Python at run time, any Linux x86-64 machine; "
                        f"its default name ends in {STANDALONE_SUFFIX}")
    p.add_argument("--platforms", default=",".join(DEFAULT_PLATFORMS),
                   help=f"with --standalone: the binaries, a comma-separated list of {', '.join(PLATFORMS)} (win64 "
                        "is cross-compiled with MinGW-w64, Debian's gcc-mingw-w64-x86-64; default %(default)s)")
    p.add_argument("--python", help="the Python (a venv's bin/python selects the venv) that native FMI hosts run "
                                    "the FMU in; it needs the FMU's requirements (default: this Python, "
                                    f"{sys.executable})")

    p = _command(sub, "params", "write the arm parameters as JSON, to edit for build --params", _params,
                 description="The ArmParameters of the prototype (or of --sections, --params) as JSON: every "
                             "section's geometry, mass, stiffness law and damping and the actuators' areas, in SI "
                             "units. Edit the file and build its FMU with continuum-arm build --params FILE. "
                             "From Python: ArmParameters.save_json(path) and ArmParameters.load_json(path).")
    _add_arm_options(p)
    p.add_argument("--write", type=Path, metavar="FILE", help="write the JSON to FILE (default: print it)")

    payload = PayloadParameters()  # its defaults are the options' defaults
    p = _command(sub, "build-payload", "build the payload FMU: a mass on a spring-damper for the arm's tip",
                 _build_payload)
    p.add_argument("--m", type=float, default=payload.m, help="mass, kg (default %(default)s)")
    p.add_argument("--k", type=float, default=payload.k, help="spring stiffness, N/m (default %(default)s)")
    p.add_argument("--c", type=float, default=payload.c, help="damping, N s/m (default %(default)s)")
    p.add_argument("--rest-length", type=float, default=payload.rest_length,
                   help="unstretched spring length, m (default %(default)s)")
    p.add_argument("-o", "--output", type=Path, help=f"FMU path (default {DEFAULT_PAYLOAD_FMU}, with --standalone "
                                                     f"{DEFAULT_PAYLOAD_FMU.with_stem('Payload' + STANDALONE_SUFFIX)})")
    p.add_argument("--standalone", action="store_true",
                   help="the FMU in C (kernel/payload_slave.c, fmi2.c): no Python at run time, any Linux x86-64 "
                        "machine")
    p.add_argument("--python", help="the Python that native FMI hosts run the FMU in (as for build; default: this "
                                    "Python)")

    from .tables.cache import user_cache_dir

    p = _command(sub, "derive", "derive and cache the modal tables of an order (sympy)", _derive,
                 description=f"Derive the modal tables of an order with sympy (the tables of order {DEFAULT_ORDER} "
                             "ship with the package; any other order is derived on first use, which this does "
                             "ahead of time).")
    p.add_argument("--order", type=int, default=DEFAULT_ORDER, help="modal order (default %(default)s)")
    p.add_argument("--cache-dir", type=Path, help="where to write the table (default: $CONTINUUM_ARM_CACHE or the "
                                                  f"user cache, here {user_cache_dir()})")

    p = _command(sub, "scenario", "run a scenario (a paper experiment) through its FMU with fmpy", _scenario,
                 description=f"Run a scenario through its FMU with fmpy (the FMU in {BUILD_DIR}/ built when missing) "
                             "and write its result CSV, figures and summary to results/NAME/.")
    p.add_argument("name", help=f"the scenario: {scenarios}; or the path of a file NAME.py of one's own defining "
                                "SCENARIO (a continuum_arm.scenarios.Scenario)")
    add_run_options(p)

    p = _command(sub, "check", "re-simulate scenarios and compare with their FMI cross-check files", _check,
                 description="Re-simulate scenarios through their FMUs from the cross-check inputs shipped with the "
                             "package (NAME_in.csv) and compare with NAME_ref.csv in fmpy's cross-check band; "
                             "exit status 1 when a check fails.")
    p.add_argument("names", nargs="*", help=f"scenarios to check (default: all: {scenarios})")
    p.add_argument("--fmu", type=Path, help="FMU to use (default: each scenario's, built when missing)")

    from .identification.identify import MAX_JUMPS, MAX_SIMULATIONS, TIP_SIGMA

    p = _command(sub, "identify", "fit arm parameters to recorded step responses (Sec. 4.3)", _identify,
                 description=_identify_description(), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data", nargs="+", help="step-response CSV files (one per actuator step, as the paper)")
    p.add_argument("--fit", required=True, help="parameters to estimate, comma-separated: per section Kmin, D, "
                                                "m, Ixx, lmax (all sections, or one: section[2].Kmin), per "
                                                "actuator A (A, or A[4]), arm-wide Kmax, mu")
    p.add_argument("--params", metavar="FILE", help="ArmParameters JSON of the other parameters and the start values "
                                    "(default: the prototype; continuum-arm params --write FILE writes one)")
    p.add_argument("--tip-sigma", type=float, default=TIP_SIGMA,
                   help="standard deviation of a measured tip coordinate, m (default %(default)s, a two-camera "
                        "system's)")
    p.add_argument("--max-simulations", type=int, default=MAX_SIMULATIONS,
                   help="simulation budget of the fit (default %(default)s)")
    p.add_argument("--jumps", type=int, default=MAX_JUMPS,
                   help="jumps to a lower valley per window (default %(default)s; 0: none)")
    p.add_argument("--whole", action="store_true", help="fit the whole recordings at once (default: a "
                                                        "continuation on growing windows, see above)")
    p.add_argument("-o", "--output", type=Path, required=True, help="FITTED.json, for continuum-arm build --params")
    _add_batch_options(p)

    from .tools import identify_demo

    p = _command(sub, "identify-demo", "identify on synthetic step responses of a hidden arm, against the truth",
                 _identify_demo, description=identify_demo.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    identify_demo.add_arguments(p)

    p = _command(sub, "sweep", "run a scenario over a grid or random sample of parameters and inputs", _sweep,
                 description="One CSV row per sample: the varied values, final tips, settling time of "
                             "every held stretch, peak tip speed (library simulation, not the FMU).")
    p.add_argument("scenario", help=f"the scenario: {scenarios}; or the path of a file NAME.py defining SCENARIO")
    p.add_argument("--vary", action="append", required=True,
                   help="NAME=LOW:HIGH or NAME=V1,V2,..., NAME an FMU parameter (section[1].Kmin, or D for all "
                        "sections, A[4], Kmax, ...) or an input with events in the scenario (p[9]); repeat for several")
    samples = p.add_mutually_exclusive_group(required=True)
    samples.add_argument("--grid", type=int, help="full grid, this many points per LOW:HIGH range (one of --grid, "
                                                  "--random is required: no default)")
    samples.add_argument("--random", type=int, help="this many uniform random samples (instead of --grid; no "
                                                    "default)")
    p.add_argument("--seed", type=int, default=0, help="seed of --random (default %(default)s)")
    p.add_argument("--params", metavar="FILE", help="ArmParameters JSON of the arm (default: the scenario's)")
    p.add_argument("--stop-time", type=float, help="s (default: the scenario's)")
    p.add_argument("--output-interval", type=float, help="s, the sample grid of the outcomes (default: the scenario's)")
    p.add_argument("-o", "--output", type=Path, required=True, help="the table, .csv")
    _add_batch_options(p)

    from .tools import soak

    p = _command(sub, "soak", "soak and churn the FMU in one process: hours simulated, load/free cycles, memory",
                 _soak, description=soak.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    soak.add_arguments(p)
    p.set_defaults(exit_without_finalizing=True)  # it ran FMUs in this process

    from .tools import bench

    p = _command(sub, "bench", "timing figures as ratios against a baseline commit measured in the same run",
                 _bench, description=bench.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="fewer repetitions and shorter runs")
    p.add_argument("--baseline", default=bench.BASELINE, help="the commit to compare with, taken from git (a "
                                                              "source checkout only; default %(default)s)")
    p = _command(sub, "reach", "inverse statics: the least pressures holding a section tip at a point", _reach,
                 description="Prints the pressures (bar), the rest pose and the tips; exit code 1 when the target "
                             "is missed (out of reach, or not found by the search: then the nearest rest pose "
                             "found is given, and its distance).")
    for axis in AXES:
        p.add_argument(axis, type=float, help=f"target {axis} (m, task frame)")
    p.add_argument("--section", type=int, default=3, help="the section whose tip goes there (1-based, default %(default)s)")
    p.add_argument("--params", metavar="FILE", help="ArmParameters JSON of the arm, e.g. identify's FITTED.json "
                                                    "(default: the prototype)")
    p.add_argument("--p-max", type=float, help="highest pressure, bar (default: the FMU's p_max, 9)")
    _add_order(p)

    from .control.workspace import DEFAULT_SAMPLES

    p = _command(sub, "workspace", "the reachable section tips for random pressures: CSV and figure", _workspace,
                 description="Random pressure sets in [0, p_max], each held from the straight pose to rest (library "
                             "simulation). Writes OUTPUT/workspace.csv and OUTPUT/workspace.png.")
    p.add_argument("--params", metavar="FILE", help="ArmParameters JSON of the arm (default: the prototype)")
    p.add_argument("--sections", type=int, nargs="+", help="the section tips to draw (1-based, default all)")
    p.add_argument("--samples", type=int, default=DEFAULT_SAMPLES, help="pressure sets (default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="seed of the pressure sets (default %(default)s)")
    p.add_argument("--p-max", type=float, help="highest pressure, bar (default: the FMU's p_max, 9)")
    p.add_argument("-o", "--output", type=Path, default=Path("results/workspace"), help="folder (default %(default)s)")
    _add_batch_options(p)

    from .control import tracking

    p = _command(sub, "tracking", "closed loop: a controller FMU steers the arm FMU's tip 3 along a circle",
                 tracking.run_command,
                 description="Builds the standalone arm and controller FMUs, runs them connected in OSP libcosim or "
                             "Ecos at each frequency, prints the RMS and largest tracking error after the first lap "
                             "and writes OUTPUT/tracking_<f>Hz.png; exit code 1 when a run misses the "
                             f"{tracking.RMS_TARGET * 1e3:g} mm RMS target.")
    tracking.add_arguments(p)


    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = args.func(args)
    except (ValueError, OSError) as err:
        print(f"continuum-arm {args.command}: error: {err}", file=sys.stderr)
        code = 2
    if getattr(args, "exit_without_finalizing", False):
        from .tools.soak import exit_without_finalizing

        exit_without_finalizing(code)
    return code


if __name__ == "__main__":
    sys.exit(main())
