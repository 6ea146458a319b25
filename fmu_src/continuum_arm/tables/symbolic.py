"""Build-time sympy derivation of the modal kinematics and the precomputed xi-integrals.

Paper sections: Appendix A.2 (modal HTM), Sec. 3.2-3.4 (the integrals of Eq. 41-55 that
Algebraic Identities 1-3 bring together), Appendix A.1 (the curve from which it is expanded).

Coordinates.  A section's curve depends on q_i only through three numbers that are linear in q_i
(Appendix A.1, with A1..A4 as in A.2: phi = 2 sqrt(A1) / (3 r), cos(theta) = -A2 / (2 sqrt(A1)),
sin(theta) = -sqrt(3) A3 / (2 sqrt(A1)), arc length lambda phi = A4 / 3):

    u = phi cos(theta) = -A2 / (3 r),   v = phi sin(theta) = -A3 / (sqrt(3) r),   s = lambda phi = A4 / 3

so every entry of the modal HTM is a polynomial in (xi, u, v, s), with no r or L0 in it: they enter
through the linear map q_i -> (u, v, s) alone, which keeps sections of any L0 and r exact.  With the
bending angle x = xi phi, x^2 = xi^2 (u^2 + v^2), and the truncated series C(x) ~ cos x, S(x) ~ sin x
of order n (every term of degree < n: cos x up to x^(n-1), sin x up to x^(n-2) for odd n; order 11
reproduces Appendix A.2 term for term):

    R = [[1 - u^2 xi^2 F1, -u v xi^2 F1, u xi F2], [-u v xi^2 F1, 1 - v^2 xi^2 F1, v xi F2],
         [-u xi F2, -v xi F2, C]],      p = s xi [u xi F1, v xi F1, F2]

with F1 = (1 - C(x)) / x^2 and F2 = S(x) / x, both polynomials in x^2.

The integrals and their derivatives in (u, v, s) are exact polynomials.  They are stored in the
variables (u, v, kappa, s) with kappa = phi^2 = u^2 + v^2 kept whole (the series are polynomials in
kappa), as a sparse matrix of coefficients over a shared monomial basis: about 4 times fewer terms
than fully expanded in (u, v, s); `continuum_arm.tables.cache` evaluates them without sympy.
Run `continuum-arm derive --order N` to regenerate a table.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import sympy as sp
from tqdm import tqdm

from .cache import TABLE_FORMAT, inputs_hash

xi, u, v, s = sp.symbols("xi u v s", real=True)
kappa = sp.Symbol("kappa", nonnegative=True)   # phi^2 = u^2 + v^2, kept whole in the tables
W = (u, v, s)
TABLE_VARIABLES = (u, v, kappa, s)

# Base quantities and how many leading axes of each are derivative indices over w = (u, v, s):
#   Ip   = int p dxi                     Ipp  = int p p^T dxi        Ippk = int p p_,k^T dxi
#   Iqq  = int p_,j p_,k^T dxi           IRR  = int R~ R~^T dxi      IRRk = int R~ R~_,k^T dxi
#   ISS  = int R~_,j R~_,k^T dxi         Rt, pt = R, p at the tip (xi = 1)
# R~ is R with its last column set to zero (Table 2), so R~ R~^T = R[:, :2] R[:, :2]^T.
INTRINSIC_DERIVATIVES = {"Ip": 0, "Ipp": 0, "Ippk": 1, "Iqq": 2, "IRR": 0, "IRRk": 1, "ISS": 2,
                         "Rt": 0, "pt": 0}

# Table name -> (base quantity, number of further derivatives).  Every derivative axis, intrinsic
# or further, comes before the matrix axes, in that order: Iqqs[j, k, s] = d/ds int p_,j p_,k^T.
# The compiled kernel (kernel/kernel.c) maps the derivative axes from w to q by the chain rule.
TABLES = {
    "Ip": ("Ip", 0), "Ipk": ("Ip", 1), "Ipks": ("Ip", 2),
    "Ipp": ("Ipp", 0),
    "Ippk": ("Ippk", 0), "Ippks": ("Ippk", 1),
    "Iqq": ("Iqq", 0), "Iqqs": ("Iqq", 1),
    "IRR": ("IRR", 0),
    "IRRk": ("IRRk", 0), "IRRks": ("IRRk", 1),
    "ISS": ("ISS", 0), "ISSs": ("ISS", 1),
    "Rt": ("Rt", 0), "Rtk": ("Rt", 1), "Rtks": ("Rt", 2),
    "pt": ("pt", 0), "ptk": ("pt", 1), "ptks": ("pt", 2),
}


def truncated_cos_sin(x: sp.Expr, order: int) -> tuple[sp.Expr, sp.Expr]:
    """Taylor polynomials of cos x and sin x keeping the terms of degree < order (the modal order)."""
    cos_x = sum((-1) ** (k // 2) * x**k / sp.factorial(k) for k in range(0, order, 2))
    sin_x = sum((-1) ** (k // 2) * x**k / sp.factorial(k) for k in range(1, order, 2))
    return sp.expand(cos_x), sp.expand(sin_x)


def _series_factors(order: int, x2: sp.Expr) -> tuple[sp.Expr, sp.Expr, sp.Expr]:
    """C(x), F1 = (1 - C) / x^2 and F2 = S / x as polynomials, with x^2 replaced by `x2`."""
    x = sp.Symbol("x")
    cos_x, sin_x = truncated_cos_sin(x, order)
    F1 = sp.expand(sp.cancel((1 - cos_x) / x**2))
    F2 = sp.expand(sp.cancel(sin_x / x))
    root = sp.sqrt(x2)
    return tuple(sp.expand(f.subs(x, root)) for f in (cos_x, F1, F2))


def _modal_htm(order: int, phi2: sp.Expr) -> tuple[sp.Matrix, sp.Matrix]:
    """Modal R and p of one section with phi^2 given as `phi2` (Appendix A.2)."""
    C, F1, F2 = _series_factors(order, xi**2 * phi2)
    R = sp.Matrix([
        [1 - u**2 * xi**2 * F1, -u * v * xi**2 * F1, u * xi * F2],
        [-u * v * xi**2 * F1, 1 - v**2 * xi**2 * F1, v * xi * F2],
        [-u * xi * F2, -v * xi * F2, C],
    ]).applyfunc(sp.expand)
    p = (s * xi * sp.Matrix([u * xi * F1, v * xi * F1, F2])).applyfunc(sp.expand)
    return R, p


def modal_section_htm(order: int) -> tuple[sp.Matrix, sp.Matrix]:
    """Modal R(xi, u, v, s) and p(xi, u, v, s) of one section at the given order (Appendix A.2)."""
    return _modal_htm(order, u**2 + v**2)


def _integrate_xi(poly: sp.Poly) -> sp.Poly:
    """int_0^1 dxi of a polynomial in (xi, u, v, kappa, s), as a polynomial in (u, v, kappa, s)."""
    terms = {}
    for (e_xi, *rest), coeff in poly.terms():
        key = tuple(rest)
        terms[key] = terms.get(key, 0) + coeff / (e_xi + 1)
    return sp.Poly.from_dict(terms or {(0,) * 4: 0}, *TABLE_VARIABLES, domain="QQ")


def _d(poly: sp.Poly, a: int) -> sp.Poly:
    """d/dw_a with kappa = u^2 + v^2: d/du = D_u + 2 u D_kappa, d/dv = D_v + 2 v D_kappa."""
    if a == 2:
        return poly.diff(s)
    w = (u, v)[a]
    return poly.diff(w) + poly.diff(kappa) * sp.Poly(2 * w, *poly.gens, domain="QQ")


def _base_quantities(order: int, progress: bool) -> dict[str, np.ndarray]:
    """The integrals (and tip values) as object arrays of sympy Polys in (u, v, kappa, s)."""
    R, p = _modal_htm(order, kappa)
    gens = (xi, *TABLE_VARIABLES)
    Rp = [[sp.Poly(R[a, b], *gens, domain="QQ") for b in range(3)] for a in range(3)]
    pp = [sp.Poly(p[a], *gens, domain="QQ") for a in range(3)]
    zero = sp.Poly(0, *gens, domain="QQ")
    Rt_cols = [[Rp[a][b] if b < 2 else zero for b in range(3)] for a in range(3)]  # R~

    p_k = [[_d(pp[x], k) for x in range(3)] for k in range(3)]
    Rt_k = [[[_d(Rt_cols[a][b], k) for b in range(3)] for a in range(3)] for k in range(3)]

    def outer(a_vec, b_vec):
        return [[a_vec[x] * b_vec[y] for y in range(3)] for x in range(3)]

    def mat_outer(A, B):  # A B^T
        return [[sum((A[x][c] * B[y][c] for c in range(3)), zero) for y in range(3)] for x in range(3)]

    integrands = {
        "Ip": lambda: [pp[x] for x in range(3)],
        "Ipp": lambda: outer(pp, pp),
        "Ippk": lambda: [outer(pp, p_k[k]) for k in range(3)],
        "Iqq": lambda: [[outer(p_k[j], p_k[k]) for k in range(3)] for j in range(3)],
        "IRR": lambda: mat_outer(Rt_cols, Rt_cols),
        "IRRk": lambda: [mat_outer(Rt_cols, Rt_k[k]) for k in range(3)],
        "ISS": lambda: [[mat_outer(Rt_k[j], Rt_k[k]) for k in range(3)] for j in range(3)],
    }
    out: dict[str, np.ndarray] = {}
    items = list(integrands.items()) + [("Rt", None), ("pt", None)]
    for name, make in tqdm(items, desc=f"integrals, order {order}", disable=not progress, leave=False):
        if name == "Rt":
            arr = np.array([[_at_tip(Rp[a][b]) for b in range(3)] for a in range(3)], dtype=object)
        elif name == "pt":
            arr = np.array([_at_tip(pp[a]) for a in range(3)], dtype=object)
        else:
            arr = np.array(make(), dtype=object)
            arr = np.vectorize(_integrate_xi, otypes=[object])(arr)
        out[name] = arr
    return out


def _at_tip(poly: sp.Poly) -> sp.Poly:
    """A polynomial in (xi, u, v, kappa, s) at xi = 1, as a polynomial in (u, v, kappa, s)."""
    terms = {}
    for (_, *rest), coeff in poly.terms():
        key = tuple(rest)
        terms[key] = terms.get(key, 0) + coeff
    return sp.Poly.from_dict(terms or {(0,) * 4: 0}, *TABLE_VARIABLES, domain="QQ")


def _with_derivatives(arr: np.ndarray, n_deriv: int, first_axis: int) -> np.ndarray:
    """Insert n_deriv derivative axes (over u, v, s) at first_axis, first_axis + 1, ..."""
    for d in range(n_deriv):
        arr = np.stack([np.vectorize(lambda P, a=a: _d(P, a), otypes=[object])(arr)
                        for a in range(3)], axis=first_axis + d)
    return arr


def derive_tables(order: int, progress: bool = True) -> dict:
    """Derive every table of `TABLES` at `order`; return a dict ready for `write_tables`."""
    base = _base_quantities(order, progress)
    entries: list[dict] = []
    layout = {}
    row = 0
    for name, (quantity, n_deriv) in tqdm(TABLES.items(), desc="derivatives", disable=not progress,
                                         leave=False):
        intrinsic = INTRINSIC_DERIVATIVES[quantity]
        arr = _with_derivatives(base[quantity], n_deriv, intrinsic)
        layout[name] = {"offset": row, "shape": list(arr.shape), "n_deriv": intrinsic + n_deriv}
        for poly in arr.ravel():
            entries.append(dict(poly.terms()) if not poly.is_zero else {})
        row += arr.size
    monomials = sorted({m for e in entries for m in e})
    index = {m: i for i, m in enumerate(monomials)}
    rows, cols, vals = [], [], []
    for r_i, e in enumerate(entries):
        for m, coeff in e.items():
            rows.append(r_i)
            cols.append(index[m])
            vals.append(float(coeff))
    return {
        "header": {
            "generator": "continuum_arm.tables.symbolic",
            "table_format": TABLE_FORMAT,
            "sympy": sp.__version__,
            "order": order,
            "inputs_hash": inputs_hash(order),
            "variables": [str(x) for x in TABLE_VARIABLES],
            "n_rows": row,
            "layout": layout,
        },
        "exponents": np.array(monomials, dtype=np.int64).reshape(-1, 4),
        "rows": np.array(rows, dtype=np.int64),
        "cols": np.array(cols, dtype=np.int64),
        "vals": np.array(vals, dtype=np.float64),
        "slice": slice_table(order),
    }


def slice_table(order: int) -> dict:
    """Coefficients of the 12 entries of [R | p](xi, u, v, s) over a monomial basis in (xi, u, v, s)."""
    R, p = modal_section_htm(order)
    exprs = [R[a, b] for a in range(3) for b in range(3)] + [p[a] for a in range(3)]
    polys = [sp.Poly(e, xi, *W, domain="QQ") for e in exprs]
    monomials = sorted({m for P in polys for m in P.as_dict()})
    index = {m: i for i, m in enumerate(monomials)}
    coeffs = np.zeros((len(exprs), len(monomials)))
    for r_i, P in enumerate(polys):
        for m, c in P.as_dict().items():
            coeffs[r_i, index[m]] = float(c)
    return {"exponents": np.array(monomials, dtype=np.int64).reshape(-1, 4), "coeffs": coeffs}


def write_tables(tables: dict, path: Path) -> None:
    """Write derived tables to `path` (.npz), with the header as JSON inside it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(
        tmp,
        header=np.array(json.dumps(tables["header"])),
        exponents=tables["exponents"], rows=tables["rows"], cols=tables["cols"],
        vals=tables["vals"],
        slice_exponents=tables["slice"]["exponents"], slice_coeffs=tables["slice"]["coeffs"],
    )
    tmp.replace(path)


def appendix_a2_entries(order: int) -> dict[str, sp.Expr]:
    """The modal HTM entries as Appendix A.2 writes them: in A1..A4, r and xi (phi^2 = 4 A1 / 9 r^2)."""
    A1, A2, A3, A4, r = sp.symbols("A1 A2 A3 A4 r", positive=True)
    C, F1, F2 = _series_factors(order, xi**2 * 4 * A1 / (9 * r**2))
    uu, vv, ss = -A2 / (3 * r), -A3 / (sp.sqrt(3) * r), A4 / 3
    ent = {
        "R11": 1 - uu**2 * xi**2 * F1, "R12": -uu * vv * xi**2 * F1, "R13": uu * xi * F2,
        "R22": 1 - vv**2 * xi**2 * F1, "R23": vv * xi * F2, "R33": C,
        "p1": ss * xi * uu * xi * F1, "p2": ss * xi * vv * xi * F1, "p3": ss * xi * F2,
    }
    return {k: sp.expand(e) for k, e in ent.items()}
