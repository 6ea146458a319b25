"""The arm's model: its parameters, its kinematics and dynamics, the actuators, statics and the payload.

- `parameters`: section and arm parameters, the paper's prototype (Sec. 4.1, 4.3), JSON, validation.
- `actuation`: the tanh stiffness law (Sec. 4.3), pressure to force, the pressure rate limiter (Sec. 5.1).
- `kinematics`: curve-parametric and modal section HTMs (Appendix A.1, A.2), forward kinematics (Eq. 2, 57).
- `arm`: `ContinuumArm`, the public model API (Eq. 2-58) over the compiled kernel.
- `statics`: the static equilibrium of Eq. 58 under actuator forces, pressures and tip forces.
- `payload`: the equations of a point mass on a spring-damper below the arm's tip.
- `brute_force`: the brute-force dynamics, the independent oracle of the tests and the benchmark.

Layers it may import: kernel, tables.
"""
