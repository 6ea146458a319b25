"""Proof of `identify` on data it did not see: synthetic step responses of an arm whose K_min, D and A
differ from the prototype's in every section, recorded with 1 mm Gaussian camera noise, fitted from the
prototype's values (Sec. 4.3 did this by hand, with real recordings).

    continuum-arm identify-demo [--out results/identify_demo] [--fit Kmin,D,A] [--scheduler ADDR]

writes one data file per actuator (the paper's protocol: each actuator stepped on its own, here twice,
to two pressures, 3.5 and 4.5 bar, so that A and K_min can be told apart), runs the fit as ``continuum-arm identify``
does, writes its report and figure next to FITTED.json, and prints the estimates against the truth.
`tests/end_to_end/test_identify.py` runs a smaller version of the same experiment.
"""
from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..identification.stepdata import write_step_data
from ..model.arm import ContinuumArm
from ..model.parameters import N_ACTUATORS, ArmParameters
from ..simulation.integration import simulate

__all__ = ["TRUTH_D", "TRUTH_KMIN", "TRUTH_AREA", "step_experiment", "truth"]

# The hidden arm: every section's K_min, D and A moved 7-40 % away from the prototype's (2300/1700/1700
# N/m, 110/90/90 N s/m, 2.8e-4 m^2), in both directions, where the 3.5 and 4.5 bar steps below extend
# the actuators (A p passes the ~70 N peak of K(l) l at rest, parameters.A_DEFAULT) and keep them
# below lmax (A p / K_min <= 0.056 m < 0.065 m): there K_min and A act separately on the tips.
TRUTH_KMIN = (2600.0, 2000.0, 2400.0)   # N/m
TRUTH_D = (95.0, 105.0, 75.0)           # N s/m
TRUTH_AREA = (2.6e-4, 2.4e-4, 3.0e-4)   # m^2, the three actuators of a section alike

CAMERA_NOISE = 1e-3       # m, standard deviation of each measured tip coordinate (two-camera system)
CAMERA_RATE = 30.0        # Hz, frame rate of the synthetic cameras (the scenarios' output rate, 30 Hz)
TRUTH_RTOL = 1e-10        # solver tolerances of the synthetic recordings: far below the noise
TRUTH_ATOL = 1e-12
STEPS = ((0.1, 3.5), (1.5, 4.5))   # (s, bar): each actuator's pressure steps, from 0 bar
DURATION = 3.0            # s, length of one recording


def truth(base: ArmParameters | None = None) -> ArmParameters:
    """The hidden arm: `base` (the prototype) with TRUTH_KMIN, TRUTH_D and TRUTH_AREA."""
    base = ArmParameters.prototype() if base is None else base
    sections = tuple(dataclasses.replace(s, Kmin=k, D=d, area=(a,) * N_ACTUATORS)
                     for s, k, d, a in zip(base.sections, TRUTH_KMIN, TRUTH_D, TRUTH_AREA))
    return dataclasses.replace(base, sections=sections)


def step_experiment(params: ArmParameters, actuator: int, path: Path, steps: Sequence[tuple[float, float]] = STEPS,
                    duration: float = DURATION, noise: float = CAMERA_NOISE, seed: int = 0,
                    arm: ContinuumArm | None = None, record_from: float = 0.0,
                    hidden_tip_forces: np.ndarray | None = None) -> Path:
    """Record one experiment: `actuator` (1-based, p[actuator]) stepped to each (time, bar) of `steps`,
    every section tip filmed at CAMERA_RATE from `record_from` s on, with Gaussian noise of `noise` m;
    written to `path`. hidden_tip_forces: (N, 3) forces (N) on the section tips throughout, left out of
    the file (an arm the model that fits the file lacks)."""
    arm = ContinuumArm(params, progress=False) if arm is None else arm
    n_dof = params.n_dof
    frames = np.arange(0.0, duration + 0.5 / CAMERA_RATE, 1.0 / CAMERA_RATE)
    step_times = np.array([t for t, _ in steps])
    t = np.union1d(frames, step_times)
    p = np.zeros((t.size, n_dof))
    for time, bar in steps:
        p[t >= time, actuator - 1] = bar
    forces = None if hidden_tip_forces is None else np.broadcast_to(hidden_tip_forces, (t.size, params.n_sections, 3))
    result = simulate(arm, t, np.zeros(n_dof), np.zeros(n_dof), p=p, rtol=TRUTH_RTOL, atol=TRUTH_ATOL,
                      tip_forces=forces)
    rng = np.random.default_rng(seed)
    seen = np.isin(t, frames) & (t >= record_from)
    tips = result.tips[seen] + rng.normal(0.0, noise, size=result.tips[seen].shape)
    # input rows: the start, then every step as two rows (before, after)
    rows_t, rows_p, value = [0.0], [np.zeros(n_dof)], np.zeros(n_dof)
    for time, bar in steps:
        before, value = value.copy(), value.copy()
        value[actuator - 1] = bar
        rows_t += [time, time]
        rows_p += [before, value.copy()]
    return write_step_data(path, np.array(rows_t), np.array(rows_p), t[seen], tips)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of the demonstration (``continuum-arm identify-demo``)."""
    parser.add_argument("--out", type=Path, default=Path("results/identify_demo"),
                        help="folder of the synthetic recordings step_pK.csv and of FITTED.json with its report "
                             "(default %(default)s)")
    parser.add_argument("--fit", default="Kmin,D,A", help="the parameters to estimate, as for continuum-arm "
                                                          "identify --fit (default %(default)s)")
    parser.add_argument("--scheduler", help="Dask scheduler address (default: local worker processes)")


def run(args: argparse.Namespace) -> int:
    """Record the hidden arm's steps, fit them, print the estimates against the truth; the exit status."""
    from ..identification.identify import CONFIDENCE, run_identify

    hidden = truth()
    arm = ContinuumArm(hidden, progress=False)
    paths = [step_experiment(hidden, k, args.out / f"step_p{k}.csv", seed=k, arm=arm)
             for k in range(1, hidden.n_dof + 1)]
    result = run_identify(paths, args.fit, args.out / "FITTED.json", scheduler=args.scheduler)
    from ..identification import tunable

    print(f"\n{'parameter':<15} {'truth':>10} {'estimate':>10} {'error':>8}  in the {CONFIDENCE:.0%} interval")
    worst = 0.0
    for name, est, (lo, hi) in zip(result.names, result.estimate, result.interval):
        true = tunable.get(hidden, name)
        worst = max(worst, abs(est / true - 1.0))
        print(f"{name:<15} {true:10.5g} {est:10.5g} {est / true - 1.0:+8.2%}  {'yes' if lo <= true <= hi else 'NO'}")
    print(f"largest error {worst:.2%}; {result.n_simulations} simulations in {result.wall_time:.1f} s")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
