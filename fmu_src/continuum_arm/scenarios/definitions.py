"""Scenarios as data: `InputEvent`, `Scenario`, the random inputs and start poses of some scenarios, and the
lookup of the scenario definitions: ``scenarios/NAME.py`` of the repository (installed with the package
as ``continuum_arm.scenarios.catalog``), or a file of one's own given by its path (``my_scenario.py``)."""
from __future__ import annotations

import dataclasses
import importlib.util
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..cosim.hosts import InputEvent
from ..model.parameters import N_ACTUATORS, ArmParameters
from ..model.payload import PayloadParameters
from . import catalog

SCENARIO_DIR = Path(catalog.__file__).parent   # NAME.py, each defining SCENARIO (scenarios/ of the repository)
BUILD_DIR = Path("build")                # where the scenarios' FMUs are built: build/ of the working directory
PAYLOAD_FMU = BUILD_DIR / "Payload.fmu"  # the payload FMU of the two-FMU scenarios

OUTPUT_INTERVAL = 1.0 / 30.0  # s, Sec. 4.3: the simulation output was recorded at 30 samples per second
# s, the communication step of a two-FMU system: a power of two, so that every engine's times are exact
# (Ecos adds up its steps), and a whole number of nanoseconds (libcosim's clock): 2^-9 s is the smallest
# such step. h omega = 0.09 for the payload's spring (44.7 rad/s).
COUPLING_STEP = 2.0 ** -9

MAX_REF_VARIABLES = 10        # FMI cross-check rules: at most 10 variables in a _ref.csv
TIME_EPS = 1e-9               # s, slack when comparing times
# FMU solver tolerances of a `held` run: its rest is only as exact as they are. A pose dq from rest
# leaves a force residual of ~5e5 N/m (the stiffness at l = 0) times dq. After the first planar step,
# CVODE leaves 5e-4 N at the defaults (1e-6, 1e-9 m), 2.4e-4 N at atol 1e-10 m; atol 1e-11 m gives
# <= 3.2e-5 N over the held scenarios of tests/end_to_end/test_scenarios.py (measured).
HELD_TOLERANCES = {"rtol": 1e-7, "atol": 1e-11}

_INPUT_NAME = re.compile(r"^(tau|p)\[([0-9]+)\]$")


@dataclass(frozen=True)
class Scenario:
    """One experiment, as data. Inputs not named by an event stay 0 (unpressurised, no force).

    `uniform_sections` None is the paper's prototype (`ArmParameters.prototype()`, FMU
    build/ContinuumArm.fmu); an integer n is `ArmParameters.uniform(n)` (build/ContinuumArm<n>.fmu); the
    FMUs are in build/ of the working directory.
    With a `payload`, the arm is one FMU of a two-FMU system: the payload FMU (build/Payload.fmu) hangs
    from the tip of `payload_section` (1-based, default the last), and OSP libcosim runs both, connected,
    at the `coupling_step`; its events must then lie on that step's grid.
    """

    name: str
    description: str                          # one line, with the paper's section
    stop_time: float                          # s
    events: tuple[InputEvent, ...] = ()
    uniform_sections: int | None = None
    start_values: Mapping[str, float] = field(default_factory=dict)  # FMI parameter name -> value
    reference: tuple[str, ...] = ()           # variables of the cross-check file NAME_ref.csv (at most 10)
    snapshots: tuple[float, ...] = ()         # instants (s) at which the arm is drawn in 3D
    animate: bool = False                     # also write a GIF
    view: tuple[float, float] = (25.0, 30.0)  # (elevation, azimuth) in degrees of the 3D figures
    notes: str = ""                           # choices made where the paper is silent
    output_interval: float = OUTPUT_INTERVAL  # s, of the results and NAME_ref.csv
    payload: PayloadParameters | None = None  # a mass on a spring-damper at a tip
    payload_section: int | None = None        # 1-based; None: the last section
    coupling_step: float = COUPLING_STEP      # s, the communication step of the two-FMU system

    def __post_init__(self) -> None:
        problems = []
        if not self.name.isidentifier():
            problems.append(f"name = {self.name!r}: expected a Python identifier (the file NAME.py)")
        if not (math.isfinite(self.stop_time) and self.stop_time > 0.0):
            problems.append(f"stop_time = {self.stop_time!r}: expected a finite number > 0 (s)")
        n = self.n_dof
        for k, e in enumerate(self.events):
            match = _INPUT_NAME.match(e.input)
            if not match or not 1 <= int(match.group(2)) <= n:
                problems.append(f"events[{k}].input = {e.input!r}: expected tau[k] or p[k] with k in 1..{n}")
            if not (math.isfinite(e.time) and 0.0 <= e.time < self.stop_time):
                problems.append(f"events[{k}].time = {e.time!r}: expected a time in [0, {self.stop_time}) s")
            if not math.isfinite(e.value):
                problems.append(f"events[{k}].value = {e.value!r}: expected a finite number")
        if len(self.reference) > MAX_REF_VARIABLES:
            problems.append(f"reference: {len(self.reference)} variables, the cross-check rules allow at "
                            f"most {MAX_REF_VARIABLES}")
        for t in self.snapshots:
            if not 0.0 <= t <= self.stop_time:
                problems.append(f"snapshots: {t!r} s is outside [0, {self.stop_time}] s")
        for name, value in self.start_values.items():
            if not math.isfinite(value):
                problems.append(f"start_values[{name!r}] = {value!r}: expected a finite number")
        if self.uniform_sections is not None and not (isinstance(self.uniform_sections, int)
                                                      and self.uniform_sections >= 1):
            problems.append(f"uniform_sections = {self.uniform_sections!r}: expected None or an integer >= 1")
        for name in ("output_interval", "coupling_step"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                problems.append(f"{name} = {value!r}: expected a finite number > 0 (s)")
        if self.payload is not None:
            section = self.payload_section
            if section is not None and not (isinstance(section, int) and 1 <= section <= self.n_sections):
                problems.append(f"payload_section = {section!r}: expected None or a section 1..{self.n_sections}")
            for name, value in [("output_interval", self.output_interval)] + [
                    (f"the event at {e.time!r} s", e.time) for e in self.events]:
                steps = value / self.coupling_step
                if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
                    problems.append(f"{name}: expected a multiple of the coupling step {self.coupling_step!r} s "
                                    f"(the engines change inputs at communication points)")
        if problems:
            raise ValueError(f"scenario {self.name!r}:\n  " + "\n  ".join(problems))

    @property
    def n_sections(self) -> int:
        return 3 if self.uniform_sections is None else self.uniform_sections

    @property
    def n_dof(self) -> int:
        return N_ACTUATORS * self.n_sections

    def params(self) -> ArmParameters:
        """The arm the scenario's default FMU is built from."""
        if self.uniform_sections is None:
            return ArmParameters.prototype()
        return ArmParameters.uniform(self.uniform_sections)

    @property
    def coupled_section(self) -> int | None:
        """The 1-based section the payload hangs from (None without a payload)."""
        if self.payload is None:
            return None
        return self.n_sections if self.payload_section is None else self.payload_section

    def rest_tip_forces(self) -> np.ndarray | None:
        """The forces (N, 3) N at the section tips when everything rests: the payload's weight on its tip
        (the spring carries m g), or None without a payload."""
        if self.payload is None:
            return None
        forces = np.zeros((self.n_sections, 3))
        forces[self.coupled_section - 1] = self.payload.m * self.payload.g
        return forces

    @property
    def default_fmu(self) -> Path:
        suffix = "" if self.uniform_sections is None else str(self.uniform_sections)
        return BUILD_DIR / f"ContinuumArm{suffix}.fmu"

    def event_times(self) -> list[float]:
        """The distinct times (s) at which an input changes, 0 included when an event is there."""
        return sorted({e.time for e in self.events})


def held(scenario: Scenario, hold: float) -> Scenario:
    """`scenario` with each of its steps held `hold` s: the same steps in the same order, re-timed
    first_time, first_time + hold, ..., and the run ending `hold` s after the last, so that the arm
    comes to rest before the next step. The paper's timing leaves too little time for that after some
    steps: the bending of straight sections on the stiff end of the elastic law (Sec. 4.3) decays at
    only ~0.4-0.8 1/s. The FMU runs at `HELD_TOLERANCES` unless the scenario sets rtol/atol. The arm is
    drawn at the end of every hold, without an animation; the result goes to results/NAME_held/.
    """
    if not (isinstance(hold, (int, float)) and math.isfinite(hold) and hold > 0.0):
        raise ValueError(f"hold = {hold!r}: expected a finite number of seconds > 0")
    times = scenario.event_times()
    if not times:
        raise ValueError(f"scenario {scenario.name!r} has no steps to hold")
    new_time = {t: times[0] + k * hold for k, t in enumerate(times)}
    stop = new_time[times[-1]] + hold
    return dataclasses.replace(
        scenario, name=f"{scenario.name}_held", stop_time=stop,
        description=f"{scenario.description}; each step held {hold:g} s",
        events=tuple(e._replace(time=new_time[e.time]) for e in scenario.events),
        start_values={**HELD_TOLERANCES, **scenario.start_values},
        snapshots=tuple(new_time[t] + hold for t in times),
        animate=False,  # the rests are what it shows; a GIF of minutes would take minutes to draw
        notes=" ".join(filter(None, [scenario.notes, f"steps re-timed {hold:g} s apart (held)"])))


def random_force_events(seed: int, n_dof: int, stop_time: float, hold: tuple[float, float],
                        force: tuple[float, float]) -> tuple[InputEvent, ...]:
    """Piecewise-constant random actuator forces: every `hold` (min, max) s, uniformly drawn, all
    tau[k] take new values drawn uniformly from `force` (min, max) N. Reproducible from `seed`."""
    rng = np.random.default_rng(seed)
    events: list[InputEvent] = []
    t = 0.0
    while t < stop_time - TIME_EPS:
        values = rng.uniform(force[0], force[1], size=n_dof)
        events.extend(InputEvent(round(t, 6), f"tau[{k + 1}]", round(float(v), 3)) for k, v in enumerate(values))
        t += float(rng.uniform(hold[0], hold[1]))
    return tuple(events)


def random_start_pose(seed: int, n_sections: int, sections: Sequence[int], low: float,
                      high: float) -> dict[str, float]:
    """Start values q0[k] drawn uniformly in [low, high] m for the (1-based) `sections`, 0 elsewhere."""
    rng = np.random.default_rng(seed)
    values = {f"q0[{k + 1}]": 0.0 for k in range(N_ACTUATORS * n_sections)}
    for i in sections:
        if not 1 <= i <= n_sections:
            raise ValueError(f"sections: {i} is not a section of a {n_sections}-section arm (1..{n_sections})")
        for j in range(N_ACTUATORS):
            values[f"q0[{N_ACTUATORS * (i - 1) + j + 1}]"] = round(float(rng.uniform(low, high)), 6)
    return values


def scenario_names() -> list[str]:
    """The scenarios of the package's catalog, sorted."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.py") if not p.stem.startswith("_"))


def load_scenario(name: str) -> Scenario:
    """The SCENARIO defined by the catalog's NAME.py, or by the file `name` when it ends in .py (a
    scenario of one's own: a module defining a module-level SCENARIO, named as the file)."""
    if name.endswith(".py"):
        path = Path(name)
        if not path.is_file():
            raise ValueError(f"scenario {name!r}: no such file")
        name = path.stem
    else:
        path = SCENARIO_DIR / f"{name}.py"
        if not name.isidentifier() or not path.is_file():
            raise ValueError(f"scenario {name!r}: not in the catalog ({SCENARIO_DIR}); expected one of "
                             f"{', '.join(scenario_names())}, or the path of a file NAME.py defining SCENARIO")
    spec = importlib.util.spec_from_file_location(f"continuum_arm_scenarios.{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    scenario = getattr(module, "SCENARIO", None)
    if not isinstance(scenario, Scenario):
        raise ValueError(f"{path}: expected a module-level SCENARIO of type Scenario, "
                         f"got {type(scenario).__name__}")
    if scenario.name != name:
        raise ValueError(f"{path}: SCENARIO.name = {scenario.name!r}, expected {name!r} (the file name)")
    return scenario
