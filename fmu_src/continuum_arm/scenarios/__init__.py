"""The paper's experiments as scenarios that drive the FMU through fmpy (Sec. 4.4, 5.3-5.6).

Layer "scenarios" of docs/design.md: everything here talks to the built FMU through `fmpy.simulate_fmu`, never
to the library's `simulate`. The library's kinematics and statics are used only to post-process FMU
results: the backbone of the arm is drawn from the FMU's q outputs (`ContinuumArm.slice_pose`) and the
static equilibrium G(q) + K(q) q = tau is checked at the end of every input step.

A scenario is data (`Scenario`, one small file per scenario in ``scenarios/NAME.py`` at the repository
root, defining ``SCENARIO``). `run_scenario(name)` simulates it and writes ``results/NAME/`` (result CSV,
figures, summary); `write_references(names)` writes the FMI cross-check files of ``data/``
(``python -m continuum_arm.scenarios --write-references [NAME ...]``); `check_scenarios(names)`
re-simulates from them and compares with fmpy's cross-check epsilon band.

Modules:

- `definitions`: `Event`, `Scenario`, random inputs and start poses, `load_scenario` of scenarios/NAME.py.
- `runner`: the FMU through fmpy (built when stale, inputs, simulation in a worker process, CSVs).
- `analysis`: post-processing of results (tips, settling, static equilibrium residuals).
- `figures`: the tips over time, the arm in 3D at several instants, the GIF.
- `runs`: `run`, `run_scenario` and the command line of a scenario file (`main`).
- `crosscheck`: the cross-check files of data/ (`write_references`, `check_scenarios`) and
  ``python -m continuum_arm.scenarios``.

Naming: FMI names are 1-based (``p[9]`` is actuator 3 of section 3, the paper's l33); Python indices are
0-based (docs/design.md).
"""
from .crosscheck import VariableCheck, check_scenario, check_scenarios, compare, write_references
from .definitions import (Event, Scenario, held, load_scenario, random_force_events, random_start_pose,
                          scenario_names)
from .runner import FMUSimulationError, input_table, simulate
from .runs import main, run, run_scenario, run_with_options

__all__ = [
    "Event",
    "FMUSimulationError",
    "Scenario",
    "VariableCheck",
    "check_scenario",
    "check_scenarios",
    "compare",
    "held",
    "input_table",
    "load_scenario",
    "main",
    "random_force_events",
    "random_start_pose",
    "run",
    "run_scenario",
    "run_with_options",
    "scenario_names",
    "simulate",
    "write_references",
]
