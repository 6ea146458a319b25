"""The check of `design.pressures_for` on many targets: `python -m continuum_arm.tools.reach_check`.

Targets are the section tips of random pressure sets (uniform in [0, p_max]) held from the straight pose
to rest, kept when that rest pose lies in the branches' intervals of length `pressures_for` searches
(its module docstring; the others are counted). For each, `pressures_for` gives pressures; the library's
simulation (the FMU's model, `simulation.simulate`, independent of the check inside `pressures_for`)
holds them from straight for HOLD s, and the tip's distance from the target is measured. A table per
section (how many within TOLERANCE, how many `pressures_for` itself reported reachable), a line per
missed target (with the sampled pressures, which reach it from straight: the miss is the search's); exit
1 if any target is beyond TOLERANCE.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from tqdm import tqdm

from ..control import design
from ..fmu.variables import P_MAX_DEFAULT
from ..model.arm import ContinuumArm
from ..model.parameters import ArmParameters
from ..simulation.integration import simulate

TOLERANCE = 1e-4   # m, the tip's largest distance from its target at rest
HOLD = 40.0        # s, simulated with the pressures held


def held_tips(arm: ContinuumArm, p, hold: float = HOLD) -> np.ndarray:
    """The section tips after `hold` s with the pressure commands p held from the straight pose."""
    t = np.linspace(0.0, hold, 41)
    return simulate(arm, t, np.zeros(arm.n_dof), np.zeros(arm.n_dof), p=np.broadcast_to(p, (t.size, arm.n_dof)),
                    rtol=1e-8, atol=1e-11).tips[-1]


def in_branches(arm: ContinuumArm, q) -> bool:
    branches = design.branch_windows(arm, P_MAX_DEFAULT)
    return all(any(b[0] <= x <= b[1] for b in intervals) for x, intervals in zip(q, branches))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m continuum_arm.tools.reach_check", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--targets", type=int, default=30, help="targets, cycling over the sections (default 30)")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    arm = ContinuumArm(ArmParameters.prototype(), progress=False)
    rng = np.random.default_rng(args.seed)
    drawn, errors, times, worst = 0, [], [], 0.0
    with tqdm(total=args.targets, desc="reach_check") as bar:
        while len(errors) < args.targets:
            p = rng.uniform(0.0, P_MAX_DEFAULT, arm.n_dof)
            drawn += 1
            rest = design.rest_from_straight(arm, p)
            if not (rest.settled and in_branches(arm, rest.q)):
                continue
            section = len(errors) % arm.n_sections + 1
            start = time.perf_counter()
            result = design.pressures_for(arm, {section: rest.tips[section - 1]})
            times.append(time.perf_counter() - start)
            error = float(np.linalg.norm(held_tips(arm, result.p)[section - 1] - rest.tips[section - 1]))
            errors.append((section, error, result.p.sum(), p.sum(), result.reachable))
            worst = max(worst, error)
            if error > TOLERANCE:   # the sampled set reaches it from straight: a miss of the search
                said = "reachable" if result.reachable else "out of reach"
                bar.write(f"MISSED: section {section} target {np.round(rest.tips[section - 1], 5).tolist()} m, "
                          f"{error:.3g} m away (pressures_for called it {said}); the sampled pressures "
                          f"{np.round(p, 3).tolist()} bar reach it from straight")
            bar.update()
    errors = np.array(errors)
    for s in range(1, arm.n_sections + 1):
        e = errors[errors[:, 0] == s]
        print(f"section {s}: {len(e)} targets, tip error median {np.median(e[:, 1]):.2e} m, largest "
              f"{e[:, 1].max():.2e} m, within {TOLERANCE:g} m: {int((e[:, 1] <= TOLERANCE).sum())}/{len(e)} "
              f"(reported reachable: {int(e[:, 4].sum())}); "
              f"total pressure {e[:, 2].mean():.1f} bar on average (the sampled sets: {e[:, 3].mean():.1f})")
    print(f"{len(errors)} of {drawn} random pressure sets came to rest in the branches; pressures_for took "
          f"{np.median(times):.1f} s (median), {max(times):.1f} s at most")
    return 0 if worst <= TOLERANCE else 1


if __name__ == "__main__":
    sys.exit(main())
