"""The FMU layer: the FMI 2.0 co-simulation slave and its builder.

- `variables`: the table of every FMU variable of the arm, the single source of truth for its interface;
  `payload_slave`: the payload FMU's.
- `slave`: the pythonfmu slave of both FMUs, `ContinuumArmSlave`, over their C slaves (imports pythonfmu
  and ctypes only: it is the FMUs' slave module, which their entry module imports).
- `standalone`: `build_standalone_fmu`, `build_payload_standalone_fmu`, the model files of the C slaves,
  the compiled libraries.
- `builder`: `build_fmu(output, params, order)`, `build_payload_fmu` (imports pythonfmu's builder);
  loader.c, the Linux loader of the pythonfmu FMUs.
- `controller_slave`: the variables of the tracking controller's FMU.
- `platforms`: the win64 binaries of the standalone FMU, cross-compiled with MinGW-w64.

The slaves in C and the FMI layer of the standalone FMUs (slave.c, payload_slave.c, controller_slave.c,
fmi2.c) are in `kernel`, with the rest of the C.

Nothing is imported here eagerly, so that `continuum_arm.fmu.variables` works without pythonfmu;
``from continuum_arm.fmu import build_fmu`` imports the builder on first use.

Layers it may import: model, tables, kernel, simulation.
"""
from __future__ import annotations

__all__ = ["build_fmu"]


def __getattr__(name: str):
    if name == "build_fmu":
        from .builder import build_fmu

        return build_fmu
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
