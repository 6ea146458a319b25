"""The verdict on a least-squares fit of `identify`: converged, explains the data, determines the parameters.

A fit's estimates and standard errors mean something only when three things hold, each checked here at
the final estimate theta (log parameters) from the weighted Jacobian J and the residuals r (tip errors
in units of the assumed tip noise sigma):

1. **converged**: the optimizer stopped on a tolerance (not on its evaluation limit or the simulation
   budget), and the Gauss-Newton step still open, delta = (J^T J)^+ J^T r, is below `OPEN_STEP_LIMIT`
   standard errors in every parameter (the standard errors at the assumed noise, sqrt(diag (J^T J)^+)):
   a further step would not move any estimate by a noticeable part of its uncertainty;
2. **explains the data**: with the noise as assumed, chi^2 = r^T r follows a chi-square distribution of
   n - p degrees of freedom, so s^2 = chi^2 / (n - p) stays below chi2.ppf(`CHI2_CONFIDENCE`, n - p) /
   (n - p) (about 1.08 for 3000 residuals); and each data file's RMS tip error stays below sigma
   sqrt(chi2.ppf(`CHI2_CONFIDENCE`, n_i) / n_i) for its n_i residuals. Beyond that the misfit is not the
   noise: a local minimum, a model that lacks something the arm has (an unlisted force, a payload), or
   noise larger than assumed;
3. **determined** (identifiable): cov = s^2 (J^T J)^-1 from the SVD of J (J^T J is never formed nor
   inverted); a rank-deficient J, a correlation beyond `CORRELATION_LIMIT` or a relative standard error
   beyond `RELATIVE_SE_LIMIT` names the parameters the data do not determine.

`identifiable` is all three. The exit status of ``continuum-arm identify`` adds one bit per failed check
(`EXIT_NOT_DETERMINED`, `EXIT_NOT_CONVERGED`, `EXIT_NOT_EXPLAINED`); 0 only when all hold.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import stats

__all__ = ["CHI2_CONFIDENCE", "EXIT_NOT_CONVERGED", "EXIT_NOT_DETERMINED", "EXIT_NOT_EXPLAINED", "Uncertainty",
           "Verdict", "uncertainty", "verdict"]

CHI2_CONFIDENCE = 0.999    # a fit with the noise as assumed passes the chi-square bounds with this probability
OPEN_STEP_LIMIT = 0.2      # standard errors: a converged fit has no Gauss-Newton step left larger than this
CORRELATION_LIMIT = 0.99   # |correlation| above this: the two parameters are not separately identifiable
RELATIVE_SE_LIMIT = 0.25   # a standard error above 25 % of the value: the data do not determine it
RANK_TOLERANCE = 1e-10     # singular values of J below this times the largest count as zero
NULL_COMPONENT = 1e-6      # a parameter takes part in a null direction of J where its component exceeds this

EXIT_NOT_DETERMINED = 1    # exit status bits of `continuum-arm identify` (2 is bad input, as every command's)
EXIT_NOT_CONVERGED = 4
EXIT_NOT_EXPLAINED = 8


@dataclass
class Uncertainty:
    """Standard errors (log parameters, inf in a null direction of J), correlation, singular values,
    s^2, degrees of freedom and the Gauss-Newton step still open in standard errors (at sigma)."""

    se_log: np.ndarray
    correlation: np.ndarray
    singular_values: np.ndarray
    s2: float
    dof: int
    open_step: np.ndarray


def uncertainty(J: np.ndarray, residuals: np.ndarray) -> Uncertainty:
    """cov = s^2 (J^T J)^-1 = s^2 V diag(1/sv^2) V^T on the range of J (a null direction has infinite
    variance), and the open step delta = -(J^T J)^+ J^T r = -V diag(1/sv) U^T r, in units of
    sqrt(diag (J^T J)^+)."""
    n, p = J.shape
    dof = max(n - p, 1)
    s2 = float(residuals @ residuals) / dof
    U, sv, Vt = np.linalg.svd(J, full_matrices=False)
    rank_ok = sv > RANK_TOLERANCE * sv[0] if sv[0] > 0 else np.zeros_like(sv, dtype=bool)
    scaled = Vt[rank_ok].T / sv[rank_ok]
    unit_cov = scaled @ scaled.T                       # (J^T J)^+
    var = s2 * np.diag(unit_cov)
    null = Vt[~rank_ok]
    var[np.any(np.abs(null) > NULL_COMPONENT, axis=0)] = np.inf
    se = np.sqrt(var)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = s2 * unit_cov / np.outer(se, se)
        step = -scaled @ (U[:, rank_ok].T @ residuals)
        open_step = np.abs(step) / np.sqrt(np.diag(unit_cov))
    corr[~np.isfinite(corr)] = np.nan
    np.fill_diagonal(corr, 1.0)
    open_step[~np.isfinite(open_step)] = 0.0          # a parameter outside the range of J takes no step
    return Uncertainty(se, corr, sv, s2, dof, open_step)


def chi2_bound(n: int) -> float:
    """The largest mean square (in sigma^2) that n residuals of the assumed noise reach with probability
    CHI2_CONFIDENCE."""
    return float(stats.chi2.ppf(CHI2_CONFIDENCE, n) / n)


@dataclass
class Verdict:
    """The three checks and, for each that failed, one line saying what and why."""

    converged: bool
    explains_data: bool
    determined: bool
    s2_bound: float                              # the chi-square bound on s^2
    rms_bound: dict[str, float]                  # m, per data file
    not_converged: list[str] = field(default_factory=list)
    not_explained: list[str] = field(default_factory=list)
    not_determined: list[str] = field(default_factory=list)

    @property
    def identifiable(self) -> bool:
        return self.converged and self.explains_data and self.determined

    @property
    def meaningful(self) -> bool:
        """Standard errors mean something only at a converged fit that explains the data."""
        return self.converged and self.explains_data

    @property
    def problems(self) -> list[str]:
        return [*self.not_converged, *self.not_explained, *self.not_determined]

    @property
    def exit_code(self) -> int:
        return ((0 if self.determined else EXIT_NOT_DETERMINED) | (0 if self.converged else EXIT_NOT_CONVERGED)
                | (0 if self.explains_data else EXIT_NOT_EXPLAINED))

    def to_dict(self) -> dict:
        return {"converged": self.converged, "explains_data": self.explains_data, "determined": self.determined,
                "identifiable": self.identifiable, "standard_errors_meaningful": self.meaningful,
                "exit_code": self.exit_code, "chi2_confidence": CHI2_CONFIDENCE, "s2_bound": self.s2_bound,
                "rms_bound_m": self.rms_bound, "problems": self.problems}

    def text(self) -> list[str]:
        def line(ok: bool, what: str, reasons: list[str]) -> list[str]:
            return [f"  {what}: yes"] if ok else [f"  {what}: NO", *(f"    {r}" for r in reasons)]

        lines = ["verdict:", *line(self.converged, "converged", self.not_converged),
                 *line(self.explains_data, "the model explains the data", self.not_explained),
                 *line(self.determined, "the data determine the parameters", self.not_determined)]
        if self.identifiable:
            return [*lines, "identifiable: yes"]
        failed = [w for ok, w in ((self.converged, "did not converge"),
                                  (self.explains_data, "the model does not explain the data"),
                                  (self.determined, "the data do not determine every parameter")) if not ok]
        note = "" if self.meaningful else "; the standard errors and intervals are NOT meaningful"
        return [*lines, f"identifiable: NO ({', '.join(failed)}){note} (exit status {self.exit_code})"]


def verdict(names: list[str], unc: Uncertainty, solver_ok: bool, solver_reason: str,
            file_residuals: dict[str, np.ndarray], tip_sigma: float, bound_problems: list[str]) -> Verdict:
    """The checks of the module docstring. solver_ok: the optimizer stopped on a tolerance; solver_reason
    says why it stopped otherwise; file_residuals: the residuals (in sigma) of each data file;
    bound_problems: the parameters that ended at a bound of the fit, one line each."""
    not_converged = [] if solver_ok else [solver_reason]
    worst = int(np.argmax(unc.open_step)) if unc.open_step.size else 0
    if unc.open_step.size and unc.open_step[worst] > OPEN_STEP_LIMIT:
        not_converged.append(f"a Gauss-Newton step of {unc.open_step[worst]:.3g} standard errors is still open "
                             f"in {names[worst]} (converged: below {OPEN_STEP_LIMIT})")
    s2_bound = chi2_bound(unc.dof)
    not_explained = []
    if unc.s2 > s2_bound:
        not_explained.append(f"s^2 = {unc.s2:.3g} > {s2_bound:.3g}, the chi-square bound at {CHI2_CONFIDENCE:.1%} "
                             f"for {unc.dof} degrees of freedom: the misfit is more than the assumed "
                             f"{tip_sigma * 1e3:.3g} mm of noise")
    rms_bound = {}
    for source, r in file_residuals.items():
        rms_bound[source] = tip_sigma * np.sqrt(chi2_bound(r.size))
        rms = tip_sigma * float(np.sqrt(np.mean(r**2)))
        if rms > rms_bound[source]:
            not_explained.append(f"file {source}: RMS {rms * 1e3:.3g} mm against {tip_sigma * 1e3:.3g} mm of noise "
                                 f"(bound {rms_bound[source] * 1e3:.3g} mm): the model does not explain it")
    not_determined = _not_determined(names, unc) + bound_problems
    return Verdict(not not_converged, not not_explained, not not_determined, s2_bound, rms_bound,
                   not_converged, not_explained, not_determined)


def _not_determined(names: list[str], unc: Uncertainty) -> list[str]:
    sv, corr = unc.singular_values, unc.correlation
    problems = []
    if sv[-1] <= RANK_TOLERANCE * sv[0]:
        problems.append(f"the Jacobian is rank deficient (singular values {sv[0]:.3g} ... {sv[-1]:.3g}): some "
                        f"combination of the parameters does not change the tips")
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            if abs(corr[a, b]) > CORRELATION_LIMIT:
                problems.append(f"{names[a]} and {names[b]} are correlated {corr[a, b]:+.4f} (|c| > "
                                f"{CORRELATION_LIMIT}): the data determine a combination of them, not each")
    for n, s in zip(names, unc.se_log):
        if not s <= RELATIVE_SE_LIMIT:
            problems.append(f"{n}: relative standard error {s:.3g} > {RELATIVE_SE_LIMIT} (undetermined by the data)")
    return problems
