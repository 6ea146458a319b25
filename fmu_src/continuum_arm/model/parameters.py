"""Section and arm parameters, the paper's prototype, JSON load/save and validation.

It depends on nothing else in the package.
Paper (Godage et al., IJRR 2016) sections covered:

- Sec. 2.1: section geometry (L_i0, r_i, three actuators 2 pi/3 apart).
- Sec. 2.4.2: slice inertia m_i dxi I3 and Ixx_i dxi Diag(1, 1, 2).
- Sec. 4.1: the prototype's geometry, mass, actuator limits, joint offsets and gravity.
- Sec. 4.3: stiffness law constants (Kmin, Kmax, mu), damping D_i, joint transform T^J (Eq. 57).
- Sec. 5.1: the 12.5 bar/s pressure rate limit.

All values are SI (m, kg, s, N) except the pressure rate, which is in bar/s like the FMU's pressure inputs.
Indexing is 0-based: ``sections[i]`` is section i + 1 of the paper.

Every constructor validates its input and reports every problem at once in one `ParameterError`
(a `ValueError`), each line naming the field path, the bad value and what was expected, e.g.
``sections[1].r = -0.01: expected a finite number > 0 (m)``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "A_DEFAULT",
    "ArmParameters",
    "ParameterError",
    "SectionParameters",
]

# ASSUMPTION: the paper gives no effective area for its pneumatic muscle actuators (PMAs). With the
# tanh stiffness law of Sec. 4.3 and lmin = 0, the elastic force K(l) l of an actuator at rest rises to a
# peak of about 70 N at l = 0.3 mm (K is Kmin + Kmax/2 at lmin) before it falls to Kmin l: an actuator
# extends only when its force passes that peak. The smallest steps of the experiments are 3 bar
# (Sec. 5.5, 5.6), so the area must exceed 70 N / 3 bar = 2.3e-4 m^2; 2.8e-4 m^2 (a 19 mm circle, about
# the braided sheath's 17 mm maximum OD of Sec. 4.1) gives 84 N at 3 bar. A parameter
# (`SectionParameters.area`), to be identified for a real arm.
A_DEFAULT = 2.8e-4  # m^2, effective area of one actuator (assumption, see above)


# The paper's prototype arm; the source of each value is given at its right.
PROTOTYPE_N_SECTIONS = 3  # Sec. 4.1: three sections (Fig. 1c)
PROTOTYPE_L0 = 0.15  # m, Sec. 4.1: unactuated actuator length L_i0
PROTOTYPE_R = 0.0125  # m, Sec. 4.1: actuator radius r_i of the mount frames
PROTOTYPE_M = 0.13  # kg, Sec. 4.1: mass of a section, tubing and constrainers included
PROTOTYPE_LMIN = 0.0  # m, Sec. 4.1: l_i:min
PROTOTYPE_LMAX = 0.065  # m, Sec. 4.1: l_i:max
PROTOTYPE_KMIN = (2300.0, 1700.0, 1700.0)  # N/m, Sec. 4.3: identified K_i:min, rounded to the nearest 100
PROTOTYPE_D = (110.0, 90.0, 90.0)  # N s/m, Sec. 4.3: identified D_i, rounded to the nearest 10
PROTOTYPE_JOINT_ANGLE = math.pi / 3  # rad, Sec. 4.1 and Fig. 4a: angle offset between sections about Z
PROTOTYPE_JOINT_OFFSET = 0.008  # m, Sec. 4.3 (Eq. 57): union tube connector clearance along Z'
PROTOTYPE_G = 9.81  # m/s^2, Sec. 4.1: gravitational acceleration used in the simulations
PROTOTYPE_KMAX = 1e6  # N/m, Sec. 4.3: K_max, stiffness beyond the length limits
PROTOTYPE_MU = 2000.0  # 1/m, Sec. 4.3: mu, rate of stiffness variation at the limits
PROTOTYPE_PRESSURE_RATE = 12.5  # bar/s, Sec. 5.1: pressure steps are rate limited to 12.5 bar/s

# Gravity in the task frame {O}: Eq. 24-25 read literally, against the arm's Z axis (a hanging arm is
# g = (0, 0, +9.81)).
DEFAULT_GRAVITY = (0.0, 0.0, -PROTOTYPE_G)

N_ACTUATORS = 3  # Sec. 2.1: three actuators per section

# Validation rules: (predicate on a finite float, text after "expected a finite number").
_POSITIVE = (lambda x: x > 0.0, " > 0")
_NON_NEGATIVE = (lambda x: x >= 0.0, " >= 0")
_ANY = (lambda x: True, "")

# Scalar fields of a section: (name, rule, unit).
_SECTION_SCALARS = (
    ("L0", _POSITIVE, "m"),
    ("r", _POSITIVE, "m"),
    ("m", _POSITIVE, "kg"),
    ("Ixx", _POSITIVE, "kg m^2"),
    ("Kmin", _NON_NEGATIVE, "N/m"),
    ("D", _NON_NEGATIVE, "N s/m"),
    ("lmin", _ANY, "m"),
    ("lmax", _ANY, "m"),
    ("joint_angle", _ANY, "rad"),
    ("joint_offset", _ANY, "m"),
)

# Scalar fields of an arm: (name, rule, unit).
_ARM_SCALARS = (
    ("Kmax", _NON_NEGATIVE, "N/m"),
    ("mu", _NON_NEGATIVE, "1/m"),
    ("pressure_rate", _NON_NEGATIVE, "bar/s"),
)


class ParameterError(ValueError):
    """Invalid parameters. ``problems`` holds one line per problem, each starting with its field path."""

    def __init__(self, problems: Iterable[str], what: str = "parameters"):
        self.problems = tuple(problems)
        self.what = what
        count = len(self.problems)
        header = f"invalid {what} ({count} problem{'s' if count != 1 else ''}):"
        super().__init__("\n  ".join((header, *self.problems)))


def _real(value: Any) -> float | None:
    """`value` as a float if it is a real number (bools are not numbers), else None."""
    if isinstance(value, (bool, np.bool_)):
        return None
    if isinstance(value, (int, float, np.integer, np.floating)):
        return float(value)
    return None


def _show(value: Any) -> str:
    """Short text of a value for an error message (numpy scalars shown as plain numbers)."""
    if isinstance(value, (bool, np.bool_)):
        return repr(bool(value))
    if isinstance(value, (np.integer, int)):
        return repr(int(value))
    if isinstance(value, (np.floating, float)):
        return repr(float(value))
    if isinstance(value, (tuple, list)):
        inner = ", ".join(_show(v) for v in value)
        return f"({inner})" if isinstance(value, tuple) else f"[{inner}]"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _check_number(path: str, value: Any, rule: tuple, unit: str, problems: list[str]) -> float | None:
    """Append a problem unless `value` is a finite real number obeying `rule`; return it as a float."""
    predicate, relation = rule
    x = _real(value)
    if x is None or not math.isfinite(x) or not predicate(x):
        problems.append(f"{path} = {_show(value)}: expected a finite number{relation} ({unit})")
        return None
    return x


def _check_vector(
    path: str, value: Any, length: int, rule: tuple, unit: str, problems: list[str]
) -> tuple[float, ...] | None:
    """Append problems unless `value` is a sequence of `length` finite numbers obeying `rule`."""
    predicate, relation = rule
    expected = f"expected {length} finite numbers{relation} ({unit})"
    if (isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable)
            or (isinstance(value, np.ndarray) and value.ndim != 1)):
        problems.append(f"{path} = {_show(value)}: {expected}")
        return None
    items = list(value)
    if len(items) != length:
        problems.append(f"{path} = {_show(value)}: {expected}, got {len(items)} entries")
        return None
    floats = [_check_number(f"{path}[{k}]", v, rule, unit, problems) for k, v in enumerate(items)]
    if any(x is None for x in floats):
        return None
    return tuple(floats)


@dataclass(frozen=True)
class SectionParameters:
    """Parameters of one continuum section (Sec. 2.1, 2.4.2, 4.1, 4.3), SI units.

    L0: unactuated actuator length L_i0 (m), > 0.
    r: radius r_i at which the three actuators sit, 2 pi/3 apart (m), > 0.
    m: section mass m_i, uniformly distributed over xi in [0, 1] (kg), > 0.
    Ixx: angular inertia per unit xi of a slice, M^omega = Ixx dxi Diag(1, 1, 2) (Sec. 2.4.2) (kg m^2).
        ASSUMPTION: the paper gives no value; None (the default) means m r^2 / 2, the mass placed on the
        actuator circle. It is resolved once at construction, so the stored value is always a float
        (``dataclasses.replace(s, m=...)`` keeps the old Ixx unless you also pass ``Ixx=None``).
    Kmin: stiffness K_i:min within the operating range (N/m), >= 0 (Sec. 4.3).
    D: viscous damping D_i of each actuator (N s/m), >= 0 (Eq. 58).
    lmin, lmax: actuator length change limits l_i:min < l_i:max (m) (Sec. 4.1).
    joint_angle: rotation of the joint transform T_i^J about the local Z axis (rad) (Sec. 4.1, Eq. 57).
    joint_offset: translation of T_i^J along the local Z axis (m) (Sec. 4.3, Eq. 57).
    area: effective area of each of the three actuators (m^2), >= 0; ASSUMPTION, see `A_DEFAULT`.
    """

    L0: float
    r: float
    m: float
    Kmin: float
    D: float
    Ixx: float | None = None
    lmin: float = PROTOTYPE_LMIN
    lmax: float = PROTOTYPE_LMAX
    joint_angle: float = PROTOTYPE_JOINT_ANGLE
    joint_offset: float = PROTOTYPE_JOINT_OFFSET
    area: tuple[float, float, float] = (A_DEFAULT,) * N_ACTUATORS

    def __post_init__(self) -> None:
        problems: list[str] = []
        values: dict[str, float | None] = {}
        for name, rule, unit in _SECTION_SCALARS:
            raw = getattr(self, name)
            if name == "Ixx" and raw is None:
                continue  # resolved below from m and r
            values[name] = _check_number(name, raw, rule, unit, problems)
        if self.Ixx is None:
            m, r = values["m"], values["r"]
            # ASSUMPTION (the paper gives no value): slice mass on the actuator circle, Ixx = m r^2 / 2.
            values["Ixx"] = None if m is None or r is None else m * r**2 / 2.0
        lmin, lmax = values["lmin"], values["lmax"]
        if lmin is not None and lmax is not None and not lmin < lmax:
            problems.append(f"lmin = {_show(self.lmin)}: expected lmin < lmax = {_show(self.lmax)} (m)")
        area = _check_vector("area", self.area, N_ACTUATORS, _NON_NEGATIVE, "m^2", problems)
        if problems:
            raise ParameterError(problems, "SectionParameters")
        for name, value in values.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, "area", area)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict of every field (Ixx resolved, area as a list)."""
        d = dataclasses.asdict(self)
        d["area"] = list(self.area)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SectionParameters:
        """Inverse of `to_dict`; unknown or missing keys raise `ParameterError` naming them."""
        problems: list[str] = []
        section = _section_from_dict("", d, problems)
        if problems:
            raise ParameterError(problems, "SectionParameters")
        return section


_SECTION_FIELDS = tuple(f.name for f in dataclasses.fields(SectionParameters))
_SECTION_REQUIRED = tuple(
    f.name for f in dataclasses.fields(SectionParameters) if f.default is dataclasses.MISSING
)


def _section_from_dict(prefix: str, d: Any, problems: list[str]) -> SectionParameters | None:
    """Build a section from a mapping, appending every problem (paths prefixed with `prefix`)."""
    if not isinstance(d, Mapping):
        problems.append(f"{prefix.rstrip('.') or 'section'} = {_show(d)}: expected a mapping of section fields")
        return None
    ok = True
    for key in d:
        if key not in _SECTION_FIELDS:
            problems.append(f"{prefix}{key}: unknown key; expected one of {', '.join(_SECTION_FIELDS)}")
            ok = False
    for key in _SECTION_REQUIRED:
        if key not in d:
            problems.append(f"{prefix}{key}: missing; it has no default")
            ok = False
    known = {k: v for k, v in d.items() if k in _SECTION_FIELDS}
    full = {f.name: f.default for f in dataclasses.fields(SectionParameters)
            if f.default is not dataclasses.MISSING}
    full.update(known)
    # Validate what is there even if keys are missing, so that all problems are reported together.
    for key in _SECTION_REQUIRED:
        full.setdefault(key, 1.0)
    try:
        section = SectionParameters(**full)
    except ParameterError as err:
        # The placeholders of missing keys are valid, so every problem here is about a given value.
        problems.extend(prefix + p for p in err.problems)
        return None
    return section if ok else None


@dataclass(frozen=True)
class ArmParameters:
    """Parameters of a multisection arm: its sections (base first) and what they share.

    sections: the sections, section 1 (at the base) first; lists are accepted.
    gravity: gravity vector g in the task frame {O} (m/s^2); default (0, 0, -9.81), Eq. 24-25 read literally.
    Kmax: stiffness K_max added beyond the length limits (N/m), Sec. 4.3.
    mu: rate mu of the stiffness variation at the limits (1/m), Sec. 4.3.
    pressure_rate: rate limit of the pressure commands (bar/s), Sec. 5.1; 0 means no limit.
    """

    sections: tuple[SectionParameters, ...]
    gravity: tuple[float, float, float] = DEFAULT_GRAVITY
    Kmax: float = PROTOTYPE_KMAX
    mu: float = PROTOTYPE_MU
    pressure_rate: float = PROTOTYPE_PRESSURE_RATE

    def __post_init__(self) -> None:
        problems: list[str] = []
        sections = self.sections
        if isinstance(sections, (str, bytes, Mapping, SectionParameters)) or not isinstance(sections, Iterable):
            problems.append(f"sections = {_show(sections)}: expected a sequence of SectionParameters")
            sections = ()
        else:
            sections = tuple(sections)
            if not sections:
                problems.append("sections = (): expected at least one section")
            for i, section in enumerate(sections):
                if not isinstance(section, SectionParameters):
                    problems.append(f"sections[{i}] = {_show(section)}: expected a SectionParameters")
        values = _arm_problems(self, problems)
        if problems:
            raise ParameterError(problems, "ArmParameters")
        object.__setattr__(self, "sections", sections)
        for name, value in values.items():
            object.__setattr__(self, name, value)

    @property
    def n_sections(self) -> int:
        """Number of sections N."""
        return len(self.sections)

    @property
    def n_dof(self) -> int:
        """Number of joint variables, 3 N (q[3*i + j] is actuator j of section i)."""
        return N_ACTUATORS * len(self.sections)

    def per_actuator(self, name: str) -> np.ndarray:
        """A section field as a float array of length `n_dof`, one entry per actuator (q order).

        Scalar fields (e.g. "Kmin", "lmax") are repeated for the section's three actuators;
        "area" is concatenated.
        """
        if name not in _SECTION_FIELDS:
            raise ValueError(f"name = {name!r}: expected one of {', '.join(_SECTION_FIELDS)}")
        if name == "area":
            return np.array([a for s in self.sections for a in s.area], dtype=float)
        return np.repeat(np.array([getattr(s, name) for s in self.sections], dtype=float), N_ACTUATORS)

    @classmethod
    def prototype(cls) -> ArmParameters:
        """The paper's 3-section prototype (Sec. 4.1, 4.3, 5.1); sources next to the constants above."""
        sections = tuple(
            SectionParameters(
                L0=PROTOTYPE_L0,
                r=PROTOTYPE_R,
                m=PROTOTYPE_M,
                Kmin=PROTOTYPE_KMIN[i],
                D=PROTOTYPE_D[i],
                lmin=PROTOTYPE_LMIN,
                lmax=PROTOTYPE_LMAX,
                joint_angle=PROTOTYPE_JOINT_ANGLE,
                joint_offset=PROTOTYPE_JOINT_OFFSET,
            )
            for i in range(PROTOTYPE_N_SECTIONS)
        )
        return cls(
            sections=sections,
            gravity=DEFAULT_GRAVITY,
            Kmax=PROTOTYPE_KMAX,
            mu=PROTOTYPE_MU,
            pressure_rate=PROTOTYPE_PRESSURE_RATE,
        )

    @classmethod
    def uniform(cls, n_sections: int, **section_overrides: Any) -> ArmParameters:
        """`n_sections` identical sections with the prototype's distal-section values (Kmin 1700, D 90).

        Keyword arguments override section fields, e.g. ``uniform(10, m=0.1)`` (an unknown keyword is a
        TypeError, as for any Python call). Arm-level fields keep their defaults; change them with
        ``dataclasses.replace``.
        """
        if isinstance(n_sections, (bool, np.bool_)) or not isinstance(n_sections, (int, np.integer)) \
                or n_sections < 1:
            raise ValueError(f"n_sections = {_show(n_sections)}: expected an integer >= 1")
        fields = dict(
            L0=PROTOTYPE_L0,
            r=PROTOTYPE_R,
            m=PROTOTYPE_M,
            Kmin=PROTOTYPE_KMIN[-1],
            D=PROTOTYPE_D[-1],
        )
        fields.update(section_overrides)
        section = SectionParameters(**fields)
        return cls(sections=(section,) * int(n_sections))

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict; `from_dict` restores an equal object."""
        return {
            "sections": [s.to_dict() for s in self.sections],
            "gravity": list(self.gravity),
            "Kmax": self.Kmax,
            "mu": self.mu,
            "pressure_rate": self.pressure_rate,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, source: str = "ArmParameters") -> ArmParameters:
        """Inverse of `to_dict`. Unknown keys, missing keys and bad values are all reported together."""
        if not isinstance(d, Mapping):
            raise ParameterError([f"parameters = {_show(d)}: expected a mapping (a JSON object)"], source)
        problems: list[str] = []
        for key in d:
            if key not in _ARM_FIELDS:
                problems.append(f"{key}: unknown key; expected one of {', '.join(_ARM_FIELDS)}")
        raw_sections = d.get("sections")
        sections: list[SectionParameters | None] = []
        if "sections" not in d:
            problems.append("sections: missing; it has no default")
        elif isinstance(raw_sections, (str, bytes, Mapping)) or not isinstance(raw_sections, Iterable):
            problems.append(f"sections = {_show(raw_sections)}: expected a list of sections")
        else:
            raw_sections = list(raw_sections)
            if not raw_sections:
                problems.append("sections = []: expected at least one section")
            sections = [_section_from_dict(f"sections[{i}].", s, problems) for i, s in enumerate(raw_sections)]
        kwargs = {k: v for k, v in d.items() if k in _ARM_FIELDS and k != "sections"}
        if problems:
            # Report the arm-level problems along with the others.
            probe = _ArmProbe(**{**_ARM_DEFAULTS, **kwargs})
            _arm_problems(probe, problems)
            raise ParameterError(problems, source)
        try:
            return cls(sections=tuple(sections), **kwargs)
        except ParameterError as err:
            raise ParameterError(err.problems, source) from None

    def save_json(self, path: str | PathLike) -> None:
        """Write `to_dict` as indented JSON to `path`."""
        text = json.dumps(self.to_dict(), indent=2, allow_nan=False)
        Path(path).write_text(text + "\n", encoding="utf-8")

    @classmethod
    def load_json(cls, path: str | PathLike) -> ArmParameters:
        """Read parameters written by `save_json`; problems are reported with the file name."""
        text = Path(path).read_text(encoding="utf-8")
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: not valid JSON: {err}") from err
        return cls.from_dict(data, source=f"arm parameters in {path}")


_ARM_FIELDS = tuple(f.name for f in dataclasses.fields(ArmParameters))
_ARM_DEFAULTS = {f.name: f.default for f in dataclasses.fields(ArmParameters) if f.name != "sections"}


@dataclass
class _ArmProbe:
    """The arm-level fields alone, to validate them when the sections could not be built."""

    gravity: Any
    Kmax: Any
    mu: Any
    pressure_rate: Any


def _arm_problems(arm: Any, problems: list[str]) -> dict[str, Any]:
    """Append the problems of the arm-level fields of `arm`; return their normalised values."""
    values: dict[str, Any] = {
        "gravity": _check_vector("gravity", arm.gravity, 3, _ANY, "m/s^2", problems),
    }
    for name, rule, unit in _ARM_SCALARS:
        values[name] = _check_number(name, getattr(arm, name), rule, unit, problems)
    return values

