"""The standalone FMU's C code (kernel/slave.c, fmi2.c over the kernel and CVODE) against bad hosts, under
AddressSanitizer and UndefinedBehaviorSanitizer: tests/fmi2_fuzz_host.c, a C host compiled with
-fsanitize=address,undefined -fno-sanitize-recover=all, loads the FMU's binary compiled the same way
(`standalone.compile_binary`, its sources and flags and the sanitizers') and runs one of its parts per
test: random call sequences, invalid arguments, damaged FMU state buffers, a state restored into a fresh
instance, damaged model files. Each test asserts the host's own checks (statuses, log lines, bitwise
outputs: "checks C failures 0") and that no sanitizer reported anything (LeakSanitizer included).

The FMU and both sanitized builds are made once for the module.
"""
from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest

pytest.importorskip("fmpy")   # its FMI 2.0 headers

from sanitized_fmu import ADDRESS, HERE, SANITIZER_ENV, binary, compile_host, interface, sanitized_binary  # noqa: E402
from sanitized_fmu import sanitizer_reports, unpack  # noqa: E402

from continuum_arm import ArmParameters  # noqa: E402
from continuum_arm.tables import cache  # noqa: E402
from continuum_arm.fmu import builder, standalone  # noqa: E402

SEQUENCES = 300      # random call sequences, as the pythonfmu FMU's test makes
CALLS = 14           # calls per sequence
SEED = 1
HOST_TIMEOUT = 300   # s
SUMMARY = re.compile(r"^checks (\d+) failures (\d+)$", re.M)


@pytest.fixture(scope="module")
def built(tmp_path_factory, table_cache, standalone_fmu) -> dict[str, Path]:
    """The prototype's standalone FMU, unpacked; its binary built with ASan and UBSan beside the shipped
    one; the resources of a two-section arm (another FMU of the same binary); the fuzz host."""
    root = tmp_path_factory.mktemp("hardened")
    fmu = standalone_fmu
    other = root / "other_resources"
    other.mkdir()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(cache.CACHE_ENV, str(table_cache))
        (other / standalone.MODEL_FILE).write_bytes(standalone.model_file(ArmParameters.uniform(2)))
    unpacked = unpack(fmu, root / "unpacked")
    return {"fmu": fmu, "unpacked": unpacked, "other": other, "root": root,
            "asan": sanitized_binary(unpacked, "ContinuumArm-asan", ADDRESS),
            "host": compile_host(HERE / "fmi2_fuzz_host.c", root / "fmi2_fuzz_host", ADDRESS)}


def fuzz(built: dict[str, Path], parts: str, library: Path | None = None, tmp: Path | None = None) -> tuple[int, str]:
    """Run the fuzz host's `parts` on the sanitized binary (or `library`); (checks made, stdout)."""
    ports = interface(built["fmu"])
    n_in, n_out, n_par = (len(ports[c]) for c in ("input", "output", "parameter"))
    assert ports["input"] + ports["output"] + ports["parameter"] == list(range(n_in + n_out + n_par))
    workdir = tmp or built["root"]
    command = [str(built["host"]), str(library or built["asan"]), str(built["unpacked"] / "resources"),
               str(built["other"]), str(workdir), str(n_in), str(n_out), str(n_par), str(SEQUENCES), str(CALLS),
               str(SEED), parts]
    run = subprocess.run(command, capture_output=True, text=True, timeout=HOST_TIMEOUT,
                         env={**os.environ, **SANITIZER_ENV})
    reports = sanitizer_reports(run.stderr)
    assert not reports, "\n".join(reports) + "\n" + run.stderr[-6000:]
    failed = [line for line in run.stdout.splitlines() if line.startswith("FAIL")]
    assert run.returncode == 0 and not failed, "\n".join(failed[:30]) or run.stdout[-3000:] + run.stderr[-3000:]
    found = SUMMARY.findall(run.stdout)
    assert found and found[-1][1] == "0", run.stdout[-3000:]
    return int(found[-1][0]), run.stdout


def test_the_sanitized_build_reports_an_overflow_it_is_shown(built, tmp_path):
    """The flags of this module find a heap overflow (so that a clean run below means something)."""
    source = tmp_path / "overflow.c"
    source.write_text("#include <stdlib.h>\nint main(void) { volatile char *p = malloc(8); p[8] = 1; "
                      "free((void *)p); return 0; }\n")
    program = tmp_path / "overflow"
    builder.run_compiler([builder.c_compiler(), *ADDRESS, "-o", str(program), str(source)], "an overflow", program)
    run = subprocess.run([str(program)], capture_output=True, text=True, timeout=60,
                         env={**os.environ, **SANITIZER_ENV})
    assert run.returncode != 0 and sanitizer_reports(run.stderr) and "overflow.c:2" in run.stderr, run.stderr


def test_random_call_sequences_get_the_fmi_statuses(built):
    """300 random sequences of 14 calls (setup, enter, exit, doStep with good and bad arguments, inputs
    finite or not, parameters good or not, outputs and unknown value references set, wrong types,
    terminate, reset, FMU states got, set, serialized and deserialized, debug logging, the last
    successful time): each status as the FMI 2.0 state machine asks, never fmi2Fatal, a log line for
    every non-OK status, and every kind of call made."""
    checks, _ = fuzz(built, "sequences")
    assert checks > SEQUENCES * CALLS


def test_invalid_arguments_are_refused_with_a_line(built):
    """A NULL component for every function; NULL arrays with nvr > 0, nvr = 0; unknown value references
    among known ones (NaN for them, the others read or stored); outputs and fixed parameters set; wrong
    types; NaN and -inf inputs and bad step arguments (discarded, outputs kept bitwise); status queries;
    NULL FMU-state arguments; calls after fmi2Terminate; a NaN parameter; bad fmi2Instantiate arguments
    (malformed percent escapes in the resource URI included), other spellings of a good file: URI, and
    a callbacks struct the host frees after fmi2Instantiate."""
    checks, _ = fuzz(built, "arguments")
    assert checks > 150


def test_damaged_state_buffers_are_refused_and_leave_the_instance_unchanged(built):
    """Empty, truncated and padded buffers; one bit flipped at every byte; random bytes; crafted with an
    intact check (another format, another model, a mode, refusal length or solver flag out of range, a
    size that exceeds the content); the state of a two-section FMU as bytes and as a state object: each
    fmi2Error with a message and no state object, and the instance then steps bitwise as one that saw
    none of it."""
    checks, _ = fuzz(built, "states")
    assert checks > 2000   # one per flipped byte, among others


@pytest.mark.parametrize("build", ["asan", "shipped"])
def test_a_state_restored_into_a_fresh_instance_steps_on_bitwise(built, build):
    """Serialized after 10 planar steps and restored into a fresh instance, into one initialized with
    another mass, and into a terminated one: the outputs at the restore and the 10 steps after it are
    bitwise the original instance's; a state from before initialization makes a stepping instance run as
    a fresh one. On the sanitized binary and on the FMU's own."""
    library = None if build == "asan" else binary(built["unpacked"])
    checks, _ = fuzz(built, "restore", library)
    assert checks > 100


def test_damaged_model_files_are_refused_with_a_line(built, tmp_path):
    """The model file in resources/ empty, truncated, flipped (its check), and crafted with an intact check
    (another format, no sections, another variable count, an input made an output, exponents out of
    range, row pointers out of order, a truncated table): fmi2Instantiate gives NULL and a line naming
    the problem; random bytes changed with the check made intact load or are refused, never a crash."""
    checks, _ = fuzz(built, "models", tmp=tmp_path)
    assert checks > 40
