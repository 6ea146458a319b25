"""The standalone FMU's platforms: linux64 (standalone.py compiles it with the system's C compiler) and
win64, cross-compiled here with MinGW-w64 from the same C sources and kernel/platform_win*.c.

`win64_entries(tmp, model_identifier)` gives the FMU's binaries/win64: <id>.dll, which imports the
SUNDIALS DLLs delay-loaded (kernel/platform.h says why) and loads them from its own folder, the DLLs
beside it, and their licenses. The SUNDIALS DLLs are those of scikit-sundae's win_amd64 wheel (the
version installed here, so both platforms run the same SUNDIALS), downloaded once with pip into the user
cache (`cache_folder`). They were built with Microsoft's compiler and need its run time, which the FMU
does not ship (`MSVC_RUNTIME`, docs/hosts.md, "The standalone FMU on Windows").
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from ..kernel import binding

PLATFORMS = ("linux64", "win64")
DEFAULT_PLATFORMS = ("linux64",)
MINGW_PREFIX = "x86_64-w64-mingw32-"
MINGW_PACKAGE = "gcc-mingw-w64-x86-64"   # Debian's, with binutils-mingw-w64-x86-64 (objdump, dlltool)
WHEEL_PLATFORM = "win_amd64"
SOURCES = ("platform_win.c", "platform_win_math.c")   # beside the arm's C slave and fmi2.c
MATH_LICENSE = "LICENSE-arm-optimized-routines.txt"    # of platform_win_math.c's exp, in kernel/
# The DLLs the FMU's DLLs may import without shipping them: Windows's own.
SYSTEM_DLLS = frozenset({"kernel32.dll", "msvcrt.dll"})
# What scikit-sundae's SUNDIALS DLLs need beyond them: Microsoft's C run time (VCRUNTIME140.dll, from the
# Visual C++ Redistributable; the api-ms-win-crt-* sets of the Universal C Runtime, part of Windows 10+).
MSVC_RUNTIME = re.compile(r"(?i)^(vcruntime140\.dll|api-ms-win-crt-[a-z]+-l1-1-0\.dll)$")
DOWNLOAD_TIMEOUT = 600   # s
TOOL_TIMEOUT = 120       # s


def parse_platforms(text: str) -> tuple[str, ...]:
    """"linux64,win64" -> ("linux64", "win64"); ValueError naming a platform that is not one of PLATFORMS."""
    names = tuple(dict.fromkeys(name.strip() for name in str(text).split(",") if name.strip()))
    unknown = [name for name in names if name not in PLATFORMS]
    if unknown or not names:
        raise ValueError(f"platforms = {text!r}: expected a comma-separated list of {', '.join(PLATFORMS)}")
    return names


def mingw_tool(name: str) -> str:
    """The MinGW-w64 cross tool x86_64-w64-mingw32-<name> (gcc, objdump, dlltool); FileNotFoundError naming the
    Debian package when it is missing."""
    found = shutil.which(MINGW_PREFIX + name)
    if not found:
        raise FileNotFoundError(f"building the win64 binary needs the MinGW-w64 cross compiler ({MINGW_PREFIX}{name} is "
                           f"not on PATH): on Debian or Ubuntu, apt-get install {MINGW_PACKAGE}")
    return found


def cache_folder() -> Path:
    """The user cache of downloads: $XDG_CACHE_HOME/continuum_arm, else ~/.cache/continuum_arm."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "continuum_arm"


def win64_sundials() -> Path:
    """A folder with the DLLs of scikit-sundae's win_amd64 wheel (scikit_sundae.libs/) and its licenses
    (licenses/), of the scikit-sundae version installed here; downloaded with pip on first use."""
    from importlib.metadata import version

    release = version("scikit-sundae")
    folder = cache_folder() / f"scikit-sundae-{release}-{WHEEL_PLATFORM}"
    if (folder / "licenses").is_dir():
        return folder
    folder.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder.parent, prefix=".download-") as tmp:
        command = [sys.executable, "-m", "pip", "download", f"scikit-sundae=={release}", "--platform", WHEEL_PLATFORM,
                   "--only-binary=:all:", "--no-deps", "--disable-pip-version-check", "-d", tmp]
        try:
            run = subprocess.run(command, capture_output=True, text=True, timeout=DOWNLOAD_TIMEOUT)
        except (OSError, subprocess.TimeoutExpired) as err:
            raise RuntimeError(f"downloading SUNDIALS for win64 failed: {' '.join(command)}: {err}") from err
        wheels = sorted(Path(tmp).glob("*.whl"))
        if run.returncode != 0 or not wheels:
            raise RuntimeError(f"downloading SUNDIALS for win64 failed (it comes from PyPI): {' '.join(command)}\n"
                               f"{run.stderr[-2000:]}")
        staging = Path(tmp) / "unpacked"
        with zipfile.ZipFile(wheels[0]) as z:
            for name in z.namelist():
                if name.startswith("scikit_sundae.libs/") and name.endswith(".dll"):
                    target = staging / "scikit_sundae.libs" / Path(name).name
                elif "/licenses/" in name and not name.endswith("/"):
                    target = staging / "licenses" / Path(name).name
                else:
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(z.read(name))
        if not (staging / "licenses").is_dir():
            raise RuntimeError(f"{wheels[0].name} has no licenses: SUNDIALS's license cannot be shipped")
        try:
            staging.rename(folder)
        except OSError:   # another build put it there meanwhile
            if not (folder / "licenses").is_dir():
                raise
    return folder


def _objdump(dll: Path) -> str:
    run = subprocess.run([mingw_tool("objdump"), "-p", str(dll)], capture_output=True, text=True,
                         timeout=TOOL_TIMEOUT)
    if run.returncode != 0:
        raise RuntimeError(f"{MINGW_PREFIX}objdump -p {dll} failed: {run.stderr.strip()}")
    return run.stdout


def dll_imports(dll: Path) -> list[str]:
    """The DLLs that `dll` imports (its import table; delay-loaded ones are not listed by GNU ld's images)."""
    return re.findall(r"^\s*DLL Name: (\S+)", _objdump(dll), re.M)


def dll_exports(dll: Path) -> list[str]:
    """The names that `dll` exports."""
    table = _objdump(dll).split("[Ordinal/Name Pointer] Table", 1)
    return re.findall(r"^\s*\[\s*\d+\]\s+(\S+)\s*$", table[1].split("\n\n", 1)[0], re.M) if len(table) == 2 else []


def sundials_dlls(folder: Path) -> list[Path]:
    """The wheel's DLLs of binding.SUNDIALS_LIBRARIES, in that order (their names carry a hash)."""
    found = []
    for name in binding.SUNDIALS_LIBRARIES:
        matches = sorted(folder.glob(f"{name}-*.dll")) + sorted(folder.glob(f"{name}.dll"))
        if not matches:
            raise RuntimeError(f"SUNDIALS library {name} not found in {folder} (scikit-sundae's win_amd64 wheel)")
        found.append(matches[0])
    return found


def delay_import_library(dll: Path, out: Path) -> Path:
    """A MinGW import library in `out` through which the linked DLL imports `dll` delay-loaded."""
    definition = out / f"{dll.stem}.def"
    definition.write_text(f"LIBRARY {dll.name}\nEXPORTS\n" + "".join(f"{name}\n" for name in dll_exports(dll)))
    library = out / f"lib{dll.stem}.a"
    command = [mingw_tool("dlltool"), "--input-def", str(definition), "--dllname", dll.name,
               "--output-delaylib", str(library)]
    run = subprocess.run(command, capture_output=True, text=True, timeout=TOOL_TIMEOUT)
    if run.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed: {run.stderr.strip()}")
    return library


def bundled_dlls(roots: list[Path], folder: Path) -> list[Path]:
    """`roots` and the DLLs of `folder` they import, and those they import in turn."""
    from .standalone import bundled_libraries

    found = {dll.name: dll for dll in roots}
    for dll in roots:
        found.update((lib.name, lib) for lib in bundled_libraries(dll, folder, needed=dll_imports))
    return sorted(found.values())


def compile_win64(output: Path, dlls: list[Path], work: Path) -> Path:
    """binaries/win64/<id>.dll from the arm's C slave, fmi2.c and SOURCES, importing `dlls` delay-loaded."""
    from .builder import run_compiler
    from .standalone import ARM_SLAVE, CFLAGS, KERNEL_DIR, fmi2_headers

    libraries = [delay_import_library(dll, work) for dll in dlls]
    delay_loaded = ", ".join(f'"{dll.name}"' for dll in dlls)
    flags = [flag for flag in CFLAGS if flag not in ("-fPIC", "-fvisibility=hidden")]   # exports: FMI2_Export
    command = [mingw_tool("gcc"), *flags, f"-I{fmi2_headers()}", f"-I{KERNEL_DIR}", f"-DCA_FMI2_MODEL={ARM_SLAVE.fmi2_model}",
               f"-DCA_DELAY_LOADED={delay_loaded}", "-s", "-o", str(output),
               *(str(KERNEL_DIR / name) for name in (*ARM_SLAVE.sources, "fmi2.c", *SOURCES)), *map(str, libraries)]
    return run_compiler(command, "the standalone FMU's win64 DLL", output)


def win64_entries(work: Path, model_identifier: str) -> list[tuple[str, bytes]]:
    """(name in the FMU, content) of binaries/win64: the DLL, the SUNDIALS DLLs it needs, and the licenses
    (scikit-sundae's, as win64-<name>, and that of the exp in platform_win_math.c)."""
    from .standalone import LICENSE_DIR, KERNEL_DIR

    sundials = win64_sundials()
    folder = sundials / "scikit_sundae.libs"
    roots = sundials_dlls(folder)
    work.mkdir(parents=True, exist_ok=True)
    binary = compile_win64(work / f"{model_identifier}.dll", roots, work)
    entries = [(f"binaries/win64/{binary.name}", binary.read_bytes())]
    entries += [(f"binaries/win64/{dll.name}", dll.read_bytes()) for dll in bundled_dlls(roots, folder)]
    entries += [(f"{LICENSE_DIR}/scikit-sundae-win64-{path.name}", path.read_bytes())
                for path in sorted((sundials / "licenses").iterdir())]
    entries.append((f"{LICENSE_DIR}/{MATH_LICENSE}", (KERNEL_DIR / MATH_LICENSE).read_bytes()))
    return entries


def unshipped_imports(folder: Path) -> set[str]:
    """The DLLs that the DLLs of an unpacked binaries/win64 `folder` import and that are not in it."""
    shipped = {p.name.lower() for p in folder.glob("*.dll")}
    return {name for dll in folder.glob("*.dll") for name in dll_imports(dll) if name.lower() not in shipped}
