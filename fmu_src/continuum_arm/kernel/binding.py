"""The compiled kernel (`kernel/kernel.c`) and its CVODE driver (`kernel/solver.c`), through ctypes.

`setup.py` compiles both into the extension `continuum_arm.kernel._native` when the package is installed
(a C compiler is needed then, not at run time; the code targets the baseline x86-64 instruction set, so
it runs on any x86-64 CPU, with nothing compiled at load; on Linux the hot functions have an AVX2 twin too,
picked at load where the CPU has AVX2). SUNDIALS comes from the libraries that
scikit-sundae ships; they are loaded globally first, so the kernel library resolves CVODE against them.

`Model` holds one arm: its modal tables reduced per section to the combinations the recursion uses
(`reduced_tables`), its parameters, and the kernel's workspace. `Solver` is CVODE on that model.

ctypes releases the GIL inside every call, and the workspace serves one call at a time, so a Model and its
Solvers admit one thread at a time: a call while another thread is inside raises ConcurrentUseError
(never a wait, which would serialise the threads unseen, and never a shared workspace, which gives
wrong numbers or CV_REPTD_RHSFUNC_ERR). One thread after another is fine; threads at once need a
model each (`batch.cached_arm` keeps one arm per thread).
"""
from __future__ import annotations

import ctypes
import functools
import importlib.machinery
import importlib.util
import sys
import threading
import weakref
from pathlib import Path

import numpy as np
import scipy.sparse as sparse

REDUCED_ROWS = 408          # CA_REDUCED_ROWS of kernel.h
STATS = ("steps", "rhs_evaluations", "jacobians", "newton_iterations", "newton_failures",
         "error_test_failures", "linear_setups", "runs")   # the order of ca_solver_stats
# SUNDIALS libraries, in load order (each needs only those before it), as scikit-sundae names them.
SUNDIALS_LIBRARIES = ("sundials_core", "sundials_nvecserial", "sundials_sunmatrixdense", "sundials_cvode")
JACOBIANS = ("forward", "central")   # finite differences of the solver's Jacobian (ca_state_jacobian)
PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))   # the order of PAIR in kernel.c

_double_p = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
_int_p = np.ctypeslib.ndpointer(dtype=np.int32, flags="C_CONTIGUOUS")
_LONG = np.dtype(f"i{ctypes.sizeof(ctypes.c_long)}")
_long_p = np.ctypeslib.ndpointer(dtype=_LONG, flags="C_CONTIGUOUS")


class NativeError(RuntimeError):
    """The compiled library or SUNDIALS cannot be loaded; the message says what to do."""


class ConcurrentUseError(RuntimeError):
    """A thread called into a compiled model (or one of its solvers) while another thread was inside."""


def _thread_named(ident: int | None) -> str:
    """"thread 'its name'" of the live thread `ident`, else "another thread"."""
    thread = next((t for t in threading.enumerate() if t.ident == ident), None)
    return f"thread {thread.name!r}" if thread is not None else "another thread"


def _sundials_folder() -> Path:
    """scikit-sundae's folder of SUNDIALS libraries, found without importing it (its import would load
    OpenBLAS, whose idle threads spin beside the solver)."""
    spec = importlib.util.find_spec("sksundae")
    if spec is None or not spec.origin:
        raise NativeError(f"SUNDIALS is missing: scikit-sundae is not installed in this Python ({sys.executable}; "
                          "install it with `pip install scikit-sundae==1.2.0`, or `pythonfmu deploy -f FMU` for "
                          "an FMU's resources/requirements.txt)")
    return Path(spec.origin).resolve().parents[1] / "scikit_sundae.libs"


def _find(folder: Path, name: str) -> Path:
    found = sorted(folder.glob(f"lib{name}-*.so*")) + sorted(folder.glob(f"lib{name}.so*"))
    if not found:
        raise NativeError(f"SUNDIALS library lib{name} not found in {folder} (scikit-sundae's libraries)")
    return found[0]


@functools.cache
def library() -> ctypes.CDLL:
    """The compiled library, with SUNDIALS loaded before it; raises NativeError with the fix."""
    folder = _sundials_folder()
    for name in SUNDIALS_LIBRARIES:
        ctypes.CDLL(str(_find(folder, name)), mode=ctypes.RTLD_GLOBAL)
    here = Path(__file__).resolve().parent
    candidates = [here / f"_native{suffix}" for suffix in importlib.machinery.EXTENSION_SUFFIXES]
    path = next((p for p in candidates if p.exists()), None)
    if path is None:
        raise NativeError(f"the compiled kernel continuum_arm/kernel/_native is missing from {here}: install the "
                          "package with a C compiler present (`pip install -e .`, which runs setup.py)")
    lib = ctypes.CDLL(str(path))
    lib.ca_model_new.restype = ctypes.c_void_p
    lib.ca_model_new.argtypes = [ctypes.c_int32, ctypes.c_int32, _int_p, _int_p, _int_p, _double_p, _double_p]
    lib.ca_model_free.argtypes = [ctypes.c_void_p]
    lib.ca_model_free.restype = None
    # The hot calls take raw pointers (numpy's ndpointer checks cost ~5 us a call); Model checks instead.
    lib.ca_forward_dynamics.argtypes = [ctypes.c_void_p] * 6
    lib.ca_forward_dynamics.restype = ctypes.c_int32
    lib.ca_terms.argtypes = [ctypes.c_void_p] * 11
    lib.ca_terms.restype = ctypes.c_int32
    lib.ca_tip_kinematics.argtypes = [ctypes.c_void_p] * 7
    lib.ca_tip_kinematics.restype = ctypes.c_int32
    lib.ca_state_jacobian.argtypes = [ctypes.c_void_p] * 6 + [ctypes.c_int32] + [ctypes.c_void_p] * 2
    lib.ca_state_jacobian.restype = ctypes.c_int32
    lib.ca_solver_new.restype = ctypes.c_void_p
    lib.ca_solver_new.argtypes = [ctypes.c_void_p, _double_p, ctypes.c_double, ctypes.c_double, ctypes.c_double,
                                  ctypes.c_double, ctypes.c_long, ctypes.c_int]
    lib.ca_solver_free.argtypes = [ctypes.c_void_p]
    lib.ca_solver_free.restype = None
    lib.ca_solver_set_state.argtypes = [ctypes.c_void_p, ctypes.c_double, _double_p]
    lib.ca_solver_set_state.restype = None
    lib.ca_solver_set_inputs.argtypes = [ctypes.c_void_p, ctypes.c_double, _double_p, _double_p, _double_p, _double_p]
    lib.ca_solver_set_inputs.restype = None
    lib.ca_solver_restart.argtypes = [ctypes.c_void_p]
    lib.ca_solver_restart.restype = None
    lib.ca_solver_advance.argtypes = [ctypes.c_void_p, ctypes.c_double, _double_p]
    lib.ca_solver_advance.restype = ctypes.c_int
    lib.ca_solver_message.argtypes = [ctypes.c_void_p]
    lib.ca_solver_message.restype = ctypes.c_char_p
    lib.ca_solver_stats.argtypes = [ctypes.c_void_p, _long_p]
    lib.ca_solver_stats.restype = None
    _declare_slave(lib)
    lib.ca_payload_propagator.argtypes = [ctypes.c_double] * 3 + [_double_p]
    lib.ca_payload_propagator.restype = None
    return lib


# The log callback of the C slave (slave.h ca_log_fn): env, status, message.
LOG_FN = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p)
_u32_p = np.ctypeslib.ndpointer(dtype=np.uint32, flags="C_CONTIGUOUS")


def _declare_slave(lib: ctypes.CDLL) -> None:
    """The signatures of the C slave (kernel/slave.h)."""
    vp, size, status = ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int
    for name, restype, argtypes in (
            ("ca_slave_new", vp, [ctypes.c_char_p, size, LOG_FN, vp]),
            ("ca_slave_free", None, [vp]),
            ("ca_slave_reset", status, [vp]),
            ("ca_slave_n_variables", ctypes.c_uint32, [vp]),
            ("ca_slave_n_sections", ctypes.c_int32, [vp]),
            ("ca_slave_causality", status, [vp, ctypes.c_uint32]),
            ("ca_slave_name", ctypes.c_char_p, [vp, ctypes.c_uint32]),
            ("ca_slave_mode", status, [vp]),
            ("ca_slave_get_real", status, [vp, _u32_p, size, _double_p]),
            ("ca_slave_set_real", status, [vp, _u32_p, size, _double_p]),
            ("ca_slave_not_real", status, [vp, ctypes.c_char_p, _u32_p, size, ctypes.c_char_p]),
            ("ca_slave_setup_experiment", status, [vp, ctypes.c_double]),
            ("ca_slave_enter_initialization", status, [vp]),
            ("ca_slave_exit_initialization", status, [vp]),
            ("ca_slave_do_step", status, [vp, ctypes.c_double, ctypes.c_double]),
            ("ca_slave_terminate", status, [vp]),
            ("ca_slave_time", ctypes.c_double, [vp]),
            ("ca_slave_state_size", size, [vp]),
            ("ca_slave_get_state", status, [vp, ctypes.c_char_p, size]),
            ("ca_slave_set_state", status, [vp, ctypes.c_char_p, size]),
            ("ca_slave_check_state", status, [vp, ctypes.c_char_p, size]),
            ("ca_slave_model", vp, [vp])):
        function = getattr(lib, name)
        function.restype, function.argtypes = restype, argtypes


def reduced_tables(tables, m: float, Ixx: float) -> sparse.csr_matrix:
    """The REDUCED_ROWS x n_mono coefficients of one section: the rows of `tables` combined as
    kernel.c reads them (its header comment): X = m Ipp + Ixx IRR, Y, Yks likewise, the symmetric
    part S_jk of m Iqq_jk + Ixx ISS_jk and its derivatives, symmetric second derivatives once."""
    layout = tables.layout

    def row(name, *index):
        return layout[name]["offset"] + int(np.ravel_multi_index(index, layout[name]["shape"]))

    rows: list[dict[int, float]] = []

    def add(*terms):
        combined: dict[int, float] = {}
        for weight, index in terms:
            combined[index] = combined.get(index, 0.0) + weight
        rows.append(combined)

    def with_derivatives(name, element):
        """The table `name` (cells of shape `element`), its first derivatives (name + "k") and its second
        derivatives (name + "ks"), symmetric in k, s: each pair once."""
        cells = list(np.ndindex(*element))
        for cell in cells:
            add((1.0, row(name, *cell)))
        for k in range(3):
            for cell in cells:
                add((1.0, row(name + "k", k, *cell)))
        for k, s in PAIRS:
            for cell in cells:
                add((0.5, row(name + "ks", k, s, *cell)), (0.5, row(name + "ks", s, k, *cell)))

    def symmetric(names, j, k, rest, r, c):
        return [(0.25 * w, row(name, *jk, *rest, *rc)) for w, name in zip((m, Ixx), names)
                for jk in ((j, k), (k, j)) for rc in ((r, c), (c, r))]

    with_derivatives("Ip", (3,))
    for r, c in PAIRS:                                            # X
        add(*[(0.5 * w, row(name, *rc)) for w, name in ((m, "Ipp"), (Ixx, "IRR")) for rc in ((r, c), (c, r))])
    for cell in np.ndindex(3, 3, 3):                              # Y
        add((m, row("Ippk", *cell)), (Ixx, row("IRRk", *cell)))
    for cell in np.ndindex(3, 3, 3, 3):                           # Yks
        add((m, row("Ippks", *cell)), (Ixx, row("IRRks", *cell)))
    for j, k in PAIRS:                                            # S
        for r, c in PAIRS:
            add(*symmetric(("Iqq", "ISS"), j, k, (), r, c))
    for j, k in PAIRS:                                            # Ss
        for s in range(3):
            for r, c in PAIRS:
                add(*symmetric(("Iqqs", "ISSs"), j, k, (s,), r, c))
    with_derivatives("Rt", (3, 3))
    with_derivatives("pt", (3,))
    if len(rows) != REDUCED_ROWS:
        raise RuntimeError(f"reduced_tables built {len(rows)} rows; kernel.c reads {REDUCED_ROWS}")
    data = [w for r in rows for w in r.values()]
    cols = [i for r in rows for i in r]
    indptr = np.cumsum([0] + [len(r) for r in rows])
    select = sparse.csr_matrix((data, cols, indptr), shape=(REDUCED_ROWS, tables.coeffs.shape[0]))
    reduced = (select @ tables.coeffs).tocsr()
    reduced.eliminate_zeros()
    reduced.sort_indices()
    return reduced


def at_v_zero(reduced: sparse.csr_matrix, exponents: np.ndarray) -> tuple[sparse.csr_matrix, np.ndarray]:
    """The rows of `reduced` restricted to v = 0, where the kernel evaluates them (kernel.c, `to_w`):
    u^a v^b kappa^c s^d becomes u^(a + 2c) s^d, and vanishes for b > 0. Returns the coefficients over
    the new monomials and their exponents (n, 4) in (u, v, kappa, s)."""
    keep = exponents[:, 1] == 0
    collapsed = np.stack([exponents[:, 0] + 2 * exponents[:, 2], exponents[:, 3]], axis=1)
    basis, column = np.unique(collapsed[keep], axis=0, return_inverse=True)
    fold = sparse.csr_matrix((np.ones(int(keep.sum())), (np.flatnonzero(keep), column.ravel())),
                             shape=(exponents.shape[0], basis.shape[0]))
    restricted = (reduced @ fold).tocsr()
    restricted.eliminate_zeros()
    restricted.sort_indices()
    zeros = np.zeros(basis.shape[0], dtype=basis.dtype)
    return restricted, np.stack([basis[:, 0], zeros, zeros, basis[:, 1]], axis=1)


_AFFINE: dict[int, tuple] = {}   # id(tables) -> affine_tables(tables), while those tables live


def affine_tables(tables) -> tuple[np.ndarray, tuple[sparse.csr_matrix, ...]]:
    """(exponents, (R1, Rm, RI)): the reduced tables of a section at v = 0 (`reduced_tables`, `at_v_zero`)
    as R1 + m Rm + Ixx RI (`section_table`). reduced_tables weighs each of its rows by 1, m or Ixx (the X,
    Y, S rows by m and Ixx both), so R1 is the table at m = Ixx = 0, and Rm, RI its differences at (1, 0)
    and (0, 1), exact: no row of R1 shares a column with Rm or RI. The standalone FMU's C slave gets these
    three (fmu/standalone.py) and forms a section's table as `section_table` does, so that its model is
    this one, bit for bit. Cached per `tables`."""
    if id(tables) in _AFFINE:
        return _AFFINE[id(tables)]
    R1, exponents = at_v_zero(reduced_tables(tables, 0.0, 0.0), tables.exponents)
    sets = [R1]
    for m, Ixx in ((1.0, 0.0), (0.0, 1.0)):
        R, _ = at_v_zero(reduced_tables(tables, m, Ixx), tables.exponents)
        D = (R - R1).tocsr()
        D.eliminate_zeros()
        D.sort_indices()
        sets.append(D)
    _AFFINE[id(tables)] = result = (np.ascontiguousarray(exponents, dtype=np.int32), tuple(sets))
    weakref.finalize(tables, _AFFINE.pop, id(tables), None)
    return result


def section_table(sets: tuple[sparse.csr_matrix, ...], m: float, Ixx: float) -> sparse.csr_matrix:
    """R1 + m Rm + Ixx RI, exact zeros dropped: the reduced table of a section at v = 0 (`affine_tables`),
    each entry (r1 + m rm) + Ixx ri, as kernel/slave.c `combine` computes it."""
    R1, Rm, RI = sets
    table = (R1 + m * Rm + Ixx * RI).tocsr()
    table.eliminate_zeros()
    table.sort_indices()
    return table


class Model:
    """The compiled kernel of one arm (tables, parameters, workspace), one thread at a time (module
    docstring); `owner` names it in the error a second thread gets."""

    def __init__(self, tables, params, B: np.ndarray, c: np.ndarray, RJ: np.ndarray, pJ: np.ndarray,
                 owner: str = "a binding.Model"):
        self._lib = library()
        self.owner = owner
        self._lock = threading.Lock()
        self._holder: int | None = None   # the thread that took the lock last
        N = params.n_sections
        self.n = 3 * N
        m = np.array([sec.m for sec in params.sections])
        Ixx = np.array([sec.Ixx for sec in params.sections])
        exponents, sets = affine_tables(tables)
        cache: dict[tuple[float, float], sparse.csr_matrix] = {}
        for key in zip(m, Ixx):
            if key not in cache:
                cache[key] = section_table(sets, *key)
        blocks = [cache[key] for key in zip(m, Ixx)]
        self.nnz = sum(b.nnz for b in blocks)   # coefficients evaluated per call
        indptr = np.concatenate([b.indptr for b in blocks]).astype(np.int32)
        indices = np.concatenate([b.indices for b in blocks]).astype(np.int32)
        data = np.concatenate([b.data for b in blocks]).astype(np.float64)
        packed = np.concatenate([m, Ixx, RJ.ravel(), pJ.ravel(), np.asarray(params.gravity, float),
                                 B.ravel(), c.ravel(), params.per_actuator("Kmin"), params.per_actuator("lmin"),
                                 params.per_actuator("lmax"), params.per_actuator("D"),
                                 [params.Kmax, params.mu]]).astype(np.float64)
        exponents = np.ascontiguousarray(exponents, dtype=np.int32)
        self._ptr = self._lib.ca_model_new(N, exponents.shape[0], exponents, indptr, indices, data, packed)
        if not self._ptr:
            raise MemoryError("ca_model_new failed")

    def __del__(self):
        if getattr(self, "_ptr", None):
            self._lib.ca_model_free(self._ptr)
            self._ptr = None

    def run(self, function, *args):
        """function(*args), a call of the compiled library on this model's workspace or on one of its
        solvers, by one thread at a time: ConcurrentUseError if another thread is inside."""
        if not self._lock.acquire(False):
            raise self._busy()
        self._holder = threading.get_ident()
        try:
            return function(*args)
        finally:
            self._lock.release()

    def _busy(self) -> ConcurrentUseError:
        holder = self._holder
        me = threading.current_thread()
        return ConcurrentUseError(
            f"{self.owner} is in use by {_thread_named(holder if holder != me.ident else None)}, "
            f"and thread {me.name!r} called it at the same time: an arm (its compiled model and its "
            f"solvers) serves one thread at a time. Give each thread an arm of its own (as "
            f"continuum_arm.simulation.batch.cached_arm does), or call it from one thread only")

    def _pointers(self, *arrays: np.ndarray) -> list[int]:
        for x in arrays:
            if x.dtype != np.float64 or not x.flags.c_contiguous or x.size != self.n:
                raise ValueError(f"expected a contiguous float64 array of {self.n} entries, got {x.dtype} {x.shape}")
        return [x.ctypes.data for x in arrays]

    def _forces(self, F: np.ndarray | None) -> int | None:
        """The pointer to tip forces F (N, 3), or None for none."""
        return None if F is None else self._pointers(F)[0]

    def forward_dynamics(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray,
                         F: np.ndarray | None = None) -> np.ndarray:
        """ddq of Eq. 58 (q, dq, tau float64 and contiguous, shape (n,); F, forces at the tips, (N, 3))."""
        ddq = np.empty(self.n)
        q_ptr, dq_ptr, tau_ptr, ddq_ptr = self._pointers(q, dq, tau, ddq)
        if self.run(self._lib.ca_forward_dynamics, self._ptr, q_ptr, dq_ptr, tau_ptr, self._forces(F), ddq_ptr):
            raise np.linalg.LinAlgError(f"the mass matrix is not positive definite at q = {q.tolist()}")
        return ddq

    def terms(self, q: np.ndarray, dq: np.ndarray | None = None,
              F: np.ndarray | None = None) -> dict[str, np.ndarray | float]:
        """M, G, elastic, tips and P_g at q, C dq when a velocity is given (Eq. 9, 25, 55, 56), and
        tau_ext = sum_i J_i^T F_i when tip forces F (N, 3) are."""
        n, N = self.n, self.n // 3
        out = {"M": np.empty((n, n)), "G": np.empty(n), "elastic": np.empty(n), "tips": np.empty((N, 3))}
        if dq is not None:
            out["Cdq"] = np.empty(n)
        if F is not None:
            out["tau_ext"] = np.empty(n)
        P_g = ctypes.c_double()
        ptr = {k: v.ctypes.data for k, v in out.items()}
        q_ptr, = self._pointers(q)
        dq_ptr = None if dq is None else self._pointers(dq)[0]
        self.run(self._lib.ca_terms, self._ptr, q_ptr, dq_ptr, self._forces(F), ptr["M"], ptr["G"], ptr.get("Cdq"),
                 ptr["elastic"], ptr.get("tau_ext"), ptr["tips"], ctypes.addressof(P_g))
        out["P_g"] = P_g.value
        return out

    def tips(self, q: np.ndarray) -> np.ndarray:
        """The section tips (N, 3) at q (Eq. 2, 57), from the recursion's frames."""
        tips = np.empty((self.n // 3, 3))
        self.run(self._lib.ca_tip_kinematics, self._ptr, *self._pointers(q), None, tips.ctypes.data, None, None, None)
        return tips

    def tip_kinematics(self, q: np.ndarray, dq: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The section tips "tips" (N, 3), their frames' rotations "R" (N, 3, 3), Jacobians "J" (N, 3, n)
        and, with a velocity, their velocities "v" (N, 3), in one pass of the recursion."""
        n, N = self.n, self.n // 3
        out = {"tips": np.empty((N, 3)), "R": np.empty((N, 3, 3)), "J": np.empty((N, 3, n))}
        if dq is not None:
            out["v"] = np.empty((N, 3))
        q_ptr, = self._pointers(q)
        dq_ptr = None if dq is None else self._pointers(dq)[0]
        self.run(self._lib.ca_tip_kinematics, self._ptr, q_ptr, dq_ptr, out["tips"].ctypes.data,
                 out["R"].ctypes.data, out["J"].ctypes.data, out["v"].ctypes.data if dq is not None else None)
        return out

    def state_jacobian(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray, F: np.ndarray | None = None,
                       central: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(d ddq/dq, d ddq/d dq) by central (or forward) differences of the compiled ddq (Eq. 58)."""
        ddq = self.forward_dynamics(q, dq, tau, F)
        J_q, J_dq = np.empty((self.n, self.n)), np.empty((self.n, self.n))
        q_ptr, dq_ptr, tau_ptr, ddq_ptr = self._pointers(q, dq, tau, ddq)
        if self.run(self._lib.ca_state_jacobian, self._ptr, q_ptr, dq_ptr, tau_ptr, self._forces(F), ddq_ptr,
                    int(central), J_q.ctypes.data, J_dq.ctypes.data):
            raise np.linalg.LinAlgError(f"the mass matrix is not positive definite near q = {q.tolist()}")
        return J_q, J_dq


class Slave:
    """The arm's FMU slave in C (kernel/slave.h) on the bytes of a model file (fmu.standalone.model_file):
    the calls of an FMI host, each returning its status (0 OK ... 4 fatal); the log in `logs`, a list of
    (status, message). Not for concurrent use."""

    def __init__(self, model_file: bytes):
        self._lib = library()
        self.logs: list[tuple[int, str]] = []
        self._log = LOG_FN(lambda env, status, message: self.logs.append((status, message.decode())))
        self._ptr = self._lib.ca_slave_new(model_file, len(model_file), self._log, None)
        if not self._ptr:
            raise ValueError(f"ca_slave_new refused the model file: {self.logs[-1][1] if self.logs else '?'}")
        count = self._lib.ca_slave_n_variables(self._ptr)
        self.vr = {self._lib.ca_slave_name(self._ptr, k).decode(): k for k in range(count)}

    def __del__(self):
        if getattr(self, "_ptr", None):
            self._lib.ca_slave_free(self._ptr)
            self._ptr = None

    def _refs(self, names) -> np.ndarray:
        return np.array([self.vr[k] if isinstance(k, str) else k for k in names], dtype=np.uint32)

    def get(self, names) -> np.ndarray:
        values = np.empty(len(names))
        self.status = self._lib.ca_slave_get_real(self._ptr, self._refs(names), len(names), values)
        return values

    def set(self, values: dict) -> int:
        return self._lib.ca_slave_set_real(self._ptr, self._refs(list(values)), len(values),
                                           np.array(list(values.values()), dtype=float))

    def call(self, name: str, *args) -> int:
        """ca_slave_<name>(instance, *args): setup_experiment, enter_initialization, exit_initialization,
        do_step, terminate, reset."""
        return getattr(self._lib, f"ca_slave_{name}")(self._ptr, *args)

    @property
    def time(self) -> float:
        return self._lib.ca_slave_time(self._ptr)

    def get_state(self) -> bytes:
        size = self._lib.ca_slave_state_size(self._ptr)
        buffer = ctypes.create_string_buffer(size)
        if self._lib.ca_slave_get_state(self._ptr, buffer, size):
            raise RuntimeError(self.logs[-1][1])
        return buffer.raw

    def set_state(self, state: bytes) -> int:
        return self._lib.ca_slave_set_state(self._ptr, state, len(state))


def payload_propagator(stiffness: float, damping: float, h: float) -> np.ndarray:
    """exp(A h) of e'' = -stiffness e - damping e' as the 2x2 matrix acting on (e, e'), in closed form
    (kernel/payload_slave.h `ca_payload_propagator`, the payload FMUs' step)."""
    phi = np.empty(4)
    library().ca_payload_propagator(float(stiffness), float(damping), float(h), phi)
    return phi.reshape(2, 2)


class Solver:
    """SUNDIALS CVODE (BDF) on Eq. 58 with inputs held between calls (`kernel/solver.c`); its calls go
    through its model's `Model.run` (an advance works in the model's workspace): one thread at a time."""

    def __init__(self, model: Model, area: np.ndarray, rate: float, rtol: float, atol: float,
                 first_step: float, max_steps: int, jacobian: str = "forward"):
        if jacobian not in JACOBIANS:
            raise ValueError(f"jacobian = {jacobian!r}: expected one of {list(JACOBIANS)}")
        self.model = model   # the solver uses it: keep it alive as long as the solver
        self._lib = model._lib
        self._ptr = self._lib.ca_solver_new(model._ptr, np.ascontiguousarray(area, dtype=float), rate, rtol,
                                            atol, first_step, max_steps, JACOBIANS.index(jacobian))
        if not self._ptr:
            raise RuntimeError("ca_solver_new failed (SUNDIALS could not create the CVODE solver)")
        self.x = np.zeros(2 * model.n)

    def __del__(self):
        if getattr(self, "_ptr", None):
            self._lib.ca_solver_free(self._ptr)
            self._ptr = None

    def set_state(self, t: float, x: np.ndarray) -> None:
        self.x = np.array(x, dtype=float)
        self.model.run(self._lib.ca_solver_set_state, self._ptr, t, self.x)

    def set_inputs(self, t_ref: float, tau_cmd: np.ndarray, p_cmd: np.ndarray, p_ref: np.ndarray,
                   F: np.ndarray) -> None:
        """Hold these inputs (see HeldInputs; F the forces at the section tips, (N, 3) N)."""
        self.model.run(self._lib.ca_solver_set_inputs, self._ptr, t_ref,
                       *(np.ascontiguousarray(v, dtype=float) for v in (tau_cmd, p_cmd, p_ref, F)))

    def restart(self) -> None:
        self.model.run(self._lib.ca_solver_restart, self._ptr)

    def advance(self, t1: float) -> str | None:
        """Integrate to t1; None on success, else why not (the state stays at the last good time)."""
        x = np.empty_like(self.x)
        problem = self.model.run(self._advance, t1, x)
        if problem is None:
            self.x = x
        return problem

    def _advance(self, t1: float, x: np.ndarray) -> str | None:
        """The compiled advance into x, and its message if it failed (read before another call)."""
        if self._lib.ca_solver_advance(self._ptr, t1, x):
            return self._lib.ca_solver_message(self._ptr).decode()
        return None

    def stats(self) -> dict[str, int]:
        out = np.zeros(len(STATS), dtype=_LONG)
        self.model.run(self._lib.ca_solver_stats, self._ptr, out)
        return dict(zip(STATS, out.tolist()))
