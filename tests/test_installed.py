"""The package installed from a wheel into a fresh venv outside the checkout: `continuum-arm demo` and a
scenario run there, in a working directory of their own, from what the wheel ships (the scenario
catalog, the cross-check files, the order-11 tables), and write to that directory only.

The wheel is built from a copy of the sources (so that the checkout gets no build/ of setuptools'),
its C extension compiled. Its dependencies come from the running venv's site-packages, added to the
fresh venv's path by a .pth file: a plain path entry, whose own .pth files (the editable install's
finder) Python does not process, so that `continuum_arm` can only come from the wheel (asserted).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOT_SOURCES = (".venv", ".git", "build", "results", "__pycache__", "*.egg-info", "*.so", ".pytest_cache")
TIMEOUT = 300  # s, for one command
STOP = 0.5     # s simulated by each run


def _run(command: list, cwd: Path, env: dict) -> subprocess.CompletedProcess:
    return subprocess.run([str(c) for c in command], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=TIMEOUT)


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> dict:
    """A fresh venv with the wheel installed: its python and continuum-arm, the environment to run them
    in, and a working directory outside the checkout."""
    tmp = tmp_path_factory.mktemp("installed")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env["MPLBACKEND"] = "Agg"
    env["XDG_CACHE_HOME"] = str(tmp / "cache")
    shutil.copytree(ROOT, tmp / "src", ignore=shutil.ignore_patterns(*NOT_SOURCES))
    wheel = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", tmp / "dist", tmp / "src"], tmp, env)
    assert wheel.returncode == 0, wheel.stdout + wheel.stderr[-3000:]
    venv = tmp / "venv"
    made = _run([sys.executable, "-m", "venv", "--without-pip", venv], tmp, env)
    assert made.returncode == 0, made.stderr
    python = venv / "bin" / "python"
    install = _run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "-q",
                    *sorted((tmp / "dist").glob("continuum_arm-*.whl"))], tmp, env)
    assert install.returncode == 0, install.stdout + install.stderr[-3000:]
    site = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp,
                     env).stdout.strip())
    (site / "dependencies_of_the_test.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    work = tmp / "work"
    work.mkdir()
    return {"python": python, "cli": venv / "bin" / "continuum-arm", "env": env, "work": work,
            "package": site / "continuum_arm"}


def _package_files(package: Path) -> set[Path]:
    return {p for p in package.rglob("*") if "__pycache__" not in p.parts}


def test_the_package_comes_from_the_wheel_with_its_data(installed):
    run = _run([installed["python"], "-c", "import continuum_arm, sys; from continuum_arm.scenarios import "
                "crosscheck, scenario_names; print(continuum_arm.__file__); print(','.join(scenario_names())); "
                "print(crosscheck.DATA_DIR)"], installed["work"], installed["env"])
    assert run.returncode == 0, run.stderr[-3000:]
    package_file, names, data_dir = run.stdout.split()
    assert Path(package_file).parent == installed["package"]
    assert "planar_bending" in names.split(",") and "payload" in names.split(",")
    assert (Path(data_dir) / "planar_bending_ref.csv").is_file() and Path(data_dir).parent.parent == installed["package"]


def test_demo_and_a_scenario_run_and_write_in_the_working_directory(installed):
    work, env, before = installed["work"], installed["env"], _package_files(installed["package"])
    demo = _run([installed["cli"], "demo", "--stop-time", STOP], work, env)
    assert demo.returncode == 0, demo.stdout[-2000:] + demo.stderr[-3000:]
    assert (work / "build" / "ContinuumArm.fmu").stat().st_size > 100_000
    folder = work / "results" / "planar_bending"
    for name in ("planar_bending.csv", "planar_bending_tips.png", "planar_bending_arm.png", "planar_bending.gif",
                 "planar_bending_summary.json"):
        assert (folder / name).stat().st_size > 500, name
    assert "encoding planar_bending.gif" in demo.stderr
    rows = (folder / "planar_bending.csv").read_text().splitlines()
    assert float(rows[-1].split(",")[0]) == pytest.approx(STOP)

    scenario = _run([installed["cli"], "scenario", "spatial_two_sections", "--stop-time", STOP, "--results", "out"],
                    work, env)
    assert scenario.returncode == 0, scenario.stdout[-2000:] + scenario.stderr[-3000:]
    assert (work / "out" / "spatial_two_sections" / "spatial_two_sections_summary.json").is_file()
    assert "building" not in scenario.stdout  # it ran the FMU the demo built
    assert _package_files(installed["package"]) == before  # nothing written into the installed package


def test_writing_the_references_is_refused_in_an_installed_package(installed):
    run = _run([installed["python"], "-m", "continuum_arm.scenarios", "--write-references", "planar_bending"],
               installed["work"], installed["env"])
    assert run.returncode == 2 and "needs a source checkout" in run.stderr, run.stdout + run.stderr
