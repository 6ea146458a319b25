"""Identification of arm parameters from recorded step responses, and sweeps over scenarios.

- `identify`: weighted nonlinear least squares of simulated against measured tips (Sec. 4.3).
- `fit_verdict`: the verdict on a fit: converged, explains the data, determines the parameters.
- `stepdata`: the CSV files of recorded step responses.
- `tunable`: arm parameters by name, as the fit and the sweeps address them.
- `sweep`: parameter and input sweeps over a scenario, one table of outcomes.

Layers it may import: model, simulation, fmu, cosim, scenarios.
"""
