"""`continuum-arm`: one entry point with subcommands.

Examples:
    continuum-arm build                       # build/ContinuumArm.fmu, the prototype at order 11
    continuum-arm build --sections 10 -o build/Arm10.fmu
    continuum-arm build --python /opt/venv/bin/python   # native hosts run the FMU in that Python
    continuum-arm build-payload               # build/Payload.fmu, the 50 g mass on a spring for the arm's tip
    continuum-arm build-payload --m 0.1 --k 200 -o build/Payload100g.fmu
    continuum-arm derive --order 9            # regenerate the modal tables of order 9
    continuum-arm scenario planar_bending     # a paper experiment through the FMU with fmpy
    continuum-arm check                       # re-simulate every scenario against data/*_ref.csv
    continuum-arm demo                        # the main job: planar_bending end to end
    continuum-arm bench                       # timing figures
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

DEFAULT_FMU = Path("build/ContinuumArm.fmu")
DEFAULT_PAYLOAD_FMU = Path("build/Payload.fmu")


def _build(args: argparse.Namespace) -> int:
    from .fmu.builder import build_fmu
    from .parameters import ArmParameters

    if args.params and args.sections:
        raise ValueError("--sections and --params: give one of them (the file sets the sections)")
    params = (ArmParameters.load_json(args.params) if args.params
              else ArmParameters.uniform(args.sections) if args.sections else ArmParameters.prototype())
    path = build_fmu(args.output, params=params, order=args.order, python=args.python)
    print(f"built {path} ({params.n_sections} sections, order {args.order})")
    return 0


def _build_payload(args: argparse.Namespace) -> int:
    from .fmu.builder import build_payload_fmu
    from .payload import PayloadParameters

    params = PayloadParameters(m=args.m, k=args.k, c=args.c, rest_length=args.rest_length)
    path = build_payload_fmu(args.output, payload_params=params, python=args.python)
    print(f"built {path} (m = {params.m:g} kg, k = {params.k:g} N/m, c = {params.c:g} N s/m, "
          f"rest length {params.rest_length:g} m)")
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="continuum-arm", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("build", help="build the FMI 2.0 co-simulation FMU")
    p.add_argument("--sections", type=int, help="uniform arm of this many sections (default: the prototype)")
    p.add_argument("--order", type=int, default=11, help="modal order (default 11)")
    p.add_argument("--params", help="ArmParameters JSON file")
    p.add_argument("-o", "--output", type=Path, default=DEFAULT_FMU, help=f"FMU path (default {DEFAULT_FMU})")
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
    p.add_argument("-o", "--output", type=Path, default=DEFAULT_PAYLOAD_FMU,
                   help=f"FMU path (default {DEFAULT_PAYLOAD_FMU})")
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

    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, OSError) as err:
        print(f"continuum-arm {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
