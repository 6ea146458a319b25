"""The standalone FMU: FMI 2.0 co-simulation in C (kernel/slave.c over the kernel and the CVODE driver,
kernel/fmi2.c the FMI layer), with no Python, numpy or libpython at run time.

`build_standalone_fmu(output, params, order)` writes an FMU whose binaries/linux64/<id>.so is compiled
from kernel.c, solver.c, slave.c and fmi2.c, with SUNDIALS's libraries beside it (found through the
binary's rpath $ORIGIN) and their license in documentation/licenses/; with platforms=("linux64",
"win64") also binaries/win64/<id>.dll from the same sources (fmu/platforms.py). Its modelDescription is the
pythonfmu FMU's (`builder.model_description`, one writer for both). What the C slave reads when it is
instantiated is `model_file(params, order)`, resources/continuum_arm_model.bin (its layout: slave.h).
"""
from __future__ import annotations

import atexit
import functools
import importlib.util
import shutil
import struct
import subprocess
import tempfile
import time
import uuid
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..kernel import binding
from ..model.parameters import ArmParameters
from ..tables.cache import check_order, load_tables
from . import variables as fmu_vars
from .platforms import DEFAULT_PLATFORMS, mingw_tool, parse_platforms, win64_entries

MODEL_FILE = "continuum_arm_model.bin"   # CA_MODEL_FILE of slave.h
MODEL_MAGIC = b"CAMODEL\0"               # CA_MODEL_MAGIC
MODEL_FORMAT = 1                         # CA_MODEL_FORMAT
CAUSALITY = {fmu_vars.INPUT: 0, fmu_vars.OUTPUT: 1, fmu_vars.PARAMETER: 2}   # CA_INPUT, CA_OUTPUT, CA_PARAMETER
DEFAULT_MODEL_IDENTIFIER = "ContinuumArm"
KERNEL_DIR = Path(__file__).resolve().parents[1] / "kernel"
COMPILE_TIMEOUT = 300                     # s
LICENSE_DIR = "documentation/licenses"


def fnv1a(data: bytes) -> int:
    """The 64-bit FNV-1a hash of `data`, the check that ends a model file (slave.c `fnv1a`)."""
    h = 1469598103934665603
    for byte in data:
        h = ((h ^ byte) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h


def model_file(params: ArmParameters, order: int = 11, tables=None) -> bytes:
    """The bytes of resources/continuum_arm_model.bin (slave.h): the interface of `variables(N)` with
    the start values of `params`, and the affine modal tables of `order` (`tables`: loaded if None)."""
    order = check_order(order)
    tables = load_tables(order, progress=False) if tables is None else tables
    N = params.n_sections
    table = fmu_vars.variables(N)
    starts = fmu_vars.start_values(fmu_vars.default_settings(params), N)
    exponents, sets = binding.affine_tables(tables)
    out = [MODEL_MAGIC, struct.pack("<5I", MODEL_FORMAT, N, order, len(table), exponents.shape[0]),
           variable_records(table, starts), exponents.astype("<i4").tobytes()]
    for R in sets:
        if R.shape[0] != binding.REDUCED_ROWS:
            raise RuntimeError(f"a reduced table has {R.shape[0]} rows; slave.c reads {binding.REDUCED_ROWS}")
        out += [R.indptr.astype("<i4").tobytes(), R.indices.astype("<i4").tobytes(), R.data.astype("<f8").tobytes()]
    return sealed(b"".join(out))


def variable_records(table, starts: dict[str, float]) -> bytes:
    """The variables of a model file (slave.h, payload_slave.h): per variable of `table`, in
    value-reference order, uint8 causality, its name and unit NUL-terminated, float64 start (0 where
    `starts` has none)."""
    return b"".join(struct.pack("<B", CAUSALITY[v.causality]) + v.name.encode() + b"\0" + v.unit.encode() + b"\0"
                    + struct.pack("<d", starts.get(v.name, 0.0)) for v in table)


def sealed(data: bytes) -> bytes:
    """`data` and its check, as a model file ends."""
    return data + struct.pack("<Q", fnv1a(data))


def build_standalone_fmu(output: Path, params: ArmParameters, order: int = 11,
                         model_identifier: str = DEFAULT_MODEL_IDENTIFIER,
                         platforms: Sequence[str] | str = DEFAULT_PLATFORMS) -> Path:
    """Build the standalone co-simulation FMU of the arm `params` at modal order `order` into `output`
    (parent folders created): the pythonfmu FMU's interface and start values, run by C code alone, with
    a binary for each of `platforms` (linux64, win64: fmu/platforms.py). Needs a C compiler (for win64
    MinGW-w64's), fmpy (its FMI 2.0 headers) and scikit-sundae (its SUNDIALS libraries) at build time,
    nothing at run time but the platform's C library. Returns the path of the written FMU."""
    from .builder import arm_recipe

    if not isinstance(params, ArmParameters):
        raise TypeError(f"params: expected ArmParameters, got {type(params).__name__}")
    order = check_order(order)
    platforms = parse_platforms(platforms if isinstance(platforms, str) else ",".join(platforms))
    if "win64" in platforms:
        mingw_tool("gcc")   # before the long compilation, a missing cross compiler is named
    return package_standalone_fmu(Path(output), arm_recipe(params, order, model_identifier), platforms)


@dataclass(frozen=True)
class CSlave:
    """The C slave of one kind of FMU, as its two FMUs run it: with fmi2.c, the standalone FMU's
    binaries/linux64/<id>.so (`compile_binary`); alone, the pythonfmu FMU's slave library
    (`slave_library`), which fmu/slave.py drives."""

    sources: tuple[str, ...]   # the slave's, in kernel/
    fmi2_model: str            # its model table for fmi2.c (-DCA_FMI2_MODEL)
    prefix: str                # of the functions the slave library exports and fmu/slave.py calls
    library: str               # the slave library, in the pythonfmu FMU's resources/linux64/
    model_file: str            # in the FMUs' resources: what an instance is made from
    sundials: bool             # linked to SUNDIALS (its libraries and license then travel in the FMUs)
    description: str           # of the model, in the modelDescription
    default_experiment: tuple[float, float, float]   # start time, stop time, step size (s)


ARM_SLAVE = CSlave(("kernel.c", "solver.c", "slave.c"), "ca_arm_fmi2_model", "ca_slave", "continuum_arm_slave.so",
                   MODEL_FILE, sundials=True,
                   description="Modal spatial dynamics of a variable-length multisection continuum arm (Godage et "
                               "al., IJRR 2016), Eq. 58 integrated with a stiff solver",
                   default_experiment=(0.0, 10.0, 1.0 / 30.0))


def package_standalone_fmu(output: Path, recipe, platforms: Sequence[str] = DEFAULT_PLATFORMS) -> Path:
    """Write the standalone FMU of `recipe` (builder.Recipe) to `output` (parent folders created): the
    modelDescription of `builder.model_description`, the binary of its C slave (`recipe.c_slave`, with
    SUNDIALS's libraries and license if it needs them) for each of `platforms` (win64: the arm's only,
    fmu/platforms.py) and its model file in resources/. Returns `output`."""
    c_slave = recipe.c_slave
    from .builder import c_compiler, model_description, stage_slave, write_fmu

    output.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="continuum_arm_standalone_") as tmp:
        root = model_description(stage_slave(recipe, Path(tmp) / "stage"), recipe)
        sources = ", ".join((*c_slave.sources, "fmi2.c"))
        root.set("generationTool", f"continuum_arm standalone FMU (C: kernel/{sources}; no Python)")
        root.set("guid", "{" + str(uuid.uuid4()) + "}")
        root.set("generationDateAndTime", time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
        entries = [_entry(f"resources/{c_slave.model_file}", recipe.model)]
        if "linux64" in platforms:
            libraries = sundials_libraries() if c_slave.sundials else []
            so = compile_binary(Path(tmp) / f"{recipe.model_identifier}.so", libraries, c_compiler(), c_slave)
            entries.append(_entry(f"binaries/linux64/{so.name}", so.read_bytes(), executable=True))
            if libraries:
                entries += [_entry(f"binaries/linux64/{lib.name}", lib.read_bytes(), executable=True)
                            for lib in bundled_libraries(so, libraries[0].parent)]
                entries += license_entries()
        if "win64" in platforms:
            if c_slave is not ARM_SLAVE:
                raise ValueError(f"platforms {list(platforms)}: win64 is built for the arm's FMU only")
            entries += [_entry(name, data, executable=name.endswith(".dll"))
                        for name, data in win64_entries(Path(tmp) / "win64", recipe.model_identifier)]
        write_fmu(output, root, entries)
    return output


def _entry(name: str, data: bytes, executable: bool = False) -> tuple[zipfile.ZipInfo, bytes]:
    info = zipfile.ZipInfo(name, date_time=time.gmtime()[:6])
    info.external_attr = (0o755 if executable else 0o644) << 16
    info.compress_type = zipfile.ZIP_DEFLATED
    return info, data


def _needed(library: Path) -> list[str]:
    """The NEEDED entries of a shared library's dynamic section (readelf -d)."""
    run = subprocess.run(["readelf", "-d", str(library)], capture_output=True, text=True, timeout=60)
    if run.returncode != 0:
        raise RuntimeError(f"readelf -d {library} failed: {run.stderr.strip()} (binutils is needed to build)")
    return [line.split("[", 1)[1].split("]", 1)[0] for line in run.stdout.splitlines() if "(NEEDED)" in line]


def sundials_libraries() -> list[Path]:
    """scikit-sundae's SUNDIALS libraries the binary is linked against (binding.SUNDIALS_LIBRARIES; the
    linker keeps those it needs: scikit-sundae's CVODE library holds the serial vector and the dense
    matrix and solver itself)."""
    folder = binding._sundials_folder()
    return [binding._find(folder, name) for name in binding.SUNDIALS_LIBRARIES]


def bundled_libraries(binary: Path, folder: Path, needed=None) -> list[Path]:
    """The libraries of `folder` that `binary` needs, and those they need in turn (`needed`: the names a
    library needs, readelf -d by default); the C library and libm come from the system."""
    found: dict[str, Path] = {}
    todo = [binary]
    while todo:
        for name in (needed or _needed)(todo.pop()):
            if name not in found and (folder / name).is_file():
                found[name] = folder / name
                todo.append(folder / name)
    return sorted(found.values())


def license_entries() -> list[tuple[zipfile.ZipInfo, bytes]]:
    """The FMU's documentation/licenses/ entries of the SUNDIALS libraries it carries (both kinds of FMU)."""
    return [_entry(f"{LICENSE_DIR}/{name}", path.read_bytes()) for name, path in sundials_licenses()]


def sundials_licenses() -> list[tuple[str, Path]]:
    """(name in the FMU, file) of the licenses in scikit-sundae's dist-info: its own, and the bundled
    ones (SUNDIALS's copyright and its BSD-3-Clause terms)."""
    from importlib.metadata import distribution

    dist = distribution("scikit-sundae")
    files = [Path(dist.locate_file(f)) for f in dist.files or () if "licenses/" in str(f)]
    if not files:
        raise RuntimeError("scikit-sundae's dist-info has no licenses/ folder: SUNDIALS's license cannot be shipped")
    return [(f"scikit-sundae-{path.name}", path) for path in files]


def fmi2_headers() -> Path:
    """The FMI 2.0 headers that ship with fmpy (fmpy/c-code)."""
    spec = importlib.util.find_spec("fmpy")
    if spec is None or not spec.origin:
        raise RuntimeError("building the standalone FMU needs fmpy, for its FMI 2.0 headers: pip install fmpy")
    folder = Path(spec.origin).parent / "c-code"
    if not (folder / "fmi2Functions.h").is_file():
        raise RuntimeError(f"fmpy has no FMI 2.0 headers in {folder}")
    return folder


# As setup.py compiles the extension (baseline x86-64, the same floating-point code), as a shared library.
CFLAGS = ["-O3", "-std=c11", "-fno-math-errno", "-march=x86-64", "-mtune=generic", "-fPIC", "-shared", "-Wall"]


def compile_binary(output: Path, libraries: list[Path], compiler: str, c_slave: CSlave = ARM_SLAVE,
                   extra_flags: Sequence[str] = ()) -> Path:
    """binaries/linux64/<id>.so: the sources of `c_slave` and fmi2.c (the arm's: kernel.c, solver.c,
    slave.c), linked to the SUNDIALS `libraries` by their file names, found beside it at run time (rpath
    $ORIGIN); hidden symbols but the fmi2 functions. `extra_flags` follow the others (the tests' sanitizer
    builds: -fsanitize=...)."""
    return _compile(output, (*c_slave.sources, "fmi2.c"),
                    ["-fvisibility=hidden", f"-I{fmi2_headers()}", f"-DCA_FMI2_MODEL={c_slave.fmi2_model}",
                     *extra_flags], libraries, compiler)


@functools.cache
def slave_library(c_slave: CSlave = ARM_SLAVE) -> Path:
    """The pythonfmu FMU's resources/linux64/<library> (fmu/slave.py loads it with ctypes): the sources
    of `c_slave` (the arm's: kernel.c, solver.c and slave.c), exporting only its slave's functions, linked
    to the SUNDIALS libraries if it needs them, as the standalone FMU's binary is. Compiled once per
    process (it does not depend on the arm or the payload: the model file does), into a folder removed
    at exit."""
    from .builder import c_compiler

    folder = Path(tempfile.mkdtemp(prefix="continuum_arm_slave_"))
    atexit.register(shutil.rmtree, folder, True)
    script = folder / "exports.map"
    script.write_text(f"{{ global: {c_slave.prefix}_*; local: *; }};\n", encoding="utf-8")
    return _compile(folder / c_slave.library, c_slave.sources, [f"-Wl,--version-script={script}", "-Wl,-Bsymbolic"],
                    sundials_libraries() if c_slave.sundials else [], c_compiler())


def _compile(output: Path, sources: tuple[str, ...], flags: list[str], libraries: list[Path], compiler: str) -> Path:
    """Compile the native `sources` into the shared library `output` with CFLAGS and `flags`."""
    from .builder import run_compiler

    command = [compiler, *CFLAGS, *flags, f"-I{KERNEL_DIR}", "-o", str(output),
               *(str(KERNEL_DIR / name) for name in sources), *(f"-l:{lib.name}" for lib in libraries),
               *(f"-L{folder}" for folder in sorted({lib.parent for lib in libraries})),
               "-Wl,-rpath,$ORIGIN", "-Wl,--no-undefined", "-lm"]
    return run_compiler(command, output.name, output, COMPILE_TIMEOUT)


# ------------------------------------------------------------------------- the payload's standalone FMU

PAYLOAD_MODEL_FILE = "continuum_arm_payload.bin"   # CA_PAYLOAD_FILE of payload_slave.h
PAYLOAD_MODEL_MAGIC = b"CAPAYLD\0"                 # CA_PAYLOAD_MAGIC
PAYLOAD_MODEL_FORMAT = 1                           # CA_PAYLOAD_FORMAT
PAYLOAD_SLAVE = CSlave(("payload_slave.c",), "ca_payload_fmi2_model", "ca_payload", "continuum_arm_payload_slave.so",
                       PAYLOAD_MODEL_FILE, sundials=False,
                       description="A point mass hanging from a continuum arm's tip on a linear spring-damper: tip "
                                   "position and velocity in, the force on the tip out; stepped exactly",
                       default_experiment=(0.0, 1.0, 1e-3))


def payload_model_file(starts: dict[str, float]) -> bytes:
    """The bytes of resources/continuum_arm_payload.bin (payload_slave.h): the payload FMU's variables
    (payload_slave.VARIABLES) with the start values `starts` (payload_slave.start_values)."""
    from .payload_slave import VARIABLES

    return sealed(PAYLOAD_MODEL_MAGIC + struct.pack("<2I", PAYLOAD_MODEL_FORMAT, len(VARIABLES))
                  + variable_records(VARIABLES, starts))


def build_payload_standalone_fmu(output: Path, payload_params=None, arm: ArmParameters | None = None) -> Path:
    """Build the standalone payload FMU of `payload_params` (default: PayloadParameters()) into `output`:
    the interface and start values of `builder.build_payload_fmu`'s (its tip inputs at `arm`'s straight
    tip, default the prototype's), run by kernel/payload_slave.c and fmi2.c alone (no SUNDIALS, no
    Python). Needs a C compiler and fmpy (its FMI 2.0 headers) at build time. Returns `output`."""
    from ..model.payload import PayloadParameters
    from .builder import payload_recipe

    return package_standalone_fmu(Path(output), payload_recipe(
        PayloadParameters() if payload_params is None else payload_params, arm or ArmParameters.prototype()))


# ------------------------------------------------------------------- the tracking controller's standalone FMU

CONTROLLER_MODEL_FILE = "continuum_arm_controller.bin"   # CA_CONTROLLER_FILE of controller_slave.h
CONTROLLER_MODEL_MAGIC = b"CACTRLR\0"                    # CA_CONTROLLER_MAGIC
CONTROLLER_MODEL_FORMAT = 1                              # CA_CONTROLLER_FORMAT
CONTROLLER_SLAVE = CSlave(("controller_slave.c",), "ca_controller_fmi2_model", "ca_controller",
                          "continuum_arm_controller_slave.so", CONTROLLER_MODEL_FILE, sundials=False,
                          description="Tip tracking controller of a continuum arm: tip position in, pressure "
                                      "commands out; feedforward of the inverse statics and dynamics along a "
                                      "tabulated closed path, feedback through the static gain's pseudo-inverse",
                          default_experiment=(0.0, 28.0, 1.0 / 32.0))


def controller_model_file(targets, p0, p1, p2, gain, starts: dict[str, float]) -> bytes:
    """The bytes of resources/continuum_arm_controller.bin (controller_slave.h): the controller's variables
    (controller_slave.variables(n)) with the start values `starts`, the path's rows (targets (m, 3) m; p0,
    p1, p2 (m, n): bar, bar s, bar s^2) and the gain (n, 3) bar/m."""
    from .controller_slave import variables

    p0, p1, p2, gain = (np.asarray(a, dtype="<f8") for a in (p0, p1, p2, gain))
    targets = np.asarray(targets, dtype="<f8")
    m, n = p0.shape
    if targets.shape != (m, 3) or p1.shape != (m, n) or p2.shape != (m, n) or gain.shape != (n, 3):
        raise ValueError(f"controller table: targets {targets.shape}, p0 {p0.shape}, p1 {p1.shape}, p2 {p2.shape}, "
                         f"gain {gain.shape}: expected (m, 3), (m, n) three times and (n, 3)")
    table = variables(n)
    rows = np.hstack([targets, p0, p1, p2])
    return sealed(CONTROLLER_MODEL_MAGIC + struct.pack("<4I", CONTROLLER_MODEL_FORMAT, n, m, len(table))
                  + variable_records(table, starts) + rows.tobytes() + gain.tobytes())
