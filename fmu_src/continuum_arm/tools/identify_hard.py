"""Proof of `identify` on hard data: strong single-actuator steps held for seconds, from the prototype's values.

A real experiment (Sec. 4.3: one actuator stepped, the tips filmed) often drives the arm through the slow
region near an actuator's length limit, where the stiffness law (Eq. 56) bends: the response creeps
before it settles, and where it settles moves with K_min. Fitted over the whole recording at once from
the prototype's values, such data leave the optimizer in a local minimum (s^2 = 2 where 1 is expected). Each case here is three recordings, one per section, of an arm whose K_min and D differ
from the prototype's, each a step of one actuator of that section to 3-6 bar at 0.1 s, recorded
3-5 s at 30 Hz with 1 mm Gaussian noise; the fit is ``--fit Kmin,D`` from the prototype's values. A
case passes when the fit is identifiable (`fit_verdict`: converged, explains the data, determines the
parameters) and every K_min and D is within `TOLERANCE` of the truth and inside its 95 % interval.

    python -m continuum_arm.tools.identify_hard [--cases 6] [--strategy jumps|windows|whole] [--local-cluster]
                                          [--scheduler ADDR] [--figure PATH] [--out results/identify_hard]

prints one row per case (truth, steps, s^2, worst error, simulations, wall time, verdict) and exits 1
when a case fails. Case 0 is the experiment that the whole-recording fit gets wrong (`LOCAL_MINIMUM_CASE`);
the others are drawn from a seeded generator (`hard_cases`). ``--strategy`` picks `identify`'s options
(`STRATEGIES`: the whole recordings at once, the continuation alone, or with jumps: the default);
``--local-cluster`` runs the simulations on a Dask `LocalCluster` of worker processes (one thread
each); ``--figure`` writes `LOCAL_MINIMUM_CASE` fitted the whole way and the default way (`figure`).
`tests/end_to_end/test_identify.py` runs `small_case`.
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..identification import tunable
from ..model.arm import ContinuumArm
from ..model.parameters import N_ACTUATORS, PROTOTYPE_D, PROTOTYPE_KMIN, ArmParameters

__all__ = ["HardCase", "LOCAL_MINIMUM_CASE", "STRATEGIES", "TOLERANCE", "check_case", "hard_cases", "record", "run_case",
           "small_case"]

TOLERANCE = 0.05            # every K_min and D within 5 % of the truth
FIT = "Kmin,D"
STEP_TIME = 0.1             # s, when the step is applied
BAR_RANGE = (3.0, 6.0)      # bar, the step amplitudes drawn
DURATION_RANGE = (3.0, 5.0)  # s, the recording lengths drawn
FACTOR_RANGE = (0.75, 1.35)  # truth / prototype of every K_min and D drawn
NOISE = 1e-3                # m, camera noise of every tip coordinate
CLUSTER_WORKERS = 2         # processes of the --local-cluster (one thread each)
FIGURE_COLORS = 64          # palette of the --figure PNG


@dataclass(frozen=True)
class HardCase:
    """A hidden arm and its three recordings: actuator (1-based) and bar of each step, and durations."""

    name: str
    Kmin: tuple[float, ...]
    D: tuple[float, ...]
    actuators: tuple[int, ...]
    bars: tuple[float, ...]
    durations: tuple[float, ...]
    seed: int = 0

    def truth(self, base: ArmParameters | None = None) -> ArmParameters:
        base = ArmParameters.prototype() if base is None else base
        values = {f"section[{i + 1}].{name}": v for name, vs in (("Kmin", self.Kmin), ("D", self.D))
                  for i, v in enumerate(vs)}
        return tunable.with_values(base, values)

    def describe(self) -> str:
        steps = " ".join(f"p{a}:{b:.1f}bar/{d:.1f}s" for a, b, d in zip(self.actuators, self.bars, self.durations))
        return (f"Kmin {'/'.join(f'{k:.0f}' for k in self.Kmin)} D {'/'.join(f'{d:.0f}' for d in self.D)}  "
                f"{steps}")


# The experiment the whole-recording fit gets wrong: 5 bar on p1, p5 and p9 (one actuator of each
# section), 4 s each, on the arm of identify_demo's K_min and D.
LOCAL_MINIMUM_CASE = HardCase("local_minimum", (2600.0, 2000.0, 2400.0), (95.0, 105.0, 75.0), (1, 5, 9), (5.0,) * 3, (4.0,) * 3)


def small_case() -> HardCase:
    """The test suite's hard case: the first drawn case (an actuator of section 1 escapes its hump when
    section 3 snaps: the fit needs a jump) recorded 1.5 s instead of 3-5 s."""
    return dataclasses.replace(hard_cases(2)[1], name="small", durations=(1.5,) * 3)


def hard_cases(n: int, seed: int = 0) -> list[HardCase]:
    """LOCAL_MINIMUM_CASE and n - 1 cases drawn with `seed`: every K_min and D a factor FACTOR_RANGE of the
    prototype's, one actuator of each section stepped to BAR_RANGE bar, recorded DURATION_RANGE s
    (rounded to 0.1 bar and 0.1 s)."""
    rng = np.random.default_rng(seed)
    out = [LOCAL_MINIMUM_CASE][:n]
    n_sections = len(PROTOTYPE_KMIN)
    for k in range(1, n):
        kmin = tuple(float(round(v * f, -1)) for v, f in zip(PROTOTYPE_KMIN, rng.uniform(*FACTOR_RANGE, n_sections)))
        damping = tuple(float(round(v * f)) for v, f in zip(PROTOTYPE_D, rng.uniform(*FACTOR_RANGE, n_sections)))
        actuators = tuple(int(N_ACTUATORS * i + rng.integers(N_ACTUATORS) + 1) for i in range(n_sections))
        bars = tuple(float(round(b, 1)) for b in rng.uniform(*BAR_RANGE, n_sections))
        durations = tuple(float(round(d, 1)) for d in rng.uniform(*DURATION_RANGE, n_sections))
        out.append(HardCase(f"drawn{k}", kmin, damping, actuators, bars, durations, seed=k))
    return out


def record(case: HardCase, folder: Path) -> list[Path]:
    """Write the case's recordings (`identify_demo.step_experiment`) to folder/step_p{k}.csv."""
    from .identify_demo import step_experiment

    hidden = case.truth()
    arm = ContinuumArm(hidden, progress=False)
    return [step_experiment(hidden, a, folder / f"step_p{a}.csv", steps=((STEP_TIME, bar),), duration=duration,
                            noise=NOISE, seed=100 * case.seed + a, arm=arm)
            for a, bar, duration in zip(case.actuators, case.bars, case.durations)]


def check_case(case: HardCase, result: Any) -> list[str]:
    """Why the case failed (empty when it passed): the verdict's problems, then every K_min and D
    farther than TOLERANCE from the truth or outside its interval."""
    problems = list(result.problems)
    hidden = case.truth()
    for name, estimate, (low, high) in zip(result.names, result.estimate, result.interval):
        true = tunable.get(hidden, name)
        if abs(estimate / true - 1.0) > TOLERANCE:
            problems.append(f"{name}: {estimate:.5g} is {estimate / true - 1.0:+.1%} from the truth {true:.5g}")
        if not low <= true <= high:
            problems.append(f"{name}: the truth {true:.5g} is outside the 95 % interval [{low:.5g}, {high:.5g}]")
    return problems


STRATEGIES = {"whole": {"continuation": False, "jumps": 0},      # the whole recordings at once
              "windows": {"continuation": True, "jumps": 0},     # the continuation alone
              "jumps": {"continuation": True}}                   # the continuation with jumps (identify's default)


def run_case(case: HardCase, folder: Path, client: Any = None, strategy: str = "jumps",
             max_workers: int | None = None, log: Any = None, max_simulations: int | None = None):
    """Record the case into `folder` and fit it with one of STRATEGIES (`identify`'s options):
    (data, FitResult); log, max_simulations: `identify`'s (None: its default)."""
    from ..identification.identify import identify
    from ..identification.stepdata import read_step_data

    data = [read_step_data(p) for p in record(case, folder)]
    budget = {} if max_simulations is None else {"max_simulations": max_simulations}
    return data, identify(data, FIT, client=client, max_workers=max_workers, progress=False, log=log,
                          **STRATEGIES[strategy], **budget)


def worst_error(case: HardCase, result: Any) -> float:
    hidden = case.truth()
    return max(abs(e / tunable.get(hidden, n) - 1.0) for n, e in zip(result.names, result.estimate))


@contextlib.contextmanager
def _engine(args: argparse.Namespace) -> Iterator[Any]:
    """None (local worker processes), a scheduler address, or a LocalCluster of worker processes."""
    if not args.local_cluster:
        yield args.scheduler
        return
    from dask.distributed import Client, LocalCluster

    with LocalCluster(n_workers=CLUSTER_WORKERS, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        yield client


def figure(case: HardCase, folder: Path, path: Path, client: Any = None) -> Path:
    """Case `case` fitted over the whole recordings at once and the default way (jumps), one figure
    (`identify.plot_fit`) each, stacked into `path`: the verdict of each in its title."""
    from ..identification.identify import plot_fit

    panels = []
    for strategy in ("whole", "jumps"):
        data, result = run_case(case, folder, client=client, strategy=strategy)
        panels.append(plot_fit(data, result, folder / f"fit_{strategy}.png"))
        print(f"{strategy}: {result.text().splitlines()[-1]}")
    return _stack(panels, path)


def _stack(panels: list[Path], path: Path) -> Path:
    """The panels, whole then jumps, one above the other with their labels, in one palette PNG."""
    import matplotlib.image as mpimg

    from ..plotting import pyplot, write_figure

    plt = pyplot()

    images = [mpimg.imread(p) for p in panels]
    height = sum(im.shape[0] for im in images) / 110
    fig, axes = plt.subplots(len(images), 1, figsize=(images[0].shape[1] / 110, height))
    for ax, im, label in zip(axes, images, ("before: the whole recordings at once",
                                            "after: growing windows, with jumps across cliffs of the cost")):
        ax.imshow(im)
        ax.set_axis_off()
        ax.set_title(label, fontsize=11, loc="left")
    fig.tight_layout()
    return _palette(write_figure(fig, path))


def _palette(path: Path) -> Path:
    """Rewrite a PNG with an adaptive palette of FIGURE_COLORS (a quarter of the bytes of RGBA for the
    noisy scatter of the tips: the figure is kept in the repository)."""
    from PIL import Image

    with Image.open(path) as image:
        small = image.convert("RGB").quantize(colors=FIGURE_COLORS, method=Image.Quantize.FASTOCTREE)
    small.save(path, optimize=True)
    return path


def _log(line: str) -> None:
    print(f"        {line}", flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cases", type=int, default=6, help="number of cases (default %(default)s: the local-minimum case and 5 drawn)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the drawn cases (default 0)")
    parser.add_argument("--strategy", choices=sorted(STRATEGIES), default="jumps",
                        help="whole: the whole recordings at once; windows: the continuation on growing windows; "
                             "jumps (default): the continuation with jumps across cliffs of the cost")
    engine = parser.add_mutually_exclusive_group()
    engine.add_argument("--scheduler", help="Dask scheduler address (default: local worker processes)")
    engine.add_argument("--local-cluster", action="store_true",
                        help=f"a Dask LocalCluster of {CLUSTER_WORKERS} worker processes, one thread each")
    parser.add_argument("--workers", type=int, help="local worker processes (default: one per CPU)")
    parser.add_argument("--figure", type=Path, help="write the local-minimum case fitted both ways to this PNG and stop")
    parser.add_argument("--verbose", action="store_true", help="one line per window fitted")
    parser.add_argument("--only", help="run only this case (e.g. drawn2)")
    parser.add_argument("--out", type=Path, default=Path("results/identify_hard"))
    args = parser.parse_args(argv)
    with _engine(args) as client:
        if args.figure:
            print(f"wrote {figure(LOCAL_MINIMUM_CASE, args.out / 'figure', args.figure, client)}")
            return 0
        print(f"fit {FIT} from the prototype's values (strategy {args.strategy}); pass: identifiable, every estimate within "
              f"{TOLERANCE:.0%} of the truth and inside its 95 % interval")
        print(f"{'case':<13} {'truth and steps':<62} {'s^2':>6} {'worst':>7} {'sims':>5} {'time':>7}  verdict")
        failed = 0
        cases = [c for c in hard_cases(args.cases, args.seed) if args.only in (None, c.name)]
        for case in cases:
            _, result = run_case(case, args.out / case.name, client=client, strategy=args.strategy,
                                 max_workers=args.workers, log=_log if args.verbose else None)
            problems = check_case(case, result)
            failed += bool(problems)
            print(f"{case.name:<13} {case.describe():<62} {result.residual_variance:6.3g} "
                  f"{worst_error(case, result):7.2%} {result.n_simulations:5d} {result.wall_time:6.1f}s  "
                  f"{'pass' if not problems else 'FAIL: ' + problems[0]}", flush=True)
        print(f"{len(cases) - failed} of {len(cases)} cases pass")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
