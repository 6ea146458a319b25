"""Shared fixtures of the model-core tests (symbolic, kinematics, dynamics, simulation).

Every arm built here reads its modal tables from a session-wide temporary cache (seeded with the
table shipped in the package), so the suite never writes into fmu_src/ even when a table has to be
derived.  `printed_a2` is an independent transcription of the paper's Appendix A.2.
"""
from __future__ import annotations

import dataclasses
import math
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import ten_sections_rest
from continuum_arm import ArmParameters, ContinuumArm, SectionParameters
from continuum_arm.tables import cache, symbolic

A1, A2, A3, A4, R_SYM = sp.symbols("A1 A2 A3 A4 r", positive=True)
XI = symbolic.xi
SQRT3 = sp.sqrt(3)


def printed_a2_entries() -> dict[str, sp.Expr]:
    """The 9 entries of Appendix A.2 exactly as printed in the paper (A1..A4, r, xi).

    "R12" is the literal print, including its misprint: the sign of the xi^10 term is + in the paper,
    whereas the Taylor series of sin(theta) cos(theta) (cos(xi phi) - 1) gives - (see test_symbolic).
    "R12_corrected" is the same entry with that sign flipped.
    """
    xi, r = XI, R_SYM
    e = {
        "R11": 1 - A2**2 * A1**4 * xi**10 / (837019575 * r**10)
               + A2**2 * A1**3 * xi**8 / (4133430 * r**8)
               - A2**2 * A1**2 * xi**6 / (32805 * r**6)
               + A1 * A2**2 * xi**4 / (486 * r**4)
               - A2**2 * xi**2 / (18 * r**2),
        "R12": SQRT3 * A2 * A3 * A1**4 * xi**10 / (837019575 * r**10)
               + SQRT3 * A2 * A3 * A1**3 * xi**8 / (4133430 * r**8)
               - SQRT3 * A2 * A3 * A1**2 * xi**6 / (32805 * r**6)
               + SQRT3 * A2 * A3 * A1 * xi**4 / (486 * r**4)
               - SQRT3 * A2 * A3 * xi**2 / (18 * r**2),
        "R13": -2 * A2 * A1**4 * xi**9 / (55801305 * r**9)
               + 4 * A2 * A1**3 * xi**7 / (688905 * r**7)
               - 2 * A2 * A1**2 * xi**5 / (3645 * r**5)
               + 2 * A2 * A1 * xi**3 / (81 * r**3)
               - A2 * xi / (3 * r),
        "R22": 1 - A3**2 * A1**4 * xi**10 / (279006525 * r**10)
               + A3**2 * A1**3 * xi**8 / (1377810 * r**8)
               - A3**2 * A1**2 * xi**6 / (10935 * r**6)
               + A3**2 * A1 * xi**4 / (162 * r**4)
               - A3**2 * xi**2 / (6 * r**2),
        "R23": -2 * SQRT3 * A3 * A1**4 * xi**9 / (55801305 * r**9)
               + 4 * SQRT3 * A3 * A1**3 * xi**7 / (688905 * r**7)
               - 2 * SQRT3 * A3 * A1**2 * xi**5 / (3645 * r**5)
               + 2 * SQRT3 * A3 * A1 * xi**3 / (81 * r**3)
               - SQRT3 * A3 * xi / (3 * r),
        "R33": 1 - 2 * xi**2 * A1 / (9 * r**2)
               + 2 * xi**4 * A1**2 / (243 * r**4)
               - 4 * xi**6 * A1**3 / (32805 * r**6)
               + 2 * xi**8 * A1**4 / (2066715 * r**8)
               - 4 * xi**10 * A1**5 / (837019575 * r**10),
        "p1": -A2 * A1**4 * A4 * xi**10 / (837019575 * r**9)
              + A2 * A1**3 * A4 * xi**8 / (4133430 * r**7)
              - A2 * A1**2 * A4 * xi**6 / (32805 * r**5)
              + A2 * A1 * A4 * xi**4 / (486 * r**3)
              - A2 * A4 * xi**2 / (18 * r),
        "p2": -SQRT3 * A4 * A3 * A1**4 * xi**10 / (837019575 * r**9)
              + SQRT3 * A4 * A3 * A1**3 * xi**8 / (4133430 * r**7)
              - SQRT3 * A4 * A3 * A1**2 * xi**6 / (32805 * r**5)
              + SQRT3 * A4 * A1 * A3 * xi**4 / (486 * r**3)
              - SQRT3 * A4 * A3 * xi**2 / (18 * r),
        "p3": 2 * A1**4 * A4 * xi**9 / (55801305 * r**8)
              - 4 * A1**3 * A4 * xi**7 / (688905 * r**6)
              + 2 * A1**2 * A4 * xi**5 / (3645 * r**4)
              - 2 * A1 * A4 * xi**3 / (81 * r**2)
              + A4 * xi / 3,
    }
    # The misprinted term of [R]_12 as printed (with its printed sign +).
    e["R12_misprinted_term"] = SQRT3 * A2 * A3 * A1**4 * xi**10 / (837019575 * r**10)
    e["R12_corrected"] = e["R12"] - 2 * e["R12_misprinted_term"]
    return e


@pytest.fixture(scope="session")
def printed_a2() -> dict[str, sp.Expr]:
    return printed_a2_entries()


@pytest.fixture(scope="session")
def printed_a2_numeric(printed_a2):
    """f(q_i, xi, r, L0) -> (R 3x3, p 3) from the printed A.2 (R12 corrected), evaluated numerically.

    Uses R21 = R12, R31 = -R13, R32 = -R23 as the appendix states.
    """
    names = ["R11", "R12_corrected", "R13", "R22", "R23", "R33", "p1", "p2", "p3"]
    f = sp.lambdify((A1, A2, A3, A4, R_SYM, XI), [printed_a2[k] for k in names], "math")

    def evaluate(q_i, xi, r, L0):
        l1, l2, l3 = (float(x) for x in q_i)
        a1 = l1**2 + l2**2 + l3**2 - l1 * l2 - l1 * l3 - l2 * l3
        a2, a3, a4 = 2 * l1 - l2 - l3, l2 - l3, 3 * L0 + l1 + l2 + l3
        R11, R12, R13, R22, R23, R33, p1, p2, p3 = f(a1, a2, a3, a4, r, float(xi))
        R = np.array([[R11, R12, R13], [R12, R22, R23], [-R13, -R23, R33]])
        return R, np.array([p1, p2, p3])

    return evaluate


# --------------------------------------------------------------------------------------- arms and tables

@pytest.fixture(scope="session")
def table_cache(tmp_path_factory):
    """A temporary table cache holding a copy of the shipped order-11 table (if there is one)."""
    folder = tmp_path_factory.mktemp("modal_tables")
    shipped = cache.table_path(11, cache.GENERATED_DIR)
    if shipped.exists():
        shutil.copy(shipped, folder / shipped.name)
    return folder


@pytest.fixture(scope="session")
def make_arm(table_cache):
    """make_arm(params, order=11) -> ContinuumArm, tables from the session cache."""
    def build(params: ArmParameters, order: int = 11) -> ContinuumArm:
        return ContinuumArm(params, order=order, cache_dir=table_cache, progress=False)
    return build


@pytest.fixture(scope="session")
def prototype_arm(make_arm) -> ContinuumArm:
    return make_arm(ArmParameters.prototype())


# Mechanically different sections: every geometric and inertial parameter and the joints differ.
DISTINCT_SECTIONS = (
    dict(L0=0.15, r=0.0125, m=0.13, Kmin=2300.0, D=110.0, Ixx=None, joint_angle=math.pi / 3,
         joint_offset=0.008),
    dict(L0=0.12, r=0.010, m=0.10, Kmin=1700.0, D=90.0, Ixx=2.0e-5, joint_angle=-0.7, joint_offset=0.015),
    dict(L0=0.09, r=0.015, m=0.07, Kmin=1500.0, D=80.0, Ixx=5.0e-6, joint_angle=1.9, joint_offset=0.0),
    dict(L0=0.20, r=0.020, m=0.20, Kmin=2600.0, D=120.0, Ixx=1.0e-4, joint_angle=0.3, joint_offset=0.02),
    dict(L0=0.10, r=0.008, m=0.05, Kmin=1200.0, D=60.0, Ixx=1.0e-6, joint_angle=2.5, joint_offset=0.005),
)


def _distinct_params(n: int, gravity=(0.8, -1.7, -9.6)) -> ArmParameters:
    """n mechanically different sections (n <= 5) under a gravity vector off the Z axis."""
    return ArmParameters(sections=[SectionParameters(**DISTINCT_SECTIONS[i]) for i in range(n)],
                         gravity=gravity)


def _identical_params(n: int) -> ArmParameters:
    """n identical prototype-like sections (ArmParameters.uniform)."""
    return ArmParameters.uniform(n)


@pytest.fixture(scope="session")
def arm_params():
    """arm_params(kind, n, **arm_fields) -> ArmParameters; kind is "identical" or "distinct"."""
    def build(kind: str, n: int, **arm_fields) -> ArmParameters:
        params = {"identical": _identical_params, "distinct": _distinct_params}[kind](n)
        return dataclasses.replace(params, **arm_fields) if arm_fields else params
    return build


def bend_range(params: ArmParameters) -> np.ndarray:
    """Upper bound of l per actuator giving at most the prototype's ~200 degree bend (0.065 m at r=0.0125)."""
    return np.repeat([0.065 * sec.r / 0.0125 for sec in params.sections], 3)


@pytest.fixture(scope="session")
def l_range():
    """l_range(params) -> per-actuator upper bound of random poses (see `bend_range`)."""
    return bend_range


# ------------------------------------------------------------------------------------ the header

def pytest_report_header(config):
    """Whether the tests that run Ecos can run here (tests/requirements_of_hosts.py)."""
    from requirements_of_hosts import ECOS_MISSING

    return [f"Ecos: {'available' if ECOS_MISSING is None else 'its tests are skipped: ' + ECOS_MISSING}"]


# ------------------------------------------------------------------------------------ background runs

def pytest_collection_finish(session):
    """Start the long 10-section rest run now, beside the rest of the suite, when its test is selected (not in
    a worker of a parallel run, pytest-xdist's: there the test starts it, the other worker in parallel)."""
    if session.config.option.collectonly or hasattr(session.config, "workerinput"):
        return
    if any(getattr(item, "originalname", item.name) == ten_sections_rest.TEST_NAME for item in session.items):
        folder = Path(tempfile.mkdtemp(prefix="continuum_arm_rest_"))
        session.config.stash[ten_sections_rest.JOB] = ten_sections_rest.Job(folder)


# pythonfmu 0.7.0 can corrupt the heap when a Python process that ran FMUs finalizes (docs/reliability.md, "Known
# issues"): seen as an abort at exit after every test had passed. The suite tests the FMU, not the
# interpreter's teardown, so once pytest has printed its summary the process leaves with pytest's own
# exit status and without finalization.
def pytest_sessionfinish(session, exitstatus):
    session.config.stash[_EXIT_STATUS] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    job = config.stash.get(ten_sections_rest.JOB, None)
    if job is not None:
        job.stop()
        shutil.rmtree(job.folder, ignore_errors=True)
    if _EXIT_STATUS in config.stash:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(config.stash[_EXIT_STATUS])


_EXIT_STATUS = pytest.StashKey[int]()


@pytest.fixture(scope="module")
def local_workers():
    """Stop the local worker processes a module's batches started, at the module's end
    (`batch.shutdown_local`); modules that run batches use it (their `pytestmark`)."""
    from continuum_arm.simulation import batch

    yield
    batch.shutdown_local()


@pytest.fixture(autouse=True)
def fmpy_logger_reset():
    """After every test, fmpy's logger proxy points at fmpy's own printer again: a test's own logger
    dies with the test, and an FMU on fmpy's default callbacks would call it (`hosts.reset_fmpy_logger`)."""
    yield
    from continuum_arm.cosim.hosts import reset_fmpy_logger

    reset_fmpy_logger()


# ------------------------------------------------------------------------------------------ the FMUs

FMU_KINDS = ("pythonfmu", "standalone")   # `continuum-arm build` and `continuum-arm build --standalone`


@pytest.fixture(scope="session")
def build_arm_fmu(tmp_path_factory, table_cache):
    """build_arm_fmu(kind, n_sections=3) -> the FMU of that kind of the prototype (3 sections) or of
    ArmParameters.uniform(n_sections), built once for the session into a folder named after its kind,
    tables from the session cache."""
    from continuum_arm.fmu.builder import build_fmu
    from continuum_arm.fmu.standalone import build_standalone_fmu

    folder = tmp_path_factory.mktemp("arm_fmus")
    built: dict[tuple[str, int], Path] = {}

    def build(kind: str, n_sections: int = 3) -> Path:
        if (kind, n_sections) not in built:
            params = ArmParameters.prototype() if n_sections == 3 else ArmParameters.uniform(n_sections)
            make = {"pythonfmu": build_fmu, "standalone": build_standalone_fmu}[kind]
            with pytest.MonkeyPatch.context() as mp:
                mp.setenv(cache.CACHE_ENV, str(table_cache))  # a missing table is derived there, not in fmu_src/
                suffix = "" if n_sections == 3 else str(n_sections)
                built[kind, n_sections] = make(folder / kind / f"ContinuumArm{suffix}.fmu", params)
        return built[kind, n_sections]
    return build


@pytest.fixture(scope="session")
def payload_fmus(tmp_path_factory) -> dict[str, Path]:
    """The default payload's FMUs, built once per session: "pythonfmu" (build-payload) and "standalone"
    (build-payload --standalone)."""
    from continuum_arm.fmu.builder import build_payload_fmu
    from continuum_arm.fmu.standalone import build_payload_standalone_fmu

    folder = tmp_path_factory.mktemp("payload_fmus")
    make = {"pythonfmu": build_payload_fmu, "standalone": build_payload_standalone_fmu}
    return {kind: make[kind](folder / kind / "Payload.fmu") for kind in FMU_KINDS}


@pytest.fixture(scope="session")
def pythonfmu_fmu(build_arm_fmu) -> Path:
    """The prototype's pythonfmu FMU (fmu/slave.py over the C slave), built once for the session."""
    return build_arm_fmu("pythonfmu")


@pytest.fixture(scope="session")
def standalone_fmu(build_arm_fmu) -> Path:
    """The prototype's standalone FMU (kernel/fmi2.c over the C slave), built once for the session."""
    return build_arm_fmu("standalone")


@pytest.fixture(scope="session", params=FMU_KINDS)
def arm_fmu(request) -> Path:
    """The prototype's FMU of each kind in turn (tests about what the FMU does, whichever runs it)."""
    return request.getfixturevalue(f"{request.param}_fmu")
