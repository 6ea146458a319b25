"""Control tools (`continuum_arm.control.design`): inverse statics against the nonlinear model reached from the
straight pose, the linear model against nonlinear simulations, and the workspace and reach commands.

Which model checks what: `pressures_for` is checked with the library's simulation (`simulate`, the FMU's
model, run here independently of the check inside `pressures_for`) for a section-1 and a section-3
target, and with the standalone FMU through `fmpy.simulate_fmu` for the latter;
`python -m continuum_arm.tools.reach_check` runs many random ones.
"""
from __future__ import annotations

import csv
import dataclasses

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import curve_fit

from continuum_arm import ArmParameters
from continuum_arm.control import design, workspace
from continuum_arm.model import statics
from continuum_arm.model.actuation import BAR, elastic_force, elastic_stiffness
from continuum_arm.cli import main
from continuum_arm.tools.reach_check import TOLERANCE, held_tips
from continuum_arm.simulation.integration import simulate

pytestmark = pytest.mark.usefixtures("local_workers")

# A pressure set the arm comes to rest under from straight within 4 s, on mixed branches of the law:
# q = [63.1 15.0 45.0 0.0 38.2 60.8 0.1 63.2 57.2] mm.
P_SAMPLE = np.array([6.22, 1.61, 3.57, 0.05, 2.36, 3.79, 0.95, 5.7, 3.42])
# Per section, the pressure set whose rest pose's tip is the target of `pressures_for` here (section 1:
# q = [63.3 41.6 62.9 4.9 63.3 63.4 63.4 63.4 63.3] mm, at rest in 4 s).
TARGET_SETS = {1: np.array([8.05, 3.8, 5.31, 0.22, 6.06, 8.27, 7.44, 7.97, 5.94]), 3: P_SAMPLE}
# (section, pressure set) of targets of `python -m continuum_arm.tools.reach_check` that the search within the
# windows alone missed by 0.21 m and 33 mm: rest poses with actuators on their upper branches below the
# upper window's 2.76 bar (actuator 2 at 2.0 bar; actuators 2-5 and 9 at 0.31-2.6 bar).
FORMERLY_MISSED = [(1, np.array([1.149, 2.003, 5.058, 3.49, 7.125, 5.446, 7.751, 6.591, 5.416])),
                   (2, np.array([5.396, 2.343, 2.379, 2.595, 0.879, 6.669, 5.856, 5.459, 0.306]))]


@pytest.fixture(scope="module")
def sample_rest(prototype_arm):
    return design.rest_from_straight(prototype_arm, P_SAMPLE)


@pytest.fixture(scope="module")
def model(prototype_arm, sample_rest):
    return design.linearize(prototype_arm, sample_rest.q, p=P_SAMPLE)


@pytest.fixture(scope="module")
def targets(prototype_arm):
    """{section: the tip of that section at rest from straight under TARGET_SETS[section]}."""
    return {s: design.rest_from_straight(prototype_arm, p).tips[s - 1] for s, p in TARGET_SETS.items()}


@pytest.fixture(scope="module")
def reached(prototype_arm, targets):
    """{section: pressures_for's outcome for that section's target}."""
    return {s: design.pressures_for(prototype_arm, {s: x}) for s, x in targets.items()}


# ----------------------------------------------------------------------------------- inverse statics

def test_branches_stop_short_of_the_fold_and_carry_its_pressure_windows(prototype_arm):
    """Two branches per actuator: the lower ends where K l is BELOW_FOLD short of the fold's ~70 N peak
    and holds pressures below that peak's pressure by BELOW_FOLD, the upper holds pressures above it by
    ABOVE_FOLD and starts where d(K l)/dl is back to BRANCH_STIFFNESS Kmin (Sec. 4.3)."""
    Kmin, Kmax, mu, lmin, lmax = prototype_arm.stiffness_law
    area = prototype_arm.params.per_actuator("area") * BAR
    for k, intervals in enumerate(design.branch_windows(prototype_arm, 9.0)):
        assert len(intervals) == 2
        (lo1, hi1, p_lo1, p_hi1), (lo2, hi2, p_lo2, p_hi2) = intervals
        law = (Kmin[k], Kmax, mu, lmin[k], lmax[k])
        l = np.linspace(0.0, 2e-3, 20001)
        peak = elastic_force(l, *law).max()
        assert 69.0 < peak < 72.0
        # to the grid's resolution: 3.4 um, 1.7 N where the law is stiffest (5e5 N/m)
        assert elastic_force(hi1, *law) <= peak / 1.5 < elastic_force(hi1 + 4e-6, *law)
        assert (p_lo1, p_hi1) == (0.0, pytest.approx(peak / 1.5 / area[k], rel=1e-4))   # the peak on its grid
        assert (p_lo2, p_hi2) == (pytest.approx(peak * 1.1 / area[k], rel=1e-4), 9.0)
        assert elastic_stiffness(lo2, *law) == pytest.approx(0.5 * Kmin[k], rel=0.02)
        assert 1e-3 < lo2 < 3e-3 and hi2 < lmax[k]
        assert elastic_force(hi2, *law) <= area[k] * 9.0
        assert lo1 == pytest.approx(-1e-5)


def test_seeds_are_pressures_held_by_the_elastic_law(prototype_arm):
    """Each start's actuator force K(q_k) q_k / A BAR lies in the window of the branch holding q_k."""
    branches = design.branch_windows(prototype_arm, 9.0)
    problem = design._Problem(prototype_arm, {3: np.array([0.1, 0.0, 0.4])}, 9.0)
    starts = design._seeds(prototype_arm, problem, branches, np.random.default_rng(3), 9)
    assert len(starts) == design.STARTS
    area = prototype_arm.params.per_actuator("area") * BAR
    for q in starts:
        held = np.array(design.branch_of(q, branches))
        assert np.all((held[:, 0] <= q) & (q <= held[:, 1]))
        p = prototype_arm.elastic_force(q) / area
        assert np.all((p >= held[:, 2] - 1e-3) & (p <= held[:, 3] + 1e-3))


def test_tracking_brings_the_tip_to_a_nearby_target_on_the_same_branches(prototype_arm, sample_rest):
    """From the sample's rest pose, a target ~9 mm away (the tip of a nearby rest pose on the same
    branches): the pressures `_track` returns hold the arm there within TIP_TOL (Newton from q, an
    independent equilibrium), and no actuator left its branch."""
    branches = design.branch_windows(prototype_arm, 9.0)
    dp = np.array([0.0, 0.0, 0.0, 0.0, 0.1, -0.1, 0.0, 0.1, 0.0])
    near = statics.equilibrium(prototype_arm, p=P_SAMPLE + dp, q0=sample_rest.q)
    target = prototype_arm.tip_positions(near.q)[2]
    assert 5e-3 < np.linalg.norm(target - sample_rest.tips[2]) < 2e-2
    problem = design._Problem(prototype_arm, {3: target}, 9.0)
    result = design._track(prototype_arm, problem, P_SAMPLE, sample_rest.q, {3: target}, branches)
    rest = statics.equilibrium(prototype_arm, p=result.p, q0=sample_rest.q)
    assert np.linalg.norm(prototype_arm.tip_positions(rest.q)[2] - target) <= design.TIP_TOL
    assert design.branch_of(rest.q, branches) == design.branch_of(sample_rest.q, branches)


def test_pressures_along_a_circle_hold_the_tip_on_each_point(prototype_arm, sample_rest):
    """A 10 mm circle of 12 points through the sample's tip 3, from the sample's rest pose: each point's
    pressures hold the tip on it within 1 um (an independent Newton solve from the last point's pose;
    the correction stops at its damping's limit, ~1e-7 m),
    on the start's branches and within their pressure windows or no farther out than at the start
    (actuator 3 reaches its upper window's 2.76 bar edge at the 9th point, and the others take over)."""
    branches = design.branch_windows(prototype_arm, 9.0)
    angle = np.linspace(0.0, 2 * np.pi, 13)[:-1]
    centre = sample_rest.tips[2] - [0.005, 0.0, 0.0]
    points = centre + 0.005 * np.c_[np.cos(angle), np.sin(angle), np.zeros(12)]
    table = design.pressures_along(prototype_arm, 3, points, start=(P_SAMPLE, sample_rest.q))
    assert table.p.shape == (12, 9) and np.all(table.distance <= 1e-6)
    held = np.array(design.branch_of(sample_rest.q, branches))
    lo, hi = np.minimum(held[:, 2], P_SAMPLE), np.maximum(held[:, 3], P_SAMPLE)   # actuator 2 starts below
    assert np.all((table.p >= lo - 1e-9) & (table.p <= hi + 1e-9))
    assert np.isclose(table.p[8:, 2], held[2, 2], rtol=0, atol=0.1).any()
    q = sample_rest.q
    for p, x in zip(table.p, points):
        q = statics.equilibrium(prototype_arm, p=p, q0=q).q
        assert np.linalg.norm(prototype_arm.tip_positions(q)[2] - x) <= 1e-6
        assert design.branch_of(q, branches) == design.branch_of(sample_rest.q, branches)


def test_pressures_along_refuses_bad_points(prototype_arm):
    with pytest.raises(ValueError, match=r"points: shape \(3,\)"):
        design.pressures_along(prototype_arm, 3, [0.0, 0.0, 0.4])
    with pytest.raises(ValueError, match="section 4"):
        design.pressures_along(prototype_arm, 4, [[0.0, 0.0, 0.4]])


@pytest.mark.parametrize("targets, problem", [
    ({}, "non-empty dict"), ({0: (0, 0, 0.4)}, "section 0"), ({4: (0, 0, 0.4)}, "section 4"),
    ({3: (0, np.nan, 0.4)}, "targets[3]"), ({3: (0, 0.4)}, "targets[3]"), ([(0, 0, 0.4)], "non-empty dict")])
def test_pressures_for_refuses_bad_targets(prototype_arm, targets, problem):
    with pytest.raises(ValueError, match=problem.replace("[", r"\[").replace("]", r"\]")):
        design.pressures_for(prototype_arm, targets)


def test_pressures_for_refuses_a_bad_p_max(prototype_arm):
    with pytest.raises(ValueError, match="p_max = -1.0"):
        design.pressures_for(prototype_arm, {3: (0, 0, 0.4)}, p_max=-1.0)


@pytest.mark.parametrize("section", sorted(TARGET_SETS))
def test_the_arm_held_at_the_pressures_rests_on_the_target(prototype_arm, targets, reached, section):
    """The tip of a pressure set's rest pose as the target: the library's simulation held at the returned
    pressures from straight (independent of the check inside `pressures_for`) comes to rest within 0.1 mm
    of it, with no more total pressure than the sampled set; q is at rest under p."""
    assert_rests_on_target(prototype_arm, section, targets[section], reached[section], TARGET_SETS[section])


@pytest.mark.parametrize("section, sampled", FORMERLY_MISSED, ids=["section1", "section2"])
def test_targets_reached_only_over_a_fold_at_low_pressure_are_found(prototype_arm, section, sampled):
    """Targets whose sampled rest pose holds actuators on their upper branches below the upper window:
    found (on whichever branches) and held within 0.1 mm from straight, with no more total pressure."""
    target = design.rest_from_straight(prototype_arm, sampled).tips[section - 1]
    result = design.pressures_for(prototype_arm, {section: target})
    assert_rests_on_target(prototype_arm, section, target, result, sampled)


def assert_rests_on_target(arm, section, target, result, sampled):
    """`result` reaches `target` with tip `section` within the solver's tolerance, its pressures in
    [0, 9] bar and no more in total than the sampled set's, q at rest under p, and the library's
    simulation held at p from straight comes to rest within TOLERANCE of the target."""
    assert result.reachable and result.distance[section] <= design.TIP_TOL
    assert np.all((result.p >= 0.0) & (result.p <= 9.0))
    assert result.p.sum() <= sampled.sum()
    assert np.abs(statics.residual(arm, result.q, p=result.p)).max() < 1e-6
    assert np.linalg.norm(held_tips(arm, result.p)[section - 1] - target) <= TOLERANCE


def test_an_unreachable_target_gets_the_nearest_point(prototype_arm):
    """A point 1 m above the base: no exception, `reachable` False, the distance reported is that of the
    tip returned, and the tip is the fully extended arm's (3 x (0.15 + 0.008) m straight, 3 x 0.0634 m of
    extension within p_max)."""
    target = np.array([0.0, 0.0, 1.0])
    result = design.pressures_for(prototype_arm, {3: target})
    assert not result.reachable
    assert result.distance[3] == pytest.approx(np.linalg.norm(result.tips[2] - target), abs=1e-12)
    assert result.distance[3] == pytest.approx(1.0 - 0.474 - 3 * 0.0634, abs=2e-3)
    assert np.all((result.p >= 0.0) & (result.p <= 9.0))


def test_a_target_beyond_the_extended_arm_is_known_out_of_reach(prototype_arm):
    """Section i's tip reaches no farther from the base than i x (0.158 m + lmax 0.065 m), the straight
    arm fully extended; beyond that by BEYOND_SLACK the second search is skipped."""
    for i, longest in ((1, 0.223), (3, 0.669)):
        direction = np.array([0.6, 0.0, -0.8])
        assert design._beyond_length(prototype_arm, {i: (longest + 1.1e-3) * direction})
        assert not design._beyond_length(prototype_arm, {i: (longest + 0.9e-3) * direction})


def test_the_fmu_held_at_the_pressures_rests_on_the_target(targets, reached, standalone_fmu):
    """The standalone FMU, the pressures held by fmpy from its default start (straight, limiter at 0)."""
    fmpy = pytest.importorskip("fmpy")
    names = [f"p[{k + 1}]" for k in range(9)]
    p = reached[3].p
    signal = np.array([(t, *p) for t in (0.0, 40.0)], dtype=[("time", float)] + [(n, float) for n in names])
    out = fmpy.simulate_fmu(str(standalone_fmu), stop_time=40.0, output_interval=0.5, input=signal,
                            start_values={"rtol": 1e-8, "atol": 1e-11}, output=["tip[3].x", "tip[3].y", "tip[3].z"])
    tip = np.array([out[f"tip[3].{a}"][-1] for a in "xyz"])
    assert np.linalg.norm(tip - targets[3]) <= TOLERANCE


# --------------------------------------------------------------------------------------- linear model

def test_linearize_refuses_a_pose_not_at_rest(prototype_arm):
    with pytest.raises(ValueError, match=r"not at rest.*q\[9\]"):
        design.linearize(prototype_arm, np.zeros(9), p=np.r_[np.zeros(8), 3.0])
    with pytest.raises(ValueError, match="inputs = 'x'"):
        design.linearize(prototype_arm, np.zeros(9), inputs="x")


def test_the_linear_model_has_the_structure_of_eq_58(prototype_arm, sample_rest, model):
    """Pressure inputs are force inputs through A BAR; the outputs are the tip Jacobians; the modes are
    stable and their damping ratios within (0, 1]."""
    by_tau = design.linearize(prototype_arm, sample_rest.q, p=P_SAMPLE, inputs="tau")
    area = prototype_arm.params.per_actuator("area")
    assert np.allclose(model.B, by_tau.B * area * BAR, rtol=1e-12, atol=0)
    assert np.array_equal(model.C[6:9, :9], prototype_arm.tip_jacobian(sample_rest.q, 2))
    lam, f, zeta = model.modes()
    assert np.all(lam.real < 0) and np.all(np.diff(f) >= 0)
    assert np.all((zeta > 0) & (zeta <= 1.0 + 1e-12))


def test_the_free_oscillation_has_the_modal_frequency(prototype_arm, sample_rest, model):
    """The slowest oscillatory mode excited alone (x0 along the real part of its eigenvector, 20 um):
    the nonlinear simulation's tip oscillation, fitted with a damped cosine, has the model's natural
    frequency and decay rate within 1 %."""
    w, V = np.linalg.eig(model.A)
    k = np.argmin(np.where(w.imag > 0, np.abs(w), np.inf))
    x0 = np.real(V[:, k]) / np.abs(np.real(V[:9, k])).max() * 2e-5
    t = np.linspace(0.0, 8 * 2 * np.pi / w[k].imag, 1601)
    tau = prototype_arm.params.per_actuator("area") * P_SAMPLE * BAR   # held as forces: no limiter
    run = simulate(prototype_arm, t, sample_rest.q + x0[:9], x0[9:], tau=np.broadcast_to(tau, (t.size, 9)),
                   rtol=1e-10, atol=1e-14)
    c = np.argmax(np.abs(model.C[:, :9] @ x0[:9]))
    y = run.tips.reshape(t.size, -1)[:, c] - sample_rest.tips.ravel()[c]
    (a, sigma, omega, phase), _ = curve_fit(lambda t, a, s, om, ph: a * np.exp(s * t) * np.cos(om * t + ph), t, y,
                                            p0=[y[0], w[k].real, w[k].imag, 0.0])
    lam, f, _ = model.modes()
    assert np.isclose(f, abs(w[k]) / (2 * np.pi), rtol=1e-9, atol=0).any()   # a mode modes() reports
    assert np.hypot(sigma, omega) == pytest.approx(abs(w[k]), rel=0.01)
    assert omega == pytest.approx(w[k].imag, rel=0.01)
    assert sigma == pytest.approx(w[k].real, rel=0.01)


def test_a_small_step_follows_the_linear_model(prototype_arm, sample_rest, model):
    """A 0.002 bar step on actuator 3 (held as a force): the nonlinear tips stay within 1 % of the step's
    amplitude of the linear model's step response, y(t) = C A^-1 (e^{At} - I) B u."""
    du = np.zeros(9)
    du[2] = 0.002
    area = prototype_arm.params.per_actuator("area")
    t = np.linspace(0.0, 3.0, 301)
    tau = area * (P_SAMPLE + du) * BAR
    run = simulate(prototype_arm, t, sample_rest.q, np.zeros(9), tau=np.broadcast_to(tau, (t.size, 9)),
                   rtol=1e-10, atol=1e-14)
    Bu = model.B @ du
    linear = np.array([model.C @ np.linalg.solve(model.A, (expm(model.A * s) - np.eye(18)) @ Bu) for s in t])
    actual = run.tips.reshape(t.size, -1) - sample_rest.tips.ravel()
    amplitude = np.linalg.norm(model.C @ np.linalg.solve(model.A, -Bu))
    assert amplitude > 1e-4
    assert np.abs(actual - linear).max() <= 0.01 * amplitude


# ------------------------------------------------------------------------------------ the commands

def test_workspace_samples_are_rest_poses_reached_from_straight(prototype_arm, tmp_path):
    """Each sample's tips are those `rest_from_straight` gives for its pressures; CSV and figure written."""
    cloud = workspace.sample_workspace(ArmParameters.prototype(), samples=2, seed=4, progress=False)
    assert cloud["tips"].shape == (2, 3, 3) and cloud["settled"].all()
    assert np.all((cloud["p"] >= 0) & (cloud["p"] <= 9.0))
    direct = design.rest_from_straight(prototype_arm, cloud["p"][1], rtol=workspace.WORKSPACE_RTOL,
                                        atol=workspace.WORKSPACE_ATOL)
    assert np.array_equal(cloud["tips"][1], direct.tips)
    with open(workspace.write_csv(cloud, tmp_path / "w.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 and float(rows[1]["tip[3].z"]) == cloud["tips"][1, 2, 2]
    assert float(rows[0]["p[9]"]) == cloud["p"][0, 8]
    png = workspace.plot_workspace(cloud, tmp_path / "w.png")
    assert png.stat().st_size > 20_000


def test_workspace_command_refuses_a_section_beyond_the_arm(tmp_path, capsys):
    assert main(["workspace", "--sections", "4", "-o", str(tmp_path)]) == 2
    assert "--sections 4: expected section numbers in 1..3" in capsys.readouterr().err


@pytest.mark.parametrize("reachable, status, word", [(True, 0, "reached"), (False, 1, "missed")])
def test_reach_command_prints_the_pressures_and_pose(targets, reached, monkeypatch, capsys, reachable, status, word):
    """The command passes its target to `pressures_for` (the outcome for the section-1 target stands in
    for it) and prints its pressures, pose and distance; exit 1, saying so, when the target is missed."""
    calls = []
    outcome = dataclasses.replace(reached[1], reachable=reachable, distance={1: 2.5e-3})

    def fake(arm, asked, p_max=None):
        calls.append((asked, p_max))
        return outcome
    monkeypatch.setattr(design, "pressures_for", fake)
    x, y, z = (repr(float(c)) for c in targets[1])
    assert main(["reach", x, y, z, "--section", "1"]) == status
    (asked, p_max), = calls
    assert np.array_equal(asked[1], targets[1]) and p_max is None
    out = capsys.readouterr().out
    p = np.array(out.split("p (bar):")[1].splitlines()[0].split(), dtype=float)
    assert np.allclose(p, outcome.p, rtol=0, atol=5e-5)
    q = np.array(out.split("q (m):")[1].splitlines()[0].split(), dtype=float)
    assert np.allclose(q, outcome.q, rtol=0, atol=5e-7)
    assert f"target of tip[1] {word}: 2.5000 mm from its tip" in out
