"""The FMI cross-check files of the scenarios (NAME_in.csv, NAME_ref.csv, NAME_ref.opt; README.md says
how they are made): installed as the package data of continuum_arm.scenarios.references."""
