"""Identify arm parameters from recorded step responses: weighted nonlinear least squares on the tips.

Sec. 4.3 of the paper could not derive the actuators' stiffness K_min (the stiffness law, Eq. 56) and
damping D (Eq. 58) from mechanics: it stepped each actuator by 5 bar, filmed the section tips and tuned
K_min and D by hand until the simulation matched. `identify` does that tuning as a fit:

- residuals: (simulated - measured) / tip_sigma for every measured tip coordinate of every data file
  (`stepdata`), each file simulated with its own inputs and start pose (`simulation.simulate`);
- unknowns: theta = log(x / x_start) of the named parameters x (`tunable`: Kmin, D, m, Ixx, lmax per
  section, A per actuator, Kmax, mu). All of them are positive in a valid `ArmParameters` (its
  validation asks Kmin, D, A, Kmax, mu >= 0, m, Ixx > 0, and lmax > lmin >= 0 for the prototype's
  lmin = 0), so the log keeps every candidate valid and makes the steps relative; each may move at most
  a factor `MAX_FACTOR` from its start, and lmax stays above lmin;
- solver: `scipy.optimize.least_squares` (trust-region reflective) with a forward-difference Jacobian
  whose columns, like the data files, are simulated in parallel through `batch.run_many`;
- continuation: the fit runs on windows of the recordings that grow from FIRST_WINDOW s after each
  file's first input change by WINDOW_GROWTH to the whole, each from the last one's estimate. A step
  that passes the slow region near a length limit (Eq. 56) settles one way or another with the
  parameters (an actuator escapes over the hump of its elastic force or stays caught), so the cost
  of the whole recording has cliffs between valleys; the early windows are smoother, and where a
  window's local fit still leaves more misfit than the noise, `_jump` tries each parameter alone at
  JUMP_FACTORS of its estimate (one batch) and jumps across the cliff to a lower valley;
- a budget: MAX_SIMULATIONS simulations (every window, evaluation and Jacobian column);
- uncertainty and verdict (`fit_verdict`): cov = s^2 (J^T J)^-1 at the optimum from the SVD of J,
  standard errors, 95 % intervals in log scale (so positive), the correlation matrix; the fit is
  ``identifiable`` only when the optimizer converged, the model explains the data (s^2 and each
  file's RMS within the chi-square bounds of the assumed noise) and the data determine every
  parameter (e.g. not A and K_min from the rest poses after one step size: only their ratio is seen).
"""
from __future__ import annotations

import json
import math
import re
import time
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy import optimize, stats

from ..model.parameters import ArmParameters
from ..names import AXES
from ..simulation import batch
from . import fit_verdict, tunable
from .stepdata import StepData, read_step_data

__all__ = ["FitResult", "identify", "plot_fit", "run_identify"]

TIP_SIGMA = 1e-3       # m, standard deviation of a measured tip coordinate (about a two-camera system's)
MAX_FACTOR = 100.0     # an estimate stays within a factor 100 of its start (bounds of the log parameters)
FD_STEP = 1e-3         # forward-difference step of the Jacobian in log parameters (0.1 % of the value)
XTOL = 1e-5            # stop when a step changes the parameters by less than ~1e-5 of their values ...
FTOL = 1e-5            # ... or the cost (chi^2 / 2, about n / 2) by less than 1e-5 of it: ~0.01 for the
                       # thousands of residuals of a fit, far below the 1/2 of one standard error
FIT_RTOL = 1e-8        # solver tolerances of the fit's simulations: their error must sit well below the
FIT_ATOL = 1e-10       # FD_STEP-sized changes of the tips (~1e-4 m), and below the 1e-3 m noise
MAX_EVALUATIONS = 50   # least-squares evaluations of the residuals per window before the optimizer gives up
MAX_SIMULATIONS = 3000  # default budget of a fit: simulations of every window, evaluation and Jacobian column
FIRST_WINDOW = 0.5     # s after a file's first input change: the span its first window of the continuation fits
WINDOW_GROWTH = 2.0    # each next window spans this many times the previous one, until the whole recording
JUMP_FACTORS = (0.7, 0.85, 1.18, 1.43)  # after a window's local fit that does not explain the window, each
                       # parameter alone is tried at these factors of its estimate (`_jump`): a jump across a
                       # cliff of the cost to a lower valley
MAX_JUMPS = 4          # jumps per window, each followed by a new local fit
JUMP_GAIN = 0.01       # a jump is taken when it lowers chi^2 by more than this fraction
CONFIDENCE = 0.95      # level of the reported intervals
TITLE_NAMES = 6        # the figure's title lists the fitted parameters up to this many
TITLE_HEIGHT = 0.55    # inches kept free for the figure's title (two lines: the fit and its verdict)
_LMAX = re.compile(r"^section\[([0-9]+)\]\.lmax$")


@dataclass
class FitResult:
    """Outcome of `identify`; `to_dict` is the report written next to the fitted parameters."""

    params: ArmParameters            # the base with the estimates in
    names: list[str]                 # the fitted parameters (indexed names, `tunable`)
    units: list[str]
    start: np.ndarray                # their start values (from the base)
    estimate: np.ndarray
    std_error: np.ndarray            # inf where J is rank deficient
    interval: np.ndarray             # (p, 2) CONFIDENCE interval, from log scale
    correlation: np.ndarray          # (p, p), NaN where undefined
    singular_values: np.ndarray      # of the weighted Jacobian in log parameters
    residual_variance: float         # s^2 = sum r^2 / (n - p), r in units of tip_sigma
    rms_before: dict[str, float]     # m, RMS tip error per data file and "all", at the start
    rms_after: dict[str, float]      # m, the same at the estimate
    n_residuals: int
    n_simulations: int
    wall_time: float                 # s
    iterations: int                  # residual evaluations of least_squares (every window)
    solver_message: str
    solver_status: int               # least_squares' status in the last window; -2: the budget was spent
    final_step: float                # largest change of a log parameter in the last accepted step
    gradient: float                  # |J^T r|_inf at the estimate (r, J in units of tip_sigma)
    open_step: np.ndarray            # Gauss-Newton step still open, in standard errors (`fit_verdict`)
    verdict: fit_verdict.Verdict
    windows: list[dict[str, Any]]    # the continuation's windows: span (s, None: whole), simulations, message
    tips_before: list[np.ndarray] = field(repr=False, default_factory=list)  # (n_t, N, 3) per file
    tips_after: list[np.ndarray] = field(repr=False, default_factory=list)

    @property
    def identifiable(self) -> bool:
        """Converged, explains the data, determines every parameter (`fit_verdict`)."""
        return self.verdict.identifiable

    @property
    def problems(self) -> list[str]:
        return self.verdict.problems

    @property
    def exit_code(self) -> int:
        return self.verdict.exit_code

    def to_dict(self) -> dict[str, Any]:
        def finite(x):
            return [None if not np.isfinite(v) else float(v) for v in np.ravel(x)]

        return {
            "parameters": [{"name": n, "unit": u, "start": float(s), "estimate": float(e),
                            "std_error": finite([se])[0], f"interval_{int(CONFIDENCE * 100)}": finite(ci),
                            "open_step_in_std_errors": float(o)}
                           for n, u, s, e, se, ci, o in zip(self.names, self.units, self.start, self.estimate,
                                                            self.std_error, self.interval, self.open_step)],
            "correlation": [finite(row) for row in self.correlation],
            "identifiable": self.identifiable,
            "problems": self.problems,
            "verdict": self.verdict.to_dict(),
            "singular_values": finite(self.singular_values),
            "residual_variance": self.residual_variance,
            "rms_tip_error_before_m": self.rms_before,
            "rms_tip_error_after_m": self.rms_after,
            "n_residuals": self.n_residuals,
            "n_simulations": self.n_simulations,
            "wall_time_s": self.wall_time,
            "iterations": self.iterations,
            "solver_message": self.solver_message,
            "solver_status": self.solver_status,
            "final_step": self.final_step,
            "gradient": self.gradient,
            "windows": self.windows,
        }

    def text(self) -> str:
        """The report as text (estimates, intervals, correlation, RMS errors, cost, verdict)."""
        pct = int(CONFIDENCE * 100)
        w = max(len("parameter"), *(len(n) for n in self.names))
        mark = "" if self.verdict.meaningful else " (NOT meaningful: see the verdict)"
        lines = [f"{'parameter':<{w}} {'start':>11} {'estimate':>11} {'std error':>10} {'rel':>7}  "
                 f"{pct} % interval{mark}"]
        for n, u, s, e, se, (lo, hi) in zip(self.names, self.units, self.start, self.estimate, self.std_error,
                                             self.interval):
            lines.append(f"{n:<{w}} {s:11.5g} {e:11.5g} {se:10.3g} {se / e:7.2%}  [{lo:.5g}, {hi:.5g}] {u}")
        lines.append("correlation:")
        for n, row in zip(self.names, self.correlation):
            lines.append(f"  {n:<{w}} " + " ".join(f"{c:+6.3f}" for c in row))
        lines.append("RMS tip error (mm), before -> after (bound at the assumed noise):")
        for key in self.rms_before:
            bound = self.verdict.rms_bound.get(key)
            lines.append(f"  {key}: {self.rms_before[key] * 1e3:.3f} -> {self.rms_after[key] * 1e3:.3f}"
                         + (f" ({bound * 1e3:.3f})" if bound is not None else ""))
        lines.append(f"residual variance s^2 = {self.residual_variance:.3g} (1 when the tip noise is as assumed; "
                     f"bound {self.verdict.s2_bound:.3g}), {self.n_residuals} residuals")
        spans = ", ".join("whole" if w["span_s"] is None else f"{w['span_s']:g} s" for w in self.windows)
        lines.append(f"windows after the first input change: {spans}")
        lines.append(f"{self.n_simulations} simulations, {self.iterations} evaluations, {self.wall_time:.1f} s; "
                     f"{self.solver_message.rstrip('.')}; last step {self.final_step:.3g} (log), gradient {self.gradient:.3g}, "
                     f"open step {np.max(self.open_step, initial=0.0):.3g} standard errors")
        lines += self.verdict.text()
        return "\n".join(lines)


class _BudgetSpent(Exception):
    """The next batch would pass the fit's simulation budget."""


def _onset(d: StepData) -> float:
    """The time of the first input change of a data file (its first row's time when none changes)."""
    inputs = np.hstack([d.p, d.tau, d.forces])
    changed = np.flatnonzero(np.any(inputs != inputs[0], axis=1))
    return float(d.t[changed[0]] if changed.size else d.t[0])


class _Problem:
    """The residuals of the fit as a function of the log parameters, simulated through `batch`, on a
    window of each data file (its rows up to `span` s after its first input change; all rows for None)."""

    def __init__(self, data: list[StepData], base: ArmParameters, names: list[str], start: np.ndarray,
                 tip_sigma: float, order: int, client: Any, max_workers: int | None, progress: bool,
                 budget: float):
        self.data, self.base, self.names, self.start = data, base, names, start
        self.tip_sigma, self.order = tip_sigma, order
        self.client, self.max_workers, self.progress, self.budget = client, max_workers, progress, budget
        n_dof = base.n_dof
        self.inputs = [d.inputs(n_dof) for d in data]
        self.tip_forces = [d.tip_forces(base.n_sections) if d.force_index else None for d in data]
        self.q0 = [d.start_pose(n_dof) for d in data]
        self.measured = [d.measured_tips(base.n_sections) for d in data]
        self.masks = [np.isfinite(m) for m in self.measured]
        self.onsets = [_onset(d) for d in data]
        self.n_simulations = 0
        self.set_window(None)

    def set_window(self, span: float | None) -> None:
        self.rows = [d.t.size if span is None else int(np.searchsorted(d.t, onset + span, side="right"))
                     for d, onset in zip(self.data, self.onsets)]
        self._last: tuple[np.ndarray, np.ndarray, list[np.ndarray]] | None = None  # (theta, r, tips)
        self.accepted: list[np.ndarray] = []  # the iterates at which the optimizer asked for J

    def values(self, theta: np.ndarray) -> np.ndarray:
        return self.start * np.exp(theta)

    def params(self, theta: np.ndarray) -> ArmParameters:
        return tunable.with_values(self.base, dict(zip(self.names, self.values(theta))))

    def simulate(self, thetas: list[np.ndarray]) -> list[list[np.ndarray]]:
        """Simulated tips (n_rows, N, 3) of every data file's window at each of `thetas`, in one batch."""
        n = len(self.data)
        if self.n_simulations + n * len(thetas) > self.budget:
            raise _BudgetSpent()
        jobs = []
        for theta in thetas:
            params_json = json.dumps(self.params(theta).to_dict())
            for d, (tau, p), forces, q0, k in zip(self.data, self.inputs, self.tip_forces, self.q0, self.rows):
                jobs.append(batch.SimulationJob(params_json, d.t[:k], q0, tau[:k], p[:k],
                                                tip_forces=None if forces is None else forces[:k], order=self.order,
                                                rtol=FIT_RTOL, atol=FIT_ATOL, label=d.source))
        results = batch.run_many(jobs, self.client, self.max_workers, progress=self.progress)
        self.n_simulations += len(jobs)
        return [[r.tips for r in results[k * n:(k + 1) * n]] for k in range(len(thetas))]

    def errors(self, tips: list[np.ndarray]) -> list[np.ndarray]:
        """Simulated - measured tip coordinates (m) of each file's window, where measured."""
        return [(s - m[:k])[mask[:k]] for s, m, mask, k in zip(tips, self.measured, self.masks, self.rows)]

    def residuals_of(self, tips: list[np.ndarray]) -> np.ndarray:
        return np.concatenate(self.errors(tips)) / self.tip_sigma

    def rms(self, tips: list[np.ndarray]) -> dict[str, float]:
        errors = self.errors(tips)
        out = {d.source: float(np.sqrt(np.mean(e**2))) for d, e in zip(self.data, errors)}
        out["all"] = float(np.sqrt(np.mean(np.concatenate(errors) ** 2)))
        return out

    def tips(self, theta: np.ndarray) -> list[np.ndarray]:
        """Simulated tips at theta (the last evaluation's when it was there)."""
        if self._last is not None and np.array_equal(self._last[0], theta):
            return self._last[2]
        return self.simulate([theta])[0]

    def fun(self, theta: np.ndarray) -> np.ndarray:
        tips = self.tips(theta)
        r = self.residuals_of(tips)
        self._last = (theta.copy(), r, tips)
        return r

    def jac(self, theta: np.ndarray) -> np.ndarray:
        """Forward differences in log parameters: the base (unless just evaluated) and one column per
        parameter, all in one batch."""
        self.accepted.append(theta.copy())
        shifted = [theta + FD_STEP * e for e in np.eye(theta.size)]
        if self._last is not None and np.array_equal(self._last[0], theta):
            r0, tips = self._last[1], self.simulate(shifted)
        else:
            tips = self.simulate([theta, *shifted])
            r0, tips = self.residuals_of(tips[0]), tips[1:]
        return np.stack([(self.residuals_of(t) - r0) / FD_STEP for t in tips], axis=1)


def _spans(problem: _Problem, continuation: bool) -> list[float | None]:
    """The continuation's windows: FIRST_WINDOW s after each file's first input change, growing by
    WINDOW_GROWTH while a window leaves out rows of some file, then the whole recordings (None). A
    window with no more measured coordinates than parameters (tips recorded later only) is left out."""
    spans: list[float | None] = []
    span = FIRST_WINDOW
    while continuation and any(onset + span < d.t[-1] for d, onset in zip(problem.data, problem.onsets)):
        problem.set_window(span)
        if sum(int(m[:k].sum()) for m, k in zip(problem.masks, problem.rows)) > len(problem.names):
            spans.append(span)
        span *= WINDOW_GROWTH
    return [*spans, None]


def _jump(problem: _Problem, theta: np.ndarray, chi2: float, lower: np.ndarray,
          upper: np.ndarray) -> np.ndarray | None:
    """A point better than the local minimum theta (chi^2 lower by more than JUMP_GAIN), or None: every
    parameter alone moved to each JUMP_FACTORS of its value, all simulated in one batch. A step response
    that passes the slow region near a length limit (Eq. 56) settles one way or another (an actuator
    escapes over the hump of its elastic force or stays caught) depending on the parameters: the cost
    has cliffs between valleys that no gradient step crosses, and a jump of one parameter does."""
    thetas = [np.clip(theta + math.log(f) * e, lower, upper) for e in np.eye(theta.size) for f in JUMP_FACTORS]
    costs = [float(np.sum(problem.residuals_of(tips) ** 2)) for tips in problem.simulate(thetas)]
    best = int(np.argmin(costs))
    return thetas[best] if costs[best] < (1.0 - JUMP_GAIN) * chi2 else None


def _lmin_below(base: ArmParameters, name: str) -> float | None:
    """lmin of the section of a fitted ``section[i].lmax``; None for any other name."""
    match = _LMAX.match(name)
    return None if match is None else base.sections[int(match.group(1)) - 1].lmin


def _bounds(base: ArmParameters, names: list[str], start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of theta = log(x / x_start): a factor MAX_FACTOR either way, and lmax above lmin."""
    lower, upper = np.full(start.size, -math.log(MAX_FACTOR)), np.full(start.size, math.log(MAX_FACTOR))
    for k, name in enumerate(names):
        lmin = _lmin_below(base, name)
        if lmin is not None and lmin > 0.0:
            lower[k] = max(lower[k], math.log(lmin / start[k]) + FD_STEP)
    return lower, upper


def _check_start(base: ArmParameters, names: list[str]) -> np.ndarray:
    """The start values; every one must be > 0 (and lmin >= 0 under a fitted lmax)."""
    problems = []
    values = np.array([tunable.get(base, n) for n in names])
    for n, v in zip(names, values):
        if not v > 0.0:
            problems.append(f"{n} = {float(v)!r} in the base parameters: a fitted parameter is estimated in log "
                            f"scale and needs a start value > 0 ({tunable.unit(n, base)})")
        lmin = _lmin_below(base, n)
        if lmin is not None and lmin < 0.0:
            problems.append(f"{n}: lmin = {lmin!r} < 0; a fitted lmax needs lmin >= 0 (it is fitted in log scale "
                            f"above lmin)")
    if problems:
        raise ValueError("cannot fit:\n  " + "\n  ".join(problems))
    return values


def identify(data: list[StepData], fit: str | list[str], base: ArmParameters | None = None,
             tip_sigma: float = TIP_SIGMA, order: int = 11, client: Any = None, max_workers: int | None = None,
             progress: bool = True, continuation: bool = True, max_simulations: int = MAX_SIMULATIONS,
             log: Callable[[str], None] | None = None, jumps: int = MAX_JUMPS) -> FitResult:
    """Fit the parameters named by `fit` (e.g. "Kmin,D,A", `tunable.expand`) to the step responses `data`,
    the others taken from `base` (default: the prototype). Simulations run through `batch.run_many` with
    `client` (None: local worker processes). continuation: fit growing windows of the recordings
    (`_spans`), each from the last one's estimate; else the whole recordings at once. max_simulations:
    the budget of the optimizer (the final Jacobian of the report may add one batch). log: called with
    one line per window fitted. jumps: after a window's local fit, up to this many jumps (`_jump`) to a
    lower valley, each followed by a new local fit (0: none)."""
    base = ArmParameters.prototype() if base is None else base
    if not data:
        raise ValueError("data: expected at least one data file")
    if not (np.isfinite(tip_sigma) and tip_sigma > 0.0):
        raise ValueError(f"tip_sigma = {tip_sigma!r}: expected a finite number > 0 (m)")
    if not (isinstance(jumps, int) and jumps >= 0):
        raise ValueError(f"jumps = {jumps!r}: expected a number of jumps >= 0")
    if not max_simulations >= 1:
        raise ValueError(f"max_simulations = {max_simulations!r}: expected a number of simulations >= 1")
    for d in data:
        d.check_arm(base.n_sections)
    names = tunable.expand(fit, base)
    start = _check_start(base, names)
    n_residuals = sum(d.n_measured for d in data)
    if n_residuals <= len(names):
        raise ValueError(f"data: {n_residuals} measured tip coordinates for {len(names)} parameters; expected "
                         f"more measurements than parameters")
    started = time.perf_counter()
    lower, upper = _bounds(base, names, start)
    with batch.connected(client) as engine:  # a scheduler address: one connection for the whole fit
        problem = _Problem(data, base, names, start, tip_sigma, order, engine, max_workers, progress,
                           budget=math.inf)
        theta = np.zeros(start.size)
        tips_before = problem.tips(theta)   # the whole recordings at the start: the report's "before"
        problem.budget = max_simulations
        windows, solution, iterations = [], None, 0
        for span in _spans(problem, continuation):
            problem.set_window(span)
            used, n_jumps = problem.n_simulations, 0
            try:
                while True:
                    problem.accepted = []   # the iterates of this local fit only (its last step)
                    solution = optimize.least_squares(problem.fun, theta, jac=problem.jac, bounds=(lower, upper),
                                                      method="trf", x_scale=1.0, xtol=XTOL, ftol=FTOL,
                                                      max_nfev=MAX_EVALUATIONS)
                    theta, iterations = solution.x, iterations + solution.nfev
                    message = solution.message
                    chi2, dof = 2.0 * solution.cost, max(solution.fun.size - theta.size, 1)
                    explained = chi2 / dof <= fit_verdict.chi2_bound(dof)   # then no lower valley to look for
                    jump = None if explained or n_jumps >= jumps else _jump(problem, theta, chi2, lower, upper)
                    if jump is None:
                        break
                    theta, n_jumps = jump, n_jumps + 1
            except _BudgetSpent:
                solution = None
                theta = problem.accepted[-1] if problem.accepted else theta
                message = f"the simulation budget of {max_simulations} simulations is spent"
            windows.append({"span_s": span, "simulations": problem.n_simulations - used, "jumps": n_jumps,
                            "message": message})
            if log is not None:
                fit = "" if solution is None else f", chi^2 / n = {2 * solution.cost / solution.fun.size:.4g}"
                log(f"window {'whole' if span is None else f'{span:g} s'}: {windows[-1]['simulations']} "
                    f"simulations, {n_jumps} jumps{fit}; {message}")
            if solution is None:
                break
        problem.budget = math.inf  # the report's residuals and Jacobian at the estimate
        final_step = (float(np.max(np.abs(problem.accepted[-1] - problem.accepted[-2])))
                      if len(problem.accepted) >= 2 else math.nan)
        if solution is not None:
            J, residuals = solution.jac, solution.fun   # trf's J and residuals are those at solution.x
        else:
            problem.set_window(None)
            residuals = problem.fun(theta)
            J = problem.jac(theta)
        tips_after = problem.tips(theta)
    unc = fit_verdict.uncertainty(J, residuals)
    estimate = problem.values(theta)
    quantile = stats.t.ppf(0.5 + CONFIDENCE / 2, unc.dof)
    with np.errstate(over="ignore"):
        interval = np.stack([problem.values(theta - quantile * unc.se_log),
                             problem.values(theta + quantile * unc.se_log)], axis=1)
    if solution is None:
        status, solver_ok = -2, False
        reason = f"did not converge after {problem.n_simulations} simulations: {message}"
    else:
        status, solver_ok = int(solution.status), solution.status > 0
        reason = (f"did not converge after {problem.n_simulations} simulations: {solution.message} (the optimizer's "
                  f"limit: {MAX_EVALUATIONS} evaluations per window)")
    at_bound = [f"{n} ended at its bound (a factor {MAX_FACTOR:g} from its start, or lmin)"
                for n, t, lo, hi in zip(names, theta, lower, upper) if t <= lo + FD_STEP or t >= hi - FD_STEP]
    file_residuals = {d.source: e / tip_sigma for d, e in zip(data, problem.errors(tips_after))}
    verdict = fit_verdict.verdict(names, unc, solver_ok, reason, file_residuals, tip_sigma, at_bound)
    return FitResult(
        params=problem.params(theta), names=names,
        units=[tunable.unit(n, base) for n in names], start=start, estimate=estimate,
        std_error=estimate * unc.se_log, interval=interval, correlation=unc.correlation,
        singular_values=unc.singular_values, residual_variance=unc.s2, rms_before=problem.rms(tips_before),
        rms_after=problem.rms(tips_after), n_residuals=n_residuals, n_simulations=problem.n_simulations,
        wall_time=time.perf_counter() - started, iterations=iterations, solver_message=message,
        solver_status=status, final_step=final_step, gradient=float(np.max(np.abs(J.T @ residuals))),
        open_step=unc.open_step, verdict=verdict, windows=windows, tips_before=tips_before, tips_after=tips_after)


def _title_verdict(result: FitResult) -> str:
    """The verdict in one line: "identifiable" or what failed."""
    v = result.verdict
    if v.identifiable:
        return f"identifiable: converged, s^2 = {result.residual_variance:.3g} (bound {v.s2_bound:.3g}), determined"
    failed = [w for ok, w in ((v.converged, f"did not converge ({result.n_simulations} simulations)"),
                              (v.explains_data, f"does not explain the data (s^2 = {result.residual_variance:.3g} > "
                                                f"{v.s2_bound:.3g})"),
                              (v.determined, "parameters not determined")) if not ok]
    return "NOT identifiable: " + "; ".join(failed)


def plot_fit(data: list[StepData], result: FitResult, path: str | PathLike) -> Path:
    """Measured (dots) vs simulated tips before (dotted) and after (solid) the fit: one row per data
    file, one column per axis x, y, z, one colour per section."""
    from ..plotting import pyplot, write_figure

    plt = pyplot()

    n_sections = result.params.n_sections
    fig, axes = plt.subplots(len(data), 3, figsize=(12, 2.6 * len(data) + 0.6), squeeze=False, sharex="row")
    colors = plt.get_cmap("viridis")(np.linspace(0.0, 0.85, n_sections))
    for row, (d, before, after) in enumerate(zip(data, result.tips_before, result.tips_after)):
        measured = d.measured_tips(n_sections)
        for a, ax in enumerate(axes[row]):
            for i in range(n_sections):
                seen = np.isfinite(measured[:, i, a])
                if not seen.any():
                    continue
                ax.plot(d.t[seen], measured[seen, i, a], ".", color=colors[i], markersize=3,
                        label=f"tip[{i + 1}] measured" if a == 0 else None)
                ax.plot(d.t, before[:, i, a], ":", color=colors[i], linewidth=1.0)
                ax.plot(d.t, after[:, i, a], "-", color=colors[i], linewidth=1.2)
            ax.set_ylabel(f"{AXES[a]} (m)")
            ax.grid(True, linewidth=0.3)
            if row == len(data) - 1:
                ax.set_xlabel("time (s)")
        axes[row][1].set_title(f"{Path(d.source).name}: RMS {result.rms_before[d.source] * 1e3:.2f} -> "
                               f"{result.rms_after[d.source] * 1e3:.2f} mm", fontsize=9)
        for style, label in ((":", "start"), ("-", "fitted")):  # one legend entry per line style
            axes[row][0].plot([], [], style, color="0.2", label=label)
        axes[row][0].legend(fontsize=7, loc="best")
    fitted = ", ".join(result.names) if len(result.names) <= TITLE_NAMES else f"{len(result.names)} parameters"
    fig.suptitle(f"identify {fitted}: measured (dots), start (dotted), fitted (solid)\n{_title_verdict(result)}",
                 fontsize=10, color="black" if result.identifiable else "firebrick")
    height = fig.get_size_inches()[1]
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - TITLE_HEIGHT / height))  # room for the title
    return write_figure(fig, path)


def report_paths(output: str | PathLike) -> dict[str, Path]:
    """The files `run_identify` writes next to FITTED.json: .report.json, .report.txt, .tips.png."""
    output = Path(output)
    stem = output.with_suffix("")
    return {"params": output, "json": Path(f"{stem}.report.json"), "text": Path(f"{stem}.report.txt"),
            "figure": Path(f"{stem}.tips.png")}


def run_identify(data_paths: list[str | PathLike], fit: str, output: str | PathLike,
                 params_path: str | PathLike | None = None, tip_sigma: float = TIP_SIGMA, order: int = 11,
                 scheduler: str | None = None, max_workers: int | None = None, progress: bool = True,
                 continuation: bool = True, max_simulations: int = MAX_SIMULATIONS,
                 jumps: int = MAX_JUMPS) -> FitResult:
    """`continuum-arm identify`: read the data files, fit, print the report and write the fitted
    parameters (an `ArmParameters` JSON for ``continuum-arm build --params``) and `report_paths`."""
    base = ArmParameters.load_json(params_path) if params_path else ArmParameters.prototype()
    problems, data = [], []
    for p in data_paths:
        try:
            data.append(read_step_data(p))
        except ValueError as err:
            problems.append(str(err))
    if problems:
        raise ValueError("\n".join(problems))
    result = identify(data, fit, base, tip_sigma=tip_sigma, order=order, client=scheduler,
                      max_workers=max_workers, progress=progress, continuation=continuation,
                      max_simulations=max_simulations, jumps=jumps, log=print if progress else None)
    paths = report_paths(output)
    paths["params"].parent.mkdir(parents=True, exist_ok=True)
    result.params.save_json(paths["params"])
    report = {"data": [str(p) for p in data_paths], "fit": fit, "base": str(params_path or "prototype"),
              "tip_sigma_m": tip_sigma, "order": order, "scheduler": scheduler or "local processes",
              "continuation": continuation, "max_simulations": max_simulations, "jumps": jumps,
              **result.to_dict()}
    paths["json"].write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    paths["text"].write_text(result.text() + "\n", encoding="utf-8")
    plot_fit(data, result, paths["figure"])
    print(result.text())
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return result
