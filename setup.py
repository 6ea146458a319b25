"""The compiled part of the package: the kernel of Eq. 58, its CVODE driver and the FMU slaves in C, the
arm's and the payload's (fmu_src/continuum_arm/kernel; fmi2.c, the FMI layer, only goes into the
standalone FMUs).

Everything else is in pyproject.toml. The C code is compiled for the baseline instruction set of the
machine's architecture (on x86-64: any x86-64 CPU), so the library, and an FMU that carries it, runs on
every CPU of that architecture without compiling anything at load.
"""
import platform
import sys

from setuptools import Extension, setup

KERNEL = "fmu_src/continuum_arm/kernel"
flags = [] if sys.platform == "win32" else ["-O3", "-std=c11", "-fno-math-errno"]
if platform.machine().lower() in ("x86_64", "amd64") and sys.platform != "win32":
    flags += ["-march=x86-64", "-mtune=generic"]

setup(ext_modules=[Extension("continuum_arm.kernel._native",
                             sources=[f"{KERNEL}/module.c", f"{KERNEL}/kernel.c", f"{KERNEL}/solver.c",
                                      f"{KERNEL}/slave.c", f"{KERNEL}/payload_slave.c"],
                             depends=[f"{KERNEL}/kernel.h", f"{KERNEL}/solver.h", f"{KERNEL}/sundials_api.h",
                                      f"{KERNEL}/slave.h", f"{KERNEL}/fmi2_model.h",
                                      f"{KERNEL}/slave_common.h", f"{KERNEL}/payload_slave.h"],
                             extra_compile_args=flags)])
