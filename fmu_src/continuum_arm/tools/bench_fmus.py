"""The FMUs side by side: `python -m continuum_arm.tools.bench_fmus [--quick] [--baseline REV]` (part of `make bench`).

Measured in one run, on the planar_bending inputs (Sec. 5.4, 12 s; 1 s with --quick):

- the standalone FMU (C only), the pythonfmu FMU of this checkout and the pythonfmu FMU of the baseline
  commit (REV, default BASELINE: main before the C slave), each built here;
- in OSP libcosim and in fmpy (each run in a fresh Python, so that the FMUs' slave modules never meet,
  best of REPEATS), as times real time, at communication steps STEPS, and in libcosim at 1 ms with the
  process pinned to one CPU;
- in a C host (bench_host.c, compiled here with the kernel, the CVODE driver and the C slave), best of
  REPEATS runs: the time from dlopen to the end of the first doStep, the resident memory with one
  instance, and the time of a doStep beside the time of the integration it runs (the same CVODE solver
  driven directly, step by step in the same process): their difference is what a doStep costs beyond
  its integration;
- the library's `ArmSimulator` advancing at the same steps, the figure an FMU is compared with;
- libcosim stepping the payload's standalone FMU (a few dozen instructions a step) at 1 ms, with no
  observer and recording as many variables as a scenario's run records of the arm: what libcosim itself
  costs a communication step, and what 25x real time leaves the arm.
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
from ..cosim import hosts
from ..fmu import standalone
from ..fmu.builder import build_fmu, c_compiler
from ..model.parameters import ArmParameters
from ..scenarios import definitions

BASELINE = "0e4941f"                        # main before the C slave: the pythonfmu FMU's Python slave
SCENARIO = "planar_bending"
STEPS = (0.05, 0.01, 1e-3)                 # s, communication steps in libcosim (whole nanoseconds, with
                                            # the scenario's events at communication points)
FMPY_STEP = 1e-3                            # s
C_HOST_STEPS = (1.0 / 30.0, 1e-3)           # s, in the C host and the library
HOST_SOURCE = Path(__file__).with_name("bench_host.c")
TIMEOUT = 1800                              # s, for one measurement in a subprocess
REPEATS = 3                                 # runs of each measurement, the best kept
CALLGRIND_TIME = 0.5                        # s of the scenario counted by callgrind (it runs ~50x slower)

# A measurement in a fresh Python: argv = host ("fmpy", "libcosim" or "libcosim pinned": the process, and so
# libcosim's worker thread, kept on one CPU), FMU, step, stop; prints the wall time of the run.
RUN_SOURCE = """
import os, sys, time
if sys.argv[1] == "libcosim pinned":
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
from continuum_arm.cosim import hosts
from continuum_arm.scenarios import definitions
host, fmu, h, stop = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
events = [e for e in definitions.load_scenario(sys.argv[5]).events
          if e.time < stop]
iface = hosts.fmu_interface(fmu)
n, t = hosts.grid(stop, h)
changes = hosts.changes_by_step(events, h, n, iface)
# The baseline's FMU imports its own copy of continuum_arm, which must not find this one loaded.
for name in [m for m in sys.modules if m == "continuum_arm" or m.startswith("continuum_arm.")]:
    del sys.modules[name]
start = time.perf_counter()
if host == "fmpy":
    hosts.run_fmpy(fmu, events, stop, h)
else:  # as hosts.run_libcosim, the observer recording the outputs a scenario reads
    run = hosts.LibcosimRun(h)
    run.add(fmu, hosts.INSTANCE)
    run.observe((hosts.INSTANCE, name) for name in iface.observed())
    run.steps(t, changes, hosts.INSTANCE, collect=False)
print(time.perf_counter() - start)
"""


# libcosim alone: an FMU that does next to nothing, its inputs at their start values, its first `series`
# variables recorded by the time-series observer (0: none); argv = FMU, step, stop, series; prints the
# wall time of the run.
FLOOR_SOURCE = """
import sys, time
from continuum_arm.cosim import hosts
fmu, h, stop, series = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
run = hosts.LibcosimRun(h)
run.add(fmu, "payload")
names = sorted(run.vr["payload"], key=run.vr["payload"].get)
if series > len(names):
    sys.exit(f"series = {series}: the FMU has {len(names)} variables to record")
run.observe(("payload", name) for name in names[:series])
n, t = hosts.grid(stop, h)
start = time.perf_counter()
run.steps(t, {}, "payload", collect=False)
print(time.perf_counter() - start)
"""


def events_of(scenario, stop: float):
    return [e for e in scenario.events if e.time < stop]


def library_run(stop: float, h: float) -> float:
    """Seconds for `ArmSimulator` to advance through the scenario's inputs every h up to stop."""
    from ..model.arm import ContinuumArm
    from ..simulation.integration import ArmSimulator

    scenario = definitions.load_scenario(SCENARIO)
    arm = ContinuumArm(ArmParameters.prototype(), progress=False)
    n = arm.n_dof
    inputs = {"tau": np.zeros(n), "p": np.zeros(n)}
    events = sorted(events_of(scenario, stop), key=lambda e: e.time)
    steps = round(stop / h)
    start = time.perf_counter()
    sim = ArmSimulator(arm, 0.0, np.zeros(n), np.zeros(n))
    next_event = 0
    for k in range(steps):
        t = k * h
        while next_event < len(events) and events[next_event].time <= t + 1e-9 * h:
            name, index = events[next_event].input.rstrip("]").split("[")
            inputs[name][int(index) - 1] = events[next_event].value
            next_event += 1
        sim.set_inputs(inputs["tau"], inputs["p"])
        sim.advance((k + 1) * h)
    return time.perf_counter() - start


def in_fresh_python(host: str, fmu: Path, h: float, stop: float) -> float | None:
    """Seconds of the scenario on `fmu` in `host` (RUN_SOURCE), the best of REPEATS fresh Pythons."""
    return best_fresh_python_run(RUN_SOURCE, f"{host} on {fmu.name} at h = {h:g} s", host, fmu, h, stop, SCENARIO)


def libcosim_alone(fmu: Path, h: float, stop: float, series: int) -> float | None:
    """Seconds of libcosim stepping the near-empty `fmu` and recording `series` of its variables
    (FLOOR_SOURCE), the best of REPEATS fresh Pythons."""
    return best_fresh_python_run(FLOOR_SOURCE, f"libcosim alone on {fmu.name}", fmu, h, stop, series)


def fresh_python_run(source: str, what: str, *args) -> float | None:
    """The last number `source` prints, run with `args` in a fresh Python; None, said, when it fails."""
    run = subprocess.run([sys.executable, "-c", source, *map(str, args)], capture_output=True, text=True,
                         timeout=TIMEOUT)
    if run.returncode != 0:
        print(f"  {what} failed: {run.stderr.strip().splitlines()[-1:]}")
        return None
    return float(run.stdout.split()[-1])


def best_fresh_python_run(source: str, what: str, *args) -> float | None:
    """The smallest of REPEATS `fresh_python_run`s (the machine is shared: the others were slowed down
    by other work), None if every one failed."""
    runs = [fresh_python_run(source, what, *args) for _ in range(REPEATS)]
    return min((r for r in runs if r is not None), default=None)


def compile_host(folder: Path) -> Path:
    """bench_host.c with kernel.c, solver.c and slave.c, linked to scikit-sundae's SUNDIALS."""
    libraries = standalone.sundials_libraries()
    out = folder / "bench_host"
    sources = [HOST_SOURCE] + [standalone.KERNEL_DIR / name for name in ("kernel.c", "solver.c", "slave.c")]
    command = [c_compiler(), "-O3", "-std=c11", "-fno-math-errno", "-march=x86-64", "-mtune=generic",
               f"-I{standalone.KERNEL_DIR}", "-o", str(out), *map(str, sources),
               *(f"-l:{lib.name}" for lib in libraries), f"-L{libraries[0].parent}",
               f"-Wl,-rpath,{libraries[0].parent}", "-ldl", "-lm"]
    subprocess.run(command, check=True, capture_output=True, text=True, timeout=300)
    return out


def c_host(host: Path, *args) -> dict[str, float]:
    """The best of REPEATS runs of bench_host (the smallest step_us), its figures by name."""
    best: dict[str, float] | None = None
    for _ in range(REPEATS):
        run = subprocess.run([str(host), *map(str, args)], capture_output=True, text=True, timeout=TIMEOUT,
                             env={"PATH": "/usr/bin:/bin"})
        if run.returncode != 0:
            raise RuntimeError(f"bench_host {' '.join(map(str, args))} failed:\n{run.stderr}")
        words = run.stdout.split()
        figures = {key: float(value) for key, value in zip(words[::2], words[1::2])}
        if best is None or figures["step_us"] < best["step_us"]:
            best = figures
    return best


def events_file(folder: Path, fmu: Path, stop: float) -> Path:
    """The scenario's input events as "t vr value" lines for bench_host."""
    from fmpy import read_model_description

    vr = {v.name: v.valueReference for v in read_model_description(str(fmu)).modelVariables}
    path = folder / "events.txt"
    scenario = definitions.load_scenario(SCENARIO)
    path.write_text("".join(f"{e.time!r} {vr[e.input]} {e.value!r}\n"
                            for e in sorted(events_of(scenario, stop), key=lambda e: e.time)))
    return path


def unpack(fmu: Path, folder: Path) -> Path:
    import zipfile

    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
    for path in folder.rglob("*.so*"):
        path.chmod(0o755)
    return folder


def baseline_fmu(rev: str, output: Path) -> Path | None:
    """The pythonfmu FMU of commit `rev`, built by that commit's package (its extension compiled here)."""
    tmp = Path(tempfile.mkdtemp(prefix="continuum_arm_fmu_baseline_"))
    try:
        extract_commit(rev, ["fmu_src", "setup.py", "pyproject.toml", "README.md"], tmp)
    except ValueError as err:
        print(f"baseline {rev}: not measured: {err}")
        return None
    env = dict(os.environ, PYTHONPATH=str(tmp / "fmu_src"))
    steps = ([sys.executable, "setup.py", "-q", "build_ext", "--inplace"],
             [sys.executable, "-c", "import sys; from pathlib import Path; from continuum_arm import ArmParameters; "
              "from continuum_arm.fmu.builder import build_fmu; build_fmu(Path(sys.argv[1]), ArmParameters.prototype())",
              str(output)])
    for command in steps:
        run = subprocess.run(command, cwd=tmp, env=env, capture_output=True, text=True, timeout=TIMEOUT)
        if run.returncode != 0:
            print(f"baseline {rev}: not measured ({' '.join(command[:3])} failed: "
                  f"{run.stderr.strip().splitlines()[-1:] or 'no message'})")
            return None
    return output


def instructions(host: Path, unpacked: Path, model_file: Path, events: Path, stop: float) -> dict | None:
    """Instructions per doStep and per integration of it (callgrind; repeatable whatever else the
    machine does), from a pair run at 1 ms over `stop` s; None without valgrind."""
    import shutil

    if not (shutil.which("valgrind") and shutil.which("callgrind_annotate")):
        return None
    out = host.parent / f"callgrind.{unpacked.name}.out"
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", str(host), "pair", str(unpacked),
                    "ContinuumArm", str(model_file), "0.001", repr(stop), str(events)],
                   capture_output=True, check=True, timeout=TIMEOUT)
    table = subprocess.run(["callgrind_annotate", "--inclusive=yes", str(out)], capture_output=True, text=True,
                           check=True).stdout
    counts = {name: int(line.split()[0].replace(",", "")) for line in table.splitlines()
              for name in ("fmi2DoStep", "raw_step") if f":{name} [" in line}
    if len(counts) < 2:
        print(f"  callgrind: no counts of fmi2DoStep and raw_step in {out}")
        return None
    steps = round(stop / 1e-3)
    return {"doStep": counts["fmi2DoStep"] / steps, "integration": counts["raw_step"] / steps}


def measure(fmus: dict[str, Path], payload: Path, stop: float, folder: Path) -> dict:
    """The figures of the arm's `fmus` and of libcosim alone on the `payload` FMU, over `stop` s."""
    host = compile_host(folder)
    events = events_file(folder, fmus["standalone"], stop)
    model_file = unpack(fmus["standalone"], folder / "standalone") / "resources" / standalone.MODEL_FILE
    series = len(hosts.fmu_interface(fmus["standalone"]).observed())   # what a scenario's run records
    out: dict = {"library": {h: library_run(stop, h) for h in sorted(set(STEPS + C_HOST_STEPS))},
                 "libcosim alone": {k: libcosim_alone(payload, 1e-3, stop, k) for k in (0, series)}}
    for kind, fmu in fmus.items():
        unpacked = (folder / "standalone" if kind == "standalone"
                    else unpack(fmu, folder / kind.replace(" ", "_"))).resolve()
        out[kind] = {"libcosim": {h: in_fresh_python("libcosim", fmu, h, stop) for h in STEPS},
                     "libcosim pinned": in_fresh_python("libcosim pinned", fmu, 1e-3, stop),
                     "fmpy": in_fresh_python("fmpy", fmu, FMPY_STEP, stop),
                     "alone": c_host(host, "fmu", unpacked, "ContinuumArm", repr(1.0 / 30.0), repr(stop), events),
                     "pair": {h: c_host(host, "pair", unpacked, "ContinuumArm", model_file, repr(h), repr(stop), events)
                              for h in C_HOST_STEPS},
                     "instructions": instructions(host, unpacked, model_file, events, CALLGRIND_TIME)
                     if kind == "standalone" else None}
    return out


def report(figures: dict, stop: float) -> None:
    x = lambda wall: f"{stop / wall:8.1f}x" if wall else f"{'-':>9}"  # noqa: E731
    kinds = [k for k in ("standalone", "pythonfmu", "pythonfmu (baseline)") if k in figures]
    print(f"{SCENARIO}, {stop:g} s simulated, on {os.cpu_count()} cores: times real time (simulated / wall)\n")
    print(f"{'':22} | {'libcosim at h =':^29} | {'fmpy':>9} | C host: {'load+1st':>8} {'RSS':>6} "
          f"{'doStep':>8} {'integr.':>8} {'beyond':>8}")
    print(f"{'':22} | " + " ".join(f"{h:9.4g}" for h in STEPS) + f" | {FMPY_STEP:9.3g} | {'step ms':>16} "
          f"{'MB':>6} {'us @1ms':>8} {'us':>8} {'us':>8}")
    for kind in kinds:
        row = figures[kind]
        alone, ms = row["alone"], row["pair"][1e-3]
        print(f"{kind:22} | " + " ".join(x(row["libcosim"][h]) for h in STEPS) + f" | {x(row['fmpy'])} | "
              f"{alone['load_first_ms']:16.1f} {alone['hwm_kb'] / 1024:6.1f} {ms['step_us']:8.1f} "
              f"{ms['raw_step_us']:8.1f} {ms['step_us'] - ms['raw_step_us']:8.1f}")
    print(f"{'library ArmSimulator':22} | " + " ".join(x(figures["library"][h]) for h in STEPS) + " |")
    print("\nlibcosim at 1 ms with the process pinned to one CPU (its worker thread, which runs the doSteps, "
          "beside the thread that observes): " + ", ".join(f"{kind} {x(figures[kind]['libcosim pinned']).strip()}"
                                                          for kind in kinds))
    lib30 = figures["library"][1.0 / 30.0]
    print(f"\nat h = 1/30 s: the library's ArmSimulator {lib30:.3f} s")
    for kind in kinds:
        pair = figures[kind]["pair"][1.0 / 30.0]
        wall = pair["step_us"] * round(stop * 30) * 1e-6
        print(f"  {kind}: {wall:.3f} s in the C host ({(wall / lib30 - 1) * 100:+.0f} % against the library), "
              f"doStep {pair['step_us']:.1f} us beside its integration {pair['raw_step_us']:.1f} us")
    steps = round(stop / 1e-3)
    print()
    for series, alone in figures.get("libcosim alone", {}).items():
        if alone:
            what = f"recording {series} variables, as a scenario's run records the arm's" if series else "no observer"
            print(f"libcosim alone (the payload's standalone FMU, {what}) at 1 ms: "
                  f"{alone:.3f} s, {alone / steps * 1e6:.1f} us a step; 25x real time leaves the arm's doStep "
                  f"and its outputs {(stop / 25 - alone) / steps * 1e6:.1f} us a step")
    counted = figures.get("standalone", {}).get("instructions")
    if counted:
        print(f"\ninstructions (callgrind, {CALLGRIND_TIME:g} s at 1 ms): a standalone doStep {counted['doStep']:.0f}, "
              f"its integration {counted['integration']:.0f}, beyond it {counted['doStep'] - counted['integration']:.0f} "
              f"per step (the tip outputs are computed when read, not in doStep)")
    print("\ntargets of the standalone FMU: beyond integration <= 5 us, libcosim at 1 ms >= 25x, "
          "load+1st step <= 50 ms, RSS <= 20 MB, at 1/30 s within 10 % of the library")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="1 s of the scenario instead of 12 s")
    parser.add_argument("--baseline", default=BASELINE,
                        help=f"the commit whose pythonfmu FMU is measured beside (default {BASELINE}); "
                             "'none' to skip it")
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    stop = 1.0 if args.quick else definitions.load_scenario(SCENARIO).stop_time
    params = ArmParameters.prototype()
    with tempfile.TemporaryDirectory(prefix="continuum_arm_bench_fmus_") as tmp:
        folder = Path(tmp)
        fmus = {"standalone": standalone.build_standalone_fmu(folder / "standalone.fmu", params),
                "pythonfmu": build_fmu(folder / "pythonfmu.fmu", params)}
        if args.baseline != "none":
            old = baseline_fmu(args.baseline, folder / "baseline.fmu")
            if old is not None:
                fmus["pythonfmu (baseline)"] = old
        payload = standalone.build_payload_standalone_fmu(folder / "payload.fmu")
        figures = measure(fmus, payload, stop, folder)
    report(figures, stop)
    if args.json:
        args.json.write_text(json.dumps(figures, default=str, indent=1))


if __name__ == "__main__":
    main()
