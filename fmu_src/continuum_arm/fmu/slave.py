"""The pythonfmu slave: FMI 2.0 co-simulation of Eq. 58 with inputs held over each communication step.

Layer "fmu" of DESIGN.md. The variables are those of `variables.variables(n_sections)`; the
configuration (model identifier, modal order, sections, start values) is read from the JSON file that
the builder puts in the FMU's resources, through the resources folder pythonfmu hands to ``__init__``.
Never from this module's ``__file__``: pythonfmu imports a slave module once per process by name, so
FMUs of different arms loaded into one process share this code, but not their resources.

Errors never escape a callback (pythonfmu turns any Python exception into fmi2Fatal): setters store
values, `exit_initialization_mode` validates the parameters and keeps the refusal, and `do_step`
validates its inputs and returns False (fmi2Discard) with an error message in the log, the state and
the outputs left at the last good time.
"""
from __future__ import annotations

import copy
import json
import math
import traceback
from pathlib import Path
from typing import Any

import numpy as np
from pythonfmu import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from .. import modal
from ..arm import ContinuumArm
from ..parameters import ArmParameters, ParameterError
from ..simulation import ArmSimulator, IntegrationError, StepBudgetError
from . import variables as fmu_vars
from .base import STEPPING, GuardedSlave
from .guards import RangeGuard, actuator_name

CONFIG_NAME = "continuum_arm_fmu.json"  # in the FMU's resources, written by the builder
CONFIG_FORMAT = 1                       # layout version of that file
STATE_FORMAT = 2                        # layout version of a saved FMU state (2: the held tip forces)
# Input changes smaller than this (relative) keep the held value and the running solver: hosts that
# interpolate an input table, as fmpy does (w0 v0 + (1 - w0) v1), return a constant input with a last-bit
# jitter, and restarting the solver at each would make the trajectory depend on the communication step.
INPUT_RTOL = 1e-12
PACKAGE_DIR = "continuum_arm"           # the package inside the resources; its tables are in generated/


def load_config(resources: str | Path) -> dict[str, Any]:
    """The builder's configuration in a resources folder, checked for the fields the slave needs."""
    path = Path(resources) / CONFIG_NAME
    config = json.loads(path.read_text(encoding="utf-8"))
    if config.get("format") != CONFIG_FORMAT:
        raise ValueError(f"{path}: format = {config.get('format')!r}, expected {CONFIG_FORMAT}")
    for key in ("model_identifier", "order", "n_sections", "settings"):
        if key not in config:
            raise ValueError(f"{path}: missing key {key!r}")
    return config


def check_table(cache_dir: Path, order: int) -> str | None:
    """None if the modal table of `order` in `cache_dir` exists and matches this code, else why not.

    The FMU never derives a table (that needs sympy and minutes); the builder ships it.
    """
    path = modal.table_path(order, cache_dir)
    if not path.exists():
        return f"the modal table {path} is missing from the FMU's resources; rebuild the FMU"
    try:
        with np.load(path) as data:
            found = json.loads(str(data["header"])).get("inputs_hash")
    except Exception as err:  # a damaged file
        return f"the modal table {path} cannot be read ({type(err).__name__}: {err}); rebuild the FMU"
    expected = modal.inputs_hash(order)
    if found != expected:
        return (f"the modal table {path} was generated from other inputs (hash {found}, this code expects "
                f"{expected}); rebuild the FMU")
    return None


def _unless_rounding(new: np.ndarray, held: np.ndarray) -> np.ndarray:
    """`new`, except where it differs from `held` by no more than rounding (INPUT_RTOL): there `held`."""
    return np.where(np.abs(new - held) <= INPUT_RTOL * np.abs(held), held, new)


class ContinuumArmSlave(GuardedSlave):
    """Modal dynamics of a multisection continuum arm (Godage et al., IJRR 2016) as an FMI 2.0 CS slave."""

    author = "continuum_arm"
    description = ("Modal spatial dynamics of a variable-length multisection continuum arm "
                   "(Godage et al., IJRR 2016), Eq. 58 integrated with a stiff solver")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=1.0 / 30.0)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        config = load_config(self.resources)
        self.modelName = config["model_identifier"]
        self._order = int(config["order"])
        self._n = int(config["n_sections"])
        self._template = config["settings"]
        self._cache_dir = Path(self.resources) / PACKAGE_DIR / "generated"
        self._vars = fmu_vars.variables(self._n)
        self._values = fmu_vars.start_values(self._template, self._n)  # inputs and parameters, FMI names
        self._arm: ContinuumArm | None = None
        self._arm_key: str | None = None      # the parameters and order self._arm was built from
        self._sim: ArmSimulator | None = None
        self._sim_settings: dict | None = None  # the settings the simulator was built from
        self._guard: RangeGuard | None = None   # the range checks of the running simulation
        self._outputs = self._initial_outputs()
        self._register(self._vars, lambda v: fmu_vars.get_path(self._outputs, v.path))

    def _initial_outputs(self) -> dict[str, Any]:
        """Outputs before initialization ends: the start pose of the configured arm, at rest."""
        s = self._template
        n = len(s["q0"])
        nan = [[math.nan] * 3 for _ in range(self._n)]
        outputs = {"q": list(s["q0"]), "dq": list(s["dq0"]), "p_limited": [0.0] * n, "tip": nan,
                   "tip_velocity": nan, "tip_frame": [[math.nan] * 9 for _ in range(self._n)]}
        try:
            outputs.update(self._tip_outputs(self._arm_for(s), np.array(s["q0"], dtype=float),
                                             np.array(s["dq0"], dtype=float)))
        except Exception as err:
            self.log(f"cannot compute the start tips: {type(err).__name__}: {err}", Fmi2Status.warning)
        return outputs

    @staticmethod
    def _tip_outputs(arm: ContinuumArm, q: np.ndarray, dq: np.ndarray) -> dict[str, Any]:
        """The section tips' positions, velocities and frames at (q, dq), one pass of the recursion."""
        tips = arm._model.tip_kinematics(np.ascontiguousarray(q), np.ascontiguousarray(dq))
        return {"tip": tips["tips"].tolist(), "tip_velocity": tips["v"].tolist(),
                "tip_frame": tips["R"].reshape(-1, 9).tolist()}

    def _outputs_of(self, sim: ArmSimulator, arm: ContinuumArm) -> dict[str, Any]:
        return {"q": sim.q.tolist(), "dq": sim.dq.tolist(), "p_limited": sim.p_limited.tolist(),
                **self._tip_outputs(arm, sim.q, sim.dq)}

    # -- model construction ------------------------------------------------------------------
    def _arm_for(self, settings: dict[str, Any]) -> ContinuumArm:
        """The arm of the settings' parameters (reused when they did not change); raises on problems."""
        key = json.dumps([settings["arm"], self._order], sort_keys=True)
        if self._arm is None or key != self._arm_key:
            problem = check_table(self._cache_dir, self._order)
            if problem:
                raise RuntimeError(problem)
            params = ArmParameters.from_dict(settings["arm"])
            self._arm = ContinuumArm(params, self._order, cache_dir=self._cache_dir, progress=False)
            self._arm_key = key
        return self._arm

    def _simulator(self, settings: dict[str, Any], t0: float) -> tuple[ArmSimulator, ContinuumArm]:
        arm = self._arm_for(settings)
        sim = ArmSimulator(arm, t0, settings["q0"], settings["dq0"], rtol=settings["rtol"], atol=settings["atol"],
                           max_steps=int(settings["max_steps"]))
        return sim, arm

    def _parameter_problems(self, settings: dict[str, Any]) -> list[str]:
        """Every problem of the parameters, each line naming the FMI variable, its value and the rule."""
        problems: list[str] = []
        try:
            ArmParameters.from_dict(settings["arm"])
        except ParameterError as err:
            names = fmu_vars.parameter_error_names(self._n)
            for line in err.problems:
                path = max((p for p in names if line == p or line.startswith((p + " ", p + ":"))),
                           key=len, default=None)
                problems.append(names[path] + line[len(path):] if path else line)
        for key, unit in (("q0", "m"), ("dq0", "m/s")):
            for k, x in enumerate(settings[key]):
                if not math.isfinite(x):
                    problems.append(f"{key}[{k + 1}] = {x!r}: expected a finite number ({unit})")
        budget = settings["max_steps"]
        if not (math.isfinite(budget) and budget >= 1 and budget == int(budget)):
            problems.append(f"max_steps = {budget!r}: expected a whole number >= 1 (solver steps per doStep)")
        for key in ("rtol", "atol", "p_max"):
            x = settings[key]
            if not (math.isfinite(x) and x > 0.0):
                problems.append(f"{key} = {x!r}: expected a finite number > 0")
        return problems

    # -- FMI callbacks -----------------------------------------------------------------------
    def exit_initialization_mode(self):
        # pythonfmu 0.7.0 ignores the return value (always fmi2OK) and maps exceptions to fmi2Fatal, so a
        # refusal is logged here and kept: every doStep of this instance is then discarded with it.
        self._mode = STEPPING
        try:
            self._refused = None
            self._sim = None
            if not math.isfinite(self._t0):
                self._refuse([f"start time = {self._t0!r}: expected a finite number (s)"])
                return True
            settings = fmu_vars.settings_from_values(self._values, self._template, self._n)
            problems = self._parameter_problems(settings)
            if problems:
                self._refuse(problems)
                return True
            sim, arm = self._simulator(settings, self._t0)
            inputs = [np.array(settings[key]) for key in ("tau", "p", "tip_force")]
            if all(np.all(np.isfinite(x)) for x in inputs):
                sim.set_inputs(*inputs)  # otherwise the first doStep reports them
            self._sim, self._sim_settings = sim, settings
            self._guard = RangeGuard(arm.params, settings["p_max"])
            self._outputs = self._outputs_of(sim, arm)
        except Exception as err:
            self._refuse([f"{type(err).__name__}: {err}"], traceback.format_exc())
        return True

    def _refuse(self, problems: list[str], detail: str = "") -> None:
        count = len(problems)
        self._refused = "\n  ".join([f"parameters refused at the end of initialization "
                                     f"({count} problem{'s' if count != 1 else ''}):", *problems])
        self.log(self._refused + ("\n" + detail if detail else "") +
                 "\nEvery doStep of this instance will be discarded; set valid parameters in a new "
                 "instance (or after fmi2Reset).", Fmi2Status.error)

    def do_step(self, current_time, step_size):
        try:
            return self._do_step(float(current_time), float(step_size))
        except Exception as err:
            kept = f"{self._sim.t!r} s" if self._sim is not None else "the start"
            self._restart_solver()
            self.log(f"doStep(t = {current_time!r} s, h = {step_size!r} s) failed: {type(err).__name__}: "
                     f"{err}; state and outputs kept at t = {kept}\n{traceback.format_exc()}", Fmi2Status.error)
            return False

    def _do_step(self, t: float, h: float) -> bool:
        sim = self._sim
        problem = self._step_refusal(t, h, None if sim is None else sim.t, self._vars)
        if problem:
            self.log(problem, Fmi2Status.error)
            return False
        where = f"doStep(t = {t!r} s, h = {h!r} s)"
        kept = f"state and outputs kept at t = {sim.t!r} s"
        n = self._arm.n_dof
        tau = _unless_rounding(np.array([self._values[f"tau[{k + 1}]"] for k in range(n)]), sim.inputs.tau_cmd)
        p = _unless_rounding(np.array([self._values[f"p[{k + 1}]"] for k in range(n)]), sim.inputs.p_cmd)
        F = _unless_rounding(np.array([[self._values[f"tip[{i + 1}].F{axis}"] for axis in fmu_vars.AXES]
                                       for i in range(self._n)]), sim.inputs.tip_forces)
        for warning in self._guard.pressures(p):
            self.log(f"{where}: {warning}", Fmi2Status.warning)
        before = sim.state()
        sim.set_inputs(tau, p, F)  # restarts the solver only if an input changed
        try:
            sim.advance(max(t + h, sim.t))
        except Exception as err:  # IntegrationError, or e.g. a singular matrix inside the solver
            self._restart_solver()
            cause = str(err) if isinstance(err, IntegrationError) else f"{type(err).__name__}: {err}"
            if isinstance(err, StepBudgetError):
                cause = f"{cause} (parameter max_steps); likely cause: {self._likely_cause(sim)}"
            self.log(f"{where} discarded: integration failed: {cause}; {kept} (the inputs held since then: "
                     f"tau = {tau.tolist()} N, p = {p.tolist()} bar, tip forces = {F.tolist()} N)", Fmi2Status.error)
            return False
        outside = self._guard.outside_domain(sim.q)
        if outside:
            sim.restore(before)
            self.log(f"{where} discarded: at t = {t + h!r} s {outside}; {kept} (lower the inputs: tau = "
                     f"{tau.tolist()} N, p = {p.tolist()} bar, tip forces = {F.tolist()} N)", Fmi2Status.error)
            return False
        for warning in self._guard.lengths(sim.q):
            self.log(f"{where}: at t = {sim.t!r} s {warning}", Fmi2Status.warning)
        self._outputs = self._outputs_of(sim, self._arm)
        return True

    def _likely_cause(self, sim: ArmSimulator) -> str:
        """Why the solver needed so many steps: the largest actuator force (the generalized force of the
        held tip forces included) against the elastic force at that actuator's length limit (beyond it
        the tanh law stiffens by Kmax, Sec. 4.3)."""
        params = self._arm.params
        force = sim.inputs(sim.t) + self._arm.external_force(sim.q, sim.inputs.tip_forces)
        k = int(np.argmax(np.abs(force)))
        Kmin, lmin, lmax = (params.per_actuator(name)[k] for name in ("Kmin", "lmin", "lmax"))
        limit = max(abs((Kmin + params.Kmax / 2.0) * l) for l in (lmin, lmax))
        name = actuator_name(k)
        if abs(force[k]) > limit:
            return (f"the force of {force[k]:.4g} N on {name} is beyond the {limit:.4g} N that hold it at its "
                    f"length limit: it drives the actuator into the stiff end of its limit law (Kmax = "
                    f"{params.Kmax:.3g} N/m), where the solver must take tiny steps; lower that input "
                    f"(tau[{k + 1}] in N, p[{k + 1}] in bar, or the tip forces) or raise max_steps")
        return ("no actuator force is beyond its length limits (largest: "
                f"{force[k]:.4g} N on {name}); the motion itself needs more steps: raise max_steps, or loosen "
                "rtol/atol")

    def _restart_solver(self) -> None:
        """Drop the live solver (it restarts from the last good state at the next step)."""
        try:
            if self._sim is not None:
                self._sim.restart()
        except Exception:
            self._sim = None

    # -- FMU state ---------------------------------------------------------------------------
    # pythonfmu 0.7.0 saves only registered variables by default; this state is complete: mode, start
    # time, every input and parameter value, the outputs, the refusal, and the simulator (time, q, dq,
    # rate limiter, held inputs). Taking a state restarts the live solver at that point, so that running
    # on and restoring then running the same inputs give bitwise identical results.
    def _get_fmu_state(self) -> dict[str, Any]:
        try:
            self._restart_solver()
            return {"format": STATE_FORMAT, "mode": self._mode, "t0": self._t0, "values": dict(self._values),
                    "outputs": copy.deepcopy(self._outputs), "refused": self._refused,
                    "sim": self._sim.state() if self._sim is not None else None,
                    "sim_settings": copy.deepcopy(self._sim_settings)}
        except Exception as err:
            self.log(f"getFMUstate failed: {type(err).__name__}: {err}\n{traceback.format_exc()}",
                     Fmi2Status.error)
            return {"format": STATE_FORMAT, "invalid": f"{type(err).__name__}: {err}"}

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        try:
            if state.get("format") != STATE_FORMAT or "invalid" in state:
                self.log(f"setFMUstate: not a state of this FMU (format {state.get('format')!r}, "
                         f"{state.get('invalid', 'no problem recorded')}); ignored", Fmi2Status.error)
                return
            state = copy.deepcopy(state)
            if set(state["values"]) != set(self._values):
                self.log("setFMUstate: the state belongs to an FMU with other variables; ignored",
                         Fmi2Status.error)
                return
            sim = None
            if state["sim"] is not None:
                settings = state["sim_settings"]
                sim, _ = self._simulator(settings, state["sim"]["t"])
                sim.restore(state["sim"])
            self._mode, self._t0, self._values = state["mode"], float(state["t0"]), state["values"]
            self._outputs, self._refused = state["outputs"], state["refused"]
            self._sim, self._sim_settings = sim, state["sim_settings"]
        except Exception as err:
            self.log(f"setFMUstate failed, the instance is unchanged: {type(err).__name__}: {err}\n"
                     f"{traceback.format_exc()}", Fmi2Status.error)
