"""The payload FMU's slave: a point mass on a spring-damper below the arm's tip (issue 12), FMI 2.0 CS.

Connected to the arm FMU by a co-simulation master: the arm's tip position and velocity in, the force
on the tip out. The equations are those of `continuum_arm.payload`; each doStep is its exact
`step_held` (the tip moving on from its position at its velocity over the step).

The force output at a communication point t is the spring-damper's with the mass state at t and the
tip where the held inputs put it at t (x_tip + v_tip (t - t_set)). It does not change when a master
sets new tip inputs before the next step: so the values a master exchanges do not depend on the order
in which it reads outputs and sets inputs.

As the arm's slave (fmu/slave.py), no callback lets an exception escape (pythonfmu would turn it into
fmi2Fatal): the parameters are validated at the end of initialization and a refusal is kept for every
later doStep; a doStep with a non-finite input or a wrong time is discarded (returns False) with an
error naming the variable and its value, the state kept.
"""
from __future__ import annotations

import copy
import json
import math
import traceback
from pathlib import Path
from typing import Any

import numpy as np
from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

from .. import payload
from ..payload import PayloadParameters
from .slave import INITIALIZATION, INSTANTIATED, STEPPING, TERMINATED, TIME_RTOL, ContinuumArmSlave
from .variables import CONTINUOUS, FIXED, INPUT, OUTPUT, PARAMETER, Variable

CONFIG_NAME = "continuum_arm_payload.json"  # in the FMU's resources, written by the builder
CONFIG_FORMAT = 1                           # layout version of that file
STATE_FORMAT = 1                            # layout version of a saved FMU state
AXES = ("x", "y", "z")
GRAVITY = ("g[1]", "g[2]", "g[3]")          # the parameters of PayloadParameters.gravity


def _vector(prefix: str, causality: str, variability: str, unit: str, text: str, velocity: bool = False):
    """The three task-frame components of one vector: prefix.x (or .vx for a velocity) ..."""
    return tuple(Variable(f"{prefix}.{'v' if velocity else ''}{axis}", causality, variability, unit,
                          f"{axis} of {text} in the task frame [{unit}]", ())
                 for axis in AXES)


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
TIP_X, F, MASS_X, MASS0_X = ([f"{prefix}.{axis}" for axis in AXES] for prefix in ("tip", "F", "mass", "mass0"))
TIP_V, MASS_V, MASS0_V = ([f"{prefix}.v{axis}" for axis in AXES] for prefix in ("tip", "mass", "mass0"))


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


def parameters_of(values: dict[str, float]) -> PayloadParameters:
    """The PayloadParameters of the FMI parameter values; raises ValueError naming the fields."""
    return PayloadParameters(m=values["m"], k=values["k"], c=values["c"], rest_length=values["rest_length"],
                             gravity=tuple(values[n] for n in GRAVITY))


def load_config(resources: str | Path) -> dict[str, Any]:
    """The builder's configuration in a resources folder, checked for the fields the slave needs."""
    path = Path(resources) / CONFIG_NAME
    config = json.loads(path.read_text(encoding="utf-8"))
    if config.get("format") != CONFIG_FORMAT:
        raise ValueError(f"{path}: format = {config.get('format')!r}, expected {CONFIG_FORMAT}")
    for key in ("model_identifier", "start"):
        if key not in config:
            raise ValueError(f"{path}: missing key {key!r}")
    return config


class PayloadSlave(Fmi2Slave):
    """A point mass hanging from the arm's tip on a spring-damper, as an FMI 2.0 CS slave."""

    author = "continuum_arm"
    description = ("A point mass hanging from a continuum arm's tip on a linear spring-damper: tip position "
                   "and velocity in, the force on the tip out; stepped exactly")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-3)

    # The arm slave's getters and setters by value reference: an unknown reference or a non-Real type is
    # logged as an error (the loader returns fmi2Error), never raised. They use only self.vars, self.log.
    _variable = ContinuumArmSlave._variable
    get_real, set_real = ContinuumArmSlave.get_real, ContinuumArmSlave.set_real
    _not_real = ContinuumArmSlave._not_real
    get_integer, get_boolean, get_string = (ContinuumArmSlave.get_integer, ContinuumArmSlave.get_boolean,
                                            ContinuumArmSlave.get_string)
    set_integer, set_boolean, set_string = (ContinuumArmSlave.set_integer, ContinuumArmSlave.set_boolean,
                                            ContinuumArmSlave.set_string)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        config = load_config(self.resources)
        self.modelName = config["model_identifier"]
        self._values: dict[str, float] = {name: float(x) for name, x in config["start"].items()}
        self._mode = INSTANTIATED
        self._t0 = 0.0
        self._t = 0.0
        self._refused: str | None = None
        self._params: PayloadParameters | None = None  # those of the running instance
        self._start_params = parameters_of(self._values)  # the built ones, for the outputs until then
        self._x = np.array([self._values[n] for n in MASS0_X])  # the mass state
        self._v = np.array([self._values[n] for n in MASS0_V])
        self._outputs = self._outputs_at(0.0)
        for v in VARIABLES:
            self.register_variable(Real(v.name, causality=Fmi2Causality[v.causality],
                                        variability=Fmi2Variability[v.variability],
                                        description=v.description, getter=self._getter(v),
                                        setter=self._setter(v)), nested=False)

    # -- variables ---------------------------------------------------------------------------
    def _getter(self, v: Variable):
        if v.is_output:
            return lambda: self._outputs[v.name]
        return lambda: self._values[v.name]

    def _setter(self, v: Variable):
        def set_value(value) -> None:
            if v.is_output:
                self.log(f"{v.name} is an output; setting it to {value!r} is ignored", Fmi2Status.error)
            elif v.causality == PARAMETER and self._mode not in (INSTANTIATED, INITIALIZATION):
                self.log(f"{v.name} is a fixed parameter; it can only be set before the end of "
                         f"initialization (now {self._mode}); {value!r} is ignored", Fmi2Status.error)
            else:
                self._values[v.name] = float(value)  # validated when initialization ends / at doStep
        return set_value

    def _inputs(self, names: list[str]) -> np.ndarray:
        return np.array([self._values[n] for n in names])

    def _outputs_at(self, dt: float) -> dict[str, float]:
        """The outputs with the mass state now and the tip where the held inputs put it `dt` after they
        were set (the force uses the built parameters until initialization ends)."""
        params = self._params or self._start_params
        x_tip, v_tip = self._inputs(TIP_X), self._inputs(TIP_V)
        force = payload.tip_force(params, x_tip + v_tip * dt, v_tip, self._x, self._v)
        return {**dict(zip(F, force.tolist())), **dict(zip(MASS_X, self._x.tolist())),
                **dict(zip(MASS_V, self._v.tolist()))}

    def _parameter_problems(self) -> tuple[PayloadParameters | None, list[str]]:
        """The parameters, or None and every problem, each naming the FMI variable, its value and the rule."""
        values, problems, params = self._values, [], None
        try:
            params = parameters_of(values)
        except ValueError as err:
            lines = str(err).splitlines()[1:]
            problems += [line.strip().replace("gravity = ", f"{', '.join(GRAVITY)} = ") for line in lines]
        flag = values["mass0_at_rest"]
        if flag not in (0.0, 1.0):
            problems.append(f"mass0_at_rest = {flag!r}: expected 0 or 1")
        start = (TIP_X + TIP_V) if flag == 1.0 else (MASS0_X + MASS0_V)
        problems += [f"{n} = {values[n]!r}: expected a finite number" for n in start if not math.isfinite(values[n])]
        return (params if not problems else None), problems

    # -- FMI callbacks -----------------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        try:
            self._t0 = float(start_time)
        except Exception as err:
            self.log(f"setupExperiment: start time {start_time!r}: {type(err).__name__}: {err}", Fmi2Status.error)

    def enter_initialization_mode(self):
        self._mode = INITIALIZATION

    def exit_initialization_mode(self):
        self._mode = STEPPING
        try:
            self._refused, self._params = None, None
            params, problems = self._parameter_problems()
            if not math.isfinite(self._t0):
                problems.append(f"start time = {self._t0!r}: expected a finite number (s)")
            if problems:
                count = len(problems)
                self._refused = "\n  ".join([f"parameters refused at the end of initialization ({count} problem"
                                             f"{'s' if count != 1 else ''}):", *problems])
                self.log(self._refused + "\nEvery doStep of this instance will be discarded.", Fmi2Status.error)
                return True
            self._params, self._t = params, self._t0
            if self._values["mass0_at_rest"] == 1.0:
                self._x = payload.rest_position(params, self._inputs(TIP_X))
                self._v = np.zeros(3)
            else:
                self._x, self._v = self._inputs(MASS0_X), self._inputs(MASS0_V)
            self._outputs = self._outputs_at(0.0)
        except Exception as err:
            self._refused = f"initialization failed: {type(err).__name__}: {err}"
            self.log(f"{self._refused}\n{traceback.format_exc()}", Fmi2Status.error)
        return True

    def do_step(self, current_time, step_size):
        try:
            return self._do_step(float(current_time), float(step_size))
        except Exception as err:
            self.log(f"doStep(t = {current_time!r} s, h = {step_size!r} s) failed: {type(err).__name__}: {err}; "
                     f"state and outputs kept at t = {self._t!r} s\n{traceback.format_exc()}", Fmi2Status.error)
            return False

    def _do_step(self, t: float, h: float) -> bool:
        where = f"doStep(t = {t!r} s, h = {h!r} s)"
        if self._refused is not None:
            self.log(f"{where} discarded: {self._refused}", Fmi2Status.error)
            return False
        if self._mode != STEPPING or self._params is None:
            self.log(f"{where} discarded: the instance is {self._mode}, not initialized for stepping",
                     Fmi2Status.error)
            return False
        kept = f"state and outputs kept at t = {self._t!r} s"
        if not (math.isfinite(h) and h > 0.0):
            self.log(f"{where} discarded: step size h = {h!r} s: expected a finite number > 0; {kept}",
                     Fmi2Status.error)
            return False
        if not (math.isfinite(t) and abs(t - self._t) <= TIME_RTOL * max(1.0, abs(self._t))):
            self.log(f"{where} discarded: currentCommunicationPoint t = {t!r} s: expected the end of the last "
                     f"step, {self._t!r} s; {kept}", Fmi2Status.error)
            return False
        units = {v.name: v.unit for v in VARIABLES}
        bad = [f"{n} = {self._values[n]!r} ({units[n]})" for n in TIP_X + TIP_V if not math.isfinite(self._values[n])]
        if bad:
            self.log(f"{where} discarded: input {', '.join(bad)}: expected a finite number; {kept}",
                     Fmi2Status.error)
            return False
        self._x, self._v = payload.step_held(self._params, self._inputs(TIP_X), self._inputs(TIP_V),
                                             self._x, self._v, h)
        self._t = t + h
        self._outputs = self._outputs_at(h)
        return True

    def terminate(self):
        self._mode = TERMINATED

    # -- FMU state ---------------------------------------------------------------------------
    # Complete: mode, times, every input and parameter value, the mass state, the outputs, the refusal
    # (the parameters are rebuilt from the values). pythonfmu serializes it as JSON.
    def _get_fmu_state(self) -> dict[str, Any]:
        return {"format": STATE_FORMAT, "mode": self._mode, "t0": self._t0, "t": self._t,
                "values": dict(self._values), "x": self._x.tolist(), "v": self._v.tolist(),
                "outputs": dict(self._outputs), "refused": self._refused}

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        try:
            if state.get("format") != STATE_FORMAT or set(state.get("values", ())) != set(self._values):
                self.log(f"setFMUstate: not a state of this FMU (format {state.get('format')!r}); ignored",
                         Fmi2Status.error)
                return
            state = copy.deepcopy(state)
            values = state["values"]
            params = None
            if state["refused"] is None and state["mode"] in (STEPPING, TERMINATED):
                params = parameters_of(values)
            self._mode, self._t0, self._t, self._values = state["mode"], float(state["t0"]), float(state["t"]), values
            self._x, self._v = np.array(state["x"], dtype=float), np.array(state["v"], dtype=float)
            self._outputs, self._refused, self._params = state["outputs"], state["refused"], params
        except Exception as err:
            self.log(f"setFMUstate failed, the instance is unchanged: {type(err).__name__}: {err}\n"
                     f"{traceback.format_exc()}", Fmi2Status.error)
