"""What the tests that run Ecos need beyond pip, checked once: one condition for the tests and `make test`.

Ecos (ecospy's `ecos` program and its libecosc.so, which `import ecospy` loads) links Intel TBB,
``libtbb.so.12``, which no wheel ships: Debian's and Ubuntu's package libtbb12. Without it `import
ecospy` raises OSError and `ecos` does not start, so those tests are skipped with the reason
(`requires_ecos`; inside a test: ``if ECOS_MISSING: pytest.skip(ECOS_MISSING)``). `make test`
installs the package first when it can (root with apt-get, as CI is: .ci/run). The library is looked
up as the dynamic loader would find it: in ``ldconfig -p`` (the loader's cache) or in a folder of
LD_LIBRARY_PATH.

As a script (the Makefile's `test` recipe): ``python tests/requirements_of_hosts.py`` prints what is
missing and exits 1 if libtbb.so.12 is missing (apt-get can help), 0 otherwise.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from importlib.util import find_spec
from pathlib import Path

TBB = "libtbb.so.12"
TBB_PACKAGE = "libtbb12"   # Debian, Ubuntu
INSTALL = f"apt-get install {TBB_PACKAGE}"
LDCONFIG_DIRS = ("/sbin", "/usr/sbin")  # not on a non-root user's PATH on Debian


def ldconfig_cache() -> str | None:
    """The output of ``ldconfig -p`` (the libraries the dynamic loader's cache knows), None without ldconfig."""
    program = shutil.which("ldconfig") or next(
        (str(Path(d) / "ldconfig") for d in LDCONFIG_DIRS if os.access(Path(d) / "ldconfig", os.X_OK)), None)
    if program is None:
        return None
    try:
        return subprocess.run([program, "-p"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return None


def has_library(soname: str, cache: str | None, ld_library_path: str = "") -> bool:
    """Whether the dynamic loader finds `soname`: a line of `cache` (``ldconfig -p``) or a file in a folder
    of `ld_library_path`."""
    if cache and re.search(rf"^\s*{re.escape(soname)}\s", cache, re.MULTILINE):
        return True
    return any(folder and (Path(folder) / soname).is_file() for folder in ld_library_path.split(":"))


_RUN_LDCONFIG = object()  # the default of `cache`: ask ldconfig


def tbb_missing(cache=_RUN_LDCONFIG, ld_library_path: str | None = None) -> str | None:
    """Why Ecos cannot load TBB (what is missing, how to install it), or None if it can.

    `cache` is the ``ldconfig -p`` output (None: no ldconfig; default: ldconfig's), `ld_library_path`
    the variable (default: this process's)."""
    if cache is _RUN_LDCONFIG:
        cache = ldconfig_cache()
    if ld_library_path is None:
        ld_library_path = os.environ.get("LD_LIBRARY_PATH", "")
    if has_library(TBB, cache, ld_library_path):
        return None
    where = "ldconfig -p" if cache is not None else "LD_LIBRARY_PATH (no ldconfig on this machine)"
    return (f"Ecos needs Intel TBB, {TBB}, which {where} does not list: install it with `sudo {INSTALL}` "
            f"(Debian/Ubuntu; `make test` does this when run as root), see docs/hosts.md")


def ecos_missing(cache=_RUN_LDCONFIG, ld_library_path: str | None = None) -> str | None:
    """Why the tests that run Ecos cannot run here, or None if they can."""
    if find_spec("ecospy") is None:
        return "ecospy is not installed: pip install -e '.[test]' (make test does this)"
    return tbb_missing(cache, ld_library_path)


ECOS_MISSING = ecos_missing()  # checked once per process


def requires_ecos(test):
    """Decorator: skip the test, with the reason, when Ecos cannot run here."""
    import pytest

    return pytest.mark.skipif(ECOS_MISSING is not None, reason=ECOS_MISSING or "")(test)


if __name__ == "__main__":
    why = tbb_missing()
    if why:
        print(f"make test: {why}")
    sys.exit(1 if why else 0)
