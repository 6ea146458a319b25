"""The compiled part of the package: the kernel of Eq. 58, its CVODE driver and the FMU slaves in C, the
arm's and the payload's (fmu_src/continuum_arm/native; fmi2.c, the FMI layer, only goes into the
standalone FMUs).

Everything else is in pyproject.toml. The C code is compiled for the baseline instruction set of the
machine's architecture (on x86-64: any x86-64 CPU), so the library, and an FMU that carries it, runs on
every CPU of that architecture without compiling anything at load.
"""
import platform
import sys

from setuptools import Extension, setup

NATIVE = "fmu_src/continuum_arm/native"
flags = [] if sys.platform == "win32" else ["-O3", "-std=c11", "-fno-math-errno"]
if platform.machine().lower() in ("x86_64", "amd64") and sys.platform != "win32":
    flags += ["-march=x86-64", "-mtune=generic"]

setup(ext_modules=[Extension("continuum_arm._native",
                             sources=[f"{NATIVE}/module.c", f"{NATIVE}/kernel.c", f"{NATIVE}/solver.c",
                                      f"{NATIVE}/slave.c", f"{NATIVE}/payload_slave.c"],
                             depends=[f"{NATIVE}/kernel.h", f"{NATIVE}/solver.h", f"{NATIVE}/sundials_api.h",
                                      f"{NATIVE}/slave.h", f"{NATIVE}/fmi2_model.h",
                                      f"{NATIVE}/slave_common.h", f"{NATIVE}/payload_slave.h"],
                             extra_compile_args=flags)])
