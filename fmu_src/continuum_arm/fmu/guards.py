"""Range guards of the FMU: warnings when inputs or actuator lengths leave their plausible range, and
the domain beyond which the modal kinematics mean nothing (a doStep that ends there is refused).

- Pressure commands: the regulators of Sec. 5.1 deliver 0 - 9 bar; a command above `p_max` (a
  parameter, default P_MAX_DEFAULT) or below P_MIN is most likely a unit slip (pascals typed as bar).
- Actuator lengths: the tanh law of Sec. 4.3 stiffens an actuator by Kmax over about 1/mu beyond each
  length limit; LIMIT_WIDTHS / mu beyond it (3 mm for mu = 2000 1/m, tanh(6) = 1 - 1.2e-5) the actuator
  is on its stop, which no pressure of the actuators' range reaches (12 bar keeps l within 2 mm).
- The domain: the modal series are fitted to lengths within [lmin, lmax] (order 11: 1 % tip error at
  the corners, Sec. 6.1); a length more than DOMAIN_FRACTION of L0 beyond a limit (30 mm for the
  prototype, a force of ~3e4 N against Kmax) is far outside where they mean anything.

Each warning is given once per excursion: again only after the value came back into range.
"""
from __future__ import annotations

import numpy as np

from ..parameters import ArmParameters

P_MAX_DEFAULT = 9.0     # bar, the regulators of Sec. 5.1
P_MIN = -1.0            # bar, a gauge pressure below vacuum
LIMIT_WIDTHS = 6.0      # margin beyond the length limits, in units of 1/mu
DOMAIN_FRACTION = 0.2   # of L0 beyond a length limit: outside the modal kinematics' domain


def actuator_name(k: int) -> str:
    """q[k] (l_ij) for 0-based actuator k: FMI's 1-based name and the paper's l_ij (DESIGN.md)."""
    return f"q[{k + 1}] (l{k // 3 + 1}{k % 3 + 1})"


class RangeGuard:
    """The range checks of one FMU instance, remembering which values are out of range now."""

    def __init__(self, params: ArmParameters, p_max: float):
        self.lmin, self.lmax = params.per_actuator("lmin"), params.per_actuator("lmax")
        self.margin = LIMIT_WIDTHS / params.mu
        self.domain = DOMAIN_FRACTION * np.repeat([sec.L0 for sec in params.sections], 3)
        self.p_max = p_max
        self._pressures: set[int] = set()
        self._lengths: set[int] = set()

    @staticmethod
    def _once(out_now: set[int], excursions: set[int]) -> list[int]:
        """The indices newly out of range; `excursions` becomes those out now."""
        new = sorted(out_now - excursions)
        excursions.clear()
        excursions.update(out_now)
        return new

    def pressures(self, p: np.ndarray) -> list[str]:
        """Warnings for pressure commands (bar) newly outside [P_MIN, p_max]."""
        out = {k for k, x in enumerate(p) if not P_MIN <= x <= self.p_max}
        return [f"pressure command p[{k + 1}] = {p[k]:.6g} bar is outside [{P_MIN:g}, {self.p_max:g}] bar (the "
                f"regulators of Sec. 5.1 deliver 0 - 9 bar; parameter p_max): pascals typed as bar?"
                for k in self._once(out, self._pressures)]

    def lengths(self, q: np.ndarray) -> list[str]:
        """Warnings for actuator lengths newly beyond their limits by more than the margin."""
        out = {k for k, x in enumerate(q) if not self.lmin[k] - self.margin <= x <= self.lmax[k] + self.margin}
        warnings = []
        for k in self._once(out, self._lengths):
            side, limit, edge = (("lmax", self.lmax[k], self.lmax[k] + self.margin) if q[k] > self.lmax[k]
                                 else ("lmin", self.lmin[k], self.lmin[k] - self.margin))
            warnings.append(f"{actuator_name(k)} = {q[k]:.6g} m is beyond {side} = {limit:g} m by more than "
                            f"{self.margin * 1e3:g} mm ({edge:.6g} m): the actuator is on its stop, outside the range "
                            f"the modal kinematics are fitted for")
        return warnings

    def outside_domain(self, q: np.ndarray) -> str | None:
        """Why q is outside the modal kinematics' domain, or None."""
        beyond = np.maximum(q - self.lmax, self.lmin - q)
        k = int(np.argmax(beyond - self.domain))
        if beyond[k] <= self.domain[k]:
            return None
        return (f"{actuator_name(k)} = {q[k]:.6g} m is {beyond[k] * 1e3:.4g} mm beyond its length limits "
                f"[{self.lmin[k]:g}, {self.lmax[k]:g}] m, more than {DOMAIN_FRACTION:g} L0 = "
                f"{self.domain[k] * 1e3:g} mm: outside the domain of the modal kinematics")
