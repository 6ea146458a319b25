"""What the FMU tests share, in one place: the FMI 2.0 statuses, `Instance` (one FMU instance driven
through fmpy's FMU2Slave, its log kept), the FMU Compliance Checker's path, the environment of the native
hosts, and the finishing of a host run in a child process."""
from __future__ import annotations

import functools
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.simulation import instantiate_fmu

TESTS_DIR = HERE = Path(__file__).resolve().parent   # tests/: the shared helpers, the C hosts among them
FMI2_OK, FMI2_WARNING, FMI2_DISCARD, FMI2_ERROR, FMI2_FATAL = 0, 1, 2, 3, 4
FMI2_LAST_SUCCESSFUL_TIME = 2  # fmi2StatusKind fmi2LastSuccessfulTime
H = 1.0 / 30.0                 # s, the paper's 30 Hz output rate (Sec. 4.1), the default step
# The FMU Compliance Checker (FMU_CHECKER, or the team's tools beside the checkout).
CHECKER = Path(os.environ.get("FMU_CHECKER") or HERE.parent.parent / "shared" / "tools" / "fmuchk" / "fmuCheck.linux64")
CLEAN_ENV = {"PATH": "/usr/bin:/bin", "LANG": "C.UTF-8"}   # what a native host runs with: no Python's
HIDE_PYTHON = HERE / "hide_python.sh"   # runs a command where no Python is reachable (a mount namespace)
PAYLOAD_STEP = 1e-3                     # s, communication step of the payload FMUs' runs
PAYLOAD_WEIGHT_Z = -0.05 * 9.81         # N, the default payload's weight on the tip
HOST_TIMEOUT = 600                      # s, for a host run in a child process (the `ecos` program compiles first)


@functools.lru_cache(maxsize=None)
def unpacked(fmu: str):
    return read_model_description(fmu), extract(fmu)


# fmpy's logger proxy (fmpy.logging.addLoggerProxy) keeps one global target, the last Python logger given
# to instantiate_fmu, for every FMU of the process, also those on fmpy's default callbacks: a logger that
# is garbage collected while an FMU may still log crashes the process at that FMU's next message (and
# this FMU's warnings and errors reach the host without debug logging). So every Instance stays alive.
_ALIVE: list["Instance"] = []


class Instance:
    """One FMU2Slave instance with its log; `step` returns the FMI status instead of raising.
    debug_logging=False: as a host that did not ask for debug logging."""

    def __init__(self, fmu: Path, start_values: dict[str, float] | None = None, initialize: bool = True,
                 debug_logging: bool = True):
        _ALIVE.append(self)
        self.md, unzipdir = unpacked(str(fmu))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self.logs: list[tuple[int, str]] = []
        self.fmu = instantiate_fmu(unzipdir, self.md, "CoSimulation", debug_logging=debug_logging,
                                   logger=self._log)
        self.t = 0.0
        self.init_status = FMI2_OK   # of exitInitializationMode: fmi2Error when the parameters were refused
        if initialize:
            self.init(start_values or {})

    def _log(self, component, instance_name, status, category, message):
        self.logs.append((int(status), message.decode("utf-8", "replace")))

    def init(self, start_values: dict[str, float], t0: float = 0.0) -> None:
        self.fmu.setupExperiment(startTime=t0)
        self.set(start_values)
        self.fmu.enterInitializationMode()
        try:
            self.fmu.exitInitializationMode()
        except FMICallException as err:   # the refusal is in the log; every doStep is then discarded
            self.init_status = err.status
        self.t = t0

    def set(self, values: dict[str, float]) -> None:
        if values:
            self.fmu.setReal([self.vr[k] for k in values], [float(x) for x in values.values()])

    def get(self, names) -> np.ndarray:
        return np.array(self.fmu.getReal([self.vr[k] for k in names]))

    def all_outputs(self) -> np.ndarray:
        return self.get(self.outputs)

    def step(self, h: float = H) -> int:
        try:
            self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
        except FMICallException as err:
            return err.status
        self.t += h
        return FMI2_OK

    def run(self, n: int, inputs: dict[str, float] | None = None, h: float = H) -> np.ndarray:
        """n steps with the inputs set before the first; the outputs after each step, (n, n_outputs)."""
        self.set(inputs or {})
        rows = []
        for _ in range(n):
            assert self.step(h) == FMI2_OK, self.errors()
            rows.append(self.all_outputs())
        return np.array(rows)

    def errors(self) -> str:
        return "\n".join(m for s, m in self.logs if s >= FMI2_WARNING)

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()




def finish_host(proc: subprocess.Popen, host: str, folder: Path) -> dict[str, np.ndarray]:
    """The arrays a host run in a child process (writing folder/run.npz, its log folder/log.txt) left;
    the test fails with the log's tail when it times out or exits with an error."""
    try:
        proc.wait(timeout=HOST_TIMEOUT)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        pytest.fail(f"{host}: no result within {HOST_TIMEOUT} s:\n{log_tail(folder / 'log.txt')}")
    assert proc.returncode == 0, f"{host} exited with {proc.returncode}:\n{log_tail(folder / 'log.txt')}"
    with np.load(folder / "run.npz") as data:
        return {k: data[k] for k in data.files}


def log_tail(path: Path, n: int = 6000) -> str:
    return path.read_text(errors="replace")[-n:]
