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
- uncertainty: cov = s^2 (J^T J)^-1 at the optimum, s^2 the residual variance (reduced chi^2), from the
  SVD of J (J^T J is never formed nor inverted); standard errors, 95 % intervals in log scale (so positive), the
  correlation matrix, and an identifiability verdict: a rank-deficient J, a correlation beyond
  `CORRELATION_LIMIT` or a relative standard error beyond `RELATIVE_SE_LIMIT` marks the fit
  ``identifiable = False`` with the reason (e.g. A and K_min from the rest poses after one step size:
  only their ratio is seen).
"""
from __future__ import annotations

import json
import math
import re
import time
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
from scipy import optimize, stats

from . import batch, tunable
from .parameters import ArmParameters
from .stepdata import AXES, StepData, read_step_data

__all__ = ["FitResult", "identify", "plot_fit", "run_identify"]

TIP_SIGMA = 1e-3       # m, standard deviation of a measured tip coordinate (about a two-camera system's)
MAX_FACTOR = 100.0     # an estimate stays within a factor 100 of its start (bounds of the log parameters)
FD_STEP = 1e-3         # forward-difference step of the Jacobian in log parameters (0.1 % of the value)
XTOL = 1e-5            # stop when a step changes the parameters by less than ~1e-5 of their values ...
FTOL = 1e-5            # ... or the cost (chi^2 / 2, about n / 2) by less than 1e-5 of it: ~0.01 for the
                       # thousands of residuals of a fit, far below the 1/2 of one standard error
FIT_RTOL = 1e-8        # solver tolerances of the fit's simulations: their error must sit well below the
FIT_ATOL = 1e-10       # FD_STEP-sized changes of the tips (~1e-4 m), and below the 1e-3 m noise
MAX_EVALUATIONS = 50   # least-squares evaluations of the residuals before the fit gives up
CONFIDENCE = 0.95      # level of the reported intervals
CORRELATION_LIMIT = 0.99   # |correlation| above this: the two parameters are not separately identifiable
RELATIVE_SE_LIMIT = 0.25   # a standard error above 25 % of the value: the data do not determine it
RANK_TOLERANCE = 1e-10     # singular values of J below this times the largest count as zero
NULL_COMPONENT = 1e-6      # a parameter takes part in a null direction of J where its component exceeds this
TITLE_NAMES = 6            # the figure's title lists the fitted parameters up to this many
TITLE_HEIGHT = 0.4         # inches kept free for the figure's title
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
    iterations: int                  # residual evaluations of least_squares
    solver_message: str
    identifiable: bool
    problems: list[str]              # why not, one line each (empty when identifiable)
    tips_before: list[np.ndarray] = field(repr=False, default_factory=list)  # (n_t, N, 3) per file
    tips_after: list[np.ndarray] = field(repr=False, default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        def finite(x):
            return [None if not np.isfinite(v) else float(v) for v in np.ravel(x)]

        return {
            "parameters": [{"name": n, "unit": u, "start": float(s), "estimate": float(e),
                            "std_error": finite([se])[0], f"interval_{int(CONFIDENCE * 100)}": finite(ci)}
                           for n, u, s, e, se, ci in zip(self.names, self.units, self.start, self.estimate,
                                                         self.std_error, self.interval)],
            "correlation": [finite(row) for row in self.correlation],
            "identifiable": self.identifiable,
            "problems": self.problems,
            "singular_values": finite(self.singular_values),
            "residual_variance": self.residual_variance,
            "rms_tip_error_before_m": self.rms_before,
            "rms_tip_error_after_m": self.rms_after,
            "n_residuals": self.n_residuals,
            "n_simulations": self.n_simulations,
            "wall_time_s": self.wall_time,
            "iterations": self.iterations,
            "solver_message": self.solver_message,
        }

    def text(self) -> str:
        """The report as text (estimates, intervals, correlation, RMS errors, cost)."""
        pct = int(CONFIDENCE * 100)
        w = max(len("parameter"), *(len(n) for n in self.names))
        lines = [f"{'parameter':<{w}} {'start':>11} {'estimate':>11} {'std error':>10} {'rel':>7}  "
                 f"{pct} % interval"]
        for n, u, s, e, se, (lo, hi) in zip(self.names, self.units, self.start, self.estimate, self.std_error,
                                             self.interval):
            lines.append(f"{n:<{w}} {s:11.5g} {e:11.5g} {se:10.3g} {se / e:7.2%}  [{lo:.5g}, {hi:.5g}] {u}")
        lines.append("correlation:")
        for n, row in zip(self.names, self.correlation):
            lines.append(f"  {n:<{w}} " + " ".join(f"{c:+6.3f}" for c in row))
        lines.append("RMS tip error (mm), before -> after:")
        for key in self.rms_before:
            lines.append(f"  {key}: {self.rms_before[key] * 1e3:.3f} -> {self.rms_after[key] * 1e3:.3f}")
        lines.append(f"residual variance s^2 = {self.residual_variance:.3g} (1 when the tip noise is as "
                     f"assumed), {self.n_residuals} residuals")
        lines.append(f"{self.n_simulations} simulations, {self.iterations} evaluations, "
                     f"{self.wall_time:.1f} s; {self.solver_message}")
        lines.append("identifiable: yes" if self.identifiable else
                     "identifiable: NO\n  " + "\n  ".join(self.problems))
        return "\n".join(lines)


class _Problem:
    """The residuals of the fit as a function of the log parameters, simulated through `batch`."""

    def __init__(self, data: list[StepData], base: ArmParameters, names: list[str], start: np.ndarray,
                 tip_sigma: float, order: int, client: Any, max_workers: int | None, progress: bool):
        self.data, self.base, self.names, self.start = data, base, names, start
        self.tip_sigma, self.order = tip_sigma, order
        self.client, self.max_workers, self.progress = client, max_workers, progress
        n_dof = base.n_dof
        self.inputs = [d.inputs(n_dof) for d in data]
        self.tip_forces = [d.tip_forces(base.n_sections) if d.force_index else None for d in data]
        self.q0 = [d.start_pose(n_dof) for d in data]
        self.measured = [d.measured_tips(base.n_sections) for d in data]
        self.masks = [np.isfinite(m) for m in self.measured]
        self.n_simulations = 0
        self.first: list[np.ndarray] | None = None  # tips at the first evaluation (the start)
        self._last: tuple[np.ndarray, np.ndarray, list[np.ndarray]] | None = None  # (theta, r, tips)

    def values(self, theta: np.ndarray) -> np.ndarray:
        return self.start * np.exp(theta)

    def params(self, theta: np.ndarray) -> ArmParameters:
        return tunable.with_values(self.base, dict(zip(self.names, self.values(theta))))

    def simulate(self, thetas: list[np.ndarray]) -> list[list[np.ndarray]]:
        """Simulated tips (n_t, N, 3) of every data file at each of `thetas`, in one batch."""
        jobs = []
        for theta in thetas:
            params_json = json.dumps(self.params(theta).to_dict())
            for d, (tau, p), forces, q0 in zip(self.data, self.inputs, self.tip_forces, self.q0):
                jobs.append(batch.SimulationJob(params_json, d.t, q0, tau, p, tip_forces=forces, order=self.order,
                                                rtol=FIT_RTOL, atol=FIT_ATOL, label=d.source))
        results = batch.run_many(jobs, self.client, self.max_workers, progress=self.progress)
        self.n_simulations += len(jobs)
        n = len(self.data)
        return [[r.tips for r in results[k * n:(k + 1) * n]] for k in range(len(thetas))]

    def residuals_of(self, tips: list[np.ndarray]) -> np.ndarray:
        return np.concatenate([(s - m)[mask] for s, m, mask in zip(tips, self.measured, self.masks)]) \
            / self.tip_sigma

    def rms(self, tips: list[np.ndarray]) -> dict[str, float]:
        errors = [(s - m)[mask] for s, m, mask in zip(tips, self.measured, self.masks)]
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
        if self.first is None:
            self.first = tips
        return r

    def jac(self, theta: np.ndarray) -> np.ndarray:
        """Forward differences in log parameters: the base (unless just evaluated) and one column per
        parameter, all in one batch."""
        shifted = [theta + FD_STEP * e for e in np.eye(theta.size)]
        if self._last is not None and np.array_equal(self._last[0], theta):
            r0, tips = self._last[1], self.simulate(shifted)
        else:
            tips = self.simulate([theta, *shifted])
            r0, tips = self.residuals_of(tips[0]), tips[1:]
        return np.stack([(self.residuals_of(t) - r0) / FD_STEP for t in tips], axis=1)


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


def _uncertainty(J: np.ndarray, residuals: np.ndarray):
    """Standard errors of the log parameters, their correlation, the singular values of J and s^2."""
    n, p = J.shape
    dof = max(n - p, 1)
    s2 = float(residuals @ residuals) / dof
    _, sv, Vt = np.linalg.svd(J, full_matrices=False)
    rank_ok = sv > RANK_TOLERANCE * sv[0] if sv[0] > 0 else np.zeros_like(sv, dtype=bool)
    # cov = s^2 (J^T J)^-1 = s^2 V diag(1/sv^2) V^T on the range of J; a null direction has infinite variance
    scaled = Vt[rank_ok].T / sv[rank_ok]
    cov = s2 * scaled @ scaled.T
    var = np.diag(cov).copy()
    null = Vt[~rank_ok]
    var[np.any(np.abs(null) > NULL_COMPONENT, axis=0)] = np.inf
    se = np.sqrt(var)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    corr[~np.isfinite(corr)] = np.nan
    np.fill_diagonal(corr, 1.0)
    return se, corr, sv, s2, dof


def _verdict(names: list[str], se_log: np.ndarray, corr: np.ndarray, sv: np.ndarray) -> list[str]:
    problems = []
    if sv[-1] <= RANK_TOLERANCE * sv[0]:
        problems.append(f"the Jacobian is rank deficient (singular values {sv[0]:.3g} ... {sv[-1]:.3g}): some "
                        f"combination of the parameters does not change the tips")
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            if abs(corr[a, b]) > CORRELATION_LIMIT:
                problems.append(f"{names[a]} and {names[b]} are correlated {corr[a, b]:+.4f} (|c| > "
                                f"{CORRELATION_LIMIT}): the data determine a combination of them, not each")
    for n, s in zip(names, se_log):
        if not s <= RELATIVE_SE_LIMIT:
            problems.append(f"{n}: relative standard error {s:.3g} > {RELATIVE_SE_LIMIT} (undetermined by the data)")
    return problems


def identify(data: list[StepData], fit: str | list[str], base: ArmParameters | None = None,
             tip_sigma: float = TIP_SIGMA, order: int = 11, client: Any = None, max_workers: int | None = None,
             progress: bool = True) -> FitResult:
    """Fit the parameters named by `fit` (e.g. "Kmin,D,A", `tunable.expand`) to the step responses `data`,
    the others taken from `base` (default: the prototype). Simulations run through `batch.run_many` with
    `client` (None: local worker processes)."""
    base = ArmParameters.prototype() if base is None else base
    if not data:
        raise ValueError("data: expected at least one data file")
    if not (np.isfinite(tip_sigma) and tip_sigma > 0.0):
        raise ValueError(f"tip_sigma = {tip_sigma!r}: expected a finite number > 0 (m)")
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
        problem = _Problem(data, base, names, start, tip_sigma, order, engine, max_workers, progress)
        solution = optimize.least_squares(problem.fun, np.zeros(start.size), jac=problem.jac,
                                          bounds=(lower, upper), method="trf", x_scale=1.0, xtol=XTOL, ftol=FTOL,
                                          max_nfev=MAX_EVALUATIONS)
        theta = solution.x
        tips_before, tips_after = problem.first, problem.tips(theta)
    residuals = problem.residuals_of(tips_after)
    se_log, corr, sv, s2, dof = _uncertainty(solution.jac, residuals)  # trf's J is that at solution.x
    estimate = problem.values(theta)
    quantile = stats.t.ppf(0.5 + CONFIDENCE / 2, dof)
    with np.errstate(over="ignore"):
        interval = np.stack([problem.values(theta - quantile * se_log), problem.values(theta + quantile * se_log)],
                            axis=1)
    problems = _verdict(names, se_log, corr, sv)
    at_bound = [n for n, t, lo, hi in zip(names, theta, lower, upper) if t <= lo + FD_STEP or t >= hi - FD_STEP]
    problems += [f"{n} ended at its bound (a factor {MAX_FACTOR:g} from its start, or lmin)" for n in at_bound]
    return FitResult(
        params=problem.params(theta), names=names,
        units=[tunable.unit(n, base) for n in names], start=start, estimate=estimate,
        std_error=estimate * se_log, interval=interval, correlation=corr, singular_values=sv,
        residual_variance=s2, rms_before=problem.rms(tips_before), rms_after=problem.rms(tips_after),
        n_residuals=n_residuals, n_simulations=problem.n_simulations,
        wall_time=time.perf_counter() - started, iterations=int(solution.nfev), solver_message=solution.message,
        identifiable=not problems, problems=problems, tips_before=tips_before, tips_after=tips_after)


def plot_fit(data: list[StepData], result: FitResult, path: str | PathLike) -> Path:
    """Measured (dots) vs simulated tips before (dotted) and after (solid) the fit: one row per data
    file, one column per axis x, y, z, one colour per section."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    fig.suptitle(f"identify {fitted}: measured (dots), start (dotted), fitted (solid)", fontsize=10)
    height = fig.get_size_inches()[1]
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - TITLE_HEIGHT / height))  # room for the title
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def report_paths(output: str | PathLike) -> dict[str, Path]:
    """The files `run_identify` writes next to FITTED.json: .report.json, .report.txt, .tips.png."""
    output = Path(output)
    stem = output.with_suffix("")
    return {"params": output, "json": Path(f"{stem}.report.json"), "text": Path(f"{stem}.report.txt"),
            "figure": Path(f"{stem}.tips.png")}


def run_identify(data_paths: list[str | PathLike], fit: str, output: str | PathLike,
                 params_path: str | PathLike | None = None, tip_sigma: float = TIP_SIGMA, order: int = 11,
                 scheduler: str | None = None, max_workers: int | None = None, progress: bool = True) -> FitResult:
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
                      max_workers=max_workers, progress=progress)
    paths = report_paths(output)
    paths["params"].parent.mkdir(parents=True, exist_ok=True)
    result.params.save_json(paths["params"])
    report = {"data": [str(p) for p in data_paths], "fit": fit, "base": str(params_path or "prototype"),
              "tip_sigma_m": tip_sigma, "order": order, "scheduler": scheduler or "local processes",
              **result.to_dict()}
    paths["json"].write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    paths["text"].write_text(result.text() + "\n", encoding="utf-8")
    plot_fit(data, result, paths["figure"])
    print(result.text())
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return result
