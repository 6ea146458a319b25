"""The standalone FMU for Windows (`continuum-arm build --standalone --platforms linux64,win64`;
fmu/platforms.py, kernel/platform.h): binaries/win64 cross-compiled with MinGW-w64 and run under Wine as
a Windows host loads it. One script of FMI calls is replayed by the suite's replay host
(tests/fmi2_replay.c) compiled for Linux on binaries/linux64 and cross-compiled for Windows on
binaries/win64 under wine64; the two transcripts give the same statuses and messages, word for word, and
the same numbers (TIP_TOL; they are bitwise equal where the C library functions are: platform_win_math.c).

Needs x86_64-w64-mingw32-gcc (Debian: gcc-mingw-w64-x86-64) and wine64 (Debian: wine64; .ci/run
installs both); the tests that need one are skipped, saying which, where it is missing. One Wine prefix
serves the module, in a temporary folder; it is made (~25 s, Wine's first start) while the FMU builds.
"""
from __future__ import annotations

import math
import os
import random
import re
import shutil
import subprocess
import urllib.parse
import zipfile
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")

from fmpy.validation import validate_fmu  # noqa: E402

from continuum_arm import ArmParameters, cli  # noqa: E402
from continuum_arm.kernel import binding  # noqa: E402
from continuum_arm.fmu import builder, platforms, standalone  # noqa: E402
from continuum_arm.scenarios import definitions  # noqa: E402

from fmi_helpers import TESTS_DIR  # noqa: E402

TIP_TOL = 1e-9                # m, win64 against linux64
H = 1.0 / 30.0                # s, the communication step
PLANAR_STOP = 4.0             # s of planar_bending: two pressure steps
TEN_SECTIONS_STOP = 1.0       # s of ten_sections, a short stretch of its swing
SEQUENCES, CALLS = 60, 14     # random call sequences
MATH_SAMPLES = 1_000_000      # arguments of exp and hypot against the C library
WINE = next((p for p in (shutil.which("wine64"), "/usr/lib/wine/wine64") if p and os.access(p, os.X_OK)), None)
NO_FMA_GLIBC = "glibc.cpu.hwcaps=-AVX2,-FMA,-FMA4"   # GLIBC_TUNABLES: the C library's exp without fma


def _need_mingw() -> None:
    if not shutil.which(platforms.MINGW_PREFIX + "gcc"):
        pytest.skip(f"no MinGW-w64 cross compiler ({platforms.MINGW_PREFIX}gcc): apt-get install "
                    f"{platforms.MINGW_PACKAGE} (.ci/run does)")


class Wine:
    """A Wine prefix of its own, made in the background when created; `run` waits for it."""

    def __init__(self, folder: Path):
        self.env = {"WINEPREFIX": str(folder / "prefix"), "WINEDEBUG": "-all", "WINEDLLOVERRIDES": "mscoree,mshtml=",
                    "PATH": "/usr/bin:/bin", "HOME": str(folder), "LANG": "C.UTF-8"}
        self.boot = subprocess.Popen([WINE, "wineboot", "--init"], env=self.env, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)

    def run(self, exe: Path, args: list[str], script: str, cwd: Path, disabled: str = "") -> str:
        """The output of `exe` under Wine; `disabled`: Wine's DLLs to leave out (e.g. "vcruntime140")."""
        assert self.boot.wait(timeout=300) == 0, "wineboot --init failed"
        env = {**self.env, "WINEDLLOVERRIDES": f"{self.env['WINEDLLOVERRIDES']};{disabled}=d"} if disabled else self.env
        run = subprocess.run([WINE, str(exe), *args], input=script, env=env, cwd=cwd, capture_output=True,
                             text=True, timeout=300)
        assert run.returncode == 0, run.stderr[-3000:]
        return run.stdout

    def close(self) -> None:
        self.boot.wait(timeout=300)
        wineserver = Path(WINE).with_name("wineserver")
        if wineserver.exists():
            subprocess.run([str(wineserver), "-k"], env=self.env, timeout=60)


@pytest.fixture(scope="module")
def wine(tmp_path_factory):
    if WINE is None:
        pytest.skip("no wine64: apt-get install wine64 (.ci/run does)")
    _need_mingw()
    w = Wine(tmp_path_factory.mktemp("wine"))
    yield w
    w.close()


@pytest.fixture(scope="module")
def fmu(tmp_path_factory, table_cache, request) -> Path:
    """The prototype's two-platform FMU (the Wine prefix, when Wine is there, is made meanwhile)."""
    _need_mingw()
    if WINE is not None:
        request.getfixturevalue("wine")
    with pytest.MonkeyPatch.context() as mp:
        from continuum_arm.tables import cache

        mp.setenv(cache.CACHE_ENV, str(table_cache))
        return standalone.build_standalone_fmu(tmp_path_factory.mktemp("win64") / "ContinuumArm.fmu",
                                               ArmParameters.prototype(), platforms=("linux64", "win64"))


@pytest.fixture(scope="module")
def unpacked(fmu, tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("unpacked")
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
    for so in (folder / "binaries" / "linux64").iterdir():
        so.chmod(0o755)
    return folder


@pytest.fixture(scope="module")
def hosts(tmp_path_factory) -> dict[str, Path]:
    """tests/fmi2_replay.c for linux64 (cc) and win64 (MinGW-w64), in a folder of their own."""
    _need_mingw()
    folder = tmp_path_factory.mktemp("hosts")
    source = str(TESTS_DIR / "fmi2_replay.c")
    out = {"linux64": folder / "fmi2_replay", "win64": folder / "fmi2_replay.exe"}
    flags = ["-O1", "-std=gnu11", "-Wall", f"-I{standalone.fmi2_headers()}"]
    subprocess.run([builder.c_compiler(), *flags, "-o", str(out["linux64"]), source, "-ldl"], check=True)
    subprocess.run([platforms.mingw_tool("gcc"), *flags, "-o", str(out["win64"]), source], check=True)
    return out


def _uri(folder: Path, windows: bool) -> str:
    """The file: URI of `folder` as a host on that platform passes it (Wine's drive Z: is /)."""
    path = urllib.parse.quote(str(folder.resolve()))
    return f"file:///Z:{path}" if windows else f"file://{path}"


def replay(platform: str, hosts, unpacked: Path, script: list[str], wine=None, resources=None, cwd=None) -> list[str]:
    """The transcript of `script` (lines of fmi2_replay commands; RESOURCES stands for the resources URI)
    run on binaries/<platform> of `unpacked`, from a working folder that is not the binary's."""
    windows = platform == "win64"
    uri = _uri(resources or unpacked / "resources", windows)
    text = "".join(line.replace("RESOURCES", uri) + "\n" for line in script)
    library = unpacked / "binaries" / platform / ("ContinuumArm.dll" if windows else "ContinuumArm.so")
    cwd = cwd or hosts[platform].parent
    if windows:
        return wine.run(hosts["win64"], [f"Z:{library}"], text, cwd).splitlines()
    run = subprocess.run([str(hosts["linux64"]), str(library)], input=text, cwd=cwd, capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    return run.stdout.splitlines()


def both(hosts, unpacked, wine, script, **kw) -> tuple[list[str], list[str], float]:
    """The linux64 and win64 transcripts of `script`, checked line for line: the same commands, statuses
    and messages, the numbers within TIP_TOL. Returns both and the largest difference of a number."""
    a = replay("linux64", hosts, unpacked, script, **kw)
    b = replay("win64", hosts, unpacked, script, wine=wine, **kw)
    assert len(a) == len(b), (len(a), len(b), a[-3:], b[-3:])
    worst = 0.0
    for x, y in zip(a, b):
        if x.startswith("= get ") and y.startswith("= get "):
            u, v = x.split(), y.split()
            assert u[:3] == v[:3], (x, y)
            diff = np.abs(np.array(u[3:], float) - np.array(v[3:], float))
            assert np.array_equal(np.isnan(diff), np.isnan(np.array(u[3:], float))), (x, y)
            worst = max(worst, float(np.nanmax(diff, initial=0.0)))
        else:
            assert x == y
    assert worst <= TIP_TOL, worst
    return a, b, worst


def _vr() -> dict[str, int]:
    return binding.Slave(standalone.model_file(ArmParameters.prototype())).vr


def _outputs(n_sections: int) -> list[int]:
    from continuum_arm.fmu import variables

    return [k for k, v in enumerate(variables.variables(n_sections)) if v.causality == variables.OUTPUT]


def _values(line: str) -> np.ndarray:
    assert line.startswith("= get 0 "), line
    return np.array(line.split()[3:], float)


def scenario_script(name: str, stop: float, n_sections: int) -> list[str]:
    """The scenario's start values and input events through an instance, every output after every step."""
    from continuum_arm.fmu import variables

    scenario = definitions.load_scenario(name)
    vr = {v.name: k for k, v in enumerate(variables.variables(n_sections))}
    outputs = " ".join(map(str, _outputs(n_sections)))
    script = ["instantiate arm RESOURCES", "setup 0.0"]
    script += [f"set {vr[k]}={v!r}" for k, v in scenario.start_values.items()]
    script += ["enter", "exit", f"get {outputs}"]
    events = sorted(scenario.events, key=lambda e: e.time)
    for k in range(round(stop / H)):
        t = k * H
        changes = [e for e in events if e.time <= t + 1e-9]   # from the first communication point at or after it
        events = events[len(changes):]
        if changes:
            script.append("set " + " ".join(f"{vr[e.input]}={e.value!r}" for e in changes))
        script += [f"step {t!r} {H!r}", f"get {outputs}"]
    return script + ["terminate", "free"]


# --------------------------------------------------------------------------------- the FMU itself

def test_the_fmu_validates_and_lists_both_platforms(fmu):
    """FMI 2.0 has no platform list in the XML: a tool finds a platform by binaries/<platform>/<id>.<ext>,
    for the modelIdentifier of <CoSimulation>; fmpy's `info` and `platforms` report both."""
    assert validate_fmu(str(fmu)) == []
    assert fmpy.supported_platforms(str(fmu)) == ["linux64", "win64"]
    md = fmpy.read_model_description(str(fmu))
    assert md.coSimulation.modelIdentifier == "ContinuumArm" and md.modelExchange is None
    from fmpy.util import fmu_info

    assert re.search(r"Platforms\s+linux64, win64\n", fmu_info(str(fmu)))


def test_the_dll_needs_only_windows_and_ships_its_sundials(unpacked):
    """The DLL imports kernel32 and msvcrt only (SUNDIALS delay-loaded), exports the fmi2 functions only;
    the SUNDIALS DLLs are beside it; what they need beyond is Microsoft's C run time (docs/hosts.md)."""
    folder = unpacked / "binaries" / "win64"
    dll = folder / "ContinuumArm.dll"
    assert {name.lower() for name in platforms.dll_imports(dll)} <= platforms.SYSTEM_DLLS
    exported = platforms.dll_exports(dll)
    assert exported and all(name.startswith("fmi2") for name in exported), exported
    assert {"fmi2DoStep", "fmi2Instantiate", "fmi2DeSerializeFMUstate", "fmi2GetTypesPlatform"} <= set(exported)
    shipped = {p.name.split("-")[0] for p in folder.glob("sundials_*.dll")}
    assert shipped == set(binding.SUNDIALS_LIBRARIES)
    unshipped = platforms.unshipped_imports(folder)
    runtime = {name for name in unshipped if platforms.MSVC_RUNTIME.match(name)}
    assert {name.lower() for name in unshipped - runtime} <= platforms.SYSTEM_DLLS, unshipped
    assert "VCRUNTIME140.dll" in runtime and "api-ms-win-crt-heap-l1-1-0.dll" in runtime, runtime
    licenses = unpacked / standalone.LICENSE_DIR
    assert "SUNDIALS" in (licenses / "scikit-sundae-win64-LICENSES_bundled").read_text()
    assert "Arm Limited" in (licenses / platforms.MATH_LICENSE).read_text()


def test_the_windows_exp_pow_and_hypot_are_the_c_librarys_bitwise(tmp_path):
    """platform_win_math.c compiled for Linux against the GNU C library, whose exp selects its variant
    with fused multiply-adds on a processor with FMA and AVX2: the dispatching exp, and its variant
    without fma against the C library told to use none (GLIBC_TUNABLES)."""
    exe = tmp_path / "math_compare"
    flags = [f for f in standalone.CFLAGS if f not in ("-fPIC", "-shared", "-fvisibility=hidden")]
    subprocess.run([builder.c_compiler(), *flags, "-DCA_MATH_TEST", "-o", str(exe),
                    str(standalone.KERNEL_DIR / "platform_win_math.c"), str(TESTS_DIR / "math_compare.c"), "-lm"], check=True)
    for variant, env in (("dispatch", {}), ("plain", {"GLIBC_TUNABLES": NO_FMA_GLIBC})):
        run = subprocess.run([str(exe), variant, str(MATH_SAMPLES)], capture_output=True, text=True,
                             env={"PATH": "/usr/bin:/bin", **env}, timeout=120)
        assert run.returncode == 0 and f"exp 0 pow 0 hypot 0 of {MATH_SAMPLES}" in run.stdout, (variant, run.stdout)
    flags = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    if re.search(r"\bfma\b", flags) and re.search(r"\bavx2\b", flags):
        run = subprocess.run([str(exe), "plain", str(MATH_SAMPLES)], capture_output=True, text=True, timeout=120)
        assert run.returncode == 1, "the check cannot tell the two variants apart"


# --------------------------------------------------------------------------- the same numbers

def test_planar_bending_under_wine_gives_the_linux_outputs(hosts, unpacked, wine):
    a, b, worst = both(hosts, unpacked, wine, scenario_script("planar_bending", PLANAR_STOP, 3))
    rows = [_values(line) for line in b if line.startswith("= get ")]
    assert len(rows) == round(PLANAR_STOP / H) + 1
    tip3x = _outputs(3).index(_vr()["tip[3].x"])
    assert np.ptp([r[tip3x] for r in rows]) > 0.05   # the pressure steps bent the arm
    assert not [line for line in b if line.startswith("= step") and line != "= step 0"]
    assert worst == 0.0, f"win64 differs from linux64 by {worst:.3g} m (bitwise equal expected)"


def test_ten_sections_under_wine_gives_the_linux_outputs(hosts, unpacked, wine, tmp_path, table_cache, monkeypatch):
    """The 10-section arm from its start pose: the same binary with that arm's model file."""
    from continuum_arm.tables import cache

    monkeypatch.setenv(cache.CACHE_ENV, str(table_cache))
    scenario = definitions.load_scenario("ten_sections")
    resources = tmp_path / "resources"
    resources.mkdir()
    (resources / standalone.MODEL_FILE).write_bytes(standalone.model_file(scenario.params()))
    a, b, worst = both(hosts, unpacked, wine, scenario_script("ten_sections", TEN_SECTIONS_STOP, 10),
                       resources=resources)
    rows = [_values(line) for line in b if line.startswith("= get ")]
    assert len(rows) == round(TEN_SECTIONS_STOP / H) + 1 and len(rows[0]) == len(_outputs(10))
    assert np.abs(rows[-1] - rows[0]).max() > 1e-3   # it swings
    assert worst == 0.0, worst


def random_sequences(seed: int) -> list[str]:
    """SEQUENCES random sequences of CALLS calls each, in and out of order: NaN inputs, parameters set
    while stepping, outputs set, unknown value references, getInteger of a Real, steps at the wrong time,
    resets, terminations and FMU state round trips."""
    rng = random.Random(seed)
    vr = _vr()
    inputs = [k for name, k in vr.items() if re.fullmatch(r"(tau|p)\[\d+\]|tip\[\d\]\.F[xyz]", name)]
    outputs = _outputs(3)
    params = [vr[name] for name in ("section[2].m", "section[1].Kmin", "pressure_rate", "rtol")]
    unknown = [len(vr), len(vr) + 7, 10 ** 6]
    script = []
    for _ in range(SEQUENCES):
        script.append("instantiate arm RESOURCES")
        t = 0.0
        for _ in range(CALLS):
            call = rng.choice(["setup", "enter", "exit", "step", "step", "step", "step", "set_input", "set_param",
                               "set_output", "set_unknown", "get", "get_unknown", "getinteger", "terminate",
                               "reset", "getstate", "setstate", "time"])
            if call == "setup":
                script.append("setup 0.0")
            elif call in ("enter", "exit", "terminate", "reset", "time"):
                script.append(call)
                t = 0.0 if call in ("exit", "reset") else t
            elif call == "step":
                h = rng.choice([H, H, H / 3, 0.0, -H])
                start = t if rng.random() < 0.9 else t + 0.5
                script.append(f"step {start!r} {h!r}")
                t = start + h if h > 0 else t   # a refused step leaves the time; the transcript says which
            elif call == "set_input":
                value = rng.choice([rng.uniform(0.0, 5.0), rng.uniform(-50.0, 50.0), math.nan, math.inf, 6e5])
                script.append(f"set {rng.choice(inputs)}={value!r}")
            elif call == "set_param":
                script.append(f"set {rng.choice(params)}={rng.choice([0.1, 2000.0, 1e-6, -1.0])!r}")
            elif call == "set_output":
                script.append(f"set {rng.choice(outputs)}=1.0")
            elif call == "set_unknown":
                script.append(f"set {rng.choice(unknown)}=1.0")
            elif call == "get":
                script.append("get " + " ".join(map(str, rng.sample(outputs, 5))))
            elif call == "get_unknown":
                script.append(f"get {rng.choice(unknown)}")
            elif call == "getinteger":
                script.append(f"getinteger {rng.choice(outputs)}")
            else:
                script.append(f"{call} 0")
        script.append("free")
    return script


def test_random_call_sequences_give_the_same_transcript_under_wine(hosts, unpacked, wine):
    a, b, worst = both(hosts, unpacked, wine, random_sequences(19))
    statuses = [line.split()[2] for line in b if line.startswith("= ") and not line.startswith("= instantiate")]
    assert {"0", "2", "3"} <= set(statuses) and "4" not in statuses   # OK, discards, errors; never fatal
    assert len([line for line in b if line == "= instantiate OK"]) == SEQUENCES
    assert len([line for line in b if line.startswith("log 3")]) > SEQUENCES


# --------------------------------------------------------------------------- state and refusals

def test_a_state_round_trip_under_wine_steps_on_bitwise(hosts, unpacked, wine):
    """Get, serialize, run on; restore and run the same inputs; deserialize into a fresh instance and run
    them again: three equal runs, on both platforms; damaged and truncated buffers refused by name."""
    vr, outputs = _vr(), " ".join(map(str, _outputs(3)))
    tail = [line for k in range(5) for line in (f"step {(10 + k) * H!r} {H!r}", f"get {outputs}")]
    script = ["instantiate arm RESOURCES", "setup 0.0", "enter", "exit", f"set {vr['p[9]']}=6.0 {vr['tip[3].Fz']}=-0.5"]
    script += [f"step {k * H!r} {H!r}" for k in range(10)]
    script += ["getstate 0", "serialize 0", f"set {vr['p[5]']}=3.0", *tail, "setstate 0", f"set {vr['p[5]']}=3.0", *tail,
               "free", "instantiate fresh RESOURCES", "deserialize 0", "setstate 0", f"set {vr['p[5]']}=3.0", *tail,
               "damage 0 100", "deserialize 0", "truncate 0 20", "deserialize 0", "free"]
    a, b, worst = both(hosts, unpacked, wine, script)
    runs = [line for line in b if line.startswith("= get ")]
    assert len(runs) == 15 and runs[:5] == runs[5:10] == runs[10:]
    assert not [line for line in b[:-6] if line.startswith("log")], b
    refusals = [line for line in b if line.startswith("log 3")]
    assert len(refusals) == 2 and "damaged" in refusals[0] and "truncated" in refusals[1], refusals
    assert all("deSerializeFMUstate" in line for line in refusals)


def test_bad_inputs_under_wine_are_refused_with_the_linux_lines(hosts, unpacked, wine):
    vr = _vr()
    script = ["instantiate arm RESOURCES", "setup 0.0", f"set {vr['section[2].L0']}=inf {vr['A[2]']}=-1.0", "enter",
              "exit", f"step 0.0 {H!r}", "reset", "setup 0.0", "enter", "exit", f"set {vr['tau[2]']}=nan",
              f"step 0.0 {H!r}", f"set {vr['tau[2]']}=0.0 {vr['tau[9]']}=1000000.0", f"step 0.0 {H!r}",
              f"getinteger {vr['q[1]']}", "free"]
    # a singular mass matrix: CVODE fails, its flag's name (a string SUNDIALS allocates) in the message
    script += ["instantiate arm RESOURCES", "setup 0.0", f"set {vr['section[3].m']}=1e-300", "enter", "exit",
               f"set {vr['p[9]']}=6.0", *[f"step 0.0 {H!r}"] * 3, "free"]
    a, b, worst = both(hosts, unpacked, wine, script)
    logs = "\n".join(line for line in b if line.startswith("log 3"))
    assert "2 problems" in logs and "section[2].L0 = inf: expected a finite number > 0 (m)" in logs
    assert "A[2] = -1.0: expected a finite number >= 0 (m^2)" in logs
    assert "input tau[2] = nan (N): expected a finite number" in logs
    assert "outside the domain of the modal kinematics" in logs
    assert "every variable of this FMU is a Real, not an Integer" in logs
    assert len(re.findall(r"CVODE solver failed at t = 0 s .*: CV_FIRST_RHSFUNC_ERR", logs)) == 3
    assert [line for line in b if line.startswith("= step")] == ["= step 2"] * 6


# ------------------------------------------------------------------------- the platform layer

def test_the_dll_finds_its_sundials_and_resources_anywhere_and_says_what_is_missing(hosts, unpacked, wine, tmp_path):
    """A copy of the FMU in a folder whose name is not ASCII (the resources URI percent-encoded UTF-8),
    loaded with plain LoadLibraryA from a working folder elsewhere: it runs as the original. Without one
    of its SUNDIALS DLLs, fmi2Instantiate returns NULL with a line naming it."""
    script = ["instantiate arm RESOURCES", "setup 0.0", "enter", "exit", f"step 0.0 {H!r}",
              "get " + " ".join(map(str, _outputs(3))), "free"]
    reference = replay("win64", hosts, unpacked, script, wine=wine)
    copy = tmp_path / "Müller Ø arm"
    shutil.copytree(unpacked, copy)
    assert replay("win64", hosts, copy, script, wine=wine, cwd=tmp_path) == reference
    assert "= instantiate OK" in reference and "= step 0" in reference
    cvode = next((copy / "binaries" / "win64").glob("sundials_cvode-*.dll"))
    cvode.unlink()
    lines = replay("win64", hosts, copy, script[:1], wine=wine, cwd=tmp_path)
    assert lines[-1] == "= instantiate NULL"
    assert lines[0].startswith("log 3 fmi2Instantiate: the SUNDIALS library " + cvode.name + " is missing"), lines


def test_without_the_visual_cpp_run_time_instantiate_says_what_to_install(hosts, unpacked, wine):
    """Wine's own VCRUNTIME140.dll left out, as on a Windows machine without the redistributable."""
    dll = unpacked / "binaries" / "win64" / "ContinuumArm.dll"
    lines = wine.run(hosts["win64"], [f"Z:{dll}"], f"instantiate arm {_uri(unpacked / 'resources', True)}\n",
                     hosts["win64"].parent, disabled="vcruntime140").splitlines()
    assert lines[-1] == "= instantiate NULL"
    assert "does not load" in lines[0] and "likely VCRUNTIME140.dll (install the Microsoft Visual C++ " \
                                           "Redistributable for Visual Studio 2015-2022, x64)" in lines[0], lines


def test_without_the_cross_compiler_the_build_names_the_debian_package(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PATH", str(tmp_path))   # no x86_64-w64-mingw32-gcc there
    code = cli.main(["build", "--standalone", "--platforms", "linux64,win64", "-o", str(tmp_path / "A.fmu")])
    err = capsys.readouterr().err
    assert code == 2 and "x86_64-w64-mingw32-gcc" in err and "apt-get install gcc-mingw-w64-x86-64" in err, err
    assert not (tmp_path / "A.fmu").exists()


@pytest.mark.parametrize("text, expected", [("linux64", ("linux64",)), ("win64, linux64", ("win64", "linux64")),
                                            ("linux64,linux64", ("linux64",))])
def test_platform_lists_are_read(text, expected):
    assert platforms.parse_platforms(text) == expected


@pytest.mark.parametrize("text", ["", "linux64,darwin64", "win32"])
def test_an_unknown_platform_is_refused_naming_it(text):
    with pytest.raises(ValueError, match=f"platforms = {text!r}: expected a comma-separated list of linux64, win64"):
        platforms.parse_platforms(text)


def test_other_platforms_need_the_standalone_fmu(capsys):
    assert cli.main(["build", "--platforms", "linux64,win64"]) == 2
    assert "only the standalone FMU (--standalone)" in capsys.readouterr().err
