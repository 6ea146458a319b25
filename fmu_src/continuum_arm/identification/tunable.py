"""Arm parameters by name, as the identification (`identify`) and the sweeps (`sweep`) address them.

The names are the FMU's parameter names (`fmu.variables`, the single table of the interface), 1-based:
``section[2].Kmin`` is K_min of section 2, ``A[4]`` the effective area of actuator 4 (the one driven by
``p[4]``: actuator 1 of section 2), ``Kmax`` the arm's K_max. A bare per-section or per-actuator name
stands for all of them: ``Kmin`` is ``section[1].Kmin`` ... ``section[N].Kmin``, ``A`` is ``A[1]`` ...
``A[3N]``.

| name | kind | FMU names | paper |
| --- | --- | --- | --- |
| Kmin, D, m, Ixx, lmax | per section | ``section[i].Kmin`` ... | Sec. 4.1, 4.3, Eq. 56, 58 |
| A | per actuator | ``A[k]`` | Sec. 5.1 (an ASSUMPTION, `parameters.A_DEFAULT`) |
| Kmax, mu | arm | ``Kmax``, ``mu`` | Sec. 4.3 |

New values are written into `ArmParameters.to_dict` at the FMU variable's path and read back with
`ArmParameters.from_dict`, so every candidate is checked by the validation of `parameters` (a
`ParameterError` lists every problem).
"""
from __future__ import annotations

import re
from collections.abc import Iterable, Mapping

from ..fmu import variables as fmu_vars
from ..model.parameters import ArmParameters

__all__ = ["ARM_NAMES", "ACTUATOR_NAMES", "SECTION_NAMES", "expand", "get", "unit", "with_values"]

SECTION_NAMES = ("Kmin", "D", "m", "Ixx", "lmax")  # fields of SectionParameters, one per section
ACTUATOR_NAMES = ("A",)                             # one per actuator: SectionParameters.area[j]
ARM_NAMES = ("Kmax", "mu")                          # fields of ArmParameters, one per arm

_INDEXED_SECTION_FIELD = re.compile(r"^([A-Za-z]+)\[([0-9]+)\]$")  # Kmin[2]: not a name, a likely slip


def _known() -> str:
    return (f"per section {', '.join(SECTION_NAMES)} (all sections, or one: section[2].Kmin), per actuator A "
            f"(A, or A[4]), arm-wide {', '.join(ARM_NAMES)}")


def _variables(params: ArmParameters) -> dict[str, fmu_vars.Variable]:
    """The FMU parameters that can be tuned, by name, for an arm of this many sections."""
    bases = {*SECTION_NAMES, *ACTUATOR_NAMES, *ARM_NAMES}
    return {v.name: v for v in fmu_vars.variables(params.n_sections)
            if v.causality == fmu_vars.PARAMETER and _base(v.name) in bases}


def _base(name: str) -> str:
    """``section[2].Kmin`` -> ``Kmin``, ``A[4]`` -> ``A``, ``Kmax`` -> ``Kmax``."""
    return name.rsplit(".", 1)[-1].split("[", 1)[0]


def _check(name: str, params: ArmParameters) -> fmu_vars.Variable:
    """The FMU variable of one indexed name; a ValueError that says why otherwise."""
    variables = _variables(params)
    if name in variables:
        return variables[name]
    slip = _INDEXED_SECTION_FIELD.match(name)
    if slip and slip.group(1) in SECTION_NAMES:
        raise ValueError(f"parameter name {name!r}: a section's parameter is named section[i].{slip.group(1)} (as "
                         f"in the FMU), e.g. section[{slip.group(2)}].{slip.group(1)}")
    if slip and slip.group(1) in ARM_NAMES:
        raise ValueError(f"parameter name {name!r}: {slip.group(1)} is one value for the whole arm, it takes no index")
    known = [n for n in variables if _base(n) == _base(name)]
    if known:
        raise ValueError(f"parameter name {name!r}: the arm has {params.n_sections} sections, "
                         f"{params.n_dof} actuators; expected one of {known[0]} ... {known[-1]}")
    raise ValueError(f"parameter name {name!r}: unknown; expected {_known()}")


def expand(names: str | Iterable[str], params: ArmParameters) -> list[str]:
    """The FMU names that `names` (a comma-separated string or a list) stand for, in the given order,
    each once: ``expand("Kmin,A[4]", prototype)`` is ``["section[1].Kmin", "section[2].Kmin",
    "section[3].Kmin", "A[4]"]``."""
    items = [n.strip() for n in (names.split(",") if isinstance(names, str) else names)]
    if not items or not all(items):
        raise ValueError(f"parameter names {names!r}: expected a comma-separated list of names, {_known()}")
    variables = _variables(params)
    out: list[str] = []
    for name in items:
        full = [n for n in variables if _base(n) == name] if name in SECTION_NAMES + ACTUATOR_NAMES \
            else [_check(name, params).name]
        out += [n for n in full if n not in out]
    return out


def unit(name: str, params: ArmParameters) -> str:
    """The unit of an indexed name (the FMU's: "N/m", "N.s/m", "m2" ...)."""
    return _check(name, params).unit


def get(params: ArmParameters, name: str) -> float:
    """The value of one indexed name (``section[2].Kmin``, ``A[4]``, ``Kmax``)."""
    return float(fmu_vars.get_path({"arm": params.to_dict()}, _check(name, params).path))


def with_values(params: ArmParameters, values: Mapping[str, float]) -> ArmParameters:
    """`params` with the indexed names of `values` set; the result is validated (`ParameterError`)."""
    settings = {"arm": params.to_dict()}
    for name, value in values.items():
        fmu_vars.set_path(settings, _check(name, params).path, float(value))
    return ArmParameters.from_dict(settings["arm"])
