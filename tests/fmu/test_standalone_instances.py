"""Instances of the standalone FMU share nothing: no mutable global state in its binary or the SUNDIALS
libraries it ships (their symbols and writable sections against those of an empty library built the
same way); eight instances stepped at once on eight threads (tests/fmi2_threads_host.c, a C host with
pthreads) give bitwise the outputs of each alone, on the FMU's own binary, and run clean under
ThreadSanitizer (the binary compiled by `standalone.compile_binary` with -fsanitize=thread, the host
too); several arms in one OSP libcosim execution give bitwise what each gives in an execution of its
own.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fmpy")   # its FMI 2.0 headers

from sanitized_fmu import HERE, SANITIZER_ENV, THREAD, binary, compile_host, interface, sanitized_binary  # noqa: E402
from sanitized_fmu import sanitizer_reports, unpack, value_references  # noqa: E402

from continuum_arm.fmu import builder, standalone  # noqa: E402

INSTANCES = 8
PLAIN_RUN = (1.0, 64)      # s of compressed planar_bending, doSteps: the FMU's own binary
TSAN_RUN = (0.1, 8)        # the same under ThreadSanitizer (5 - 15 x slower), threads only
HOST_TIMEOUT = 300         # s
LINE = re.compile(r"^instance (\d+) status (\d+) identical (-?\d+) checksum ([0-9a-f]{16})$", re.M)
# Sections whose symbols are mutable data (.data.rel.ro is not: the loader makes it read-only, RELRO).
WRITABLE = re.compile(r"^(\.data(?!\.rel\.ro)\S*|\.bss\S*|\.tdata\S*|\.tbss\S*|\*COM\*)$")
SYMBOL = re.compile(r"^([0-9a-f]+) .{7} (\S+)\s+[0-9a-f]+\s+(\S+)$")


@pytest.fixture(scope="module")
def unpacked(standalone_fmu, tmp_path_factory) -> Path:
    return unpack(standalone_fmu, tmp_path_factory.mktemp("instances"))


def _library(folder: Path, name: str, source: str) -> Path:
    """The shared library `name` of C `source`, compiled with the FMU's compiler and flags."""
    (folder / f"{name}.c").write_text(source)
    command = [builder.c_compiler(), *standalone.CFLAGS, "-o", str(folder / f"{name}.so"), str(folder / f"{name}.c")]
    return builder.run_compiler(command, f"the library {name}", folder / f"{name}.so")


@pytest.fixture(scope="module")
def empty_library(tmp_path_factory) -> Path:
    """A shared library of one function: what the toolchain itself puts into a library's data (crtstuff's)."""
    return _library(tmp_path_factory.mktemp("empty"), "empty", "int ca_empty(void) { return 0; }\n")


@pytest.fixture(scope="module")
def dispatch_globals(tmp_path_factory, empty_library) -> set[str]:
    """What a function compiled twice for the CPU (GCC's target_clones, as kernel.c's hot ones) adds to the
    empty library's data: libgcc's record of the CPU's features, written once by its constructor when the
    library loads, before any instance exists, and only read afterwards (none on a toolchain without it)."""
    source = ('#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)\n'
              '__attribute__((target_clones("avx2", "default")))\n#endif\n'
              'double ca_twice(const double *x) { return x[0] * x[1]; }\n')
    library = _library(tmp_path_factory.mktemp("dispatch"), "dispatch", source)
    return _writable_symbols(library) - _writable_symbols(empty_library)


def _symbols(library: Path) -> list[tuple[int, str, str]]:
    """(address, section, name) of the symbol table (objdump -t)."""
    run = subprocess.run(["objdump", "-t", str(library)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    return [(int(m[1], 16), m[2], m[3]) for m in map(SYMBOL.match, run.stdout.splitlines()) if m]


def _writable_symbols(library: Path) -> set[str]:
    """The names of the symbols in writable sections of `library`."""
    return {name for _, section, name in _symbols(library) if WRITABLE.match(section)}


def _writable_sizes(library: Path) -> dict[str, int]:
    """Section name -> size of the writable data sections (readelf -S), .data.rel.ro left out."""
    run = subprocess.run(["readelf", "-SW", str(library)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    found = re.findall(r"\]\s+(\S+)\s+\S+\s+[0-9a-f]+\s+[0-9a-f]+\s+([0-9a-f]+)\s+\S+\s+W", run.stdout)
    return {name: int(size, 16) for name, size in found if WRITABLE.match(name)}


def _relro(library: Path) -> tuple[int, int]:
    """[start, end) of the GNU_RELRO segment (readelf -l)."""
    run = subprocess.run(["readelf", "-lW", str(library)], capture_output=True, text=True, timeout=60)
    field = r"\s+0x([0-9a-f]+)"
    found = re.search("GNU_RELRO" + field * 5, run.stdout)
    assert found, f"{library.name} has no GNU_RELRO segment:\n{run.stdout}"
    start = int(found[2], 16)   # offset, VirtAddr, PhysAddr, FileSiz, MemSiz
    return start, start + int(found[5], 16)


@pytest.mark.parametrize("kind", ["arm", "payload"])
def test_no_mutable_global_state_in_the_binary_or_its_libraries(kind, unpacked, payload_fmus, empty_library,
                                                                 dispatch_globals, tmp_path):
    """The binary's symbols in writable sections are those of an empty library (crtstuff's), and with the
    kernel's hot functions compiled for the CPU those of libgcc's CPU record (`dispatch_globals`):
    none from kernel.c, solver.c, slave.c, payload_slave.c or fmi2.c; their constant tables of pointers
    (.data.rel.ro) lie in the RELRO segment; the shipped SUNDIALS libraries (stripped) have writable
    sections no larger than the empty library's. For the arm's standalone FMU and the payload's."""
    if kind == "payload":
        unpacked = unpack(payload_fmus["standalone"], tmp_path)
    fmu_binary, = [f for f in (unpacked / "binaries" / "linux64").iterdir() if not f.name.startswith("lib")]
    writable, toolchain = _writable_symbols(fmu_binary), _writable_symbols(empty_library)
    assert toolchain <= writable and writable - toolchain <= dispatch_globals, \
        f"mutable globals: {sorted(writable - toolchain - dispatch_globals)}"
    start, end = _relro(fmu_binary)
    tables = [(address, name) for address, section, name in _symbols(fmu_binary) if section.startswith(".data.rel.ro")]
    assert tables and all(start <= address < end for address, _ in tables), (hex(start), hex(end), tables)
    limit = _writable_sizes(empty_library)
    libraries = sorted((unpacked / "binaries" / "linux64").glob("libsundials*"))
    assert libraries or kind == "payload"   # the payload's slave needs no solver
    for library in libraries:
        sizes = _writable_sizes(library)
        assert all(size <= max(limit.get(name, 0), 8) for name, size in sizes.items()), (library.name, sizes, limit)


def _threads(host: Path, library: Path, fmu: Path, unpacked: Path, run: tuple[float, int], alone: bool) -> list[tuple]:
    """Run the threads host; its lines (instance, status, identical, checksum), checked for a clean exit."""
    vr, outputs = value_references(fmu), interface(fmu)["output"]
    assert outputs == list(range(outputs[0], outputs[0] + len(outputs)))
    stop, steps = run
    command = [str(host), str(library), (unpacked / "resources").as_uri(), str(INSTANCES), repr(stop), str(steps),
               "1" if alone else "0", str(vr["p[1]"]), str(vr["p[5]"]), str(vr["p[9]"]), str(vr["tau[9]"]),
               str(outputs[0]), str(len(outputs))]
    done = subprocess.run(command, capture_output=True, text=True, timeout=HOST_TIMEOUT,
                          env={**os.environ, **SANITIZER_ENV})
    reports = sanitizer_reports(done.stderr)
    assert not reports, "\n".join(reports) + "\n" + done.stderr[-8000:]
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    lines = LINE.findall(done.stdout)
    assert [int(k) for k, *_ in lines] == list(range(INSTANCES)), done.stdout
    return [(int(k), int(status), int(identical), checksum) for k, status, identical, checksum in lines]


def test_eight_instances_on_eight_threads_step_bitwise_as_each_alone(standalone_fmu, unpacked, tmp_path):
    """On the FMU's own binary: eight instances, each with its own inputs (planar_bending's pressures
    compressed into 1 s and scaled, a force of its own, an FMU state round trip at the middle step),
    stepped at once on eight threads after a barrier, give bitwise the outputs each gives alone."""
    host = compile_host(HERE / "fmi2_threads_host.c", tmp_path / "fmi2_threads_host", ["-O2"], ("-lpthread",))
    lines = _threads(host, binary(unpacked), standalone_fmu, unpacked, PLAIN_RUN, alone=True)
    assert all(status == 0 and identical == 1 for _, status, identical, _ in lines), lines
    assert len({checksum for *_, checksum in lines}) == INSTANCES, "two instances ran the same numbers"


def test_threadsanitizer_reports_a_race_it_is_shown(tmp_path):
    """The flags of this module find a data race (so that a clean run below means something)."""
    source = tmp_path / "race.c"
    source.write_text("#include <pthread.h>\nstatic int shared;\n"
                      "static void *bump(void *arg) { (void)arg; shared++; return NULL; }\n"
                      "int main(void) { pthread_t a, b; pthread_create(&a, NULL, bump, NULL); "
                      "pthread_create(&b, NULL, bump, NULL); pthread_join(a, NULL); pthread_join(b, NULL); "
                      "return shared == 3; }\n")
    builder.run_compiler([builder.c_compiler(), *THREAD, "-o", str(tmp_path / "race"), str(source), "-lpthread"],
                         "a racy program", tmp_path / "race")
    run = subprocess.run([str(tmp_path / "race")], capture_output=True, text=True, timeout=60,
                         env={**os.environ, **SANITIZER_ENV})
    assert run.returncode != 0 and "data race" in run.stderr and sanitizer_reports(run.stderr)


def test_eight_threads_are_clean_under_threadsanitizer(standalone_fmu, unpacked, tmp_path):
    """The FMU's sources compiled with -fsanitize=thread, eight instances on eight threads at once:
    no report, every status fmi2OK, eight different trajectories."""
    library = sanitized_binary(unpacked, "ContinuumArm-tsan", THREAD)
    host = compile_host(HERE / "fmi2_threads_host.c", tmp_path / "fmi2_threads_host_tsan", THREAD, ("-lpthread",))
    lines = _threads(host, library, standalone_fmu, unpacked, TSAN_RUN, alone=False)
    assert all(status == 0 for _, status, _, _ in lines), lines
    assert len({checksum for *_, checksum in lines}) == INSTANCES


LIBCOSIM_SCRIPT = """
import json, sys
import numpy as np
from continuum_arm.cosim import hosts
fmu, arms, observed, stop, step, out = sys.argv[1:]
arms, observed = json.loads(arms), json.loads(observed)
t = np.arange(round(float(stop) / float(step)) + 1) * float(step)


def execution(names):
    run = hosts.LibcosimRun(float(step))
    for name in names:
        run.add(fmu, name)
    run.observe((name, x) for name in names for x in observed)
    for name in names:   # held from the first step on
        run.manipulator.slave_real_values(run.index[name], [run.vr[name][x] for x in arms[name]],
                                          list(arms[name].values()))
    data = run.steps(t, {}, names[0])
    return {name: data[:, k * len(observed):(k + 1) * len(observed)] for k, name in enumerate(names)}


together = execution(list(arms))
alone = {name: execution([name])[name] for name in arms}
np.savez(out, **{"together " + k: v for k, v in together.items()}, **{"alone " + k: v for k, v in alone.items()})
"""
ARMS = {"arm1": {"p[9]": 6.0}, "arm2": {"p[9]": 4.0, "p[5]": 3.0}, "arm3": {"p[1]": 5.0, "tau[4]": 2.0}}
OBSERVED = [f"q[{k}]" for k in range(1, 10)] + [f"tip[3].{a}" for a in "xyz"]


def test_several_arms_in_one_libcosim_execution_give_each_alone_bitwise(standalone_fmu, tmp_path):
    """Three arms of the standalone FMU with inputs of their own in one libcosim execution, 1 s at 1/32 s:
    the joint and tip outputs of each are bitwise those of the same arm in an execution of its own, and
    no two arms move alike."""
    pytest.importorskip("libcosimpy")
    out = tmp_path / "runs.npz"
    run = subprocess.run([sys.executable, "-c", LIBCOSIM_SCRIPT, str(standalone_fmu), json.dumps(ARMS),
                          json.dumps(OBSERVED), "1.0", repr(1.0 / 32.0), str(out)],
                         capture_output=True, text=True, timeout=HOST_TIMEOUT, cwd=tmp_path)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    with np.load(out) as data:
        runs = {k: data[k] for k in data.files}
    for name in ARMS:
        together, alone = runs["together " + name], runs["alone " + name]
        assert together.shape == (33, len(OBSERVED)) and np.all(np.isfinite(together))
        assert np.array_equal(together, alone), f"{name}: largest difference {np.abs(together - alone).max()!r}"
    finals = [runs["together " + name][-1] for name in ARMS]
    assert all(not np.array_equal(a, b) for k, a in enumerate(finals) for b in finals[k + 1:])
