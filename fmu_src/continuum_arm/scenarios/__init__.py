"""The paper's experiments as scenarios that drive the FMU through fmpy (Sec. 4.4, 5.3-5.6).

Everything here talks to the built FMU through `fmpy.simulate_fmu`, never
to the library's `simulate`. The library's kinematics and statics are used only to post-process FMU
results: the backbone of the arm is drawn from the FMU's q outputs (`ContinuumArm.slice_pose`) and the
static equilibrium G(q) + K(q) q = tau is checked at the end of every input step.

A scenario is data (`Scenario`, one small file per scenario, ``scenarios/NAME.py`` of the repository,
installed as the package ``continuum_arm.scenarios.catalog``, defining ``SCENARIO``; a file of one's own
is given by its path). `run_scenario(name)` simulates it and writes ``results/NAME/`` (result CSV,
figures, summary) in the working directory, its FMUs in ``build/`` there; `check_scenarios(names)`
re-simulates from the FMI cross-check files of ``data/`` (installed as
``continuum_arm.scenarios.references``) and compares with fmpy's cross-check epsilon band;
`write_references(names)` re-creates those files, in a source checkout only (``python -m
continuum_arm.scenarios --write-references [NAME ...]``).

Modules:

- `definitions`: `InputEvent`, `Scenario`, random inputs and start poses, `load_scenario` of scenarios/NAME.py.
- `runner`: the FMU through fmpy (built when stale, inputs, simulation in a worker process, CSVs).
- `analysis`: post-processing of results (tips, settling, static equilibrium residuals).
- `figures`: the tips over time, the arm in 3D at several instants, the GIF.
- `runs`: `run`, `run_scenario` and the command line of a scenario file (`main`).
- `crosscheck`: the cross-check files of data/ (`write_references`, `check_scenarios`) and
  ``python -m continuum_arm.scenarios``.

Naming: FMI names are 1-based (``p[9]`` is actuator 3 of section 3, the paper's l33); Python indices are
0-based.

Layers it may import: model, simulation, fmu, cosim.
"""
from .crosscheck import VariableCheck, check_scenario, check_scenarios, compare, write_references
from .definitions import (InputEvent, Scenario, held, load_scenario, random_force_events, random_start_pose,
                          scenario_names)
from .runner import FMUSimulationError, input_table, run_fmu
from .runs import main, run, run_scenario, run_with_options

__all__ = [
    "InputEvent",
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
    "run_fmu",
    "write_references",
]
