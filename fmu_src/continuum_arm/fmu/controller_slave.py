"""The tracking controller FMU's interface: tip position in, the arm's pressure commands out, FMI 2.0 CS.

Its slave is kernel/controller_slave.c (the law, the path table it reads from its model file, the
validation, the refusals, the episode warnings and the FMU state), run by the standalone FMU under
kernel/fmi2.c. This module is what the builder needs of it: the variables of a controller of n
pressures, in value-reference order, and their start values (written into the slave's model file by
`continuum_arm.control.tracking.controller_model_file`).
"""
from __future__ import annotations

from ..names import AXES, vector
from .variables import CONTINUOUS, FIXED, INPUT, OUTPUT, P_MAX_DEFAULT, PARAMETER, Variable

# The parameters, in value-reference order after the outputs (controller_slave.c FREQUENCY ... DYNAMICS):
# name, unit, description, default.
PARAMETERS: tuple[tuple[str, str, str, float], ...] = (
    ("frequency", "Hz", "laps of the path per second once the hold is over", 0.1),
    ("t_hold", "s", "time from the start during which the target stays on the path's first point and the "
                    "feedback is off (the arm settles there from the straight pose)", 8.0),
    ("Kp", "1", "proportional gain of the tip error, through the pseudo-inverse of the static gain", 0.05),
    ("Ki", "1/s", "integral gain of the tip error, through the pseudo-inverse of the static gain", 0.2),
    ("p_max", "bar", "largest pressure command (the arm FMU's p_max)", P_MAX_DEFAULT),
    ("rate_limit", "bar/s", "largest rate of the pressure commands, from 0 at the start (the arm FMU's "
                            "pressure_rate; 0: none)", 12.5),
    ("dynamics", "1", "1: the inverse dynamics of moving along the path in the feedforward; 0: the inverse "
                      "statics alone", 1.0),
)


def variables(n: int) -> tuple[Variable, ...]:
    """Every variable of the controller of n pressures, in value-reference order."""
    tip = tuple(Variable(name, INPUT, CONTINUOUS, "m", f"{a} of the arm's tracked tip in the task frame [m]", ())
                for a, name in zip(AXES, vector("tip")))
    p = tuple(Variable(f"p[{k}]", OUTPUT, CONTINUOUS, "bar", f"pressure command of actuator {k} [bar]", ())
              for k in range(1, n + 1))
    target = tuple(Variable(name, OUTPUT, CONTINUOUS, "m", f"{a} of the target on the path in the task frame [m]", ())
                   for a, name in zip(AXES, vector("target")))
    params = tuple(Variable(name, PARAMETER, FIXED, unit, f"{text} [{unit}]", ())
                   for name, unit, text, _ in PARAMETERS)
    return tip + p + target + params


def start_values(tip0, settings: dict[str, float] | None = None) -> dict[str, float]:
    """FMI name -> start value of the inputs (the tip at `tip0`, m) and parameters (PARAMETERS' defaults,
    `settings` instead where given: a name that is not a parameter is refused)."""
    defaults = {name: value for name, _, _, value in PARAMETERS}
    unknown = sorted(set(settings or {}) - set(defaults))
    if unknown:
        raise ValueError(f"controller settings {unknown}: not parameters of the controller (expected some of "
                         f"{list(defaults)})")
    values = {**defaults, **{k: float(v) for k, v in (settings or {}).items()}}
    values.update({name: float(x) for name, x in zip(vector("tip"), tip0)})
    return values
