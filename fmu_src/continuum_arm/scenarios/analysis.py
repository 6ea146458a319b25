"""Post-processing of FMU results with the library: the arm of an FMU, result columns, section tips, and
the static equilibrium at the end of every held stretch of the inputs."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .. import statics
from ..parameters import ArmParameters
from .definitions import TIME_EPS, Scenario
from .runner import _fmu_sections

SETTLE_FRACTION = 0.02        # settled: every tip within 2 % of the step's tip travel of its place at rest (q*)


def arm_of(scenario: Scenario, fmu: Path):
    """(ContinuumArm, ArmParameters) of the FMU's parameter start values with the scenario's overrides,
    for post-processing its results (kinematics, statics). Modal order 11 (the builder's default)."""
    from fmpy import read_model_description

    from ..arm import ContinuumArm
    from ..fmu import variables as fmu_vars

    md = read_model_description(str(fmu))
    n = _fmu_sections(md)
    values = {v.name: float(v.start) for v in md.modelVariables
              if v.causality in ("input", "parameter") and v.start is not None}
    values.update(scenario.start_values)
    settings = fmu_vars.settings_from_values(values, fmu_vars.default_settings(ArmParameters.uniform(n)), n)
    params = ArmParameters.from_dict(settings["arm"])
    return ContinuumArm(params, progress=False), params


def columns(result: np.ndarray, fmt: str, count: int) -> np.ndarray:
    """(n_t, count) array of the result columns fmt.format(k) for k = 1..count."""
    return np.stack([np.asarray(result[fmt.format(k + 1)], dtype=float) for k in range(count)], axis=1)


def tips_of(result: np.ndarray, n_sections: int) -> np.ndarray:
    """(n_t, N, 3) section tips (m) from the tip[i].x/.y/.z outputs."""
    return np.stack([np.stack([np.asarray(result[f"tip[{i + 1}].{a}"], dtype=float) for a in "xyz"], axis=1)
                     for i in range(n_sections)], axis=1)


def held_forces(inputs: np.ndarray, n_dof: int, t: float) -> np.ndarray:
    """The tau inputs (N) held at time t (the value after any step at t)."""
    rows = np.flatnonzero(inputs["time"] <= t + TIME_EPS)
    row = inputs[rows[-1]]
    return np.array([row[f"tau[{k + 1}]"] if f"tau[{k + 1}]" in inputs.dtype.names else 0.0
                     for k in range(n_dof)])


def segments(scenario: Scenario, stop_time: float) -> list[tuple[float, float]]:
    """The stretches of time (start, end) over which the inputs are held."""
    times = [t for t in scenario.event_times() if t < stop_time - TIME_EPS]
    starts = [0.0] + [t for t in times if t > 0.0]
    return list(zip(starts, starts[1:] + [stop_time]))


def analyse(scenario: Scenario, result: np.ndarray, inputs: np.ndarray, arm) -> dict:
    """Final tips, and for every held stretch of the inputs: its static equilibrium q*, the settling
    time towards it, and |dq|, |q - q*| and the force residual at its end."""
    t = np.asarray(result["time"], dtype=float)
    n, ndof = scenario.n_sections, scenario.n_dof
    tips = tips_of(result, n)
    q, dq = columns(result, "q[{}]", ndof), columns(result, "dq[{}]", ndof)
    p_lim = columns(result, "p_limited[{}]", ndof)
    out: dict[str, Any] = {
        "final_time": float(t[-1]),
        "final_tips": {f"tip[{i + 1}]": tips[-1, i].round(6).tolist() for i in range(n)},
        "max_abs_tip_y": float(np.abs(tips[:, :, 1]).max()),
        "segments": [],
    }
    for start, end in segments(scenario, float(t[-1])):
        inside = np.flatnonzero((t >= start - TIME_EPS) & (t <= end + TIME_EPS))
        last = inside[-1]
        tau = held_forces(inputs, ndof, start)
        residual = statics.residual(arm, q[last], tau=tau, p=p_lim[last])
        rest = statics.equilibrium(arm, tau=tau, p=p_lim[last], q0=q[last])
        q_star = rest.q if rest.converged else None
        segment: dict[str, Any] = {"start": start, "end": float(t[last]), "settling_time": None,
                                   "settling_band": None, "distance_to_equilibrium_q": None,
                                   "distance_to_equilibrium_tips": None}
        if q_star is not None:
            tips_star = arm.tip_positions(q_star)
            deviation = np.linalg.norm(tips[inside] - tips_star, axis=2).max(axis=1)
            band = SETTLE_FRACTION * np.linalg.norm(tips_star - tips[inside[0]], axis=1).max()
            outside = np.flatnonzero(deviation > band)
            segment.update({
                # s after the step from which on every tip stays within `band` (m) of its position in the
                # static equilibrium q* of the held inputs (the textbook 2 % settling time; None: not yet)
                "settling_time": (0.0 if outside.size == 0 else None if outside[-1] == inside.size - 1
                                  else float(t[inside[outside[-1] + 1]] - start)),
                "settling_band": float(band),
                # m, max |q - q*| and the largest tip distance to q* at the end of the stretch
                "distance_to_equilibrium_q": float(np.abs(q[last] - q_star).max()),
                "distance_to_equilibrium_tips": float(deviation[-1]),
            })
        segment.update({
            "max_abs_dq_at_end": float(np.abs(dq[last]).max()),
            "equilibrium_residual_at_end": float(np.abs(residual).max()),  # N, max |G + K q - tau_e|
            "tips_at_end": tips[last].round(6).tolist(),
        })
        out["segments"].append(segment)
    return out
