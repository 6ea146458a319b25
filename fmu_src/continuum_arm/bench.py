"""Benchmark: `python -m continuum_arm.bench [--quick]` prints timing figures, each against the
brute-force path (`brute_force`: quadrature, complex-step Jacobians, finite-difference dM/dq)
measured in the same run, as a ratio.  The paper reports ~3 ms per dynamics step (Sec. 6.2) and
about real time for 10 s of the prototype with ode15s.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from . import brute_force
from .arm import ContinuumArm
from .modal import load_tables
from .parameters import ArmParameters
from .simulation import DEFAULT_ATOL, DEFAULT_METHOD, DEFAULT_RTOL, simulate

STEP_FORCE = 150.0        # N on actuator l33 from t = 0: bends the distal section near its limit
SIM_TIME = 10.0           # s of prototype simulation
BRUTE_SIM_TIME = 0.05     # s simulated by both paths for their ratio (the brute force is slow)
# (rtol, atol) of the simulations, the first the reference of the tips' deviation; the default among them
TOLERANCES = ((1e-8, 1e-11), (DEFAULT_RTOL, DEFAULT_ATOL), (1e-4, 1e-7), (1e-3, 1e-6))


def _time_per_call(f, min_time: float) -> float:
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


def _state(arm: ContinuumArm, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return (rng.uniform(0.0, 0.065, arm.n_dof), rng.uniform(-0.1, 0.1, arm.n_dof),
            rng.uniform(-20.0, 20.0, arm.n_dof))


def forward_dynamics_figures(quick: bool) -> None:
    """Time per forward_dynamics call, recursive vs brute force, prototype and N = 1..10."""
    print("forward_dynamics, seconds per call (recursive vs brute force, same run)")
    print(f"{'arm':>12} {'recursive':>12} {'brute force':>12} {'ratio':>9}")
    cases = [("prototype", ArmParameters.prototype())] + [
        (f"N = {n}", ArmParameters.uniform(n)) for n in range(1, 11)]
    for name, params in cases:
        arm = ContinuumArm(params, progress=False)
        q, dq, tau = _state(arm, 0)
        fast = _time_per_call(lambda: arm.forward_dynamics(q, dq, tau), 0.05 if quick else 0.3)
        slow = _time_per_call(lambda: brute_force.forward_dynamics(arm, q, dq, tau), 0.0)
        print(f"{name:>12} {fast:12.3e} {slow:12.3e} {slow / fast:9.0f}")


def simulation_figures(quick: bool) -> None:
    """Wall time for SIM_TIME s of the prototype under a step force at several solver tolerances (the
    tips' deviation from the tightest), and the first BRUTE_SIM_TIME s recursive vs brute force."""
    arm = ContinuumArm(ArmParameters.prototype(), progress=False)
    tau = np.zeros(arm.n_dof)
    tau[8] = STEP_FORCE
    sim_time = 1.0 if quick else SIM_TIME
    t_eval = np.linspace(0.0, sim_time, int(round(sim_time * 30)) + 1)
    print(f"\nsimulation of the prototype, {sim_time:g} s under a step force of {STEP_FORCE:g} N on l33, "
          f"{DEFAULT_METHOD}")
    print(f"{'rtol':>8} {'atol':>8} {'wall (s)':>9} {'x real time':>11} {'evaluations/s':>14} {'tips vs first':>14}")
    reference = None
    for rtol, atol in TOLERANCES:
        start = time.perf_counter()
        result = simulate(arm, t_eval, np.zeros(arm.n_dof), np.zeros(arm.n_dof), lambda t: tau, rtol=rtol,
                          atol=atol)
        wall = time.perf_counter() - start
        reference = result.tips if reference is None else reference
        default = " (default)" if (rtol, atol) == (DEFAULT_RTOL, DEFAULT_ATOL) else ""
        print(f"{rtol:8.0e} {atol:8.0e} {wall:9.2f} {sim_time / wall:11.2f} {result.nfev / sim_time:14.0f} "
              f"{np.abs(result.tips - reference).max():12.1e} m{default}")

    def brute_rhs(t, x):
        n = arm.n_dof
        return np.concatenate([x[n:], brute_force.forward_dynamics(arm, x[:n], x[n:], tau)])

    window = np.array([0.0, BRUTE_SIM_TIME])
    start = time.perf_counter()
    simulate(arm, window, np.zeros(arm.n_dof), np.zeros(arm.n_dof), lambda t: tau)
    fast_window = time.perf_counter() - start
    start = time.perf_counter()
    brute = solve_ivp(brute_rhs, (0.0, BRUTE_SIM_TIME), np.zeros(2 * arm.n_dof), method=DEFAULT_METHOD,
                      rtol=DEFAULT_RTOL, atol=DEFAULT_ATOL)
    slow_window = time.perf_counter() - start
    print(f"  first {BRUTE_SIM_TIME:g} s (the stiffest part), recursive {fast_window:.3f} s wall, "
          f"brute force {slow_window:.1f} s wall ({brute.nfev} evaluations), "
          f"ratio {slow_window / fast_window:.0f}")


def startup_figures() -> None:
    """Cold derivation of the order-11 tables (sympy) and a warm start from the cache."""
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        load_tables(11, cache_dir=Path(folder), progress=False)
        cold = time.perf_counter() - start
        start = time.perf_counter()
        ContinuumArm(ArmParameters.prototype(), cache_dir=Path(folder), progress=False)
        warm = time.perf_counter() - start
    print(f"order-11 tables: cold derivation {cold:.2f} s, warm start of ContinuumArm {warm:.3f} s\n")


def main(quick: bool = False) -> None:
    startup_figures()
    forward_dynamics_figures(quick)
    simulation_figures(quick)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="shorter timings and a 1 s simulation")
    main(parser.parse_args().quick)
