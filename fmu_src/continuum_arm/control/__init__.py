"""Control design around the arm.

- `design`: inverse statics (`pressures_for`, `pressures_along`) and the linear model at a rest pose
  (`linearize`, `modes`).
- `workspace`: the reachable workspace, the section tips at rest for sampled pressures.
- `tracking`: closed-loop tip tracking, a controller FMU steering the arm FMU, run by the engines.

Layers it may import: model, simulation, fmu, cosim.
"""
