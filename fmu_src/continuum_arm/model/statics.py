"""Static equilibrium of Eq. 58 (ddq = dq = 0): G(q) + K(q) q = tau + A p + sum_i J_i(q)^T F_i.

Actuator forces tau (N), pressures p (bar, through the effective areas, Sec. 5.1) and forces F_i (N, task
frame) at the section tips (`ContinuumArm.external_force`) hold the arm at rest in a pose q*; the
scenarios' analysis and the FMU tests find it here.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import root

from .actuation import elastic_stiffness, pressure_to_force
from .arm import ContinuumArm

FD_STEP = 1e-7      # m, central-difference step of d(G - tau_ext)/dq in the Newton Jacobian
FORCE_TOL = 1e-9    # N, q* is accepted where max |residual| is below this
XTOL = 1e-13        # relative step tolerance of scipy's hybr
LOAD_STEPS = 10     # steps of the load when Newton's method fails from the start pose


@dataclass(frozen=True)
class Equilibrium:
    """The outcome of `equilibrium`: the pose q* (3N,), its force residual (3N,) N, and whether the
    residual is below FORCE_TOL (`converged`)."""

    q: np.ndarray
    residual: np.ndarray
    converged: bool


def _loads(arm: ContinuumArm, tau, p, tip_forces) -> tuple[np.ndarray, np.ndarray | None]:
    """(tau + A p, tip forces) from the optional inputs, checked."""
    zero = np.zeros(arm.n_dof)
    tau = zero if tau is None else arm.as_vector(tau, "tau")
    p = zero if p is None else arm.as_vector(p, "p")
    return tau + pressure_to_force(p, arm.params.per_actuator("area")), arm.as_tip_forces(tip_forces)


def _load_force(arm: ContinuumArm, q: np.ndarray, F: np.ndarray | None) -> np.ndarray:
    """G(q) - sum_i J_i^T F_i, from one pass of the recursion."""
    terms = arm.kernel.terms(np.ascontiguousarray(q), F=F)
    return terms["G"] if F is None else terms["G"] - terms["tau_ext"]


def _residual(arm: ContinuumArm, q: np.ndarray, tau_p: np.ndarray, F: np.ndarray | None) -> np.ndarray:
    return _load_force(arm, q, F) + arm.elastic_force(q) - tau_p


def _tangent_stiffness(arm: ContinuumArm, q: np.ndarray, F: np.ndarray | None) -> np.ndarray:
    """The elastic tangent stiffness (exact) plus d(G - tau_ext)/dq by central differences (step FD_STEP)."""
    K = np.diag(elastic_stiffness(q, *arm.stiffness_law))
    for j in range(arm.n_dof):
        e = np.zeros(arm.n_dof)
        e[j] = FD_STEP
        K[:, j] += (_load_force(arm, q + e, F) - _load_force(arm, q - e, F)) / (2.0 * FD_STEP)
    return K


def tangent_stiffness(arm: ContinuumArm, q, tip_forces=None) -> np.ndarray:
    """d residual / dq (3N, 3N), N/m: the static stiffness d(G + K(q) q - sum_i J_i^T F_i)/dq of Eq. 58 at
    q, with tip_forces ((N, 3) N) held. The Newton Jacobian of `equilibrium`; positive definite at a
    stable rest pose."""
    return _tangent_stiffness(arm, arm.as_vector(q, "q"), arm.as_tip_forces(tip_forces))


def residual(arm: ContinuumArm, q, tau=None, p=None, tip_forces=None) -> np.ndarray:
    """G(q) + K(q) q - tau - A p - sum_i J_i^T F_i per actuator (N): zero at rest (Eq. 58)."""
    return _residual(arm, arm.as_vector(q, "q"), *_loads(arm, tau, p, tip_forces))


def equilibrium(arm: ContinuumArm, tau=None, p=None, tip_forces=None, q0=None) -> Equilibrium:
    """The pose q* nearest q0 (default: straight) at which the arm rests under tau (N), pressures p (bar,
    held: the rate limiter's output has reached them) and tip_forces ((N, 3) N), by Newton's method
    (scipy's hybr) on `residual`. Where the elastic law has several equilibria (below), q0 picks one;
    when Newton fails from q0 it starts from the actuator-wise elastic guess tau_k / Kmin_k, then applies
    the loads in LOAD_STEPS steps, each solved from the last.

    The Jacobian is the tangent stiffness of the tanh law plus d(G - tau_ext)/dq by central
    differences. Near l = 0 that stiffness is ~5e5 N/m, so a pose 1e-8 m from q* already leaves a force
    residual of ~5e-3 N: |q - q*| is the better measure of "at rest" for a simulated pose. Far from rest
    the elastic law can have several equilibria; `converged` is False when none is found.
    """
    tau_p, F = _loads(arm, tau, p, tip_forces)
    q0 = np.zeros(arm.n_dof) if q0 is None else arm.as_vector(q0, "q0")
    law = arm.stiffness_law   # (Kmin, Kmax, mu, lmin, lmax) per actuator, for the elastic start guess

    def solve(scale: float, start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        load, forces = scale * tau_p, None if F is None else scale * F

        x = root(lambda q: _residual(arm, q, load, forces), start,
                 jac=lambda q: _tangent_stiffness(arm, q, forces), method="hybr",
                 options={"xtol": XTOL}).x
        return x, _residual(arm, x, load, forces)

    # hybr's own step test can fail at a start already at rest (no progress left to make below round-off),
    # so success is judged on the residual. From q0 Newton can stall at a fold of the elastic law (with
    # lmin = 0, K(l) l has a local maximum of ~70 N at l ~ 3e-4 m, Sec. 4.3): then start each actuator
    # where Kmin alone would carry its load, then apply the loads in steps.
    q, r = solve(1.0, q0)
    if not np.abs(r).max() < FORCE_TOL:
        q, r = solve(1.0, np.clip(tau_p / law[0], law[3], law[4]) if np.all(law[0] > 0) else q0)
    if not np.abs(r).max() < FORCE_TOL:
        q = q0
        for scale in np.linspace(0.0, 1.0, LOAD_STEPS + 1)[1:]:
            q, r = solve(scale, q)
    return Equilibrium(q=q, residual=r, converged=bool(np.abs(r).max() < FORCE_TOL))
