"""Build the FMI 2.0 co-simulation FMUs of this package with pythonfmu, then complete their modelDescription.

Two FMUs, one build: `build_fmu(output, params, order, python)` builds the arm's, `build_payload_fmu(output,
payload_params, python)` the payload's (a mass on a spring-damper below the arm's tip). Each is described
by a `Recipe` (its model identifier, C slave, configuration, variable table and model file), and `_build`
does the rest for both:

1. describes the Python the FMU is for (`python`, default: the one running this; `describe_python`):
   its executable, version, standard library and shared libpython, recorded in resources/python_env.txt,
2. stages, in a temporary folder, the slave module (`fmu/slave.py` itself), the entry module that
   imports the slave class from it (`ENTRY_SOURCE`), the JSON
   configuration (which C slave, model identifier, variables), the model file of its C
   slave (the arm's resources/continuum_arm_model.bin, `standalone.model_file`, its modal tables derived
   with sympy if missing; the payload's resources/continuum_arm_payload.bin, `standalone.payload_model_file`)
   and the compiled slave library (resources/linux64/, `standalone.slave_library`; the arm's with
   SUNDIALS beside it); no Python package, and a requirements.txt that requires nothing,
3. runs the staged slave for one step in that Python, a smoke test of the staged code there
   (see `_trial_step`),
4. builds with pythonfmu's `FmuBuilder` (FMU state get/set and serialization enabled, `CAPABILITIES`),
5. compiles the Linux loader (loader.c, needs a C compiler at build time only) and makes it the FMU's
   binaries/linux64/<id>.so, pythonfmu's binary beside it as libpythonfmu-export.so: the loader starts
   the recorded Python in a native host, uses the host's own in a Python host (see loader.c),
6. writes modelDescription.xml with `model_description`, pythonfmu's completed with what pythonfmu
   0.7.0 leaves out (the one writer of this FMU's and the standalone FMU's, fmu/standalone.py),
7. writes the .fmu to `output` (parent folders created).
"""
from __future__ import annotations

import json
import os
import platform
import shutil
import socket
import subprocess
import sys
import tempfile
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

from ..model.kinematics import curve_parametric_tip_positions
from ..model.parameters import ArmParameters
from ..model.payload import PayloadParameters
from ..tables.cache import check_order, load_tables
from . import controller_slave, payload_slave, slave
from . import variables as fmu_vars
from .standalone import (ARM_SLAVE, CONTROLLER_SLAVE, PAYLOAD_SLAVE, CSlave, bundled_libraries, license_entries,
                         model_file, payload_model_file, slave_library, sundials_libraries)

DEFAULT_MODEL_IDENTIFIER = "ContinuumArm"
PAYLOAD_MODEL_IDENTIFIER = "Payload"
CONTROLLER_MODEL_IDENTIFIER = "TrackingController"
# resources/<entry module>.py, named in resources/slavemodule.txt, and resources/<entry module>_slave.py, the
# slave module (fmu/slave.py as it is). pythonfmu imports the entry module by this name once per process, so
# each kind of FMU needs its own names: an arm and a payload loaded in one host.
ENTRY_MODULE = "continuum_arm_fmu"
PAYLOAD_ENTRY_MODULE = "continuum_arm_payload_fmu"
CONTROLLER_ENTRY_MODULE = "continuum_arm_controller_fmu"
SLAVE_MODULE_SUFFIX = "_slave"
# The entry module's text. pythonfmu 0.7.0's fmi2Instantiate (findClass, in its PySlaveInstance.cpp) executes
# the entry module's file again, in the module's dict with a new dict of locals, and never releases the list
# it makes of the __mro__ of each class bound in those locals: each list keeps its classes alive. Were the
# entry module fmu/slave.py, each instantiation would define the slave class anew, with its functions and
# their code, and keep it, and lists for the twelve classes the file binds (~33 kB an instantiation: the churn
# of `continuum-arm soak` grew by 35 MB per 1000 cycles). So the entry module binds one class, the slave
# module's, imported once per process; pythonfmu then keeps one list of its four classes an instantiation
# (tools/soak.py's docstring has the figures).
ENTRY_SOURCE = '''\
"""The entry module of this FMU, which pythonfmu 0.7.0 imports once and executes again at every
fmi2Instantiate: it binds the slave class of {slave_module}.py, imported once per process, and defines
nothing (written by continuum_arm.fmu.builder, whose ENTRY_SOURCE says why)."""
import ctypes
import sys

from {slave_module} import {slave_class}

# pythonfmu executes this file again in the module's dict, then calls Py_DECREF on that dict, a borrowed
# reference: one reference too few per instantiation, and the module's dict would be freed under the next
# instance. Take one reference per execution.
ctypes.pythonapi.Py_IncRef(ctypes.py_object(globals()))
# pythonfmu inserts the resources folder at the front of sys.path at every instantiation; keep one entry
# of each (a host that loads the FMU 100 times would otherwise have 100).
sys.path[:] = list(dict.fromkeys(sys.path))
'''
MODEL_DESCRIPTION = "modelDescription.xml"
LOADER_SOURCE = Path(__file__).with_name("loader.c")
PYTHONFMU_BINARY = "libpythonfmu-export.so"  # pythonfmu's Linux binary in the FMU, beside the loader
PYTHON_ENV = "python_env.txt"                # in resources: the recorded Python, read by the loader
PYTHON_ENV_FORMAT = 1                        # layout version of that file (ENV_FORMAT in loader.c)
PROBE_TIMEOUT = 60                           # s, for `python -c PYTHON_PROBE`
COMPILE_TIMEOUT = 120                        # s, for compiling loader.c

@dataclass(frozen=True)
class Recipe:
    """What one FMU of this package is, for the build steps every FMU shares (`_build`)."""

    model_identifier: str           # the FMU's modelIdentifier and the name of its binaries
    entry_module: str               # resources/<entry_module>.py: one name per kind of FMU (see ENTRY_MODULE)
    c_slave: CSlave                 # its C slave: sources, library, model file, description
    build_command: str              # the `continuum-arm` subcommand that builds this kind, for messages
    config: dict                    # the JSON configuration in the resources, read by the slave
    variables: Sequence[fmu_vars.Variable]  # the interface, in value-reference order (units, outputs)
    trial_input: tuple[str, float]  # an input the trial step sets before its one step
    model: bytes                    # the C slave's model file (resources/<c_slave.model_file>)
    slave_class: str = "ContinuumArmSlave"   # the pythonfmu slave, in the slave module (fmu/slave.py)
    config_name: str = slave.CONFIG_NAME

    @property
    def slave_module(self) -> str:
        """The name of the slave module, resources/<slave_module>.py (fmu/slave.py as it is)."""
        return self.entry_module + SLAVE_MODULE_SUFFIX

    def sources(self) -> dict[str, str]:
        """file name in the resources -> text, of the entry module (`ENTRY_SOURCE`) and the slave module."""
        return {f"{self.entry_module}.py": ENTRY_SOURCE.format(slave_module=self.slave_module,
                                                               slave_class=self.slave_class),
                f"{self.slave_module}.py": Path(slave.__file__).read_text(encoding="utf-8")}

    def forget_modules(self) -> None:
        """Drop the entry and slave modules imported from a staging folder (pythonfmu's builder imports
        them by name), so that an FMU loaded later in this process imports its own."""
        for name in (self.entry_module, self.slave_module):
            sys.modules.pop(name, None)


def build_fmu(output: Path, params: ArmParameters, order: int = 11, python: str | os.PathLike | None = None) -> Path:
    """Build the co-simulation FMU of the arm `params` at modal order `order` into `output`.

    The parameters become the start values of the FMU's parameters; the model identifier is
    `DEFAULT_MODEL_IDENTIFIER`. `python` is the interpreter a native host runs the FMU in (its venv
    and site-packages with it); default: the one running this. Returns the path of the written FMU.
    """
    return _build(Path(output), arm_recipe(params, order, DEFAULT_MODEL_IDENTIFIER), python)


def build_payload_fmu(output: Path, payload_params: PayloadParameters = PayloadParameters(),
                      python: str | os.PathLike | None = None, arm: ArmParameters | None = None) -> Path:
    """Build the payload FMU (fmu/slave.py over kernel/payload_slave.c) of `payload_params` into `output`.

    Its tip inputs start at the straight tip of `arm` (default: the prototype, (0, 0, 0.474) m) at rest,
    the mass at rest below it, so that nothing jumps when it is connected to that arm at rest. `python`
    as for `build_fmu`. Returns the path of the written FMU.
    """
    return _build(Path(output), payload_recipe(payload_params, arm or ArmParameters.prototype()), python)


def arm_recipe(params: ArmParameters, order: int, model_identifier: str) -> Recipe:
    """The recipe of the arm's FMU (`continuum_arm.fmu.slave`)."""
    if not isinstance(params, ArmParameters):
        raise TypeError(f"params: expected ArmParameters, got {type(params).__name__}")
    order = check_order(order)
    tables = load_tables(order, progress=True)  # derives and caches the table when missing or stale
    table = fmu_vars.variables(params.n_sections)
    return Recipe(model_identifier, ENTRY_MODULE, ARM_SLAVE, "build", _config(model_identifier, ARM_SLAVE, table),
                  table, trial_input=("p[1]", 1.0), model=model_file(params, order, tables))


def payload_recipe(payload_params: PayloadParameters, arm: ArmParameters) -> Recipe:
    """The recipe of the payload's FMU (kernel/payload_slave.c), its tip at `arm`'s straight tip."""
    if not isinstance(payload_params, PayloadParameters):
        raise TypeError(f"payload_params: expected PayloadParameters, got {type(payload_params).__name__}")
    tip0 = curve_parametric_tip_positions(arm, np.zeros(arm.n_dof))[-1]
    starts = payload_slave.start_values(payload_params, tip0)
    table = payload_slave.VARIABLES
    return Recipe(PAYLOAD_MODEL_IDENTIFIER, PAYLOAD_ENTRY_MODULE, PAYLOAD_SLAVE, "build-payload",
                  _config(PAYLOAD_MODEL_IDENTIFIER, PAYLOAD_SLAVE, table), table, trial_input=("tip.vz", -0.01),
                  model=payload_model_file(starts))


def controller_recipe(model: bytes, n: int) -> Recipe:
    """The recipe of the tracking controller's FMU of n pressures (kernel/controller_slave.c) whose model
    file is `model` (standalone.controller_model_file)."""
    table = controller_slave.variables(n)
    return Recipe(CONTROLLER_MODEL_IDENTIFIER, CONTROLLER_ENTRY_MODULE, CONTROLLER_SLAVE, "tracking",
                  _config(CONTROLLER_MODEL_IDENTIFIER, CONTROLLER_SLAVE, table), table, trial_input=("tip.x", 0.0),
                  model=model)


def _config(model_identifier: str, c_slave: CSlave, table: Sequence[fmu_vars.Variable]) -> dict:
    """The slave's configuration (fmu/slave.py `read_config`): the C slave (its functions' prefix, its
    library, its model file), the model identifier, description and default experiment, and the
    variables' name, causality, variability and description in value-reference order (the start values
    are the model file's)."""
    return {"format": slave.CONFIG_FORMAT, "prefix": c_slave.prefix, "library": c_slave.library,
            "model_file": c_slave.model_file, "model_identifier": model_identifier,
            "description": c_slave.description, "default_experiment": list(c_slave.default_experiment),
            "variables": [[v.name, v.causality, v.variability, v.description] for v in table]}


def _build(output: Path, recipe: Recipe, python: str | os.PathLike | None = None) -> Path:
    from pythonfmu import FmuBuilder  # build-time dependency only

    if not recipe.model_identifier.isidentifier():
        raise ValueError(f"model_identifier = {recipe.model_identifier!r}: expected a C identifier")
    target = describe_python(python)
    output.parent.mkdir(parents=True, exist_ok=True)

    with tempfile.TemporaryDirectory(prefix="continuum_arm_fmu_") as tmp:
        stage = stage_slave(recipe, Path(tmp) / "stage")
        (stage / PYTHON_ENV).write_text(python_env_text(target), encoding="utf-8")
        (stage / "requirements.txt").write_text(requirements_text(recipe), encoding="utf-8")
        files = [stage / recipe.config_name, stage / PYTHON_ENV, stage / "requirements.txt",
                 stage / recipe.c_slave.model_file, stage / slave.PLATFORM, stage / f"{recipe.slave_module}.py"]
        script = stage / f"{recipe.entry_module}.py"
        loader = _compile_loader(Path(tmp) / "loader.so") if _builds_linux_loader() else None
        _trial_step(stage, target, Path(tmp) / "trial_path", recipe)

        built_dir = Path(tmp) / "built"
        saved_path = list(sys.path)
        try:
            built = FmuBuilder.build_FMU(script, dest=built_dir, project_files=files, **CAPABILITIES)
        finally:
            # FmuBuilder puts the staging folder on sys.path and imports the entry module by name.
            sys.path[:] = saved_path
            recipe.forget_modules()
        licenses = license_entries() if recipe.c_slave.sundials else []
        _postprocess(Path(built), output, model_description(stage, recipe), loader, licenses)
    return output


def requirements_text(recipe: Recipe) -> str:
    """resources/requirements.txt, for `pythonfmu deploy -f FMU`: a comment only (pip installs nothing
    from it), as the FMU runs its slave in C."""
    return (f"# The {recipe.model_identifier} FMU runs its slave in C (resources/{slave.PLATFORM}/"
            f"{recipe.c_slave.library}): it needs no Python package beyond pythonfmu, which it ships.\n")


def stage_slave(recipe: Recipe, stage: Path) -> Path:
    """Stage in the new folder `stage` (the FMU's resources to be) what the slave of `recipe` reads: the
    JSON configuration, the entry and slave modules, the model file, and the slave library with the SUNDIALS
    libraries it needs (in slave.PLATFORM/). Returns `stage`."""
    stage.mkdir(parents=True)
    (stage / recipe.c_slave.model_file).write_bytes(recipe.model)
    binaries = stage / slave.PLATFORM
    binaries.mkdir()
    library = slave_library(recipe.c_slave)
    for path in (library, *bundled_libraries(library, sundials_libraries()[0].parent)):
        shutil.copy2(path, binaries / path.name)
    config = stage / recipe.config_name
    config.write_text(json.dumps(recipe.config, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    for name, text in recipe.sources().items():
        (stage / name).write_text(text, encoding="utf-8")
    return stage


# The capability flags of every FMU of this package (pythonfmu's names of the CoSimulation attributes).
CAPABILITIES = {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True}


def model_description(stage: Path, recipe: Recipe) -> ET.Element:
    """The modelDescription of the FMU of `recipe` (staged in `stage` by `stage_slave`), the one writer
    of both the pythonfmu FMU's and the standalone FMU's: pythonfmu's description of the slave class
    (variables, causality, variability, start values, descriptions, default experiment) with the
    capability flags, completed with what pythonfmu 0.7.0 leaves out: the ``unit`` of every variable and
    the UnitDefinitions (right after <CoSimulation>, as the schema orders them), and
    ModelStructure/InitialUnknowns for the calculated outputs (without them `fmpy validate` fails)."""
    from pythonfmu.builder import get_model_description

    saved_path = list(sys.path)
    try:
        _, root = get_model_description(stage / f"{recipe.entry_module}.py", recipe.entry_module, recipe.slave_class)
    finally:
        sys.path[:] = saved_path
        recipe.forget_modules()
    for option, value in CAPABILITIES.items():
        root.find("CoSimulation").set(option, str(value).lower())
    table = recipe.variables
    scalars = root.find("ModelVariables").findall("ScalarVariable")
    if [sv.get("name") for sv in scalars] != [v.name for v in table]:
        raise RuntimeError("the modelDescription's variables differ from the FMU's variable table")

    for sv, v in zip(scalars, table):
        sv.find("Real").set("unit", v.unit)
    old = root.find("UnitDefinitions")
    if old is not None:
        root.remove(old)
    units = ET.Element("UnitDefinitions")
    for name in sorted({v.unit for v in table}):
        exponents, factor = fmu_vars.UNITS[name]
        unit = ET.SubElement(units, "Unit", name=name)
        base = {k: str(e) for k, e in exponents.items()}
        if factor != 1.0:
            base["factor"] = repr(factor)
        ET.SubElement(unit, "BaseUnit", base)
    position = [child.tag for child in root].index("CoSimulation") + 1
    root.insert(position, units)

    # InitialUnknowns: every output (all are initial="calculated"), depending on all inputs and
    # parameters (no dependencies attribute), after Outputs and Derivatives.
    structure = root.find("ModelStructure")
    old = structure.find("InitialUnknowns")
    if old is not None:
        structure.remove(old)
    initial = ET.Element("InitialUnknowns")
    for index, v in enumerate(table, start=1):
        if v.is_output:
            ET.SubElement(initial, "Unknown", index=str(index))
    kids = [child.tag for child in structure]
    structure.insert(sum(tag in ("Outputs", "Derivatives") for tag in kids), initial)
    ET.indent(root, "  ")
    return root


# ------------------------------------------------------------------------------ the recorded Python

# Run in the target Python: what the loader and the build need to know about it, as JSON.
PYTHON_PROBE = """
import json, os, sys, sysconfig
v = sysconfig.get_config_var
candidates = []
for folder in (v("LIBDIR"), os.path.join(sys.base_prefix, "lib")):
    for name in (v("INSTSONAME"), v("LDLIBRARY"), "libpython%d.%d.so.1.0" % sys.version_info[:2],
                 "libpython%d.%d.so" % sys.version_info[:2]):
        if folder and name and name.endswith((".so", ".so.1.0")):
            candidates.append(os.path.join(folder, name))
libpython = next((c for c in candidates if os.path.isfile(c)), "")
print(json.dumps({
    "executable": sys.executable, "version": "%d.%d" % sys.version_info[:2], "full_version": sys.version,
    "prefix": sys.prefix, "base_prefix": sys.base_prefix, "stdlib": sysconfig.get_path("stdlib"),
    "libpython": os.path.realpath(libpython) if libpython else "", "libpython_candidates": candidates,
}))
"""


def describe_python(python: str | os.PathLike | None = None) -> dict:
    """The interpreter `python` (default: this one) as the FMU records it; refuses one that cannot serve.

    Keys: executable (as given, not resolved: a venv's bin/python selects the venv), version ("3.11"),
    prefix, base_prefix, stdlib, libpython (its shared library, "" if it has none).
    """
    executable = os.path.abspath(os.fspath(python)) if python is not None else sys.executable
    if not (os.path.isfile(executable) and os.access(executable, os.X_OK)):
        raise ValueError(f"--python {python}: {executable} is not an executable file")
    try:
        run = subprocess.run([executable, "-c", PYTHON_PROBE], capture_output=True, text=True,
                             timeout=PROBE_TIMEOUT, env=_clean_python_env())
    except (OSError, subprocess.TimeoutExpired) as err:
        raise ValueError(f"--python {python}: cannot run {executable}: {err}") from err
    if run.returncode != 0:
        raise ValueError(f"--python {python}: {executable} is not a working Python 3:\n{run.stderr[-2000:]}")
    info = json.loads(run.stdout.strip().splitlines()[-1])
    if tuple(int(x) for x in info["version"].split(".")) < (3, 8):
        raise ValueError(f"--python {python}: Python {info['version']}; the FMU needs Python >= 3.8")
    if not info["libpython"]:
        print(f"warning: {executable} has no shared libpython (looked for {', '.join(info['libpython_candidates'])}):"
              f" the FMU will run in Python hosts only, not in native ones", file=sys.stderr)
    return info


def python_env_text(info: dict) -> str:
    """resources/python_env.txt: key=value lines for loader.c (read_env)."""
    fields = {"format": PYTHON_ENV_FORMAT, "version": info["version"], "executable": info["executable"],
              "libpython": info["libpython"], "stdlib": info["stdlib"], "prefix": info["prefix"],
              "built_with": f"built on {socket.gethostname()} for Python {info['full_version'].split()[0]}"}
    for key, value in fields.items():
        if "\n" in str(value) or "\r" in str(value):
            raise ValueError(f"{key} = {value!r}: a path with a line break cannot be recorded")
    return "".join(f"{key}={value}\n" for key, value in fields.items())


def _clean_python_env() -> dict[str, str]:
    """This environment without what would make another Python look at this one's packages."""
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONEXECUTABLE")}


# ------------------------------------------------------------------------------------- the loader

def _builds_linux_loader() -> bool:
    """Only a Linux x86-64 build can compile the linux64 loader; elsewhere pythonfmu's binary stays."""
    return sys.platform.startswith("linux") and platform.machine().lower() in ("x86_64", "amd64")


def c_compiler() -> str:
    """The C compiler for loader.c: $CC, else cc, gcc or clang on PATH."""
    for name in ([os.environ["CC"]] if os.environ.get("CC") else []) + ["cc", "gcc", "clang"]:
        found = shutil.which(name)
        if found:
            return found
    raise FileNotFoundError("building the FMU needs a C compiler, to compile its Linux loader "
                       f"({LOADER_SOURCE}); none found (looked for $CC, cc, gcc, clang on PATH). Install one "
                       "(Debian, Ubuntu: apt-get install gcc) or set CC. It is needed at build time only.")


def _compile_loader(output: Path) -> Path:
    """Compile loader.c into the shared library `output` (only the fmi2 functions exported)."""
    if not LOADER_SOURCE.is_file():
        raise RuntimeError(f"{LOADER_SOURCE} is missing from the continuum_arm package; reinstall it")
    return run_compiler([c_compiler(), "-shared", "-fPIC", "-O2", "-std=gnu11", "-fvisibility=hidden", "-o",
                         str(output), str(LOADER_SOURCE), "-ldl", "-pthread"], "the FMU's loader", output)


def run_compiler(command: list[str], what: str, output: Path, timeout: float = COMPILE_TIMEOUT) -> Path:
    """Run the compiler `command` that writes `output` (`what` it is, for the error); returns `output`."""
    try:
        run = subprocess.run(command, capture_output=True, text=True, timeout=timeout)
    except (OSError, subprocess.TimeoutExpired) as err:
        raise RuntimeError(f"compiling {what} failed: {' '.join(command)}: {err}") from err
    if run.returncode != 0:
        raise RuntimeError(f"compiling {what} failed: {' '.join(command)}\n{run.stderr[-4000:]}")
    return output


# ------------------------------------------------------------------------------------- trial step

def _trial_step(stage: Path, target: dict, path_dir: Path, recipe: Recipe) -> None:
    """Run the staged slave of `recipe` for one step in the target Python, its trial input set: a smoke
    test of the staged FMU code in the Python the FMU is built for (pythonfmu comes from `path_dir`, as the
    FMU ships its own)."""
    import pythonfmu

    shutil.copytree(Path(pythonfmu.__file__).parent, path_dir / "pythonfmu",
                    ignore=shutil.ignore_patterns("__pycache__", "tests", "resources"))
    python = target["executable"]
    name, value = recipe.trial_input
    vr = [v.name for v in recipe.variables].index(name)
    run = subprocess.run([python, "-c", TRIAL_SOURCE, str(stage), str(path_dir), recipe.entry_module,
                          recipe.slave_class, str(vr), repr(value)], capture_output=True,
                         text=True, env=_clean_python_env(), timeout=TRIAL_TIMEOUT)
    if run.returncode != 0:
        raise RuntimeError(f"the staged FMU code failed its trial step in {python} (the Python the FMU is "
                           f"for):\n{run.stdout}{run.stderr}")


TRIAL_TIMEOUT = 300  # s; the trial step takes about a second
TRIAL_SOURCE = """
import importlib, sys
from pathlib import Path
stage = Path(sys.argv[1])
slave_module, slave_class, vr, value = sys.argv[3], sys.argv[4], int(sys.argv[5]), float(sys.argv[6])
sys.path.insert(0, str(stage))
sys.path.append(sys.argv[2])  # pythonfmu, if this Python has none
slave = getattr(importlib.import_module(slave_module), slave_class)(instance_name="trial", resources=str(stage))
slave.setup_experiment(0.0)
slave.enter_initialization_mode()
slave.set_real([vr], [value])
slave.exit_initialization_mode()
ok = slave.do_step(0.0, 1e-3)
errors = [m.msg for m in slave.log_queue if m.status >= 2]
if not ok or errors:
    sys.exit("\\n".join(errors) or "do_step returned False")
"""


def _postprocess(fmu: Path, output: Path, root: ET.Element, loader: Path | None,
                 extra: list[tuple[zipfile.ZipInfo, bytes]]) -> None:
    """Copy `fmu` to `output` with the modelDescription `root` (`model_description`) and the `extra`
    archive entries (the licenses of the libraries the slave carries).

    `loader` (if given) becomes binaries/linux64/<id>.so, and
    pythonfmu's binary of that name moves beside it as PYTHONFMU_BINARY.
    """
    with zipfile.ZipFile(fmu) as z:
        entries = [(info, z.read(info.filename)) for info in z.infolist() if info.filename != MODEL_DESCRIPTION]
    if loader is not None:
        entries = _with_loader(entries, root.find("CoSimulation").get("modelIdentifier"), loader)
    write_fmu(output, root, entries + extra)


def write_fmu(output: Path, root: ET.Element, entries: list[tuple[zipfile.ZipInfo, bytes]]) -> None:
    """Write the FMU `output` (through a .partial file beside it): the modelDescription `root`, then the
    archive entries."""
    xml = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    partial = output.with_name(output.name + ".partial")
    with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr(MODEL_DESCRIPTION, xml)
        for info, data in entries:
            z.writestr(info, data)
    partial.replace(output)


def _with_loader(entries: list[tuple[zipfile.ZipInfo, bytes]], model_identifier: str,
                 loader: Path) -> list[tuple[zipfile.ZipInfo, bytes]]:
    """The archive entries with the loader as binaries/linux64/<id>.so and pythonfmu's binary beside it."""
    name = f"binaries/linux64/{model_identifier}.so"
    found = [(info, data) for info, data in entries if info.filename == name]
    if len(found) != 1:
        raise RuntimeError(f"pythonfmu's FMU has no {name}; cannot install the loader")
    info, data = found[0]
    moved = zipfile.ZipInfo(f"binaries/linux64/{PYTHONFMU_BINARY}", date_time=info.date_time)
    moved.external_attr, moved.compress_type = info.external_attr, info.compress_type
    out = []
    for entry in entries:
        if entry[0].filename == name:
            out += [(info, loader.read_bytes()), (moved, data)]
        else:
            out.append(entry)
    return out
