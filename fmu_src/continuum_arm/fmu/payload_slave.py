"""The payload FMU's interface: a point mass on a spring-damper below the arm's tip, FMI 2.0 CS.

Connected to the arm FMU by a co-simulation master: the arm's tip position and velocity in, the force
on the tip out. Both payload FMUs run the payload's slave in C (kernel/payload_slave.h: the held tip
inputs, the exact step of `continuum_arm.model.payload.step_held`, the validation, the refusals, the outputs
and the FMU state): the standalone FMU under kernel/fmi2.c, the pythonfmu FMU through
`fmu.slave.PayloadSlave`. This module is what the builder needs of it: the variables, in
value-reference order, and their start values (written into the C slave's model file,
`standalone.payload_model_file`).

The force output at a communication point t is the spring-damper's with the mass state at t and the
tip where the held inputs put it at t (x_tip + v_tip (t - t_set)). It does not change when a master
sets new tip inputs before the next step: so the values a master exchanges do not depend on the order
in which it reads outputs and sets inputs.
"""
from __future__ import annotations

from ..model import payload
from ..model.payload import PayloadParameters
from ..names import AXES, POSITION, VELOCITY, vector
from .variables import CONTINUOUS, FIXED, INPUT, OUTPUT, PARAMETER, Variable

GRAVITY = ("g[1]", "g[2]", "g[3]")          # the parameters of PayloadParameters.gravity


def _vector(prefix: str, causality: str, variability: str, unit: str, text: str, velocity: bool = False):
    """The three task-frame components of one vector: prefix.x (or .vx for a velocity) ..."""
    names = vector(prefix, VELOCITY if velocity else POSITION)
    return tuple(Variable(name, causality, variability, unit, f"{axis} of {text} in the task frame [{unit}]", ())
                 for axis, name in zip(AXES, names))


# Every variable of the payload FMU, in value-reference order (the builder writes units from it).
VARIABLES: tuple[Variable, ...] = (
    *_vector("tip", INPUT, CONTINUOUS, "m", "the arm's tip position (where the spring hangs)"),
    *_vector("tip", INPUT, CONTINUOUS, "m/s", "the arm's tip velocity", velocity=True),
    *_vector("F", OUTPUT, CONTINUOUS, "N", "the force of the spring-damper on the arm's tip"),
    *_vector("mass", OUTPUT, CONTINUOUS, "m", "the mass's position"),
    *_vector("mass", OUTPUT, CONTINUOUS, "m/s", "the mass's velocity", velocity=True),
    Variable("m", PARAMETER, FIXED, "kg", "the hanging mass [kg]", ()),
    Variable("k", PARAMETER, FIXED, "N/m", "stiffness of the spring [N/m]", ()),
    Variable("c", PARAMETER, FIXED, "N.s/m", "viscous damping of the spring [N.s/m]", ()),
    Variable("rest_length", PARAMETER, FIXED, "m", "unstretched length of the spring, hanging along -z [m]", ()),
    *(Variable(name, PARAMETER, FIXED, "m/s2", f"{axis} of the gravity vector in the task frame [m/s2]", ())
      for name, axis in zip(GRAVITY, AXES)),
    Variable("mass0_at_rest", PARAMETER, FIXED, "1",
             "1: the mass starts at rest below the tip inputs at the end of initialization, mass0.* ignored; "
             "0: it starts at mass0.* [1]", ()),
    *_vector("mass0", PARAMETER, FIXED, "m", "the mass's start position (if mass0_at_rest = 0)"),
    *_vector("mass0", PARAMETER, FIXED, "m/s", "the mass's start velocity (if mass0_at_rest = 0)", velocity=True),
)
_NAMES = [v.name for v in VARIABLES]
TIP_X, MASS0_X = (vector(prefix) for prefix in ("tip", "mass0"))
TIP_V, MASS0_V = (vector(prefix, VELOCITY) for prefix in ("tip", "mass0"))


def start_values(params: PayloadParameters, tip0) -> dict[str, float]:
    """FMI name -> start value of every input and parameter: the tip at `tip0` (m) at rest, the mass at
    rest below it."""
    values = {"m": params.m, "k": params.k, "c": params.c, "rest_length": params.rest_length,
              "mass0_at_rest": 1.0}
    values.update(zip(GRAVITY, params.gravity))
    values.update(zip(TIP_X, tip0))
    values.update(zip(TIP_V, (0.0, 0.0, 0.0)))
    values.update(zip(MASS0_X, payload.rest_position(params, tip0)))
    values.update(zip(MASS0_V, (0.0, 0.0, 0.0)))
    return {name: float(values[name]) for name in _NAMES if name in values}

