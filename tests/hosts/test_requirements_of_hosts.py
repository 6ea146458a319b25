"""The Ecos tests' system requirement (tests/requirements_of_hosts.py) and the Makefile's `test` recipe.

Nothing is uninstalled: the check runs against fake ``ldconfig -p`` output, and the recipe runs with
stand-ins for the venv's python, `id` and `apt-get` that record how they were called.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import requirements_of_hosts as req

REPO = Path(__file__).resolve().parents[2]

LDCONFIG_WITH_TBB = """\
1234 libs found in cache `/etc/ld.so.cache'
\tlibtbbmalloc.so.2 (libc6,x86-64) => /lib/x86_64-linux-gnu/libtbbmalloc.so.2
\tlibtbb.so.12 (libc6,x86-64) => /lib/x86_64-linux-gnu/libtbb.so.12
\tlibc.so.6 (libc6,x86-64, OS ABI: Linux 3.2.0) => /lib/x86_64-linux-gnu/libc.so.6
"""
# A fresh Debian: TBB's malloc (pulled in by something else) but not libtbb.so.12, nor libtbb.so.2.
LDCONFIG_WITHOUT_TBB = """\
1233 libs found in cache `/etc/ld.so.cache'
\tlibtbbmalloc.so.2 (libc6,x86-64) => /lib/x86_64-linux-gnu/libtbbmalloc.so.2
\tlibtbb.so.2 (libc6,x86-64) => /lib/x86_64-linux-gnu/libtbb.so.2
\tlibtbb.so.12.8.bak (libc6,x86-64) => /opt/old/libtbb.so.12.8.bak
\tlibc.so.6 (libc6,x86-64, OS ABI: Linux 3.2.0) => /lib/x86_64-linux-gnu/libc.so.6
"""


def test_tbb_is_found_in_the_loaders_cache():
    assert req.tbb_missing(LDCONFIG_WITH_TBB, "") is None


def test_missing_tbb_gives_what_is_missing_and_how_to_install_it():
    why = req.tbb_missing(LDCONFIG_WITHOUT_TBB, "")
    assert why is not None
    assert "libtbb.so.12" in why and "apt-get install libtbb12" in why and "make test" in why


def test_tbb_in_a_folder_of_ld_library_path_counts(tmp_path):
    (tmp_path / "libtbb.so.12").write_bytes(b"")
    assert req.tbb_missing(LDCONFIG_WITHOUT_TBB, f"/nowhere:{tmp_path}") is None
    assert req.tbb_missing(LDCONFIG_WITHOUT_TBB, "/nowhere") is not None


def test_without_ldconfig_the_reason_says_so():
    why = req.tbb_missing(None, "")
    assert why is not None and "no ldconfig" in why


def test_missing_tbb_skips_the_ecos_tests_with_the_reason(pytester_like):
    """`requires_ecos` and ECOS_MISSING in a process whose check failed: skipped, the reason printed."""
    out = pytester_like(LDCONFIG_WITHOUT_TBB)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "2 skipped" in out.stdout and "1 passed" in out.stdout, out.stdout
    assert out.stdout.count("apt-get install libtbb12") >= 2, out.stdout  # both reasons in the summary


def test_present_tbb_runs_the_ecos_tests(pytester_like):
    out = pytester_like(LDCONFIG_WITH_TBB)
    assert "3 passed" in out.stdout and "skipped" not in out.stdout, out.stdout


@pytest.fixture
def pytester_like(tmp_path):
    """run(ldconfig_output): a small test file using the markers, run by pytest in a subprocess whose
    `ldconfig` (first on PATH) prints `ldconfig_output`."""
    (tmp_path / "bin").mkdir()
    tests = tmp_path / "tests"
    tests.mkdir()
    shutil.copy(Path(req.__file__), tests / "requirements_of_hosts.py")
    (tests / "test_uses_ecos.py").write_text(
        "import pytest\n"
        "from requirements_of_hosts import ECOS_MISSING, requires_ecos\n"
        "@requires_ecos\ndef test_marked(): pass\n"
        "def test_inside():\n    if ECOS_MISSING:\n        pytest.skip(ECOS_MISSING)\n"
        "def test_other(): pass\n", encoding="utf-8")

    def run(ldconfig_output: str) -> subprocess.CompletedProcess:
        (tmp_path / "ldconfig.out").write_text(ldconfig_output, encoding="utf-8")
        _stub(tmp_path / "bin" / "ldconfig", f'cat "{tmp_path / "ldconfig.out"}"')
        env = {**os.environ, "PATH": f"{tmp_path / 'bin'}:{os.environ['PATH']}", "LD_LIBRARY_PATH": ""}
        return subprocess.run([sys.executable, "-m", "pytest", "-ra", "-p", "no:cacheprovider", "tests"],
                              cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    return run


def _stub(path: Path, body: str) -> None:
    path.write_text(f"#!/bin/sh\n{body}\n", encoding="utf-8")
    path.chmod(0o755)


# ------------------------------------------------------------------------------ the Makefile's recipe

def test_make_n_shows_the_install_then_the_suite(tmp_path):
    make = shutil.which("make") or pytest.skip("no make")
    stamp = tmp_path / "stamp"  # newer than pyproject.toml: the venv is not (re)made
    stamp.write_text("")
    out = subprocess.run([make, "-n", "--no-print-directory", "-C", str(REPO), "test", f"STAMP={stamp}"],
                         capture_output=True, text=True, timeout=60).stdout
    assert "tests/requirements_of_hosts.py" in out, out
    assert ("apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libtbb12" in out), out
    assert out.strip().endswith("-m pytest -n auto --dist loadfile"), out


@pytest.fixture
def make_test(tmp_path):
    """run(check_rc, uid, apt_rc=0, with_apt=True, pytest_rc=0, apt_installs=False) -> (exit code, output,
    calls): the Makefile's `test` recipe with stand-ins: the venv's python (the check exits check_rc, or
    0 once apt_installs made the install work; pytest exits pytest_rc), `id -u` (uid) and `apt-get`
    (apt_rc; left off PATH if not with_apt)."""
    make = shutil.which("make") or pytest.skip("no make")
    bin_dir, tools, log = tmp_path / "venv_bin", tmp_path / "tools", tmp_path / "calls.txt"
    bin_dir.mkdir()
    tools.mkdir()
    installed = tmp_path / "installed"  # made by the stand-in apt-get install: the check passes from then on
    _stub(bin_dir / "python", f'echo "python $*" >> "{log}"\n'
          f'case "$1" in tests/requirements_of_hosts.py) [ -e "{installed}" ] && exit 0\n'
          '    echo "check: missing"; exit "$CHECK_RC";; esac\n'
          'exit "$PYTEST_RC"')
    _stub(tools / "id", '[ "$1" = -u ] && echo "$FAKE_UID"')
    stamp = tmp_path / "stamp"
    stamp.write_text("")

    def run(check_rc: int, uid: int, apt_rc: int = 0, with_apt: bool = True, pytest_rc: int = 0,
            apt_installs: bool = False):
        apt = tools / "apt-get"
        if with_apt:
            make_it = f'[ "$1" = install ] && : > "{installed}"\n' if apt_installs else ""
            _stub(apt, f'echo "apt-get $* DEBIAN_FRONTEND=$DEBIAN_FRONTEND" >> "{log}"\n{make_it}exit "$APT_RC"')
        elif apt.exists():
            apt.unlink()
        log.write_text("")
        env = {"PATH": str(tools), "CHECK_RC": str(check_rc), "FAKE_UID": str(uid), "APT_RC": str(apt_rc),
               "PYTEST_RC": str(pytest_rc)}  # PATH: the stand-ins only (make runs /bin/sh)
        proc = subprocess.run([make, "--no-print-directory", "-C", str(REPO), "test", f"BIN={bin_dir}",
                               f"STAMP={stamp}"], env=env, capture_output=True, text=True, timeout=60)
        return proc.returncode, proc.stdout + proc.stderr, log.read_text().splitlines()
    return run


def test_make_test_installs_tbb_as_root_with_apt_and_checks_again(make_test):
    code, out, calls = make_test(check_rc=1, uid=0)  # the stand-in check fails again after the install
    assert code == 0 and "make test: the Ecos tests will be skipped" in out, out
    assert calls == ["python tests/requirements_of_hosts.py",
                     "apt-get update -qq DEBIAN_FRONTEND=",
                     "apt-get install -y -qq libtbb12 DEBIAN_FRONTEND=noninteractive",
                     "python tests/requirements_of_hosts.py",
                     "python -m pytest -n auto --dist loadfile"], calls


def test_make_test_as_root_installs_tbb_and_then_runs_everything(make_test):
    code, out, calls = make_test(check_rc=1, uid=0, apt_installs=True)
    assert code == 0 and "skipped" not in out, out
    assert calls == ["python tests/requirements_of_hosts.py",
                     "apt-get update -qq DEBIAN_FRONTEND=",
                     "apt-get install -y -qq libtbb12 DEBIAN_FRONTEND=noninteractive",
                     "python tests/requirements_of_hosts.py",
                     "python -m pytest -n auto --dist loadfile"], calls


def test_make_test_runs_the_suite_when_apt_fails(make_test):
    code, out, calls = make_test(check_rc=1, uid=0, apt_rc=100)
    assert code == 0 and "apt-get failed; the Ecos tests will be skipped" in out, out
    assert calls == ["python tests/requirements_of_hosts.py", "apt-get update -qq DEBIAN_FRONTEND=",
                     "python -m pytest -n auto --dist loadfile"], calls  # update failed: no install, no second check


@pytest.mark.parametrize("uid, with_apt", [(1000, True), (0, False)])
def test_make_test_without_root_or_apt_runs_the_suite_without_installing(make_test, uid, with_apt):
    code, out, calls = make_test(check_rc=1, uid=uid, with_apt=with_apt)
    assert code == 0 and "not root with apt-get" in out and "check: missing" in out, out
    assert calls == ["python tests/requirements_of_hosts.py", "python -m pytest -n auto --dist loadfile"], calls


def test_make_test_with_tbb_present_installs_nothing_and_keeps_pytests_status(make_test):
    code, out, calls = make_test(check_rc=0, uid=0, pytest_rc=3)
    assert calls == ["python tests/requirements_of_hosts.py", "python -m pytest -n auto --dist loadfile"], calls
    assert code != 0, out  # the suite's failure is make's
