"""Stiff time integration of Eq. 58, shared by `simulate` and the FMU.

The tanh length limits (K up to 1e6 N/m) and the damping make Eq. 58 stiff.  The paper used ode15s; the
default here is SUNDIALS CVODE, the same kind of variable-order BDF method, running in compiled code with
the compiled kernel as its right-hand side and Jacobian (`kernel.binding`): no Python call inside a step.  scipy's
"LSODA", "BDF" and "Radau" remain available (the right-hand side then goes through Python at every
evaluation), and are what a force law given as a Python callable uses.  One solver run lasts as long as
the force law stays the same; states at any time come from its interpolant, so where the inputs change
is the only thing that decides the trajectory, not how often it is sampled.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.integrate import BDF, LSODA, Radau
from tqdm import tqdm

from ..kernel import binding
from ..model import actuation
from ..model.arm import ContinuumArm

CVODE = "CVODE"
SOLVERS = {"BDF": BDF, "Radau": Radau, "LSODA": LSODA}
METHODS = (CVODE, *SOLVERS)
DEFAULT_METHOD = CVODE
DEFAULT_RTOL = 1e-6   # relative tolerance of the stiff solver
DEFAULT_ATOL = 1e-9   # absolute tolerance (m, m/s)
HORIZON = 1e9         # s, t_bound handed to scipy's solvers: far beyond any simulation
# s, the first step of every solver start. Left to itself, LSODA sizes it from |f| and the distance to
# t_bound: at an exact rest (f = 0) that is ~1e6 s, and it fails on its convergence tests before it has
# shrunk the step enough. 1e-6 s is below the fastest time constant (~3e-5 s); the solver grows it.
FIRST_STEP = 1e-6
# CVODE steps allowed within one advance (an FMU's communication step), the bound on the work of one
# doStep: the scenarios take at most 827 steps per 1/30 s step (ten_sections; planar_bending 442), so
# 100 times that. A force that drives an actuator into the stiff end of its limits (1e6 N on l33) would
# otherwise keep the solver crawling for minutes.
DEFAULT_MAX_STEPS = 100_000

Force = Callable[[float], np.ndarray]


class IntegrationError(RuntimeError):
    """The solver failed; the message says when and why."""


class StepBudgetError(IntegrationError):
    """CVODE took its `max_steps` steps within one advance without reaching its end."""


def _check_settings(rtol: float, atol: float, method: str) -> None:
    if method not in METHODS:
        raise ValueError(f"method = {method!r}: expected one of {list(METHODS)}")
    for name, value in (("rtol", rtol), ("atol", atol)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} = {value}: expected a finite number > 0")


class Integrator(ABC):
    """The interface of the integrators of x = [q, dq] (Eq. 58) behind `ArmSimulator`: a state (t, x), a
    force law that holds from the current time on (`set_force`; the solver restarts there), `advance`,
    and `stats`, the counts since the start under the names of `binding.STATS` (zeros where a solver
    does not count that)."""

    t: float

    @property
    @abstractmethod
    def x(self) -> np.ndarray:
        """The state [q, dq] at time t."""

    @abstractmethod
    def set_force(self, force: Force) -> None:
        """Use this force law from the current time on; the solver restarts here."""

    @abstractmethod
    def restart(self) -> None:
        """Drop the live solver run; the next advance starts a new one from the current state."""

    @abstractmethod
    def set_state(self, t: float, x: np.ndarray) -> None:
        """Jump to the state x = [q, dq] at time t; the solver restarts there."""

    @abstractmethod
    def stats(self) -> dict[str, int]:
        """The solver's counts since the start (`binding.STATS`)."""

    @abstractmethod
    def advance(self, t1: float) -> np.ndarray:
        """Integrate to t1 >= t and return x(t1); on failure (IntegrationError) the state stays at the
        last good time."""


class ScipyIntegrator(Integrator):
    """One of scipy's solvers ("LSODA", "BDF", "Radau") under a force law tau(t) (a Python callable, or
    held inputs), one solver run per force law; the right-hand side is the compiled kernel, called from
    Python at every evaluation."""

    def __init__(self, arm: ContinuumArm, t0: float, x0, force: Force, rtol: float = DEFAULT_RTOL,
                 atol: float = DEFAULT_ATOL, method: str = "LSODA"):
        _check_settings(rtol, atol, method)
        if method == CVODE:
            raise ValueError("method = 'CVODE' takes held inputs (CvodeIntegrator), not a Python force law")
        self.arm, self.rtol, self.atol, self.method = arm, rtol, atol, method
        self._counts = dict.fromkeys(binding.STATS, 0)
        self._solver = None
        self.set_state(t0, x0)
        self.set_force(force)

    @property
    def x(self) -> np.ndarray:
        return self._x

    def set_force(self, force: Force) -> None:
        """Held inputs bring their forces at the section tips; a plain callable has none."""
        self.force = force
        self.tip_forces = force.tip_forces if isinstance(force, HeldInputs) else None
        self.restart()

    def restart(self) -> None:
        self._counts = self.stats()   # the finished run's counts kept
        self._solver = None

    def set_state(self, t: float, x: np.ndarray) -> None:
        self.restart()
        self.t, self._x = float(t), np.array(x, dtype=float)

    def stats(self) -> dict[str, int]:
        """The finished runs' counts plus the live run's (scipy counts per solver object)."""
        counts = dict(self._counts)
        if self._solver is not None:
            counts["rhs_evaluations"] += self._solver.nfev
            counts["jacobians"] += self._solver.njev
            counts["linear_setups"] += self._solver.nlu
        return counts

    def _rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        n = self.arm.n_dof
        x = np.ascontiguousarray(x)
        return np.concatenate([x[n:], self.arm.kernel.forward_dynamics(x[:n], x[n:], self.force(t), self.tip_forces)])

    def _jac(self, t: float, x: np.ndarray) -> np.ndarray:
        n = self.arm.n_dof
        x = np.ascontiguousarray(x)
        J_q, J_dq = self.arm.kernel.state_jacobian(x[:n], x[n:], np.asarray(self.force(t), dtype=float),
                                                   self.tip_forces, central=False)   # as CVODE's: 1/3 the cost
        return np.block([[np.zeros((n, n)), np.eye(n)], [J_q, J_dq]])

    def advance(self, t1: float) -> np.ndarray:
        if not t1 >= self.t:
            raise ValueError(f"t1 = {t1}: expected a time >= the current time {self.t}")
        if t1 == self.t:
            return self.x
        if self._solver is None:
            self._solver = SOLVERS[self.method](self._rhs, self.t, self.x, HORIZON, rtol=self.rtol,
                                                atol=self.atol, jac=self._jac, first_step=FIRST_STEP)
            self._counts["runs"] += 1
        solver = self._solver
        while solver.t < t1:
            message = solver.step()
            self._counts["steps"] += 1
            if solver.status == "failed" or not np.all(np.isfinite(solver.y)):
                self.restart()
                raise IntegrationError(f"the {self.method} solver failed at t = {solver.t:.6g} s on the "
                                       f"way to {t1:.6g} s: {message or 'non-finite state'}")
        x = solver.y if solver.t == t1 else solver.dense_output()(t1)
        self.t, self._x = float(t1), np.array(x)
        return self.x


class CvodeIntegrator(Integrator):
    """SUNDIALS CVODE in compiled code (`binding.Solver`). Its force law runs in the compiled code too, so
    it must be held inputs (HeldInputs); each advance takes at most max_steps steps (StepBudgetError past
    them, the state kept); its Jacobian: forward or central differences of the kernel."""

    def __init__(self, arm: ContinuumArm, t0: float, x0, force: HeldInputs, rtol: float = DEFAULT_RTOL,
                 atol: float = DEFAULT_ATOL, jacobian: str = "forward", max_steps: int = DEFAULT_MAX_STEPS):
        _check_settings(rtol, atol, CVODE)
        self.max_steps = max_steps
        self._solver = binding.Solver(arm.kernel, arm.params.per_actuator("area"), arm.params.pressure_rate,
                                      rtol, atol, FIRST_STEP, max_steps, jacobian)
        self.set_state(t0, x0)
        self.set_force(force)

    @property
    def x(self) -> np.ndarray:
        return self._solver.x

    def set_force(self, force: HeldInputs) -> None:
        if not isinstance(force, HeldInputs):
            raise TypeError(f"force: CVODE takes held inputs (HeldInputs), got {type(force).__name__}")
        self._solver.set_inputs(force.t_ref, force.tau_cmd, force.p_cmd, force.p_ref, force.tip_forces)

    def restart(self) -> None:
        self._solver.restart()

    def set_state(self, t: float, x: np.ndarray) -> None:
        self.t = float(t)
        self._solver.set_state(self.t, x)

    def stats(self) -> dict[str, int]:
        return self._solver.stats()

    def advance(self, t1: float) -> np.ndarray:
        if not t1 >= self.t:
            raise ValueError(f"t1 = {t1}: expected a time >= the current time {self.t}")
        problem = self._solver.advance(float(t1))
        if problem and "CV_TOO_MUCH_WORK" in problem:
            raise StepBudgetError(f"{problem}: its budget of {self.max_steps} steps per advance is used up")
        if problem:
            raise IntegrationError(problem)
        self.t = float(t1)
        return self.x


class HeldInputs:
    """The force law over a stretch of time with the inputs held (Sec. 5.1, Eq. 58):

    tau(t) = tau_cmd + A * p_limited(t), where p_limited moves from p_ref (its value at t_ref) toward
    the held command p_cmd at the arm's pressure rate (bar/s; 0 = no limit); tip_forces (N, 3), forces
    at the section tips (N, task frame), held as they are.
    """

    def __init__(self, arm: ContinuumArm, t_ref: float, tau_cmd, p_cmd, p_ref, tip_forces=None):
        self.t_ref = float(t_ref)
        self.tau_cmd = np.array(tau_cmd, dtype=float)
        self.p_cmd = np.array(p_cmd, dtype=float)
        self.p_ref = np.array(p_ref, dtype=float)
        self.tip_forces = np.zeros((arm.n_sections, 3)) if tip_forces is None else np.array(tip_forces, dtype=float)
        self._area = arm.params.per_actuator("area")
        self._rate = arm.params.pressure_rate

    def pressure(self, t: float) -> np.ndarray:
        """p_limited(t) in bar."""
        return actuation.limited_pressure(max(t - self.t_ref, 0.0), self.p_ref, self.p_cmd, self._rate)

    def __call__(self, t: float) -> np.ndarray:
        return self.tau_cmd + actuation.pressure_to_force(self.pressure(t), self._area)


class ArmSimulator:
    """Eq. 58 under inputs that are held between calls, as an FMU's over a communication step.

    The solver keeps running while tau and p stay the same, so the trajectory depends on where the
    inputs change, not on how often the state is read.  `state()`/`restore()` round-trip everything
    (time, q, dq, the rate limiter) as plain Python data; the solver restarts after a restore.
    With method "CVODE" (the default) the whole integration runs in compiled code; its Jacobian comes
    from forward differences of the kernel, or with jacobian="central" from the more exact central ones
    (`ContinuumArm.state_jacobian`; `make bench` compares the two). An advance of CVODE takes at most
    `max_steps` steps (IntegrationError past them; the state stays where it was).
    """

    def __init__(self, arm: ContinuumArm, t0: float, q0, dq0, rtol: float = DEFAULT_RTOL,
                 atol: float = DEFAULT_ATOL, method: str = DEFAULT_METHOD, jacobian: str = "forward",
                 max_steps: int = DEFAULT_MAX_STEPS):
        _check_settings(rtol, atol, method)
        if not (isinstance(max_steps, int) and max_steps >= 1):
            raise ValueError(f"max_steps = {max_steps!r}: expected an integer >= 1")
        self.max_steps = max_steps
        self.arm, self.method = arm, method
        zero = np.zeros(arm.n_dof)
        self.inputs = HeldInputs(arm, t0, zero, zero, zero)
        x0 = np.concatenate([arm.as_vector(q0, "q0"), arm.as_vector(dq0, "dq0")])
        if method == CVODE:
            self.integrator = CvodeIntegrator(arm, t0, x0, self.inputs, rtol, atol, jacobian, max_steps)
        else:
            self.integrator = ScipyIntegrator(arm, t0, x0, self.inputs, rtol=rtol, atol=atol, method=method)

    @property
    def t(self) -> float:
        return self.integrator.t

    @property
    def x(self) -> np.ndarray:
        """The state [q, dq] at time t."""
        return self.integrator.x

    @property
    def q(self) -> np.ndarray:
        return self.x[: self.arm.n_dof]

    @property
    def dq(self) -> np.ndarray:
        return self.x[self.arm.n_dof:]

    @property
    def p_limited(self) -> np.ndarray:
        """The rate limiter's output now (bar)."""
        return self.inputs.pressure(self.t)

    def stats(self) -> dict[str, int]:
        """Counts since the start: right-hand-side evaluations, and with CVODE its steps, Jacobians,
        Newton iterations and failures (`binding.STATS`)."""
        return self.integrator.stats()

    def set_inputs(self, tau, p, tip_forces=None) -> None:
        """Hold actuator forces tau (N), pressure commands p (bar) and forces at the section tips
        (N, 3) N (None: none) from now on."""
        tau = self.arm.as_vector(tau, "tau")
        p = self.arm.as_vector(p, "p")
        F = self.arm.as_tip_forces(np.zeros((self.arm.n_sections, 3)) if tip_forces is None else tip_forces)
        held = self.inputs
        if np.array_equal(tau, held.tau_cmd) and np.array_equal(p, held.p_cmd) and np.array_equal(F, held.tip_forces):
            return
        self.inputs = HeldInputs(self.arm, self.t, tau, p, self.p_limited, F)
        self.integrator.set_force(self.inputs)

    def restart(self) -> None:
        """Drop the live solver run; the next advance starts a new one from the current state."""
        self.integrator.restart()

    def advance(self, t1: float) -> None:
        """Integrate to t1; on failure (IntegrationError) the state stays at the last good time."""
        self.integrator.advance(t1)

    def state(self) -> dict:
        """Everything that decides the future, as JSON-serialisable data."""
        return {"t": self.t, "x": self.x.tolist(), "t_ref": self.inputs.t_ref,
                "tau_cmd": self.inputs.tau_cmd.tolist(), "p_cmd": self.inputs.p_cmd.tolist(),
                "p_ref": self.inputs.p_ref.tolist(), "tip_forces": self.inputs.tip_forces.tolist()}

    def restore(self, state: dict) -> None:
        """Go back to a `state()`; the solver restarts from it."""
        self.inputs = HeldInputs(self.arm, state["t_ref"], state["tau_cmd"], state["p_cmd"], state["p_ref"],
                                 state["tip_forces"])
        self.integrator.set_state(state["t"], state["x"])
        self.integrator.set_force(self.inputs)


@dataclass
class SimulationResult:
    t: np.ndarray          # (n_t,) s
    q: np.ndarray          # (n_t, 3N) m
    dq: np.ndarray         # (n_t, 3N) m/s
    tips: np.ndarray       # (n_t, N, 3) m, section tips in the task frame
    p_limited: np.ndarray  # (n_t, 3N) bar, the rate limiter's output
    nfev: int              # right-hand-side evaluations
    stats: dict            # the solver's counts (ArmSimulator.stats)


def simulate(arm: ContinuumArm, t_eval, q0, dq0, tau=None, p=None, rtol: float = DEFAULT_RTOL,
             atol: float = DEFAULT_ATOL, method: str | None = None, progress: bool = False,
             jacobian: str = "forward", tip_forces=None) -> SimulationResult:
    """Integrate Eq. 58 and sample q, dq and the section tips at the times t_eval.

    tau (N) is a callable tau(t) -> (3N,) or an array (len(t_eval), 3N) of samples; p (bar) is an
    array of pressure-command samples, tip_forces (N) one (len(t_eval), N, 3) of forces at the section
    tips (task frame).  Samples are held from their time to the next (zero-order hold, as an FMU's
    inputs); pressures pass through the rate limiter and the effective areas.
    method: "CVODE" (the default for samples), or one of scipy's "LSODA" (the default for a callable,
    which needs a Python call at every evaluation), "BDF", "Radau"; jacobian: that of CVODE
    (`ArmSimulator`).
    """
    t_eval = np.asarray(t_eval, dtype=float)
    if t_eval.ndim != 1 or t_eval.size == 0 or not np.all(np.isfinite(t_eval)) or np.any(np.diff(t_eval) <= 0):
        raise ValueError(f"t_eval: expected a non-empty, finite, increasing 1-D array, got {t_eval!r}")
    shape = (t_eval.size, arm.n_dof)
    if callable(tau):
        if p is not None or tip_forces is not None:
            raise ValueError("p, tip_forces: samples go with sampled forces, not with a callable tau")
        sim = ArmSimulator(arm, t_eval[0], q0, dq0, rtol=rtol, atol=atol, method=method or "LSODA")
        if sim.method == CVODE:
            raise ValueError(f"method = {method!r}: a callable tau needs one of scipy's {list(SOLVERS)}")
        sim.integrator.set_force(tau)
        samples = None
    else:
        sim = ArmSimulator(arm, t_eval[0], q0, dq0, rtol=rtol, atol=atol, method=method or DEFAULT_METHOD,
                           jacobian=jacobian)
        samples = [input_samples(x, name, s) for x, name, s in ((tau, "tau", shape), (p, "p", shape),
                                                           (tip_forces, "tip_forces", (*shape[:1], arm.n_sections, 3)))]
    xs = np.empty((t_eval.size, 2 * arm.n_dof))
    p_lim = np.zeros(shape)
    for k, t in enumerate(tqdm(t_eval, desc="simulate", disable=not progress, leave=False)):
        sim.advance(t)
        xs[k], p_lim[k] = sim.x, sim.p_limited
        if samples is not None:
            sim.set_inputs(*(x[k] for x in samples))
    n = arm.n_dof
    return SimulationResult(t=t_eval, q=xs[:, :n], dq=xs[:, n:], tips=arm.tip_positions(xs[:, :n]),
                            p_limited=p_lim, nfev=sim.stats()["rhs_evaluations"], stats=sim.stats())


def input_samples(x, name: str, shape: tuple[int, ...]) -> np.ndarray:
    """Input samples of the given shape (zeros when x is None)."""
    if x is None:
        return np.zeros(shape)
    x = np.asarray(x, dtype=float)
    if x.shape != shape:
        raise ValueError(f"{name}: expected an array of shape {shape}, got {x.shape}")
    return x
