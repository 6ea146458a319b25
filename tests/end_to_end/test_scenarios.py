"""The paper's experiments through the FMU with fmpy (continuum_arm.scenarios and its catalog).

Integration tier: the FMUs are built into a temporary folder and driven by fmpy exactly as
`continuum-arm scenario NAME` does. planar_bending runs in full (12 s, through `run_scenario`, with its
figures and GIF); the other scenarios run shortened and are compared with the head of their
cross-check file NAME_ref.csv in fmpy's cross-check band. The physics asserted: the planar motion stays in y = 0;
every step settles (2 % band) around the static equilibrium of its inputs, solved independently with
the library's statics; with each step held to rest (`definitions.held`) the pose at its end is that
equilibrium, G(q) + K(q) q = tau within 1e-4 N; the FMU's tips equal the library's kinematics of its q;
the rate limiter ramps at 12.5 bar/s; bending planes follow the actuator angles; random forces bend the
arm in every direction; the passive 10-section arm only loses energy (dE/dt = -dq^T D dq) and comes to
rest, at the decay rate of its linearized dynamics (a 240 s run, in the background: ten_sections_rest.py).
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
import ten_sections_rest

from continuum_arm.model import statics
from continuum_arm.fmu import variables as fmu_vars
from continuum_arm.scenarios import analysis, crosscheck, definitions, figures, runner, runs

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# Shortened horizons (s) of the scenarios that do not run in full here; each covers at least one step.
SHORT = {"spatial_two_sections": 4.0, "spatial_three_sections": 5.6, "random_forces": 3.0, "ten_sections": 1.5}
# The 10-section arm is sampled at 300 Hz to resolve the dissipation of its fall (the FMU's solver runs
# on through communication points, so the 30 Hz samples are the same; it costs no more integration).
OUTPUT_INTERVALS = {"ten_sections": 1.0 / 300.0}


# --------------------------------------------------------------------------------------------- fixtures

@pytest.fixture(scope="module")
def fmus(build_arm_fmu):
    """{n_sections: FMU path}: the prototype's standalone FMU and the uniform 10-section arm's pythonfmu
    FMU (both run the same C slave; tests/conftest.py builds them once for the session)."""
    return {3: build_arm_fmu("standalone"), 10: build_arm_fmu("pythonfmu", 10)}


@pytest.fixture(scope="module")
def planar(fmus, tmp_path_factory):
    """The full planar_bending run through run_scenario: (folder, result, summary, scenario)."""
    results = tmp_path_factory.mktemp("results")
    folder = runs.run_scenario("planar_bending", fmu=fmus[3], results_dir=results, progress=False)
    result = runner.read_csv(folder / "planar_bending.csv")
    summary = json.loads((folder / "planar_bending_summary.json").read_text())
    return folder, result, summary, definitions.load_scenario("planar_bending")


_SHORT_RUNS: dict[str, np.ndarray] = {}


@pytest.fixture(scope="module")
def short_run(fmus):
    """short_run(name) -> fmpy result of the scenario over SHORT[name] (cached for the module)."""
    def run(name: str) -> np.ndarray:
        if name not in _SHORT_RUNS:
            scenario = definitions.load_scenario(name)
            _SHORT_RUNS[name] = runner.run_fmu(scenario, fmus[scenario.n_sections], stop_time=SHORT[name],
                                            progress=False, output_interval=OUTPUT_INTERVALS.get(name, 1 / 30))
        return _SHORT_RUNS[name]
    return run


@pytest.fixture(scope="module")
def arms(fmus):
    """{name: (ContinuumArm, ArmParameters)} for post-processing, read from the FMUs' start values."""
    return {name: analysis.arm_of(definitions.load_scenario(name), fmus[definitions.load_scenario(name).n_sections])
            for name in definitions.scenario_names()}


def reference(name: str) -> np.ndarray:
    return runner.read_csv(crosscheck.DATA_DIR / f"{name}_ref.csv")


def input_names(n_sections: int) -> list[str]:
    """The FMU's input names (tau[k], p[k]) for an arm of n_sections."""
    return [v.name for v in fmu_vars.variables(n_sections) if v.causality == fmu_vars.INPUT]


def row_at(result: np.ndarray, t: float) -> int:
    """Index of the last row at time t (the state at t under the inputs held before t)."""
    return int(np.flatnonzero(np.abs(result["time"] - t) < 1e-9)[-1])


# Largest |result - reference| (m) allowed besides fmpy's band, which accepts a 4 cm offset. The references
# (data/, LSODA) and the FMU (CVODE) both integrate at rtol 1e-6, atol 1e-9, each within ~5e-6 m of the
# exact tips (`make bench`: 1e-7 m against rtol 1e-9 on planar_bending), so 1e-5 m for the 3-section
# arm (measured <= 4.9e-6 m). The 10-section arm falls over from an unstable upright pose: any difference
# grows about tenfold every 1.5 s (7.2e-5 m at 1.5 s, 7.5e-4 m at 3 s, measured), so 3e-4 m at SHORT = 1.5 s.
REFERENCE_BOUND = {"ten_sections": 3e-4}
REFERENCE_BOUND_3_SECTIONS = 1e-5


def assert_matches_reference(result: np.ndarray, name: str, stop_time: float | None = None) -> None:
    checks = crosscheck.compare(result, reference(name), name, stop_time=stop_time)
    assert checks, f"{name}: nothing compared"
    failed = [(c.variable, c.outside, c.samples, c.max_error, c.note) for c in checks if not c.passed]
    assert not failed, f"{name}: outside fmpy's cross-check band: {failed}"
    bound = REFERENCE_BOUND.get(name, REFERENCE_BOUND_3_SECTIONS)
    far = [(c.variable, c.max_error) for c in checks if not c.max_error <= bound]
    assert not far, f"{name}: further than {bound:g} m from data/{name}_ref.csv: {far}"


def assert_static_equilibrium(arm, result: np.ndarray, k: int, tau=None, q_tol=1e-6, tip_tol=1e-5):
    """The pose at row k is the static equilibrium q* of the library's statics (Eq. 58 with ddq = dq = 0)."""
    n = arm.n_dof
    q = analysis.columns(result, "q[{}]", n)[k]
    p_limited = analysis.columns(result, "p_limited[{}]", n)[k]
    tau = np.zeros(n) if tau is None else tau
    rest = statics.equilibrium(arm, tau=tau, p=p_limited, q0=q)
    assert rest.converged, f"t = {result['time'][k]}: no static equilibrium near the FMU's pose"
    q_star = rest.q
    # q* solves G(q*) + K(q*) q* = tau + A p_limited within 1e-4 N ...
    assert np.abs(statics.residual(arm, q_star, tau=tau, p=p_limited)).max() < 1e-4
    # ... and the FMU's pose is q*: within q_tol per actuator and tip_tol at every section tip.
    assert np.abs(q - q_star).max() < q_tol, f"t = {result['time'][k]}: |q - q*| = {np.abs(q - q_star).max()}"
    tip_error = np.linalg.norm(arm.tip_positions(q) - arm.tip_positions(q_star), axis=1).max()
    assert tip_error < tip_tol, f"t = {result['time'][k]}: tips {tip_error} m from the static equilibrium"
    return q, q_star


# ------------------------------------------------------------------------------------------ definitions

def test_every_scenario_is_defined_as_the_paper_says():
    assert definitions.scenario_names() == ["payload", "planar_bending", "random_forces", "spatial_three_sections",
                                            "spatial_two_sections", "ten_sections"]
    steps = {name: [(e.time, e.input, e.value) for e in definitions.load_scenario(name).events]
             for name in ("planar_bending", "spatial_two_sections", "spatial_three_sections")}
    # Sec. 5.4-5.6; l_ij is p[3(i-1)+j].
    assert steps["planar_bending"] == [(0.0, "p[9]", 6.0), (3.2, "p[5]", 5.0), (7.55, "p[1]", 5.0)]
    assert steps["spatial_two_sections"] == [(0.0, "p[6]", 5.0), (3.3, "p[9]", 3.0)]
    assert steps["spatial_three_sections"] == [(0.0, "p[9]", 5.0), (2.55, "p[6]", 3.0), (5.05, "p[1]", 3.0)]
    # payload: the planar steps with a 50 g payload at tip 3, the times on the 2^-9 s coupling grid
    payload = definitions.load_scenario("payload")
    assert [(e.input, e.value) for e in payload.events] == [(i, v) for _, i, v in steps["planar_bending"]]
    assert [e.time for e in payload.events] == [0.0, 3.25, 7.5]
    assert payload.payload.m == 0.05 and payload.coupled_section == 3
    ten = definitions.load_scenario("ten_sections")
    q0 = np.array([ten.start_values[f"q0[{k + 1}]"] for k in range(30)]).reshape(10, 3)
    random_sections = [i + 1 for i in range(10) if np.any(q0[i] != 0.0)]
    assert random_sections == [1, 3, 6, 7, 10] and q0.min() >= 0.0 and q0.max() <= 0.065  # Sec. 4.4
    for name in definitions.scenario_names():
        s = definitions.load_scenario(name)
        outputs = {v.name for v in fmu_vars.variables(s.n_sections) if v.is_output}
        if s.payload is not None:   # the system's columns too
            outputs |= {name for names in runner.payload_columns(s.coupled_section).values() for name in names}
        assert 0 < len(s.reference) <= definitions.MAX_REF_VARIABLES and set(s.reference) <= outputs, name


def test_random_forces_are_piecewise_constant_in_range():
    s = definitions.load_scenario("random_forces")
    times = s.event_times()
    holds = np.diff(times)
    assert times[0] == 0.0 and holds.min() >= 0.5 - 1e-6 and holds.max() <= 1.0 + 1e-6
    assert len(s.events) == 9 * len(times)  # all nine forces change together
    values = np.array([e.value for e in s.events])
    assert values.min() >= 0.0 and values.max() <= 200.0 and np.ptp(values) > 150.0
    assert s.events == definitions.load_scenario("random_forces").events  # seeded: the same table every time


def test_input_table_repeats_the_time_of_every_step():
    s = definitions.load_scenario("planar_bending")
    names = input_names(3)
    table = runner.input_table(s, names)
    assert table.dtype.names == ("time", *names)
    assert table["time"].tolist() == [0.0, 3.2, 3.2, 7.55, 7.55, 12.0]
    assert table["p[9]"].tolist() == [6.0] * 6
    assert table["p[5]"].tolist() == [0.0, 0.0, 5.0, 5.0, 5.0, 5.0]
    assert table["p[1]"].tolist() == [0.0, 0.0, 0.0, 0.0, 5.0, 5.0]
    assert all(table[n].tolist() == [0.0] * 6 for n in names if n not in ("p[1]", "p[5]", "p[9]"))
    short = runner.input_table(s, names, stop_time=5.0)  # a shortened run drops the later steps
    assert short["time"].tolist() == [0.0, 3.2, 3.2, 5.0]


def test_a_scenario_with_problems_is_refused_with_all_of_them():
    with pytest.raises(ValueError) as info:
        definitions.Scenario(name="bad", description="", stop_time=1.0, events=(definitions.InputEvent(2.0, "p[10]", 1.0),),
                    reference=tuple(f"q[{k}]" for k in range(1, 12)))
    message = str(info.value)
    assert "events[0].input = 'p[10]'" in message and "events[0].time = 2.0" in message
    assert "11 variables" in message
    with pytest.raises(ValueError, match="expected one of payload, planar_bending"):
        definitions.load_scenario("no_such_scenario")


def test_held_re_times_the_steps_and_keeps_them():
    paper = definitions.load_scenario("planar_bending")
    s = definitions.held(paper, 20.0)
    assert [(e.time, e.input, e.value) for e in s.events] == [(0.0, "p[9]", 6.0), (20.0, "p[5]", 5.0),
                                                              (40.0, "p[1]", 5.0)]
    assert s.stop_time == 60.0 and s.snapshots == (20.0, 40.0, 60.0) and s.name == "planar_bending_held"
    assert s.start_values == definitions.HELD_TOLERANCES and s.params() == paper.params() and not s.animate
    spatial = definitions.held(definitions.load_scenario("spatial_two_sections"), 5.0)
    assert [e.time for e in spatial.events] == [0.0, 5.0] and spatial.stop_time == 10.0
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match=rf"hold = {bad!r}: expected a finite number of seconds > 0"):
            definitions.held(paper, bad)
    with pytest.raises(ValueError, match="'ten_sections' has no steps to hold"):
        definitions.held(definitions.load_scenario("ten_sections"), 5.0)


# ---------------------------------------------------------------------------------- planar (Sec. 5.4)

def test_planar_bending_writes_csv_figures_and_animation(planar, fmus):
    from fmpy import read_model_description
    from PIL import Image

    folder, result, summary, scenario = planar
    outputs = [v.name for v in read_model_description(str(fmus[3])).modelVariables if v.causality == "output"]
    header = (folder / "planar_bending.csv").read_text().splitlines()[0]
    assert header == ",".join(f'"{n}"' for n in ["time", *outputs])  # cross-check format, the FMU's names
    assert result.size >= 12 * 30 + 1 and result["time"][-1] == pytest.approx(12.0)
    for png in ("planar_bending_tips.png", "planar_bending_arm.png"):
        path = folder / png
        assert path.read_bytes()[:8] == PNG_SIGNATURE
        image = np.asarray(Image.open(path).convert("L"), dtype=float)
        assert image.shape[0] > 600 and image.shape[1] > 800
        assert (image < 128).mean() > 0.01  # lines, labels and text drawn, not a blank page
    gif = folder / "planar_bending.gif"
    assert gif.read_bytes()[:6] in (b"GIF87a", b"GIF89a") and 0 < gif.stat().st_size <= figures.GIF_MAX_BYTES
    with Image.open(gif) as animation:
        assert animation.n_frames == 12 * figures.GIF_FPS + 1
    assert summary["stop_time"] == 12.0 and len(summary["segments"]) == 3


def test_a_long_run_is_animated_faster_than_real_time_and_its_encoding_shown(arms, tmp_path, monkeypatch, capsys):
    from PIL import Image

    monkeypatch.setattr(figures, "GIF_MAX_FRAMES", 20)
    scenario = definitions.load_scenario("planar_bending")
    arm, _ = arms["planar_bending"]
    names = ["time"] + [f"q[{k}]" for k in range(1, 10)]
    result = np.zeros(101, dtype=[(n, float) for n in names])
    result["time"] = np.arange(101.0)                    # 100 s, sampled at 1 Hz
    result["q[9]"] = np.linspace(0.0, 0.06, 101)
    path = figures.animate(scenario, result, arm, tmp_path / "long.gif", progress=True)
    with Image.open(path) as animation:                  # 75 x real time: a frame every 5 s
        assert animation.n_frames == 21
    bar = capsys.readouterr().err.split("\r")[-1]       # the encoding's progress bar, as it ended
    assert f"encoding long.gif ({figures.GIF_DPI} dpi)" in bar and "21/21" in bar, bar


def test_planar_bending_stays_in_the_y0_plane(planar):
    _, result, _, _ = planar
    tips = analysis.tips_of(result, 3)
    assert np.abs(tips[:, :, 1]).max() < 1e-9
    assert np.abs(tips[:, :, 0]).max() > 0.2  # and it does bend (x of the distal tip to -0.3 m)


def test_fmu_tips_are_the_kinematics_of_its_q(planar, arms):
    _, result, _, _ = planar
    arm, _ = arms["planar_bending"]
    q = analysis.columns(result, "q[{}]", 9)
    tips = analysis.tips_of(result, 3)
    for k in range(0, result.size, 40):
        assert np.abs(arm.tip_positions(q[k]) - tips[k]).max() < 1e-12


def test_pressure_is_rate_limited_to_12_5_bar_per_second(planar):
    _, result, _, _ = planar
    t = result["time"]
    p9, p5 = result["p_limited[9]"], result["p_limited[5]"]
    ramp = (t > 0.0) & (t < 6.0 / 12.5 - 1e-9)
    assert np.allclose(p9[ramp], 12.5 * t[ramp], atol=1e-9)
    assert np.all(p9[t >= 0.48 - 1e-9] == 6.0)
    after = (t > 3.2) & (t < 3.2 + 5.0 / 12.5 - 1e-9)
    assert np.allclose(p5[after], 12.5 * (t[after] - 3.2), atol=1e-9) and np.all(p5[t <= 3.2 + 1e-9] == 0.0)


def test_planar_bending_settles_after_every_step(planar):
    _, result, summary, _ = planar
    t = result["time"]
    tips = analysis.tips_of(result, 3)
    dq = analysis.columns(result, "dq[{}]", 9)
    segments = summary["segments"]
    # Every step settles before the next: each tip within 2 % of the step's tip travel (4-11 mm) of its
    # static-equilibrium position. The first only at 1.9 s of 3.2 s: the straight base sections rock on the
    # stiff end of the elastic law at l = 0 (K ~5e5 N/m against Kmin within 1 mm), lightly damped.
    assert [seg["settling_time"] is not None and seg["settling_time"] < seg["end"] - seg["start"]
            for seg in segments] == [True, True, True], segments
    assert 0.003 < segments[0]["settling_band"] < 0.005 and segments[0]["settling_time"] > 1.0
    # After the l22 and l11 steps it comes to rest well before the next: every tip within 1 mm of its end
    # value for the last 1 s, every |dq| below 1e-4 m/s over the last 0.5 s.
    for seg in segments[1:]:
        end = seg["end"]
        last_second = (t >= end - 1.0 - 1e-9) & (t <= end + 1e-9)
        assert np.abs(tips[last_second] - tips[last_second][-1]).max() < 1e-3
        assert np.abs(dq[(t >= end - 0.5 - 1e-9) & (t <= end + 1e-9)]).max() < 1e-4
        assert seg["settling_time"] < end - seg["start"] - 2.0


def test_planar_bending_ends_each_step_in_static_equilibrium(planar, arms):
    _, result, summary, _ = planar
    arm, _ = arms["planar_bending"]
    for t_end in (7.55, 12.0):
        k = row_at(result, t_end)
        assert_static_equilibrium(arm, result, k)
        # The force residual of the FMU's own pose is small beside the actuator force A p (140 N): the
        # last 1e-8 m of the approach to rest sit on the ~5e5 N/m stiffness at l = 0.
        p_limited = analysis.columns(result, "p_limited[{}]", 9)[k]
        residual = statics.residual(arm, analysis.columns(result, "q[{}]", 9)[k], p=p_limited)
        assert np.abs(residual).max() < 0.05
    # The first stretch ends with the base still rocking: its pose is within 0.1 mm of q*.
    assert_static_equilibrium(arm, result, row_at(result, 3.2), q_tol=1e-4, tip_tol=1e-3)
    assert [seg["distance_to_equilibrium_q"] < 1e-6 for seg in summary["segments"]] == [False, True, True]


# Seconds each step is held in the `held` runs: enough for the slowest bending decay (~0.4 1/s after the
# first planar step, ~0.9 1/s after the first spatial_three_sections step) to bring |G + K q - tau| under
# 1e-4 N; measured at 2e-5 N or less.
HOLDS = {"planar_bending": 25.0, "spatial_two_sections": 10.0, "spatial_three_sections": 20.0}


@pytest.mark.parametrize("name", sorted(HOLDS))
def test_each_step_held_to_rest_ends_in_static_equilibrium(name, fmus, arms):
    """The paper's steps, each held HOLDS[name] s (definitions.held): at the end of every step the FMU's
    pose is a static equilibrium, G(q) + K(q) q = tau within 1e-4 N (Eq. 58 with dq = ddq = 0), at rest."""
    scenario = definitions.held(definitions.load_scenario(name), HOLDS[name])
    result = runner.run_fmu(scenario, fmus[3], progress=False)
    arm, _ = arms[name]
    inputs = runner.input_table(scenario, input_names(3))
    segments = analysis.analyse(scenario, result, inputs, arm)["segments"]
    assert len(segments) == len(definitions.load_scenario(name).event_times())
    for seg in segments:  # max |G + K q - tau| of the FMU's pose at the end of the step (analysis)
        assert seg["equilibrium_residual_at_end"] < 1e-4, seg
        assert seg["max_abs_dq_at_end"] < 1e-6 and seg["distance_to_equilibrium_tips"] < 1e-6, seg
        assert seg["settling_time"] is not None and seg["settling_time"] < HOLDS[name] / 2, seg


def test_planar_bending_agrees_with_its_reference(planar):
    _, result, _, _ = planar
    assert_matches_reference(result, "planar_bending")


def test_the_band_check_catches_a_different_result(planar):
    _, result, _, _ = planar
    shifted = result.copy()
    # The band is 10 % of the signal's range wide (tip[3].x spans 0.5 m: 5 cm) and 20 of 1000 band samples
    # long: 15 cm off is outside it.
    shifted["tip[3].x"] = shifted["tip[3].x"] + 0.15
    checks = {c.variable: c for c in crosscheck.compare(shifted, reference("planar_bending"))}
    assert not checks["tip[3].x"].passed and checks["tip[3].x"].outside > 0
    assert checks["tip[3].z"].passed


# ----------------------------------------------------------------------------- spatial (Sec. 5.5, 5.6)

def test_spatial_two_sections_bends_in_the_plane_of_l23_then_leaves_it(short_run, arms):
    result = short_run("spatial_two_sections")
    arm, _ = arms["spatial_two_sections"]
    assert_matches_reference(result, "spatial_two_sections", SHORT["spatial_two_sections"])
    k = row_at(result, 3.3)
    tips = analysis.tips_of(result, 3)
    # Actuator 3 of section 2 sits at pi/3 + 4 pi/3 = 300 degrees in {O}; extending it bends section 2
    # towards 120 degrees, and the straight sections keep that plane: every tip at azimuth 120 degrees.
    azimuth = np.degrees(np.arctan2(tips[k, :, 1], tips[k, :, 0]))
    assert np.allclose(azimuth, 120.0, atol=1e-3)
    assert_static_equilibrium(arm, result, k)
    # The unactuated base section bends only passively: visibly during the transients, back to straight.
    q = analysis.columns(result, "q[{}]", 9)
    assert 0.005 < np.abs(q[: k + 1, :3]).max() < 0.02 and np.abs(q[k, :3]).max() < 1e-4
    # After the l33 step (actuator 3 of section 3 at 2 pi/3 + 4 pi/3 = 0 degrees) the tip leaves that plane.
    end = np.degrees(np.arctan2(tips[-1, 2, 1], tips[-1, 2, 0]))
    assert abs(end - 120.0) > 30.0


def test_spatial_three_sections_settles_in_equilibrium_after_each_step(short_run, arms):
    result = short_run("spatial_three_sections")
    arm, _ = arms["spatial_three_sections"]
    assert_matches_reference(result, "spatial_three_sections", SHORT["spatial_three_sections"])
    assert_static_equilibrium(arm, result, row_at(result, 5.05))
    tips = analysis.tips_of(result, 3)
    assert np.abs(tips[row_at(result, 5.05), 1:, 1]).min() > 0.01  # out of plane: y of tips 2, 3 non-zero


# ----------------------------------------------------------------------------------- Sec. 4.4

def test_random_forces_bend_the_arm_in_every_direction(short_run):
    result = short_run("random_forces")
    tips = analysis.tips_of(result, 3)
    horizontal = np.linalg.norm(tips[:, 2, :2], axis=1)
    assert horizontal[0] < 1e-12 and horizontal.max() > 0.2  # from the straight pose to large bends
    azimuth = np.arctan2(tips[:, 2, 1], tips[:, 2, 0])[horizontal > 0.05]
    assert set((np.floor(azimuth / (math.pi / 2)) % 4).astype(int)) == {0, 1, 2, 3}  # all four quadrants


def test_random_forces_check_from_the_data_files(fmus):
    checks = crosscheck.check_scenario("random_forces", fmu=fmus[3], stop_time=SHORT["random_forces"], progress=False)
    assert checks[0].variable == "(inputs)" and checks[0].passed  # the seeded definition gives _in.csv
    assert len(checks) == 1 + len(definitions.load_scenario("random_forces").reference)
    assert all(c.passed for c in checks), [(c.variable, c.outside, c.note) for c in checks if not c.passed]


def test_ten_section_arm_only_loses_energy(short_run, arms):
    result = short_run("ten_sections")
    arm, params = arms["ten_sections"]
    assert_matches_reference(result, "ten_sections", SHORT["ten_sections"])
    t = result["time"]
    q, dq = analysis.columns(result, "q[{}]", 30), analysis.columns(result, "dq[{}]", 30)
    assert np.array_equal(q[0], [definitions.load_scenario("ten_sections").start_values[f"q0[{k + 1}]"]
                                 for k in range(30)])
    energy = np.array([arm.kinetic_energy(q[k], dq[k]) + arm.gravity_energy(q[k]) + arm.elastic_energy(q[k])
                       for k in range(t.size)])
    # Passive and damped: E never rises (beyond the solver's tolerance) ...
    assert np.diff(energy).max() < 1e-4 * abs(energy[0])
    # ... and falls by the energy the dampers take, int dq^T D dq dt (trapezoid on the 300 Hz samples),
    # from 0.2 s on: before, the start pose relaxes through stiff modes faster than the samples.
    power = (params.per_actuator("D") * dq**2).sum(axis=1)
    late = t >= 0.2 - 1e-9
    dissipated = np.trapezoid(power[late], t[late])
    assert energy[late][0] - energy[-1] == pytest.approx(dissipated, rel=0.02)
    assert energy[0] - energy[-1] > 20.0  # J: it falls over from the upright start


def linearized_decay_rate(arm, q_star: np.ndarray) -> tuple[float, float]:
    """(sigma, omega) of the slowest mode of Eq. 58 linearized at the rest pose q* (dq = 0): the
    eigenvalue -sigma +- i omega of [[0, I], [d ddq/dq, d ddq/d dq]] with the largest real part (the
    library's state_jacobian, every term included; tested against finite differences in test_eq58_terms)."""
    n = arm.n_dof
    J_q, J_dq = arm.state_jacobian(q_star, np.zeros(n), arm.gravity_force(q_star) + arm.elastic_force(q_star))
    eigenvalues = np.linalg.eigvals(np.block([[np.zeros((n, n)), np.eye(n)], [J_q, J_dq]]))
    slowest = eigenvalues[np.argmax(eigenvalues.real)]
    return -slowest.real, abs(slowest.imag)


@pytest.fixture(scope="module")
def ten_sections_at_rest(request, tmp_path_factory):
    """The fmpy result of ten_sections over REST_HORIZON s: run in the background since the suite started
    (conftest.py), or, in a worker of a parallel run, started now (the other worker keeps the second core
    busy)."""
    job = request.config.stash.get(ten_sections_rest.JOB, None)
    if job is None:
        job = ten_sections_rest.Job(tmp_path_factory.mktemp("ten_sections_rest"))
    try:
        return job.result(timeout=3600.0)
    finally:
        job.stop()


def test_ten_section_arm_comes_to_rest(ten_sections_at_rest, arms):
    result = ten_sections_at_rest
    arm, _ = arms["ten_sections"]
    scenario = definitions.load_scenario("ten_sections")
    t = result["time"]
    assert t[-1] == pytest.approx(ten_sections_rest.REST_HORIZON)
    inputs = runner.input_table(scenario, input_names(10), ten_sections_rest.REST_HORIZON)
    (segment,) = analysis.analyse(scenario, result, inputs, arm)["segments"]
    # It settles: from ~195 s on every tip stays within 2 % of its travel (~33 mm) of the rest pose q*.
    assert segment["settling_time"] is not None and segment["settling_time"] < t[-1] - 20.0, segment
    q, dq = analysis.columns(result, "q[{}]", 30), analysis.columns(result, "dq[{}]", 30)
    rest = statics.equilibrium(arm, q0=q[-1])
    assert rest.converged
    q_star = rest.q
    energy = np.array([arm.kinetic_energy(q[k], dq[k]) + arm.gravity_energy(q[k]) + arm.elastic_energy(q[k])
                       for k in range(t.size)]) - arm.gravity_energy(q_star) - arm.elastic_energy(q_star)
    assert energy.min() > -1e-9 and np.diff(energy).max() < 1e-6  # above the rest energy, never rising
    # From 100 s on it is a small swing about q*: the energy above rest decays at twice the slowest
    # decay rate of the linearized Eq. 58 at q* (~0.0134 1/s: D q_dot at r = 12.5 mm damps the 1.3 kg,
    # 1.6 m arm's 1.9 s swing only weakly), and it has fallen by more than 40 times by the end.
    sigma, omega = linearized_decay_rate(arm, q_star)
    assert 0.005 < sigma < 0.05 and 2.5 < omega < 4.0
    late = t >= 100.0 - 1e-9
    rate = np.polyfit(t[late], np.log(energy[late]), 1)[0]
    assert -rate == pytest.approx(2.0 * sigma, rel=0.05), (rate, sigma)
    assert energy[-1] < energy[row_at(result, 10.0)] / 40.0
    assert np.abs(dq[-1]).max() < 1e-3


# ----------------------------------------------------------------------------------- boundaries

def test_a_refused_parameter_is_reported_not_truncated(fmus):
    """The FMU refuses the parameter when initialization ends (fmi2Error there, as FMI 2.0 asks): the run
    fails with the FMU's message naming it, rather than returning a truncated result."""
    s = definitions.load_scenario("planar_bending")
    with pytest.raises(runner.FMUSimulationError, match=r"section\[1\]\.m") as info:
        runner.run_fmu(s, fmus[3], stop_time=0.2, start_values={"section[1].m": -1.0}, progress=False)
    assert "fmi2ExitInitializationMode failed with status 3" in str(info.value) and info.value.messages


def test_a_scenario_needs_an_fmu_of_its_arm(fmus):
    with pytest.raises(ValueError, match="models 3 sections; scenario 'ten_sections' needs 10"):
        runner.run_fmu(definitions.load_scenario("ten_sections"), fmus[3], stop_time=0.1, progress=False)


def test_scenario_file_runs_as_a_script(fmus, tmp_path):
    script = definitions.SCENARIO_DIR / "spatial_two_sections.py"
    run = subprocess.run([sys.executable, str(script), "--fmu", str(fmus[3]), "--results", str(tmp_path),
                          "--stop-time", "0.5"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    folder = tmp_path / "spatial_two_sections"
    for name in ("spatial_two_sections.csv", "spatial_two_sections_tips.png", "spatial_two_sections_arm.png"):
        assert (folder / name).stat().st_size > 1000 and str(folder / name) in run.stdout
    assert runner.read_csv(folder / "spatial_two_sections.csv")["time"][-1] == pytest.approx(0.5)


def test_an_fmu_is_stale_after_its_c_sources_change_not_after_a_tool(tmp_path, monkeypatch):
    """The scenarios rebuild their FMU when a file it is built from is newer: the C it compiles (the
    kernel, the slave) as much as the Python; a developer tool's change does not count."""
    from continuum_arm.scenarios import runner

    for name, mtime in (("model/arm.py", 100.0), ("kernel/kernel.c", 300.0), ("kernel/kernel.h", 200.0),
                        ("tools/bench.py", 400.0), ("tools/bench_host.c", 500.0)):
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("", encoding="utf-8")
        os.utime(path, (mtime, mtime))
    monkeypatch.setattr(runner, "PACKAGE_DIR", tmp_path)
    assert runner._newest_source() == 300.0
