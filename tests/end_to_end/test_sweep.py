"""Sweeps over a scenario (continuum_arm.identification.sweep, `continuum-arm sweep`): the grid and random samples, the
table's outcomes against a direct simulation (final tips, peak tip speed from finely sampled tips), the
planar scenario staying planar, the same table on a Dask cluster, and refused bad input."""
from __future__ import annotations

import csv

import numpy as np
import pytest

from continuum_arm import cli
from continuum_arm.identification import sweep, tunable
from continuum_arm.simulation import integration
from continuum_arm.model.arm import ContinuumArm
from continuum_arm.model.parameters import ArmParameters
from continuum_arm.scenarios import load_scenario
from continuum_arm.simulation.integration import IntegrationError, simulate

STOP = 3.0               # s: planar_bending's first step (p[9] at 0 s) only, settled
INTERVAL = 1.0 / 300.0   # s, output interval of the sweep under test
FINE = 1.0 / 3000.0      # s, the sampling of the oracle's tips for the peak speed


pytestmark = pytest.mark.usefixtures("local_workers")   # conftest: stops this module's local workers


@pytest.fixture(scope="module")
def planar():
    return load_scenario("planar_bending")


@pytest.fixture(scope="module")
def rows(planar):
    variations = [sweep.parse_variation("p[9]=4,6"), sweep.parse_variation("section[3].Kmin=1500:2000")]
    return sweep.sweep(planar, variations, grid=2, stop_time=STOP, output_interval=INTERVAL, progress=False)


def test_grid_rows_in_order_with_their_outcomes(rows):
    assert [(r["p[9]"], r["section[3].Kmin"]) for r in rows] == [(4.0, 1500.0), (4.0, 2000.0), (6.0, 1500.0),
                                                                  (6.0, 2000.0)]
    assert [r["sample"] for r in rows] == [0, 1, 2, 3]
    for r in rows:
        assert "error" not in r
        assert all(abs(r[f"tip[{i}].y"]) < 1e-9 for i in (1, 2, 3))  # p[9] bends the arm in y = 0
        straight = np.array([0.0, 0.0, 3 * 0.158])  # tip 3 of the straight arm: 3 (L0 + joint offset)
        assert np.linalg.norm(np.array([r[f"tip[3].{a}"] for a in "xyz"]) - straight) > 0.05  # section 3 has bent
        assert 0.0 < r["settling_time[1]"] < STOP
        assert r["peak_tip_speed"] > 0.5


def test_outcomes_match_a_direct_simulation(rows):
    """Sample 2 (p[9] = 6 bar, section[3].Kmin = 1500 N/m) simulated here by hand from its definition."""
    params = tunable.with_values(ArmParameters.prototype(), {"section[3].Kmin": 1500.0})
    arm = ContinuumArm(params, progress=False)
    t = np.arange(0.0, STOP + FINE / 2, FINE)
    p = np.zeros((t.size, 9))
    p[:, 8] = 6.0
    result = simulate(arm, t, np.zeros(9), np.zeros(9), p=p)
    row = rows[2]
    final = [row[f"tip[{i}].{a}"] for i in (1, 2, 3) for a in "xyz"]
    assert np.allclose(final, result.tips[-1].ravel(), atol=1e-6)  # two runs of one solver, other grids
    speed = np.linalg.norm(np.diff(result.tips, axis=0), axis=2).max() / FINE
    assert row["peak_tip_speed"] == pytest.approx(speed, rel=0.05)  # 300 Hz vs 3000 Hz samples of the peak


def test_the_table_is_the_same_on_dask(planar, rows):
    distributed = pytest.importorskip("dask.distributed")
    variations = [sweep.parse_variation("p[9]=4,6"), sweep.parse_variation("section[3].Kmin=1500:2000")]
    with distributed.LocalCluster(n_workers=2, processes=False, threads_per_worker=1,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        on_dask = sweep.sweep(planar, variations, grid=2, stop_time=STOP, output_interval=INTERVAL, client=client,
                              progress=False)
    assert on_dask == rows


def test_write_table_and_read_it_back(rows, tmp_path):
    path = sweep.write_table(rows + [{"sample": 4, "p[9]": 5.0, "section[3].Kmin": 1.0, "error": "failed"}],
                             tmp_path / "t.csv")
    with open(path, newline="") as f:
        table = list(csv.DictReader(f))
    assert list(table[0])[:3] == ["sample", "p[9]", "section[3].Kmin"] and list(table[0])[-1] == "error"
    assert float(table[1]["tip[3].x"]) == rows[1]["tip[3].x"]  # repr: every digit
    assert table[4]["error"] == "failed" and table[4]["tip[1].x"] == "" and table[0]["error"] == ""


def test_random_samples_are_reproducible_and_within_their_ranges():
    variations = [sweep.parse_variation("section[1].D=50:150"), sweep.parse_variation("p[9]=3,6")]
    a = sweep.samples(variations, random=20, seed=7)
    assert a == sweep.samples(variations, random=20, seed=7) != sweep.samples(variations, random=20, seed=8)
    assert all(50.0 <= s["section[1].D"] <= 150.0 and s["p[9]"] in (3.0, 6.0) for s in a)
    assert len(sweep.samples(variations, grid=3)) == 3 * 2


def test_a_failed_simulation_becomes_a_row_with_its_error(planar, monkeypatch):
    def failing(*args, **kwargs):
        raise IntegrationError("CVODE failed at t = 0.5 s")

    monkeypatch.setattr(integration, "simulate", failing)
    job = sweep.SweepJob(0, (("p[9]", 6.0),), '{"sections": []}', planar, INTERVAL)
    monkeypatch.setattr(sweep.batch, "cached_arm", lambda params_json, order: ContinuumArm(ArmParameters.prototype(),
                                                                                       progress=False))
    row = job()
    assert row == {"sample": 0, "p[9]": 6.0, "error": "CVODE failed at t = 0.5 s"}


def test_a_two_fmu_scenario_is_refused():
    """The payload scenario couples a second FMU; the library's simulate runs the arm alone."""
    with pytest.raises(ValueError, match="scenario 'payload' couples a payload FMU to the arm; a sweep simulates"):
        sweep.sweep(load_scenario("payload"), [sweep.parse_variation("D=90")], grid=1, progress=False)


def test_cli_sweep_writes_the_table(tmp_path, capsys):
    out = tmp_path / "sweep.csv"
    assert cli.main(["sweep", "planar_bending", "--vary", "p[9]=4,6", "--grid", "1", "--stop-time", "0.8",
                     "-o", str(out), "--workers", "2"]) == 0
    with open(out, newline="") as f:
        table = list(csv.DictReader(f))
    assert [row["p[9]"] for row in table] == ["4.0", "6.0"]
    assert f"wrote {out} (2 samples)" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["--vary", "p[3]=1:2", "--grid", "2"], "--vary p[3]: scenario 'planar_bending' has no event on p[3]; its "
                                            "inputs with events are p[1], p[5], p[9]"),
    (["--vary", "Stiffness=1:2", "--grid", "2"], "parameter name 'Stiffness': unknown"),
    (["--vary", "section[1].Kmin=2:1", "--grid", "2"], "--vary 'section[1].Kmin=2:1': expected NAME=LOW:HIGH"),
    (["--vary", "section[1].Kmin", "--grid", "2"], "--vary 'section[1].Kmin': expected NAME=LOW:HIGH"),
    (["--vary", "section[1].Kmin=-5:-1", "--grid", "2"], "Kmin = -5.0: expected a finite number >= 0"),
    (["--vary", "section[1].Kmin=1:2", "--grid", "0"], "grid = 0: expected an integer >= 1"),
])
def test_cli_sweep_refuses_bad_input(tmp_path, capsys, argv, message):
    assert cli.main(["sweep", "planar_bending", *argv, "-o", str(tmp_path / "s.csv")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("continuum-arm sweep: error: ") and message in err
