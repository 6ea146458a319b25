"""Soak and churn of the FMU in one process: `make soak`, or

    continuum-arm soak [--hours H] [--cycles N] [--fmu PATH] [--json PATH]

Too long for the test suite (tests/end_to_end/test_soak.py runs it tiny). Two parts, both through fmpy's
`FMU2Slave` in this process, on the prototype's FMU (built into a temporary folder unless --fmu):

(a) Soak: the steps of the scenario `planar_bending` (Sec. 5.4: p[9] = 6 bar from 0 s,
    p[5] = 5 bar from 3.2 s, p[1] = 5 bar from 7.55 s, to 12 s), then every pressure back to 0 for
    REST s, the cycle repeated for H hours of simulated time (default 1 h: 240 cycles of 15 s) on one
    instance at h = 1/30 s. An event between two communication points acts from the next one (p[1] at
    7.5667 s). Every doStep must return fmi2OK, the FMU must log nothing at warning level or above
    (its range guards), and after every step q, dq, p_limited and the tips must be finite, each q
    within [lmin - margin, lmax + margin] (margin = LIMIT_WIDTHS / mu, beyond which the tanh law of
    Sec. 4.3 has the actuator on its stop) and each p_limited within [0, the largest command]. From the
    second cycle on, the arm repeats itself: the tips at the end of every cycle's steps (12 s, near
    their static equilibrium) are compared with the second cycle's (the first starts from exact rest,
    the others from where the last rest left the arm): at most DRIFT_BOUND apart.
(b) Churn: N cycles of load, instantiate, initialize, CHURN_STEPS steps with p[9] = 6 bar, terminate,
    free (fmpy's `freeInstance` also unloads the library: a new `FMU2Slave` each cycle, as
    `fmpy.simulate_fmu` does). Every call must return fmi2OK and every cycle must give the first
    cycle's tip to the last bit. The resident memory (/proc/self/statm) is sampled every SAMPLE cycles.

Exit status 0 if everything held and the resident memory grew by at most RSS_BOUND_MB after the
warm-up (WARMUP cycles), both from the warm-up sample to the last and as the least-squares slope per
1000 cycles; 1 otherwise, with what failed.

What the memory does (measured with `continuum-arm soak --hours 0.01 --cycles 1000 --fmu F`, the
prototype's FMUs): the first 100 cycles add 2.6 MB (the pythonfmu FMU; the standalone's 1.2 MB: the
allocator's arenas, Python's caches), then the pythonfmu FMU grows by 2.8 MB per 1000 cycles, the
standalone FMU by 2.1 MB, with +-1 MB of noise. Of the pythonfmu FMU's, 0.84 kB a cycle (12 allocated
blocks) is pythonfmu 0.7.0's own, which the FMU cannot release: each fmi2Instantiate (findClass and
the PySlaveInstance constructor, in its PySlaveInstance.cpp) keeps the list it makes of the slave
class's __mro__ [ContinuumArmSlave, Fmi2Slave, ABC, object], the repr of each of the four and its
UTF-8 bytes, the bytes of the class's name and the string of the resources folder it inserts into
sys.path. The rest, as with the standalone FMU, is not memory in use: glibc's heap in use grows by
0.04 kB a cycle and Python's allocated blocks by pythonfmu's 12 alone (mallinfo2,
sys.getallocatedblocks). Until the FMU's entry module became two imports (fmu/builder.py
`ENTRY_SOURCE`), pythonfmu's list also kept a new slave class a cycle, with its functions and their
code: 35 MB per 1000 cycles. The bound, 10 MB per 1000 cycles (10 kB a cycle), is 12 times
pythonfmu's part, and 58 times below what one instance left behind a cycle costs (0.58 MB, measured
with instances never freed): a leak of ours of a tenth of an instance fails it. The churn unpacks the
FMU once; a host that unpacks it into a new folder for each load (fmpy's `simulate_fmu`) loads its
slave library once all the same (fmu/slave.py `slave_library`).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from ctypes import Array, byref
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..names import tips

H = 1.0 / 30.0             # s, communication step (the paper's 30 Hz)
SCENARIO = "planar_bending"
REST = 3.0                 # s, every pressure 0 after the scenario's 12 s, before the next cycle
LIMIT_WIDTHS = 6.0         # margin beyond the length limits, in units of 1/mu (tanh(6) = 1 - 1.2e-5)
CHURN_STEPS = 8            # doSteps per churn cycle
CHURN_INPUT, CHURN_PRESSURE, CHURN_OUTPUT = "p[9]", 6.0, "tip[3].x"
SAMPLE = 50                # cycles between two RSS samples
WARMUP = 100               # cycles, before the RSS baseline
RSS_BOUND_MB = 10.0        # MB per 1000 cycles after the warm-up (module docstring)
# m, the tips at the end of a cycle's steps against the second cycle's: the bound of the tips' deviation
# from a tight-tolerance run (tests/model/test_simulation.py). Each cycle starts from where the last one's rest
# left the arm, a few um from rest and still moving (dq ~ 14 mm/s after 3 s; it settles to 1e-6 m/s in
# ~20 s), and the solver's steps differ with it: measured 1e-8 - 1e-7 m from cycle to cycle.
DRIFT_BOUND = 1e-5
P_SLACK = 1e-9             # bar, rounding of the rate limiter's output
LOG_LEVELS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


@dataclass
class Figures:
    """What a run measured (printed, and written by --json)."""

    fmu: str = ""
    soak_cycle_s: float = 0.0
    soak_simulated_s: float = 0.0
    soak_steps: int = 0
    soak_wall_s: float = 0.0
    soak_drift_m: float = math.nan          # largest tip difference against the second cycle
    soak_q_range_m: tuple = (math.nan, math.nan)
    churn_cycles: int = 0
    churn_wall_s: float = 0.0
    rss_samples: list = field(default_factory=list)   # [cycle, MB] after that many cycles; cycle 0: before
    rss_warmup_mb: float = math.nan
    rss_end_mb: float = math.nan
    rss_growth_mb: float = math.nan                  # end - warm-up
    rss_slope_mb_per_1000: float = math.nan
    failures: list = field(default_factory=list)


# ----------------------------------------------------------------------------------- the FMU in fmpy

def rss_mb() -> float:
    """Resident memory of this process (MB), from /proc/self/statm."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


class Instance:
    """One FMU2Slave instance whose calls return their FMI status instead of raising; the log collected."""

    def __init__(self, fmu: "Fmu", name: str = "soak"):
        from fmpy.fmi2 import FMU2Slave

        self.fmu = fmu
        self.slave = FMU2Slave(guid=fmu.md.guid, unzipDirectory=fmu.folder,
                               modelIdentifier=fmu.md.coSimulation.modelIdentifier, instanceName=name)
        self._raw = self.slave._functions  # the ctypes functions: fmpy's wrappers raise on a status > Warning
        self.slave.instantiate(callbacks=fmu.callbacks, loggingOn=True)
        self.calls: list[tuple[str, int]] = []

    def call(self, name: str, *args) -> int:
        status = int(self._raw[name](self.slave.component, *args))
        if status != 0:
            self.calls.append((name, status))
        return status

    def setup(self, start_values: dict[str, float]) -> int:
        from fmpy.fmi2 import fmi2False, fmi2Real, fmi2ValueReference

        worst = self.call("fmi2SetupExperiment", fmi2False, 0.0, 0.0, fmi2False, 0.0)
        worst = max(worst, self.call("fmi2EnterInitializationMode"))
        if start_values:
            vrs = [self.fmu.vr[name] for name in start_values]
            worst = max(worst, self.call("fmi2SetReal", (fmi2ValueReference * len(vrs))(*vrs), len(vrs),
                                         (fmi2Real * len(vrs))(*start_values.values())))
        return max(worst, self.call("fmi2ExitInitializationMode"))

    def set(self, values: dict[str, float]) -> int:
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference

        vrs = [self.fmu.vr[name] for name in values]
        return self.call("fmi2SetReal", (fmi2ValueReference * len(vrs))(*vrs), len(vrs),
                         (fmi2Real * len(vrs))(*values.values()))

    def get(self, vrs) -> tuple[int, np.ndarray]:
        from fmpy.fmi2 import fmi2Real

        out = (fmi2Real * len(vrs))()
        status = self.call("fmi2GetReal", vrs, len(vrs), out)
        return status, np.frombuffer(out, dtype=float).copy()

    def step(self, t: float, h: float) -> int:
        from fmpy.fmi2 import fmi2True

        return self.call("fmi2DoStep", t, h, fmi2True)

    def free(self) -> int:
        status = self.call("fmi2Terminate")
        self.slave.freeInstance()  # fmi2FreeInstance, then the library is unloaded
        return status


class Fmu:
    """An FMU unpacked once (into `folder`), its value references, and one logger for every instance."""

    def __init__(self, path: Path, folder: Path):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
        from fmpy.fmi1 import calloc, free

        self.path = Path(path)
        self.md = read_model_description(str(path))
        self.folder = extract(str(path), unzipdir=str(folder))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.start = {v.name: float(v.start) for v in self.md.modelVariables
                      if v.start is not None and v.causality in ("parameter", "input")}
        self.log: list[tuple[int, str]] = []  # (status, message) of every message at warning or above
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(self._logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:  # formats the message's printf arguments, as fmpy.simulate_fmu does
            from fmpy.logging import addLoggerProxy
            addLoggerProxy(byref(callbacks))
        except Exception:
            pass
        self.callbacks = callbacks  # kept alive as long as the instances that use it

    def _logger(self, env, instance, status, category, message):
        if status >= 1:
            self.log.append((int(status), message.decode(errors="replace") if isinstance(message, bytes)
                             else str(message)))

    def vrs(self, names) -> Array:
        from fmpy.fmi2 import fmi2ValueReference

        return (fmi2ValueReference * len(names))(*(self.vr[n] for n in names))

    def n_sections(self) -> int:
        return sum(1 for n in self.vr if n.startswith("tip[") and n.endswith("].x"))


def _failure(figures: Figures, fmu: Fmu, inst: Instance | None, what: str) -> None:
    calls = "; ".join(f"{name} -> {LOG_LEVELS[s] if 0 <= s < len(LOG_LEVELS) else s}"
                      for name, s in (inst.calls[-3:] if inst else []))
    log = "\n    ".join(f"[{LOG_LEVELS[s]}] {m[:2000]}" for s, m in fmu.log[-5:])
    figures.failures.append(what + (f" (calls: {calls})" if calls else "")
                            + (f"\n    FMU log:\n    {log}" if log else ""))


# ------------------------------------------------------------------------------------------ (a) soak

@dataclass(frozen=True)
class Cycle:
    """One soak cycle on the grid of h: planar_bending's events, then every pressure 0 for the rest."""

    steps: int                             # doSteps per cycle
    release: int                           # the step from which the pressures are 0 (the scenario's end)
    changes: dict[int, dict[str, float]]   # step index in the cycle -> inputs set from its start on


def soak_cycle(h: float = H, rest: float = REST) -> Cycle:
    from ..scenarios import load_scenario

    scenario = load_scenario(SCENARIO)
    release = round(scenario.stop_time / h)
    changes: dict[int, dict[str, float]] = {}
    for e in scenario.events:  # from the first communication point at or after the event on
        changes.setdefault(math.ceil(e.time / h - 1e-6), {})[e.input] = float(e.value)
    changes.setdefault(release, {}).update({e.input: 0.0 for e in scenario.events})
    return Cycle(release + round(rest / h), release, changes)


def soak(fmu: Fmu, hours: float, figures: Figures, start_values: dict[str, float], progress: bool) -> None:
    from tqdm import tqdm

    n = fmu.n_sections()
    dof = 3 * n
    names = ([f"q[{k + 1}]" for k in range(dof)] + [f"dq[{k + 1}]" for k in range(dof)]
             + [f"p_limited[{k + 1}]" for k in range(dof)]
             + tips(n))
    vrs = fmu.vrs(names)
    values = {**fmu.start, **start_values}
    lmin = np.array([values[f"section[{k // 3 + 1}].lmin"] for k in range(dof)])
    lmax = np.array([values[f"section[{k // 3 + 1}].lmax"] for k in range(dof)])
    margin = LIMIT_WIDTHS / values["mu"]
    cyc = soak_cycle()
    per_cycle, changes = cyc.steps, cyc.changes
    p_top = max(v for c in changes.values() for v in c.values())
    total = round(hours * 3600.0 / H)
    figures.soak_cycle_s = per_cycle * H
    inst = Instance(fmu)
    if inst.setup(start_values) != 0:
        return _failure(figures, fmu, inst, "soak: initialization failed")
    reference = None  # the tips at the end of the second cycle's steps
    q_lo, q_hi, drift = math.inf, -math.inf, 0.0
    start = time.perf_counter()
    bar = tqdm(total=total, desc="soak", unit="step", disable=not progress, mininterval=1.0,
               file=sys.stderr)
    k = 0
    try:
        for k in range(total):
            cycle, j = divmod(k, per_cycle)
            if j in changes and inst.set(changes[j]) != 0:
                return _failure(figures, fmu, inst, f"soak: setReal at t = {k * H:.4f} s failed")
            if inst.step(k * H, H) != 0:
                return _failure(figures, fmu, inst, f"soak: doStep(t = {k * H:.4f} s) did not return fmi2OK")
            status, y = inst.get(vrs)
            if status != 0 or not np.all(np.isfinite(y)):
                return _failure(figures, fmu, inst, f"soak: outputs at t = {(k + 1) * H:.4f} s not finite: "
                                f"{dict(zip(names, y.tolist()))}")
            q, p = y[:dof], y[2 * dof:3 * dof]
            q_lo, q_hi = min(q_lo, float(q.min())), max(q_hi, float(q.max()))
            bad = np.flatnonzero((q < lmin - margin) | (q > lmax + margin))
            if bad.size:
                i = bad[0]
                return _failure(figures, fmu, inst, f"soak: at t = {(k + 1) * H:.4f} s q[{i + 1}] = {q[i]:.6g} m "
                                f"is outside [{lmin[i] - margin:g}, {lmax[i] + margin:g}] m")
            if np.any(p < -P_SLACK) or np.any(p > p_top + P_SLACK):
                return _failure(figures, fmu, inst, f"soak: at t = {(k + 1) * H:.4f} s p_limited = {p.tolist()} "
                                f"outside [0, {p_top}] bar")
            if fmu.log:
                return _failure(figures, fmu, inst, f"soak: the FMU logged a warning or an error by t = "
                                f"{(k + 1) * H:.4f} s")
            if j == cyc.release - 1 and cycle >= 1:
                if reference is None:
                    reference = y[3 * dof:]
                drift = max(drift, float(np.abs(y[3 * dof:] - reference).max()))
            bar.update()
        k = total
    finally:
        bar.close()
        figures.soak_steps = k
        figures.soak_simulated_s = k * H
        figures.soak_wall_s = time.perf_counter() - start
        figures.soak_drift_m = drift if reference is not None else math.nan
        figures.soak_q_range_m = (q_lo, q_hi)
        inst.free()
    if drift > DRIFT_BOUND:
        figures.failures.append(f"soak: the tips of a cycle differ from the second cycle's by {drift:.3g} m "
                                f"(bound {DRIFT_BOUND:g} m): the repeated cycle drifts")


# ----------------------------------------------------------------------------------------- (b) churn

def churn(fmu: Fmu, cycles: int, figures: Figures, start_values: dict[str, float], progress: bool,
          sample: int = SAMPLE) -> None:
    from tqdm import tqdm

    out_vr = fmu.vrs([CHURN_OUTPUT])
    expected = None
    figures.rss_samples = [[0, rss_mb()]]
    start = time.perf_counter()
    bar = tqdm(total=cycles, desc="churn", unit="cycle", disable=not progress, mininterval=1.0, file=sys.stderr)
    try:
        for c in range(1, cycles + 1):
            inst = Instance(fmu, name=f"churn{c}")
            ok = inst.setup(start_values) == 0 and inst.set({CHURN_INPUT: CHURN_PRESSURE}) == 0
            for k in range(CHURN_STEPS):
                ok = ok and inst.step(k * H, H) == 0
            status, y = inst.get(out_vr)
            ok = ok and status == 0
            ok = inst.free() == 0 and ok
            if not ok:
                return _failure(figures, fmu, inst, f"churn: cycle {c}: a call did not return fmi2OK")
            if expected is None:
                expected = float(y[0])
            elif float(y[0]) != expected:
                return _failure(figures, fmu, None, f"churn: cycle {c}: {CHURN_OUTPUT} = {y[0]!r}, the first "
                                f"cycle gave {expected!r}")
            if fmu.log:
                return _failure(figures, fmu, None, f"churn: cycle {c}: the FMU logged a warning or an error")
            if c % sample == 0 or c == cycles:
                figures.rss_samples.append([c, rss_mb()])
            figures.churn_cycles = c
            bar.update()
    finally:
        bar.close()
        figures.churn_wall_s = time.perf_counter() - start


def rss_verdict(samples: list, warmup: int, bound_mb: float) -> tuple[dict, list[str]]:
    """(figures, problems) of RSS samples [[cycle, MB], ...]: baseline the first sample at or after `warmup`.

    Problems: the growth from that sample to the last, or the least-squares slope over the samples from
    it on (per 1000 cycles), above `bound_mb`. Fewer than two samples after the warm-up: no verdict.
    """
    after = [(c, mb) for c, mb in samples if c >= warmup]
    figures = {"rss_warmup_mb": math.nan, "rss_end_mb": samples[-1][1] if samples else math.nan,
               "rss_growth_mb": math.nan, "rss_slope_mb_per_1000": math.nan}
    if len(after) < 2:
        return figures, []
    cycles, mb = np.array(after, dtype=float).T
    slope = float(np.polyfit(cycles, mb, 1)[0]) * 1000.0
    growth = float(mb[-1] - mb[0])
    figures.update(rss_warmup_mb=float(mb[0]), rss_end_mb=float(mb[-1]), rss_growth_mb=growth,
                   rss_slope_mb_per_1000=slope)
    problems = []
    if growth > bound_mb:
        problems.append(f"churn: resident memory grew by {growth:.2f} MB from cycle {int(cycles[0])} to "
                        f"{int(cycles[-1])} (bound {bound_mb:g} MB)")
    if slope > bound_mb:
        problems.append(f"churn: resident memory grows by {slope:.2f} MB per 1000 cycles after cycle "
                        f"{int(cycles[0])} (bound {bound_mb:g} MB)")
    return figures, problems


# ---------------------------------------------------------------------------------------- the report

def report(f: Figures, warmup: int, bound: float) -> str:
    lines = [f"FMU: {f.fmu}"]
    if f.soak_steps:
        lo, hi = f.soak_q_range_m
        lines.append(f"soak: {f.soak_simulated_s:.1f} s simulated ({f.soak_simulated_s / 3600:.3f} h, "
                     f"{f.soak_steps} doSteps of 1/30 s, {f.soak_simulated_s / f.soak_cycle_s:.1f} cycles of "
                     f"{f.soak_cycle_s:g} s) in {f.soak_wall_s:.1f} s of wall time "
                     f"({f.soak_simulated_s / max(f.soak_wall_s, 1e-9):.1f} x real time); q within "
                     f"[{lo * 1e3:.3f}, {hi * 1e3:.3f}] mm; tips against the second cycle: "
                     + (f"{f.soak_drift_m:.3g} m" if math.isfinite(f.soak_drift_m) else "- (under 3 cycles)"))
    if f.churn_cycles:
        lines.append(f"churn: {f.churn_cycles} load/instantiate/initialize/{CHURN_STEPS} steps/terminate/free "
                     f"cycles in {f.churn_wall_s:.1f} s ({1e3 * f.churn_wall_s / f.churn_cycles:.1f} ms a cycle)")
        lines.append(f"  RSS: {f.rss_samples[0][1]:.1f} MB before the churn, {f.rss_warmup_mb:.1f} MB at the warm-up "
                     f"(cycle {warmup}), {f.rss_end_mb:.1f} MB at the end; growth after the warm-up "
                     f"{f.rss_growth_mb:+.2f} MB, slope {f.rss_slope_mb_per_1000:+.2f} MB per 1000 cycles "
                     f"(bound {bound:g} MB)")
        lines.append("  samples (cycle: MB): " + ", ".join(f"{c}: {mb:.1f}" for c, mb in f.rss_samples))
    lines += [f"FAILED: {x}" for x in f.failures] or ["OK"]
    return "\n".join(lines)


def parse_set(items) -> dict[str, float]:
    out = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        try:
            if not sep:
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            raise ValueError(f"--set {item!r}: expected NAME=VALUE, VALUE a number") from None
    return out


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The options of the soak (``continuum-arm soak``, ``python -m continuum_arm.tools.soak``)."""
    ap.add_argument("--hours", type=float, default=1.0, help="simulated time of the soak, h (default %(default)s)")
    ap.add_argument("--cycles", type=int, default=1000, help="churn cycles (default %(default)s)")
    ap.add_argument("--fmu", type=Path, help="the FMU (default: the prototype's, built into a temporary folder)")
    ap.add_argument("--warmup", type=int, default=WARMUP,
                    help="churn cycles before the RSS baseline (default %(default)s)")
    ap.add_argument("--sample", type=int, default=SAMPLE, help="churn cycles between RSS samples (default %(default)s)")
    ap.add_argument("--rss-bound", type=float, default=RSS_BOUND_MB,
                    help="MB of RSS growth allowed after the warm-up, per 1000 cycles (default %(default)s)")
    ap.add_argument("--set", action="append", metavar="NAME=VALUE",
                    help="a start value of the FMU, repeatable (default: none, the FMU's start values)")
    ap.add_argument("--json", type=Path, help="also write the figures to this JSON file (default: none)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    """The soak and the churn of `add_arguments`'s options; prints the report; the exit status."""
    if args.hours < 0 or args.cycles < 0 or args.sample < 1:
        raise ValueError(f"--hours {args.hours:g}, --cycles {args.cycles}, --sample {args.sample}: expected "
                         "--hours and --cycles >= 0, --sample >= 1")
    start_values = parse_set(args.set)
    figures = Figures()
    with tempfile.TemporaryDirectory(prefix="continuum_arm_soak_") as tmp:
        path = args.fmu
        if path is None:
            from ..fmu.builder import build_fmu
            from ..model.parameters import ArmParameters

            path = build_fmu(Path(tmp) / "ContinuumArm.fmu", ArmParameters.prototype())
        figures.fmu = str(path) if args.fmu else "the prototype's, built into a temporary folder"
        fmu = Fmu(path, Path(tmp) / "unpacked")
        unknown = sorted(set(start_values) - set(fmu.start))
        if unknown:
            raise ValueError(f"--set: {', '.join(unknown)}: not a parameter or input of {path}")
        progress = not args.no_progress
        parts = [("soak", lambda: soak(fmu, args.hours, figures, start_values, progress), args.hours > 0),
                 ("churn", lambda: churn(fmu, args.cycles, figures, start_values, progress, args.sample),
                  args.cycles > 0)]
        for name, run, wanted in parts:
            if wanted and not figures.failures:  # no churn after a failed soak
                try:
                    run()
                except Exception as err:  # e.g. fmpy's "Failed to instantiate model"
                    _failure(figures, fmu, None, f"{name}: {type(err).__name__}: {err}")
        if figures.churn_cycles:
            rss, problems = rss_verdict(figures.rss_samples, min(args.warmup, args.cycles), args.rss_bound)
            for key, value in rss.items():
                setattr(figures, key, value)
            if not figures.failures:
                figures.failures += problems
    print(report(figures, min(args.warmup, args.cycles), args.rss_bound), flush=True)
    if args.json:
        args.json.write_text(json.dumps(asdict(figures), indent=1), encoding="utf-8")
    return 1 if figures.failures else 0


def exit_without_finalizing(code: int) -> None:
    """Leave the process with `code`, flushing the output but skipping the interpreter's finalization:
    pythonfmu 0.7.0 can corrupt the heap when a process that ran its FMUs finalizes (docs/reliability.md, "Known
    issues"; tests/conftest.py)."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m continuum_arm.tools.soak", description=__doc__.split("\n\n")[0])
    add_arguments(ap)
    try:
        return run(ap.parse_args(argv))
    except ValueError as err:
        ap.error(str(err))


if __name__ == "__main__":
    exit_without_finalizing(main())
