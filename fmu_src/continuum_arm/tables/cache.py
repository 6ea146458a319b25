"""The table cache, the run-time side of `symbolic`: load (or derive once) and evaluate the generated tables.

The tables hold the modal HTM (Appendix A.2) and the xi-integrals of Sec. 3.2-3.4 as polynomials in
the section coordinates w = (u, v, s) (see `symbolic`).  This module never imports sympy unless a
table is missing and has to be derived. `check_order` validates a modal order, for every layer above.
"""
from __future__ import annotations

import hashlib
import json
import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sparse

#: Bumped whenever the layout of the generated tables changes (part of the inputs hash).
TABLE_FORMAT = 1
GENERATED_DIR = Path(__file__).with_name("generated")  # the tables shipped with the package (read only)
CACHE_ENV = "CONTINUUM_ARM_CACHE"
MIN_ORDER = 3  # Lowest modal order: keeps the first bending terms (cos x to x^2, sin x to x).
DEFAULT_ORDER = 11  # Sec. 4.3: order 11 gives a 0.0043 m maximum tip error on the prototype.


# The generator's source, read once, when this module is imported. Inside an FMU this package is
# imported from the resources folder of the first instance; a host may delete that folder and then
# instantiate the FMU again in the same process (fmpy's simulate_fmu, twice), where the imported modules
# stay in use: reading the file at each call would then fail, and every doStep be discarded.
_GENERATOR_SOURCE = Path(__file__).with_name("symbolic.py").read_text(encoding="utf-8")


def inputs_hash(order: int) -> str:
    """Hash of what a table is generated from: the generator's source, the table format, the order."""
    return hashlib.sha256(f"{TABLE_FORMAT}|{order}|{_GENERATOR_SOURCE}".encode()).hexdigest()[:16]


def check_order(order: Any) -> int:
    """Return the modal order as an int; raise ValueError unless it is an integer >= MIN_ORDER.

    The order n keeps every Taylor term of degree < n in the bending angle x = xi phi (Sec. 4.3); order
    11 reproduces Appendix A.2 term for term.
    """
    shown = repr(order.item() if isinstance(order, np.generic) else order)
    if isinstance(order, (bool, np.bool_)) or not isinstance(order, (int, np.integer)) or order < MIN_ORDER:
        raise ValueError(f"order = {shown}: expected an integer >= {MIN_ORDER}")
    return int(order)


def user_cache_dir() -> Path:
    """Where derived tables go by default: $CONTINUUM_ARM_CACHE, else continuum-arm/ in the user's cache
    folder ($XDG_CACHE_HOME, default ~/.cache); never the installed package."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "continuum-arm"


def table_path(order: int, cache_dir: Path | None = None) -> Path:
    """Where the table of `order` derived here is written: `cache_dir`, else `user_cache_dir()`."""
    return Path(cache_dir or user_cache_dir()) / f"modal_order{order}.npz"


@dataclass(frozen=True)
class ModalTables:
    """The generated polynomials of one modal order, ready to evaluate."""

    order: int
    header: dict
    exponents: np.ndarray          # (n_mono, 4) exponents of u, v, kappa = u^2 + v^2, s
    coeffs: sparse.csr_matrix      # (n_rows, n_mono) coefficients in w-coordinates
    slice_exponents: np.ndarray    # (n_slice_mono, 4) exponents of xi, u, v, s
    slice_coeffs: np.ndarray       # (12, n_slice_mono): the 9 entries of R then the 3 of p

    @property
    def layout(self) -> dict:
        return self.header["layout"]

    def offsets(self, names) -> np.ndarray:
        """Row offsets of the named tables, in the given order."""
        return np.array([self.layout[name]["offset"] for name in names], dtype=np.int64)

    def slice_htm(self, xi, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Modal R (..., 3, 3) and p (..., 3) at xi for section coordinates w (..., 3)."""
        w = np.asarray(w)
        xw = np.concatenate([np.broadcast_to(np.asarray(xi, dtype=w.dtype)[..., None],
                                             w.shape[:-1] + (1,)), w], axis=-1)
        values = _monomials(xw, self.slice_exponents) @ self.slice_coeffs.T
        return values[..., :9].reshape(w.shape[:-1] + (3, 3)), values[..., 9:]


def _monomials(x: np.ndarray, exponents: np.ndarray) -> np.ndarray:
    """prod_k x[..., k] ** exponents[m, k] for every row m, by tables of powers."""
    top = int(exponents.max()) if exponents.size else 0
    powers = x[..., None] ** np.arange(top + 1)          # (..., n_var, top + 1)
    out = powers[..., 0, exponents[:, 0]]
    for k in range(1, exponents.shape[1]):
        out = out * powers[..., k, exponents[:, k]]
    return out


def load_tables(order: int = 11, cache_dir: Path | None = None, progress: bool = True) -> ModalTables:
    """The tables of `order`: the package's (GENERATED_DIR) when it ships them up to date, else the
    cache's (`table_path`); derived with sympy and cached when missing or stale in both."""
    order = check_order(order)
    path = table_path(order, cache_dir)
    tables = _read(GENERATED_DIR / path.name, order) or _read(path, order)
    if tables is None:
        from . import symbolic  # build-time dependency, imported only when a table must be derived

        symbolic.write_tables(symbolic.derive_tables(order, progress=progress), path)
        tables = _read(path, order)
        if tables is None:
            raise RuntimeError(f"the table derived for order {order} could not be read back from {path}")
    return tables


# numpy parses every .npy header with ast.literal_eval, which this machine's CPython (3.11.7) cannot run
# in two threads at once (SystemError: AST constructor recursion depth mismatch; CPython gh-106905):
# the threads of a threaded Dask worker each build their arm at once. One table read at a time.
_READ_LOCK = threading.Lock()


def _read(path: Path, order: int) -> ModalTables | None:
    """Read a cached table, or None when it is missing or was generated from other inputs."""
    if not path.exists():
        return None
    with _READ_LOCK, np.load(path) as data:
        header = json.loads(str(data["header"]))
        if header.get("inputs_hash") != inputs_hash(order):
            return None
        n_mono = data["exponents"].shape[0]
        coeffs = sparse.csr_matrix((data["vals"], (data["rows"], data["cols"])),
                                   shape=(header["n_rows"], n_mono))
        return ModalTables(order=order, header=header, exponents=data["exponents"], coeffs=coeffs,
                           slice_exponents=data["slice_exponents"], slice_coeffs=data["slice_coeffs"])
