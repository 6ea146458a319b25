"""``python -m continuum_arm.scenarios --write-references [NAME ...]`` or ``--check [NAME ...]``."""
import sys

if __name__ == "__main__":
    # Run through the imported module, so that the scenario files' `Scenario` is the package's class.
    from continuum_arm.scenarios.crosscheck import references_cli

    sys.exit(references_cli())
