"""Actuation: the tanh stiffness law, the elastic force, pressure to force and the pressure rate limiter.

It depends only on the conventions of `parameters`.
Paper (Godage et al., IJRR 2016) sections covered:

- Sec. 4.3: the smooth stiffness law K(l) that emulates the actuators' mechanical length limits, and the
  elastic term G^e = K^e q of Eq. 56.
- Sec. 5.1: pressure commands rate limited to 12.5 bar/s; pressures become the input forces tau of Eq. 58.

All functions are pure and vectorised with numpy broadcasting: per-actuator arrays (for instance
``ArmParameters.per_actuator("Kmin")``) and scalars mix freely. The rate limiter keeps no hidden state;
its state is the limiter output at the start of a step, which the caller stores (and an FMU saves).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "BAR",
    "elastic_force",
    "elastic_stiffness",
    "limited_pressure",
    "pressure_to_force",
    "ramp_end",
    "stiffness",
    "stiffness_law",
]

EXP_MAX = 700.0  # largest argument passed to exp (exp(700) ~ 1e304, below the float64 overflow)
BAR = 1e5  # Pa per bar; the FMU's pressure inputs are gauge pressures in bar, SI units elsewhere.


def stiffness_law(l: ArrayLike, Kmin: ArrayLike, Kmax: ArrayLike, mu: ArrayLike, lmin: ArrayLike,
                  lmax: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(K(l), dK/dl) per actuator, Sec. 4.3 (vectorised; the compiled kernel, kernel/kernel.c, evaluates
    the same expression).

    K(l) = Kmin + Kmax/2 * (2 + tanh(mu (l - lmax)) - tanh(mu (l - lmin))), evaluated through
    1 +- tanh(y) = 2 expit(+-2 y): K = Kmin + Kmax (expit(2 mu (l - lmax)) + expit(-2 mu (l - lmin))),
    the same function without the cancellation of 2 - 1 - 1 inside the range.
    """
    l, Kmin, Kmax, mu, lmin, lmax = (np.asarray(x, dtype=float) for x in (l, Kmin, Kmax, mu, lmin, lmax))
    above = 1.0 / (1.0 + np.exp(np.minimum(-2.0 * mu * (l - lmax), EXP_MAX)))  # (1 + tanh(mu (l - lmax))) / 2
    below = 1.0 / (1.0 + np.exp(np.minimum(2.0 * mu * (l - lmin), EXP_MAX)))   # (1 - tanh(mu (l - lmin))) / 2
    K = Kmin + Kmax * (above + below)
    dK = Kmax * 2.0 * mu * (above * (1.0 - above) - below * (1.0 - below))
    return K, dK


def stiffness(l: ArrayLike, Kmin: ArrayLike, Kmax: ArrayLike, mu: ArrayLike,
              lmin: ArrayLike, lmax: ArrayLike) -> np.ndarray:
    """Stiffness K(l) of an actuator with length change l (N/m), Sec. 4.3 (see `stiffness_law`).

    Kmin inside (lmin, lmax), Kmin + Kmax beyond either limit, Kmin + Kmax/2 at a limit; vectorised.
    """
    return stiffness_law(l, Kmin, Kmax, mu, lmin, lmax)[0]


def elastic_force(q: ArrayLike, Kmin: ArrayLike, Kmax: ArrayLike, mu: ArrayLike,
                  lmin: ArrayLike, lmax: ArrayLike) -> np.ndarray:
    """Elastic term G^e = K(q) q per actuator (N), Eq. 56 with the stiffness law of Sec. 4.3.

    It appears in G on the left of Eq. 58, so it has the sign of q and opposes the length change.
    """
    q = np.asarray(q, dtype=float)
    return stiffness(q, Kmin, Kmax, mu, lmin, lmax) * q


def elastic_stiffness(q: ArrayLike, Kmin: ArrayLike, Kmax: ArrayLike, mu: ArrayLike,
                      lmin: ArrayLike, lmax: ArrayLike) -> np.ndarray:
    """d(K(q) q)/dq per actuator (N/m): the tangent stiffness of the elastic term (Eq. 56, Sec. 4.3)."""
    K, dK = stiffness_law(q, Kmin, Kmax, mu, lmin, lmax)
    return K + np.asarray(q, dtype=float) * dK


def pressure_to_force(p_bar: ArrayLike, area: ArrayLike) -> np.ndarray:
    """Actuator force tau = A p (N) from gauge pressure p in bar and effective area A in m^2 (Sec. 5.1).

    Positive pressure extends the actuator (positive tau in Eq. 58). The area is a parameter; the paper
    gives none (see `parameters.A_DEFAULT`).
    """
    return np.asarray(area, dtype=float) * np.asarray(p_bar, dtype=float) * BAR


def _check_non_negative(name: str, value: np.ndarray) -> None:
    """Raise ValueError unless every entry of `value` is >= 0 (NaN refused)."""
    if not np.all(value >= 0.0):
        raise ValueError(f"{name} = {value.tolist()!r}: expected values >= 0")


def ramp_end(p_start: ArrayLike, p_cmd: ArrayLike, rate: ArrayLike) -> np.ndarray:
    """Time (s) after which the rate-limited pressure equals the held command (Sec. 5.1).

    |p_cmd - p_start| / rate per actuator, 0 where rate == 0 (no limit). Pressures in bar, rate in bar/s.
    The limited pressure has a kink at each of these times: an integrator should split its step there.
    """
    p_start = np.asarray(p_start, dtype=float)
    p_cmd = np.asarray(p_cmd, dtype=float)
    rate = np.asarray(rate, dtype=float)
    _check_non_negative("rate", rate)
    unlimited = rate == 0.0
    safe_rate = np.where(unlimited, 1.0, rate)
    return np.where(unlimited, 0.0, np.abs(p_cmd - p_start) / safe_rate)


def limited_pressure(dt: ArrayLike, p_start: ArrayLike, p_cmd: ArrayLike, rate: ArrayLike) -> np.ndarray:
    """Rate-limited pressure (bar) a time dt >= 0 after the start of a step, the command held (Sec. 5.1).

    The output moves from p_start (its value at the step start) toward p_cmd at `rate` bar/s and equals
    p_cmd exactly from `ramp_end(p_start, p_cmd, rate)` on; it never passes p_cmd. rate == 0 means no
    limit (returns p_cmd). Pure: limited_pressure(dt2, limited_pressure(dt1, p0, c, r), c, r) equals
    limited_pressure(dt1 + dt2, p0, c, r) up to rounding, so a step may be split anywhere.
    """
    dt = np.asarray(dt, dtype=float)
    p_start = np.asarray(p_start, dtype=float)
    p_cmd = np.asarray(p_cmd, dtype=float)
    rate = np.asarray(rate, dtype=float)
    _check_non_negative("dt", dt)
    reached = dt >= ramp_end(p_start, p_cmd, rate)  # also true wherever rate == 0
    travel = rate * dt
    rising = np.minimum(p_start + travel, p_cmd)
    falling = np.maximum(p_start - travel, p_cmd)
    ramp = np.where(p_cmd >= p_start, rising, falling)
    return np.where(reached, p_cmd, ramp)

