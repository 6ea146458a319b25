"""The pythonfmu slaves of the arm's FMU and of the payload's: every FMI callback forwarded, one ctypes
call each, to the slave in C (kernel/slave.h, the arm's; kernel/payload_slave.h, the payload's: the ones
the standalone FMUs run), so that the two FMUs of each kind cannot drift apart. The held inputs, the
rate limiter, the step budget, the range guards, the refusals and their messages, the payload's exact
step, the outputs and the FMU state are all the C slave's; its log lines reach the host through
pythonfmu's `log` with their status. One class, `ContinuumArmSlave`, serves both: the configuration
names the C slave.

This file is each FMU's slave module: the builder copies it, as it is, to
resources/continuum_arm_fmu_slave.py (the arm's) or resources/continuum_arm_payload_fmu_slave.py (the
payload's), beside the entry module that pythonfmu runs (resources/continuum_arm_fmu.py, ...; builder.py
`ENTRY_SOURCE`), which imports `ContinuumArmSlave` from it. So it imports the standard library, ctypes
and pythonfmu only, never `continuum_arm`: the FMUs ship no copy of the package, need no numpy or
scipy, and a Python host that runs them keeps importing its own installed `continuum_arm`.
What a slave loads:

- resources/linux64/<library>: its C slave compiled at build time (fmu/standalone.py `slave_library`;
  the arm's with the SUNDIALS libraries beside it, found through its rpath $ORIGIN); in the resources,
  not in binaries/, so that pythonfmu's builder, which instantiates the slave in a copy of the
  resources folder, finds it too;
- resources/<model file>: the model file the C slave is made from (slave.h, payload_slave.h;
  fmu/standalone.py `model_file`, `payload_model_file`);
- resources/CONFIG_NAME: the C slave (the prefix of its functions, its library and model file), the
  model identifier, description and default experiment, and the variables' causality, variability and
  description, registered only when pythonfmu writes the modelDescription at build time (`to_xml`).

pythonfmu 0.7.0 imports the entry module once per process by name and executes it again at every
fmi2Instantiate; this module is imported once per process, by the entry module's first import (FMUs of
different arms in one process share it). pythonfmu calls fmi2Reset by making a new slave object; each
instance finds its library and model file through the resources folder pythonfmu hands to
``__init__``, never through this module's file.
"""
from __future__ import annotations

import ctypes
import hashlib
import json
from pathlib import Path
from types import SimpleNamespace

from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

PLATFORM = "linux64"
CONFIG_NAME = "continuum_arm_fmu.json"   # in resources/, written by the builder
CONFIG_FORMAT = 3                        # layout version of that file (3: it names the C slave)
WARNING = 1                              # CA_WARNING of fmi2_model.h: a doStep that ran (fmi2OK for pythonfmu)
LOG_FN = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p)   # ca_fmi2_log_fn
_REFS = ctypes.POINTER(ctypes.c_uint32)
_VALUES = ctypes.POINTER(ctypes.c_double)
_SIGNATURES = {   # name: (restype, argtypes) of the C slave's functions called here, after its prefix
    "new_from_file": (ctypes.c_void_p, [ctypes.c_char_p, LOG_FN, ctypes.c_void_p]),
    "free": (None, [ctypes.c_void_p]),
    "get_real": (ctypes.c_int, [ctypes.c_void_p, _REFS, ctypes.c_size_t, _VALUES]),
    "set_real": (ctypes.c_int, [ctypes.c_void_p, _REFS, ctypes.c_size_t, _VALUES]),
    "not_real": (ctypes.c_int, [ctypes.c_void_p, ctypes.c_char_p, _REFS, ctypes.c_size_t, ctypes.c_char_p]),
    "setup_experiment": (ctypes.c_int, [ctypes.c_void_p, ctypes.c_double]),
    "enter_initialization": (ctypes.c_int, [ctypes.c_void_p]),
    "exit_initialization": (ctypes.c_int, [ctypes.c_void_p]),
    "do_step": (ctypes.c_int, [ctypes.c_void_p, ctypes.c_double, ctypes.c_double]),
    "terminate": (ctypes.c_int, [ctypes.c_void_p]),
    "state_size": (ctypes.c_size_t, [ctypes.c_void_p]),
    "get_state": (ctypes.c_int, [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_size_t]),
    "set_state": (ctypes.c_int, [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_size_t]),
}
_LIBRARIES: dict[tuple[str, str], SimpleNamespace] = {}   # (SHA-256 of a slave library, prefix) -> its functions
_CACHED_REFS = 64                         # value-reference arrays kept per instance (hosts reuse a few lists)


def slave_library(resources: str | Path, library: str, prefix: str) -> SimpleNamespace:
    """The functions <prefix>_<name> of the compiled slave resources/linux64/<library> of the FMU whose
    resources folder is `resources`, as attributes <name>, their signatures declared.

    Loaded once per process for each content of the file, wherever it lies: a host that unpacks the FMU
    into a new folder for every run (fmpy's `simulate_fmu`) gets the copy loaded first (its folder may be
    gone: the mapping stays), not one more copy a run, which ctypes never unloads (about 220 kB each)."""
    path = Path(resources).resolve() / PLATFORM / library
    key = (hashlib.sha256(path.read_bytes()).hexdigest(), prefix)
    functions = _LIBRARIES.get(key)
    if functions is None:
        lib = ctypes.CDLL(str(path))
        functions = SimpleNamespace()
        for name, (restype, argtypes) in _SIGNATURES.items():
            function = getattr(lib, f"{prefix}_{name}")
            function.restype, function.argtypes = restype, argtypes
            setattr(functions, name, function)
        _LIBRARIES[key] = functions
    return functions


def read_config(resources: str | Path) -> dict:
    """The builder's configuration in a resources folder."""
    path = Path(resources) / CONFIG_NAME
    config = json.loads(path.read_text(encoding="utf-8"))
    if config.get("format") != CONFIG_FORMAT:
        raise ValueError(f"{path}: format = {config.get('format')!r}, expected {CONFIG_FORMAT}")
    return config


class ContinuumArmSlave(Fmi2Slave):
    """An FMI 2.0 CS slave of this package, the arm's or the payload's: every callback forwarded to the C
    slave that the configuration names (its functions' prefix, its library, its model file), which also
    gives the model identifier, the description and the default experiment."""

    author = "continuum_arm"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._ptr = None
        self._config = config = read_config(self.resources)
        self.modelName = config["model_identifier"]
        self.description = config["description"]
        self.default_experiment = DefaultExperiment(*config["default_experiment"])
        self._lib = slave_library(self.resources, config["library"], config["prefix"])
        self._log_fn = LOG_FN(self._log)   # kept: the C slave calls it as long as it lives
        self._refs: dict[tuple, ctypes.Array] = {}
        model = Path(self.resources) / config["model_file"]
        self._ptr = self._lib.new_from_file(str(model).encode(), self._log_fn, None)
        if not self._ptr:
            raise RuntimeError(f"the C slave {config['prefix']} refused {model}: "
                               + "; ".join(m.msg for m in self.log_queue if m.status >= Fmi2Status.error))

    def __del__(self):
        if getattr(self, "_ptr", None):
            self._lib.free(self._ptr)
            self._ptr = None

    def _log(self, env, status, message) -> None:
        self.log(message.decode("utf-8", "replace"), Fmi2Status(status))

    def _array(self, vrs) -> ctypes.Array:
        """vrs as a C array of value references (cached: hosts pass the same lists step after step)."""
        key = tuple(vrs)
        refs = self._refs.get(key)
        if refs is None:
            if len(self._refs) >= _CACHED_REFS:
                self._refs.clear()
            refs = self._refs[key] = (ctypes.c_uint32 * len(key))(*key)
        return refs

    def to_xml(self, model_options=None):
        """pythonfmu's modelDescription (at build time): the variables of the configuration registered
        in value-reference order, their start values read from the C slave (`get_real`)."""
        for name, causality, variability, description in self._config["variables"]:
            self.register_variable(Real(name, causality=Fmi2Causality[causality], description=description,
                                        variability=Fmi2Variability[variability]), nested=False)
        return super().to_xml(model_options or {})

    # -- FMI callbacks: one call of the C slave each ------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._lib.setup_experiment(self._ptr, start_time)

    def enter_initialization_mode(self):
        self._lib.enter_initialization(self._ptr)

    def exit_initialization_mode(self):
        self._lib.exit_initialization(self._ptr)   # a refusal is logged (the loader: fmi2Error)

    def do_step(self, current_time, step_size):
        return self._lib.do_step(self._ptr, current_time, step_size) <= WARNING

    def terminate(self):
        self._lib.terminate(self._ptr)

    def get_real(self, vrs):
        values = (ctypes.c_double * len(vrs))()
        self._lib.get_real(self._ptr, self._array(vrs), len(vrs), values)
        return values[:]

    def set_real(self, vrs, values):
        self._lib.set_real(self._ptr, self._array(vrs), len(vrs), (ctypes.c_double * len(vrs))(*values))

    def _not_real(self, function: bytes, vrs, kind: bytes) -> None:
        self._lib.not_real(self._ptr, function, self._array(vrs), len(vrs), kind)

    def get_integer(self, vrs):
        self._not_real(b"fmi2GetInteger", vrs, b"Integer")
        return [0] * len(vrs)

    def get_boolean(self, vrs):
        self._not_real(b"fmi2GetBoolean", vrs, b"Boolean")
        return [False] * len(vrs)

    def get_string(self, vrs):
        self._not_real(b"fmi2GetString", vrs, b"String")
        return [""] * len(vrs)

    def set_integer(self, vrs, values):
        self._not_real(b"fmi2SetInteger", vrs, b"Integer")

    def set_boolean(self, vrs, values):
        self._not_real(b"fmi2SetBoolean", vrs, b"Boolean")

    def set_string(self, vrs, values):
        self._not_real(b"fmi2SetString", vrs, b"String")

    # -- FMU state: the C slave's bytes (slave.h), which pythonfmu keeps, serializes and restores as they are
    def _get_fmu_state(self) -> bytes:
        size = self._lib.state_size(self._ptr)
        buffer = ctypes.create_string_buffer(size)
        self._lib.get_state(self._ptr, buffer, size)
        return buffer.raw

    def _set_fmu_state(self, state) -> None:
        self._lib.set_state(self._ptr, state, len(state))   # a refusal is logged (the loader: fmi2Error)

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return state

    @staticmethod
    def _fmu_state_from_bytes(state) -> bytes:
        return bytes(state)   # checked when it is set (the C slave's set_state)

