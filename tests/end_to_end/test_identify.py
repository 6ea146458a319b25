"""Identification of arm parameters from step responses (continuum_arm.identification.identify, stepdata, tunable).

The proof runs on data the fit did not see: step responses of a hidden arm (`identify_demo.truth`: K_min,
D and A moved 7-40 % from the prototype's in every section) simulated at tight tolerances with 1 mm
Gaussian camera noise, fitted from the prototype's values. Each fitted parameter must come back within
5 % of the truth and inside its reported 95 % interval. The non-identifiable cases: the rest poses after
a single step size (only A/K_min is seen, the flagged correlation), and the area of an actuator that is
never pressurised (no effect at all: a rank-deficient Jacobian). Bad data files and names are refused
with messages that name them.
"""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from continuum_arm import cli
from continuum_arm.tools import identify_demo
from continuum_arm.identification import fit_verdict, tunable
from continuum_arm.model.arm import ContinuumArm
from continuum_arm.identification.identify import identify, report_paths
from continuum_arm.model.parameters import ArmParameters, ParameterError
from continuum_arm.simulation.integration import simulate
from continuum_arm.identification.stepdata import StepDataError, read_step_data, write_step_data

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
TRUTH_TOLERANCE = 0.05  # the target: every estimate within 5 % of the truth


pytestmark = pytest.mark.usefixtures("local_workers")   # conftest: stops this module's local workers


TEST_STEPS = ((0.1, 3.5), (1.0, 4.5))  # (s, bar): the demo's two step sizes, recorded 2 s instead of 3 s
TEST_DURATION = 2.0                    # s


@pytest.fixture(scope="module")
def hidden_steps(tmp_path_factory):
    """One recording per section (actuators 1, 5, 9 stepped to 3.5 then 4.5 bar) of the hidden arm."""
    folder = tmp_path_factory.mktemp("steps")
    hidden = identify_demo.truth()
    return hidden, [identify_demo.step_experiment(hidden, k, folder / f"step_p{k}.csv", steps=TEST_STEPS,
                                                  duration=TEST_DURATION, seed=k)
                    for k in (1, 5, 9)]


@pytest.fixture(scope="module")
def single_step(tmp_path_factory):
    """A short single-step recording of actuator 1 of an arm that differs from the prototype in section 1."""
    hidden = tunable.with_values(ArmParameters.prototype(), {"section[1].Kmin": 2600.0, "A[1]": 2.6e-4})
    path = tmp_path_factory.mktemp("single") / "step_p1.csv"
    return hidden, identify_demo.step_experiment(hidden, 1, path, steps=((0.1, 4.0),), duration=1.5, seed=3)


def test_recovers_hidden_parameters_within_their_intervals(hidden_steps):
    hidden, paths = hidden_steps
    data = [read_step_data(p) for p in paths]
    result = identify(data, "Kmin,D,A[1],A[5],A[9]", progress=False)
    assert result.names == ["section[1].Kmin", "section[2].Kmin", "section[3].Kmin", "section[1].D", "section[2].D",
                            "section[3].D", "A[1]", "A[5]", "A[9]"]
    assert result.identifiable, result.problems
    for name, estimate, (low, high), start in zip(result.names, result.estimate, result.interval, result.start):
        true = tunable.get(hidden, name)
        assert abs(start / true - 1.0) > 0.06, f"{name}: the start must be away from the truth"
        assert abs(estimate / true - 1.0) < TRUTH_TOLERANCE, (name, estimate, true)
        assert low <= true <= high, (name, low, true, high)
    # the residuals are the camera noise: RMS about 1 mm (1647 samples: +-3.5 % at 2 sigma), s^2 about 1
    assert 0.95e-3 < result.rms_after["all"] < 1.05e-3
    assert result.rms_before["all"] > 10e-3
    assert 0.9 < result.residual_variance < 1.1
    assert result.n_simulations >= len(data) * (1 + len(result.names))  # at least one Jacobian
    assert result.params.sections[1].Kmin == pytest.approx(result.estimate[1])
    assert result.correlation.shape == (9, 9) and np.allclose(result.correlation, result.correlation.T)


def test_hard_case_reaches_the_truth_where_the_whole_fit_is_refused(tmp_path):
    """`identify_hard.small_case`: three 1.5 s recordings of steps of 4.6-5.8 bar; when section 3 snaps
    to its length limit, actuator 1 of section 1 escapes the hump of its elastic force in the data but
    stays caught at the prototype's values. Fitted the whole way from there, the optimizer stops in the
    wrong valley (s^2 = 80 after 612 simulations; stopped here after 200), and the verdict says so. The
    default fit (growing windows with jumps) needs a jump and reaches the truth: every K_min and D within
    5 % and inside its 95 % interval, identifiable."""
    from continuum_arm.tools import identify_hard

    case = identify_hard.small_case()
    _, whole = identify_hard.run_case(case, tmp_path, strategy="whole", max_workers=2, max_simulations=200)
    assert not whole.verdict.explains_data and whole.exit_code & fit_verdict.EXIT_NOT_EXPLAINED
    assert whole.residual_variance > 10.0 and identify_hard.check_case(case, whole)
    _, result = identify_hard.run_case(case, tmp_path, max_workers=2)
    assert identify_hard.check_case(case, result) == []
    assert result.identifiable and result.exit_code == 0
    assert sum(w["jumps"] for w in result.windows) >= 1
    assert [w["span_s"] for w in result.windows] == [0.5, 1.0, None]


def test_single_step_rest_poses_do_not_separate_area_and_stiffness(tmp_path):
    """At rest, K(q) q + G(q) = A p: after one step size only A/K_min is seen (gravity, known, barely
    separates them)."""
    hidden = tunable.with_values(ArmParameters.prototype(), {"section[1].Kmin": 2600.0, "A[1]": 2.6e-4})
    rest = identify_demo.step_experiment(hidden, 1, tmp_path / "rest.csv", steps=((0.1, 4.0),), duration=7.0,
                                         seed=3, record_from=6.0)  # the ringing has decayed to < 0.1 mm
    result = identify([read_step_data(rest)], "section[1].Kmin,A[1]", progress=False)
    assert not result.identifiable
    assert result.correlation[0, 1] > 0.99
    assert any("section[1].Kmin and A[1] are correlated" in p for p in result.problems)
    assert result.rms_after["all"] < 1.1e-3  # the fit matches the data, it just cannot tell the two apart


def test_single_step_transient_separates_area_and_stiffness(single_step):
    """The transient of the same single step does separate them: inertia and gravity are known."""
    hidden, path = single_step
    result = identify([read_step_data(path)], "section[1].Kmin,A[1]", progress=False)
    assert result.identifiable, result.problems
    for name, estimate in zip(result.names, result.estimate):
        assert estimate == pytest.approx(tunable.get(hidden, name), rel=TRUTH_TOLERANCE)


def test_area_of_an_unpressurised_actuator_is_flagged(single_step):
    _, path = single_step
    result = identify([read_step_data(path)], "section[1].Kmin,A[1],A[2]", progress=False)
    assert not result.identifiable
    assert any("rank deficient" in p for p in result.problems)
    assert np.isinf(result.std_error[2])  # A[2]: p[2] is 0 throughout, its column of J is 0
    assert result.estimate[2] == pytest.approx(tunable.get(ArmParameters.prototype(), "A[2]"))


def test_cli_identify_writes_parameters_that_build_takes(tmp_path, capsys):
    """One section, a short step: the command writes FITTED.json (an ArmParameters JSON), the report
    (.report.json with every field, .report.txt) and the figure; the exit code says identifiable."""
    base = ArmParameters.uniform(1)
    base_path = tmp_path / "base.json"
    base.save_json(base_path)
    hidden = tunable.with_values(base, {"section[1].Kmin": 2000.0, "section[1].D": 70.0})
    data = identify_demo.step_experiment(hidden, 2, tmp_path / "step.csv", steps=((0.1, 4.0),), duration=1.5)
    output = tmp_path / "out" / "FITTED.json"
    code = cli.main(["identify", str(data), "--fit", "Kmin,D", "--params", str(base_path), "-o", str(output),
                     "--workers", "2"])
    assert code == 0
    paths = report_paths(output)
    fitted = ArmParameters.load_json(output)
    assert fitted.sections[0].Kmin == pytest.approx(2000.0, rel=TRUTH_TOLERANCE)
    assert fitted.sections[0].D == pytest.approx(70.0, rel=TRUTH_TOLERANCE)
    assert dataclasses.replace(fitted.sections[0], Kmin=base.sections[0].Kmin, D=base.sections[0].D) \
        == base.sections[0]  # nothing else changed
    report = json.loads(paths["json"].read_text())
    assert [p["name"] for p in report["parameters"]] == ["section[1].Kmin", "section[1].D"]
    for key in ("correlation", "rms_tip_error_before_m", "rms_tip_error_after_m", "n_simulations",
                "wall_time_s", "identifiable"):
        assert key in report
    assert report["n_simulations"] > 0 and report["identifiable"] is True
    assert paths["figure"].read_bytes()[:8] == PNG_SIGNATURE
    printed = capsys.readouterr().out
    assert "section[1].Kmin" in printed and "RMS tip error" in printed and paths["text"].read_text() in printed


def test_cli_identify_exits_1_when_a_parameter_is_not_identifiable(tmp_path, capsys):
    base_path = tmp_path / "base.json"
    ArmParameters.uniform(1).save_json(base_path)
    data = identify_demo.step_experiment(ArmParameters.uniform(1), 2, tmp_path / "step.csv", steps=((0.1, 4.0),),
                                         duration=1.0)
    code = cli.main(["identify", str(data), "--fit", "Kmin,A[3]", "--params", str(base_path),
                     "-o", str(tmp_path / "FITTED.json")])
    assert code == 1  # A[3]: p[3] is 0 throughout
    assert "identifiable: NO" in capsys.readouterr().out
    assert json.loads(report_paths(tmp_path / "FITTED.json")["json"].read_text())["identifiable"] is False


@pytest.mark.parametrize("lacks", ["an unlisted tip force", "a payload"])
def test_data_of_an_arm_the_model_lacks_is_not_explained(tmp_path, capsys, lacks):
    """Recorded on the one-section arm with 1 N along x on its tip that the file does not list, or with a
    100 g payload (the section 0.1 kg heavier): K_min and D alone cannot explain the tips. The command
    says so, names the file, marks the standard errors and exits with the bit of that check (8)."""
    base = ArmParameters.uniform(1)
    base_path = tmp_path / "base.json"
    base.save_json(base_path)
    hidden = tunable.with_values(base, {"section[1].Kmin": 2000.0, "section[1].D": 70.0})
    force = None
    if lacks == "a payload":
        hidden = tunable.with_values(hidden, {"section[1].m": hidden.sections[0].m + 0.1})
    else:
        force = np.array([[1.0, 0.0, 0.0]])
    data = identify_demo.step_experiment(hidden, 2, tmp_path / "step.csv", steps=((0.1, 4.0),), duration=1.5,
                                         hidden_tip_forces=force)
    assert "tip[1].Fx" not in data.read_text().splitlines()[0]
    output = tmp_path / "FITTED.json"
    code = cli.main(["identify", str(data), "--fit", "Kmin,D", "--params", str(base_path), "-o", str(output),
                     "--workers", "2"])
    printed = capsys.readouterr().out
    assert code == fit_verdict.EXIT_NOT_EXPLAINED
    assert f"file {data}: RMS " in printed and "the model does not explain it" in printed
    header = next(line for line in printed.splitlines() if line.startswith("parameter"))
    assert header.endswith("95 % interval (NOT meaningful: see the verdict)")
    assert "identifiable: NO (the model does not explain the data)" in printed
    report = json.loads(report_paths(output)["json"].read_text())
    assert report["verdict"]["explains_data"] is False and report["verdict"]["converged"] is True
    assert report["verdict"]["standard_errors_meaningful"] is False and report["identifiable"] is False
    assert report["residual_variance"] > report["verdict"]["s2_bound"]


def test_a_spent_simulation_budget_is_not_converged(tmp_path, capsys):
    """A budget of 12 simulations: the fit stops where it is, the verdict says it did not converge after
    how many simulations and why, the standard errors are marked, and the exit status has bit 4."""
    base = ArmParameters.uniform(1)
    base_path = tmp_path / "base.json"
    base.save_json(base_path)
    hidden = tunable.with_values(base, {"section[1].Kmin": 2000.0, "section[1].D": 70.0})
    data = identify_demo.step_experiment(hidden, 2, tmp_path / "step.csv", steps=((0.1, 4.0),), duration=1.5)
    code = cli.main(["identify", str(data), "--fit", "Kmin,D", "--params", str(base_path), "--max-simulations", "12",
                     "-o", str(tmp_path / "FITTED.json"), "--workers", "2"])
    printed = capsys.readouterr().out
    assert code & fit_verdict.EXIT_NOT_CONVERGED
    assert "the simulation budget of 12 simulations is spent" in printed
    report = json.loads(report_paths(tmp_path / "FITTED.json")["json"].read_text())
    assert report["solver_status"] == -2 and report["verdict"]["converged"] is False
    assert report["verdict"]["standard_errors_meaningful"] is False
    assert report["n_simulations"] <= 12 + 3   # the budget, then the report's Jacobian at the estimate


def test_force_inputs_and_a_start_pose_reach_the_simulation(tmp_path):
    """A recording with tau[k] inputs, a force on the tip (N) and a q0 row, written here by hand: the fit
    recovers K_min, which it can only do if the forces and the start pose of the file are the ones it
    simulates."""
    base = ArmParameters.uniform(1)
    hidden = tunable.with_values(base, {"section[1].Kmin": 2100.0})
    t = np.arange(31) / 30.0  # 30 Hz for 1 s; t[6] is exactly 0.2
    tau = np.zeros((t.size, 3))
    tau[t >= 0.2, 1] = 120.0  # N on actuator 2 from 0.2 s
    q0 = np.array([0.01, 0.0, 0.005])
    tip_force = np.zeros((t.size, 1, 3))
    tip_force[:, 0, 1] = -2.0  # N along -y on the tip, from the start
    tips = simulate(ContinuumArm(hidden, progress=False), t, q0, np.zeros(3), tau=tau, tip_forces=tip_force).tips
    rows = ['"time","tau[2]","tip[1].Fy","tip[1].x","tip[1].y","tip[1].z","q0[1]","q0[2]","q0[3]"',
            f"0.0,0.0,-2.0,,,,{q0[0]},{q0[1]},{q0[2]}"]
    rows += [f"{float(tk)!r},{'' if tk != 0.2 else 120.0},,{float(x)!r},{float(y)!r},{float(z)!r},,,"
             for tk, (x, y, z) in zip(t, tips[:, 0])]
    rows.insert(2 + int(np.flatnonzero(t >= 0.2)[0]), "0.2,0.0,,,,,,,")  # the step: before, then after
    path = tmp_path / "forces.csv"
    path.write_text("\n".join(rows) + "\n")
    data = read_step_data(path)
    assert data.inputs(3)[0][:, 1].tolist() == tau[:, 1].tolist()
    assert np.array_equal(data.tip_forces(1), tip_force)
    result = identify([data], "Kmin", base=base, tip_sigma=1e-4, progress=False)
    assert result.estimate[0] == pytest.approx(2100.0, rel=1e-3)
    assert result.rms_after["all"] < 1e-5  # noise-free data: the fit reproduces them


# ------------------------------------------------------------------------------------------ bad input

def _write(tmp_path, text: str):
    path = tmp_path / "data.csv"
    path.write_text(text)
    return path


def test_step_data_holds_inputs_and_reads_steps_as_two_rows(tmp_path):
    path = _write(tmp_path, '"time","p[2]","tau[4]","tip[1].x","tip[2].z"\n'
                            "0,0,1.5,,\n"
                            "0.5,,,0.01,\n"
                            "1,0,,,\n"
                            "1,3,,0.02,0.3\n"
                            "2,,,0.03,\n")
    d = read_step_data(path)
    assert d.t.tolist() == [0.0, 0.5, 1.0, 2.0]
    tau, p = d.inputs(6)
    assert p[:, 1].tolist() == [0.0, 0.0, 3.0, 3.0]  # the step at 1 s: the value after applies from 1 s
    assert tau[:, 3].tolist() == [1.5, 1.5, 1.5, 1.5]  # empty cells hold
    assert np.count_nonzero(p) + np.count_nonzero(tau) == 2 + 4
    tips = d.measured_tips(2)
    assert tips[:, 0, 0].tolist()[1:] == [0.01, 0.02, 0.03] and np.isnan(tips[0, 0, 0])
    assert tips[2, 1, 2] == 0.3 and d.n_measured == 4
    assert d.start_pose(6).tolist() == [0.0] * 6


def test_step_data_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    tips = rng.normal(size=(4, 2, 3))
    q0 = rng.normal(size=6) * 1e-3
    rows_p = np.zeros((3, 6))
    rows_p[2, 4] = 2.5
    path = write_step_data(tmp_path / "w.csv", np.array([0.0, 0.3, 0.3]), rows_p, np.array([0.0, 0.2, 0.3, 0.6]),
                           tips, q0=q0)
    d = read_step_data(path)
    assert d.t.tolist() == [0.0, 0.2, 0.3, 0.6]
    assert np.array_equal(d.measured_tips(2), tips)
    assert np.array_equal(d.q0, q0)
    assert d.inputs(6)[1][:, 4].tolist() == [0.0, 0.0, 2.5, 2.5]


@pytest.mark.parametrize("text, message", [
    ('"p[1]","tip[1].x"\n0,1\n', 'no "time" column'),
    ('"time","p[1]"\n0,1\n', "no measured tip column"),
    ('"time","tip[1].x","foo"\n0,1,2\n', "column 'foo': unknown"),
    ('"time","tip[1].x"\n0,1\n0.5,1\n0.2,1\n', "line 4: time = 0.2 s after 0.5 s on line 3"),
    ('"time","tip[1].x"\n0,abc\n', "line 2, column 'tip[1].x': 'abc' is not a number"),
    ('"time","tip[1].x"\n0,1,2\n', "line 2: 3 cells, expected 2"),
    ('"time","tip[1].x","q0[1]","q0[3]"\n0,1,0,0\n', "['q0[2]'] missing"),
    ('"time","tip[1].x","q0[1]"\n0,1,0\n1,1,0.1\n', "line 3: a q0 value"),
    ('"time","tip[1].x"\n', "no data rows"),
])
def test_bad_data_files_are_refused_naming_the_problem(tmp_path, text, message):
    with pytest.raises(StepDataError) as err:
        read_step_data(_write(tmp_path, text))
    assert message in str(err.value) and str(tmp_path / "data.csv") in str(err.value)


@pytest.mark.parametrize("columns, row, message", [
    ("tip[4].x", "0.1", "column tip[4].x: the arm has 3 sections (tip[1]..tip[3])"),
    ("p[10]", "1", "column p[10]: the arm has 9 actuators (p[1]..p[9])"),
    (",".join(f"q0[{k}]" for k in range(1, 7)), ",".join(["0"] * 6),
     "q0: 6 values (q0[1]..q0[6]), expected 9, one per actuator of the arm"),
])
def test_data_that_does_not_fit_the_arm_is_refused(tmp_path, columns, row, message):
    path = _write(tmp_path, f"time,tip[1].x,{columns}\n0,0.1,{row}\n1,0.1,{','.join([''] * len(row.split(',')))}\n")
    with pytest.raises(StepDataError) as err:
        identify([read_step_data(path)], "section[1].Kmin", progress=False)
    assert message in str(err.value)


@pytest.mark.parametrize("fit, message", [
    ("Kmin,Stiffness", "parameter name 'Stiffness': unknown; expected per section Kmin"),
    ("section[4].Kmin", "parameter name 'section[4].Kmin': the arm has 3 sections, 9 actuators; expected one of "
                        "section[1].Kmin ... section[3].Kmin"),
    ("A[10]", "expected one of A[1] ... A[9]"),
    ("Kmin[2]", "a section's parameter is named section[i].Kmin (as in the FMU), e.g. section[2].Kmin"),
    ("Kmax[1]", "Kmax is one value for the whole arm, it takes no index"),
    ("section[1].L0", "parameter name 'section[1].L0': unknown"),
    ("Kmin,,D", "expected a comma-separated list of names"),
])
def test_bad_fit_names_are_refused(single_step, fit, message):
    _, path = single_step
    with pytest.raises(ValueError) as err:
        identify([read_step_data(path)], fit, progress=False)
    assert message in str(err.value)


def test_cli_reports_bad_input_with_exit_code_2(tmp_path, capsys):
    path = _write(tmp_path, '"time","tip[1].x"\n0,1\n0.5,1\n0.2,1\n')
    assert cli.main(["identify", str(path), "--fit", "Kmin", "-o", str(tmp_path / "f.json")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("continuum-arm identify: error: ") and "expected non-decreasing times" in err


def test_a_start_value_of_zero_cannot_be_fitted_in_log_scale(single_step):
    _, path = single_step
    base = tunable.with_values(ArmParameters.prototype(), {"section[2].D": 0.0})
    with pytest.raises(ValueError, match=r"section\[2\]\.D = 0.0 in the base parameters: .* needs a start value > 0"):
        identify([read_step_data(path)], "D", base=base, progress=False)


def test_tunable_names_expand_get_and_set():
    proto = ArmParameters.prototype()
    assert tunable.expand("Kmin,A[4],Kmax,section[2].Kmin", proto) == ["section[1].Kmin", "section[2].Kmin",
                                                                        "section[3].Kmin", "A[4]", "Kmax"]
    assert tunable.unit("section[1].D", proto) == "N.s/m" and tunable.unit("A[2]", proto) == "m2"
    assert tunable.get(proto, "section[1].D") == 110.0 and tunable.get(proto, "mu") == 2000.0
    changed = tunable.with_values(proto, {"A[4]": 3e-4, "section[3].Kmin": 1234.0, "Kmax": 5e5})
    assert changed.sections[1].area == (3e-4, proto.sections[1].area[1], proto.sections[1].area[2])
    assert changed.sections[2].Kmin == 1234.0 and changed.Kmax == 5e5
    assert changed.sections[0] == proto.sections[0]
    with pytest.raises(ParameterError, match=r"Kmin = -1.0: expected a finite number >= 0"):
        tunable.with_values(proto, {"section[1].Kmin": -1.0})


def test_only_the_parameter_that_does_not_move_the_tips_gets_an_infinite_standard_error():
    """A Jacobian column 1e-13 of the others (below RANK_TOLERANCE): that parameter is undetermined, the
    well-determined ones keep their finite standard errors s / |column|."""
    rng = np.random.default_rng(3)
    J = rng.normal(size=(200, 3))
    J[:, 1] *= 1e-13
    residuals = rng.normal(size=200)
    unc = fit_verdict.uncertainty(J, residuals)
    assert np.isinf(unc.se_log[1]) and np.all(np.isfinite(unc.se_log[[0, 2]]))
    assert unc.se_log[0] == pytest.approx(np.sqrt(unc.s2) / np.linalg.norm(J[:, 0]), rel=0.2)
    assert unc.singular_values[-1] < 1e-10 * unc.singular_values[0]


# ------------------------------------------------------------------------------------------ the verdict

def _wilson_hilferty(n: int) -> float:
    """The CHI2_CONFIDENCE quantile of chi^2_n / n by the Wilson-Hilferty cube approximation (independent
    of scipy's chi2.ppf; within 2e-5 of it from n = 1000 on)."""
    z = 3.090232306167813  # the standard normal quantile at 99.9 %
    return (1.0 - 2.0 / (9.0 * n) + z * np.sqrt(2.0 / (9.0 * n))) ** 3


def _at_optimum(rng, n: int, p: int, scale: float = 1.0):
    """A Jacobian and residuals orthogonal to its columns (a least-squares optimum) of standard deviation
    `scale`."""
    J = rng.normal(size=(n, p))
    r = rng.normal(scale=scale, size=n)
    return J, r - J @ np.linalg.lstsq(J, r, rcond=None)[0]


def _verdict(J, r, files, solver_ok=True, tip_sigma=1e-3):
    names = [f"x{k}" for k in range(J.shape[1])]
    unc = fit_verdict.uncertainty(J, r)
    split = np.cumsum(files)[:-1]
    return fit_verdict.verdict(names, unc, solver_ok, "did not converge after 99 simulations: the limit",
                               {f"f{k}.csv": part for k, part in enumerate(np.split(r, split))}, tip_sigma, [])


def test_chi_square_bounds_are_the_999_quantiles():
    assert fit_verdict.CHI2_CONFIDENCE == 0.999
    for n in (1089, 3267, 10000):
        assert fit_verdict.chi2_bound(n) == pytest.approx(_wilson_hilferty(n), rel=1e-4)
    assert fit_verdict.chi2_bound(3267) == pytest.approx(1.0782, abs=1e-4)


def test_noise_as_assumed_passes_every_check():
    rng = np.random.default_rng(5)
    J, r = _at_optimum(rng, 3000, 4)
    v = _verdict(J, r, [1000, 1000, 1000])
    assert v.converged and v.explains_data and v.determined and v.identifiable and v.exit_code == 0
    assert v.problems == [] and v.text()[-1] == "identifiable: yes"
    assert v.rms_bound["f0.csv"] == pytest.approx(1e-3 * np.sqrt(_wilson_hilferty(1000)), rel=1e-4)


def test_misfit_beyond_the_noise_is_not_explained_and_names_the_file():
    """Noise 20 % larger than assumed everywhere: s^2 ~ 1.44 > 1.08; one file at 3 mm RMS among
    1 mm files: its RMS is beyond its bound, the others are not named."""
    rng = np.random.default_rng(6)
    J, r = _at_optimum(rng, 3000, 4, scale=1.2)
    v = _verdict(J, r, [1000, 1000, 1000])
    assert not v.explains_data and v.converged and v.determined and not v.identifiable and not v.meaningful
    assert v.exit_code == fit_verdict.EXIT_NOT_EXPLAINED == 8
    assert any(p.startswith("s^2 = 1.4") and "chi-square bound at 99.9% for 2996 degrees of freedom" in p
               for p in v.problems)
    J, r = _at_optimum(rng, 3000, 4)
    r[2000:] *= 3.0
    r -= J @ np.linalg.lstsq(J, r, rcond=None)[0]   # still an optimum
    v = _verdict(J, r, [1000, 1000, 1000])
    named = [p for p in v.problems if p.startswith("file ")]
    rms_mm = 1e3 * 1e-3 * np.sqrt(np.mean(r[2000:] ** 2))
    assert 2.8 < rms_mm < 3.2
    assert named == [f"file f2.csv: RMS {rms_mm:.3g} mm against 1 mm of noise (bound 1.07 mm): the model does not "
                     f"explain it"]
    assert "identifiable: NO (the model does not explain the data); the standard errors and intervals are NOT " \
           "meaningful (exit status 8)" == v.text()[-1]


def test_an_open_step_or_a_stopped_solver_is_not_converged():
    rng = np.random.default_rng(7)
    J, r = _at_optimum(rng, 3000, 3)
    step = np.array([0.0, 0.0, 1.0])
    unit_se = np.sqrt(np.diag(np.linalg.inv(J.T @ J)))
    r_open = r + J @ (step * unit_se * 0.5)   # the optimum is half a standard error away along x2
    unc = fit_verdict.uncertainty(J, r_open)
    assert unc.open_step == pytest.approx([0.0, 0.0, 0.5], abs=1e-9)
    v = _verdict(J, r_open, [3000])
    assert not v.converged and v.explains_data and v.exit_code == fit_verdict.EXIT_NOT_CONVERGED == 4
    assert v.not_converged == ["a Gauss-Newton step of 0.5 standard errors is still open in x2 (converged: below 0.2)"]
    v = _verdict(J, r, [3000], solver_ok=False)
    assert v.not_converged == ["did not converge after 99 simulations: the limit"] and v.exit_code == 4


def test_exit_status_adds_one_bit_per_failed_check():
    rng = np.random.default_rng(8)
    J, r = _at_optimum(rng, 3000, 2, scale=2.0)
    J[:, 1] = J[:, 0]   # two parameters with the same effect: rank deficient
    v = _verdict(J, r, [3000], solver_ok=False)
    assert (v.converged, v.explains_data, v.determined) == (False, False, False)
    assert v.exit_code == 4 + 8 + 1
    assert v.text()[-1].startswith("identifiable: NO (did not converge, the model does not explain the data, the "
                                   "data do not determine every parameter)")


def test_windows_grow_from_the_first_input_change_and_skip_those_without_measurements(tmp_path):
    """Windows 0.5, 1, 2 s ... after the step at 0.3 s while some file has rows beyond them, then the
    whole; a window that holds no more measured coordinates than parameters is left out."""
    from continuum_arm.identification.identify import _Problem, _spans

    rows = ['"time","p[1]","tip[1].x"', "0,0,", "0.3,0,", "0.3,3,"]
    rows += [f"{t / 10:.1f},,0.01" for t in range(10, 41)]   # tips measured from 1.0 to 4.0 s
    data = read_step_data(_write(tmp_path, "\n".join(rows) + "\n"))
    base = ArmParameters.uniform(1)
    names = ["section[1].Kmin"]

    def spans(continuation=True):
        problem = _Problem([data], base, names, np.array([1700.0]), 1e-3, 11, None, None, False, np.inf)
        return _spans(problem, continuation)

    assert spans() == [1.0, 2.0, None]   # 0.3 + 0.5 = 0.8 s: no tip yet; 0.3 + 1 = 1.3 s: 4 of them
    assert spans(continuation=False) == [None]
