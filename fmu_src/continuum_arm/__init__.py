"""Modal spatial dynamics of variable-length multisection continuum arms (Godage et al., IJRR 2016).

The public API: `ArmParameters` and `SectionParameters` (parameters), `ContinuumArm` (kinematics and
dynamics, Eq. 2-58) and `simulate` (time integration of Eq. 58).
"""
from .model.arm import ContinuumArm
from .model.parameters import ArmParameters, SectionParameters
from .simulation.integration import simulate

__all__ = ["ArmParameters", "ContinuumArm", "SectionParameters", "simulate"]
