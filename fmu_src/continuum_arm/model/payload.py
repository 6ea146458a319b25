"""A point mass hanging from the arm's tip on a linear spring-damper: parameters and equations.

The payload's equations: a monolithic simulation (arm and mass in one ODE) uses `tip_force` and
`mass_acceleration`; `step_held` is the exact step of the payload FMUs, whose slave (kernel/payload_slave.c)
takes it in C with the same propagator. Everything is in the arm's task frame {O}, SI units.

With the tip at x_tip (velocity v_tip) and the mass at x_m (velocity v_m), the spring of rest length
L_r hangs along -z: its unstretched end-to-end vector is d0 = (0, 0, -L_r), and the force the
spring-damper exerts on the tip is

    F = k (x_m - x_tip - d0) + c (v_m - v_tip)                     (on the mass: -F)
    m dv_m/dt = m g - F.

At rest below a fixed tip the spring carries the weight, and pulls the tip with it: F = m g (down),
x_m = x_tip + d0 + m g / k.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from ..kernel import binding

__all__ = ["PayloadParameters", "mass_acceleration", "rest_position", "spring_offset", "step_held",
           "tip_force"]


@dataclass(frozen=True)
class PayloadParameters:
    """The default payload: a 50 g mass on a spring-damper (omega = sqrt(k/m) = 44.7 rad/s, damping
    ratio c / (2 sqrt(k m)) = 0.2), under the arm's gravity."""

    m: float = 0.05            # kg, a 50 g mass
    k: float = 100.0           # N/m, spring stiffness
    c: float = 0.9             # N s/m, viscous damping of the spring
    rest_length: float = 0.05  # m, unstretched spring, hanging along -z of the task frame
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)  # m/s^2, task frame (the arm's, Sec. 4.1)

    def __post_init__(self):
        problems = []
        for f in fields(self):
            if f.name == "gravity":
                continue
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                problems.append(f"{f.name} = {value!r}: expected a finite number")
        for name, rule, ok in (("m", "> 0 (kg)", lambda x: x > 0), ("k", "> 0 (N/m)", lambda x: x > 0),
                               ("c", ">= 0 (N s/m)", lambda x: x >= 0),
                               ("rest_length", ">= 0 (m)", lambda x: x >= 0)):
            value = getattr(self, name)
            if isinstance(value, (int, float)) and math.isfinite(value) and not ok(value):
                problems.append(f"{name} = {value!r}: expected {rule}")
        g = self.gravity
        try:
            g = tuple(float(x) for x in g)
        except (TypeError, ValueError):
            g = None
        if g is None or len(g) != 3 or not all(math.isfinite(x) for x in g):
            problems.append(f"gravity = {self.gravity!r}: expected 3 finite numbers (m/s^2)")
        else:
            object.__setattr__(self, "gravity", g)
        if problems:
            raise ValueError("PayloadParameters refused:\n  " + "\n  ".join(problems))

    @property
    def g(self) -> np.ndarray:
        """The gravity vector (3,) in m/s^2."""
        return np.array(self.gravity)


def spring_offset(params: PayloadParameters) -> np.ndarray:
    """d0 = (0, 0, -rest_length): the unstretched spring from the tip to the mass (m)."""
    return np.array([0.0, 0.0, -params.rest_length])


def tip_force(params: PayloadParameters, x_tip, v_tip, x_m, v_m) -> np.ndarray:
    """The force (3,) in N that the spring-damper exerts ON the arm's tip, task frame:
    F = k (x_m - x_tip - d0) + c (v_m - v_tip)."""
    x_tip, v_tip, x_m, v_m = (np.asarray(a, dtype=float) for a in (x_tip, v_tip, x_m, v_m))
    return params.k * (x_m - x_tip - spring_offset(params)) + params.c * (v_m - v_tip)


def mass_acceleration(params: PayloadParameters, x_tip, v_tip, x_m, v_m) -> np.ndarray:
    """dv_m/dt (3,) in m/s^2: g - F / m (the mass feels the opposite of the force on the tip)."""
    return params.g - tip_force(params, x_tip, v_tip, x_m, v_m) / params.m


def rest_position(params: PayloadParameters, x_tip) -> np.ndarray:
    """Where the mass hangs at rest below a fixed tip x_tip: x_tip + d0 + m g / k (m)."""
    return np.asarray(x_tip, dtype=float) + spring_offset(params) + params.m * params.g / params.k


def step_held(params: PayloadParameters, x_tip, v_tip, x_m, v_m, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The mass state (x_m, v_m) after h seconds, exactly, with the tip moving as x_tip + v_tip t.

    The tip follows a first-order hold of its position from its velocity, not a zero-order hold: the
    two inputs then describe one consistent motion (a held position with a non-zero velocity would
    make the damper pull against a tip that the spring sees standing still), and a tip moving at a
    constant velocity is followed exactly whatever the step. Over the step the deviation from the
    moving rest position, e = x_m - rest_position(x_tip + v_tip t), obeys the homogeneous
    e'' = -(k/m) e - (c/m) e' (the tip's acceleration is zero), solved with the matrix exponential in
    closed form (`binding.payload_propagator`: the C function the payload FMUs step with).
    """
    x_tip, v_tip, x_m, v_m = (np.asarray(a, dtype=float) for a in (x_tip, v_tip, x_m, v_m))
    if not (math.isfinite(h) and h >= 0.0):
        raise ValueError(f"h = {h!r}: expected a finite number >= 0 (s)")
    phi = binding.payload_propagator(params.k / params.m, params.c / params.m, float(h))
    e, de = x_m - rest_position(params, x_tip), v_m - v_tip
    e_h = phi[0, 0] * e + phi[0, 1] * de
    de_h = phi[1, 0] * e + phi[1, 1] * de
    return rest_position(params, x_tip + v_tip * h) + e_h, v_tip + de_h
