"""The measurements of `make bench`, as a script that prints them as JSON.

`continuum_arm.tools.bench` runs it twice in one run: on this checkout, and on the package of the baseline
commit (the prototype path before the compiled pipeline: numba kernel, scipy's LSODA), so that every
speed-up is a ratio measured side by side. It therefore uses only what both versions have:
ContinuumArm, simulate(..., method=...), the scenario definitions and the FMU builder (this script is
run by its path, from the package of each).
"""
from __future__ import annotations

import argparse
import importlib
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SIZES = (1, 3, 5, 10, 20, 40)       # uniform arms timed besides the prototype
TEN_SECTIONS_TIME = 3.0             # s of the passive 10-section arm
OUTPUT_INTERVAL = 1.0 / 30.0        # s, the FMU's communication step (Sec. 4.1: 30 Hz)


def per_call(f, min_time: float) -> float:
    """Best-of-3 seconds per call of f, each round lasting at least min_time."""
    f()
    best = np.inf
    for _ in range(3):
        n, start = 0, time.perf_counter()
        while True:
            f()
            n += 1
            elapsed = time.perf_counter() - start
            if elapsed >= min_time:
                break
        best = min(best, elapsed / n)
    return best


def kernel_figures(min_time: float, sizes) -> dict:
    """Seconds per right-hand side (forward_dynamics) and per solver Jacobian, two poses alternating
    (so that nothing cached from the last call is reused)."""
    from continuum_arm import ArmParameters, ContinuumArm

    out = {}
    for name, params in [("prototype", ArmParameters.prototype())] + [
            (f"N={n}", ArmParameters.uniform(n)) for n in sizes]:
        arm = ContinuumArm(params, progress=False)
        rng = np.random.default_rng(0)
        n = arm.n_dof
        lo, hi = params.per_actuator("lmin"), params.per_actuator("lmax")
        qs = [np.ascontiguousarray(rng.uniform(lo, hi)) for _ in range(2)]
        dq, tau = rng.uniform(-0.2, 0.2, n), rng.uniform(-20.0, 20.0, n)
        k = [0]

        def alternate(f):
            def call():
                k[0] ^= 1
                f(qs[k[0]])
            return call

        row = {"n_dof": n,
               "rhs": per_call(alternate(lambda q: arm.forward_dynamics(q, dq, tau)), min_time),
               "jacobian": per_call(alternate(lambda q: arm.state_jacobian(q, dq, tau)), min_time)}
        model = getattr(arm, "kernel", None)   # the compiled kernel, as the solver calls it
        if model is not None:
            ddq, Jq, Jdq = np.empty(n), np.empty((n, n)), np.empty((n, n))
            dq_ptr, tau_ptr, ddq_ptr = (x.ctypes.data for x in (dq, tau, ddq))
            f = model._lib.ca_forward_dynamics   # no forces at the tips (NULL)
            row["rhs_kernel"] = per_call(alternate(lambda q: f(model._ptr, q.ctypes.data, dq_ptr, tau_ptr, None,
                                                               ddq_ptr)), min_time)
            jac = model._lib.ca_state_jacobian
            row["jacobian_solver"] = per_call(alternate(lambda q: jac(
                model._ptr, q.ctypes.data, dq_ptr, tau_ptr, None, ddq_ptr, 0, Jq.ctypes.data, Jdq.ctypes.data)),
                min_time)
        out[name] = row
    return out


def held_inputs(scenario, names, t):
    """The scenario's inputs sampled at t, each sample the value held from t on."""
    from continuum_arm.scenarios import runner

    table = runner.input_table(scenario, names, scenario.stop_time)
    rows = np.searchsorted(table["time"], t, side="right") - 1   # hosts.held_at, which the baseline lacks
    return np.stack([table[name][rows] for name in names], axis=1)


def library_figures(method: str | None, sim_time: float) -> dict:
    """Wall time of the library's simulate on the planar_bending inputs (Sec. 5.4) and on the passive
    10-section arm; with `method` None the package's default solver."""
    import continuum_arm
    from continuum_arm import ArmParameters, ContinuumArm
    from continuum_arm.scenarios import definitions

    # this checkout exports simulate at the top; the baseline has it in its module continuum_arm.simulation
    simulate = getattr(continuum_arm, "simulate", None) or importlib.import_module("continuum_arm.simulation").simulate
    kwargs = {} if method is None else {"method": method}
    out = {}
    planar = definitions.load_scenario("planar_bending")
    stop = min(planar.stop_time, sim_time)
    t = np.arange(0.0, stop + 1e-9, OUTPUT_INTERVAL)
    arm = ContinuumArm(ArmParameters.prototype(), progress=False)
    p = held_inputs(planar, [f"p[{k + 1}]" for k in range(9)], t)
    start = time.perf_counter()
    result = simulate(arm, t, np.zeros(9), np.zeros(9), p=p, **kwargs)
    wall = time.perf_counter() - start
    out["planar_bending"] = {"sim_time": stop, "wall": wall, "nfev": int(result.nfev),
                             "stats": getattr(result, "stats", {}), "tips": result.tips.tolist()}
    ten = definitions.load_scenario("ten_sections")
    stop = min(TEN_SECTIONS_TIME, sim_time)
    t = np.arange(0.0, stop + 1e-9, OUTPUT_INTERVAL)
    arm = ContinuumArm(ArmParameters.uniform(10), progress=False)
    q0 = np.array([ten.start_values.get(f"q0[{k + 1}]", 0.0) for k in range(30)])
    start = time.perf_counter()
    result = simulate(arm, t, q0, np.zeros(30), p=np.zeros((t.size, 30)), **kwargs)
    wall = time.perf_counter() - start
    out["ten_sections"] = {"sim_time": stop, "wall": wall, "nfev": int(result.nfev),
                           "stats": getattr(result, "stats", {})}
    return out


def fmu_figures(sim_time: float) -> dict:
    """Wall time of fmpy's simulate_fmu (in this process, the second of two runs) on FMUs built by this
    package: planar_bending on the prototype and the passive 10-section arm."""
    from fmpy import extract, read_model_description, simulate_fmu

    from continuum_arm import ArmParameters
    from continuum_arm.fmu.builder import build_fmu
    from continuum_arm.scenarios import definitions, runner

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, params, stop in (("planar_bending", ArmParameters.prototype(), None),
                                   ("ten_sections", ArmParameters.uniform(10), TEN_SECTIONS_TIME)):
            scenario = definitions.load_scenario(name)
            stop = min(scenario.stop_time if stop is None else stop, sim_time)
            path = build_fmu(Path(tmp) / f"{name}.fmu", params)
            md = read_model_description(str(path))
            # every input of the FMU (written here: the baseline's runner names its helper differently)
            inputs = runner.input_table(scenario, [v.name for v in md.modelVariables if v.causality == "input"], stop)
            folder = extract(str(path))
            walls = []
            for _ in range(2):
                start = time.perf_counter()
                simulate_fmu(folder, stop_time=stop, output_interval=OUTPUT_INTERVAL, input=inputs,
                             start_values=dict(scenario.start_values))
                walls.append(time.perf_counter() - start)
            out[name] = {"sim_time": stop, "wall": walls[-1], "first_wall": walls[0],
                         "first_step": first_step_after_load(folder)}
    return out


FIRST_STEP_SOURCE = """
import sys, time
start = time.perf_counter()
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
md = read_model_description(sys.argv[1])
slave = FMU2Slave(guid=md.guid, unzipDirectory=sys.argv[1], modelIdentifier=md.coSimulation.modelIdentifier)
slave.instantiate()
slave.setupExperiment(startTime=0.0)
slave.enterInitializationMode()
slave.exitInitializationMode()
slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=1.0 / 30.0)
print(time.perf_counter() - start)
sys.stdout.flush()
import os
os._exit(0)
"""


def first_step_after_load(folder: str) -> float:
    """Seconds from the start of a fresh Python (fmpy imported, the FMU loaded) to the end of its first
    doStep: what a host waits before the FMU runs."""
    import subprocess

    run = subprocess.run([sys.executable, "-c", FIRST_STEP_SOURCE, folder], capture_output=True, text=True,
                         check=True, timeout=600)
    return float(run.stdout.split()[-1])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="shorter timings, 1 s simulations, N <= 10")
    parser.add_argument("--method", default=None, help="the library's solver (default: the package's)")
    args = parser.parse_args(argv)
    sim_time = 1.0 if args.quick else np.inf
    sizes = tuple(n for n in SIZES if n <= 10) if args.quick else SIZES
    figures = {"kernel": kernel_figures(0.05 if args.quick else 0.3, sizes),
               "library": library_figures(args.method, sim_time),
               "fmu": fmu_figures(sim_time)}
    json.dump(figures, sys.stdout)


if __name__ == "__main__":
    main()
