"""The standalone FMU and the suite's C hosts of it, built with sanitizers (test_standalone_instances.py,
test_standalone_hardened.py).

A sanitized binary is the FMU's own (`standalone.compile_binary`: its sources and flags) with the
sanitizer's flags after them, written beside the shipped binary in an unpacked FMU, so that it finds the
bundled SUNDIALS libraries (rpath $ORIGIN) and the FMU's resources like the shipped one. A host is
compiled against fmpy's FMI 2.0 headers with the same sanitizer, whose runtime must be the program's.
"""
from __future__ import annotations

import re
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from continuum_arm.fmu import builder, standalone

HERE = Path(__file__).resolve().parent
# After the FMU's CFLAGS: -O1, as the sanitizers' documentation advises (and half the compile time of -O3).
DEBUG = ["-O1", "-g", "-fno-omit-frame-pointer"]
ADDRESS = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", *DEBUG]
THREAD = ["-fsanitize=thread", *DEBUG]
# A report of AddressSanitizer, LeakSanitizer, UndefinedBehaviorSanitizer or ThreadSanitizer.
REPORT = re.compile(r"ERROR: (Address|Leak)Sanitizer|runtime error:|WARNING: ThreadSanitizer|SUMMARY: \w+Sanitizer")
SANITIZER_ENV = {
    "ASAN_OPTIONS": "detect_leaks=1:halt_on_error=1:abort_on_error=0",
    "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1",
    "TSAN_OPTIONS": "halt_on_error=1:second_deadlock_stack=1",
}


def unpack(fmu: Path, folder: Path) -> Path:
    """The FMU extracted into `folder`, its binaries executable."""
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
    for library in (folder / "binaries" / "linux64").iterdir():
        library.chmod(0o755)
    return folder


def binary(unpacked: Path, model_identifier: str = standalone.DEFAULT_MODEL_IDENTIFIER) -> Path:
    return unpacked / "binaries" / "linux64" / f"{model_identifier}.so"


def sanitized_binary(unpacked: Path, name: str, flags: list[str]) -> Path:
    """The FMU's binary compiled with `flags` too, as binaries/linux64/<name>.so of `unpacked`."""
    return standalone.compile_binary(unpacked / "binaries" / "linux64" / f"{name}.so",
                                     standalone.sundials_libraries(), builder.c_compiler(), extra_flags=flags)


def compile_host(source: Path, output: Path, flags: list[str], libraries: tuple[str, ...] = ()) -> Path:
    """A C host of the suite (tests/<source>, which includes fmi2_api.h), compiled with `flags`."""
    command = [builder.c_compiler(), "-std=c11", "-Wall", "-Wextra", "-Werror", *flags,
               f"-I{standalone.fmi2_headers()}", f"-I{HERE}", "-o", str(output), str(source), "-ldl", "-lm",
               *libraries]
    return builder.run_compiler(command, source.name, output)


def sanitizer_reports(stderr: str) -> list[str]:
    """The lines of `stderr` that report a sanitizer's finding."""
    return [line for line in stderr.splitlines() if REPORT.search(line)]


def interface(fmu: Path) -> dict[str, list[int]]:
    """causality -> the value references of that causality, in order, from the modelDescription."""
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    found: dict[str, list[int]] = {}
    for v in root.find("ModelVariables"):
        found.setdefault(v.get("causality"), []).append(int(v.get("valueReference")))
    return found


def value_references(fmu: Path) -> dict[str, int]:
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    return {v.get("name"): int(v.get("valueReference")) for v in root.find("ModelVariables")}
