"""The task frame's axes and the FMU variable names built from them: the one place that spells them.

A vector of the interface is three variables, one per axis: ``tip[2].x``, ``tip[2].y``, ``tip[2].z``
(a section tip's position), ``tip[2].vx`` .. (its velocity), ``tip[2].Fx`` .. (the force at it), and the
coupling ports of the payload and controller FMUs, ``tip.x`` .., ``tip.vx`` .., ``F.x`` .., ``mass.x`` ..
Sections are 1-based, as in every FMI name.
"""
from __future__ import annotations

__all__ = ["AXES", "FORCE", "POSITION", "VELOCITY", "tip", "tips", "vector"]

AXES = ("x", "y", "z")  # the axes of the task frame {O}, in the order of every vector's components
POSITION, VELOCITY, FORCE = "", "v", "F"  # what goes before the axis in a name: tip[i].x, tip[i].vx, tip[i].Fx


def vector(prefix: str, kind: str = POSITION) -> list[str]:
    """The names of a vector's components, one per axis: prefix.x, prefix.y, prefix.z (kind POSITION),
    prefix.vx .. (VELOCITY), prefix.Fx .. (FORCE)."""
    return [f"{prefix}.{kind}{axis}" for axis in AXES]


def tip(section: int, kind: str = POSITION) -> list[str]:
    """The names of one section tip's vector (`section` 1-based): tip[i].x .., tip[i].vx .., tip[i].Fx .."""
    return vector(f"tip[{section}]", kind)


def tips(n_sections: int, kind: str = POSITION) -> list[str]:
    """Every section tip's names, section by section: tip[1].x, tip[1].y, tip[1].z, tip[2].x, ..."""
    return [name for section in range(1, n_sections + 1) for name in tip(section, kind)]
