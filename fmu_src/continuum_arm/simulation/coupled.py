"""The arm and a payload in one ODE: the monolithic reference of the two-FMU system.

The payload (`continuum_arm.model.payload`: a point mass on a spring-damper hanging from a section tip) pushes
on that tip with F(q, dq, x_m, v_m); the arm takes it as a tip force (Eq. 58 with tau_ext = J_i^T F),
the mass the opposite force. The state is [q, dq, x_m, v_m]; the inputs (tau, p) are held between
sample times as in `simulation.simulate`, pressures through the rate limiter. scipy's LSODA integrates
it (the right-hand side is Python around the compiled kernel), one solver run per held stretch.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp
from tqdm import tqdm

from ..model import payload as payload_model
from ..model.arm import ContinuumArm
from .integration import FIRST_STEP, HeldInputs, IntegrationError, input_samples

DEFAULT_RTOL = 1e-9    # the reference of the co-simulation: well below its coupling error
DEFAULT_ATOL = 1e-12   # m, m/s
FD_RELATIVE_STEP = 1e-7  # central-difference step of df/dx in `coupling_error`, relative to each state's scale


@dataclass
class CoupledResult:
    t: np.ndarray          # (n_t,) s
    q: np.ndarray          # (n_t, 3N) m
    dq: np.ndarray         # (n_t, 3N) m/s
    tips: np.ndarray       # (n_t, N, 3) m, section tips
    tip_velocity: np.ndarray  # (n_t, 3) m/s, of the tip the payload hangs from
    mass: np.ndarray       # (n_t, 3) m, the payload's position
    mass_velocity: np.ndarray  # (n_t, 3) m/s
    force: np.ndarray      # (n_t, 3) N, the force of the payload on the tip
    actuator_force: np.ndarray  # (n_t, 3N) N, tau + A p_limited from each sample on (after a step there)

    def at(self, rows: np.ndarray) -> CoupledResult:
        """The samples `rows` (indices) only."""
        return CoupledResult(**{f.name: getattr(self, f.name)[rows] for f in fields(self)})


class ArmPayloadODE:
    """The right-hand side of arm + payload, the payload at section `section` (0-based)."""

    def __init__(self, arm: ContinuumArm, params: payload_model.PayloadParameters, section: int):
        self.arm, self.params, self.section = arm, params, section
        self.n = arm.n_dof
        self.forces = np.zeros((arm.n_sections, 3))

    def tip(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity of the payload's tip."""
        kin = self.arm.kernel.tip_kinematics(np.ascontiguousarray(q), np.ascontiguousarray(dq))
        return kin["tips"][self.section], kin["v"][self.section]

    def force(self, x: np.ndarray) -> np.ndarray:
        n = self.n
        x_tip, v_tip = self.tip(x[:n], x[n:2 * n])
        return payload_model.tip_force(self.params, x_tip, v_tip, x[2 * n:2 * n + 3], x[2 * n + 3:])

    def rhs(self, t: float, x: np.ndarray, inputs: Callable[[float], np.ndarray]) -> np.ndarray:
        """dx/dt with the actuator force law inputs(t) (N, e.g. HeldInputs)."""
        n = self.n
        q, dq, x_m, v_m = (np.ascontiguousarray(x[a:b]) for a, b in
                           ((0, n), (n, 2 * n), (2 * n, 2 * n + 3), (2 * n + 3, 2 * n + 6)))
        x_tip, v_tip = self.tip(q, dq)
        self.forces[self.section] = payload_model.tip_force(self.params, x_tip, v_tip, x_m, v_m)
        ddq = self.arm.kernel.forward_dynamics(q, dq, np.asarray(inputs(t), dtype=float), self.forces)
        a_m = payload_model.mass_acceleration(self.params, x_tip, v_tip, x_m, v_m)
        return np.concatenate([dq, ddq, v_m, a_m])


def simulate_with_payload(arm: ContinuumArm, params: payload_model.PayloadParameters, t_eval, q0, dq0,
                          tau=None, p=None, section: int | None = None, mass0=None, mass_velocity0=None,
                          rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL,
                          progress: bool = False) -> CoupledResult:
    """Integrate the arm with the payload hanging from tip `section` (0-based; default the last) and
    sample at t_eval. tau (N) and p (bar) are arrays (len(t_eval), 3N) of samples held from their time to
    the next, as in `simulation.simulate`. The mass starts at mass0 (default: at rest below the start
    tip, `payload.rest_position`) with velocity mass_velocity0 (default 0)."""
    t_eval = np.asarray(t_eval, dtype=float)
    if t_eval.ndim != 1 or t_eval.size == 0 or not np.all(np.isfinite(t_eval)) or np.any(np.diff(t_eval) <= 0):
        raise ValueError(f"t_eval: expected a non-empty, finite, increasing 1-D array, got {t_eval!r}")
    section = arm.n_sections - 1 if section is None else arm.section_index(section)
    system = ArmPayloadODE(arm, params, section)
    shape = (t_eval.size, arm.n_dof)
    tau, p = input_samples(tau, "tau", shape), input_samples(p, "p", shape)
    q0, dq0 = arm.as_vector(q0, "q0"), arm.as_vector(dq0, "dq0")
    x_tip, _ = system.tip(q0, dq0)
    mass0 = payload_model.rest_position(params, x_tip) if mass0 is None else np.asarray(mass0, dtype=float)
    mass_velocity0 = np.zeros(3) if mass_velocity0 is None else np.asarray(mass_velocity0, dtype=float)
    for name, value in (("mass0", mass0), ("mass_velocity0", mass_velocity0)):
        if value.shape != (3,) or not np.all(np.isfinite(value)):
            raise ValueError(f"{name} = {value!r}: expected 3 finite numbers")
    x = np.concatenate([q0, dq0, mass0, mass_velocity0])
    xs = np.empty((t_eval.size, x.size))
    xs[0] = x
    inputs = HeldInputs(arm, t_eval[0], tau[0], p[0], np.zeros(arm.n_dof))
    actuator_force = np.empty(shape)
    # one solver run per held stretch: from each sample where an input changes to the next such sample
    changes = [0] + [k for k in range(1, t_eval.size)
                     if not (np.array_equal(tau[k], tau[k - 1]) and np.array_equal(p[k], p[k - 1]))] + [t_eval.size - 1]
    bar = tqdm(total=float(t_eval[-1] - t_eval[0]), desc="arm + payload", unit="s", disable=not progress, leave=False)
    for a, b in zip(changes[:-1], changes[1:]):
        if b > a:
            span = t_eval[a:b + 1]
            sol = solve_ivp(system.rhs, (span[0], span[-1]), x, method="LSODA", t_eval=span, args=(inputs,),
                            rtol=rtol, atol=atol, first_step=FIRST_STEP)
            if sol.status != 0:
                raise IntegrationError(f"arm + payload: LSODA failed between {span[0]:.6g} s and {span[-1]:.6g} s: "
                                       f"{sol.message}")
            xs[a:b + 1] = sol.y.T
            actuator_force[a:b] = [inputs(s) for s in span[:-1]]
            x = sol.y[:, -1]
            bar.update(float(span[-1] - span[0]))
        inputs = HeldInputs(arm, t_eval[b], tau[b], p[b], inputs.pressure(t_eval[b]))
    actuator_force[-1] = inputs(t_eval[-1])
    bar.close()
    n = arm.n_dof
    kin = [arm.kernel.tip_kinematics(np.ascontiguousarray(row[:n]), np.ascontiguousarray(row[n:2 * n])) for row in xs]
    return CoupledResult(t=t_eval, q=xs[:, :n], dq=xs[:, n:2 * n], tips=np.array([k["tips"] for k in kin]),
                         tip_velocity=np.array([k["v"][section] for k in kin]), mass=xs[:, 2 * n:2 * n + 3],
                         mass_velocity=xs[:, 2 * n + 3:], force=np.array([system.force(row) for row in xs]),
                         actuator_force=actuator_force)


def coupling_error_bound(arm: ContinuumArm, params: payload_model.PayloadParameters, result: CoupledResult,
                         h: float, section: int | None = None) -> np.ndarray:
    """A first-order bound (n_t,) in m on |tip^cosim(t) - tip(t)| of the payload's tip when the two FMUs
    exchange values every h seconds as a Jacobi master does (libcosim, Ecos), at the times result.t of
    the monolithic `result` (sampled finely enough to follow the motion: its sample intervals are the
    grid below). To first order it is proportional to h.

    Derivation. Over a communication step [t_k, t_k + h] the arm holds the force the payload output at
    t_k, computed with the tip velocity input of t_(k-1) (F + c h a_tip to first order, a_tip the tip's
    acceleration), and the payload follows the tip on a first-order hold of (x_tip, v_tip)(t_k), whose
    velocity lags by (s - t_k) a_tip. So the co-simulation is the monolithic system driven by two extra
    forces, on the tip |delta_a(s)| <= h (c |a_tip| + |dF/dt|) and on the mass |delta_m(s)| <= h c |a_tip|
    (the rates: their largest within a sample of s). To first order the state's deviation obeys the
    monolithic system's variational equation e' = A e + B_a delta_a + B_m delta_m, e(0) = 0, A = df/dx
    along the trajectory (central differences), B_a = [0; M^-1 J^T; 0; 0], B_m = [0; 0; 0; I/m], and
    the tip's deviation is C e with C = [J, 0, 0, 0]; so
        |C e(t)| <= int_0^t (||C(t) Phi(t, s) B_a(s)||_2 |delta_a(s)| + ||C(t) Phi(t, s) B_m||_2 |delta_m(s)|) ds,
    Phi the variational equation's transition matrix, taken as expm(A dt) over each sample interval (A
    frozen at the interval's midpoint state and the actuator force at its start), the integral as a sum
    over the intervals. Where the arm snaps through the fold of the tanh law (Sec. 4.3; A has
    eigenvalues of up to ~+500 1/s there) the variational equation grows fast, and the bound is loose by
    a factor 20-130 after the snap (5-7 before it): the deviation there is mostly a shift of the snap's
    time, along the trajectory, which the norms cannot see.
    """
    from scipy.linalg import expm

    section = arm.n_sections - 1 if section is None else arm.section_index(section)
    system = ArmPayloadODE(arm, params, section)
    t, n = result.t, arm.n_dof
    dt = np.diff(t)
    states = np.hstack([result.q, result.dq, result.mass, result.mass_velocity])
    m = states.shape[1]
    eps = FD_RELATIVE_STEP * np.maximum(1.0, np.abs(states).max(axis=0))
    F_rate = np.linalg.norm(np.diff(result.force, axis=0), axis=1) / dt
    a_tip = np.linalg.norm(np.diff(result.tip_velocity, axis=0), axis=1) / dt
    delta_a = h * (params.c * _local_max(a_tip) + _local_max(F_rate))
    delta_m = h * params.c * _local_max(a_tip)
    B_m = np.zeros((m, 3))
    B_m[2 * n + 3:] = np.eye(3) / params.m
    bound = np.zeros(t.size)
    pushed = np.zeros((m, 0))   # Phi(t_j, t_i) [B_a, B_m](t_i) dt_i for every interval i < j, side by side
    for j in range(1, t.size):
        x = 0.5 * (states[j - 1] + states[j])               # the interval's midpoint state
        force = result.actuator_force[j - 1]                # A depends on it (through ddq): its value at the start
        A = np.empty((m, m))
        for k in range(m):
            step = np.zeros(m)
            step[k] = eps[k]
            A[:, k] = (system.rhs(0.0, x + step, lambda _: force)
                       - system.rhs(0.0, x - step, lambda _: force)) / (2 * eps[k])
        B_a = np.zeros((m, 3))
        B_a[n:2 * n] = np.linalg.solve(arm.mass_matrix(x[:n]), arm.tip_jacobian(x[:n], section).T)
        pushed = expm(A * dt[j - 1]) @ np.hstack([pushed, np.hstack([B_a, B_m]) * dt[j - 1]])
        C = arm.tip_jacobian(states[j, :n], section)
        blocks = (C @ pushed[:n]).reshape(3, j, 2, 3)        # (row, interval, [a, m], column)
        gains = np.linalg.norm(blocks.transpose(1, 2, 0, 3), ord=2, axis=(2, 3))   # (interval, [a, m])
        bound[j] = gains[:, 0] @ delta_a[:j] + gains[:, 1] @ delta_m[:j]
    return bound


def _local_max(x: np.ndarray) -> np.ndarray:
    """x[i] replaced by the largest of x[i - 1], x[i], x[i + 1]."""
    padded = np.concatenate([x[:1], x, x[-1:]])
    return np.maximum(np.maximum(padded[:-2], padded[1:-1]), padded[2:])
