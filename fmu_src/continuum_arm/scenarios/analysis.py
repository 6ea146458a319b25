"""Post-processing of FMU results with the library: the arm of an FMU, result columns, section tips, and
the static equilibrium at the end of every held stretch of the inputs (with a payload, its weight on its
tip: `Scenario.rest_tip_forces`)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..cosim.hosts import held_at
from ..model import statics
from ..model.parameters import ArmParameters
from ..names import tip
from .definitions import TIME_EPS, Scenario
from .runner import fmu_sections

SETTLE_FRACTION = 0.02        # settled: every tip within 2 % of the step's tip travel of its place at rest (q*)


def arm_of(scenario: Scenario, fmu: Path):
    """(ContinuumArm, ArmParameters) of the FMU's parameter start values with the scenario's overrides,
    for post-processing its results (kinematics, statics). Modal order 11 (the builder's default)."""
    from fmpy import read_model_description

    from ..fmu import variables as fmu_vars
    from ..model.arm import ContinuumArm

    md = read_model_description(str(fmu))
    n = fmu_sections(md)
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
    return np.stack([np.stack([np.asarray(result[name], dtype=float) for name in tip(i + 1)], axis=1)
                     for i in range(n_sections)], axis=1)


def held_forces(inputs: np.ndarray, n_dof: int, t: float) -> np.ndarray:
    """The tau inputs (N) held at time t (the value after any step at t)."""
    return held_inputs(inputs, [f"tau[{k + 1}]" for k in range(n_dof)], t)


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
        loads = {"tau": tau, "p": p_lim[last], "tip_forces": scenario.rest_tip_forces()}   # a payload: its weight
        residual = statics.residual(arm, q[last], **loads)
        rest = statics.equilibrium(arm, q0=q[last], **loads)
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


BOUND_WINDOW = 2.0      # s, how long from the start the coupling error bound is computed (its cost grows as t^2)
BOUND_GRID = 1.0 / 256  # s, sample interval of the monolithic run the bound is computed on


def compare_with_monolithic(scenario: Scenario, result: np.ndarray, inputs: np.ndarray, arm,
                            progress: bool = False) -> dict[str, Any]:
    """A two-FMU run (a payload scenario) against the monolithic library simulation of arm and payload in
    one ODE (`coupled.simulate_with_payload`) on the same held inputs: the payload tip's deviation at
    the result's times, and over the first BOUND_WINDOW s the first-order bound on it for the scenario's
    coupling step (`coupled.coupling_error_bound`)."""
    from ..simulation.coupled import coupling_error_bound, simulate_with_payload

    section = scenario.coupled_section - 1
    t = np.asarray(result["time"], dtype=float)
    fine = np.arange(0.0, min(BOUND_WINDOW, t[-1]) + TIME_EPS, BOUND_GRID)
    samples = np.union1d(t, fine)   # one monolithic run for both
    names = [f"p[{k + 1}]" for k in range(scenario.n_dof)], [f"tau[{k + 1}]" for k in range(scenario.n_dof)]
    p, tau = (np.array([held_inputs(inputs, cols, s) for s in samples]) for cols in names)
    run = simulate_with_payload(arm, scenario.payload, samples, np.zeros(arm.n_dof), np.zeros(arm.n_dof), tau=tau,
                                p=p, section=section, progress=progress)
    mono, mono_fine = (run.at(np.searchsorted(samples, times)) for times in (t, fine))
    deviation = np.linalg.norm(tips_of(result, scenario.n_sections)[:, section] - mono.tips[:, section], axis=1)
    bound = coupling_error_bound(arm, scenario.payload, mono_fine, scenario.coupling_step, section=section)
    return {"monolithic": mono, "deviation": deviation, "bound_t": fine, "bound": bound}


def held_inputs(inputs: np.ndarray, names: list[str], t: float) -> np.ndarray:
    """The inputs `names` held at time t (the value after any step at t; absent columns are 0)."""
    row = held_at(inputs["time"], inputs, t + TIME_EPS)
    return np.array([row[name] if name in inputs.dtype.names else 0.0 for name in names])
