"""Modal spatial dynamics of variable-length multisection continuum arms (Godage et al., IJRR 2016).

The public API: `ArmParameters` and `SectionParameters` (parameters), `ContinuumArm` (kinematics and
dynamics, Eq. 2-58) and `simulate` (time integration of Eq. 58).

The package is in layers, one subpackage each, whose docstring says what it holds and, on its line
"Layers it may import:", which other layers it imports (tests/model/test_layers.py holds every module to
it): `kernel` (the C and its ctypes binding), `tables` (the modal tables), `model`, `simulation`, `fmu`,
`cosim` (FMI hosts and engines), `scenarios`, `control`, `identification` and `tools` (developer
commands, which only `cli` imports). Beside them: `cli`, the command line (imports every layer), and
the shared helpers, which import no layer: `plotting` (what the figures share), `checkout` (the source
checkout) and `names` (the task frame's axes and the FMU variable names built from them).

Shared by every layer: plotting, checkout, names.
"""
from .model.arm import ContinuumArm
from .model.parameters import ArmParameters, SectionParameters
from .simulation.integration import simulate

__all__ = ["ArmParameters", "ContinuumArm", "SectionParameters", "simulate"]
