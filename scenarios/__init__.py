"""The scenario catalog: one file NAME.py per scenario, each defining a module-level ``SCENARIO`` named
NAME (`continuum_arm.scenarios.Scenario`). `continuum_arm.scenarios.scenario_names` lists them and
`load_scenario(NAME)` loads one; ``continuum-arm scenario NAME`` runs it. A file added here appears in
every scenario list of the command line."""
