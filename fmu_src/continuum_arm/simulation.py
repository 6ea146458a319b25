"""Stiff time integration of Eq. 58, shared by `simulate` and the FMU.

The tanh length limits (K up to 1e6 N/m) and the damping make Eq. 58 stiff; as the paper used
ode15s, the default solver is scipy's variable-order BDF.  An `Integrator` keeps one solver running
for as long as the force law stays the same, and reads states at any time from its dense output, so
where the inputs change is the only thing that decides the trajectory, not how often it is sampled.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.integrate import BDF, LSODA, Radau
from tqdm import tqdm

from .arm import ContinuumArm

SOLVERS = {"BDF": BDF, "Radau": Radau, "LSODA": LSODA}
DEFAULT_RTOL = 1e-8   # relative tolerance of the stiff solver
DEFAULT_ATOL = 1e-10  # absolute tolerance (m, m/s)
HORIZON = 1e9         # s, t_bound handed to the solver: far beyond any simulation

Force = Callable[[float], np.ndarray]


class IntegrationError(RuntimeError):
    """The solver failed; the message says when and why."""


class Integrator:
    """Integrates x = [q, dq] of Eq. 58 under a force law tau(t), one solver per force law."""

    def __init__(self, arm: ContinuumArm, t0: float, q0, dq0, force: Force,
                 rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL, method: str = "BDF"):
        if method not in SOLVERS:
            raise ValueError(f"method = {method!r}: expected one of {sorted(SOLVERS)}")
        for name, value in (("rtol", rtol), ("atol", atol)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} = {value}: expected a finite number > 0")
        self.arm, self.rtol, self.atol, self.method = arm, rtol, atol, method
        self.t = float(t0)
        self.x = np.concatenate([arm._vector(q0, "q0"), arm._vector(dq0, "dq0")])
        self.nfev = 0
        self.set_force(force)

    @property
    def q(self) -> np.ndarray:
        return self.x[: self.arm.n_dof]

    @property
    def dq(self) -> np.ndarray:
        return self.x[self.arm.n_dof:]

    def set_force(self, force: Force) -> None:
        """Use a new force law from the current time on; the solver restarts here."""
        self.force = force
        self._solver = None

    def _rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        self.nfev += 1
        n = self.arm.n_dof
        return np.concatenate([x[n:], self.arm.forward_dynamics(x[:n], x[n:], self.force(t))])

    def advance(self, t1: float) -> np.ndarray:
        """Integrate to t1 >= t and return x(t1)."""
        if not t1 >= self.t:
            raise ValueError(f"t1 = {t1}: expected a time >= the current time {self.t}")
        if t1 == self.t:
            return self.x
        if self._solver is None:
            self._solver = SOLVERS[self.method](self._rhs, self.t, self.x, HORIZON, rtol=self.rtol,
                                                atol=self.atol)
        solver = self._solver
        while solver.t < t1:
            message = solver.step()
            if solver.status == "failed" or not np.all(np.isfinite(solver.y)):
                self._solver = None
                raise IntegrationError(f"the {self.method} solver failed at t = {solver.t:.6g} s on the "
                                       f"way to {t1:.6g} s: {message or 'non-finite state'}")
        x = solver.y if solver.t == t1 else solver.dense_output()(t1)
        self.t, self.x = float(t1), np.array(x)
        return self.x


@dataclass
class SimulationResult:
    t: np.ndarray        # (n_t,) s
    q: np.ndarray        # (n_t, 3N) m
    dq: np.ndarray       # (n_t, 3N) m/s
    tips: np.ndarray     # (n_t, N, 3) m, section tips in the task frame
    nfev: int            # right-hand-side evaluations


def simulate(arm: ContinuumArm, t_eval, q0, dq0, tau, rtol: float = DEFAULT_RTOL,
             atol: float = DEFAULT_ATOL, method: str = "BDF", progress: bool = False) -> SimulationResult:
    """Integrate Eq. 58 and sample q, dq and the section tips at the times t_eval.

    tau is either a callable tau(t) -> (3N,) or an array (len(t_eval), 3N) of samples, each held from
    its time to the next (zero-order hold, as an FMU's inputs over a communication step).
    """
    t_eval = np.asarray(t_eval, dtype=float)
    if t_eval.ndim != 1 or t_eval.size == 0 or np.any(np.diff(t_eval) <= 0) or not np.all(np.isfinite(t_eval)):
        raise ValueError(f"t_eval: expected a non-empty, finite, increasing 1-D array, got {t_eval!r}")
    if callable(tau):
        samples = None
        force = tau
    else:
        samples = np.asarray(tau, dtype=float)
        if samples.shape != (t_eval.size, arm.n_dof):
            raise ValueError(f"tau: expected a callable or an array of shape {(t_eval.size, arm.n_dof)}, "
                             f"got {samples.shape}")
        force = _held(samples[0])
    integrator = Integrator(arm, t_eval[0], q0, dq0, force, rtol=rtol, atol=atol, method=method)
    xs = np.empty((t_eval.size, 2 * arm.n_dof))
    for k, t in enumerate(tqdm(t_eval, desc="simulate", disable=not progress, leave=False)):
        xs[k] = integrator.advance(t)
        if samples is not None and k > 0 and not np.array_equal(samples[k], samples[k - 1]):
            integrator.set_force(_held(samples[k]))
    n = arm.n_dof
    return SimulationResult(t=t_eval, q=xs[:, :n], dq=xs[:, n:], tips=arm.tip_positions(xs[:, :n]),
                            nfev=integrator.nfev)


def _held(value: np.ndarray) -> Force:
    """The force law that holds `value`."""
    value = np.array(value, dtype=float)
    return lambda t: value
