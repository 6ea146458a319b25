"""The source checkout the package runs from, if it does (an editable install of the repository).

Only developer commands use it: re-creating the tracked cross-check files of the scenarios and taking
older commits from git for the benchmarks' baselines. An installed package has no checkout; those
commands then say so instead of writing into the installed package or reading a layout that is not there.
"""
from __future__ import annotations

import subprocess
import tarfile
from io import BytesIO
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
MARKERS = ("pyproject.toml", ".git")  # at the root of the repository, which holds the package in fmu_src/


def source_checkout() -> Path | None:
    """The root of the repository the package is imported from, or None for an installed package."""
    root = PACKAGE_DIR.parents[1]
    return root if all((root / marker).exists() for marker in MARKERS) else None


def require_checkout(what: str) -> Path:
    """`source_checkout()`, or a ValueError saying that `what` needs one."""
    root = source_checkout()
    if root is None:
        raise ValueError(f"{what} needs a source checkout of the repository (an editable install, "
                         f"pip install -e ., with {' and '.join(MARKERS)} at its root); the package here "
                         f"({PACKAGE_DIR}) is installed")
    return root


def extract_commit(rev: str, paths: list[str], folder: Path) -> Path:
    """The files `paths` of commit `rev` of the source checkout, extracted into `folder` (git archive);
    a ValueError with the reason when there is no checkout or git fails."""
    root = require_checkout(f"commit {rev}, taken from git,")
    try:
        archive = subprocess.run(["git", "-C", str(root), "archive", rev, *paths], capture_output=True,
                                 check=True).stdout
    except (OSError, subprocess.CalledProcessError) as err:
        raise ValueError(f"git archive {rev} failed ({err})") from err
    with tarfile.open(fileobj=BytesIO(archive)) as tar:
        tar.extractall(folder, filter="data")
    return folder
