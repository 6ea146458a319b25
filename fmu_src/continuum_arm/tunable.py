"""Arm parameters by name, as the identification (`identify`) and the sweeps (`sweep`) address them.

Names are 1-based like the FMU's variables: ``Kmin[2]`` is K_min of section 2, ``A[4]`` the effective
area of actuator 4 (the one driven by ``p[4]``: actuator 1 of section 2), ``Kmax`` the arm's K_max.
A bare per-section or per-actuator name stands for all of them: ``Kmin`` is ``Kmin[1]`` ... ``Kmin[N]``.

| name | kind | field | paper |
| --- | --- | --- | --- |
| Kmin, D, m, Ixx, lmax | per section | `SectionParameters.<name>` | Sec. 4.1, 4.3, Eq. 56, 58 |
| A | per actuator | `SectionParameters.area[j]` | Sec. 5.1 (an ASSUMPTION, `parameters.A_DEFAULT`) |
| Kmax, mu | arm | `ArmParameters.<name>` | Sec. 4.3 |

New values go through `dataclasses.replace`, so every candidate is checked by the validation of
`parameters` (a `ParameterError` lists every problem).
"""
from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterable, Mapping

from .parameters import N_ACTUATORS, ArmParameters

__all__ = ["ARM_NAMES", "ACTUATOR_NAMES", "SECTION_NAMES", "UNITS", "expand", "get", "with_values"]

SECTION_NAMES = ("Kmin", "D", "m", "Ixx", "lmax")  # fields of SectionParameters, one per section
ACTUATOR_NAMES = ("A",)                             # one per actuator: SectionParameters.area[j]
ARM_NAMES = ("Kmax", "mu")                          # fields of ArmParameters, one per arm
UNITS = {"Kmin": "N/m", "D": "N s/m", "m": "kg", "Ixx": "kg m^2", "lmax": "m", "A": "m^2", "Kmax": "N/m",
         "mu": "1/m"}

_NAME = re.compile(r"^([A-Za-z]+)(?:\[([0-9]+)\])?$")


def _known() -> str:
    return (f"per section {', '.join(SECTION_NAMES)} (e.g. Kmin or Kmin[2]), per actuator A (A or A[4]), "
            f"arm-wide {', '.join(ARM_NAMES)}")


def _parse(name: str, params: ArmParameters) -> tuple[str, list[int]]:
    """(base name, 1-based indices) of one name; all indices for a bare per-section/actuator name."""
    match = _NAME.match(name.strip())
    base = match.group(1) if match else None
    if base in ARM_NAMES:
        if match.group(2) is not None:
            raise ValueError(f"parameter name {name!r}: {base} is one value for the whole arm, it takes no index")
        return base, [0]
    counts = {**{n: params.n_sections for n in SECTION_NAMES}, **{n: params.n_dof for n in ACTUATOR_NAMES}}
    if base not in counts:
        raise ValueError(f"parameter name {name!r}: unknown; expected {_known()}")
    count = counts[base]
    if match.group(2) is None:
        return base, list(range(1, count + 1))
    index = int(match.group(2))
    if not 1 <= index <= count:
        what = "sections" if base in SECTION_NAMES else "actuators"
        raise ValueError(f"parameter name {name!r}: index {index} is not in 1..{count} (the arm has {count} {what})")
    return base, [index]


def expand(names: str | Iterable[str], params: ArmParameters) -> list[str]:
    """The indexed names that `names` (a comma-separated string or a list) stand for, in the given order,
    each once: ``expand("Kmin,A[4]", prototype)`` is ``["Kmin[1]", "Kmin[2]", "Kmin[3]", "A[4]"]``."""
    items = [n for n in (names.split(",") if isinstance(names, str) else names)]
    if not items or any(not n.strip() for n in items):
        raise ValueError(f"parameter names {names!r}: expected a comma-separated list of names, {_known()}")
    out: list[str] = []
    for name in items:
        base, indices = _parse(name, params)
        for full in ([base] if base in ARM_NAMES else [f"{base}[{i}]" for i in indices]):
            if full not in out:
                out.append(full)
    return out


def get(params: ArmParameters, name: str) -> float:
    """The value of one indexed name (``Kmin[2]``, ``A[4]``, ``Kmax``)."""
    base, (index,) = _parse(name, params)
    if base in ARM_NAMES:
        return float(getattr(params, base))
    if base in SECTION_NAMES:
        return float(getattr(params.sections[index - 1], base))
    section, j = divmod(index - 1, N_ACTUATORS)
    return float(params.sections[section].area[j])


def with_values(params: ArmParameters, values: Mapping[str, float]) -> ArmParameters:
    """`params` with the indexed names of `values` set; the result is validated (`ParameterError`)."""
    sections = [dataclasses.asdict(s) for s in params.sections]
    arm: dict[str, float] = {}
    for name, value in values.items():
        base, (index,) = _parse(name, params)
        if base in ARM_NAMES:
            arm[base] = value
        elif base in SECTION_NAMES:
            sections[index - 1][base] = value
        else:
            section, j = divmod(index - 1, N_ACTUATORS)
            area = list(sections[section]["area"])
            area[j] = value
            sections[section]["area"] = tuple(area)
    new_sections = tuple(type(s)(**d) for s, d in zip(params.sections, sections))
    return dataclasses.replace(params, sections=new_sections, **arm)
