"""`python -m continuum_arm.tools.soak` and `continuum-arm soak` (`make soak`) run tiny, so that their code path
is tested in the suite.

The full run (an hour of simulated time, 1000 churn cycles: about 2.5 min) is `make soak`; its figures
are in docs/reliability.md. Here: 60 s simulated (4 cycles of planar_bending and its rest) and 20 churn cycles,
a refused doStep failing the run, the verdict on the resident memory on made-up samples, and what churn
cycles of the pythonfmu FMU leave behind, counted in objects and in loaded copies of its library.
"""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from continuum_arm.tools import soak

TIMEOUT = 300  # s


@pytest.fixture
def fmu(arm_fmu):
    """Either kind of FMU (tests/conftest.py)."""
    return arm_fmu


MODULE = ("continuum_arm.tools.soak",)       # python -m continuum_arm.tools.soak
COMMAND = ("continuum_arm.cli", "soak")  # continuum-arm soak


def _soak(fmu, tmp_path, *args: str, entry=MODULE) -> tuple[subprocess.CompletedProcess, dict]:
    out = tmp_path / "figures.json"
    proc = subprocess.run([sys.executable, "-m", *entry, "--fmu", str(fmu), "--json", str(out),
                           "--no-progress", *args], cwd=tmp_path, capture_output=True, text=True, timeout=TIMEOUT)
    return proc, json.loads(out.read_text()) if out.is_file() else {}


def test_a_tiny_soak_and_churn_pass_and_report_their_figures(fmu, tmp_path):
    # 20 cycles are all warm-up (the first ~100 add ~0.1 MB each): the RSS bound is left out here and
    # tested on samples below.
    proc, f = _soak(fmu, tmp_path, "--hours", repr(60 / 3600), "--cycles", "20", "--sample", "5",
                    "--warmup", "10", "--rss-bound", "1e6")
    assert proc.returncode == 0, proc.stdout + proc.stderr[-4000:]
    assert f["failures"] == [], f["failures"]
    assert f["soak_steps"] == 1800 and f["soak_simulated_s"] == pytest.approx(60.0)
    assert f["soak_cycle_s"] == pytest.approx(15.0)
    assert 0.0 <= f["soak_drift_m"] <= soak.DRIFT_BOUND  # cycles 3 and 4 against the second
    lo, hi = f["soak_q_range_m"]
    assert -0.001 < lo < 0.0 < 0.06 < hi < 0.065  # the steps reach ~64 mm, the rest a hair below lmin = 0
    assert f["churn_cycles"] == 20 and [c for c, _ in f["rss_samples"]] == [0, 5, 10, 15, 20]
    assert all(mb > 10.0 for _, mb in f["rss_samples"])
    for text in ("60.0 s simulated", "20 load/instantiate", "RSS:", "slope", "\nOK"):
        assert text in proc.stdout, proc.stdout


def test_a_discarded_step_fails_the_soak_with_the_fmus_message(fmu, tmp_path):
    proc, f = _soak(fmu, tmp_path, "--hours", "0.01", "--cycles", "5", "--set", "max_steps=1", entry=COMMAND)
    assert proc.returncode == 1, proc.stdout + proc.stderr[-4000:]
    assert len(f["failures"]) == 1 and f["churn_cycles"] == 0, f  # the churn does not run after a failure
    assert "FAILED: soak: doStep(t = 0.0000 s) did not return fmi2OK" in proc.stdout, proc.stdout
    assert "fmi2DoStep -> Discard" in proc.stdout and "max_steps" in proc.stdout, proc.stdout


def test_unknown_start_values_are_refused(fmu, tmp_path):
    proc, _ = _soak(fmu, tmp_path, "--hours", "0", "--cycles", "0", "--set", "nonsense=1", entry=COMMAND)
    assert proc.returncode == 2 and "nonsense: not a parameter or input" in proc.stderr, proc.stderr


# ------------------------------------------------------------------------------------ the RSS verdict

def _samples(mb_of_cycle, cycles=1000, every=50):
    return [[c, mb_of_cycle(c)] for c in range(0, cycles + 1, every)]


def test_flat_memory_after_the_warm_up_passes():
    warm = lambda c: 80.0 + min(c, 100) * 0.1 + 0.5 * ((c // 50) % 2)  # 10 MB of warm-up, then +-0.5 MB
    figures, problems = soak.rss_verdict(_samples(warm), 100, soak.RSS_BOUND_MB)
    assert problems == [] and figures["rss_warmup_mb"] == pytest.approx(90.0)
    assert abs(figures["rss_slope_mb_per_1000"]) < 1.0


@pytest.mark.parametrize("kb_per_cycle", [12, 100, 580])  # just above the bound, the C host's, an instance
def test_a_steady_leak_fails(kb_per_cycle):
    leak = lambda c: 90.0 + c * kb_per_cycle / 1024
    figures, problems = soak.rss_verdict(_samples(leak), 100, soak.RSS_BOUND_MB)
    assert problems and "resident memory grew" in problems[0], (figures, problems)
    assert figures["rss_slope_mb_per_1000"] == pytest.approx(kb_per_cycle * 1000 / 1024)


def test_no_verdict_without_two_samples_after_the_warm_up():
    assert soak.rss_verdict([[0, 80.0], [20, 200.0]], 20, 1.0)[1] == []


# ------------------------------------------------------------- what a churn cycle of the pythonfmu FMU keeps

CHURN_KEEPS = """
import gc, json, os, shutil, sys, tempfile
from pathlib import Path
from continuum_arm.tools import soak

fmu_path, cycles = Path(sys.argv[1]), int(sys.argv[2])
root = Path(tempfile.mkdtemp())

def cycle(fmu, c):
    inst = soak.Instance(fmu, name=f"churn{c}")
    inst.setup({})
    inst.set({soak.CHURN_INPUT: soak.CHURN_PRESSURE})
    inst.step(0.0, soak.H)
    return inst.free()

def new_objects(run):
    # run(); then the objects the garbage collector tracks that were not there before, after a collection
    gc.collect()
    before = gc.get_objects()
    seen = {id(o) for o in before}
    run()
    gc.collect()
    new = []
    for o in gc.get_objects():
        if id(o) not in seen and o is not before and o is not seen and o is not new:
            new.append(o)
    return new

def loaded_copies(library):
    # the files (path and inode) of the copies of `library` mapped into this process
    with open("/proc/self/maps") as f:
        return len({(words[4], words[5]) for words in (line.split() for line in f)
                    if len(words) > 5 and Path(words[5]).name == library})

same = soak.Fmu(fmu_path, root / "same")
for c in range(3):  # warm-up: the first instance imports the FMU's modules and loads its library
    cycle(same, c)
new = new_objects(lambda: [cycle(same, c) for c in range(cycles)])
slave_class = sys.modules["continuum_arm_fmu"].ContinuumArmSlave
library = sys.modules[slave_class.__module__].read_config(Path(same.folder) / "resources")["library"]

def fresh_folders():  # a new folder for every load, removed after it (as fmpy's simulate_fmu does)
    for c in range(cycles):
        fmu = soak.Fmu(fmu_path, root / f"fresh{c}")
        cycle(fmu, c)
        shutil.rmtree(fmu.folder)

fresh_folders()
print("RESULT", json.dumps({
    "kept": sorted({type(o).__name__ for o in new}),
    "mro_lists": sum(1 for o in new if type(o) is list and o == list(slave_class.__mro__)),
    "slave_classes": sum(1 for o in gc.get_objects() if isinstance(o, type) and o.__name__ == "ContinuumArmSlave"),
    "library_copies": loaded_copies(library), "log": same.log}), flush=True)
os._exit(0)
"""


def test_a_churn_cycle_of_the_pythonfmu_fmu_keeps_only_pythonfmus_list_and_loads_its_library_once(
        pythonfmu_fmu, tmp_path):
    """The churn's memory, in objects: over 10 cycles after a warm-up, the only Python objects left are
    pythonfmu 0.7.0's own leak, one list of the slave class's MRO per fmi2Instantiate (builder.ENTRY_SOURCE;
    before the entry module became two imports, each instantiation also kept a new slave class, its 23
    functions and their code: ~35 kB); one slave class lives. Ten loads, each from a new folder removed
    after it, map no second copy of the slave library (fmu/slave.py `slave_library`; before: one more a
    load, ~220 kB)."""
    cycles = 10
    run = subprocess.run([sys.executable, "-c", CHURN_KEEPS, str(pythonfmu_fmu), str(cycles)], cwd=tmp_path,
                         capture_output=True, text=True, timeout=TIMEOUT)
    assert run.returncode == 0, run.stdout + run.stderr[-4000:]
    found = json.loads(next(x for x in run.stdout.splitlines() if x.startswith("RESULT "))[len("RESULT "):])
    assert found["log"] == [], found
    assert found["kept"] == ["list"] and found["mro_lists"] == cycles, found
    assert found["slave_classes"] == 1, found
    assert found["library_copies"] == 1, found
