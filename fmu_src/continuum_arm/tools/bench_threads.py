"""Benchmark: `python -m continuum_arm.tools.bench_threads [--jobs 8] [--threads 4] [--duration 1]` prints what
thread safety costs, each figure beside its baseline measured in the same run.

1. A batch of `SimulationJob`s (the prototype, one parameter set, a different pressure step each) on a
   pool of threads, as a Dask worker runs its tasks: with an arm per thread (`batch.cached_arm`, what the
   batch layer does) and with one arm per parameter set shared by the threads behind a lock (the
   alternative), the first batch on fresh threads (arms built) and the next one (arms kept). Baseline:
   the same batch on one thread. Both must give bitwise the results of the baseline (exit status 1 if not).
2. The guard that every compiled call passes (`binding.Model.run`), against the forward dynamics it
   guards (`binding.Model.forward_dynamics`, as the scipy integrators call it; CVODE's own calls inside
   an advance pass it once per advance).
"""
from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..model.parameters import ArmParameters
from ..simulation import batch
from .bench_measure import OUTPUT_INTERVAL, per_call

REPEATS = 3          # batches are timed best of this many
MIN_TIME = 0.3       # s, each round of a per-call timing (bench_measure.per_call)
STEP_TIME = 0.05     # s, when the pressure steps of the jobs start
STEP_RANGE = (3.0, 6.0)   # bar, the steps of the jobs, spread over this range


def step_jobs(n_jobs: int, duration: float) -> list[batch.SimulationJob]:
    """n_jobs pressure steps of the prototype (actuator j mod 9, amplitudes across STEP_RANGE), sampled
    at the FMU's 30 Hz for `duration` s."""
    params = ArmParameters.prototype()
    t = np.arange(0.0, duration + OUTPUT_INTERVAL / 2, OUTPUT_INTERVAL)
    n = params.n_dof
    jobs = []
    for j, bar in enumerate(np.linspace(*STEP_RANGE, n_jobs)):
        p = np.zeros((t.size, n))
        p[t >= STEP_TIME, j % n] = bar
        jobs.append(batch.SimulationJob(json.dumps(params.to_dict()), t, np.zeros(n), np.zeros((t.size, n)), p,
                                        label=f"p[{j % n + 1}] = {bar:.2f} bar"))
    return jobs


@functools.lru_cache(maxsize=batch.ARMS_PER_THREAD)
def shared_arm(params_json: str, order: int):
    """The alternative to `batch.cached_arm`: one arm per parameter set for every thread, with its lock."""
    return batch._build_arm(params_json, order), threading.Lock()


@dataclass(frozen=True)
class LockedJob:
    """A SimulationJob on the shared arm of its parameter set, holding the arm's lock while it runs."""

    job: batch.SimulationJob

    def __call__(self):
        arm, lock = shared_arm(self.job.params_json, self.job.order)
        with lock:
            return self.job.run(arm)


def batch_seconds(jobs, threads: int) -> tuple[float, float, float, list]:
    """(first, next) wall seconds of the batch on a fresh pool of `threads` threads, best of REPEATS; the
    CPUs this process kept busy meanwhile (its CPU time over the wall time); the results of the last batch."""
    first = later = np.inf
    wall = cpu = 0.0
    for _ in range(REPEATS):
        shared_arm.cache_clear()
        with ThreadPoolExecutor(threads) as pool:   # fresh threads: no arm kept from before
            for k in range(2):
                start, start_cpu = time.perf_counter(), time.process_time()
                results = batch.run_many(jobs, pool)
                elapsed = time.perf_counter() - start
                wall, cpu = wall + elapsed, cpu + time.process_time() - start_cpu
                first, later = (min(first, elapsed), later) if k == 0 else (first, min(later, elapsed))
    return first, later, cpu / wall, results


def identical(results, reference) -> bool:
    return all(np.array_equal(getattr(r, name), getattr(ref, name))
               for r, ref in zip(results, reference, strict=True) for name in ("q", "dq", "tips"))


def batch_figures(n_jobs: int, threads: int, duration: float) -> bool:
    """Prints the batch timings; True when every variant gave the baseline's results bitwise."""
    jobs = step_jobs(n_jobs, duration)
    cpus, load = os.cpu_count() or 1, os.getloadavg()[0]
    print(f"{n_jobs} jobs of {duration:g} s (the prototype, one parameter set) on {threads} threads, "
          f"{cpus} CPUs (load average {load:.1f}), best of {REPEATS}")
    if load > cpus - 1:
        print("  (less than one CPU free beside this run: the threads cannot run at once, the figures below "
              "cannot show what they gain)")
    base_first, base_later, base_cpus, reference = batch_seconds(jobs, 1)
    print(f"  {'':26s} {'first batch':>12s} {'next batch':>12s} {'CPUs busy':>10s}")
    print(f"  {'one thread (baseline)':26s} {base_first:11.3f}s {base_later:11.3f}s {base_cpus:10.2f}")
    rows, same = {}, True
    for name, variant in (("an arm per thread", jobs), ("one arm behind a lock", [LockedJob(j) for j in jobs])):
        first, later, cpus_busy, results = batch_seconds(variant, threads)
        rows[name] = first, later
        same &= identical(results, reference)
        print(f"  {name:26s} {first:11.3f}s {later:11.3f}s {cpus_busy:10.2f}   "
              f"({base_first / first:.2f}x, {base_later / later:.2f}x the baseline's speed)")
    (own_first, own_later), (lock_first, lock_later) = rows.values()
    print(f"  an arm per thread / one arm behind a lock: {own_first / lock_first:.2f} (first batch), "
          f"{own_later / lock_later:.2f} (next batch) of the time")
    print(f"  results bitwise equal to the baseline's: {'yes' if same else 'NO'}")
    build = min(_seconds(lambda: batch._build_arm(jobs[0].params_json, jobs[0].order)) for _ in range(REPEATS))
    print(f"  an arm per thread costs one build per thread and parameter set: {build * 1e3:.1f} ms for the "
          f"prototype; the lock runs one job at a time")
    return same


def _seconds(f) -> float:
    start = time.perf_counter()
    f()
    return time.perf_counter() - start


def guard_figures() -> None:
    """Prints the guard's cost per call beside that of the forward dynamics (two poses alternating, so
    that the kernel reuses nothing of the last call)."""
    arm = batch._build_arm(json.dumps(ArmParameters.prototype().to_dict()), 11)
    model, n = arm.kernel, arm.n_dof
    rng = np.random.default_rng(0)
    params = arm.params
    qs = [np.ascontiguousarray(rng.uniform(params.per_actuator("lmin"), params.per_actuator("lmax")))
          for _ in range(2)]
    dq, tau = rng.uniform(-0.2, 0.2, n), rng.uniform(-20.0, 20.0, n)
    k = [0]

    def dynamics():
        k[0] ^= 1
        model.forward_dynamics(qs[k[0]], dq, tau)

    guard = per_call(lambda: model.run(int), MIN_TIME) - per_call(lambda: int(), MIN_TIME)
    dynamics_time = per_call(dynamics, MIN_TIME)
    print(f"the guard of a compiled call (binding.Model.run): {guard * 1e9:.0f} ns per call, "
          f"{100 * guard / dynamics_time:.1f} % of the prototype's forward dynamics through binding.Model "
          f"({dynamics_time * 1e6:.1f} us per call)")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--jobs", type=int, default=8, help="jobs in the batch (default 8)")
    parser.add_argument("--threads", type=int, default=4, help="threads of the pool (default 4)")
    parser.add_argument("--duration", type=float, default=1.0, help="s simulated per job (default 1)")
    args = parser.parse_args(argv)
    same = batch_figures(args.jobs, args.threads, args.duration)
    guard_figures()
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
