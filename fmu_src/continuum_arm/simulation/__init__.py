"""Time integration of Eq. 58.

- `integration`: one integrator interface with SUNDIALS CVODE (compiled) and scipy's solvers behind it,
  inputs held per communication step, `ArmSimulator` and `simulate`.
- `coupled`: the arm and a payload in one ODE, the monolithic reference of the two-FMU system.
- `batch`: many simulations at once (local worker processes, a Dask cluster, any executor).

Layers it may import: model, kernel.
"""
