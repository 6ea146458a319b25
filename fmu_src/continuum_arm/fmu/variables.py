"""The FMU's interface: one table of every variable, the single source of truth.

The builder writes the FMUs' variables from `variables(n_sections)` (in that order, so the table
position is the value reference): the model file of the C slave (names, units, causality, start
values; fmu/standalone.py), the pythonfmu slave's registration, the units and the UnitDefinitions of
the modelDescription; `markdown_table` renders it for docs/fmu.md.

FMI names are 1-based: actuator k = 3(i-1)+j is actuator j of section i; Python indices
(``q[3*i + j]``, ``sections[i]``) are 0-based.

Where a value lives is a *path* into one of two plain dicts:

- the settings (inputs and parameters): ``{"arm": ArmParameters.to_dict(), "q0": [...], "dq0": [...],
  "rtol": r, "atol": a, "max_steps": m, "p_max": p, "tau": [...], "p": [...], "tip_force": [[Fx, Fy, Fz],
  ...]}``; the paths of parameters are those of `ArmParameters.to_dict` (e.g.
  ``("arm", "sections", 0, "area", 2)`` for ``A[3]``);
- the outputs: ``{"q": [...], "dq": [...], "tip": [[x, y, z], ...], "tip_velocity": [[vx, vy, vz], ...],
  "tip_frame": [[R11, R12, ..., R33], ...], "p_limited": [...]}``.

The tip ports couple the arm to other FMUs as mechanical ones are: a force in (``tip[i].Fx``..), the
motion out (``tip[i].x``.., ``tip[i].vx``.., the frame ``tip[i].R11``..). No moment inputs: the truncated
modal rotation is orthogonal only up to its series remainder, so it has no exact angular velocity whose
Jacobian a moment's virtual work could use (docs/model.md, "Where this departs").
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

from ..model.parameters import N_ACTUATORS, ArmParameters
from ..names import AXES, FORCE, VELOCITY, tip

__all__ = [
    "INPUT",
    "OUTPUT",
    "PARAMETER",
    "UNITS",
    "Variable",
    "default_settings",
    "markdown_table",
    "settings_from_values",
    "start_values",
    "variables",
]

INPUT, OUTPUT, PARAMETER = "input", "output", "parameter"  # FMI causalities used here
CONTINUOUS, FIXED = "continuous", "fixed"  # FMI variabilities used here
FRAME = tuple((r, c) for r in range(3) for c in range(3))  # entries (row, column) of a tip frame, row-major
P_MAX_DEFAULT = 9.0     # bar, the start value of p_max: the regulators of Sec. 5.1 deliver 0 - 9 bar

# Every unit of the interface: name -> (exponents of the SI base units, factor to SI).
# Written as <UnitDefinitions><Unit name=...><BaseUnit kg=.. m=.. s=.. factor=../></Unit> (FMI 2.0, 2.2.2).
UNITS: dict[str, tuple[dict[str, int], float]] = {
    "1": ({}, 1.0),
    "m": ({"m": 1}, 1.0),
    "m/s": ({"m": 1, "s": -1}, 1.0),
    "m/s2": ({"m": 1, "s": -2}, 1.0),
    "m2": ({"m": 2}, 1.0),
    "1/m": ({"m": -1}, 1.0),
    "kg": ({"kg": 1}, 1.0),
    "kg.m2": ({"kg": 1, "m": 2}, 1.0),
    "N": ({"kg": 1, "m": 1, "s": -2}, 1.0),
    "N/m": ({"kg": 1, "s": -2}, 1.0),
    "N.s/m": ({"kg": 1, "s": -1}, 1.0),
    "bar": ({"kg": 1, "m": -1, "s": -2}, 1e5),  # 1 bar = 1e5 Pa
    "bar/s": ({"kg": 1, "m": -1, "s": -3}, 1e5),
    "rad": ({"rad": 1}, 1.0),
    "s": ({"s": 1}, 1.0),
    "1/s": ({"s": -1}, 1.0),
    "Hz": ({"s": -1}, 1.0),
}


@dataclass(frozen=True)
class Variable:
    """One FMI scalar variable (all are Real)."""

    name: str          # FMI structured name, e.g. "tip[2].x"
    causality: str     # INPUT, OUTPUT or PARAMETER
    variability: str   # CONTINUOUS (inputs, outputs) or FIXED (parameters: set before initialization)
    unit: str          # a key of UNITS
    description: str   # what it is, ending with its unit in brackets
    path: tuple        # where the value lives: in the settings (inputs, parameters) or the outputs

    @property
    def is_output(self) -> bool:
        return self.causality == OUTPUT


def _actuator(k: int) -> str:
    """'actuator j of section i' for the 0-based actuator index k."""
    return f"actuator {k % N_ACTUATORS + 1} of section {k // N_ACTUATORS + 1}"


# Per-section parameters: (FMI field, field of SectionParameters, unit, description).
_SECTION_FIELDS = (
    ("L0", "L0", "m", "unactuated actuator length L_i0"),
    ("r", "r", "m", "radius at which the three actuators sit, 2 pi/3 apart"),
    ("m", "m", "kg", "mass, uniform over the section"),
    ("Ixx", "Ixx", "kg.m2", "slice angular inertia per unit xi, Diag(1, 1, 2) Ixx dxi (default m r^2/2, an "
                            "assumption; it does not follow a change of m or r)"),
    ("Kmin", "Kmin", "N/m", "actuator stiffness K_min inside the length limits"),
    ("D", "D", "N.s/m", "viscous damping of each actuator"),
    ("lmin", "lmin", "m", "lower limit of the actuator length change"),
    ("lmax", "lmax", "m", "upper limit of the actuator length change"),
)
_JOINT_FIELDS = (
    ("angle", "joint_angle", "rad", "rotation about the local Z axis of the joint transform after the section"),
    ("offset", "joint_offset", "m", "translation along the local Z axis of the joint transform after the section"),
)


def variables(n_sections: int) -> tuple[Variable, ...]:
    """Every variable of the FMU of an arm with `n_sections` sections, in value-reference order."""
    n = N_ACTUATORS * n_sections
    out: list[Variable] = []
    add = out.append
    # Inputs, held over each communication step.
    for k in range(n):
        add(Variable(f"tau[{k + 1}]", INPUT, CONTINUOUS, "N",
                     f"force command on {_actuator(k)}, added to A p_limited; positive extends [N]", ("tau", k)))
    for k in range(n):
        add(Variable(f"p[{k + 1}]", INPUT, CONTINUOUS, "bar",
                     f"gauge pressure command of {_actuator(k)}, through the rate limiter [bar]", ("p", k)))
    for i in range(n_sections):
        for a, (axis, name) in enumerate(zip(AXES, tip(i + 1, FORCE))):
            add(Variable(name, INPUT, CONTINUOUS, "N",
                         f"{axis} of an external force applied at the tip of section {i + 1}, task frame (e.g. "
                         f"a payload's or a contact's) [N]", ("tip_force", i, a)))
    # Outputs.
    for k in range(n):
        add(Variable(f"q[{k + 1}]", OUTPUT, CONTINUOUS, "m", f"length change l of {_actuator(k)} [m]", ("q", k)))
    for k in range(n):
        add(Variable(f"dq[{k + 1}]", OUTPUT, CONTINUOUS, "m/s",
                     f"rate of the length change of {_actuator(k)} [m/s]", ("dq", k)))
    for i in range(n_sections):
        for a, (axis, name) in enumerate(zip(AXES, tip(i + 1))):
            add(Variable(name, OUTPUT, CONTINUOUS, "m",
                         f"{axis} of the tip of section {i + 1} (after its joint) in the task frame [m]",
                         ("tip", i, a)))
    for i in range(n_sections):
        for a, (axis, name) in enumerate(zip(AXES, tip(i + 1, VELOCITY))):
            add(Variable(name, OUTPUT, CONTINUOUS, "m/s",
                         f"{axis} of the velocity of the tip of section {i + 1} in the task frame [m/s]",
                         ("tip_velocity", i, a)))
    for i in range(n_sections):
        for e, (r, c) in enumerate(FRAME):
            add(Variable(f"tip[{i + 1}].R{r + 1}{c + 1}", OUTPUT, CONTINUOUS, "1",
                         f"row {r + 1}, column {c + 1} of the rotation of the tip frame of section {i + 1} (after "
                         f"its joint) in the task frame, as the modal kinematics give it [1]", ("tip_frame", i, e)))
    for k in range(n):
        add(Variable(f"p_limited[{k + 1}]", OUTPUT, CONTINUOUS, "bar",
                     f"rate limiter output for {_actuator(k)}, the pressure that acts [bar]", ("p_limited", k)))
    # Parameters, fixed after initialization.
    for k in range(n):
        add(Variable(f"q0[{k + 1}]", PARAMETER, FIXED, "m",
                     f"initial length change of {_actuator(k)} [m]", ("q0", k)))
    for k in range(n):
        add(Variable(f"dq0[{k + 1}]", PARAMETER, FIXED, "m/s",
                     f"initial rate of the length change of {_actuator(k)} [m/s]", ("dq0", k)))
    for i in range(n_sections):
        for name, field, unit, text in _SECTION_FIELDS:
            add(Variable(f"section[{i + 1}].{name}", PARAMETER, FIXED, unit,
                         f"section {i + 1}: {text} [{unit}]", ("arm", "sections", i, field)))
    for k in range(n):
        add(Variable(f"A[{k + 1}]", PARAMETER, FIXED, "m2",
                     f"effective area of {_actuator(k)}: force = A p_limited (default an assumption) [m2]",
                     ("arm", "sections", k // N_ACTUATORS, "area", k % N_ACTUATORS)))
    for i in range(n_sections):
        for name, field, unit, text in _JOINT_FIELDS:
            add(Variable(f"joint[{i + 1}].{name}", PARAMETER, FIXED, unit,
                         f"section {i + 1}: {text} [{unit}]", ("arm", "sections", i, field)))
    add(Variable("Kmax", PARAMETER, FIXED, "N/m", "stiffness K_max added beyond the length limits [N/m]",
                 ("arm", "Kmax")))
    add(Variable("mu", PARAMETER, FIXED, "1/m", "rate of the stiffness change at the length limits [1/m]",
                 ("arm", "mu")))
    for a, axis in enumerate(AXES):
        add(Variable(f"g[{a + 1}]", PARAMETER, FIXED, "m/s2",
                     f"{axis} of the gravity vector in the task frame [m/s2]", ("arm", "gravity", a)))
    add(Variable("pressure_rate", PARAMETER, FIXED, "bar/s",
                 "rate limit of the pressure commands, 0 = no limit [bar/s]", ("arm", "pressure_rate")))
    add(Variable("rtol", PARAMETER, FIXED, "1", "relative tolerance of the stiff solver (SUNDIALS CVODE, BDF) [1]",
                 ("rtol",)))
    add(Variable("atol", PARAMETER, FIXED, "m",
                 "absolute tolerance of the stiff solver (CVODE), on q in m and on dq in m/s [m]", ("atol",)))
    add(Variable("p_max", PARAMETER, FIXED, "bar",
                 "plausible largest pressure command: above it (or below -1 bar) the log warns [bar]", ("p_max",)))
    add(Variable("max_steps", PARAMETER, FIXED, "1",
                 "most solver steps within one communication step; past it doStep is discarded, the state "
                 "kept (normal use: below 1000 per 1/30 s) [1]", ("max_steps",)))
    return tuple(out)


def default_settings(params: ArmParameters, q0=None, dq0=None, rtol: float | None = None,
                     atol: float | None = None) -> dict[str, Any]:
    """The settings dict (see the module docstring) with zero inputs and the solver's default tolerances."""
    from ..simulation.integration import DEFAULT_ATOL, DEFAULT_MAX_STEPS, DEFAULT_RTOL

    n = params.n_dof
    return {
        "arm": params.to_dict(),
        "q0": [float(x) for x in (q0 if q0 is not None else [0.0] * n)],
        "dq0": [float(x) for x in (dq0 if dq0 is not None else [0.0] * n)],
        "rtol": float(DEFAULT_RTOL if rtol is None else rtol),
        "atol": float(DEFAULT_ATOL if atol is None else atol),
        "max_steps": float(DEFAULT_MAX_STEPS),
        "p_max": P_MAX_DEFAULT,
        "tau": [0.0] * n,
        "p": [0.0] * n,
        "tip_force": [[0.0] * 3 for _ in range(params.n_sections)],
    }


def get_path(tree: Any, path: tuple) -> Any:
    """The value at `path` in nested dicts and lists."""
    for key in path:
        tree = tree[key]
    return tree


def set_path(tree: Any, path: tuple, value: Any) -> None:
    """Set the value at `path` in nested dicts and lists."""
    for key in path[:-1]:
        tree = tree[key]
    tree[path[-1]] = value


def start_values(settings: dict[str, Any], n_sections: int) -> dict[str, float]:
    """FMI name -> value of every input and parameter, read from the settings."""
    return {v.name: float(get_path(settings, v.path)) for v in variables(n_sections) if not v.is_output}


def settings_from_values(values: dict[str, float], template: dict[str, Any], n_sections: int) -> dict[str, Any]:
    """A copy of the settings `template` with every input and parameter taken from `values` (FMI names)."""
    settings = copy.deepcopy(template)
    for v in variables(n_sections):
        if not v.is_output:
            set_path(settings, v.path, float(values[v.name]))
    return settings


def markdown_table(n_sections: int, params: ArmParameters | None = None) -> str:
    """The variable table as Markdown: name, causality, start, unit, description.

    Start values are those of `params` (default: the paper's prototype for 3 sections,
    `ArmParameters.uniform(n_sections)` otherwise), as the FMU built from them has.
    """
    if params is None:
        params = ArmParameters.prototype() if n_sections == 3 else ArmParameters.uniform(n_sections)
    if params.n_sections != n_sections:
        raise ValueError(f"params has {params.n_sections} sections, expected n_sections = {n_sections}")
    starts = start_values(default_settings(params), n_sections)
    lines = ["| name | causality | start | unit | description |", "| --- | --- | --- | --- | --- |"]
    for v in variables(n_sections):
        start = f"{starts[v.name]:.6g}" if v.name in starts else ""
        text = v.description.rsplit(" [", 1)[0].replace("|", "\\|")
        lines.append(f"| `{v.name}` | {v.causality} | {start} | {v.unit} | {text} |")
    return "\n".join(lines) + "\n"
