"""The passive 10-section arm (the scenario ten_sections) through its FMU with fmpy until it is at rest.

Its swing decays at only ~0.027 1/s in energy, so this takes REST_HORIZON s of simulated time and
about 4 minutes of wall time. conftest.py starts it in a background process when the suite starts
(when `TEST_NAME` is collected), on the machine's second core, and `test_scenarios` reads its result.
Run alone: ``python tests/ten_sections_rest.py FOLDER`` writes FOLDER/result.npy.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REST_HORIZON = 240.0         # s: the arm settles (2 % band) at ~195 s
OUTPUT_INTERVAL = 0.1        # s
TEST_NAME = "test_ten_section_arm_comes_to_rest"
JOB = pytest.StashKey["Job"]()


class Job:
    """The background run: its process, its folder and its log."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.log = folder / "log.txt"
        with open(self.log, "w") as log:
            self.process = subprocess.Popen([sys.executable, __file__, str(folder)], stdout=log,
                                            stderr=subprocess.STDOUT)

    def result(self, timeout: float):
        """The fmpy result, once the run has finished; AssertionError with the log if it failed."""
        import numpy as np

        code = self.process.wait(timeout=timeout)
        assert code == 0, f"the background run failed ({code}):\n{self.log.read_text()[-3000:]}"
        return np.load(self.folder / "result.npy")

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.kill()


def main(folder: Path) -> None:
    import numpy as np

    from continuum_arm import ArmParameters
    from continuum_arm.fmu.builder import build_fmu
    from continuum_arm.scenarios import definitions, runner

    scenario = definitions.load_scenario("ten_sections")
    fmu = build_fmu(folder / "ContinuumArm10.fmu", ArmParameters.uniform(scenario.n_sections))
    result = runner.run_fmu(scenario, fmu, stop_time=REST_HORIZON, output_interval=OUTPUT_INTERVAL,
                             progress=False)
    np.save(folder / "result.npy", result)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
